"""The bus: bounded queues, drop policies per channel, counters, backpressure for offline use."""

from __future__ import annotations

import threading
import time

from headrig.bus import Bus, Consumer, DropPolicy


def test_full_queue_drops_oldest_of_the_same_channel_and_counts_it() -> None:
    bus = Bus()
    sub = bus.subscribe("s", maxsize=3)
    bus.publish("/imu", 1, 1)
    bus.publish("/img", "a", 2)
    bus.publish("/imu", 2, 3)
    bus.publish("/img", "b", 4)  # full: evicts the oldest /img ("a"), keeps the IMU samples
    got = [sub.get(0).message for _ in range(3)]
    assert got == [1, 2, "b"]
    assert sub.drops == {"/img": 1}


def test_drop_newest_policy_refuses_the_new_message() -> None:
    bus = Bus()
    bus.set_policy("/scan*", DropPolicy.DROP_NEWEST)
    sub = bus.subscribe("s", maxsize=2)
    for i in range(5):
        bus.publish("/scan/a", i, i)
    assert [sub.get(0).message, sub.get(0).message] == [0, 1] and sub.drops["/scan/a"] == 3


def test_topic_patterns_and_types_filter() -> None:
    bus = Bus()
    lasers = bus.subscribe("l", topics="/laser/*")
    ints = bus.subscribe("i", types=[int])
    bus.publish("/laser/horizontal/scan", "scan", 1)
    bus.publish("/imu/data", 7, 2)
    assert lasers.get(0).message == "scan" and lasers.get(0) is None
    assert ints.get(0).message == 7 and ints.get(0) is None


def test_publisher_never_waits_for_a_slow_consumer() -> None:
    bus = Bus()
    Consumer(bus, "slow", lambda env: time.sleep(0.5), maxsize=2).start()
    t0 = time.monotonic()
    for i in range(2000):
        bus.publish("/imu", i, i)
    assert time.monotonic() - t0 < 0.5


def test_backpressure_bus_makes_the_publisher_wait_instead_of_dropping() -> None:
    bus = Bus(backpressure=True)
    sub = bus.subscribe("s", maxsize=2)
    got: list[int] = []

    def consume() -> None:
        for env in sub:
            time.sleep(0.001)
            got.append(env.message)

    th = threading.Thread(target=consume)
    th.start()
    for i in range(200):
        bus.publish("/x", i, i)
    sub.close()
    th.join(5)
    assert got == list(range(200)) and sub.total_drops() == 0


def test_a_failing_consumer_keeps_going_and_counts() -> None:
    bus = Bus()
    seen: list[int] = []

    def handle(env) -> None:
        if env.message % 2:
            raise ValueError("odd")
        seen.append(env.message)

    c = Consumer(bus, "c", handle).start()
    for i in range(10):
        bus.publish("/x", i, i)
    c.stop()
    assert seen == [0, 2, 4, 6, 8] and c.errors == 5 and "odd" in (c.last_error or "")
