"""Small scenes for the simulator's tests."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from headrig.sim.scene import Scene, parse_scene

BARE_ROOM = """
seed = 3
name = "bare"
[room]
size_mm = [6000, 4000, 2500]
decor = false
[operator]
start_mm = [3000, 2000]
head_motion = 0.0
"""


def scene_from(text: str, source: str = "test.toml") -> Scene:
    import tomllib

    return parse_scene(tomllib.loads(textwrap.dedent(text)), source)


@pytest.fixture
def bare_room() -> Scene:
    return scene_from(BARE_ROOM)


@pytest.fixture
def office_path() -> Path:
    return Path(__file__).resolve().parents[2] / "recordings" / "office.toml"
