"""``evtwin://NAME`` or ``evtwin://?script=KEY_VOLUMEUP@0.5,KEY_ENTER@1.2``: a simulated remote's
``/dev/input/event*`` byte stream."""

from __future__ import annotations

from serial.serialutil import SerialException

from headrig.drivers.imu.twin_port import StreamTwin, TwinSerial
from headrig.drivers.remote.twin import twin_from_url
from headrig.errors import ConfigError


class Serial(TwinSerial):
    def make_twin(self, url: str) -> StreamTwin:
        try:
            return twin_from_url(url)
        except ConfigError as exc:
            raise SerialException(str(exc)) from exc
