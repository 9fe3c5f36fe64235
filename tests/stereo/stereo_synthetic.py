"""Synthetic images with exact ground truth for the stereo tests: checkerboard views through a known,
distorted stereo pair (for ``headrig calibrate``)."""

from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from headrig.fusion.calibration import CameraModel, StereoCalibration


def reference_calibration(width: int = 640, height: int = 480) -> StereoCalibration:
    """A plausible head: ~65° HFOV, radial-tangential distortion, 100 mm baseline, slightly toed in."""
    s = width / 640.0
    left = CameraModel(width, height, [[500 * s, 0, 322 * s], [0, 498 * s, 236 * s], [0, 0, 1]],
                       [-0.21, 0.06, 0.0008, -0.0005, 0.0], "plumb_bob", "left")
    right = CameraModel(width, height, [[505 * s, 0, 317 * s], [0, 503 * s, 243 * s], [0, 0, 1]],
                        [-0.19, 0.045, -0.0004, 0.0006, 0.0], "plumb_bob", "right")
    rotation = Rotation.from_euler("xyz", [0.4, -1.2, 0.3], degrees=True).as_matrix()
    return StereoCalibration(left, right, rotation, np.array([-0.1, 0.002, -0.001]))


def _undistorted_rays(cam: CameraModel, supersample: int) -> np.ndarray:
    """Normalised ray directions (x, y) of every (sub)pixel of a distorted camera, (H·s)×(W·s)×2."""
    s = supersample
    xs = (np.arange(cam.width * s) + 0.5) / s - 0.5
    ys = (np.arange(cam.height * s) + 0.5) / s - 0.5
    grid = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 1, 2)
    und = cv2.undistortPointsIter(grid, cam.k, cam.opencv_distortion(), None, None,
                                  (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10))
    return und.reshape(cam.height * s, cam.width * s, 2)


def board_texture(cols: int, rows: int, px_per_square: int = 48) -> np.ndarray:
    """A checkerboard with ``cols`` × ``rows`` inner corners and a one-square white margin."""
    squares_x, squares_y = cols + 1, rows + 1
    tex = np.full(((squares_y + 2) * px_per_square, (squares_x + 2) * px_per_square), 255, np.uint8)
    for j in range(squares_y):
        for i in range(squares_x):
            if (i + j) % 2 == 0:
                y0, x0 = (j + 1) * px_per_square, (i + 1) * px_per_square
                tex[y0:y0 + px_per_square, x0:x0 + px_per_square] = 0
    return tex


class CheckerboardRenderer:
    """Renders a planar board seen by both cameras of ``calib`` from a board pose in the left camera frame.

    Default: a checkerboard with ``cols`` × ``rows`` inner corners, inner corner (0,0) at the board origin.
    ``charuco_marker_m`` > 0: an OpenCV ChArUco board of ``cols`` × ``rows`` squares instead, its outer
    top-left corner at the origin (OpenCV's object-point convention)."""

    def __init__(self, calib: StereoCalibration, cols: int = 9, rows: int = 6, square_m: float = 0.03,
                 supersample: int = 2, charuco_marker_m: float = 0.0, dictionary: str = "DICT_4X4_50") -> None:
        self.calib = calib
        self.cols, self.rows, self.square_m = cols, rows, square_m
        self.ss = supersample
        self.px = 48
        if charuco_marker_m > 0:
            board = cv2.aruco.CharucoBoard((cols, rows), square_m, charuco_marker_m,
                                           cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)))
            margin = self.px
            self.texture = board.generateImage((cols * self.px + 2 * margin, rows * self.px + 2 * margin),
                                               marginSize=margin)
            self.origin_px = float(margin)
            self.extent_m = (cols * square_m, rows * square_m)
        else:
            self.texture = board_texture(cols, rows, self.px)
            self.origin_px = 2.0 * self.px
            self.extent_m = ((cols - 1) * square_m, (rows - 1) * square_m)
        self._rays = [_undistorted_rays(calib.left, supersample), _undistorted_rays(calib.right, supersample)]

    def _render(self, rays: np.ndarray, r_board: np.ndarray, t_board: np.ndarray, cam: CameraModel) -> np.ndarray:
        h, w = rays.shape[:2]
        dirs = np.concatenate([rays, np.ones((h, w, 1))], axis=2).reshape(-1, 3)
        # ray s·dir hits the board plane z_b = 0: X_b = Rᵀ(s·dir - t)
        rt_dir = dirs @ r_board  # rows of (Rᵀ dir)
        rt_t = r_board.T @ t_board
        with np.errstate(divide="ignore", invalid="ignore"):
            s = rt_t[2] / rt_dir[:, 2]
        xb = s * rt_dir[:, 0] - rt_t[0]
        yb = s * rt_dir[:, 1] - rt_t[1]
        # texture pixel of board point (metres from the board origin)
        u = xb / self.square_m * self.px + self.origin_px - 0.5
        v = yb / self.square_m * self.px + self.origin_px - 0.5
        u[~(s > 0)] = -1e4
        img = cv2.remap(self.texture, u.reshape(h, w).astype(np.float32), v.reshape(h, w).astype(np.float32),
                        cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=128)
        return cv2.resize(img, (cam.width, cam.height), interpolation=cv2.INTER_AREA)

    def render(self, r_board: np.ndarray, t_board: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        left = self._render(self._rays[0], r_board, t_board, self.calib.left)
        r_right = self.calib.rotation @ r_board
        t_right = self.calib.rotation @ t_board + self.calib.translation_m
        right = self._render(self._rays[1], r_right, t_right, self.calib.right)
        return left, right

    def random_poses(self, n: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
        """Board poses that keep it whole in both views, tilted up to ~35°, 0.45–0.8 m away."""
        rng = np.random.default_rng(seed)
        poses = []
        board_w, board_h = self.extent_m
        corners = np.array([[0, 0, 0], [board_w, 0, 0], [0, board_h, 0], [board_w, board_h, 0]])
        while len(poses) < n:
            rot = Rotation.from_euler("xyz", rng.uniform([-35, -35, -15], [35, 35, 15]), degrees=True).as_matrix()
            z = rng.uniform(0.45, 0.8)
            centre = np.array([rng.uniform(-0.12, 0.08), rng.uniform(-0.08, 0.08), z])
            t = centre - rot @ np.array([board_w / 2, board_h / 2, 0])
            ok = True
            for cam, r, tt in ((self.calib.left, rot, t),
                               (self.calib.right, self.calib.rotation @ rot,
                                self.calib.rotation @ t + self.calib.translation_m)):
                pts = cv2.projectPoints(corners, cv2.Rodrigues(r)[0], tt, cam.k, cam.opencv_distortion())[0]
                pts = pts.reshape(-1, 2)
                margin = 30
                if (pts[:, 0].min() < margin or pts[:, 1].min() < margin or pts[:, 0].max() > cam.width - margin
                        or pts[:, 1].max() > cam.height - margin):
                    ok = False
            if ok:
                poses.append((rot, t))
        return poses
