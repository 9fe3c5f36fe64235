"""Architecture rules: fusion/ and modelers/ are pure numerics; drivers never import fusion or modelers."""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]

# What pure numerics may import from headrig: messages, the error tree, and each other's geometry.
PURE_ALLOWED_HEADRIG = ("headrig.messages", "headrig.errors", "headrig.fusion", "headrig.modelers")
# Never in fusion/ or modelers/: devices, transports, MCAP, files/CLI.
FORBIDDEN_EXTERNAL = ("serial", "evdev", "usb", "mcap", "mcap_ros2", "rosbags", "foxglove", "socket")


def imports_of(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), filename=str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.lineno, node.module))
        elif isinstance(node, ast.ImportFrom) and node.level > 0:
            out.append((node.lineno, "." * node.level + (node.module or "")))
    return out


def violations(folder: str, check) -> list[str]:
    bad = []
    for path in sorted((REPO / folder).rglob("*.py")):
        for line, name in imports_of(path):
            why = check(name)
            if why:
                bad.append(f"{path.relative_to(REPO)}:{line}: imports {name} ({why})")
    return bad


def pure_check(name: str) -> str | None:
    top = name.split(".")[0]
    if top in FORBIDDEN_EXTERNAL:
        return "device/transport/MCAP library in pure numerics"
    if name.startswith("headrig") and not name.startswith(PURE_ALLOWED_HEADRIG):
        return "only headrig.messages, errors, fusion, modelers are allowed"
    if name.startswith("headrig.drivers"):
        return "drivers"
    return None


def driver_check(name: str) -> str | None:
    if name.startswith(("headrig.fusion", "headrig.modelers")):
        return "drivers must not depend on fusion or modelers"
    return None


def test_fusion_is_pure() -> None:
    assert violations("fusion", pure_check) == []


def test_modelers_are_pure() -> None:
    assert violations("modelers", pure_check) == []


def test_drivers_do_not_import_fusion_or_modelers() -> None:
    assert violations("drivers", driver_check) == []


def test_the_rule_catches_a_violation(tmp_path: Path) -> None:
    bad = tmp_path / "bad.py"
    bad.write_text("import serial\nfrom headrig.recorder import write_log\nfrom headrig.messages import Image\n")
    found = [pure_check(n) for _, n in imports_of(bad)]
    assert found[0] and found[1] and found[2] is None
