"""headrig decode evdev on recorded input-event bytes."""

from __future__ import annotations

import json
from pathlib import Path

from headrig.drivers.remote import protocol
from headrig.drivers.remote.twin import encode_key_script


def test_decode_evdev_json(cli, tmp_path: Path) -> None:
    packets = encode_key_script([(0, "KEY_VOLUMEUP", 1), (90_000_000, "KEY_VOLUMEUP", 0)], t0_ns=5 * 10**9)
    path = tmp_path / "remote.bin"
    path.write_bytes(b"\x00\x11" + b"".join(raw for _, raw in packets))
    r = cli("decode", "evdev", path, "--json")
    assert r.code == 0, r
    rows = [json.loads(line) for line in r.out.splitlines()]
    keys = [row for row in rows if row.get("type") == "EV_KEY"]
    assert [(k["name"], k["value"], k["time_s"]) for k in keys] == [("KEY_VOLUMEUP", 1, 5.0),
                                                                   ("KEY_VOLUMEUP", 0, 5.09)]
    assert all(row["valid"] for row in rows) and len(rows) == 6
    assert rows[0]["offset"] == 2


def test_decode_evdev32(cli, tmp_path: Path) -> None:
    events = protocol.key_packet(7_000_000_000, 28, 1)
    path = tmp_path / "r32.bin"
    path.write_bytes(protocol.encode_events(events, "32"))
    r = cli("decode", "evdev32", path)
    assert r.code == 0 and "KEY_ENTER" in r.out
