"""The shared numerics of the point-cloud modelers: particle search, plane segment and rectangle finders,
planar symmetry, inverse-depth plane fits, ray projection and contours — on synthetic points with noise
and outliers, across seeds."""

from __future__ import annotations

import numpy as np
import pytest

from headrig.modelers.particle import maximise, resample_indices
from headrig.modelers.planes import (
    extremal_contour_points,
    find_plane,
    find_rectangle,
    intersect_rays,
    plane_axes,
    plane_from_points_svd,
    plane_inverse_depth,
    soft_score,
)
from headrig.modelers.symmetry import find_symmetry, symmetry_score


def rectangle_outline(rng: np.random.Generator, w: float, h: float, n: int, angle: float = 0.0,
                      centre: tuple[float, float] = (0.0, 0.0), noise: float = 1.0) -> np.ndarray:
    t = rng.uniform(0, 2 * (w + h), n)
    x = np.where(t < w, t - w / 2, np.where(t < w + h, w / 2, np.where(t < 2 * w + h, w / 2 - (t - w - h), -w / 2)))
    y = np.where(t < w, -h / 2, np.where(t < w + h, -h / 2 + (t - w), np.where(t < 2 * w + h, h / 2,
                                                                              h / 2 - (t - 2 * w - h))))
    p = np.column_stack([x, y]) + rng.normal(0, noise, (n, 2))
    c, s = np.cos(angle), np.sin(angle)
    return p @ np.array([[c, s], [-s, c]]) + np.asarray(centre)


def test_particle_search_finds_the_peak_and_is_reproducible() -> None:
    target = np.array([12.0, -7.0, 3.0])

    def score(p: np.ndarray) -> np.ndarray:
        return -np.sum((p - target) ** 2, axis=1)

    runs = []
    for _ in range(2):
        rng = np.random.default_rng(5)
        init = rng.uniform(-50, 50, (20, 3))
        runs.append(maximise(score, init, 10.0, 80, rng, shrink=0.92, min_sigma=0.01))
    assert np.allclose(runs[0].params, target, atol=0.1)
    assert np.array_equal(runs[0].params, runs[1].params)  # same seed, same answer
    assert list(runs[0].history) == sorted(runs[0].history)  # elitism: never worse


