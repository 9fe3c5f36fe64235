"""The rig daemon: devices → bus → recorder, live stages, modeling, diagnostics, live view.

Start-up order: salvage leftover ``.active`` files of a crashed run, start the recorder, the live stages and
the modeling session, then the devices (so nothing a device says is missed). Stop (SIGINT/SIGTERM, the
duration, or a recording error) goes the other way: devices first, then the consumers drain, then the
recorder closes, renames and indexes its file. One failing device never stops the others.
"""

from __future__ import annotations

import logging
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from headrig import registry
from headrig.bus import Bus, DropPolicy
from headrig.clock import now_ns
from headrig.config import RigConfig
from headrig.device import Device
from headrig.errors import RecordingError
from headrig.fusion.transforms import quat_from_rpy_deg
from headrig.messages import (
    DIAG_OK,
    DIAG_WARN,
    Diagnostics,
    DiagnosticStatus,
    FrameTransform,
    TransformBatch,
)
from headrig.pipeline import BusStage
from headrig.recorder import Attachment, Recorder
from headrig.salvage import salvage_active_files

log = logging.getLogger(__name__)


def static_transforms(rig: RigConfig, stamp_ns: int) -> TransformBatch:
    """``/tf_static`` from the rig config's device extrinsics (head → each device frame)."""
    tfs = []
    for dev in rig.devices:
        if not dev.enabled:
            continue
        ex = dev.extrinsics
        tfs.append(FrameTransform(stamp_ns, ex.parent, dev.frame_id or dev.name,
                                  tuple(v / 1000.0 for v in ex.translation_mm),  # type: ignore[arg-type]
                                  quat_from_rpy_deg(ex.rpy_deg)))
    return TransformBatch(tuple(tfs), static=True)


@dataclass
class DaemonResult:
    files: list[Path] = field(default_factory=list)
    salvaged: list[Any] = field(default_factory=list)
    error: RecordingError | None = None
    models: list[Any] = field(default_factory=list)


