"""Live view: the bus served to Foxglove over its WebSocket protocol (foxglove-sdk).

Every channel carries the same ROS 2 CDR bytes and ``ros2msg`` schemas as the recordings, so Foxglove's panels
(3D, Image, Plot) show live data exactly as they show a log. The server binds to 127.0.0.1 unless the rig
config's ``[live] host`` says otherwise: nothing listens on the network by default. foxglove-sdk is the
optional extra ``headrig[live]``.
"""

from __future__ import annotations

import logging
from typing import Any

from headrig.bus import Bus, Consumer, Envelope
from headrig.errors import ConfigError
from headrig.ros2.codec import EncodeOptions, encode, schema_text

log = logging.getLogger(__name__)


class LiveServer:
    """Forwards bus envelopes to connected Foxglove clients (a bus consumer that drops, never blocks)."""

    def __init__(self, bus: Bus, host: str = "127.0.0.1", port: int = 8765, topics: Any = None,
                 name: str = "headrig") -> None:
        try:
            import foxglove
        except ImportError as exc:
            raise ConfigError("live view needs foxglove-sdk: pip install 'headrig[live]'") from exc
        self._foxglove = foxglove
        self.host, self.port, self.name = host, port, name
        self._channels: dict[tuple[str, str], Any] = {}
        self._server: Any = None
        self._consumer = Consumer(bus, "live", self._forward, topics, maxsize=64)
        self.encode_options = EncodeOptions("raw")

    def start(self) -> LiveServer:
        try:
            self._server = self._foxglove.start_server(name=self.name, host=self.host, port=self.port)
        except Exception as exc:
            raise ConfigError(f"cannot serve Foxglove on {self.host}:{self.port}: {exc}") from exc
        log.info("Foxglove live view on ws://%s:%d", self.host, self._server.port)
        self._consumer.start()
        return self

    @property
    def port_in_use(self) -> int:
        return int(self._server.port) if self._server is not None else self.port

    def _forward(self, envelope: Envelope) -> None:
        try:
            encoded = encode(envelope.topic, envelope.message, self.encode_options)
        except (TypeError, ValueError):
            return
        for enc in encoded:
            key = (enc.topic, enc.ros_type)
            channel = self._channels.get(key)
            if channel is None:
                schema = self._foxglove.Schema(name=enc.ros_type, encoding="ros2msg",
                                               data=schema_text(enc.ros_type).encode())
                channel = self._foxglove.Channel(enc.topic, schema=schema, message_encoding="cdr")
                self._channels[key] = channel
            channel.log(enc.data, log_time=envelope.log_time_ns)

    def stop(self) -> None:
        self._consumer.stop(drain=False)
        if self._server is not None:
            self._server.stop()
            self._server = None
