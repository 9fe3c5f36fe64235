"""The mode manager: remote presses switch modes at their own times, live on the bus and from an MCAP replay;
record_toggle and snapshot buttons; the snapshot ring buffer."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from headrig.bus import Bus, Envelope
from headrig.config import ModesConfig, parse_rig
from headrig.errors import ConfigError
from headrig.messages import FrameTransform, ImuSample, LogRecord, ModeChange, RemoteEvent, TransformBatch
from headrig.modes import ModeHooks, ModeManager, live_stage
from headrig.pipeline import BusStage, Pipeline
from headrig.recorder import write_log
from headrig.replay import LogReader, Replay, read_log
from headrig.snapshot import SnapshotBuffer

T0 = 1_750_000_000_000_000_000
S = 1_000_000_000
BUTTONS = {"KEY_VOLUMEUP": "room", "KEY_ENTER": "table", "BTN_A": "door", "KEY_PAGEDOWN": "record_toggle",
           "KEY_B": "snapshot", "KEY_ESC": "idle"}
NAMES = ("KEY_VOLUMEUP", "KEY_ENTER", "BTN_SOUTH", "KEY_PAGEDOWN", "KEY_B", "KEY_ESC")
CODES = (115, 28, 0x130, 109, 48, 1)


def press_events(presses: list[tuple[float, str]]) -> list[Envelope]:
    """Press + release 80 ms later for each (seconds, key), as the remote driver publishes them."""
    out = []
    state = [0] * len(NAMES)
    seq = 0
    for t_s, key in presses:
        i = NAMES.index(key)
        for dt, value in ((0, 1), (80_000_000, 0)):
            state[i] = value
            seq += 1
            stamp = T0 + round(t_s * S) + dt
            ev = RemoteEvent(stamp, CODES[i], key, value, seq, "remote", NAMES, tuple(state), CODES)
            out.append(Envelope("/remote/joy", ev, stamp + 2_000_000))  # arrives 2 ms after the kernel stamp
    return out


def imu_stream(seconds: float, rate: float = 125.0) -> list[Envelope]:
    out = []
    for k in range(int(seconds * rate)):
        t = T0 + round(k * S / rate)
        out.append(Envelope("/imu/data", ImuSample(t, "imu", (0.0, 0.0, 9.81), (0.0, 0.0, 0.0), k), t + 1_000_000))
    return out


PRESSES = [(1.0, "KEY_VOLUMEUP"), (2.5, "KEY_VOLUMEUP"), (3.0, "KEY_ENTER"), (3.03, "KEY_ENTER"),
           (4.0, "BTN_SOUTH"), (5.0, "KEY_ESC"), (5.5, "KEY_PAGEDOWN"), (6.0, "KEY_B")]
EXPECTED = [(1.0, "room", "idle"), (2.5, "idle", "room"), (3.0, "table", "idle"), (4.0, "door", "table"),
            (5.0, "idle", "door")]


def session_log() -> list[Envelope]:
    return sorted(imu_stream(7.0) + press_events(PRESSES), key=lambda e: e.log_time_ns)


def check_changes(changes: list[ModeChange]) -> None:
    got = [((c.stamp_ns - T0) / S, c.mode, c.previous_mode) for c in changes]
    assert got == [(pytest.approx(t, abs=1e-9), m, p) for t, m, p in EXPECTED]


def test_presses_switch_modes_at_the_press_times_in_a_pipeline() -> None:
    toggles, snaps, hook_changes = [], [], []
    manager = ModeManager(ModesConfig(buttons=BUTTONS, debounce_ms=50.0),
                          ModeHooks(on_mode_change=hook_changes.append,
                                    on_record_toggle=lambda t: toggles.append(t) or True,
                                    on_snapshot=lambda t: snaps.append(t) or "snap.mcap"))
    out: list[Envelope] = []
    pipeline = Pipeline([manager], out.append)
    for env in session_log():
        pipeline.push(env)
    changes = [e.message for e in out if e.topic == "/headrig/mode"]
    check_changes(changes)
    assert hook_changes == changes
    assert manager.debounced == 1  # the 30 ms double press of KEY_ENTER
    assert toggles == [T0 + round(5.5 * S)] and snaps == [T0 + 6 * S]
    logs = [e.message.message for e in out if isinstance(e.message, LogRecord)]
    assert "recording on (KEY_PAGEDOWN)" in logs and "snapshot writing snap.mcap (KEY_B)" in logs
    # each switch sits in the log next to the press that caused it
    mode_envs = [e for e in out if e.topic == "/headrig/mode"]
    assert [e.log_time_ns - e.message.stamp_ns for e in mode_envs] == [2_000_000] * 5


def test_the_same_switches_from_the_bus() -> None:
    bus = Bus(backpressure=True)
    manager = ModeManager(ModesConfig(buttons=BUTTONS))
    stage = BusStage(bus, manager, types=(RemoteEvent,)).start()
    sub = bus.subscribe("modes-out", "/headrig/mode")
    for env in session_log():
        bus.publish_envelope(env)
    stage.consumer.subscription.wait_empty(5.0)
    stage.stop()
    changes = []
    while (e := sub.get(timeout=0.5)) is not None:
        changes.append(e.message)
    check_changes(changes)


def test_the_same_switches_from_an_mcap_replay(tmp_path: Path) -> None:
    path = write_log(tmp_path / "session.mcap", session_log())
    # the recording holds the presses as sensor_msgs/Joy; replay decodes them back into RemoteEvents
    assert LogReader(path).topics()["/remote/joy"] == "sensor_msgs/msg/Joy"
    manager = ModeManager(ModesConfig(buttons=BUTTONS))
    out: list[Envelope] = []
    pipeline = Pipeline([manager], out.append)
    Replay(pipeline.push, path).run()
    check_changes([e.message for e in out if e.topic == "/headrig/mode"])
    # and recording the derived stream keeps the switches: a second replay reads them back
    path2 = write_log(tmp_path / "derived.mcap", sorted(out, key=lambda e: e.log_time_ns))
    recorded = [e.message for e in read_log(path2, ["/headrig/mode"])]
    assert [m.mode for m in recorded] == [m for _, m, _ in EXPECTED]


def test_foreign_joy_buttons_match_by_name() -> None:
    manager = ModeManager(ModesConfig(buttons={"BUTTON_2": "box"}))
    out: list[Envelope] = []
    ev = RemoteEvent(T0, -1, "BUTTON_2", 1, 0, "joy", ("BUTTON_0", "BUTTON_1", "BUTTON_2"), (0, 0, 1))
    manager.handle(Envelope("/joy", ev, T0), out.append)
    assert [e.message.mode for e in out] == ["box"]


def test_bad_button_maps_are_refused() -> None:
    with pytest.raises(ConfigError, match="expected a mode"):
        ModeManager(ModesConfig(buttons={"KEY_A": "dance"}))


def test_live_stage_factory() -> None:
    rig = parse_rig({"modes": {"buttons": {"KEY_ENTER": "room"}}})
    made = live_stage(rig)
    assert made is not None and made[1] == (RemoteEvent,) and made[0].snapshot is None
    rig = parse_rig({"modes": {"buttons": {"KEY_ENTER": "snapshot"}}, "recorder": {"snapshot_duration_s": 3.0}})
    made = live_stage(rig)
    assert made is not None and made[1] is None and made[0].snapshot is not None
    assert live_stage(parse_rig({})) is None


# --------------------------------------------------------------------------- snapshot ring buffer


def test_ring_buffer_keeps_the_last_n_seconds_and_latched_messages() -> None:
    buf = SnapshotBuffer(2.0)
    tf = TransformBatch((FrameTransform(T0, "head", "imu"),), static=True)
    buf.add(Envelope("/tf_static", tf, T0))
    for env in imu_stream(10.0):
        buf.add(env)
    envs = buf.envelopes()
    assert envs[0].topic == "/tf_static"  # kept although 10 s old
    imu = [e for e in envs if e.topic == "/imu/data"]
    span = (imu[-1].log_time_ns - imu[0].log_time_ns) / S
    assert span == pytest.approx(2.0, abs=0.01)
    assert imu[-1].message.seq == 1249
    assert buf.stats().covered_s == pytest.approx(2.0, abs=0.01)


def test_ring_buffer_memory_cap_shortens_the_window() -> None:
    buf = SnapshotBuffer(30.0, max_bytes=5 * 640 * 480)
    for k in range(20):
        img = np.zeros((480, 640), np.uint8)
        from headrig.messages import Image

        buf.add(Envelope("/camera", Image(T0 + k * S // 15, "cam", img), T0 + k * S // 15))
    st = buf.stats()
    assert st.messages <= 5 and st.bytes <= 5 * 640 * 480 and st.evicted_for_memory >= 15


def test_snapshot_dump_is_its_own_mcap_with_the_window(tmp_path: Path) -> None:
    buf = SnapshotBuffer(1.5)
    for env in session_log():
        buf.add(env)
    done = []
    thread = buf.dump_in_background(tmp_path / "snap.mcap", None, lambda result, s: done.append(result))
    thread.join(10)
    assert done and done[0] == tmp_path / "snap.mcap" and not (tmp_path / "snap.mcap.active").exists()
    back = list(read_log(tmp_path / "snap.mcap"))
    imu = [e for e in back if e.topic == "/imu/data"]
    assert (imu[-1].log_time_ns - imu[0].log_time_ns) / S == pytest.approx(1.5, abs=0.01)
    assert imu[-1].message.seq == len(imu_stream(7.0)) - 1
    reader = LogReader(tmp_path / "snap.mcap")
    assert "snapshot" in reader.metadata()


def test_daemon_with_a_simulated_remote_switches_records_and_snapshots(tmp_path: Path) -> None:
    from headrig.daemon import Daemon

    rig = parse_rig({
        "rig": {"name": "modes-test", "diagnostics_period_s": 0.5},
        "device": [
            {"name": "imu", "kind": "imu", "url": "imutwin://?protocol=xsens&source=head",
             "options": {"protocol": "xsens", "configure": False}},
            {"name": "remote", "kind": "remote",
             "url": "evtwin://?script=KEY_VOLUMEUP@0.4,KEY_B@0.9,KEY_VOLUMEUP@1.2"},
        ],
        "recorder": {"output_dir": str(tmp_path / "rec"), "snapshot_duration_s": 0.5, "flush_interval_s": 0.2},
        "modes": {"buttons": {"KEY_VOLUMEUP": "room", "KEY_B": "snapshot"}},
    })
    daemon = Daemon(rig)
    result = daemon.run(duration_s=1.8, install_signals=False)
    manager = next(s.stage for s in daemon.stages if isinstance(s.stage, ModeManager))
    assert [c.mode for c in manager.history] == ["room", "idle"]
    # the mode switches are in the recording, at the presses' kernel times
    files = [f for f in result.files if "snapshot" not in f.name]
    modes = [e.message for f in files for e in read_log(f, ["/headrig/mode"])]
    assert [m.mode for m in modes] == ["room", "idle"]
    presses = [e.message for f in files for e in read_log(f, ["/remote/joy"]) if e.message.value == 1]
    assert [p.stamp_ns for p in presses if p.key_name == "KEY_VOLUMEUP"] == [m.stamp_ns for m in modes]
    # the snapshot button wrote the last 0.5 s to its own file
    deadline = time.monotonic() + 10
    writer = manager.hooks.on_snapshot
    while not getattr(writer, "written", None) and time.monotonic() < deadline:
        time.sleep(0.05)
    (snap,) = writer.written  # type: ignore[union-attr]
    imu = [e for e in read_log(snap, ["/imu/data"])]
    assert len(imu) > 30
    assert (imu[-1].log_time_ns - imu[0].log_time_ns) / S <= 0.51


def test_headrig_replay_derives_modes_from_remote_presses(cli, tmp_path: Path) -> None:
    log_path = write_log(tmp_path / "foreign.mcap", session_log())
    rig = tmp_path / "rig.toml"
    rig.write_text('[modes]\nbuttons = { KEY_VOLUMEUP = "room", KEY_ENTER = "table", BTN_A = "door", '
                   'KEY_ESC = "idle" }\n')
    out = tmp_path / "out.mcap"
    r = cli("replay", log_path, "--modes-from-remote", rig, "--record", out, "--no-progress")
    assert r.code == 0, r
    modes = [e.message for e in read_log(out, ["/headrig/mode"])]
    assert [m.mode for m in modes] == [m for _, m, _ in EXPECTED]
