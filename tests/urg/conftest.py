"""Fixtures for the URG tests: where the licence-clear fixtures and the shared recordings live."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
FIXTURES = REPO / "tests" / "data" / "urg"


def shared_data_root() -> Path | None:
    """``shared/data`` next to the repository (``../shared``; one level further up for a git worktree under
    ``wt/``), or ``$HEADRIG_SHARED_DATA``."""
    env = os.environ.get("HEADRIG_SHARED_DATA")
    candidates = [Path(env)] if env else []
    candidates += [REPO.parent / "shared" / "data", REPO.parent.parent / "shared" / "data"]
    for c in candidates:
        if c.is_dir():
            return c
    return None


def _shared(sub: str) -> Path:
    root = shared_data_root()
    if root is None or not (root / sub).is_dir():
        pytest.skip(f"../shared/data/{sub} is not here (a fresh clone has no shared recordings)")
    return root / sub


@pytest.fixture
def scip_dir() -> Path:
    """The real SCIP captures with their independently decoded ``.expected.json`` (read in place)."""
    return _shared("scip")


@pytest.fixture
def lrf_dir() -> Path:
    """The BreezySLAM URG-04LX logs (LGPL-3.0, read in place)."""
    return _shared("lrf")


@pytest.fixture
def fixtures() -> Path:
    return FIXTURES
