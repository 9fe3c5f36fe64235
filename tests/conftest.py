"""Shared test helpers."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def find_shared_data() -> Path | None:
    """``shared/data`` beside the repository (or beside one of its parents, for git worktrees), or
    ``$HEADRIG_SHARED_DATA``; None when absent (a user's fresh clone has none)."""
    env = os.environ.get("HEADRIG_SHARED_DATA")
    if env:
        return Path(env) if Path(env).is_dir() else None
    for parent in REPO.parents:
        candidate = parent / "shared" / "data"
        if candidate.is_dir():
            return candidate
    return None


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Path of ``../shared/data``; skips the test with a clear reason when it is not there."""
    path = find_shared_data()
    if path is None:
        pytest.skip("../shared/data (the project's licensed real recordings) is not next to this checkout")
    return path
