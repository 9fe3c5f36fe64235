"""Fixtures of the stereo tests: real data from ../shared (skipped with a reason when absent)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from shared_paths import SHARED_DATA

SHARED_STEREO = SHARED_DATA / "stereo"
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
