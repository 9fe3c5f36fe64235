"""Re-process a whole archive of recordings on Dask (all cores of this machine, or a cluster).

One task per log (a split recording's parts stay together). Each task is a plain `headrig replay` writing what
`headrig replay --out` writes into RESULTS/<log>/; the table of every log (results.jsonl, results.csv: log,
mode, key figures, time, status) is gathered at the end. Failed logs are reported with their reason; a re-run
skips logs whose results are up to date (same content hash and headrig version) unless --force.
Needs the extra: pip install 'headrig[batch]'.
"""

from __future__ import annotations

import argparse
import sys


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("logs", metavar="DIR_OR_GLOB", help="a directory (searched recursively) or a glob of .mcap files")
    p.add_argument("-o", "--output", required=True, metavar="RESULTS_DIR", help="where results go")
    p.add_argument("--modeler", action="append", default=[], metavar="MODE",
                   help="run this modeler over each whole log (repeatable); default: follow /headrig/mode")
    p.add_argument("--trajectory", action="store_true", help="also write each log's trajectory (TUM)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="a dask.distributed scheduler (default: a LocalCluster)")
    p.add_argument("--workers", type=int, default=None, help="LocalCluster workers (default: one per core)")
    p.add_argument("--force", action="store_true", help="re-run logs whose results are up to date")
    p.add_argument("--json", action="store_true", help="print each log's result as one JSON line")


def main(args: argparse.Namespace) -> int:
    import json

    from headrig.batch import find_logs, run_batch
    from headrig.progress import ProgressBar

    jobs = find_logs(args.logs)
    replay_argv: list[str] = []
    for mode in args.modeler:
        replay_argv += ["--modeler", mode]
    if args.trajectory:
        replay_argv += ["--trajectory", "{out}/trajectory.tum"]
    bar = ProgressBar(f"batch ({len(jobs)} logs)")
    print(f"headrig batch: {len(jobs)} logs", file=sys.stderr)
    results = run_batch(jobs, replay_argv, args.output, scheduler=args.scheduler, workers=args.workers,
                        force=args.force, progress=bar.update,
                        on_dashboard=lambda link: print(f"headrig batch: Dask dashboard {link}", file=sys.stderr))
    bar.close()
    failed = 0
    for r in results:
        failed += r["status"] == "failed"
        if args.json:
            print(json.dumps({k: v for k, v in r.items() if k != "traceback"}, sort_keys=True))
            continue
        state = "skipped (up to date)" if r.get("skipped") else r["status"]
        models = ", ".join(f"{m['mode']}{'' if m.get('ok') else ' (cannot model)'}" for m in r.get("models", []))
        print(f"{r['log']:30s} {state:22s} {r.get('time_s', 0):7.2f} s  {models}  {r.get('reason', '')}")
    if not args.json:
        print(f"results: {args.output}/results.jsonl, {args.output}/results.csv")
    if failed:
        print(f"headrig: error: {failed} of {len(results)} logs failed; see {args.output}/results.csv",
              file=sys.stderr)
        return 1
    return 0
