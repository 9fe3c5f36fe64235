"""Fixtures for the fusion tests: the read-only shared data next to the repository."""

from __future__ import annotations

from pathlib import Path

import pytest


def _find_shared_data() -> Path:
    """``<repo>/../shared/data`` — present on the project's machines, absent in a user's fresh clone.

    A git worktree may sit a level deeper than the main checkout, so every ancestor is tried.
    """
    repo = Path(__file__).resolve().parents[2]
    for ancestor in repo.parents:
        candidate = ancestor / "shared" / "data"
        if candidate.is_dir():
            return candidate
    return repo.parent / "shared" / "data"


SHARED_DATA = _find_shared_data()


@pytest.fixture
def stereo_data() -> Path:
    """``../shared/data/stereo`` or skip (its licences do not allow copying it into the repository)."""
    path = SHARED_DATA / "stereo"
    if not path.is_dir():
        pytest.skip(f"shared stereo data not found at {path} (only on the project's machines)")
    return path
