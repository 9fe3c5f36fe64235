"""headrig decode xsens|witmotion and headrig capture, as a user runs them."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

from headrig.capture import CaptureWriter, read_capture, sidecar_path
from headrig.drivers.imu import twin as imutwin

DATA = Path(__file__).resolve().parents[1] / "data" / "imu"


def test_decode_xsens_json_gives_si_fields_counters_and_valid(cli, tmp_path: Path) -> None:
    stream = (DATA / "xsens_mti300_mtdata2_stream.bin").read_bytes()
    bad = bytearray(stream[144:281])
    bad[50] ^= 0xFF
    path = tmp_path / "x.bin"
    path.write_bytes(b"junk" + stream[:144] + bytes(bad) + stream[281:])
    r = cli("decode", "xsens", path, "--json")
    assert r.code == 0, r
    rows = [json.loads(line) for line in r.out.splitlines()]
    assert [row["valid"] for row in rows] == [True, False, True, True, True, True]
    first = rows[0]
    assert first["packet_counter"] == 42581 and first["sample_time_fine"] == 5719854
    assert first["device_time_s"] == 571.9854
    assert first["accel_mps2"] == [-0.079153, -0.1665595, 9.822176]
    assert first["offset"] == 4 and "checksum" in rows[1]["error"]
    assert "accel_mps2" not in rows[1]
    assert "5 valid, 1 invalid" in r.err


def test_capture_then_decode_with_arrival_times(cli, tmp_path: Path) -> None:
    out = tmp_path / "imu.bin"
    r = cli("capture", "imutwin://?protocol=witmotion&source=head&seed=2", "-o", out, "--seconds", "0.3",
            "--no-progress")
    assert r.code == 0, r
    assert out.exists() and sidecar_path(out).read_text().startswith("# headrig capture v1")
    r = cli("decode", "witmotion", out, "--json")
    rows = [json.loads(line) for line in r.out.splitlines()]
    assert len(rows) >= 25
    assert all(row["valid"] for row in rows[:-1])
    assert all("arrival_ns" in row for row in rows)
    arrivals = [row["arrival_ns"] for row in rows]
    assert arrivals == sorted(arrivals)
    times = [row["device_time_s"] for row in rows if row["valid"]]
    assert all(abs(b - a - 0.008) < 1e-9 for a, b in itertools.pairwise(times))


def test_a_capture_cut_off_keeps_what_it_had(tmp_path: Path) -> None:
    path = tmp_path / "c.bin"
    w = CaptureWriter(path, "x", 9600)
    chunks = [b"\x01\x02", b"\x03", b"\x04\x05\x06"]
    for i, c in enumerate(chunks):
        w.write(c, 1000 + i)
    w.close()
    assert [(c.data, c.arrival_ns) for c in read_capture(path)] == [(c, 1000 + i) for i, c in enumerate(chunks)]
    # power cut: the .bin lost its last 2 bytes after the sidecar line was written
    path.write_bytes(path.read_bytes()[:-2])
    assert [c.data for c in read_capture(path)] == [b"\x01\x02", b"\x03", b"\x04"]
    # a plain .bin without sidecar is one chunk without time
    sidecar_path(path).unlink()
    assert [(c.data, c.arrival_ns) for c in read_capture(path)] == [(b"\x01\x02\x03\x04", None)]


def test_errors_are_one_line(cli, tmp_path: Path) -> None:
    r = cli("decode", "xsens", tmp_path / "missing.bin")
    assert r.code == 1 and "does not exist" in r.err
    r = cli("capture", "imutwin://nobody-registered", "-o", tmp_path / "c.bin", "--seconds", "0.1")
    assert r.code == 1 and "no IMU twin registered" in r.err


def test_offline_stream_decodes_back_through_the_real_decoder(cli, tmp_path: Path) -> None:
    packets = imutwin.encode_imu_stream("xsens", imutwin.head_motion_source(seed=4), 1.0, 125.0)
    path = tmp_path / "sim.bin"
    path.write_bytes(b"".join(raw for _, raw in packets))
    r = cli("decode", "xsens", path, "--json")
    rows = [json.loads(line) for line in r.out.splitlines()]
    assert len(rows) == 125 and all(row["valid"] for row in rows)
    assert [row["device_time_s"] for row in rows] == [round(t / 1e9, 4) for t, _ in packets]


def test_decode_reads_the_raw_topic_of_a_recording(cli, tmp_path: Path) -> None:
    from headrig.bus import Envelope
    from headrig.messages import RawBytes
    from headrig.recorder import write_log

    packets = imutwin.encode_imu_stream("xsens", imutwin.static_source(), 0.4, 125.0)
    t0 = 1_760_000_000_000_000_000
    envs = [Envelope("/raw/imu", RawBytes(t0 + t, "imu", raw, i + 1), t0 + t) for i, (t, raw) in enumerate(packets)]
    envs.append(Envelope("/raw/imu/tx", RawBytes(t0, "imu", b"\xfa\xff\x30\x00\xd1", 1, "tx"), t0))
    path = write_log(tmp_path / "run.mcap", sorted(envs, key=lambda e: e.log_time_ns))
    r = cli("decode", "xsens", path, "--json")
    assert r.code == 0, r
    rows = [json.loads(line) for line in r.out.splitlines()]
    assert len(rows) == 50 and all(row["valid"] and row["message"] == "MTData2" for row in rows)
    assert {row["topic"] for row in rows} == {"/raw/imu"}  # each /raw topic is its own stream
    assert [row["arrival_ns"] for row in rows] == [t0 + t for t, _ in packets]
    r = cli("decode", "xsens", path, "--topic", "/raw/nope")
    assert r.code == 1 and "no topic '/raw/nope'" in r.err
