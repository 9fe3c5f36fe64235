"""Stereo camera driver: frame sources (side-by-side UVC, two UVC cameras, image sequences, twin), pairing,
timestamps and drops, camera_info. See docs/stereo.md."""

from .device import StereoDevice, StereoOptions
from .frames import CameraFrame, DropCounter, FramePairer, StereoCapture, split_side_by_side
from .sources import Camera, FrameSource, ImageSequenceSource, OpenCVCamera, SideBySideSource, TwoCameraSource
from .twin import PatternRenderer, TwinCamera, register_twin, unregister_twin

__all__ = [
    "Camera",
    "CameraFrame",
    "DropCounter",
    "FramePairer",
    "FrameSource",
    "ImageSequenceSource",
    "OpenCVCamera",
    "PatternRenderer",
    "SideBySideSource",
    "StereoCapture",
    "StereoDevice",
    "StereoOptions",
    "TwinCamera",
    "TwoCameraSource",
    "register_twin",
    "split_side_by_side",
    "unregister_twin",
]
