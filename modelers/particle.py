"""A generic particle filter that maximises a score over a parameter vector, vectorised over particles.

The paper's modelers (plane segment finder, rectangle finder, chair primitive) all search a few
continuous parameters for the maximum of a likelihood such as ``Σ exp(−0.02 d²)`` or "points inside the
primitive". This module is the shared search: each step scores every particle at once (the score function
takes a P×D array and returns P scores), turns scores into weights, resamples with filterpy's
systematic resampling and jitters the survivors with a Gaussian whose width shrinks step by step
(annealing). The best particle ever seen is kept, so a bad jitter step never loses the optimum.

Used either as a one-shot optimiser (:func:`maximise`) or as a tracker (:class:`ParticleFilter` with
``update`` once per frame and a constant jitter).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from filterpy.monte_carlo import systematic_resample

ScoreFunction = Callable[[np.ndarray], np.ndarray]
Constrain = Callable[[np.ndarray], np.ndarray]


def resample_indices(weights: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
    """Indices drawn by filterpy's systematic resampling of normalised ``weights``.

    filterpy draws its offset from numpy's legacy global generator; with ``rng`` that generator is seeded
    from ``rng`` for the call and restored afterwards, so a modeler gives the same model for the same log
    without disturbing anyone else's use of the global generator. filterpy walks the cumulative sum with
    a Python loop and can step past its end when round-off leaves the sum a hair below 1; normalising in
    float64 and retrying makes that practically impossible.
    """
    w = np.asarray(weights, dtype=np.float64)
    total = w.sum()
    if not np.isfinite(total) or total <= 0:
        return np.arange(len(w))
    w = w / total
    saved = np.random.get_state() if rng is not None else None
    try:
        for _ in range(3):
            if rng is not None:
                np.random.seed(int(rng.integers(0, 2**32 - 1)))
            try:
                return np.asarray(systematic_resample(w), dtype=np.intp)
            except IndexError:
                w = w / w.sum()
    finally:
        if saved is not None:
            np.random.set_state(saved)
    return np.argsort(-w)[np.arange(len(w)) % max(1, int(np.count_nonzero(w)))]


def score_weights(scores: np.ndarray, sharpness: float) -> np.ndarray:
    """Weights ∝ exp(sharpness · (s − max s) / spread): scale-free, so counts and sums behave alike."""
    s = np.asarray(scores, dtype=np.float64)
    finite = np.isfinite(s)
    if not finite.any():
        return np.full(len(s), 1.0 / len(s))
    s = np.where(finite, s, -np.inf)
    top = s[finite].max()
    spread = float(np.std(s[finite]))
    if spread <= 1e-12 * max(1.0, abs(top)):
        w = finite.astype(np.float64)
    else:
        w = np.exp(sharpness * (s - top) / spread)
    return w / w.sum()


@dataclass
class ParticleFilter:
    """Particles over a D-dimensional parameter vector, scored by ``score`` (P×D → P).

    ``sigma``: per-parameter jitter standard deviation used by :meth:`update`. ``constrain`` maps jittered
    particles back into their valid set (wrap an angle, normalise a normal vector, clip a size).
    """

    score: ScoreFunction
    particles: np.ndarray
    sigma: np.ndarray
    rng: np.random.Generator
    constrain: Constrain | None = None
    sharpness: float = 2.0

    def __post_init__(self) -> None:
        self.particles = np.array(self.particles, dtype=np.float64, ndmin=2)
        self.sigma = np.broadcast_to(np.asarray(self.sigma, dtype=np.float64),
                                     (self.particles.shape[1],)).copy()
        if self.constrain is not None:
            self.particles = self.constrain(self.particles)
        self.scores = np.asarray(self.score(self.particles), dtype=np.float64)
        best = int(np.nanargmax(self.scores)) if np.isfinite(self.scores).any() else 0
        self.best = self.particles[best].copy()
        self.best_score = float(self.scores[best])
        self.updates = 0

    @property
    def count(self) -> int:
        return int(self.particles.shape[0])

    def update(self, score: ScoreFunction | None = None, sigma: np.ndarray | None = None) -> float:
        """One step: resample by the current scores, jitter, rescore; returns the step's best score.

        A new ``score`` (e.g. the next frame's points) re-scores the current particles first, so the
        tracker follows a moving target; ``sigma`` overrides the jitter for this step.
        """
        if score is not None:
            self.score = score
            self.scores = np.asarray(self.score(self.particles), dtype=np.float64)
            self.best_score = -np.inf
            self._remember_best()
        step_sigma = self.sigma if sigma is None else np.asarray(sigma, dtype=np.float64)
        keep = resample_indices(score_weights(self.scores, self.sharpness), self.rng)
        moved = self.particles[keep] + self.rng.standard_normal(self.particles.shape) * step_sigma
        # The best particle so far survives unjittered (elitism), so the search never gets worse.
        moved[0] = self.best
        if self.constrain is not None:
            moved = self.constrain(moved)
        self.particles = moved
        self.scores = np.asarray(self.score(moved), dtype=np.float64)
        self.updates += 1
        return self._remember_best()

    def _remember_best(self) -> float:
        if not np.isfinite(self.scores).any():
            return self.best_score
        i = int(np.nanargmax(self.scores))
        if self.scores[i] >= self.best_score:
            self.best_score = float(self.scores[i])
            self.best = self.particles[i].copy()
        return float(self.scores[i])


@dataclass(frozen=True, slots=True)
class SearchResult:
    """The best parameter vector found, its score, and the best score after each step."""

    params: np.ndarray
    score: float
    history: tuple[float, ...]


def maximise(score: ScoreFunction, initial: np.ndarray, sigma: np.ndarray | float, iterations: int,
             rng: np.random.Generator, shrink: float = 0.85, min_sigma: np.ndarray | float = 0.0,
             constrain: Constrain | None = None, sharpness: float = 2.0,
             patience: int = 0) -> SearchResult:
    """Annealed particle search: start from ``initial`` (P×D particles) and shrink the jitter each step.

    ``sigma`` is the starting jitter (scalar or per parameter), multiplied by ``shrink`` every step down
    to ``min_sigma``. ``patience`` > 0 stops early after that many steps without improvement.
    """
    pf = ParticleFilter(score, initial, np.asarray(sigma, dtype=np.float64), rng, constrain, sharpness)
    current = pf.sigma.copy()
    floor = np.broadcast_to(np.asarray(min_sigma, dtype=np.float64), current.shape)
    history = [pf.best_score]
    stale = 0
    for _ in range(iterations):
        before = pf.best_score
        pf.update(sigma=current)
        history.append(pf.best_score)
        current = np.maximum(current * shrink, floor)
        stale = stale + 1 if pf.best_score <= before + 1e-9 * max(1.0, abs(before)) else 0
        if patience and stale >= patience:
            break
    return SearchResult(pf.best.copy(), pf.best_score, tuple(history))


def wrap_angle(angle_rad: np.ndarray) -> np.ndarray:
    """Angles wrapped into [−π, π)."""
    return (np.asarray(angle_rad) + np.pi) % (2 * np.pi) - np.pi
