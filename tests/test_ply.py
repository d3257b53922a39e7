"""PLY files for 3D viewers: a point cloud and keypoint frames read back by open3d as written."""

import numpy as np
import open3d as o3d

from cliport6d.actions import GRIPPER_CLOSED, GRIPPER_OPEN, Keypoint, KeypointSequence
from cliport6d.geometry import quat_to_matrix
from cliport6d.perception import PointCloud
from cliport6d.ply import BALL_RADIUS, CLOSED_RGB, FRAME_SIZE, OPEN_RGB, keypoint_frames, write_cloud, write_keypoints


def cloud(n: int, seed: int = 0) -> PointCloud:
    rng = np.random.default_rng(seed)
    return PointCloud(rng.uniform(-0.5, 0.5, (n, 3)).astype(np.float32), rng.integers(0, 256, (n, 3), dtype=np.uint8),
                      rng.integers(0, 9, n).astype(np.int32))


def test_a_cloud_reads_back_as_written(tmp_path):
    c = cloud(500)
    path = write_cloud(tmp_path / "sub" / "cloud.ply", c)
    back = o3d.io.read_point_cloud(str(path))
    assert np.allclose(np.asarray(back.points), c.xyz, atol=1e-6)
    assert np.array_equal(np.round(np.asarray(back.colors) * 255).astype(np.uint8), c.rgb)
    assert [p.name for p in path.parent.iterdir()] == ["cloud.ply"]  # no temporary file left


def test_a_cloud_is_subsampled_reproducibly(tmp_path):
    c = cloud(1000)
    a = np.asarray(o3d.io.read_point_cloud(str(write_cloud(tmp_path / "a.ply", c, max_points=100, seed=3))).points)
    b = np.asarray(o3d.io.read_point_cloud(str(write_cloud(tmp_path / "b.ply", c, max_points=100, seed=3))).points)
    assert a.shape == (100, 3) and np.array_equal(a, b)
    rows = {tuple(p) for p in np.round(c.xyz.astype(np.float64), 5)}
    assert all(tuple(p) in rows for p in np.round(a, 5))  # points of the cloud, none made up


def test_keypoint_frames_sit_at_the_tcp_poses_coloured_by_the_gripper(tmp_path):
    action = KeypointSequence((
        Keypoint.from_euler([0.1, 0.2, 0.05], [0.0, 0.0, 0.3], gripper=GRIPPER_CLOSED),
        Keypoint.from_euler([-0.1, 0.0, 0.2], [0.0, np.pi / 2, 0.0], gripper=GRIPPER_OPEN),
    ))
    one = len(np.asarray(keypoint_frames(action[:1]).vertices))
    mesh = o3d.io.read_triangle_mesh(str(write_keypoints(tmp_path / "kp.ply", action)))
    vertices, colours = np.asarray(mesh.vertices), np.asarray(mesh.vertex_colors)
    assert vertices.shape[0] == 2 * one

    def coloured(rgb, want):
        return np.all(np.isclose(rgb, want, atol=1e-2), axis=1)

    for k, kp in enumerate(action):
        part, rgb = vertices[k * one:(k + 1) * one], colours[k * one:(k + 1) * one]
        pose = kp.tcp_pose()
        assert np.linalg.norm(part - pose.position, axis=1).max() <= FRAME_SIZE * 1.01 + BALL_RADIUS
        closed = kp.gripper == GRIPPER_CLOSED
        assert coloured(rgb, CLOSED_RGB if closed else OPEN_RGB).any()
        assert not coloured(rgb, OPEN_RGB if closed else CLOSED_RGB).any()
        # the blue axis is the TCP's z, along the fingers
        blue = part[coloured(rgb, (0.0, 0.0, 1.0))]
        tip = blue[np.argmax(np.linalg.norm(blue - pose.position, axis=1))]
        assert np.dot(tip - pose.position, quat_to_matrix(pose.quat)[:, 2]) > 0.9 * FRAME_SIZE
    # the top-down grasp's fingers point down
    assert quat_to_matrix(action[0].tcp_pose().quat)[2, 2] < -0.99
