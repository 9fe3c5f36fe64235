"""The rig's devices in virtual time: each sensor model feeds its device twin, whose bytes are read by a host
that does what the live driver does, so a simulated recording holds exactly what a real one would.

Per device kind:

* **URG** (:class:`SimUrg`): a :class:`~headrig.drivers.urg.twin.UrgTwin` driven with explicit times
  (its 24-bit millisecond clock with offset and drift, its motor phase, processing delay and USB link
  model), fed by the scene's :class:`~headrig.sim.laser.UrgRangeSource`. The host brings it up as
  :class:`~headrig.drivers.urg.driver.UrgDevice` does (QT / SCIP2.0 / VV / PP / II / TM burst / BM / MD),
  decodes the stream with :class:`~headrig.drivers.urg.protocol.StreamDecoder`, maps the counters to host
  time with :class:`~headrig.drivers.urg.timing.UrgClock` and builds each scan with
  :func:`~headrig.drivers.urg.protocol.laser_scan_from_reply`.
* **IMU** (:class:`SimImu`): an :class:`~headrig.drivers.imu.twin.ImuTwin` (Xsens MTData2 or Witmotion
  frames) configured with the driver's commands, sampling the scene's :class:`~headrig.sim.imu.ImuSource` on
  its own drifting clock; decoded by :class:`~headrig.drivers.imu.device.ImuDecoder` and stamped through an
  :class:`~headrig.clock.OffsetDriftEstimator` as the driver does.
* **remote** (:class:`SimRemote`): a :class:`~headrig.drivers.remote.twin.RemoteTwin` producing
  ``input_event`` records on the kernel's monotonic clock; decoded, tracked and debounced like
  :class:`~headrig.drivers.remote.device.RemoteDevice`; the real :class:`~headrig.modes.ModeManager` turns
  the presses into ``/headrig/mode``.
* **stereo** (:class:`SimStereo`): no byte protocol; frames on a monotonic device clock, drop detection by
  :class:`~headrig.drivers.stereo.frames.DropCounter`, stamps and camera_info as
  :class:`~headrig.drivers.stereo.device.StereoDevice` publishes them.
* **depth** (:class:`SimDepth`): as :class:`~headrig.drivers.depth.device.DepthDevice`, switched on only in
  the scene's ``[sensors.depth] enabled_modes`` (rendering it is the costliest sensor).

Every bytes-speaking device also writes ``/raw/<device>`` (received bytes, stamped with their arrival) and
``/raw/<device>/tx`` (what the host sent), so the log decodes again with ``headrig decode``.

Each ``stream()`` yields ``(log_time_ns, order, topic, message)`` in log-time order.
"""

from __future__ import annotations

import math
from collections.abc import Generator, Iterator
from typing import Any

import numpy as np

from headrig.clock import OffsetDriftEstimator
from headrig.config import DeviceConfig, ModesConfig, dataclass_from_table
from headrig.messages import (
    CameraInfo,
    DepthImage,
    ImuSample,
    LaserScan,
    MagneticField,
    RawBytes,
    RemoteEvent,
    StereoFramePair,
    TimeSync,
)

Out = tuple[int, int, str, Any]
Gen = Generator[Out, None, Any]

#: what the host needs between reading a reply and sending the next command
HOST_TURNAROUND_NS = 150_000


def one_sided_latency_ns(rng: np.random.Generator, mean_ms: float, jitter_ms: float) -> int:
    """Transport latency: never below a floor, with a one-sided (half-normal) tail."""
    extra = abs(rng.normal(0.0, jitter_ms))
    return round(max(mean_ms - jitter_ms, 0.2) * 1e6 + extra * 1e6)


class _Raw:
    """``/raw/<device>`` and ``/raw/<device>/tx`` with the device's own sequence counter (as
    :meth:`headrig.device.Device.emit_raw`)."""

    def __init__(self, device: str, order: int, enabled: bool = True) -> None:
        self.device = device
        self.order = order
        self.enabled = enabled
        self.seq = 0

    def __call__(self, data: bytes, log_time_ns: int, direction: str = "rx") -> Iterator[Out]:
        if not data or not self.enabled:
            return
        self.seq += 1
        topic = f"/raw/{self.device}" if direction == "rx" else f"/raw/{self.device}/tx"
        yield (log_time_ns, self.order, topic, RawBytes(log_time_ns, self.device, bytes(data), self.seq, direction))


