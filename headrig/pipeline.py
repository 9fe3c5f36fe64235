"""Synchronous processing chains for offline work (replay, simulate, batch).

Live, every consumer has its own thread and bus queue. Offline, results must be deterministic and lossless
and as fast as the CPU allows, so the same stages run in one thread: each envelope goes through the stages
in order, and whatever a stage emits (odometry from the VO, mode changes from the mode manager, models) is
handed to the stages after it and to the sink. A stage is any object with ``handle(envelope, emit)`` and
``close(emit)``; :class:`BusStage` runs the same object live as a bus consumer.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable
from typing import Any, Protocol

from headrig.bus import Bus, Consumer, Envelope

log = logging.getLogger(__name__)

Emit = Callable[[Envelope], None]


class Stage(Protocol):
    name: str

    def handle(self, envelope: Envelope, emit: Emit) -> None: ...

    def close(self, emit: Emit) -> Any: ...


class Pipeline:
    """Runs ``stages`` in order for each pushed envelope; ``sink`` sees every envelope that left the chain."""

    def __init__(self, stages: Iterable[Stage], sink: Emit | None = None) -> None:
        self.stages = list(stages)
        self.sink = sink
        self.errors: dict[str, int] = {}

    def push(self, envelope: Envelope) -> None:
        self._run_from(0, envelope)

    def _run_from(self, index: int, envelope: Envelope) -> None:
        for i in range(index, len(self.stages)):
            stage = self.stages[i]
            try:
                stage.handle(envelope, self._emitter(i + 1))
            except Exception:
                self.errors[stage.name] = self.errors.get(stage.name, 0) + 1
                if self.errors[stage.name] <= 3:
                    log.exception("stage %s failed on %s", stage.name, envelope.topic)
        if self.sink is not None:
            self.sink(envelope)

    def _emitter(self, next_index: int) -> Emit:
        return lambda env: self._run_from(next_index, env)

    def close(self) -> None:
        for i, stage in enumerate(self.stages):
            try:
                stage.close(self._emitter(i + 1))
            except Exception:
                log.exception("stage %s failed while closing", stage.name)


class BusStage:
    """Runs a stage live: a bus consumer whose emitted envelopes are published back onto the bus."""

    def __init__(self, bus: Bus, stage: Stage, topics: Any = None, types: Any = None, maxsize: int = 256) -> None:
        self.bus = bus
        self.stage = stage
        self.consumer = Consumer(bus, stage.name, self._handle, topics, types, maxsize)

    def _handle(self, envelope: Envelope) -> None:
        self.stage.handle(envelope, self.bus.publish_envelope)

    def start(self) -> BusStage:
        self.consumer.start()
        return self

    def stop(self) -> None:
        self.consumer.stop()
        self.stage.close(self.bus.publish_envelope)
