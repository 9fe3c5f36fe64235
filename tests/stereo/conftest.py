"""Fixtures of the stereo tests: real data from ../shared (skipped with a reason when absent)."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pytest


def _shared_stereo() -> Path:
    """``$HEADRIG_SHARED_DATA/stereo``, else ``shared/data/stereo`` beside the repository (or beside an
    ancestor folder, for a git worktree)."""
    if os.environ.get("HEADRIG_SHARED_DATA"):
        return Path(os.environ["HEADRIG_SHARED_DATA"]) / "stereo"
    repo = Path(__file__).resolve().parents[2]
    for base in repo.parents:
        candidate = base / "shared" / "data" / "stereo"
        if candidate.is_dir():
            return candidate
    return repo.parent / "shared" / "data" / "stereo"


SHARED_STEREO = _shared_stereo()
EUROC = SHARED_STEREO / "euroc_v101_micro"
MIDDLEBURY = SHARED_STEREO / "middlebury2014_motorcycle_quarter"


def _need(path: Path, what: str) -> Path:
    if not path.is_dir():
        pytest.skip(f"{what} not available: {path} is absent (it lives in the project's shared data, "
                    "not in a fresh clone)")
    return path


@pytest.fixture(scope="session")
def euroc_root() -> Path:
    """The EuRoC V1_01_easy micro-excerpt (../shared/data/stereo/euroc_v101_micro)."""
    return _need(EUROC, "EuRoC V1_01 micro-excerpt")


@pytest.fixture(scope="session")
def middlebury() -> dict[str, np.ndarray]:
    """Middlebury 2014 Motorcycle, quarter size: RGB left/right and ground-truth disparity (inf = invalid)."""
    root = _need(MIDDLEBURY, "Middlebury 2014 Motorcycle pair")
    left = cv2.cvtColor(cv2.imread(str(root / "motorcycle_left.png")), cv2.COLOR_BGR2RGB)
    right = cv2.cvtColor(cv2.imread(str(root / "motorcycle_right.png")), cv2.COLOR_BGR2RGB)
    disp = np.load(root / "motorcycle_disp.npz")["arr_0"]
    return {"left": left, "right": right, "disparity": disp}


@pytest.fixture(autouse=True)
def one_opencv_thread():
    """Tests share two cores with other work: keep OpenCV on one thread."""
    before = cv2.getNumThreads()
    cv2.setNumThreads(1)
    yield
    cv2.setNumThreads(before)
