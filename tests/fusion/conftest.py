"""Fixtures for the fusion tests."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def stereo_data() -> Path:
    """``../shared/data/stereo`` (or ``$HEADRIG_SHARED_DATA/stereo``, as the ``shared_data`` fixture finds
    it), session-scoped so expensive runs over it can be module fixtures; skips when absent (its licences
    do not allow copying it into the repository)."""
    path = Path(os.environ.get("HEADRIG_SHARED_DATA", REPO.parent / "shared" / "data")) / "stereo"
    if not path.is_dir():
        pytest.skip(f"shared stereo data not available: {path} does not exist (set HEADRIG_SHARED_DATA)")
    return path
