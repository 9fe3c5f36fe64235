"""Frame sources: everything that delivers stereo pairs to :class:`~headrig.drivers.stereo.device.StereoDevice`.

Two layers, so the simulated twin sits behind the same code as the real camera:

* a :class:`Camera` delivers single frames with a device timestamp (a V4L2 device through OpenCV
  ``CAP_V4L2``, a video file, a :class:`~headrig.drivers.stereo.twin.TwinCamera`);
* a :class:`FrameSource` turns cameras into pairs: :class:`SideBySideSource` (one double-width frame, split),
  :class:`TwoCameraSource` (two free-running cameras paired by nearest timestamp), or is a pair source in its
  own right (:class:`ImageSequenceSource` for folders and EuRoC ``mav0`` layouts).

To support another camera (the Videre IIDC head through libdc1394, an SDK camera), implement
:class:`Camera` (or :class:`FrameSource` if it delivers pairs) and pass it to the device; see docs/stereo.md.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from headrig.clock import monotonic_ns, now_ns
from headrig.errors import DeviceDisconnectedError, DeviceOpenError, ProtocolError

from .frames import CameraFrame, FramePairer, StereoCapture, pair_capture, split_side_by_side

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".pgm", ".ppm", ".bmp", ".tif", ".tiff")
VIDEO_SUFFIXES = (".avi", ".mp4", ".mkv", ".mov", ".webm", ".mjpg", ".mjpeg")


# --------------------------------------------------------------------------- interfaces


class Camera(ABC):
    """One image stream with per-frame device timestamps."""

    #: True when ``device_time_ns`` is already on the host UNIX clock (no clock model needed)
    device_clock_is_unix: bool = False
    #: True when :meth:`read` waits for frames in real time (a live camera); False for offline sources
    #: that deliver as fast as asked (then two of them are read in lockstep, not on threads)
    paced: bool = True
    finished: bool = False

    @abstractmethod
    def open(self) -> None:
        """Start streaming (raise :class:`~headrig.errors.DeviceOpenError`)."""

    @abstractmethod
    def read(self, timeout_s: float) -> CameraFrame | None:
        """The next frame, or None if none came within ``timeout_s`` (raise DeviceDisconnectedError)."""

    @abstractmethod
    def close(self) -> None:
        """Stop and release; must not raise."""

    def describe(self) -> list[tuple[str, str]]:
        """Key/values for /diagnostics (actual size, rate, format)."""
        return []


class FrameSource(ABC):
    """Delivers synchronised stereo pairs."""

    device_clock_is_unix: bool = False
    #: expected time between pairs, ns
    nominal_period_ns: int = 66_666_667

    @property
    def finished(self) -> bool:
        """True once a finite source (a folder, a file) has delivered everything."""
        return False

    @abstractmethod
    def open(self) -> None: ...

    @abstractmethod
    def read(self, timeout_s: float) -> StereoCapture | None: ...

    @abstractmethod
    def close(self) -> None: ...

    def describe(self) -> list[tuple[str, str]]:
        return []


# --------------------------------------------------------------------------- OpenCV cameras


def _open_target(url: str) -> int | str:
    """``"0"`` → index 0, ``/dev/video0`` and files stay paths."""
    return int(url) if url.isdigit() else url


class OpenCVCamera(Camera):
    """A V4L2 device (``cv2.CAP_V4L2``) or a video file (``cv2.CAP_FFMPEG``) through ``cv2.VideoCapture``.

    The frame time is OpenCV's ``CAP_PROP_POS_MSEC``: for V4L2 the kernel buffer timestamp (usually
    CLOCK_MONOTONIC, taken when the frame was captured), for a file the presentation time. When the backend
    returns no usable time (0, or not advancing) the host time at dequeue is used instead and counted
    (``timestamp_fallbacks``).
    """

    def __init__(self, url: str, width: int, height: int, fps: float, fourcc: str = "", exposure: float = -1.0,
                 backend: str = "v4l2", realtime: bool = True, loop: bool = False,
                 capture_factory: Callable[..., Any] | None = None) -> None:
        import cv2

        self.url = url
        self.width, self.height, self.fps = width, height, fps
        self.fourcc = fourcc
        self.exposure = exposure
        self.backend = backend
        self.realtime = realtime
        self.loop = loop
        self._factory = capture_factory or cv2.VideoCapture
        self._cap: Any = None
        self._seq = 0
        self._last_device_ns = -1
        self.timestamp_fallbacks = 0
        self.actual: dict[str, str] = {}
        self.finished = False
        # a video file's presentation times are put on the UNIX clock at open
        self.device_clock_is_unix = backend == "file"
        self.paced = backend == "v4l2" or realtime
        self._t0_unix = 0
        self._t0_mono = 0

    def open(self) -> None:
        import cv2

        if self.backend == "v4l2" and not self.url.isdigit() and not Path(self.url).exists():
            raise DeviceOpenError(f"V4L2 device {self.url} does not exist (is the camera plugged in? "
                                  "`v4l2-ctl --list-devices` lists them)")
        if self.backend == "file" and not Path(self.url).is_file():
            raise DeviceOpenError(f"video file {self.url} does not exist")
        api = cv2.CAP_V4L2 if self.backend == "v4l2" else cv2.CAP_FFMPEG
        cap = self._factory(_open_target(self.url), api)
        if not cap.isOpened():
            cap.release()
            hint = " (permissions? add the user to the 'video' group)" if self.backend == "v4l2" else ""
            raise DeviceOpenError(f"OpenCV cannot open {self.url} with {self.backend}{hint}")
        if self.backend == "v4l2":
            if self.fourcc:
                cap.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter.fourcc(*self.fourcc))
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.width)
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.height)
            cap.set(cv2.CAP_PROP_FPS, self.fps)
            cap.set(cv2.CAP_PROP_BUFFERSIZE, 2)  # a short queue keeps latency low; drops show as time gaps
            if self.exposure >= 0:
                cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, 1)  # V4L2 "manual mode"
                cap.set(cv2.CAP_PROP_EXPOSURE, self.exposure)
        fourcc_code = int(cap.get(cv2.CAP_PROP_FOURCC))
        self.actual = {
            "width": str(int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))),
            "height": str(int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))),
            "fps": f"{cap.get(cv2.CAP_PROP_FPS):.3f}",
            "fourcc": "".join(chr((fourcc_code >> (8 * i)) & 0xFF) for i in range(4)).strip("\x00"),
        }
        self._cap = cap
        self._seq = 0
        self._last_device_ns = -1
        self.finished = False
        self._t0_unix = now_ns()
        self._t0_mono = monotonic_ns()

    def read(self, timeout_s: float) -> CameraFrame | None:
        import cv2

        cap = self._cap
        if cap is None:
            raise DeviceDisconnectedError(f"{self.url}: camera is not open")
        if self.finished:
            time.sleep(min(timeout_s, 0.1))
            return None
        ok, image = cap.read()
        host = now_ns()
        if not ok or image is None:
            if self.backend == "file":
                if self.loop:
                    cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
                    self._t0_unix = self._last_device_ns + int(1e9 / max(self.fps, 1e-3))
                    self._t0_mono = monotonic_ns()
                    return None
                self.finished = True
                return None
            raise DeviceDisconnectedError(f"{self.url}: no frame from the camera (unplugged or stopped streaming)")
        pos_ms = float(cap.get(cv2.CAP_PROP_POS_MSEC))
        if self.backend == "file":
            device_ns = self._t0_unix + round(pos_ms * 1e6)
            if self.realtime:
                wait = (self._t0_mono + round(pos_ms * 1e6) - monotonic_ns()) / 1e9
                if wait > 0:
                    time.sleep(wait)
                host = now_ns()
        else:
            device_ns = round(pos_ms * 1e6)
        no_time = pos_ms < 0 or (pos_ms == 0 and (self.backend == "v4l2" or self._seq > 0))
        if no_time or device_ns <= self._last_device_ns:
            # no device time from this backend: fall back to the dequeue time on the same clock
            self.timestamp_fallbacks += 1
            device_ns = max(monotonic_ns() if not self.device_clock_is_unix else host, self._last_device_ns + 1)
        self._last_device_ns = device_ns
        self._seq += 1
        order = "mono" if image.ndim == 2 else "bgr"
        return CameraFrame(image, device_ns, host, self._seq, order)

    def close(self) -> None:
        if self._cap is not None:
            try:
                self._cap.release()
            finally:
                self._cap = None

    def describe(self) -> list[tuple[str, str]]:
        out = [(f"camera.{k}", v) for k, v in self.actual.items()]
        out.append(("camera.timestamp_fallbacks", str(self.timestamp_fallbacks)))
        return out


# --------------------------------------------------------------------------- pair sources from cameras


class SideBySideSource(FrameSource):
    """One camera whose frames hold both images side by side (hardware-synchronised UVC stereo)."""

    def __init__(self, camera: Camera, period_ns: int, swap: bool = False, expected_size: tuple[int, int] | None = None
                 ) -> None:
        self.camera = camera
        self.swap = swap
        self.nominal_period_ns = period_ns
        self.expected_size = expected_size
        self.device_clock_is_unix = camera.device_clock_is_unix

    @property
    def finished(self) -> bool:
        return self.camera.finished

    def open(self) -> None:
        self.camera.open()

    def read(self, timeout_s: float) -> StereoCapture | None:
        frame = self.camera.read(timeout_s)
        if frame is None:
            return None
        pair = split_side_by_side(frame, self.swap)
        if self.expected_size is not None and (pair.left.shape[1], pair.left.shape[0]) != self.expected_size:
            raise ProtocolError(
                f"side-by-side frame {frame.image.shape[1]}x{frame.image.shape[0]} splits into "
                f"{pair.left.shape[1]}x{pair.left.shape[0]} images, expected {self.expected_size[0]}x"
                f"{self.expected_size[1]} (set width/height to the camera's per-eye size)")
        return pair

    def close(self) -> None:
        self.camera.close()

    def describe(self) -> list[tuple[str, str]]:
        return [("layout", "side_by_side"), *self.camera.describe()]


class TwoCameraSource(FrameSource):
    """Two free-running cameras, each read on its own thread, paired by nearest device time.

    Both cameras' device clocks must be the same clock (true for V4L2 devices on one host: the kernel
    stamps buffers with CLOCK_MONOTONIC). Pairs further apart than ``max_offset_ns`` are not made.
    """

    def __init__(self, left: Camera, right: Camera, period_ns: int, max_offset_ns: int | None = None) -> None:
        self.left, self.right = left, right
        self.nominal_period_ns = period_ns
        self.pairer = FramePairer(max_offset_ns or period_ns // 2)
        self.device_clock_is_unix = left.device_clock_is_unix and right.device_clock_is_unix
        self._frames: queue.Queue[tuple[str, CameraFrame | BaseException]] = queue.Queue(maxsize=64)
        self._ready: deque[StereoCapture] = deque()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._last = {"left": -1, "right": -1}
        # live cameras each get a reader thread; offline ones are merged in time order on the caller's thread
        self.threaded = left.paced or right.paced

    @property
    def finished(self) -> bool:
        return (self.left.finished or self.right.finished) and not self._ready

    def open(self) -> None:
        self.left.open()
        try:
            self.right.open()
        except BaseException:
            self.left.close()
            raise
        self._stop.clear()
        self._frames = queue.Queue(maxsize=64)
        self._ready.clear()
        self.pairer = FramePairer(self.pairer.max_offset_ns, self.pairer.max_queue)
        self._last = {"left": -1, "right": -1}
        if not self.threaded:
            return
        self._threads = [threading.Thread(target=self._reader, args=(side, cam), daemon=True,
                                          name=f"stereo-{side}")
                         for side, cam in (("left", self.left), ("right", self.right))]
        for t in self._threads:
            t.start()

    def _reader(self, side: str, camera: Camera) -> None:
        while not self._stop.is_set():
            try:
                frame = camera.read(0.1)
            except BaseException as exc:  # handed to read() so the device loop sees the disconnect
                self._frames.put((side, exc))
                return
            if frame is None:
                if camera.finished:
                    return
                continue
            while not self._stop.is_set():
                try:
                    self._frames.put((side, frame), timeout=0.1)
                    break
                except queue.Full:
                    continue

    def read(self, timeout_s: float) -> StereoCapture | None:
        if not self.threaded:
            return self._read_lockstep(timeout_s)
        deadline = time.monotonic() + timeout_s
        while not self._ready:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            try:
                side, item = self._frames.get(timeout=remaining)
            except queue.Empty:
                return None
            if isinstance(item, BaseException):
                raise item
            for lf, rf in self.pairer.push(side, item):
                self._ready.append(pair_capture(lf, rf))
        return self._ready.popleft()

    def _read_lockstep(self, timeout_s: float) -> StereoCapture | None:
        while not self._ready:
            side = "left" if self._last["left"] <= self._last["right"] else "right"
            camera = self.left if side == "left" else self.right
            frame = camera.read(timeout_s)
            if frame is None:
                return None
            self._last[side] = frame.device_time_ns
            for lf, rf in self.pairer.push(side, frame):
                self._ready.append(pair_capture(lf, rf))
        return self._ready.popleft()

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2.0)
        self._threads = []
        self.left.close()
        self.right.close()

    def describe(self) -> list[tuple[str, str]]:
        s = self.pairer.stats()
        out = [("layout", "two_cameras"), ("pairing.pairs", str(s.pairs)),
               ("pairing.unmatched_left", str(s.unmatched_left)),
               ("pairing.unmatched_right", str(s.unmatched_right)),
               ("pairing.mean_offset_ms", f"{s.mean_offset_ns / 1e6:.3f}"),
               ("pairing.max_abs_offset_ms", f"{s.max_abs_offset_ns / 1e6:.3f}"),
               ("pairing.max_offset_ms", f"{self.pairer.max_offset_ns / 1e6:.3f}")]
        out += [(f"left.{k}", v) for k, v in self.left.describe()]
        out += [(f"right.{k}", v) for k, v in self.right.describe()]
        return out


# --------------------------------------------------------------------------- image sequences


def _read_image(path: Path) -> np.ndarray:
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ProtocolError(f"{path}: not a readable image")
    if image.ndim == 3 and image.shape[2] == 4:
        image = cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    if image.dtype != np.uint8:
        raise ProtocolError(f"{path}: expected 8-bit images, found {image.dtype}")
    return image


def _euroc_rows(csv_path: Path) -> dict[int, str]:
    rows: dict[int, str] = {}
    for lineno, line in enumerate(csv_path.read_text().splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = [p.strip() for p in line.split(",")]
        try:
            rows[int(parts[0])] = parts[1] if len(parts) > 1 else f"{parts[0]}.png"
        except (ValueError, IndexError) as exc:
            raise DeviceOpenError(f"{csv_path}:{lineno}: expected 'timestamp_ns,filename', found {line!r}") from exc
    return rows


def sequence_layout(root: Path) -> tuple[str, Path, Path]:
    """(``euroc`` | ``folders``, left dir, right dir) of an image-sequence folder."""
    for base in (root, root / "mav0"):
        if (base / "cam0" / "data").is_dir() and (base / "cam1" / "data").is_dir():
            return "euroc", base / "cam0", base / "cam1"
    for a, b in (("left", "right"), ("image_left", "image_right"), ("image_0", "image_1"), ("cam0", "cam1")):
        if (root / a).is_dir() and (root / b).is_dir():
            return "folders", root / a, root / b
    raise DeviceOpenError(f"{root}: not a stereo image sequence (expected mav0/cam0/data + mav0/cam1/data, "
                          "or left/ + right/ folders)")


class ImageSequenceSource(FrameSource):
    """Stereo pairs from image files: an EuRoC/ASL ``mav0`` folder or ``left/`` + ``right/`` folders.

    EuRoC: ``cam0/data.csv`` and ``cam1/data.csv`` give the nanosecond stamps; images pair by equal stamp and
    rows without an image file are skipped (counted in ``missing``). Folders: files pair by name; a name that
    is an integer is its stamp in ns, otherwise stamps are ``index × period``. Stamps are the files' own
    (``device_clock_is_unix``). ``realtime`` paces delivery at the recorded rate; ``loop`` starts over at the
    end, shifting the stamps so time keeps increasing.
    """

    device_clock_is_unix = True

    def __init__(self, root: str | Path, period_ns: int, realtime: bool = False, loop: bool = False) -> None:
        self.root = Path(root)
        self.nominal_period_ns = period_ns
        self.realtime = realtime
        self.loop = loop
        self.items: list[tuple[int, Path, Path]] = []
        self.missing = 0
        self.layout = ""
        self._index = 0
        self._done = False
        self._loop_offset = 0
        self._t0_mono = 0
        self._t0_stamp = 0
        self._scan()

    def _scan(self) -> None:
        if not self.root.is_dir():
            raise DeviceOpenError(f"image sequence folder {self.root} does not exist")
        self.layout, left_dir, right_dir = sequence_layout(self.root)
        items: list[tuple[int, Path, Path]] = []
        if self.layout == "euroc":
            lrows = _euroc_rows(left_dir / "data.csv") if (left_dir / "data.csv").is_file() else None
            rrows = _euroc_rows(right_dir / "data.csv") if (right_dir / "data.csv").is_file() else None
            if lrows is None or rrows is None:
                lrows = {int(p.stem): p.name for p in (left_dir / "data").iterdir() if p.stem.isdigit()}
                rrows = {int(p.stem): p.name for p in (right_dir / "data").iterdir() if p.stem.isdigit()}
            for stamp in sorted(set(lrows) | set(rrows)):
                lp = left_dir / "data" / lrows[stamp] if stamp in lrows else None
                rp = right_dir / "data" / rrows[stamp] if stamp in rrows else None
                if lp is None or rp is None or not lp.is_file() or not rp.is_file():
                    self.missing += 1
                    continue
                items.append((stamp, lp, rp))
        else:
            lfiles = {p.stem: p for p in left_dir.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES}
            rfiles = {p.stem: p for p in right_dir.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES}
            names = sorted(set(lfiles) | set(rfiles), key=lambda s: (len(s), s) if s.isdigit() else (0, s))
            numeric = all(n.isdigit() for n in names)
            for i, name in enumerate(names):
                if name not in lfiles or name not in rfiles:
                    self.missing += 1
                    continue
                stamp = int(name) if numeric else i * self.nominal_period_ns
                items.append((stamp, lfiles[name], rfiles[name]))
            items.sort(key=lambda it: it[0])
        if not items:
            raise DeviceOpenError(f"{self.root}: no stereo pairs found ({self.missing} unpaired files)")
        self.items = items

    @property
    def finished(self) -> bool:
        return self._done

    def open(self) -> None:
        self._index = 0
        self._done = False
        self._loop_offset = 0
        self._t0_mono = monotonic_ns()
        self._t0_stamp = self.items[0][0]

    def read(self, timeout_s: float) -> StereoCapture | None:
        if self._done:
            time.sleep(min(timeout_s, 0.1))
            return None
        if self._index >= len(self.items):
            if not self.loop:
                self._done = True
                return None
            span = self.items[-1][0] - self.items[0][0] + self.nominal_period_ns
            self._loop_offset += span
            self._index = 0
        stamp, lp, rp = self.items[self._index]
        stamp += self._loop_offset
        if self.realtime:
            due = self._t0_mono + (stamp - self._t0_stamp)
            wait = (due - monotonic_ns()) / 1e9
            if wait > timeout_s:
                time.sleep(timeout_s)
                return None
            if wait > 0:
                time.sleep(wait)
        self._index += 1
        left, right = _read_image(lp), _read_image(rp)
        if left.shape != right.shape:
            raise ProtocolError(f"{lp.name}: left {left.shape} and right {right.shape} images differ in size")
        order = "mono" if left.ndim == 2 else "bgr"
        return StereoCapture(left, right, stamp, now_ns(), self._index, order, 0)

    def close(self) -> None:
        pass

    def describe(self) -> list[tuple[str, str]]:
        return [("layout", f"sequence ({self.layout})"), ("sequence.pairs", str(len(self.items))),
                ("sequence.missing", str(self.missing)), ("sequence.position", str(self._index))]


__all__ = [
    "IMAGE_SUFFIXES",
    "VIDEO_SUFFIXES",
    "Camera",
    "FrameSource",
    "ImageSequenceSource",
    "OpenCVCamera",
    "SideBySideSource",
    "TwoCameraSource",
    "sequence_layout",
]
