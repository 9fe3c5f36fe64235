"""In-process publish/subscribe bus.

Drivers, replays and simulated devices publish :class:`Envelope` s onto one :class:`Bus`; every consumer
(recorder, fusion, mode manager, live view) holds a :class:`Subscription` with its own bounded queue. A
publisher never waits on a consumer in live operation: when a consumer's queue is full the channel's drop
policy decides what goes (``drop_oldest`` evicts that channel's oldest queued message, ``drop_newest`` refuses
the new one), and the drop is counted per subscriber and channel. Offline replays that must lose nothing
use ``Bus(backpressure=True)``, where a full queue makes the publisher wait instead.
"""

from __future__ import annotations

import enum
import fnmatch
import logging
import threading
from collections import Counter, deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

from headrig.clock import now_ns

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class Envelope:
    """A message on a topic with its host arrival time (MCAP ``log_time``)."""

    topic: str
    message: Any
    log_time_ns: int


class DropPolicy(enum.Enum):
    DROP_OLDEST = "drop_oldest"
    DROP_NEWEST = "drop_newest"


def _compile_patterns(patterns: Iterable[str] | str | None) -> tuple[str, ...] | None:
    if patterns is None:
        return None
    if isinstance(patterns, str):
        return (patterns,)
    return tuple(patterns)


class Subscription:
    """One consumer's bounded queue. Iterate it, or call :meth:`get`, from the consumer's own thread."""

    def __init__(
        self,
        bus: Bus,
        name: str,
        topics: tuple[str, ...] | None,
        types: tuple[type, ...] | None,
        maxsize: int,
    ) -> None:
        if maxsize < 1:
            raise ValueError(f"subscription queue size must be >= 1, found {maxsize}")
        self.name = name
        self.maxsize = maxsize
        self._bus = bus
        self._topics = topics
        self._types = types
        self._match_cache: dict[str, bool] = {}
        self._queue: deque[Envelope] = deque()
        self._cond = threading.Condition()
        self._closed = False
        self.delivered = 0
        self.drops: Counter[str] = Counter()
        self.received: Counter[str] = Counter()

    def wants(self, envelope: Envelope) -> bool:
        topic = envelope.topic
        hit = self._match_cache.get(topic)
        if hit is None:
            hit = self._topics is None or any(fnmatch.fnmatchcase(topic, p) for p in self._topics)
            self._match_cache[topic] = hit
        if not hit:
            return False
        return self._types is None or isinstance(envelope.message, self._types)

    def _offer(self, envelope: Envelope, policy: DropPolicy, backpressure: bool) -> None:
        with self._cond:
            if self._closed:
                return
            self.received[envelope.topic] += 1
            if len(self._queue) >= self.maxsize:
                if backpressure:
                    while len(self._queue) >= self.maxsize and not self._closed:
                        self._cond.wait(0.1)
                    if self._closed:
                        return
                elif policy is DropPolicy.DROP_NEWEST or not self._evict_oldest_of(envelope.topic):
                    self.drops[envelope.topic] += 1
                    return
            self._queue.append(envelope)
            self._cond.notify_all()

    def inject(self, envelope: Envelope) -> None:
        """Queue a control envelope for this consumer only, in order with what was published before it.

        Bypasses the topic filter, the size bound and the drop policy: a control marker is never dropped.
        """
        with self._cond:
            if self._closed:
                return
            self._queue.append(envelope)
            self._cond.notify_all()

    def _evict_oldest_of(self, topic: str) -> bool:
        for i, queued in enumerate(self._queue):
            if queued.topic == topic:
                del self._queue[i]
                self.drops[topic] += 1
                return True
        return False

    def get(self, timeout: float | None = None) -> Envelope | None:
        """Next envelope, or ``None`` when ``timeout`` (s) passes or the subscription is closed and empty."""
        with self._cond:
            if not self._queue:
                if self._closed:
                    return None
                self._cond.wait_for(lambda: self._queue or self._closed, timeout)
                if not self._queue:
                    return None
            envelope = self._queue.popleft()
            self.delivered += 1
            self._cond.notify_all()
            return envelope

    def get_many(self, max_items: int = 256, timeout: float | None = None) -> list[Envelope]:
        """Everything queued (up to ``max_items``) in one go; waits up to ``timeout`` s for the first.

        One lock round-trip per batch instead of per message: what a busy writer thread wants.
        """
        with self._cond:
            if not self._queue:
                if self._closed:
                    return []
                self._cond.wait_for(lambda: self._queue or self._closed, timeout)
            n = min(max_items, len(self._queue))
            out = [self._queue.popleft() for _ in range(n)]
            self.delivered += n
            if n:
                self._cond.notify_all()
            return out

    def __iter__(self) -> Iterator[Envelope]:
        while True:
            envelope = self.get()
            if envelope is None:
                return
            yield envelope

    def pending(self) -> int:
        with self._cond:
            return len(self._queue)

    def wait_empty(self, timeout: float | None = None) -> bool:
        """Block until the consumer has taken everything queued (True) or ``timeout`` passes (False)."""
        with self._cond:
            return self._cond.wait_for(lambda: not self._queue or self._closed, timeout)

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        """Stop receiving; the consumer still drains what is queued, then iteration ends."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        self._bus._remove(self)

    def total_drops(self) -> int:
        return sum(self.drops.values())


class Bus:
    """Topic-based fan-out to bounded per-subscriber queues.

    ``set_policy(pattern, policy)`` chooses the drop policy of channels matching an fnmatch pattern (the
    most recently set matching pattern wins; default ``drop_oldest``, fresh data being what live consumers
    want).
    """

    def __init__(self, backpressure: bool = False) -> None:
        self.backpressure = backpressure
        self._subs: tuple[Subscription, ...] = ()
        self._lock = threading.Lock()
        self._policies: list[tuple[str, DropPolicy]] = []
        self._policy_cache: dict[str, DropPolicy] = {}
        self._published: Counter[str] = Counter()
        self._topic_types: dict[str, type] = {}
        self._listeners: list[Callable[[Envelope], None]] = []

    def set_policy(self, pattern: str, policy: DropPolicy | str) -> None:
        with self._lock:
            self._policies.append((pattern, DropPolicy(policy)))
            self._policy_cache.clear()

    def policy_for(self, topic: str) -> DropPolicy:
        policy = self._policy_cache.get(topic)
        if policy is None:
            policy = DropPolicy.DROP_OLDEST
            for pattern, candidate in self._policies:
                if fnmatch.fnmatchcase(topic, pattern):
                    policy = candidate
            self._policy_cache[topic] = policy
        return policy

    def subscribe(
        self,
        name: str,
        topics: Iterable[str] | str | None = None,
        types: Iterable[type] | None = None,
        maxsize: int = 1024,
    ) -> Subscription:
        """A new queue receiving envelopes whose topic matches one of ``topics`` (fnmatch patterns; None =
        every topic) and whose message is an instance of one of ``types`` (None = any)."""
        sub = Subscription(self, name, _compile_patterns(topics),
                           tuple(types) if types is not None else None, maxsize)
        with self._lock:
            self._subs = (*self._subs, sub)
        return sub

    def add_listener(self, callback: Callable[[Envelope], None]) -> None:
        """Call ``callback`` synchronously in the publisher's thread: only for O(1) work such as counting."""
        with self._lock:
            self._listeners.append(callback)

    def _remove(self, sub: Subscription) -> None:
        with self._lock:
            self._subs = tuple(s for s in self._subs if s is not sub)

    def publish(self, topic: str, message: Any, log_time_ns: int | None = None) -> Envelope:
        """Hand ``message`` to every matching subscriber; ``log_time_ns`` defaults to now (arrival)."""
        envelope = Envelope(topic, message, now_ns() if log_time_ns is None else log_time_ns)
        self.publish_envelope(envelope)
        return envelope

    def publish_envelope(self, envelope: Envelope) -> None:
        self._published[envelope.topic] += 1
        self._topic_types.setdefault(envelope.topic, type(envelope.message))
        for listener in self._listeners:
            listener(envelope)
        policy = self.policy_for(envelope.topic)
        for sub in self._subs:
            if sub.wants(envelope):
                sub._offer(envelope, policy, self.backpressure)

    def subscriptions(self) -> tuple[Subscription, ...]:
        return self._subs

    def published_counts(self) -> dict[str, int]:
        return dict(self._published)

    def topic_types(self) -> dict[str, type]:
        return dict(self._topic_types)