class Daemon:
    """Everything ``headrig run`` starts, with a clean :meth:`stop`."""

    def __init__(self, rig: RigConfig, record: bool = True, live: bool = False,
                 config_text: bytes | None = None, extra_attachments: list[Attachment] | None = None,
                 metadata: dict[str, dict[str, str]] | None = None) -> None:
        self.rig = rig
        self.bus = Bus()
        # images are big and only the freshest matter live; IMU/laser/remote should never be dropped first
        self.bus.set_policy("/stereo*", DropPolicy.DROP_OLDEST)
        self.bus.set_policy("/depth*", DropPolicy.DROP_OLDEST)
        self.devices: list[Device] = []
        for dev_cfg in rig.devices:
            if dev_cfg.enabled:
                cls = registry.device_class(dev_cfg.kind)
                self.devices.append(cls(dev_cfg, self.bus))
        self.record = record
        self.live = live
        self.recorder: Recorder | None = None
        self.stages: list[BusStage] = []
        self.session: Any = None
        self.live_server: Any = None
        self.stop_event = threading.Event()
        self.result = DaemonResult()
        attachments = list(extra_attachments or [])
        if config_text is not None:
            attachments.append(Attachment(Path(rig.source).name or "rig.toml", "application/toml", config_text))
        for device in self.devices:
            for att in getattr(device, "attachments", lambda: [])():
                attachments.append(att if isinstance(att, Attachment) else Attachment(*att))
        self._attachments = attachments
        self._metadata = metadata or {}
        self._diag_thread: threading.Thread | None = None

    # ------------------------------------------------------------------ lifecycle

    def _static_messages(self) -> list[tuple[str, Any]]:
        out: list[tuple[str, Any]] = [("/tf_static", static_transforms(self.rig, now_ns()))]
        for device in self.devices:
            out.extend(device.static_messages())
        return out

    def start(self) -> Daemon:
        self.result.salvaged = salvage_active_files(self.rig.recorder.output_dir)
        for report in self.result.salvaged:
            log.warning("salvaged a recording left by an earlier run: %s", report.describe())
        if self.record and self.rig.recorder.enabled:
            self.recorder = Recorder(self.bus, self.rig.recorder, rig_name=self.rig.name,
                                     static_messages=self._static_messages, attachments=self._attachments,
                                     metadata=self._metadata)
            self.recorder.on_error = self._on_recording_error
            self.recorder.start()
        for name in registry.names(registry.LIVE_STAGES):
            factory = registry.lookup(registry.LIVE_STAGES, name, "live stage")
            made = factory(self.rig)
            if made is not None:
                stage, types = made
                bind = getattr(stage, "bind_daemon", None)
                if callable(bind):  # e.g. the mode manager's record_toggle / snapshot buttons
                    bind(self)
                self.stages.append(BusStage(self.bus, stage, types=types).start())
        from headrig.modeling import ModelingSession

        self.session = ModelingSession(bus=self.bus)
        self.stages.append(BusStage(self.bus, _SessionStage(self.session), maxsize=512).start())
        if self.live:
            from headrig.live import LiveServer

            self.live_server = LiveServer(self.bus, self.rig.live.host, self.rig.live.port,
                                          self.rig.live.topics, name=self.rig.name).start()
        # latched messages go on the bus once at start (live view, modelers); the recorder repeats them per part
        for topic, message in self._static_messages():
            self.bus.publish(topic, message)
        for device in self.devices:
            device.start()
        self._diag_thread = threading.Thread(target=self._diagnostics_loop, name="diagnostics", daemon=True)
        self._diag_thread.start()
        return self

    def _on_recording_error(self, exc: RecordingError) -> None:
        self.result.error = exc
        self.stop_event.set()

    def run(self, duration_s: float | None = None, install_signals: bool = True) -> DaemonResult:
        """Start, wait for SIGINT/SIGTERM (or ``duration_s``, or a recording error), stop cleanly."""
        if install_signals:
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, lambda *_: self.stop_event.set())
        self.start()
        try:
            self.stop_event.wait(duration_s)
        finally:
            self.stop()
        return self.result

    def stop(self) -> DaemonResult:
        for device in self.devices:
            device.stop()
        self.stop_event.set()
        if self._diag_thread is not None:
            self._diag_thread.join(5)
            self._publish_diagnostics()
        for stage in self.stages:
            stage.stop()
        if self.session is not None:
            self.result.models = list(self.session.outputs)
        if self.live_server is not None:
            self.live_server.stop()
        if self.recorder is not None:
            self.result.files = self.recorder.stop()
            self.result.error = self.result.error or self.recorder.error
        return self.result

    # ------------------------------------------------------------------ health

    def diagnostics(self) -> Diagnostics:
        statuses = [d.diagnostic_status() for d in self.devices]
        if self.recorder is not None:
            statuses.append(self.recorder.diagnostic_status())
        for sub in self.bus.subscriptions():
            drops = sub.total_drops()
            values = (("queue", str(sub.pending())), ("capacity", str(sub.maxsize)),
                      ("delivered", str(sub.delivered)), ("drops", str(drops)),
                      *((f"drops.{t}", str(n)) for t, n in sorted(sub.drops.items())))
            statuses.append(DiagnosticStatus(
                f"headrig/consumer/{sub.name}", DIAG_WARN if drops else DIAG_OK,
                f"{drops} dropped (consumer too slow)" if drops else "keeping up", sub.name, values))
        return Diagnostics(now_ns(), tuple(statuses))

    def _publish_diagnostics(self) -> None:
        self.bus.publish("/diagnostics", self.diagnostics())

    def _diagnostics_loop(self) -> None:
        period = max(0.05, self.rig.diagnostics_period_s)
        next_t = time.monotonic() + period
        while not self.stop_event.wait(max(0.0, next_t - time.monotonic())):
            next_t += period
            self._publish_diagnostics()


class _SessionStage:
    """The modeling session as a live stage (it ignores its own outputs)."""

    name = "modeling"

    def __init__(self, session: Any) -> None:
        self.session = session

    def handle(self, envelope: Any, emit: Any) -> None:
        if envelope.topic.startswith("/models/"):
            return
        self.session.handle(envelope, emit)

    def close(self, emit: Any) -> None:
        self.session.close(emit)
