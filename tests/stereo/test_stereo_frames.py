"""Pairing and drop logic on synthetic frame streams with drops and jitter (no hardware)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from headrig.drivers.stereo.frames import (
    CameraFrame,
    DropCounter,
    FramePairer,
    pair_capture,
    split_side_by_side,
)
from headrig.errors import ProtocolError

PERIOD = 66_666_667  # 15 fps


def frame(t_ns: int, seq: int = 0, shape: tuple[int, ...] = (4, 6)) -> CameraFrame:
    return CameraFrame(np.zeros(shape, np.uint8), t_ns, t_ns + 5_000_000, seq, "mono")


def stream(n: int, period: int, phase: int, jitter: int, drop: float, rng: np.random.Generator
           ) -> tuple[list[int], list[int]]:
    """Capture times of a camera (slot index kept) with drops and uniform jitter."""
    times, slots = [], []
    for k in range(n):
        if rng.random() < drop:
            continue
        times.append(phase + k * period + int(rng.integers(-jitter, jitter + 1)))
        slots.append(k)
    return times, slots


# --------------------------------------------------------------------------- side by side


def test_side_by_side_split_and_swap() -> None:
    image = np.zeros((3, 8, 3), np.uint8)
    image[:, :4] = 1
    image[:, 4:] = 2
    pair = split_side_by_side(CameraFrame(image, 10, 20, 1, "bgr"))
    assert pair.left.shape == (3, 4, 3) and pair.left.max() == 1 and pair.right.min() == 2
    assert pair.device_time_ns == 10 and pair.offset_ns == 0
    swapped = split_side_by_side(CameraFrame(image, 10, 20, 1, "bgr"), swap=True)
    assert swapped.left.min() == 2
    with pytest.raises(ProtocolError, match="even"):
        split_side_by_side(CameraFrame(np.zeros((3, 7), np.uint8), 1, 1, 1, "mono"))


# --------------------------------------------------------------------------- drops


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("actual_fps, nominal_fps", [(15.0, 15.0), (14.985, 15.0), (30.0, 15.0), (15.0, 30.0)])
def test_drop_counter_counts_lost_frames_exactly(seed: int, actual_fps: float, nominal_fps: float) -> None:
    rng = np.random.default_rng(seed)
    period = round(1e9 / actual_fps)
    times, slots = stream(600, period, 10**12, period // 20, 0.08, rng)
    counter = DropCounter(round(1e9 / nominal_fps))
    counted = [counter.update(t) for t in times]
    true = [0] + [b - a - 1 for a, b in itertools.pairwise(slots)]
    # until the period estimate has settled (5 intervals) a wrong nominal rate may misjudge a gap
    assert counted[10:] == true[10:]
    assert abs(counter.period_ns - period) < period * 0.02


def test_drop_counter_rejects_time_going_backwards() -> None:
    counter = DropCounter(PERIOD)
    counter.update(10 * PERIOD)
    with pytest.raises(ProtocolError, match="does not advance"):
        counter.update(10 * PERIOD)
    assert counter.out_of_order == 1
    assert counter.update(11 * PERIOD) == 0


# --------------------------------------------------------------------------- two-camera pairing


def run_pairer(left: list[int], right: list[int], tol: int, rng: np.random.Generator
               ) -> tuple[FramePairer, list[tuple[int, int]]]:
    """Feed both streams in arrival order (each camera delivers in time order, interleaving is random)."""
    pairer = FramePairer(tol)
    events = [("left", t) for t in left] + [("right", t) for t in right]
    # arrival = capture + a random USB delay: per-camera order kept, cross-camera order shuffled
    arrival = {ev: ev[1] + int(rng.integers(0, 30_000_000)) for ev in events}
    for side in ("left", "right"):
        last = 0
        for ev in [e for e in events if e[0] == side]:
            last = max(last + 1, arrival[ev])
            arrival[ev] = last
    out = []
    for side, t in sorted(events, key=lambda e: arrival[e]):
        out += [(a.device_time_ns, b.device_time_ns) for a, b in pairer.push(side, frame(t))]
    return pairer, out


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("phase_fraction", [0.0, 0.2, 0.3, -0.3])
def test_pairs_are_the_nearest_frames_within_half_a_period(seed: int, phase_fraction: float) -> None:
    # phase + 2·jitter stays under half a period, so the same slot is always the nearest partner
    rng = np.random.default_rng(seed)
    jitter = 4_000_000
    left, lslots = stream(300, PERIOD, 0, jitter, 0.07, rng)
    right, rslots = stream(300, PERIOD, int(phase_fraction * PERIOD), jitter, 0.07, rng)
    pairer, pairs = run_pairer(left, right, PERIOD // 2, rng)
    lslot = dict(zip(left, lslots))
    rslot = dict(zip(right, rslots))
    # every pair is one capture slot, within tolerance
    for lt, rt in pairs:
        assert abs(rt - lt) <= PERIOD // 2
        assert lslot[lt] == rslot[rt]
    # and every slot both cameras delivered was paired (phase + jitter < half a period)
    both = set(lslots) & set(rslots)
    assert len(pairs) == len(both)
    stats = pairer.stats()
    assert stats.pairs == len(pairs)
    assert stats.unmatched_left + stats.pairs == len(left) - pending(pairer, "left")
    assert stats.unmatched_right + stats.pairs == len(right) - pending(pairer, "right")
    assert stats.max_abs_offset_ns <= int(abs(phase_fraction) * PERIOD) + 2 * jitter


def pending(pairer: FramePairer, side: str) -> int:
    return len(pairer._left if side == "left" else pairer._right)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10**6), drop=st.floats(0, 0.5), jitter_ms=st.floats(0, 12),
       phase=st.floats(-0.4, 0.4))
def test_pairing_never_pairs_beyond_the_limit_or_twice(seed: int, drop: float, jitter_ms: float, phase: float) -> None:
    rng = np.random.default_rng(seed)
    left, _ = stream(80, PERIOD, 10**9, int(jitter_ms * 1e6), drop, rng)
    right, _ = stream(80, PERIOD, 10**9 + int(phase * PERIOD), int(jitter_ms * 1e6), drop, rng)
    _pairer, pairs = run_pairer(left, right, PERIOD // 2, rng)
    assert all(abs(r - lt) <= PERIOD // 2 for lt, r in pairs)
    assert len({lt for lt, _ in pairs}) == len(pairs) == len({r for _, r in pairs})
    # pairs come out in time order
    assert [lt for lt, _ in pairs] == sorted(lt for lt, _ in pairs)


def test_a_stalled_camera_does_not_grow_the_queue_forever() -> None:
    pairer = FramePairer(PERIOD // 2, max_queue=4)
    for k in range(20):
        assert pairer.push("left", frame(k * PERIOD)) == []
    assert pending(pairer, "left") == 4 and pairer.unmatched_left == 16
    out = pairer.push("right", frame(19 * PERIOD + 1_000_000))
    assert len(out) == 1 and out[0][0].device_time_ns == 19 * PERIOD


def test_out_of_order_frames_are_refused_and_pair_capture_checks_shapes() -> None:
    pairer = FramePairer(PERIOD // 2)
    pairer.push("left", frame(2 * PERIOD))
    assert pairer.push("left", frame(PERIOD)) == []
    assert pairer.out_of_order == 1
    cap = pair_capture(frame(100), frame(130))
    assert cap.device_time_ns == 100 and cap.offset_ns == 30
    with pytest.raises(ProtocolError, match="differ in size"):
        pair_capture(frame(100), frame(130, shape=(4, 8)))
