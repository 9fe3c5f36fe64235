"""Rig config: TOML into frozen dataclasses; unknown keys name the key and the file; documented defaults."""

from __future__ import annotations

from pathlib import Path

import pytest

from headrig.config import RecorderConfig, load_rig
from headrig.errors import ConfigError

GOOD = """
[rig]
name = "r"
[[device]]
name = "laser_horizontal"
kind = "pattern"
options = { imu_hz = 0.0 }
[device.extrinsics]
translation_mm = [50, 0, 100]
rpy_deg = [0, 0, 0]
[modes]
buttons = { KEY_VOLUMEUP = "room", KEY_ENTER = "record_toggle" }
"""


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "rig.toml"
    p.write_text(text)
    return p


def test_good_config_loads_with_defaults(tmp_path: Path) -> None:
    rig = load_rig(write(tmp_path, GOOD))
    dev = rig.device("laser_horizontal")
    assert dev.frame_id == "laser_horizontal" and dev.extrinsics.translation_mm == (50.0, 0.0, 100.0)
    assert rig.recorder == RecorderConfig()  # every key has a default
    assert rig.modes.buttons["KEY_VOLUMEUP"] == "room"


@pytest.mark.parametrize(("text", "needle"), [
    (GOOD + "\n[recorder]\nchunk_size = 5\n", "unknown key 'chunk_size'"),
    (GOOD.replace("options = { imu_hz = 0.0 }", "options = { imu_rate = 1.0 }"), "unknown key 'imu_rate'"),
    (GOOD.replace('name = "r"', 'name = "r"\ncolour = 1'), "unknown key 'colour'"),
    (GOOD + "\n[recorder]\ncompression = 'lz4'\n", "expected one of 'zstd', 'none'"),
    (GOOD + "\n[recorder]\nflush_interval_s = 'often'\n", "expected a number"),
    (GOOD.replace('"room"', '"kitchen"'), "expected a mode"),
    (GOOD.replace('kind = "pattern"', 'kind = "lidar9000"'), "unknown device kind 'lidar9000'"),
    (GOOD.replace("[50, 0, 100]", "[50, 0]"), "expected an array of 3 values"),
    ("[rig\nname=", "not valid TOML"),
])
def test_bad_config_names_key_and_file(tmp_path: Path, text: str, needle: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        load_rig(path)
    assert needle in str(err.value) and str(path) in str(err.value)


def test_missing_file_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        load_rig(tmp_path / "nope.toml")


def test_shipped_rig_files_load() -> None:
    from headrig.cli.run import default_rig_path

    repo = Path(__file__).resolve().parents[2]
    paper = load_rig(repo / "recordings" / "rig.toml")
    assert {d.kind for d in paper.devices} == {"stereo", "urg", "imu", "remote"}
    lasers = [d for d in paper.devices if d.kind == "urg"]
    assert len(lasers) == 2 and len({d.options["serial"] for d in lasers}) == 2
    assert load_rig(default_rig_path()).devices[0].kind == "pattern"
