"""Joint estimators and joint-type selection: synthetic tracks with known axes, and Sturm's real tracks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from headrig.modelers.articulated.joints import (
    axis_angle_error_deg,
    estimate_prismatic,
    estimate_revolute,
    line_distance,
    parse_track_text,
    rotation_about,
    select_joint_model,
)

TRACKS = Path(__file__).resolve().parents[2] / "data" / "articulation" / "sturm"
REVOLUTE_FOLDERS = ("left_door", "right_door", "dishwasher", "microwave")
PRISMATIC_FOLDERS = ("drawer", "drawer_one", "sliding_cabinet")


def door_track(seed: int, noise_mm: float, n: int = 98, radius: float = 300.0, sweep_deg: float = 90.0):
    """Centres and normals of a door face rotating about a tilted axis, with isotropic centre noise."""
    rng = np.random.default_rng(seed)
    axis = Rotation.from_euler("xy", rng.uniform(-10, 10, 2), degrees=True).apply([0.0, 0.0, 1.0])
    point = rng.uniform(-500, 500, 3)
    start = np.cross(axis, [1.0, 0.0, 0.0])
    start /= np.linalg.norm(start)
    angles = np.radians(np.linspace(0.0, sweep_deg, n))
    centres = np.array([point + rotation_about(axis, a) @ (radius * start) for a in angles])
    normals = np.array([rotation_about(axis, a) @ np.cross(axis, start) for a in angles])
    centres += rng.normal(0.0, noise_mm, centres.shape)
    nn = normals + rng.normal(0.0, np.radians(0.5), normals.shape)
    return centres, nn / np.linalg.norm(nn, axis=1, keepdims=True), point, axis


@pytest.mark.parametrize("seed", range(6))
def test_wide_baseline_revolute_axis_within_1_deg_and_5_mm_at_5_mm_noise(seed):
    centres, normals, point, axis = door_track(seed, 5.0)
    fit = estimate_revolute(centres, normals, "wide")
    assert axis_angle_error_deg(fit.axis_dir, axis) <= 1.0
    assert line_distance(fit.axis_point, fit.axis_dir, point, axis) <= 5.0
    assert abs(np.degrees(np.ptp(fit.angles_rad)) - 90.0) <= 2.0
    assert fit.axis_dir @ axis > 0          # opening is a positive rotation


def test_paper_bisector_mode_is_exact_without_noise_and_degrades_with_it():
    centres, normals, point, axis = door_track(0, 0.0)
    exact = estimate_revolute(centres, normals, "bisector")
    assert axis_angle_error_deg(exact.axis_dir, axis) < 0.01
    assert line_distance(exact.axis_point, exact.axis_dir, point, axis) < 0.1
    errors = []
    for seed in range(10):
        c, n, _p, a = door_track(seed, 5.0)
        errors.append(axis_angle_error_deg(estimate_revolute(c, n, "bisector").axis_dir, a))
    wide = [axis_angle_error_deg(estimate_revolute(*door_track(s, 5.0)[:2], "wide").axis_dir, door_track(s, 5.0)[3])
            for s in range(10)]
    assert np.median(errors) > 2 * np.median(wide)       # the reason the robust fit is the default


def test_prismatic_direction_and_travel():
    rng = np.random.default_rng(3)
    direction = np.array([0.1, -1.0, 0.05])
    direction /= np.linalg.norm(direction)
    s = np.linspace(0.0, 350.0, 60)
    centres = np.array([100.0, 200.0, 800.0]) + np.outer(s, direction) + rng.normal(0, 4.0, (60, 3))
    fit = estimate_prismatic(centres)
    assert axis_angle_error_deg(fit.direction, direction) < 1.5
    assert abs(np.ptp(fit.states_mm) - 350.0) < 10.0
    # the front normal known precisely and the offsets of its plane: travel from the planes
    fit2 = estimate_prismatic(centres, direction, (centres - centres[0]) @ direction)
    assert axis_angle_error_deg(fit2.direction, direction) < 0.01


def test_bad_estimator_names_and_short_tracks_are_errors():
    centres, normals, *_ = door_track(0, 1.0)
    with pytest.raises(ValueError, match="wide"):
        estimate_revolute(centres, normals, "magic")
    with pytest.raises(ValueError, match="at least 3"):
        estimate_revolute(centres[:2], normals[:2])
    with pytest.raises(ValueError, match="at least 4"):
        select_joint_model(centres[:3])


def test_model_selection_on_synthetic_tracks():
    centres, normals, *_ = door_track(1, 2.0)
    assert select_joint_model(centres).joint == "revolute"
    assert select_joint_model(centres, normals[:, None, :]).joint == "revolute"
    rng = np.random.default_rng(0)
    line = np.outer(np.linspace(0, 400, 80), [0.0, 1.0, 0.0]) + rng.normal(0, 2.0, (80, 3))
    still = np.tile(normals[0], (80, 1))
    assert select_joint_model(line).joint == "prismatic"
    assert select_joint_model(line, still[:, None, :]).joint == "prismatic"
    static = rng.normal(0, 2.0, (80, 3))
    assert select_joint_model(static).joint == "rigid"


def test_parse_track_text_rejects_garbage_with_the_line_number():
    pos, quat = parse_track_text("0.1 0.2 0.3\n0.2 0.2 0.3\n")
    assert pos.shape == (2, 3) and quat is None and pos[0, 0] == pytest.approx(100.0)
    with pytest.raises(ValueError, match="line 2"):
        parse_track_text("0.1 0.2 0.3\n0.1 0.2\n")
    with pytest.raises(ValueError, match="line 1"):
        parse_track_text("a b c\n")
    with pytest.raises(ValueError, match="no track"):
        parse_track_text("\n\n")


def _expected_type(path: Path) -> str | None:
    parts = path.parts
    if any(p in REVOLUTE_FOLDERS for p in parts) or path.name == "door.txt":
        return "revolute"
    if any(p in PRISMATIC_FOLDERS for p in parts) or path.name == "drawer.txt":
        return "prismatic"
    return None


def _choose(path: Path) -> str:
    pos, quat = parse_track_text(path.read_text())
    orient = None
    if quat is not None:
        orient = np.transpose(Rotation.from_quat(quat).as_matrix(), (0, 2, 1))
    return select_joint_model(pos, orient).joint


@pytest.mark.parametrize("path", sorted(p for p in TRACKS.rglob("*") if p.suffix in (".log", ".txt")),
                         ids=lambda p: str(p.relative_to(TRACKS)))
def test_copied_sturm_tracks_get_their_folders_type(path):
    expected = _expected_type(path)
    assert expected is not None
    assert _choose(path) == expected


def test_every_sturm_track_of_the_named_folders(shared_data):
    root = shared_data / "articulation" / "sturm_articulation"
    if not root.is_dir():
        pytest.skip(f"Sturm's articulation logs not found under {root}")
    files = [p for p in root.rglob("*") if p.suffix in (".log", ".txt") and _expected_type(p) is not None]
    assert len(files) >= 80          # doors, dishwashers, microwaves, drawers, sliding cabinets
    wrong = [str(p.relative_to(root)) for p in files if _choose(p) != _expected_type(p)]
    assert wrong == []
