import numpy as np
import pytest

from cliport6d.geometry import HeightmapSpec
from cliport6d.perception import PointCloud, backproject, fuse, fuse_reference, fuse_views, merge_views
from cliport6d.perception.topdown import Z_MIN_TOLERANCE

SPEC = HeightmapSpec(((-0.365, 0.135), (-0.5, 0.5), (0.0, 0.3)), 0.003125)


def random_clouds(seed, n_cams=3, n=20000):
    rng = np.random.default_rng(seed)
    clouds = []
    # distinct heights (multiples of 20 um) so "the colour of the highest point" has one answer
    zs = rng.permutation(n_cams * n).reshape(n_cams, n) * 2e-5 - 0.05
    for k in range(n_cams):
        xyz = np.stack([rng.uniform(-0.5, 0.2, n), rng.uniform(-0.6, 0.6, n), zs[k]], -1).astype(np.float32)
        clouds.append(PointCloud(xyz, rng.integers(0, 255, (n, 3), dtype=np.uint8), np.zeros(n, np.int32)))
    return clouds


def test_fuse_matches_per_camera_reference():
    clouds = random_clouds(0)
    merged = PointCloud(*(np.concatenate([getattr(c, f) for c in clouds]) for f in ("xyz", "rgb", "seg")))
    fast, ref = fuse(merged, SPEC), fuse_reference(clouds, SPEC)
    np.testing.assert_array_equal(fast.valid, ref.valid)
    np.testing.assert_allclose(fast.height, ref.height, atol=1e-5)
    np.testing.assert_array_equal(fast.color, ref.color)


def test_fuse_definition_on_hand_made_points():
    xyz = np.array([[0.0, 0.0, 0.05], [0.0005, 0.0005, 0.10], [0.0, 0.0, 0.31], [0.2, 0.0, 0.1], [-0.1, 0.1, -0.01]], np.float32)
    rgb = np.array([[1, 1, 1], [2, 2, 2], [3, 3, 3], [4, 4, 4], [5, 5, 5]], np.uint8)
    td = fuse(PointCloud(xyz, rgb, np.zeros(5, np.int32)), SPEC)
    r, c = SPEC.world_to_pixel(xyz[0])
    assert td.height[r, c] == pytest.approx(0.10, abs=1e-5) and tuple(td.color[r, c]) == (2, 2, 2)  # max z; z >= z_max cropped
    assert td.valid.sum() == 1  # x = 0.2 is outside x bounds, z < 0 below z bounds
    assert td.height[~td.valid].max() == 0 and td.color[~td.valid].max() == 0


def test_points_a_fraction_of_a_millimetre_below_z_min_are_table():
    # The renderer's table top comes back up to ~2 mm low (int16 millimetre storage): such points are
    # kept at height 0 and make their cells valid; points clearly below z_min are still cropped.
    xyz = np.array([[-0.2011, -0.2011, -0.0005], [-0.1011, 0.1011, -0.0015], [0.0011, 0.3011, -0.005], [-0.3011, 0.0011, -0.05]], np.float32)
    rgb = np.array([[10, 20, 30], [40, 50, 60], [70, 80, 90], [1, 2, 3]], np.uint8)
    cloud = PointCloud(xyz, rgb, np.zeros(len(xyz), np.int32))
    rc = SPEC.world_to_pixel(xyz[:, :2])
    assert Z_MIN_TOLERANCE >= 0.0015
    for td in (fuse(cloud, SPEC), fuse_reference([cloud], SPEC)):
        assert td.valid[rc[0, 0], rc[0, 1]] and td.valid[rc[1, 0], rc[1, 1]]
        assert td.height[rc[0, 0], rc[0, 1]] == 0.0 and td.height[rc[1, 0], rc[1, 1]] == 0.0
        assert tuple(td.color[rc[0, 0], rc[0, 1]]) == (10, 20, 30)
        assert td.valid.sum() == 2  # -5 mm and -5 cm: below the tolerance, cropped
        assert td.height.min() == 0.0
    assert fuse(cloud, SPEC, z_tolerance=0.0).valid.sum() == 0  # the old strict crop
    # below z_min the higher point still gives the colour (both read height 0)
    pair = PointCloud(np.array([[0.0011, 0.0011, -0.0015], [0.0011, 0.0011, -0.0005]], np.float32),
                      np.array([[200, 0, 0], [0, 0, 9]], np.uint8), np.zeros(2, np.int32))
    r, c = SPEC.world_to_pixel(pair.xyz[0, :2])
    for td in (fuse(pair, SPEC), fuse_reference([pair], SPEC)):
        assert td.height[r, c] == 0.0 and tuple(td.color[r, c]) == (0, 0, 9)


