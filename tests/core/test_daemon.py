"""The daemon on a test source: clean stops, SIGKILL + salvage on the next start, slow consumers, full disks."""

from __future__ import annotations

import errno
import itertools
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from headrig.bus import Consumer
from headrig.config import parse_rig
from headrig.daemon import Daemon
from headrig.errors import DiskFullError
from headrig.messages import Diagnostics, ImuSample
from headrig.recorder import McapLogWriter, Recorder
from headrig.replay import read_log

RIG = """
[rig]
name = "test-rig"
diagnostics_period_s = 0.25

[[device]]
name = "pattern"
kind = "pattern"
options = {{ imu_hz = 200.0, scan_hz = 10.0, beams = 100 }}
[device.extrinsics]
translation_mm = [100.0, 0.0, 50.0]
rpy_deg = [0.0, 30.0, 0.0]

[recorder]
output_dir = "{out}"
flush_interval_s = 0.2
split_duration_s = {split}
"""


def rig_file(tmp_path: Path, split: float = 300.0) -> Path:
    path = tmp_path / "rig.toml"
    path.write_text(RIG.format(out=tmp_path / "rec", split=split))
    return path


def _start(rig: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "headrig.cli.main", "run", "--config", str(rig)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for(predicate, timeout: float = 20.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def test_sigterm_closes_renames_and_indexes(tmp_path: Path) -> None:
    rig = rig_file(tmp_path)
    proc = _start(rig)
    rec = tmp_path / "rec"
    assert _wait_for(lambda: any(p.stat().st_size > 4096 for p in rec.glob("*.mcap.active")))
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    files = sorted(rec.glob("*.mcap"))
    assert len(files) == 1 and not list(rec.glob("*.active")) and "recorded" in out
    with open(files[0], "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        topics = {c.topic for c in summary.channels.values()}
        metadata = {r.name: r.metadata for r in reader.iter_metadata()}
        attachments = [a.name for a in reader.iter_attachments()]
    assert {"/imu/data", "/laser/pattern/scan", "/tf_static", "/diagnostics"} <= topics
    assert metadata["foxglove"]["deviceName"] == "test-rig" and metadata["recording"]["rig"] == "test-rig"
    assert attachments == ["rig.toml"]


def test_sigkill_leaves_active_file_that_next_start_salvages(tmp_path: Path) -> None:
    rig = rig_file(tmp_path)
    rec = tmp_path / "rec"
    proc = _start(rig)
    assert _wait_for(lambda: any(p.stat().st_size > 20_000 for p in rec.glob("*.mcap.active")))
    time.sleep(0.5)
    proc.kill()
    proc.wait(10)
    (active,) = rec.glob("*.mcap.active")
    killed_name = active.name[: -len(".active")]
    # the next start salvages it before recording anew
    proc = _start(rig)
    assert _wait_for(lambda: (rec / killed_name).exists())
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert "salvaged" in err
    assert not list(rec.glob("*.active"))
    salvaged = list(read_log(rec / killed_name))
    imu = [e.message.seq for e in salvaged if isinstance(e.message, ImuSample)]
    assert len(imu) > 100 and imu == sorted(imu)


def test_a_sleeping_consumer_does_not_delay_others_and_its_drops_are_reported(tmp_path: Path) -> None:
    rig = parse_rig(__import__("tomllib").loads(rig_file(tmp_path).read_text()), "rig.toml")
    daemon = Daemon(rig)
    slow = Consumer(daemon.bus, "sleepy", lambda env: time.sleep(0.2), topics="/imu/data", maxsize=4)
    fast_times: list[float] = []
    fast = Consumer(daemon.bus, "quick", lambda env: fast_times.append(time.monotonic()), topics="/imu/data",
                    maxsize=64)
    slow.start()
    fast.start()
    daemon.start()
    time.sleep(2.0)
    result = daemon.stop()
    slow.stop(drain=False)
    fast.stop()
    assert slow.subscription.total_drops() > 100
    assert fast.subscription.total_drops() == 0 and len(fast_times) > 300
    gaps = [b - a for a, b in itertools.pairwise(fast_times)]
    assert max(gaps) < 0.15  # never held up by the sleeper's 0.2 s naps
    assert daemon.recorder is not None and daemon.recorder._sub is not None
    assert daemon.recorder._sub.total_drops() == 0
    diags = [e.message for e in read_log(result.files) if isinstance(e.message, Diagnostics)]
    statuses = {s.name: s for d in diags for s in d.statuses}
    sleepy = statuses["headrig/consumer/sleepy"]
    assert int(sleepy.value("drops")) > 0 and sleepy.level == 1
    device = [s for d in diags for s in d.statuses if s.name == "headrig/device/pattern"]
    assert statuses["headrig/device/pattern"].value("state") == "stopped"  # the last report, at shutdown
    assert max(float(s.value("rate_hz")) for s in device if s.value("state") == "running") > 150


class _FailingFile:
    """Wraps a file; after ``budget`` bytes every write fails like a full disk."""

    def __init__(self, fh, budget: int) -> None:
        self._fh, self._budget = fh, budget

    def write(self, data: bytes) -> int:
        self._budget -= len(data)
        if self._budget < 0:
            raise OSError(errno.ENOSPC, "No space left on device")
        return self._fh.write(data)

    def __getattr__(self, name: str):
        return getattr(self._fh, name)


def _writer_filling_disk_after(total_budget: list[int]):
    def factory(path, **kwargs):
        writer = McapLogWriter(path, **kwargs)
        writer._file = _FailingFile(writer._file, total_budget[0])  # type: ignore[assignment]
        writer._writer._stream = writer._file  # the mcap writer writes through the same object
        writer._writer._Writer__stream = writer._file
        return writer
    return factory


def test_disk_full_stops_recording_cleanly_and_keeps_closed_parts(tmp_path: Path) -> None:
    rig = parse_rig(__import__("tomllib").loads(rig_file(tmp_path, split=0.5).read_text()), "rig.toml")
    daemon = Daemon(rig)
    budget = [10**9]
    orig_init = Recorder.__init__

    def init(self, *a, **kw):
        kw["writer_factory"] = _writer_filling_disk_after(budget)
        orig_init(self, *a, **kw)

    Recorder.__init__ = init  # type: ignore[method-assign]
    try:
        daemon = Daemon(rig)

        def fill_disk_later() -> None:
            time.sleep(1.6)
            budget[0] = 2000  # the next part runs out of space

        threading.Thread(target=fill_disk_later, daemon=True).start()
        result = daemon.run(duration_s=8.0, install_signals=False)
    finally:
        Recorder.__init__ = orig_init  # type: ignore[method-assign]
    assert isinstance(result.error, DiskFullError)
    assert "disk full" in str(result.error) and "closed parts are valid" in str(result.error)
    assert result.files, "parts closed before the disk filled must be reported"
    for f in result.files:
        with open(f, "rb") as fh:
            assert make_reader(fh).get_summary() is not None  # valid, indexed
    # the daemon stopped by itself long before the 8 s duration, and its devices are stopped
    assert all(d.state == "stopped" for d in daemon.devices)


def test_cli_reports_full_disk_in_one_line_on_a_real_tiny_filesystem(tmp_path: Path) -> None:
    mnt = tmp_path / "tiny"
    mnt.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=600k", "tmpfs", str(mnt)],
                             capture_output=True).returncode == 0 if os.geteuid() == 0 else False
    if not mounted:
        pytest.skip("cannot mount a tiny tmpfs here (needs root); the injected-ENOSPC test covers the logic")
    try:
        rig = tmp_path / "rig.toml"
        rig.write_text(RIG.format(out=mnt, split=0.3).replace("beams = 100", "beams = 4000"))
        proc = subprocess.run([sys.executable, "-m", "headrig.cli.main", "run", "--config", str(rig),
                               "--duration", "30"], capture_output=True, text=True, timeout=60)
        assert proc.returncode == 1, proc.stderr
        last = proc.stderr.strip().splitlines()[-1]
        assert last.startswith("headrig: error: recording stopped: disk full"), proc.stderr
        assert "Traceback" not in proc.stderr
        closed = list(mnt.glob("*.mcap"))
        assert closed
        for f in closed:
            with open(f, "rb") as fh:
                assert make_reader(fh).get_summary() is not None
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True)
