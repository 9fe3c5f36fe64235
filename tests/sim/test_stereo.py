"""A rendered stereo pair triangulates (with OpenCV, from the published calibration) to the true depth."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from headrig.sim.camera import RESOLUTIONS, StereoRenderer
from headrig.sim.rig import load_sim_rig
from headrig.sim.trajectory import MotionScript
from headrig.sim.world import World, WorldState

from .conftest import scene_from

SCENE = """
seed = 11
[room]
size_mm = [5000, 4000, 2500]
floor = "tiles"
[operator]
start_mm = [2500, 1600]
head_motion = 0.0
[[poster]]
wall = "y1"
offset_mm = 1500
bottom_mm = 600
size_mm = [2000, 1500]
[[poster]]
wall = "y1"
offset_mm = 200
bottom_mm = 800
size_mm = [1100, 1200]
kind = "whiteboard"
"""


@pytest.mark.parametrize("resolution", ["qvga", "vga"])
def test_rendered_pair_triangulates_to_true_depth(resolution):
    scene = scene_from(SCENE)
    world = World(scene)
    rig = load_sim_rig()
    ms = MotionScript(scene.start_mm, 0.0, 1600.0, np.random.default_rng(0), head_motion=0.0)
    ms.move(0.5, pitch_deg=12.0)
    ms.hold(1.0)
    traj = ms.build()
    st = StereoRenderer(world, traj, lambda t: WorldState(), rig.stereo.mount, scene.sensors.camera, resolution,
                        np.random.default_rng(1))
    left, right = st.render(1.0)
    depth_true = st.last_depth_left
    w, h = RESOLUTIONS[resolution]
    # the camera_info pair the stereo driver publishes for this twin
    li, ri = st.calibration.camera_infos(0)
    k = np.array(li.k).reshape(3, 3)
    d = np.array(li.d)
    r1, r2 = np.array(li.r).reshape(3, 3), np.array(ri.r).reshape(3, 3)
    p1, p2 = np.array(li.p).reshape(3, 4), np.array(ri.p).reshape(3, 4)
    m1 = cv2.initUndistortRectifyMap(k, d, r1, p1[:, :3], (w, h), cv2.CV_32FC1)
    m2 = cv2.initUndistortRectifyMap(k, d, r2, p2[:, :3], (w, h), cv2.CV_32FC1)
    gl = cv2.cvtColor(cv2.remap(left, *m1, cv2.INTER_LINEAR), cv2.COLOR_RGB2GRAY)
    gr = cv2.cvtColor(cv2.remap(right, *m2, cv2.INTER_LINEAR), cv2.COLOR_RGB2GRAY)
    pts = cv2.goodFeaturesToTrack(gl, 300, 0.01, 5)
    assert pts is not None and len(pts) > 40
    pr, status, _ = cv2.calcOpticalFlowPyrLK(gl, gr, pts, None, winSize=(21, 21), maxLevel=3)
    ok = (status.ravel() == 1) & (np.abs(pr[:, 0, 1] - pts[:, 0, 1]) < 0.7) & (pr[:, 0, 0] < pts[:, 0, 0])
    assert ok.sum() > 30
    xh = cv2.triangulatePoints(p1, p2, pts[ok, 0].T, pr[ok, 0].T)
    x_rect = (xh[:3] / xh[3]).T  # metres, rectified left frame
    x_cam = x_rect @ r1  # back to the left camera frame (r1 rotates camera -> rectified)
    px, _ = cv2.projectPoints(x_cam, np.zeros(3), np.zeros(3), k, d)
    px = np.round(px.reshape(-1, 2)).astype(int)
    inside = (px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h)
    z_true = depth_true[px[inside, 1], px[inside, 0]] / 1000.0
    z_est = x_cam[inside, 2]
    rel = np.abs(z_est - z_true) / z_true
    good = np.isfinite(rel)
    # stereo depth error at these ranges: f·B/Z² per pixel of disparity; allow a few tenths of a pixel
    assert np.median(rel[good]) < (0.02 if resolution == "vga" else 0.03)
    assert np.percentile(rel[good], 80) < 0.06
