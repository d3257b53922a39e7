"""Demonstration files: contents, resume, atomic writes and clear errors."""

import json
import shutil

import h5py
import numpy as np
import pytest
from omegaconf import OmegaConf

from cliport6d.data.dataset import DemoDataset
from cliport6d.data.episodes import EpisodeFileError, StaleEpisodeError, check_episode, list_episodes, read_episode
from cliport6d.data.generate import DemoJob, generate
from cliport6d.data.labels import LabelSpec, decode, encode
from cliport6d.geometry import wrap_angle
from cliport6d.sim.cameras import CONFIG_DIR, load_rig_config
from cliport6d.task import code_digest, task_source

TASK = "put-blocks-in-bowls-seen-colors"


def mode(name="planar"):
    return OmegaConf.to_container(OmegaConf.load(CONFIG_DIR / "mode" / f"{name}.yaml"))


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("demos")
    report = generate(DemoJob(TASK, "train", str(d), mode(), load_rig_config("five")), n=2)
    assert report.written == 2
    return d


def test_episode_contents(demo_dir):
    spec = LabelSpec.from_config(mode())
    files = list_episodes(demo_dir, TASK, "train")
    assert len(files) == 2
    ep = read_episode(files[0], expect_spec=spec)
    assert ep.task == TASK and ep.split == "train" and ep.reward == pytest.approx(1.0)
    assert ep.config["mode"]["name"] == "planar" and "pick_color" in ep.info
    s = ep.steps[0]
    assert s.color.shape == (320, 160, 3) and s.color.dtype == np.uint8 and s.height.shape == (320, 160)
    assert s.instruction.startswith("put the ") and s.keypoints["rc"].shape == (2, 2)
    # the pick label sits on the block: a cell with height about a block's height
    r, c = s.keypoints["rc"][0]
    assert 0.03 < s.height[r, c] < 0.05
    assert s.keypoints["gripper"].tolist() == [1.0, 0.0]


def test_resume_keeps_existing_and_adds_no_duplicates(demo_dir):
    before = {p.name: p.stat().st_mtime_ns for p in list_episodes(demo_dir, TASK, "train")}
    report = generate(DemoJob(TASK, "train", str(demo_dir), mode(), load_rig_config("five")), n=3)
    after = list_episodes(demo_dir, TASK, "train")
    assert report.existing == 2 and report.written == 1 and len(after) == 3
    assert {p.name: p.stat().st_mtime_ns for p in after if p.name in before} == before
    assert len({p.name for p in after}) == 3
    assert not list(demo_dir.rglob(".*.tmp"))


def test_truncated_and_foreign_files_give_clear_errors(demo_dir, tmp_path):
    src = list_episodes(demo_dir, TASK, "train")[0]
    bad = tmp_path / "truncated.h5"
    bad.write_bytes(src.read_bytes()[:2000])
    with pytest.raises(EpisodeFileError, match="truncated.h5"):
        read_episode(bad)
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f.attrs["format"] = "something-else"
    with pytest.raises(EpisodeFileError, match="not a cliport6d episode"):
        check_episode(foreign)
    with pytest.raises(EpisodeFileError, match="no such episode"):
        read_episode(tmp_path / "missing.h5")


def test_file_for_another_spec_is_rejected(demo_dir):
    src = list_episodes(demo_dir, TASK, "train")[0]
    with pytest.raises(EpisodeFileError, match="another mode/spec"):
        read_episode(src, expect_spec=LabelSpec.from_config(mode("sixdof")))


def test_damaged_file_is_regenerated_on_resume(demo_dir):
    victim = list_episodes(demo_dir, TASK, "train")[0]
    victim.write_bytes(b"not hdf5")
    generate(DemoJob(TASK, "train", str(demo_dir), mode(), load_rig_config("five")), n=3)
    read_episode(victim)  # valid again


