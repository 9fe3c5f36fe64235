"""Fixtures for the URG tests: the licence-clear fixtures in tests/data/urg and the shared recordings
(found by the top-level ``shared_data`` fixture; skipped with a reason when absent)."""

from __future__ import annotations

from pathlib import Path

import pytest

FIXTURES = Path(__file__).resolve().parents[1] / "data" / "urg"


def _sub(shared_data: Path, name: str) -> Path:
    path = shared_data / name
    if not path.is_dir():
        pytest.skip(f"{path} is not here (a fresh clone has no ../shared recordings)")
    return path


@pytest.fixture
def scip_dir(shared_data: Path) -> Path:
    """The real SCIP captures with their independently decoded ``.expected.json`` (read in place)."""
    return _sub(shared_data, "scip")


@pytest.fixture
def lrf_dir(shared_data: Path) -> Path:
    """The BreezySLAM URG-04LX logs (LGPL-3.0, read in place)."""
    return _sub(shared_data, "lrf")


@pytest.fixture
def fixtures() -> Path:
    return FIXTURES
