"""The ``imu`` device kind: a serial IMU (Xsens MT or Witmotion) publishing ``/imu/data`` + ``/imu/mag``.

Rig config::

    [[device]]
    name = "imu"
    kind = "imu"
    url = "/dev/ttyUSB0"            # or imutwin://?protocol=xsens&source=head in simulation
    options = { protocol = "xsens", rate_hz = 125, baudrate = 115200 }

Every chunk read is recorded raw on ``/raw/<name>`` (what the driver writes on ``/raw/<name>/tx``), then
decoded. The device clock (Xsens SampleTimeFine, else PacketCounter; Witmotion's time frame) is unwrapped
and mapped onto host time by an offset + drift estimator fed with (device time, arrival time) pairs, so
``stamp_ns`` follows the device's even sample spacing rather than USB arrival jitter. A device without a
clock is stamped with arrival times.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

from headrig.bus import Bus
from headrig.clock import CounterUnwrapper, OffsetDriftEstimator, monotonic_ns, now_ns
from headrig.config import DeviceConfig
from headrig.device import Device
from headrig.drivers.imu import witmotion, xsens
from headrig.drivers.imu.transport import SerialTransport
from headrig.errors import ConfigError, DeviceOpenError, ProtocolError, UnsupportedDeviceError
from headrig.messages import ImuSample, MagneticField, TimeSync

TOKIN_MESSAGE = (
    "the NEC Tokin MDP-A3U9S has no public protocol, so headrig cannot decode it. Record what it sends "
    "with `headrig capture URL -o tokin.bin` (tools/capture.py; e.g. URL=/dev/ttyUSB0 at its baud rate, "
    "while moving it through known poses) so a decoder can be written from the bytes; until then use an "
    "Xsens MTi (protocol = \"xsens\") or a Witmotion WT901 (protocol = \"witmotion\")"
)


@dataclass(frozen=True)
class ImuOptions:
    """Options of ``kind = "imu"``.

    ``protocol``: ``xsens`` | ``witmotion`` (``nec_tokin_a3u9s`` is refused with advice).
    ``rate_hz``: output rate asked of the device (and the nominal rate for the clock model).
    ``configure``: set the device's outputs on open (Xsens: GoToConfig → SetOutputConfiguration →
    GoToMeasurement, waiting for each ack; Witmotion: output-frame and rate registers). ``with_magnetometer``: ask
    for and publish the field. ``xsens_mag_uT_per_au``: Xsens reports the field normalised to the field at
    its calibration site; set the local field strength (e.g. from the WMM) to publish µT.
    ``witmotion_mag_uT_per_lsb``: the Witmotion field scale (model-dependent). ``topic``: prefix of the
    two topics. ``clock_window``: (device, arrival) pairs the clock model keeps.
    """

    protocol: Literal["xsens", "witmotion", "nec_tokin_a3u9s"] = "xsens"
    baudrate: int = 115200
    rate_hz: float = 125.0
    configure: bool = True
    with_magnetometer: bool = True
    xsens_mag_uT_per_au: float = 50.0
    witmotion_mag_uT_per_lsb: float = witmotion.DEFAULT_MAG_UT_PER_LSB
    read_timeout_s: float = 0.05
    command_timeout_s: float = 1.0
    topic: str = "/imu"
    clock_window: int = 1250
    time_sync_period_s: float = 1.0

    def __post_init__(self) -> None:
        if self.rate_hz <= 0 or not math.isfinite(self.rate_hz):
            raise ValueError(f"rate_hz must be > 0, found {self.rate_hz}")
        if self.baudrate <= 0:
            raise ValueError(f"baudrate must be > 0, found {self.baudrate}")
        if self.clock_window < 2:
            raise ValueError(f"clock_window must be >= 2, found {self.clock_window}")


def check_imu_config(dev: DeviceConfig, options: ImuOptions, where: str) -> None:
    if options.protocol == "nec_tokin_a3u9s":
        raise UnsupportedDeviceError(f"{where}: protocol 'nec_tokin_a3u9s': {TOKIN_MESSAGE}")
    if options.protocol == "witmotion" and options.configure and \
            all(abs(r - options.rate_hz) > 1e-9 for r in witmotion.RATE_CODES):
        raise ConfigError(f"{where}: a Witmotion IMU offers rate_hz in {sorted(witmotion.RATE_CODES)}, "
                          f"found {options.rate_hz}")
    if not dev.url:
        raise ConfigError(f"{where}: an imu device needs a url (a serial port or imutwin://...)")


@dataclass(frozen=True, slots=True)
class ImuReading:
    """A decoded sample before it is stamped: device time (unwrapped ns, or None), SI values."""

    device_time_ns: int | None
    seq: int
    accel_mps2: tuple[float, float, float]
    gyro_radps: tuple[float, float, float]
    mag_uT: tuple[float, float, float] | None
    orientation_xyzw: tuple[float, float, float, float] | None = None


class ImuDecoder:
    """Bytes → :class:`ImuReading` s for one protocol, with counter unwrapping and error accounting.

    Pure (no I/O, no clocks): the driver, ``headrig decode`` and the tests share it.
    """

    def __init__(self, protocol: str, rate_hz: float = 125.0, xsens_mag_uT_per_au: float = 50.0,
                 witmotion_mag_uT_per_lsb: float = witmotion.DEFAULT_MAG_UT_PER_LSB) -> None:
        if protocol not in ("xsens", "witmotion"):
            raise ConfigError(f"IMU protocol must be 'xsens' or 'witmotion', found {protocol!r}")
        self.protocol = protocol
        self.rate_hz = rate_hz
        self.xsens_mag_uT_per_au = xsens_mag_uT_per_au
        self.errors: list[tuple[str, str]] = []  # (kind, message) since the last take_errors()
        self.dropped_samples = 0
        self.other_messages: list[xsens.XsensMessage] = []
        self._xsens = xsens.XsensFramer()
        self._wit = witmotion.WitmotionDecoder(witmotion_mag_uT_per_lsb)
        self._fine = CounterUnwrapper(xsens.SAMPLE_TIME_FINE_MODULUS)
        self._counter = CounterUnwrapper(xsens.PACKET_COUNTER_MODULUS)
        self._wit_time = CounterUnwrapper(1 << 62)
        self._last_counter: int | None = None
        self._seq = 0

    @property
    def framer_stats(self) -> dict[str, int]:
        framer = self._xsens.framer if self.protocol == "xsens" else self._wit.framer.framer
        return framer.stats()

    def take_errors(self) -> list[tuple[str, str]]:
        out, self.errors = self.errors, []
        return out

    def feed(self, data: bytes) -> list[ImuReading]:
        if self.protocol == "xsens":
            return self._from_xsens(self._xsens.feed(data))
        return self._from_witmotion(self._wit.feed(data))

    def flush(self) -> list[ImuReading]:
        if self.protocol == "xsens":
            return self._from_xsens(self._xsens.flush())
        return self._from_witmotion(self._wit.flush())

    def _from_xsens(self, msgs: list[xsens.XsensMessage]) -> list[ImuReading]:
        out = []
        for msg in msgs:
            if not msg.valid:
                self.errors.append(("checksum", msg.error))
                continue
            if msg.mid != xsens.MID_MTDATA2:
                self.other_messages.append(msg)
                if msg.mid == xsens.MID_ERROR:
                    self.errors.append(("device", xsens.describe_error(msg.data)))
                continue
            try:
                s = xsens.decode_mtdata2(msg.data)
            except ProtocolError as exc:
                self.errors.append(("protocol", str(exc)))
                continue
            if s.accel_mps2 is None or s.gyro_radps is None:
                self.errors.append(("incomplete", "MTData2 without Acceleration and RateOfTurn "
                                                  "(configure the outputs, options.configure = true)"))
                continue
            counter = None
            if s.packet_counter is not None:
                counter = self._counter.unwrap(s.packet_counter)
                if self._last_counter is not None and counter > self._last_counter + 1:
                    self.dropped_samples += counter - self._last_counter - 1
                self._last_counter = counter
            if s.sample_time_fine is not None:
                device_ns: int | None = self._fine.unwrap(s.sample_time_fine) * xsens.SAMPLE_TIME_FINE_NS
            elif counter is not None:
                device_ns = round(counter * 1e9 / self.rate_hz)
            else:
                device_ns = None
            self._seq += 1
            mag = None if s.mag_au is None else tuple(v * self.xsens_mag_uT_per_au for v in s.mag_au)
            orientation = None
            if s.quaternion_wxyz is not None:
                orientation = _to_enu(xsens.quaternion_xyzw(s.quaternion_wxyz), s.coordinates)
            out.append(ImuReading(device_ns, counter if counter is not None else self._seq, s.accel_mps2,
                                  s.gyro_radps, mag, orientation))
        return out

    def _from_witmotion(self, samples: list[witmotion.WitmotionSample]) -> list[ImuReading]:
        for frame in self._wit.invalid_frames:
            self.errors.append(("checksum", frame.error))
        self._wit.invalid_frames.clear()
        out = []
        for s in samples:
            if s.accel_mps2 is None or s.gyro_radps is None:
                self.errors.append(("incomplete", f"Witmotion burst {[hex(t) for t in s.frame_types]} without "
                                                  "acceleration and angular rate"))
                continue
            device_ns = None if s.device_time_ms is None else self._wit_time.unwrap(s.device_time_ms) * 1_000_000
            self._seq += 1
            out.append(ImuReading(device_ns, self._seq, s.accel_mps2, s.gyro_radps, s.mag_uT))
        return out


def _to_enu(q_xyzw: tuple[float, float, float, float], coordinates: str) -> tuple[float, float, float, float]:
    if coordinates == "ENU":
        return q_xyzw
    from scipy.spatial.transform import Rotation

    to_enu = {"NWU": Rotation.from_euler("z", 90, degrees=True),
              "NED": Rotation.from_matrix([[0, 1, 0], [1, 0, 0], [0, 0, -1]])}[coordinates]
    q = (to_enu * Rotation.from_quat(q_xyzw)).as_quat()
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


class ImuDevice(Device):
    """Serial IMU driver (see the module docstring)."""

    kind: ClassVar[str] = "imu"
    Options: ClassVar[type | None] = ImuOptions
    check_config = staticmethod(check_imu_config)

    def __init__(self, config: DeviceConfig, bus: Bus, options: Any = None) -> None:
        super().__init__(config, bus, options)
        opts: ImuOptions = self.options
        check_imu_config(config, opts, f"device {config.name!r}")
        self.transport = SerialTransport(config.url, opts.baudrate, opts.read_timeout_s)
        self.decoder = self._new_decoder()
        self.clock = OffsetDriftEstimator(window=opts.clock_window, refit_every=25)
        self._last_sync_mono = 0
        self._stamp_floor = 0

    def _new_decoder(self) -> ImuDecoder:
        o: ImuOptions = self.options
        return ImuDecoder(o.protocol, o.rate_hz, o.xsens_mag_uT_per_au, o.witmotion_mag_uT_per_lsb)

    # ------------------------------------------------------------------ Device

    def open(self) -> None:
        opts: ImuOptions = self.options
        self.transport.open()
        self.decoder = self._new_decoder()
        # a new connection may be a power-cycled device: its clock starts over
        self.clock.reset()
        if opts.configure:
            if opts.protocol == "xsens":
                self._configure_xsens()
            else:
                for command in witmotion.configure_commands(opts.rate_hz, opts.with_magnetometer):
                    self._send(command)
                    time.sleep(0.01)

    def poll(self) -> None:
        data, arrival_ns = self.transport.read_chunk()
        if not data:
            return
        self.emit_raw(data, arrival_ns)
        self._publish(self.decoder.feed(data), arrival_ns)

    def close(self) -> None:
        self.transport.close()

    # ------------------------------------------------------------------ internals

    def _send(self, data: bytes) -> None:
        self.transport.write(data)
        self.emit_raw(data, now_ns(), direction="tx")

    def _configure_xsens(self) -> None:
        opts: ImuOptions = self.options
        rate = round(opts.rate_hz)
        self._xsens_command(xsens.GOTO_CONFIG, xsens.MID_GOTO_CONFIG_ACK, "GoToConfig")
        items = xsens.imu_output_configuration(rate, with_mag=opts.with_magnetometer)
        self._xsens_command(xsens.set_output_configuration(items), xsens.MID_OUTPUT_CONFIGURATION,
                            "SetOutputConfiguration")
        self._xsens_command(xsens.GOTO_MEASUREMENT, xsens.MID_GOTO_MEASUREMENT_ACK, "GoToMeasurement")
        self.decoder = self._new_decoder()  # forget anything framed during configuration

    def _xsens_command(self, command: bytes, ack_mid: int, name: str) -> None:
        opts: ImuOptions = self.options
        self._send(command)
        framer = xsens.XsensFramer()
        deadline = monotonic_ns() + int(opts.command_timeout_s * 1e9)
        while monotonic_ns() < deadline:
            data, arrival = self.transport.read_chunk()
            if data:
                self.emit_raw(data, arrival)
            for msg in framer.feed(data):
                if not msg.valid:
                    continue
                if msg.mid == ack_mid:
                    return
                if msg.mid == xsens.MID_ERROR:
                    raise DeviceOpenError(f"{self.name}: Xsens at {self.config.url!r} refused {name}: "
                                          f"{xsens.describe_error(msg.data)}")
        raise DeviceOpenError(
            f"{self.name}: no {name} acknowledgement (MID 0x{ack_mid:02X}) from {self.config.url!r} within "
            f"{opts.command_timeout_s:g} s: is it an Xsens MTi at {opts.baudrate} baud?")

    def _publish(self, readings: list[ImuReading], arrival_ns: int) -> None:
        opts: ImuOptions = self.options
        for kind, message in self.decoder.take_errors():
            self.count_error(kind, f"{self.name}: {message}")
        for r in readings:
            if r.device_time_ns is not None:
                self.clock.add(r.device_time_ns, arrival_ns)
                stamp = min(self.clock.to_host_ns(r.device_time_ns), arrival_ns)
            else:
                stamp = arrival_ns
            stamp = max(stamp, self._stamp_floor)  # stamps never go backwards within a connection
            self._stamp_floor = stamp
            self.emit(f"{opts.topic}/data", ImuSample(
                stamp_ns=stamp, frame_id=self.frame_id, accel_mps2=r.accel_mps2, gyro_radps=r.gyro_radps,
                seq=r.seq, device_time_ns=r.device_time_ns, orientation_xyzw=r.orientation_xyzw,
            ), arrival_ns)
            if r.mag_uT is not None and opts.with_magnetometer:
                self.emit(f"{opts.topic}/mag", MagneticField(
                    stamp_ns=stamp, frame_id=self.frame_id, mag_uT=r.mag_uT, seq=r.seq,
                    device_time_ns=r.device_time_ns), arrival_ns)
            mono = monotonic_ns()
            if r.device_time_ns is not None and mono - self._last_sync_mono >= opts.time_sync_period_s * 1e9:
                self._last_sync_mono = mono
                self.bus.publish(f"/time_sync/{self.name}", TimeSync(arrival_ns, r.device_time_ns, self.name),
                                 arrival_ns)

    def extra_diagnostics(self) -> list[tuple[str, str]]:
        opts: ImuOptions = self.options
        values = [("protocol", opts.protocol), ("dropped_samples", str(self.decoder.dropped_samples))]
        values += [(f"framer.{k}", str(v)) for k, v in self.decoder.framer_stats.items()]
        model = self.clock.model
        if model is not None:
            values += [("clock.drift_ppm", f"{model.drift_ppm:.2f}"), ("clock.pairs", str(model.samples))]
        return values