def test_merge_views_drops_nan_and_excluded_ids():
    xyz = np.zeros((2, 2, 3), np.float32)
    xyz[0, 0] = np.nan
    seg = np.array([[1, 2], [3, 4]])
    pc = merge_views([xyz], [np.zeros((2, 2, 3), np.uint8)], [seg], exclude_ids=[4])
    assert sorted(pc.seg.tolist()) == [2, 3]


def test_to_open3d():
    pc = random_clouds(1, n_cams=1, n=100)[0]
    o3 = pc.to_open3d()
    np.testing.assert_allclose(np.asarray(o3.points), pc.xyz, atol=1e-6)


# ---- against the renderer ----------------------------------------------------------------------
BOX = {"half_size": [0.03, 0.02, 0.04], "xy": [-0.1, 0.08], "yaw": 0.0, "color": [0.9, 0.1, 0.1]}


def fused(env, spec=SPEC):
    u = env.unwrapped
    obs = u.capture()
    return obs, fuse_views(obs.views.values(), spec, u.robot_segmentation_ids())


def test_fuse_views_equals_fusing_the_merged_cloud(box_scene):
    u = box_scene.unwrapped
    vs = list(u.capture().views.values())
    exclude = u.robot_segmentation_ids()
    a = fuse_views(vs, SPEC, exclude)
    b = fuse(merge_views([v.xyz for v in vs], [v.rgb for v in vs], [v.seg for v in vs], exclude), SPEC)
    for f in ("color", "height", "valid"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    assert a.valid.mean() > 0.5


@pytest.fixture(scope="module")
def box_scene(make_boxes_env):
    env = make_boxes_env([BOX], camera=_rig(256))
    env.reset(seed=0)
    return env


def _rig(res):
    from cliport6d.sim.cameras import load_rig_config

    rig = load_rig_config("five")
    rig["width"] = rig["height"] = res
    return rig


def test_capture_shapes_and_frames(box_scene):
    obs = box_scene.unwrapped.capture()
    assert obs.names == ["front", "left_shoulder", "right_shoulder", "overhead", "wrist"]
    for v in obs.views.values():
        assert v.rgb.shape == (256, 256, 3) and v.rgb.dtype == np.uint8
        assert v.depth.shape == (256, 256) and v.depth.dtype == np.float32 and v.depth.max() > 0
        assert v.seg.shape == (256, 256) and v.xyz.shape == (256, 256, 3)
        # depth + intrinsics + cam_to_world reproduce the renderer's world points (1 mm int16 storage)
        back = backproject(v.depth, v.intrinsic, v.cam_to_world)
        hit = v.depth > 0
        assert np.nanmax(np.abs(back[hit] - v.xyz[hit])) < 4e-3


def test_box_appears_at_right_cells_height_and_colour(box_scene):
    _, td = fused(box_scene)
    hx, hy, hz = BOX["half_size"]
    x, y = BOX["xy"]
    top = np.abs(td.height - 2 * hz) < 0.005
    rows, cols = np.nonzero(top & td.valid)
    # footprint of the top face, within one cell of where geometry says it is
    (r0, c0), (r1, c1) = SPEC.world_to_pixel(np.array([[x - hx, y - hy], [x + hx, y + hy]]))
    assert abs(rows.min() - r0) <= 1 and abs(rows.max() - r1) <= 1
    assert abs(cols.min() - c0) <= 1 and abs(cols.max() - c1) <= 1
    rc = SPEC.world_to_pixel(np.array([x, y]))
    assert td.height[rc[0], rc[1]] == pytest.approx(2 * hz, abs=0.005)
    red = td.color[rows, cols].astype(int)
    assert np.median(red[:, 0]) > 2 * np.median(red[:, 1]) and np.median(red[:, 0]) > 2 * np.median(red[:, 2])
    # the table around the box reads ~0
    far = SPEC.world_to_pixel(np.array([x + 0.15, y]))
    assert td.height[far[0], far[1]] < 0.005


def test_bare_table_fuses_without_holes(make_boxes_env):
    # cliport3 at 640 x 480 onto CLIPort's 320 x 160 grid: every cell sees several table points, but
    # ~15 % of them read a fraction of a millimetre below z = 0; cropping those left ~2 % of the
    # cells empty. With the tolerance only a few cells at the image edges stay empty.
    from cliport6d.sim.cameras import load_rig_config

    rig = load_rig_config("cliport3")
    rig["width"], rig["height"] = 640, 480
    far = {"half_size": [0.01, 0.01, 0.01], "xy": [0.35, 0.0], "yaw": 0.0, "color": [0.5, 0.5, 0.5]}  # out of the grid
    env = make_boxes_env([far], camera=rig)
    env.reset(seed=0)
    u = env.unwrapped
    views = list(u.capture().views.values())
    td = fuse_views(views, SPEC, u.robot_segmentation_ids())
    strict = fuse_views(views, SPEC, u.robot_segmentation_ids(), z_tolerance=0.0)
    assert 1 - td.valid.mean() < 0.005, f"{(~td.valid).sum()} empty cells on a bare table"
    assert 1 - strict.valid.mean() > 2 * (1 - td.valid.mean())
    assert td.height.max() < 0.003  # the table reads ~0 everywhere


def test_object_hidden_from_one_camera_is_still_fused(make_boxes_env):
    # A tall wall between the front camera (x = +0.5) and a small cube behind it.
    wall = {"half_size": [0.01, 0.12, 0.15], "xy": [0.0, 0.0], "yaw": 0.0, "color": [0.5, 0.5, 0.5]}
    cube = {"half_size": [0.02, 0.02, 0.02], "xy": [-0.06, 0.0], "yaw": 0.0, "color": [0.1, 0.3, 0.9]}
    env = make_boxes_env([wall, cube], camera=_rig(256))
    env.reset(seed=0)
    obs, td = fused(env)
    ids = env.unwrapped.segmentation_ids()
    assert (obs["front"].seg == ids["box1"]).sum() == 0, "the front camera should not see the cube"
    rc = SPEC.world_to_pixel(np.array(cube["xy"]))
    assert td.height[rc[0], rc[1]] == pytest.approx(0.04, abs=0.005)
    assert td.color[rc[0], rc[1]][2] > td.color[rc[0], rc[1]][0]


def test_same_seed_same_scene(make_boxes_env):
    env = make_boxes_env(None)
    env.reset(seed=3)
    a = [dict(b) for b in env.unwrapped.episode_boxes]
    img_a = env.unwrapped.capture()["overhead"].rgb
    env.reset(seed=4)
    assert env.unwrapped.episode_boxes != a
    env.reset(seed=3)
    assert env.unwrapped.episode_boxes == a
    np.testing.assert_array_equal(env.unwrapped.capture()["overhead"].rgb, img_a)


def test_stepping_does_not_render(box_scene):
    obs, *_ = box_scene.step(None)
    assert obs == {} or len(obs) == 0


def test_missing_vulkan_names_setup(monkeypatch, tmp_path):
    from cliport6d.sim import render

    monkeypatch.delenv("VK_ICD_FILENAMES", raising=False)
    monkeypatch.setattr(render, "LAVAPIPE_ICD", tmp_path / "none.json")
    monkeypatch.setattr(render, "SYSTEM_ICD_DIRS", (tmp_path,))
    with pytest.raises(render.RendererUnavailable, match="scripts/setup.sh"):
        render.configure_renderer()
