"""Live view: a Foxglove WebSocket client sees the bus's channels with ROS 2 schemas and gets CDR messages."""

from __future__ import annotations

import json
import time

import pytest

from headrig import messages as m
from headrig.bus import Bus

pytest.importorskip("foxglove", reason="foxglove-sdk (headrig[live]) is not installed")
ws_client = pytest.importorskip("websockets.sync.client", reason="websockets is not installed")


def test_foxglove_client_subscribes_and_receives_cdr() -> None:
    from headrig.live import LiveServer

    bus = Bus()
    server = LiveServer(bus, port=0).start()
    try:
        with ws_client.connect(f"ws://127.0.0.1:{server.port_in_use}", subprotocols=["foxglove.sdk.v1"]) as ws:
            info = json.loads(ws.recv(timeout=5))
            assert info["op"] == "serverInfo"
            bus.publish("/imu/data", m.ImuSample(1, "imu", (0.0, 0.0, 9.8), (0.0, 0.0, 0.0)))
            adv = json.loads(ws.recv(timeout=5))
            assert adv["op"] == "advertise"
            (channel,) = adv["channels"]
            assert (channel["topic"], channel["encoding"], channel["schemaName"], channel["schemaEncoding"]) == (
                "/imu/data", "cdr", "sensor_msgs/msg/Imu", "ros2msg")
            subscribe = json.dumps({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": channel["id"]}]})
            ws.send(subscribe)
            frame = None
            deadline = time.monotonic() + 5
            while frame is None and time.monotonic() < deadline:
                bus.publish("/imu/data", m.ImuSample(2, "imu", (0.0, 0.0, 9.8), (0.0, 0.0, 0.0)))
                try:
                    got = ws.recv(timeout=0.2)
                except TimeoutError:
                    continue
                if isinstance(got, bytes):
                    frame = got
                elif json.loads(got).get("op") == "status":
                    # foxglove-sdk can answer "unknown channel" when the subscribe overtakes its own
                    # bookkeeping of the advertisement on a loaded machine; a client then subscribes again
                    ws.send(subscribe)
            assert frame is not None and frame[0] == 1  # messageData opcode
            assert int.from_bytes(frame[1:5], "little") == 7  # our subscription id
    finally:
        server.stop()


def _non_loopback_ipv4() -> str | None:
    import socket

    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.connect(("192.0.2.1", 9))  # no packet is sent; this only picks the outgoing interface
        addr = probe.getsockname()[0]
    except OSError:
        return None
    finally:
        probe.close()
    return None if addr.startswith("127.") else addr


def test_live_server_listens_on_loopback_only_by_default() -> None:
    import socket

    from headrig.config import LiveConfig
    from headrig.live import LiveServer

    assert LiveConfig().host == "127.0.0.1"
    addr = _non_loopback_ipv4()
    if addr is None:
        pytest.skip("this machine has no non-loopback IPv4 address to probe")
    server = LiveServer(Bus(), port=0).start()
    try:
        with socket.create_connection(("127.0.0.1", server.port_in_use), timeout=2):
            pass
        with pytest.raises(OSError), socket.create_connection((addr, server.port_in_use), timeout=2):
            pass
    finally:
        server.stop()
