"""Scene files: every documented key loads, mistakes are reported with the key and the file."""

from __future__ import annotations

from pathlib import Path

import pytest

from headrig.errors import ConfigError
from headrig.sim.scene import load_scene

from .conftest import scene_from

REPO = Path(__file__).resolve().parents[2]


def test_shipped_scenes_load():
    for path in sorted((REPO / "recordings").glob("*.toml")):
        if path.name == "rig.toml":
            continue
        scene = load_scene(path)
        assert scene.room.size_mm[0] > 0, path


def test_office_has_the_papers_sizes(office_path):
    s = load_scene(office_path)
    assert s.room.size_mm[:2] == (9750.0, 5000.0)
    d = s.door[0]
    assert (d.width_mm, d.height_mm, d.offset_mm, d.knob_height_mm) == (800.0, 2320.0, 2400.0, 920.0)
    t = s.table[0]
    assert (t.size_mm, t.height_mm) == ((1250.0, 800.0), 700.0)
    f = s.furniture[0]
    assert (f.size_mm[0], f.size_mm[2]) == (580.0, 1730.0)
    assert (s.cylinder[0].diameter_mm, s.cylinder[0].height_mm) == (65.0, 165.0)
    assert s.articulated and s.box


def test_unknown_key_names_the_key_and_the_file(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('[room]\nsize_mm = [5000, 4000, 2500]\nsize_m = 3\n')
    with pytest.raises(ConfigError) as exc:
        load_scene(p)
    assert "size_m" in str(exc.value) and str(p) in str(exc.value)


def test_unknown_key_in_an_array_of_tables(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('[[door]]\nwall = "y0"\noffset_mm = 100\nknob_mm = 900\n')
    with pytest.raises(ConfigError) as exc:
        load_scene(p)
    assert "knob_mm" in str(exc.value) and "[[door]] #1" in str(exc.value) and str(p) in str(exc.value)


def test_unknown_top_level_key(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('[lights]\nn = 2\n')
    with pytest.raises(ConfigError, match="'lights'"):
        load_scene(p)


@pytest.mark.parametrize("text, fragment", [
    ('[[door]]\nwall = "y0"\noffset_mm = 5800\nwidth_mm = 800', "longer than wall y0"),
    ('[[door]]\nwall = "q1"\noffset_mm = 10', "expected one of"),
    ('[[table]]\ncenter_mm = [200, 200]\nsize_mm = [1200, 800]', "sticks out of the room"),
    ('[operator]\nstart_mm = [9000, 100]', "outside the room"),
    ('[[door]]\nwall = "y0"\noffset_mm = 100\nknob_height_mm = 2500', "knob_height_mm"),
    ('[[articulated]]\nwall = "x0"\noffset_mm = 100\nbody_size_mm = [600, 600, 900]\n'
     'part_size_mm = [700, 20, 300]', "must fit"),
    ('[[furniture]]\nwall = "y1"\noffset_mm = 0\nsize_mm = [900, 400, 1800]\n'
     '[[articulated]]\nwall = "y1"\noffset_mm = 500', "overlap on wall y1"),
    ('[room]\nsize_mm = [5000, 4000]', "expected an array of 3"),
    ('seed = -1\n[room]\nsize_mm = [6000, 4000, 2500]', "non-negative"),
])
def test_layout_and_value_errors(text, fragment):
    base = "" if text.startswith(("[room]", "seed")) else "[room]\nsize_mm = [6000, 4000, 2500]\n"
    with pytest.raises(ConfigError) as exc:
        scene_from(base + text, "scene.toml")
    assert fragment in str(exc.value)
    assert "scene.toml" in str(exc.value)


def test_world_is_the_scene_shifted_to_the_start_point():
    s = scene_from('[room]\nsize_mm = [6000, 4000, 2500]\n[operator]\nstart_mm = [1000, 1500]\n')
    assert s.scene_to_world([1000, 1500, 0]) == [0.0, 0.0, 0.0]
    assert s.scene_to_world([6000, 4000]) == [5000.0, 2500.0]
    assert s.world_from_scene_mm == (-1000.0, -1500.0, 0.0)


def test_defaults_start_in_the_room_centre():
    s = scene_from('[room]\nsize_mm = [6000, 4000, 2500]\n')
    assert s.start_mm == (3000.0, 2000.0)
