"""The stereo device end to end: twin (side-by-side and two cameras), EuRoC and folder sequences, a video
file, camera_info, attachments, config errors."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from headrig.bus import Bus
from headrig.calibration_io import save_calibration
from headrig.clock import now_ns
from headrig.config import parse_rig
from headrig.drivers.stereo.device import LEFT_INFO_TOPIC, RIGHT_INFO_TOPIC, STEREO_TOPIC, StereoDevice
from headrig.drivers.stereo.sources import OpenCVCamera, SideBySideSource
from headrig.drivers.stereo.twin import PatternRenderer, TwinCamera, register_twin, unregister_twin
from headrig.errors import ConfigError, DeviceDisconnectedError, DeviceOpenError
from headrig.fusion.calibration import StereoCalibration
from headrig.messages import DIAG_WARN, CameraInfo, StereoFramePair, TransformBatch
from headrig.registry import device_class


def make_device(url: str, options: dict[str, Any] | None = None, source: Any = None,
                calibration: Any = None) -> tuple[StereoDevice, Any]:
    rig = parse_rig({"device": [{"name": "stereo", "kind": "stereo", "url": url, "frame_id": "camera_left",
                                 "options": options or {}}]})
    bus = Bus()
    sub = bus.subscribe("test", None, None, 100_000)
    cls = device_class("stereo")
    assert cls is StereoDevice
    return StereoDevice(rig.devices[0], bus, source=source, calibration=calibration), sub


def poll_until(dev: StereoDevice, sub: Any, pairs: int, limit: int = 2000) -> dict[str, list[Any]]:
    """Drive the device loop by hand (deterministic), collecting messages per topic."""
    dev.open()
    got: dict[str, list[Any]] = {}
    try:
        for _ in range(limit):
            dev.poll()
            while (env := sub.get(timeout=0)) is not None:
                got.setdefault(env.topic, []).append(env.message)
            if len(got.get(STEREO_TOPIC, [])) >= pairs or dev.finished:
                break
    finally:
        dev.close()
    return got


# --------------------------------------------------------------------------- twin


def test_side_by_side_twin_with_scripted_drops() -> None:
    renderer = PatternRenderer(320, 240, 81.2, 0.09, seed=3)
    start = 1_700_000_000_000_000_000
    camera = TwinCamera(renderer, 30.0, "side_by_side", realtime=False, drop_frames=(3, 7, 8, 40), start_ns=start)
    source = SideBySideSource(camera, round(1e9 / 30), False, (320, 240))
    dev, sub = make_device("twin://pattern", {"width": 320, "height": 240, "fps": 30.0}, source=source,
                           calibration=renderer.calibration)
    got = poll_until(dev, sub, 60)
    pairs: list[StereoFramePair] = got[STEREO_TOPIC]
    assert len(pairs) == 60
    # slots 3, 7, 8 and 40 never came: the pairs after them say so
    slots = [round((p.stamp_ns - start) / (1e9 / 30)) for p in pairs]
    assert slots[:8] == [0, 1, 2, 4, 5, 6, 9, 10]
    assert [p.dropped_before for p in pairs][:8] == [0, 0, 0, 1, 0, 0, 2, 0]
    assert sum(p.dropped_before for p in pairs) == 4 == dev.drops.dropped
    assert [p.seq for p in pairs] == list(range(1, 61))
    first = pairs[0]
    assert first.encoding == "rgb8" and first.left.shape == (240, 320, 3)
    assert first.left_frame_id == "camera_left" and first.right_frame_id == "camera_right"
    left, right = renderer(start)
    assert np.array_equal(first.left, left) and np.array_equal(first.right, right)
    # camera_info with the first pair, then once a second of stamps, with the twin's exact model
    infos: list[CameraInfo] = got[LEFT_INFO_TOPIC]
    assert len(infos) == len(got[RIGHT_INFO_TOPIC]) == 3  # 0 s, 1 s, 2 s of a 2.1 s stream
    assert infos[0].stamp_ns == first.stamp_ns
    assert infos[0].k == tuple(renderer.calibration.left.k.ravel())
    assert dev.calibration_status.startswith("given")


def test_two_camera_twin_pairs_jittered_free_running_cameras() -> None:
    dev, sub = make_device("twin://pattern", {"layout": "two_cameras", "fps": 15.0, "realtime": False,
                                              "width": 320, "height": 240,
                                              "jitter_ms": 4.0, "drop_probability": 0.1, "seed": 5})
    got = poll_until(dev, sub, 80)
    pairs: list[StereoFramePair] = got[STEREO_TOPIC]
    assert len(pairs) == 80
    stamps = np.array([p.stamp_ns for p in pairs])
    assert np.all(np.diff(stamps) > 0)
    # every dropped slot on either camera shows up as a gap the pairs report
    slot_gaps = np.round(np.diff(stamps) / (1e9 / 15)).astype(int) - 1
    assert [p.dropped_before for p in pairs[1:]] == slot_gaps.tolist()
    assert sum(slot_gaps) > 5
    diag = dict(dev.diagnostic_status().values)
    assert float(diag["pairing.max_abs_offset_ms"]) <= 1e3 / 15 / 2


def test_registered_twin_serves_its_frames_and_calibration() -> None:
    calls = []

    def scene(t_ns: int) -> tuple[np.ndarray, np.ndarray]:
        calls.append(t_ns)
        value = len(calls) % 250
        return np.full((240, 320, 3), value, np.uint8), np.full((240, 320, 3), value + 1, np.uint8)

    register_twin("unit_test_scene", scene)
    try:
        dev, sub = make_device("twin://unit_test_scene", {"width": 320, "height": 240, "realtime": False})
        got = poll_until(dev, sub, 5)
    finally:
        unregister_twin("unit_test_scene")
    pairs = got[STEREO_TOPIC]
    assert [int(p.left[0, 0, 0]) for p in pairs] == [1, 2, 3, 4, 5]
    assert int(pairs[0].right[0, 0, 0]) == 2
    assert dev.calibration is None and dev.diagnostic_status().level == DIAG_WARN
    assert got[LEFT_INFO_TOPIC][0].k == (0.0,) * 9  # uncalibrated, as ROS says it


def test_realtime_twin_on_its_thread_is_stamped_on_the_host_clock() -> None:
    dev, sub = make_device("twin://pattern", {"width": 320, "height": 240, "fps": 30.0})
    dev.start()
    try:
        deadline = time.monotonic() + 5
        pairs = []
        while len(pairs) < 10 and time.monotonic() < deadline:
            env = sub.get(timeout=0.5)
            if env is not None and env.topic == STEREO_TOPIC:
                pairs.append((env.message, env.log_time_ns))
    finally:
        dev.stop()
    assert len(pairs) == 10
    for pair, log_time in pairs:
        # stamp = capture time mapped onto the UNIX clock; it precedes the arrival, by little
        assert 0 <= log_time - pair.stamp_ns < 200_000_000
        assert abs(pair.stamp_ns - now_ns()) < 10_000_000_000
    assert dev.clock.model is not None
    assert dev.state == "stopped"


# --------------------------------------------------------------------------- sequences and files


def test_euroc_sequence_pairs_and_timestamps(euroc_root: Path) -> None:
    dev, sub = make_device(str(euroc_root), {"realtime": False, "calibration": str(euroc_root / "mav0")})
    got = poll_until(dev, sub, 1000)
    pairs: list[StereoFramePair] = got[STEREO_TOPIC]
    rows = [line.split(",")[0] for line in (euroc_root / "mav0/cam0/data.csv").read_text().splitlines()
            if line and not line.startswith("#")]
    assert len(pairs) == 95 == len(rows)
    assert [p.stamp_ns for p in pairs] == [int(r) for r in rows]
    assert all(p.device_time_ns == p.stamp_ns for p in pairs)
    gaps_ms = np.diff([p.stamp_ns for p in pairs]) / 1e6
    assert np.all(np.abs(gaps_ms - 50.0) < 1.0)  # 20 Hz, none lost
    assert sum(p.dropped_before for p in pairs) == 0
    assert pairs[0].encoding == "mono8" and pairs[0].left.shape == (480, 752)
    first = euroc_root / "mav0/cam0/data" / f"{rows[0]}.png"
    assert np.array_equal(pairs[0].left, cv2.imread(str(first), cv2.IMREAD_GRAYSCALE))
    diag = dict(dev.diagnostic_status().values)
    assert diag["sequence.missing"] == "4"  # cam1/data.csv lists 4 rows without an image
    # the calibration travels with the recording
    names = [name for name, _media, _data in dev.attachments()]
    assert names == ["calibration/stereo/cam0/sensor.yaml", "calibration/stereo/cam1/sensor.yaml"]
    assert dev.attachments()[0][2] == (euroc_root / "mav0/cam0/sensor.yaml").read_bytes()
    static = dict(dev.static_messages())
    assert static[LEFT_INFO_TOPIC].k[0] == 458.654
    tf: TransformBatch = static["/tf_static"]
    assert tf.static and {t.child_frame for t in tf.transforms} == {"camera_right", "camera_left_rect"}
    right_tf = next(t for t in tf.transforms if t.child_frame == "camera_right")
    assert right_tf.translation_m[0] == pytest.approx(0.11, abs=0.001)


def test_folder_sequence_with_named_and_numbered_files(tmp_path: Path) -> None:
    renderer = PatternRenderer(160, 120, 81.2, 0.09)
    for sub_name in ("left", "right"):
        (tmp_path / "named" / sub_name).mkdir(parents=True)
        (tmp_path / "numbered" / sub_name).mkdir(parents=True)
    for i in range(6):
        left, right = renderer(i * 100_000_000)
        for folder, name in (("named", f"frame_{i:03d}"), ("numbered", str(5_000_000_000 + i * 100_000_000))):
            cv2.imwrite(str(tmp_path / folder / "left" / f"{name}.png"), cv2.cvtColor(left, cv2.COLOR_RGB2BGR))
            if not (folder == "numbered" and i == 2):  # one right image missing
                cv2.imwrite(str(tmp_path / folder / "right" / f"{name}.png"), cv2.cvtColor(right, cv2.COLOR_RGB2BGR))
    dev, sub = make_device(str(tmp_path / "named"), {"realtime": False, "fps": 10.0})
    pairs = poll_until(dev, sub, 100)[STEREO_TOPIC]
    assert [p.stamp_ns for p in pairs] == [i * 100_000_000 for i in range(6)]
    assert np.array_equal(pairs[1].left, renderer(100_000_000)[0])
    dev, sub = make_device(str(tmp_path / "numbered"), {"realtime": False, "fps": 10.0})
    pairs = poll_until(dev, sub, 100)[STEREO_TOPIC]
    assert [p.stamp_ns - 5_000_000_000 for p in pairs] == [0, 100_000_000, 300_000_000, 400_000_000, 500_000_000]
    assert [p.dropped_before for p in pairs] == [0, 0, 1, 0, 0]
    # rebased: the first pair is "now", the spacing is the files'
    before = now_ns()
    dev, sub = make_device(str(tmp_path / "numbered"), {"realtime": False, "fps": 10.0, "rebase_time": True})
    rebased = poll_until(dev, sub, 100)[STEREO_TOPIC]
    assert before <= rebased[0].stamp_ns <= now_ns()
    assert np.array_equal(np.diff([p.stamp_ns for p in rebased]), np.diff([p.stamp_ns for p in pairs]))
    assert rebased[0].device_time_ns == 5_000_000_000


def test_side_by_side_video_file(tmp_path: Path) -> None:
    renderer = PatternRenderer(320, 240, 81.2, 0.09, seed=1)
    path = tmp_path / "sbs.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 15.0, (640, 240))
    assert writer.isOpened()
    frames = [renderer(i * 66_666_667) for i in range(12)]
    for left, right in frames:
        writer.write(cv2.cvtColor(np.hstack([left, right]), cv2.COLOR_RGB2BGR))
    writer.release()
    dev, sub = make_device(str(path), {"width": 320, "height": 240, "fps": 15.0, "realtime": False})
    pairs = poll_until(dev, sub, 100)[STEREO_TOPIC]
    assert len(pairs) == 12
    gaps = np.diff([p.stamp_ns for p in pairs]) / 1e6
    assert np.all(np.abs(gaps - 1e3 / 15) < 1.0)
    for pair, (left, right) in zip(pairs, frames):
        assert np.mean(np.abs(pair.left.astype(int) - left)) < 8  # MJPEG is lossy
        assert np.mean(np.abs(pair.right.astype(int) - right)) < 8


def test_calibration_at_another_resolution_is_scaled(tmp_path: Path) -> None:
    calib = StereoCalibration.nominal(640, 480, 81.2, 0.09)
    path = save_calibration(calib, tmp_path / "stereo.yaml", "opencv")[0]
    dev, sub = make_device("twin://pattern", {"width": 320, "height": 240, "realtime": False,
                                              "calibration": str(path)})
    got = poll_until(dev, sub, 2)
    info: CameraInfo = got[LEFT_INFO_TOPIC][0]
    assert (info.width, info.height) == (320, 240)
    assert info.k[0] == pytest.approx(calib.left.fx / 2)
    assert dev.attachments()[0][0] == "calibration/stereo/stereo.yaml"
    assert dev.attachments()[0][2] == path.read_bytes()


# --------------------------------------------------------------------------- errors


@pytest.mark.parametrize("entry, message", [
    ({"url": ""}, "needs a url"),
    ({"url": "/dev/video0", "options": {"layout": "two_cameras"}}, "right_url"),
    ({"url": "/dev/video0", "options": {"colour": True}}, "unknown key 'colour'"),
    ({"url": "/dev/video0", "options": {"pixel_format": "MJPEG"}}, "FOURCC"),
    ({"url": "/dev/video0", "options": {"fps": 0.0}}, "fps"),
])
def test_config_errors_name_the_problem(entry: dict[str, Any], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_rig({"device": [{"name": "stereo", "kind": "stereo", **entry}]})


def test_bad_calibration_file_is_a_config_error(tmp_path: Path) -> None:
    (tmp_path / "broken.yaml").write_text("camera_matrix: [1, 2\n")
    with pytest.raises(ConfigError, match=r"broken\.yaml"):
        make_device("twin://pattern", {"calibration": str(tmp_path / "broken.yaml")})


def test_missing_v4l2_device_is_a_clear_open_error() -> None:
    dev, _sub = make_device("/dev/video_headrig_missing", {})
    with pytest.raises(DeviceOpenError, match="does not exist"):
        dev.open()
    assert dev.calibration_status == "uncalibrated"


class ScriptedCapture:
    """Plays the part of cv2.VideoCapture for the wrapper's own logic (timestamps, fallbacks, unplug)."""

    def __init__(self, target: Any, api: int, times_ms: list[float]) -> None:
        self.times_ms = times_ms
        self.i = -1
        self.props: dict[int, float] = {cv2.CAP_PROP_FRAME_WIDTH: 1280, cv2.CAP_PROP_FRAME_HEIGHT: 480,
                                        cv2.CAP_PROP_FPS: 15.0, cv2.CAP_PROP_FOURCC: float(
                                            cv2.VideoWriter_fourcc(*"MJPG"))}
        self.api = api

    def isOpened(self) -> bool:
        return True

    def set(self, prop: int, value: float) -> bool:
        self.props[prop] = value
        return True

    def get(self, prop: int) -> float:
        if prop == cv2.CAP_PROP_POS_MSEC:
            return self.times_ms[self.i]
        return self.props.get(prop, 0.0)

    def read(self) -> tuple[bool, np.ndarray | None]:
        self.i += 1
        if self.i >= len(self.times_ms):
            return False, None
        return True, np.full((480, 1280, 3), self.i, np.uint8)

    def release(self) -> None:
        pass


def test_opencv_camera_uses_buffer_times_and_falls_back_when_there_are_none() -> None:
    # V4L2 buffer times are CLOCK_MONOTONIC, the clock of the host-time fallback too
    base_ms = round(time.monotonic() * 1000.0) + 1000.0
    times = [base_ms, base_ms + 66.667, 0.0, base_ms + 200.0]
    cam = OpenCVCamera("0", 1280, 480, 15.0, "MJPG", capture_factory=lambda t, a: ScriptedCapture(t, a, times))
    cam.open()
    assert cam.actual == {"width": "1280", "height": "480", "fps": "15.000", "fourcc": "MJPG"}
    f1, f2, f3, f4 = (cam.read(0.1) for _ in range(4))
    assert f1 is not None and f2 is not None and f3 is not None and f4 is not None
    assert f1.device_time_ns == round(base_ms * 1e6) and f2.device_time_ns == round((base_ms + 66.667) * 1e6)
    assert f3.device_time_ns > f2.device_time_ns and cam.timestamp_fallbacks == 1
    assert f4.order == "bgr" and f4.seq == 4
    with pytest.raises(DeviceDisconnectedError, match="no frame"):
        cam.read(0.1)