# --------------------------------------------------------------------------- URG


class SimUrg:
    """One URG in virtual time (see the module docstring). ``source`` is the twin's range source
    (``t_ns`` = host time of step 0)."""

    def __init__(self, config: DeviceConfig, source: Any, laser_model: Any, timing: Any, rng: np.random.Generator,
                 t_start_ns: int, t_end_ns: int, default_serial: str, order: int) -> None:
        from headrig.drivers.urg.clocksim import LinkModel
        from headrig.drivers.urg.driver import UrgOptions, default_topic
        from headrig.drivers.urg.twin import UrgTwin

        self.config = config
        self.name = config.name
        self.frame_id = config.frame_id or config.name
        self.options: UrgOptions = dataclass_from_table(UrgOptions, config.options, f"device {config.name!r}")
        self.topic = self.options.topic or default_topic(self.name)
        self.t_start_ns, self.t_end_ns = t_start_ns, t_end_ns
        self.order = order
        self.now = t_start_ns
        drift_ppm = float(rng.normal(0.0, laser_model.clock_drift_sigma_ppm))
        # the sensor has been on for a while: its counter is anywhere, possibly close to its wrap
        counter_start = int(rng.integers(0, 1 << 24))
        # scene timing: latency floor = the firmware's processing after the last step, jitter = the USB tail
        jitter_ns = timing.laser_jitter_ms * 1e6
        link = LinkModel(tail_mean_ns=int(max(jitter_ns - 500_000, 50_000)), spike_probability=0.01,
                         spike_max_ns=int(max(10 * jitter_ns, 2e6)))
        self.twin = UrgTwin(source, serial=self.options.serial or default_serial, drift_ppm=drift_ppm,
                            counter_start_ms=counter_start, processing_ns=int(max(timing.laser_latency_ms
                                                                                 - timing.laser_jitter_ms,
                                                                                 0.2) * 1e6),
                            link=link, seed=int(rng.integers(1 << 31)), record=False, clock=lambda: self.now)
        self.drift_ppm = drift_ppm
        self.raw = _Raw(self.name, order, self.options.record_raw)
        self.scans: list[LaserScan] = []
        self.counters: dict[str, int] = {"scans": 0, "rejected_scans": 0, "tm_syncs": 0}
        self.clock: Any = None
        self.geometry: Any = None

    # ------------------------------------------------------------------ host side

    def _transact(self, command: bytes, decoder: Any) -> Generator[Out, None, tuple[Any, int, int]]:
        echo = command.rstrip(b"\r\n").decode("ascii")
        self.now += HOST_TURNAROUND_NS
        sent = self.now
        yield from self.raw(command, sent, "tx")
        self.twin.write(self.conn, command, sent)
        deadline = sent + int(self.options.reply_timeout_s * 1e9)
        while True:
            t = self.twin.next_event_ns(self.conn, self.now)
            if t is None or t > deadline:
                raise RuntimeError(f"simulated URG {self.name}: no answer to {echo!r} (a simulator bug)")
            self.now = max(self.now, t)
            data = self.twin.read(self.conn, 1 << 16, self.now)
            if not data:
                continue
            yield from self.raw(data, self.now)
            for reply in decoder.feed(data):
                if reply.echo.text == echo:
                    return reply, sent, self.now

    def stream(self) -> Iterator[Out]:
        from headrig.drivers.urg.protocol import (
            Geometry,
            ScanRequest,
            StreamDecoder,
            cmd_bm,
            cmd_ii,
            cmd_pp,
            cmd_qt,
            cmd_scip2,
            cmd_tm,
            cmd_vv,
            laser_scan_from_reply,
        )
        from headrig.drivers.urg.timing import MS_NS, TmExchange, UrgClock, nominal_delivery_latency_ns

        opts = self.options
        decoder = StreamDecoder()
        self.conn = self.twin.connect(self.now)
        qt, _, _ = yield from self._transact(cmd_qt(), decoder)
        if qt.scip1:
            yield from self._transact(cmd_scip2(), decoder)
            yield from self._transact(cmd_qt(), decoder)
        yield from self._transact(cmd_vv(), decoder)
        pp, _, _ = yield from self._transact(cmd_pp(), decoder)
        geometry = Geometry.from_pp_fields(dict(pp.fields or {}))
        self.geometry = geometry
        yield from self._transact(cmd_ii(), decoder)
        first = opts.first_step if opts.first_step >= 0 else geometry.amin
        last = opts.last_step if opts.last_step >= 0 else geometry.amax
        request = ScanRequest("MD" if opts.encoding == 3 else "MS", first, last, opts.cluster, opts.skip, 0)
        reply_bytes = request.n_values * request.width
        reply_bytes += -(-reply_bytes // 64) * 2 + 30
        nominal = nominal_delivery_latency_ns(last, geometry.step_period_ns, reply_bytes)
        clock = UrgClock(nominal, window=opts.clock_window,
                         scan_period_ms=geometry.scan_period_ns * (opts.skip + 1) / MS_NS)
        self.clock = clock
        sync_topic = f"/time_sync/{self.name}"
        if opts.time_sync_exchanges:
            yield from self._transact(cmd_tm(0), decoder)
            pairs = []
            for _ in range(opts.time_sync_exchanges):
                reply, sent, arrival = yield from self._transact(cmd_tm(1), decoder)
                if reply.valid and reply.timestamp_ms is not None and reply.status == "00":
                    pairs.append(TmExchange(sent, reply.timestamp_ms, arrival))
            yield from self._transact(cmd_tm(2), decoder)
            if pairs:
                clock.add_tm(pairs)
                self.counters["tm_syncs"] += 1
                if opts.publish_time_sync:
                    for p in pairs:
                        mid = (p.host_send_ns + p.host_recv_ns) // 2
                        yield (p.host_recv_ns, self.order, sync_topic,
                               TimeSync(mid, p.device_ms * MS_NS, f"{self.name}:tm"))
        yield from self._transact(cmd_bm(), decoder)
        yield from self._transact(request.encode(), decoder)
        seq = 0
        while True:
            t = self.twin.next_event_ns(self.conn, self.now)
            if t is None or t > self.t_end_ns:
                break
            self.now = max(self.now, t)
            data = self.twin.read(self.conn, 1 << 16, self.now)
            if not data:
                continue
            arrival = self.now
            yield from self.raw(data, arrival)
            for reply in decoder.feed(data):
                if reply.command not in ("MD", "MS") or reply.status != "99":
                    continue
                if not reply.valid or reply.scan is None or not reply.scan.same_scan_as(request):
                    self.counters["rejected_scans"] += 1
                    continue
                step0 = clock.observe_scan(reply.timestamp_ms, arrival)
                seq += 1
                scan = laser_scan_from_reply(reply, step0, self.frame_id, seq, geometry)
                self.counters["scans"] += 1
                yield (arrival, self.order, self.topic, scan)
                if opts.publish_time_sync:
                    yield (arrival, self.order, sync_topic,
                           TimeSync(arrival, clock.last_counter_ms * MS_NS, f"{self.name}:scan"))
        # the daemon stops the device: QT switches the laser off
        yield from self.raw(cmd_qt(), max(self.now, self.t_end_ns), "tx")


# --------------------------------------------------------------------------- IMU


class SimImu:
    """The IMU twin in virtual time (see the module docstring). ``source(t_session_s)`` is the scene's
    :meth:`~headrig.sim.imu.ImuSource.sample` (called in time order)."""

    def __init__(self, config: DeviceConfig, source: Any, imu_model: Any, timing: Any, rng: np.random.Generator,
                 t0_ns: int, t_start_ns: int, t_end_ns: int, order: int) -> None:
        from headrig.drivers.imu import xsens
        from headrig.drivers.imu.device import ImuOptions
        from headrig.drivers.imu.twin import ImuTwin

        self.config = config
        self.name = config.name
        self.frame_id = config.frame_id or config.name
        self.options: ImuOptions = dataclass_from_table(ImuOptions, config.options, f"device {config.name!r}")
        self.source = source
        self.timing = timing
        self.rng = rng
        self.t0_ns, self.t_start_ns, self.t_end_ns = t0_ns, t_start_ns, t_end_ns
        self.order = order
        self.drift = float(rng.normal(0.0, imu_model.clock_drift_sigma_ppm)) * 1e-6
        opts = self.options
        self.twin = ImuTwin(opts.protocol if opts.protocol != "nec_tokin_a3u9s" else "xsens", opts.rate_hz,
                            source=self._device_sample, xsens_uT_per_au=opts.xsens_mag_uT_per_au,
                            witmotion_uT_per_lsb=opts.witmotion_mag_uT_per_lsb,
                            packet_counter_start=int(rng.integers(0, xsens.PACKET_COUNTER_MODULUS)),
                            sample_time_fine_start=int(rng.integers(0, 1 << 31)), measuring=not opts.configure)
        self.raw = _Raw(self.name, order)
        # host time at which the device clock read 0 for the stream (set when measurement starts)
        self._device_zero_host_ns = t_start_ns
        self._last = 0

    def _session_time(self, t_dev_ns: int) -> float:
        return (self._device_zero_host_ns + t_dev_ns / (1.0 + self.drift) - self.t0_ns) / 1e9

    def _device_sample(self, t_dev_ns: int) -> tuple[Any, Any, Any]:
        return self.source(self._session_time(t_dev_ns))

    def _arrival(self, at_ns: int) -> int:
        t = self.timing
        arrival = max(at_ns + one_sided_latency_ns(self.rng, t.imu_latency_ms, t.imu_jitter_ms), self._last + 1)
        self._last = arrival
        return arrival

    def stream(self) -> Iterator[Out]:
        from headrig.drivers.imu import witmotion, xsens
        from headrig.drivers.imu.device import ImuDecoder

        opts = self.options
        twin = self.twin
        self._last = 0
        self._clock = OffsetDriftEstimator(window=opts.clock_window, refit_every=25)
        self._floor = 0
        self._last_sync = -(1 << 62)
        # the twin's port clock is the host's monotonic clock; any fixed origin will do
        mono = self.t_start_ns
        twin.open(mono)
        commands: list[bytes] = []
        if opts.configure:
            if opts.protocol == "xsens":
                items = xsens.imu_output_configuration(round(opts.rate_hz), with_mag=opts.with_magnetometer)
                commands = [xsens.GOTO_CONFIG, xsens.set_output_configuration(items), xsens.GOTO_MEASUREMENT]
            else:
                commands = witmotion.configure_commands(opts.rate_hz, opts.with_magnetometer)
        zero = mono if twin.measuring else None
        pending = bytearray()
        for n, command in enumerate(commands):
            # the driver waits for each Xsens acknowledgement; Witmotion writes are 10 ms apart, unanswered
            mono += 2_000_000 if opts.protocol == "xsens" else 10_000_000
            yield from self.raw(command, mono, "tx")
            twin.receive(command, mono)
            if zero is None and twin.measuring:
                zero = self._device_zero_host_ns = mono
            data = twin.bytes_until(mono)
            if opts.protocol == "xsens" and n < len(commands) - 1:
                yield from self.raw(data, self._arrival(mono))
            else:
                pending += data
        pending += twin.bytes_until(mono)
        # device time 0 = the first sample after measurement started (the twin's clock)
        self._device_zero_host_ns = mono if zero is None else zero
        next_index = math.floor((mono - self._device_zero_host_ns) / 1e9 * twin.rate_hz) + 1 if twin.measuring else 0
        decoder = ImuDecoder(opts.protocol, opts.rate_hz, opts.xsens_mag_uT_per_au, opts.witmotion_mag_uT_per_lsb)
        arrival = self._arrival(mono)
        yield from self.raw(bytes(pending), arrival)
        if not (opts.configure and opts.protocol == "xsens"):
            # the Xsens driver reads the last acknowledgement (and the first sample with it) while
            # configuring and then starts a fresh decoder; Witmotion bytes wait in the port and are decoded
            yield from self._publish(decoder, bytes(pending), arrival)
        index = next_index
        prefetch = getattr(self.source, "__self__", None)
        while True:
            if prefetch is not None and (index - next_index) % 256 == 0:
                # the truth of the next samples in one vectorised pass
                prefetch.prefetch([self._session_time(twin.device_time_ns(i)) for i in range(index, index + 256)])
            t_dev = twin.device_time_ns(index)
            acquired = self._device_zero_host_ns + round(t_dev / (1.0 + self.drift))
            if acquired > self.t_end_ns:
                break
            data = twin.sample_bytes(index)
            index += 1
            arrival = self._arrival(acquired)
            yield from self.raw(data, arrival)
            yield from self._publish(decoder, data, arrival)

    def _publish(self, decoder: Any, data: bytes, arrival_ns: int) -> Iterator[Out]:
        opts = self.options
        clock = self._clock
        decoder.take_errors()
        for r in decoder.feed(data):
            if r.device_time_ns is not None:
                clock.add(r.device_time_ns, arrival_ns)
                stamp = min(clock.to_host_ns(r.device_time_ns), arrival_ns)
            else:
                stamp = arrival_ns
            stamp = max(stamp, self._floor)
            self._floor = stamp
            yield (arrival_ns, self.order, f"{opts.topic}/data", ImuSample(
                stamp_ns=stamp, frame_id=self.frame_id, accel_mps2=r.accel_mps2, gyro_radps=r.gyro_radps,
                seq=r.seq, device_time_ns=r.device_time_ns, orientation_xyzw=r.orientation_xyzw))
            if r.mag_uT is not None and opts.with_magnetometer:
                yield (arrival_ns, self.order, f"{opts.topic}/mag", MagneticField(
                    stamp_ns=stamp, frame_id=self.frame_id, mag_uT=r.mag_uT, seq=r.seq,
                    device_time_ns=r.device_time_ns))
            if r.device_time_ns is not None and arrival_ns - self._last_sync >= opts.time_sync_period_s * 1e9:
                self._last_sync = arrival_ns
                yield (arrival_ns, self.order, f"/time_sync/{self.name}",
                       TimeSync(arrival_ns, r.device_time_ns, self.name))


# --------------------------------------------------------------------------- remote


def remote_keys(buttons: dict[str, str]) -> tuple[str, ...]:
    """The keys a simulated remote has: every key the rig maps, in key-code order."""
    from headrig.drivers.remote.protocol import key_code

    return tuple(sorted(dict.fromkeys(buttons), key=key_code))


class SimRemote:
    """The remote twin in virtual time, read like the remote driver, with the mode manager after it."""

    def __init__(self, config: DeviceConfig, presses: list[tuple[int, str, int]], keys: tuple[str, ...],
                 modes: ModesConfig, timing: Any, rng: np.random.Generator, mono_offset_ns: int, order: int,
                 where: str = "rig") -> None:
        from headrig.drivers.remote.device import RemoteOptions
        from headrig.drivers.remote.twin import RemoteTwin

        self.config = config
        self.name = config.name
        self.options: RemoteOptions = dataclass_from_table(RemoteOptions, config.options, f"device {config.name!r}")
        self.presses = sorted(presses)
        self.twin = RemoteTwin(keys=keys, layout=self.options.layout)
        self.modes = modes
        self.timing = timing
        self.rng = rng
        #: host UNIX time − monotonic time (the kernel stamps events on CLOCK_MONOTONIC)
        self.mono_offset_ns = mono_offset_ns
        self.order = order
        self.where = where
        self.raw = _Raw(self.name, order)

    def stream(self) -> Iterator[Out]:
        from headrig.bus import Envelope
        from headrig.drivers.remote import protocol
        from headrig.modes import ModeManager

        opts = self.options
        twin = self.twin
        twin.open(0)
        decoder = protocol.InputEventDecoder(opts.layout)
        tracker = protocol.KeyTracker()
        debouncer = protocol.KeyDebouncer(int(opts.debounce_ms * 1e6))
        codes = twin.key_codes
        names = tuple(protocol.key_name(c) for c in codes)
        manager = ModeManager(self.modes, where=f"{self.where}: [modes]") if self.modes.buttons else None
        seq = 0
        last = 0
        for t_ns, key, value in self.presses:
            mono = t_ns - self.mono_offset_ns
            twin.push(mono, key, value)
            data = twin.bytes_until(mono)
            arrival = max(t_ns + one_sided_latency_ns(self.rng, self.timing.remote_latency_ms,
                                                      self.timing.remote_jitter_ms), last + 1)
            last = arrival
            yield from self.raw(data, arrival)
            offset = self.mono_offset_ns
            for decoded in decoder.feed(data):
                if not decoded.valid or decoded.event is None:
                    continue
                for change in tracker.add(decoded.event):
                    if change.code not in codes or not debouncer.accept(change):
                        continue
                    seq += 1
                    event = RemoteEvent(
                        stamp_ns=change.time_ns + offset, key_code=change.code, key_name=change.name,
                        value=change.value, seq=seq, device=self.name, button_names=names,
                        buttons=tuple(1 if c in tracker.state else 0 for c in codes), button_codes=codes)
                    yield (arrival, self.order, opts.topic, event)
                    if manager is not None:
                        out: list[Envelope] = []
                        manager.handle(Envelope(opts.topic, event, arrival), out.append)
                        for env in out:
                            yield (env.log_time_ns, self.order + 1, env.topic, env.message)


# --------------------------------------------------------------------------- cameras


class SimStereo:
    """The stereo pair as :class:`~headrig.drivers.stereo.device.StereoDevice` publishes it."""

    def __init__(self, config: DeviceConfig, renderer: Any, camera_model: Any, timing: Any,
                 rng: np.random.Generator, t_start_ns: int, t_end_ns: int, mono_offset_ns: int, order: int) -> None:
        from headrig.drivers.stereo.device import StereoOptions

        self.config = config
        self.name = config.name
        self.options: StereoOptions = dataclass_from_table(StereoOptions, config.options, f"device {config.name!r}")
        self.renderer = renderer
        self.model = camera_model
        self.timing = timing
        self.rng = rng
        self.t_start_ns, self.t_end_ns = t_start_ns, t_end_ns
        self.mono_offset_ns = mono_offset_ns
        self.order = order
        frame = config.frame_id
        self.left_frame_id = "camera_left" if frame in ("", config.name) else frame
        self.right_frame_id = (self.left_frame_id.replace("left", "right") if "left" in self.left_frame_id
                               else f"{self.left_frame_id}_right")
        self.calibration = renderer.calibration

    def static_messages(self, stamp_ns: int) -> list[tuple[str, Any]]:
        """What the driver latches at start: both camera_infos and the head's own ``/tf_static``."""
        from headrig.drivers.stereo.device import LEFT_INFO_TOPIC, RIGHT_INFO_TOPIC
        from headrig.messages import TransformBatch

        left, right = self.calibration.camera_infos(stamp_ns, self.left_frame_id, self.right_frame_id)
        tfs = self.calibration.static_transforms(stamp_ns, self.left_frame_id, self.right_frame_id)
        return [(LEFT_INFO_TOPIC, left), (RIGHT_INFO_TOPIC, right), ("/tf_static", TransformBatch(tfs, static=True))]

    def stream(self) -> Iterator[Out]:
        from headrig.drivers.stereo.device import LEFT_INFO_TOPIC, RIGHT_INFO_TOPIC, STEREO_TOPIC
        from headrig.drivers.stereo.frames import DropCounter

        opts = self.options
        period = round(1e9 / self.renderer.fps)
        clock = OffsetDriftEstimator(window=300, refit_every=15)
        drops = DropCounter(period)
        timing = self.timing
        last_arrival = 0
        last_info = 0
        seq = 0
        # the first frame is exposed half a period into the session
        k = 0
        while True:
            exposure = self.t_start_ns + period // 2 + k * period
            if exposure > self.t_end_ns:
                break
            index = k
            k += 1
            if index > 0 and self.rng.random() < self.model.drop_per_1000 / 1000.0:
                continue
            device_ns = exposure - self.mono_offset_ns
            arrival = max(exposure + one_sided_latency_ns(self.rng, timing.camera_latency_ms, timing.camera_jitter_ms),
                          last_arrival + 1)
            last_arrival = arrival
            left, right = self.renderer(exposure)
            clock.add(device_ns, arrival)
            stamp = min(clock.to_host_ns(device_ns), arrival)
            dropped = drops.update(device_ns)
            seq += 1
            yield (arrival, self.order, STEREO_TOPIC, StereoFramePair(
                stamp_ns=stamp, left=left, right=right, encoding="rgb8", seq=seq, device_time_ns=device_ns,
                left_frame_id=self.left_frame_id, right_frame_id=self.right_frame_id, dropped_before=dropped))
            if last_info == 0 or (opts.camera_info_period_s > 0 and stamp - last_info >= opts.camera_info_period_s * 1e9):
                last_info = stamp
                info_l, info_r = self.calibration.camera_infos(stamp, self.left_frame_id, self.right_frame_id)
                yield (arrival, self.order, LEFT_INFO_TOPIC, info_l)
                yield (arrival, self.order, RIGHT_INFO_TOPIC, info_r)


class SimDepth:
    """The depth camera as :class:`~headrig.drivers.depth.device.DepthDevice` publishes it, streaming only
    inside ``windows`` ((start, end) host ns)."""

    def __init__(self, config: DeviceConfig, renderer: Any, depth_model: Any, rng: np.random.Generator,
                 windows: list[tuple[int, int]], mono_offset_ns: int, order: int) -> None:
        from headrig.drivers.depth.device import DepthOptions

        self.config = config
        self.name = config.name
        self.frame_id = config.frame_id or config.name
        self.options: DepthOptions = dataclass_from_table(DepthOptions, config.options, f"device {config.name!r}")
        self.renderer = renderer
        self.model = depth_model
        self.rng = rng
        self.windows = windows
        self.mono_offset_ns = mono_offset_ns
        self.order = order

    def camera_info(self, stamp_ns: int) -> CameraInfo:
        return CameraInfo(stamp_ns, self.frame_id, **self.renderer.camera_info())

    def stream(self) -> Iterator[Out]:
        opts = self.options
        period = round(1e9 / self.model.rate_hz)
        image_topic, info_topic = f"{opts.topic}/image", f"{opts.topic}/camera_info"
        clock = OffsetDriftEstimator(window=300, refit_every=15)
        seq = 0
        last_arrival = 0
        last_info = 0
        for start, end in self.windows:
            k0 = math.ceil(start / period)
            for k in range(k0, end // period + 1):
                exposure = k * period
                device_ns = exposure - self.mono_offset_ns
                arrival = max(exposure + one_sided_latency_ns(self.rng, 25.0, 4.0), last_arrival + 1)
                last_arrival = arrival
                depth = self.renderer(exposure)
                clock.add(device_ns, arrival)
                stamp = min(clock.to_host_ns(device_ns), arrival)
                seq += 1
                yield (arrival, self.order, image_topic, DepthImage(stamp, self.frame_id, depth, "16UC1", seq=seq))
                if last_info == 0 or (opts.camera_info_period_s > 0
                                      and stamp - last_info >= opts.camera_info_period_s * 1e9):
                    last_info = stamp
                    yield (arrival, self.order, info_topic, self.camera_info(stamp))


__all__ = ["HOST_TURNAROUND_NS", "SimDepth", "SimImu", "SimRemote", "SimStereo", "SimUrg", "one_sided_latency_ns",
           "remote_keys"]