def test_resampling_is_filterpy_and_leaves_numpy_global_state_alone() -> None:
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    w = np.array([0.0, 0.0, 1.0, 0.0])
    idx = resample_indices(w, np.random.default_rng(1))
    assert np.all(idx == 2)
    assert np.array_equal(np.random.get_state()[1], before)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_plane_finder_with_outliers(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    u, v = plane_axes(n)
    q = rng.uniform(-400, 400, (2500, 2))
    pts = q[:, :1] * u + q[:, 1:] * v + n * 700 + np.outer(rng.normal(0, 3, 2500), n)
    pts = np.vstack([pts, rng.uniform(-800, 800, (1200, 3))])  # 32 % outliers
    plane = find_plane(pts, rng)
    assert plane is not None
    assert np.degrees(np.arccos(min(1.0, abs(plane.normal @ n)))) < 0.5
    assert abs(abs(plane.offset_mm) - 700) < 1.5


def test_vertical_plane_finder_ignores_a_bigger_floor() -> None:
    rng = np.random.default_rng(3)
    floor = np.column_stack([rng.uniform(-2000, 2000, 6000), rng.uniform(0, 3000, 6000), rng.normal(0, 3, 6000)])
    wall = np.column_stack([rng.uniform(-1000, 1000, 2000), 2000 + rng.normal(0, 3, 2000),
                            rng.uniform(0, 1500, 2000)])
    plane = find_plane(np.vstack([floor, wall]), rng, containing=np.array([0, 0, 1.0]), max_tilt_deg=3.0)
    assert plane is not None
    assert abs(plane.normal[2]) < 0.05 and abs(abs(plane.normal[1]) - 1) < 1e-3
    assert abs(abs(plane.offset_mm) - 2000) < 2


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_inverse_depth_fit_removes_the_ray_noise_bias(seed: int) -> None:
    """A plane seen at 53° from 2 m: stereo noise along the rays tilts a least-squares normal by ~2°;
    the inverse-depth fit stays within 0.5°."""
    rng = np.random.default_rng(seed)
    n = np.array([0.8, 0.0, -0.6])
    u, v = plane_axes(n)
    q = rng.uniform(-300, 300, (3000, 2))
    pts = np.array([0.0, 0.0, 2000.0]) + q[:, :1] * u + q[:, 1:] * v
    fb = 374.0 * 90.0
    disp = fb / pts[:, 2] + rng.normal(0, 0.4, len(pts))
    noisy = pts * ((fb / disp) / pts[:, 2])[:, None]
    inv = plane_inverse_depth(noisy)
    assert inv is not None
    err_inv = np.degrees(np.arccos(abs(inv[0] @ n)))
    err_svd = np.degrees(np.arccos(abs(plane_from_points_svd(noisy)[0] @ n)))
    assert err_inv < 0.5
    assert err_svd > 1.5  # the bias this fit exists to remove


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_rectangle_finder_with_clutter(seed: int) -> None:
    rng = np.random.default_rng(seed)
    w, h, ang = rng.uniform(80, 400), rng.uniform(80, 400), rng.uniform(-np.pi, np.pi)
    pts = np.vstack([rectangle_outline(rng, w, h, 1500, ang, (30.0, -20.0)),
                     rng.uniform(-60, 60, (400, 2)) + np.array([30.0, -20.0])])  # texture inside
    rect = find_rectangle(pts, rng)
    assert rect is not None
    assert sorted([rect.width, rect.height]) == pytest.approx(sorted([w, h]), abs=1.0)
    assert np.allclose(rect.center, (30.0, -20.0), atol=1.0)


def test_rectangle_bottom_pinned_and_containment() -> None:
    rng = np.random.default_rng(7)
    outline = rectangle_outline(rng, 200, 300, 1200, 0.0, (0.0, 150.0))
    keep = ~((outline[:, 1] < 5) & (np.abs(outline[:, 0]) < 70))  # a hand hides the bottom's middle
    line = np.column_stack([rng.uniform(-35, 35, 120), np.full(120, 40.0)])  # the hand's top edge
    pts = np.vstack([outline[keep], line])
    rect = find_rectangle(pts, rng, angle_rad=0.0, fix_angle=True, containment=1.0)
    assert rect is not None and rect.height == pytest.approx(300, abs=2.0)
    pinned = find_rectangle(outline[outline[:, 1] > 50], rng, angle_rad=0.0, fix_angle=True, bottom=0.0)
    assert pinned is not None and pinned.height == pytest.approx(300, abs=2.0)


def test_symmetry_line_of_a_partly_hidden_face_and_a_box_plane() -> None:
    rng = np.random.default_rng(2)
    face = rectangle_outline(rng, 300, 200, 3000, 0.4, (30.0, -10.0))
    local = (face - (30.0, -10.0)) @ np.array([[np.cos(0.4), -np.sin(0.4)], [np.sin(0.4), np.cos(0.4)]])
    face = face[~((local[:, 1] < -60) & (local[:, 0] > -120) & (local[:, 0] < -20))]
    sym = find_symmetry(face, rng)
    assert sym is not None
    # the mirror line is one of the rectangle's two axes
    axes = [np.array([np.cos(0.4), np.sin(0.4)]), np.array([-np.sin(0.4), np.cos(0.4)])]
    assert max(abs(sym.normal @ a) for a in axes) > np.cos(np.radians(1.5))
    assert symmetry_score(face, sym.normal, sym.offset_mm) > 0.8
    box = rng.uniform(-1, 1, (5000, 3)) * [150, 100, 50]
    k = rng.integers(0, 3, 5000)
    box[np.arange(5000), k] = np.sign(box[np.arange(5000), k]) * np.array([150, 100, 50])[k]
    plane = find_symmetry(box, rng, directions=120, offsets=5)
    assert plane is not None and np.max(np.abs(plane.normal)) > np.cos(np.radians(2))


def test_extremal_contour_keeps_the_outline_and_drops_texture() -> None:
    rng = np.random.default_rng(0)
    outline = rectangle_outline(rng, 200, 120, 2000, noise=0.5)
    texture = rng.uniform(-80, 80, (1500, 2)) * [1, 0.4]
    pts = np.vstack([outline, texture])
    idx = extremal_contour_points(pts, strip_mm=3.0, isolation_mm=6.0, depth_mm=3.0)
    assert np.mean(idx < len(outline)) > 0.97
    assert len(idx) > 0.6 * len(outline)


def test_rays_meet_the_plane_where_the_image_says() -> None:
    rng = np.random.default_rng(1)
    truth = np.column_stack([rng.uniform(-200, 200, 50), rng.uniform(-200, 200, 50), np.full(50, 800.0)])
    noisy = truth * rng.uniform(0.9, 1.1, (50, 1))  # depth error only: along each ray from the origin
    on = intersect_rays(np.zeros(3), noisy, np.array([0, 0, 1.0]), 800.0)
    assert np.allclose(on, truth, atol=1e-6)
    assert soft_score(np.zeros(3)) == pytest.approx(3.0)


def test_symmetry_grid_lookup_agrees_with_the_kd_tree() -> None:
    """2-D symmetry scores come from a distance grid; they must match the exact KD-tree test but for
    points within a fraction of the tolerance of its edge."""
    from headrig.modelers.symmetry import SymmetryScorer

    rng = np.random.default_rng(3)
    t = rng.uniform(0, 1, 600)
    outline = np.column_stack([np.where(t < 0.5, rng.uniform(-80, 80, 600), rng.choice([-80, 80], 600)),
                               np.where(t < 0.5, rng.choice([-50, 50], 600), rng.uniform(-50, 50, 600))])
    outline += rng.normal(0, 1.0, outline.shape)
    grid = SymmetryScorer(outline, 2.5, np.random.default_rng(0), 400)
    exact = SymmetryScorer(outline, 2.5, np.random.default_rng(0), 400)
    exact._grid = None
    angles = rng.uniform(0, np.pi, 50)
    normals = np.column_stack([np.cos(angles), np.sin(angles)])
    offsets = rng.uniform(-20, 20, 50)
    assert grid._grid is not None
    assert np.abs(grid.scores(normals, offsets) - exact.scores(normals, offsets)).max() < 0.05
    assert grid.scores(np.array([[1.0, 0.0]]), np.array([0.0]))[0] > 0.8  # the rectangle's own axis
