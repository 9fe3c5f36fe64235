"""The ``depth`` device kind: a simulated depth camera behind the real driver, and a clear error where the
OpenNI2 backend is missing."""

from __future__ import annotations

import itertools
import time

import numpy as np
import pytest

from headrig.bus import Bus
from headrig.config import DeviceConfig
from headrig.drivers.depth.device import DepthDevice
from headrig.drivers.depth.openni import OpenNI2Camera, openni2_available
from headrig.drivers.depth.twin import PatternDepthSource, TwinDepthCamera, register_twin, unregister_twin
from headrig.errors import ConfigError, DeviceOpenError
from headrig.messages import CameraInfo, DepthImage
from headrig.registry import validate_device_options


def _device(url: str, **options: object) -> tuple[DepthDevice, object]:
    bus = Bus()
    sub = bus.subscribe("test", ["/depth/image", "/depth/camera_info"], maxsize=1000)
    cfg = DeviceConfig(name="depth", kind="depth", url=url, frame_id="camera_depth", options=options)
    return DepthDevice(cfg, bus), sub


def test_twin_depth_camera_streams_images_and_camera_info():
    dev, sub = _device("twin://pattern", width=320, height=240, fps=30.0)
    dev.start()
    time.sleep(1.2)
    dev.stop()
    got = []
    while (env := sub.get(timeout=0.01)) is not None:
        got.append(env)
    images = [e for e in got if e.topic == "/depth/image"]
    infos = [e.message for e in got if e.topic == "/depth/camera_info"]
    assert 25 <= len(images) <= 45
    first = images[0].message
    assert isinstance(first, DepthImage) and first.depth.shape == (240, 320) and first.encoding == "16UC1"
    assert set(np.unique(first.depth)) <= {1200, 2500}  # the box at 1.2 m in front of the wall at 2.5 m
    assert infos and isinstance(infos[0], CameraInfo) and infos[0].width == 320 and infos[0].k[0] > 0
    stamps = np.array([e.message.stamp_ns for e in images])
    assert np.all(np.diff(stamps) > 0)
    assert all(e.message.stamp_ns <= e.log_time_ns for e in images)
    assert [e.message.seq for e in images] == list(range(1, len(images) + 1))
    assert dev.static_messages()[0][0] == "/depth/camera_info"


def test_a_slow_host_loses_frames_and_the_driver_counts_them():
    cam = TwinDepthCamera(PatternDepthSource(64, 48), fps=100.0, realtime=True)
    cam.open()
    indices = []
    for _ in range(6):
        frame = cam.read(0.1)
        assert frame is not None
        indices.append(frame[3])
        time.sleep(0.035)  # the host takes 3.5 frame periods per frame
    assert cam.dropped >= 6 and all(b - a >= 2 for a, b in itertools.pairwise(indices))


def test_registered_twin_source_serves_its_frames():
    src = PatternDepthSource(80, 60)
    register_twin("unit", src)
    try:
        dev, _sub = _device("twin://unit", width=80, height=60, realtime=False)
        dev.open()
        frame = dev.camera.read(0.1)
        assert frame is not None and frame[0].shape == (60, 80)
        dev.close()
    finally:
        unregister_twin("unit")
    with pytest.raises(ConfigError, match="no depth twin named 'unit'"):
        _device("twin://unit")


def test_openni2_needs_the_backend_and_says_so():
    ok, why = openni2_available()
    if ok:
        pytest.skip("this OpenCV has the OpenNI2 backend; the missing-backend error cannot be shown")
    assert "OpenNI2" in why and "WITH_OPENNI2" in why
    with pytest.raises(DeviceOpenError, match="OpenNI2"):
        OpenNI2Camera(0).open()


def test_config_checks():
    good = DeviceConfig(name="d", kind="depth", url="openni2://1")
    validate_device_options(good, "rig")
    with pytest.raises(ConfigError, match="openni2://"):
        validate_device_options(DeviceConfig(name="d", kind="depth", url="/dev/video3"), "rig")
    with pytest.raises(ConfigError, match="fps"):
        validate_device_options(DeviceConfig(name="d", kind="depth", url="twin://pattern", options={"fps": 0}), "rig")