def test_task_source_counts_code_not_comments(tmp_path):
    a, b = tmp_path / "a.py", tmp_path / "b.py"
    a.write_text("PEG_HEIGHT = 0.035\n\ndef f(x):\n    return x + PEG_HEIGHT\n")
    b.write_text("# the pegs' height\nPEG_HEIGHT = 0.035   # metres\n\n\ndef f(x):\n    return x + PEG_HEIGHT  # above\n")
    assert code_digest([a], {}) == code_digest([b], {})
    b.write_text(b.read_text().replace("0.035", "0.015"))
    assert code_digest([a], {}) != code_digest([b], {})
    assert code_digest([a], {"variant": "seen"}) != code_digest([a], {"variant": "unseen"})
    # two variants of one task class: same file, other defaults
    assert task_source(TASK) == task_source(TASK) != task_source("put-blocks-in-bowls-unseen-colors")


def test_demos_of_changed_task_code_are_refused_then_replaced(demo_dir, tmp_path):
    data = tmp_path / "data"
    shutil.copytree(demo_dir / f"{TASK}-train", data / f"{TASK}-train")
    files = list_episodes(data, TASK, "train")
    source = task_source(TASK)
    assert read_episode(files[0]).task_source == source
    with h5py.File(files[0], "r+") as f:  # as if the task's file had changed since this episode
        f.attrs["task_source"] = "0" * 16
    (data / f"{TASK}-train" / "failed_seeds.json").write_text(json.dumps({"7": "reward 0.50 after 2 steps"}))
    spec = LabelSpec.from_config(mode())
    with pytest.raises(StaleEpisodeError, match=f"{files[0].name}.*task {TASK}'s code"):
        read_episode(files[0], expect_source=source)
    read_episode(files[1], expect_source=source)
    with pytest.raises(StaleEpisodeError, match=files[0].name):  # what train.py builds
        DemoDataset(data, [TASK], "train", 2, spec, {TASK: source})
    assert len(DemoDataset(data, [TASK], "train", 2, spec, None).episodes[TASK]) == 2  # allow_stale_demos=true
    job = DemoJob(TASK, "train", str(data), mode(), load_rig_config("five"))
    with pytest.raises(StaleEpisodeError, match="1 episodes.*stale=replace"):
        generate(job, n=2)
    assert list_episodes(data, TASK, "train") == files  # nothing deleted without being asked
    (data / f"{TASK}-train" / ".000000001.h5.tmp").write_bytes(b"")  # as a worker killed mid-write leaves
    report = generate(job, n=1, stale="replace")  # the current episode covers n=1: no simulation runs
    assert report.replaced == 1 and report.existing == 1 and report.written == 0
    assert list_episodes(data, TASK, "train") == files[1:]
    assert not (data / f"{TASK}-train" / "failed_seeds.json").exists()


def test_labels_round_trip_through_decode():
    from cliport6d.actions import pick_place

    spec = LabelSpec.from_config(mode())
    action = pick_place([-0.1, 0.05, 0.02], [0.0, -0.2, 0.05], pick_yaw=0.5, place_yaw=-1.0)
    lab = encode(action, spec)
    back = decode(lab["rc"], lab["yaw_bin"], lab["z"], lab["roll_bin"], lab["pitch_bin"], lab["gripper"], spec)
    turn = wrap_angle(back[0].euler[2] - action[0].euler[2])  # canonical labels: the action turned as a whole
    assert min(abs(turn), abs(wrap_angle(turn - np.pi))) <= np.pi / spec.n_rotations + 1e-9  # by 0 or a half turn
    turn = np.pi * round(turn / np.pi)
    for a, b in zip(action, back):
        assert np.abs(a.position - b.position).max() <= spec.heightmap.pixel_size
        assert abs(wrap_angle(a.euler[2] + turn - b.euler[2])) <= np.pi / spec.n_rotations + 1e-9
        assert a.gripper == b.gripper and a.approach == b.approach


def test_failed_seeds_are_recorded(tmp_path, monkeypatch):
    import cliport6d.data.generate as gen

    def always_fail(index):
        return index, gen.episode_seed("train", index), "plan:test failure", None

    monkeypatch.setattr(gen, "_setup", lambda job: None)
    monkeypatch.setattr(gen, "_episode", always_fail)
    report = generate(DemoJob(TASK, "train", str(tmp_path), mode(), {}), n=2, max_attempts_factor=2)
    assert report.written == 0 and len(report.failed) == 4
    recorded = json.loads((tmp_path / f"{TASK}-train" / "failed_seeds.json").read_text())
    assert set(recorded.values()) == {"plan:test failure"}
