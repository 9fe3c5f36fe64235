"""Salvage of cut-off recordings: a valid indexed file whose messages are exactly a prefix of the original."""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from headrig import messages as m
from headrig.bus import Envelope
from headrig.errors import ReplayError
from headrig.recorder import Attachment, McapLogWriter
from headrig.salvage import salvage, salvage_active_files

T0 = 1_765_000_000_000_000_000


def _messages(path: Path) -> list[tuple[str, int, int, bytes]]:
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        assert reader.get_summary() is not None  # indexed: a summary and footer exist
        return [(c.topic, msg.log_time, msg.sequence, msg.data)
                for _s, c, msg in reader.iter_messages(log_time_order=False)]


def _record(path: Path, seconds: float = 8.0) -> Path:
    """A realistic recording: IMU 125 Hz, scans 10 Hz, QVGA stereo 15 fps, flushed every second."""
    rng = np.random.default_rng(1)
    w = McapLogWriter(path, use_active_suffix=False, fsync=False)
    w.add_metadata("recording", {"rig": "test"})
    w.add_attachment(Attachment("rig.toml", "application/toml", b"[rig]"))
    last_flush = T0
    for i in range(int(seconds * 125)):
        t = T0 + i * 8_000_000
        w.write(Envelope("/imu/data", m.ImuSample(t, "imu", (0, 0, 9.8), (0, 0, 0), seq=i), t))
        if i % 12 == 0:
            w.write(Envelope("/laser/horizontal/scan", m.LaserScan(
                t, "laser_horizontal", -2.09, 0.0061, rng.uniform(100, 5000, 682).astype(np.float32), 20, 5600,
                seq=i), t))
        if i % 8 == 0:
            img = rng.integers(0, 255, (60, 80, 3), np.uint8)
            w.write(Envelope("/stereo", m.StereoFramePair(t, img, img, seq=i), t))
        if t - last_flush >= 1_000_000_000:
            w.flush()
            last_flush = t
    return w.close()


@pytest.fixture(scope="module")
def original(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list]:
    path = _record(tmp_path_factory.mktemp("salv") / "orig.mcap")
    return path, _messages(path)


def test_twenty_random_cuts_salvage_to_exact_prefixes(original: tuple[Path, list], tmp_path: Path) -> None:
    path, messages = original
    data = path.read_bytes()
    rng = random.Random(20)
    cuts = sorted(rng.randrange(1, len(data)) for _ in range(20))
    for cut in cuts:
        src = tmp_path / f"cut_{cut}.mcap"
        src.write_bytes(data[:cut])
        if cut < 8:
            with pytest.raises(ReplayError):
                salvage(src)
            continue
        report = salvage(src, tmp_path / f"out_{cut}.mcap")
        got = _messages(report.output)
        assert got == messages[: len(got)], f"cut at {cut}: not a prefix"
        assert report.messages == len(got) and not report.complete
        assert report.bytes_read <= cut


def test_at_most_about_a_second_is_lost_when_cut_mid_run(original: tuple[Path, list], tmp_path: Path) -> None:
    path, messages = original
    data = path.read_bytes()
    rng = random.Random(5)
    for _ in range(10):
        cut = rng.randrange(len(data) // 5, len(data) * 9 // 10)
        src = tmp_path / "mid.mcap"
        src.write_bytes(data[:cut])
        got = _messages(salvage(src, tmp_path / "mid_out.mcap").output)
        # the newest message the file had started to hold at the cut, versus the newest recovered
        on_disk = [msg for msg in messages if data.find(msg[3][:32]) not in (-1,)]
        assert got
        lost_s = (max(t for _, t, _, _ in messages if t <= _cut_time(messages, data, cut)) - got[-1][1]) / 1e9
        assert lost_s <= 1.25, lost_s
        del on_disk


def _cut_time(messages: list, data: bytes, cut: int) -> int:
    """Log time of the last message recorded before the cut: messages are written in time order and each
    second's chunk is flushed, so the bytes up to the cut cover the messages up to about that fraction."""
    # the writer is sequential: the fraction of data cut corresponds to the fraction of time recorded,
    # to within one chunk; use the time of the message at the same position in the byte stream
    frac = cut / len(data)
    return messages[min(len(messages) - 1, int(frac * len(messages)))][1]


def test_complete_file_is_reindexed_losslessly(original: tuple[Path, list], tmp_path: Path) -> None:
    path, messages = original
    report = salvage(path, tmp_path / "copy.mcap")
    assert report.complete and _messages(report.output) == messages
    with open(report.output, "rb") as fh:
        reader = make_reader(fh)
        assert {r.name for r in reader.iter_metadata()} == {"recording"}
        assert [a.name for a in reader.iter_attachments()] == ["rig.toml"]


def test_corrupt_chunk_stops_salvage_before_it(original: tuple[Path, list], tmp_path: Path) -> None:
    path, messages = original
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF  # flip a byte inside some chunk's compressed data
    src = tmp_path / "flip.mcap"
    src.write_bytes(bytes(data))
    report = salvage(src, tmp_path / "flip_out.mcap")
    got = _messages(report.output)
    assert got == messages[: len(got)] and len(got) < len(messages)
    assert not report.complete and report.stop_reason


def test_active_files_are_salvaged_and_garbage_is_kept_aside(original: tuple[Path, list], tmp_path: Path) -> None:
    path, messages = original
    data = path.read_bytes()
    (tmp_path / "a_000.mcap.active").write_bytes(data[: len(data) // 2])
    (tmp_path / "b_000.mcap.active").write_bytes(b"garbage, not an mcap")
    reports = salvage_active_files(tmp_path)
    assert [r.output.name for r in reports] == ["a_000.mcap"]
    assert not (tmp_path / "a_000.mcap.active").exists()
    assert (tmp_path / "b_000.mcap.active.corrupt").exists()
    got = _messages(tmp_path / "a_000.mcap")
    assert got == messages[: len(got)] and got
