"""``headrig eval``: trajectory files in, a report out (text or JSON); bad input is a one-line error."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from headrig.cli import eval as eval_cli
from headrig.errors import ConfigError, HeadrigError
from headrig.fusion import metrics


def _run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    eval_cli.add_arguments(parser)
    return eval_cli.main(parser.parse_args(argv))


def _circle(n: int = 300) -> metrics.Trajectory:
    a = np.linspace(0, 2 * np.pi, n)
    pos = np.column_stack([3 * np.cos(a), 3 * np.sin(a), np.full(n, 1.6)])
    rot = Rotation.from_euler("z", a[:, None] + np.pi / 2)
    return metrics.Trajectory(1_000_000_000 + np.arange(n, dtype=np.int64) * 50_000_000, pos, rot.as_quat())


def test_json_report_of_a_scaled_estimate(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    gt = _circle()
    est = metrics.Trajectory(gt.stamps_ns, gt.positions_m * 1.01, gt.quats_xyzw)
    metrics.write_tum(tmp_path / "gt.tum", gt)
    metrics.write_tum(tmp_path / "est.tum", est)
    assert _run([str(tmp_path / "est.tum"), "--gt", str(tmp_path / "gt.tum"), "--json"]) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert report["poses"]["associated"] == len(gt)
    assert 0.5 < report["drift"]["translation_pct"] <= 1.0 + 1e-6
    assert report["ate"]["translation_m"]["rmse"] > 0.001
    assert report["path_length_m"] == pytest.approx(2 * np.pi * 3, rel=1e-3)


def test_text_report_and_sim3(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    gt = _circle()
    metrics.write_tum(tmp_path / "gt.tum", gt)
    assert _run([str(tmp_path / "gt.tum"), "--gt", str(tmp_path / "gt.tum"), "--align", "sim3",
                 "--segments", "1,2,4"]) == 0
    out = capsys.readouterr().out
    assert "ATE (sim3)" in out and "segments 1,2,4 m" in out and "sim3 scale 1.00000" in out


def test_bad_inputs_raise_known_errors(tmp_path: Path) -> None:
    metrics.write_tum(tmp_path / "gt.tum", _circle())
    with pytest.raises(ConfigError, match="does not exist"):
        _run([str(tmp_path / "missing.tum"), "--gt", str(tmp_path / "gt.tum")])
    (tmp_path / "junk.tum").write_text("hello world\n")
    with pytest.raises(ConfigError, match="cannot tell the format"):
        _run([str(tmp_path / "junk.tum"), "--gt", str(tmp_path / "gt.tum")])
    late = _circle()
    metrics.write_tum(tmp_path / "late.tum", metrics.Trajectory(late.stamps_ns + 10**12, late.positions_m,
                                                                 late.quats_xyzw))
    with pytest.raises(HeadrigError, match="have a reference pose on each side within 100 ms"):
        _run([str(tmp_path / "late.tum"), "--gt", str(tmp_path / "gt.tum")])
    with pytest.raises(HeadrigError, match="have a reference pose within 10 ms"):
        _run([str(tmp_path / "late.tum"), "--gt", str(tmp_path / "gt.tum"), "--sync", "nearest"])
    with pytest.raises(ConfigError, match="--segments"):
        _run([str(tmp_path / "gt.tum"), "--gt", str(tmp_path / "gt.tum"), "--segments", "a,b"])
