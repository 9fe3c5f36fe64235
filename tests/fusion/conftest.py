"""Fixtures for the fusion tests."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture
def stereo_data(shared_data: Path) -> Path:
    """``../shared/data/stereo`` or skip (its licences do not allow copying it into the repository)."""
    path = shared_data / "stereo"
    if not path.is_dir():
        pytest.skip(f"shared stereo data not found at {path}")
    return path
