"""``imutwin://NAME`` or ``imutwin://?protocol=xsens&rate=125&source=head``: a simulated IMU port."""

from __future__ import annotations

from serial.serialutil import SerialException

from headrig.drivers.imu.twin import twin_from_url
from headrig.drivers.imu.twin_port import StreamTwin, TwinSerial
from headrig.errors import ConfigError


class Serial(TwinSerial):
    def make_twin(self, url: str) -> StreamTwin:
        try:
            return twin_from_url(url)
        except ConfigError as exc:
            raise SerialException(str(exc)) from exc
