"""Small point-set helpers that stay fast on a busy machine.

``N×3 @ 3×3`` goes through BLAS, whose threads fight other processes on a shared 2-core machine
(measured: 3 ms alone, 70–120 ms under load for 70 000 points); OpenCV's ``transform`` does the same
in ~0.15 ms without threads contending.
"""

from __future__ import annotations

import cv2
import numpy as np


def transform_points(points: np.ndarray, rotation: np.ndarray, translation: np.ndarray | None = None
                     ) -> np.ndarray:
    """``points @ rotation.T + translation`` for N×3 float64 points."""
    pts = np.ascontiguousarray(points, dtype=np.float64)
    if pts.size == 0:
        return pts.reshape(-1, 3)
    m = np.zeros((3, 4))
    m[:, :3] = rotation
    if translation is not None:
        m[:, 3] = translation
    return cv2.transform(pts.reshape(-1, 1, 3), m).reshape(-1, 3)


def project_on(points: np.ndarray, vector: np.ndarray) -> np.ndarray:
    """``points @ vector`` for N×3 points without BLAS."""
    return points[:, 0] * vector[0] + points[:, 1] * vector[1] + points[:, 2] * vector[2]
