import numpy as np
import pytest

from cliport6d import geometry as g


@pytest.fixture
def rng():
    return np.random.default_rng(0)


def test_euler_round_trip(rng):
    e = np.stack([rng.uniform(-np.pi, np.pi, 500), rng.uniform(-1.5, 1.5, 500), rng.uniform(-np.pi, np.pi, 500)], -1)
    np.testing.assert_allclose(g.matrix_to_euler(g.euler_to_matrix(e)), e, atol=1e-9)
    np.testing.assert_allclose(g.quat_to_euler(g.euler_to_quat(e)), e, atol=1e-9)


def test_euler_convention_is_extrinsic_xyz():
    r, p, y = 0.3, -0.4, 1.1
    rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    np.testing.assert_allclose(g.euler_to_matrix([r, p, y]), rz @ ry @ rx, atol=1e-12)


def test_gimbal_lock_keeps_rotation():
    e = np.array([0.7, np.pi / 2, -0.2])
    m = g.euler_to_matrix(e)
    np.testing.assert_allclose(g.euler_to_matrix(g.matrix_to_euler(m)), m, atol=1e-9)


def test_quat_matrix_round_trip(rng):
    q = g.quat_canonical(rng.normal(size=(500, 4)))
    np.testing.assert_allclose(g.matrix_to_quat(g.quat_to_matrix(q)), q, atol=1e-9)
    m = g.quat_to_matrix(q)
    np.testing.assert_allclose(m @ np.swapaxes(m, -1, -2), np.broadcast_to(np.eye(3), m.shape), atol=1e-9)


def test_quat_multiply_matches_matrices(rng):
    a, b = g.quat_canonical(rng.normal(size=(50, 4))), g.quat_canonical(rng.normal(size=(50, 4)))
    np.testing.assert_allclose(g.quat_to_matrix(g.quat_multiply(a, b)), g.quat_to_matrix(a) @ g.quat_to_matrix(b), atol=1e-9)


def test_pose_compose_and_inverse(rng):
    a = g.Pose(rng.normal(size=3), rng.normal(size=4))
    b = g.Pose(rng.normal(size=3), rng.normal(size=4))
    np.testing.assert_allclose((a * b).matrix(), a.matrix() @ b.matrix(), atol=1e-9)
    np.testing.assert_allclose((a * a.inv()).matrix(), np.eye(4), atol=1e-9)
    pts = rng.normal(size=(10, 3))
    np.testing.assert_allclose(a.transform_points(pts), (a.matrix() @ np.c_[pts, np.ones(10)].T).T[:, :3], atol=1e-9)


def test_se2_se3_round_trip():
    p = g.se2_to_se3(0.1, -0.2, 2.5, z=0.05)
    assert np.allclose(p.position, [0.1, -0.2, 0.05])
    assert np.allclose(p.euler[:2], 0)
    x, y, yaw = g.se3_to_se2(p)
    assert (x, y) == pytest.approx((0.1, -0.2)) and yaw == pytest.approx(2.5)


PLANAR = g.HeightmapSpec(((-0.365, 0.135), (-0.5, 0.5), (0.0, 0.3)), 0.003125)


def test_spec_shape_follows_bounds_and_pixel_size():
    assert PLANAR.shape == (320, 160)
    assert g.HeightmapSpec(((0, 0.72), (0, 0.9), (0, 0.6)), 0.005625).shape == (160, 128)
    assert g.HeightmapSpec(((0, 1.0), (0, 0.5), (0, 1)), 0.01).shape == (50, 100)


def test_pixel_world_round_trip(rng):
    rc = np.stack([rng.integers(0, 320, 1000), rng.integers(0, 160, 1000)], -1)
    xyz = PLANAR.pixel_to_world(rc, height=0.1)
    np.testing.assert_array_equal(PLANAR.world_to_pixel(xyz), rc)
    assert np.allclose(xyz[:, 2], 0.1)
    # a world point maps to the cell whose centre is within half a pixel of it
    pts = np.stack([rng.uniform(-0.365, 0.135, 1000), rng.uniform(-0.5, 0.5, 1000)], -1)
    centres = PLANAR.pixel_to_world(PLANAR.world_to_pixel(pts))[:, :2]
    assert np.abs(centres - pts).max() <= PLANAR.pixel_size / 2 + 1e-12


def test_rows_run_along_y_and_columns_along_x():
    (r0, c0), (r1, c1) = PLANAR.world_to_pixel(np.array([[-0.365, -0.5], [0.1, 0.4]]))
    assert (r0, c0) == (0, 0)
    assert r1 == int((0.4 + 0.5) / 0.003125) and c1 == int((0.1 + 0.365) / 0.003125)
    assert not PLANAR.in_bounds(PLANAR.world_to_pixel(np.array([0.2, 0.0])))


@pytest.mark.parametrize(
    "bounds,pixel,match",
    [
        (((0.5, 0.0), (0, 1), (0, 0.3)), 0.01, "x range"),
        (((0, 0.5), (1, 1), (0, 0.3)), 0.01, "y range"),
        (((0, 0.5), (0, 1), (0.3, 0.0)), 0.01, "z range"),
        (((0, 0.5), (0, 1), (0, 0.3)), 0.0, "pixel_size must be > 0"),
        (((0, 0.5), (0, 1), (0, 0.3)), -0.01, "pixel_size must be > 0"),
        (((0, 0.5), (0, 1), (0, 0.3)), 0.003, "not a whole number"),
        (((0, 0.5), (0, 1)), 0.01, "shape"),
    ],
)
def test_bad_spec_gives_clear_error(bounds, pixel, match):
    with pytest.raises(g.SpecError, match=match):
        g.HeightmapSpec(bounds, pixel)


def test_spec_from_mode_configs():
    from omegaconf import OmegaConf

    from cliport6d.sim.cameras import CONFIG_DIR

    planar = g.HeightmapSpec.from_config(OmegaConf.load(CONFIG_DIR / "mode" / "planar.yaml").heightmap)
    sixdof = g.HeightmapSpec.from_config(OmegaConf.load(CONFIG_DIR / "mode" / "sixdof.yaml").heightmap)
    assert planar.shape == (320, 160) and planar.pixel_size == 0.003125 and planar.z_range == pytest.approx(0.3)
    assert sixdof.shape == (160, 128) and sixdof.z_range >= 0.5
    with pytest.raises(g.SpecError, match="pixel_size"):
        g.HeightmapSpec.from_config({"bounds": [[0, 1], [0, 1], [0, 1]]})


def test_yaw_bins():
    assert g.yaw_to_bin(0.0, 36) == 0 and g.yaw_to_bin(2 * np.pi - 0.01, 36) == 0
    k = np.arange(36)
    np.testing.assert_array_equal(g.yaw_to_bin(g.bin_to_yaw(k, 36), 36), k)