class Consumer:
    """Runs ``handle(envelope)`` for every envelope of a subscription in a thread of its own.

    An exception in ``handle`` is logged and counted (``errors``), and the consumer goes on: one bad message
    must not stop a modeler or the recorder for the rest of a session.
    """

    def __init__(
        self,
        bus: Bus,
        name: str,
        handle: Callable[[Envelope], None],
        topics: Iterable[str] | str | None = None,
        types: Iterable[type] | None = None,
        maxsize: int = 1024,
    ) -> None:
        self.name = name
        self.subscription = bus.subscribe(name, topics, types, maxsize)
        self._handle = handle
        self.errors = 0
        self.last_error: str | None = None
        self._thread = threading.Thread(target=self._run, name=f"consumer-{name}", daemon=True)

    def start(self) -> Consumer:
        self._thread.start()
        return self

    def _run(self) -> None:
        for envelope in self.subscription:
            try:
                self._handle(envelope)
            except Exception as exc:  # a consumer bug must not kill the pipeline
                self.errors += 1
                self.last_error = f"{type(exc).__name__}: {exc}"
                if self.errors <= 5:
                    log.exception("consumer %s failed on %s", self.name, envelope.topic)

    def stop(self, drain: bool = True, timeout: float = 10.0) -> None:
        """Close the subscription; with ``drain`` wait until what was queued is handled."""
        self.subscription.close()
        if not drain:
            with self.subscription._cond:
                self.subscription._queue.clear()
        if self._thread.is_alive():
            self._thread.join(timeout)

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()
