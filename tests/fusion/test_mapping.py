"""fusion.mapping: points placed by the pose at their own time, voxelised, queried by source/time/box."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from headrig.fusion.mapping import WorldMap, transform_points_at, voxel_downsample
from headrig.fusion.transforms import RigidTransform, TransformBuffer
from headrig.messages import FrameTransform, LaserScan, Odometry, TransformBatch

WALL_Y = 3.0
STEPS = 682
ANGLE_MIN = math.radians(-120.0)
ANGLE_INC = 2 * math.pi / 1024
SCAN_S = 0.1
T0 = 1_000_000_000_000


def _head_pose(t_s: float) -> RigidTransform:
    """Walking along +x at 1.4 m/s while turning the head at 90 °/s (yaw) and bobbing."""
    yaw = math.radians(90.0) * t_s
    return RigidTransform(Rotation.from_euler("z", yaw).as_matrix(),
                          np.array([1.4 * t_s, 0.0, 1.6 + 0.02 * math.sin(2 * math.pi * 1.8 * t_s)]))


def _odometry(t_s: float) -> Odometry:
    p = _head_pose(t_s)
    return Odometry(T0 + round(t_s * 1e9), tuple(p.translation.tolist()), p.quat_xyzw())


def _scan_of_wall(start_s: float, t_head_laser: RigidTransform) -> LaserScan:
    """Exact ranges to the plane y = WALL_Y, each beam cast from the pose at its own time."""
    ranges = np.full(STEPS, np.inf, np.float32)
    for i in range(STEPS):
        t = start_s + i * SCAN_S / 1024
        laser = _head_pose(t) @ t_head_laser
        ang = ANGLE_MIN + i * ANGLE_INC
        d = laser.rotation @ np.array([math.cos(ang), math.sin(ang), 0.0])
        if d[1] > 1e-6:
            r = (WALL_Y - laser.translation[1]) / d[1]
            if r < 5.6:
                ranges[i] = r * 1000.0
    return LaserScan(T0 + round(start_s * 1e9), "laser_horizontal", ANGLE_MIN, ANGLE_INC, ranges, 20.0, 5600.0,
                     time_increment_s=SCAN_S / 1024, scan_time_s=SCAN_S)


def _static(t_head_laser: RigidTransform) -> TransformBatch:
    return TransformBatch((FrameTransform(0, "head", "laser_horizontal", tuple(t_head_laser.translation.tolist()),
                                          t_head_laser.quat_xyzw()),), static=True)


def test_voxel_downsample_keeps_centroids_and_colours() -> None:
    pts = np.array([[0.001, 0.001, 0.001], [0.009, 0.009, 0.009], [0.5, 0.5, 0.5], [np.nan, 0, 0]])
    cols = np.array([[0, 0, 0], [100, 200, 50], [255, 255, 255], [1, 1, 1]])
    out, c = voxel_downsample(pts, 0.01, cols)
    assert len(out) == 2
    order = np.argsort(out[:, 0])
    np.testing.assert_allclose(out[order[0]], [0.005] * 3)
    assert c is not None and tuple(c[order[0]]) == (50, 100, 25)
    rng = np.random.default_rng(0)
    cloud = rng.uniform(-2, 2, size=(20000, 3))
    down, _ = voxel_downsample(cloud, 0.5)
    assert len(down) == 512  # every 0.5 m cell of the 4 m cube is occupied


def test_laser_points_land_on_the_wall_when_each_beam_gets_its_own_pose() -> None:
    t_head_laser = RigidTransform(np.eye(3), np.array([0.1, 0.0, 0.05]))
    world = WorldMap(voxel_m=0.005, max_range_m=6.0)
    world.handle(_static(t_head_laser))
    scan_starts = [0.05 + 0.1 * k for k in range(8)]
    scans = [_scan_of_wall(s, t_head_laser) for s in scan_starts]
    # scans arrive before the odometry that covers them (VO runs behind the lasers): they must wait
    world.handle(scans[0])
    assert len(world) == 0
    for k in range(0, 31):  # 30 Hz odometry over 1 s
        world.handle(_odometry(k / 30.0))
        if 1 <= k // 3 < len(scans) and k % 3 == 0:
            world.handle(scans[k // 3])
    world.flush(force=True)
    pts = world.points("laser_horizontal")
    assert len(pts) > 500
    # 30 Hz poses interpolated per beam: every point within 2 mm of the wall
    assert np.max(np.abs(pts[:, 1] - WALL_Y)) < 0.002
    assert np.max(np.abs(pts[:, 2] - 1.65)) < 0.03
    # the naive way (one pose per scan, at its start) smears the wall by centimetres
    buf = TransformBuffer()
    buf.add_message(_static(t_head_laser))
    for k in range(31):
        buf.add_message(_odometry(k / 30.0))
    scan = scans[3]
    valid = np.isfinite(scan.ranges_mm)
    p2 = scan.points_mm() * 1e-3
    naive = transform_points_at(buf, "world", "laser_horizontal", np.column_stack([p2, np.zeros(len(p2))]),
                                scan.stamp_ns)
    assert valid.sum() == len(naive)
    assert np.max(np.abs(naive[:, 1] - WALL_Y)) > 0.02


def test_points_without_poses_are_dropped_and_counted() -> None:
    world = WorldMap(voxel_m=0.05, max_wait_ns=200_000_000)
    t_head_laser = RigidTransform.identity()
    world.handle(_static(t_head_laser))
    early = _scan_of_wall(0.0, t_head_laser)
    world.handle(early)  # before any pose: waits
    for k in range(10):
        world.handle(_odometry(0.5 + k / 30.0))
    world.flush(force=True)
    assert world.stats.dropped_no_pose.get("laser_horizontal", 0) > 0
    assert len(world) == 0


def test_stereo_points_queries_by_source_time_and_box() -> None:
    world = WorldMap(voxel_m=0.05)
    for k in range(31):
        world.handle(_odometry(k / 30.0))
    # a 1 m square patch 2 m ahead of the head, seen at two instants (head frame: x forward)
    grid = np.stack(np.meshgrid(np.linspace(-0.5, 0.5, 21), np.linspace(-0.5, 0.5, 21)), -1).reshape(-1, 2)
    patch = np.column_stack([np.full(len(grid), 2.0), grid[:, 0], grid[:, 1]])
    for t_s in (0.0, 0.5):
        world.add_points(patch, "head", T0 + round(t_s * 1e9))
    world.flush(force=True)
    assert world.sources == ["stereo"]
    at0 = world.points(until_ns=T0 + 100_000_000)
    at05 = world.points(since_ns=T0 + 400_000_000)
    assert len(at0) and len(at05)
    # at t = 0 the head is at the origin looking along +x: the patch is at x ≈ 2
    assert np.all(np.abs(at0[:, 0] - 2.0) < 0.05)
    expected = _head_pose(0.5).apply(patch)
    d = np.min(np.linalg.norm(at05[:, None, :] - expected[None, :, :], axis=2), axis=1)
    assert np.max(d) < 0.05
    boxed = world.points(bounds=((1.9, -0.6, 1.0), (2.1, 0.6, 2.2)))
    assert 0 < len(boxed) < len(world.points())
    cloud = world.cloud(T0)
    assert cloud.frame_id == "world" and cloud.points_m.dtype == np.float32


def test_bad_voxel_size() -> None:
    with pytest.raises(ValueError, match="voxel size"):
        WorldMap(voxel_m=0)
    with pytest.raises(ValueError, match="voxel size"):
        voxel_downsample(np.zeros((3, 3)), -1)
