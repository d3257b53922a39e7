"""The LeRobot export (scripts/export_lerobot.py): synthetic episodes of variable length, read back
with LeRobot's own ``LeRobotDataset``, every array and instruction equal to the episode files'."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from test_diagnose import SIXDOF_TASK, mode_dict, write_demos

from cliport6d.data.episodes import list_episodes, read_episode
from cliport6d.data.lerobot_export import ACTION_FIELDS, ExportError, export

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def demos(tmp_path_factory) -> Path:
    data = tmp_path_factory.mktemp("lerobot") / "data"
    mode = mode_dict("sixdof_tiny")
    write_demos(data, SIXDOF_TASK, mode, [[3, 1], [2], [mode["max_keypoints"], 2]], seed=3)
    return data


def test_the_export_reads_back_as_the_episode_files(demos, tmp_path):
    out = tmp_path / "ds"
    subprocess.run([sys.executable, str(ROOT / "scripts" / "export_lerobot.py"), f"data_dir={demos}",
                    f"task={SIXDOF_TASK}", "split=train", f"out={out}"], check=True, capture_output=True, cwd=tmp_path)
    ds = LeRobotDataset(f"cliport6d/{SIXDOF_TASK}-train", root=out)
    episodes = [read_episode(p) for p in list_episodes(demos, SIXDOF_TASK, "train")]
    assert ds.meta.total_episodes == 3 and len(ds) == sum(len(e.steps) for e in episodes) == 5
    assert ds.meta.info["codebase_version"] == "v3.0"
    info = json.loads((out / "meta" / "info.json").read_text())["cliport6d"]
    assert info["action_fields"] == list(ACTION_FIELDS) and info["episode_seeds"] == [e.seed for e in episodes]
    shape, k = tuple(info["map_shape"]), info["max_keypoints"]
    assert ds.meta.features["action"]["names"][:2] == ["kp0.x", "kp0.y"]

    i = 0
    for e, episode in enumerate(episodes):
        for t, step in enumerate(episode.steps):
            frame = ds[i]
            i += 1
            assert int(frame["episode_index"]) == e and int(frame["frame_index"]) == t
            assert frame["task"] == step.instruction
            color = (frame["observation.images.color"].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
            np.testing.assert_array_equal(color, step.color)  # PNG frames are lossless
            np.testing.assert_array_equal(frame["observation.height"].numpy().reshape(shape), step.height)
            np.testing.assert_array_equal(frame["observation.valid"].numpy().reshape(shape), step.valid)
            kp, n = step.keypoints, len(step.keypoints["position"])
            mask = frame["action.mask"].numpy()
            assert mask.tolist() == [j < n for j in range(k)]
            action = frame["action"].numpy().reshape(k, len(ACTION_FIELDS))
            np.testing.assert_array_equal(action[:n, 0:3], kp["position"])
            np.testing.assert_array_equal(action[:n, 3:7], kp["quat"])
            np.testing.assert_array_equal(action[:n, 7:10], np.stack([kp["gripper"], kp["approach"], kp["retreat"]], 1))
            assert not action[n:].any()
            np.testing.assert_array_equal(frame["action.cells"].numpy().reshape(k, 2)[:n], kp["rc"])
            assert float(frame["next.reward"]) == step.reward
            assert bool(frame["next.done"]) == (t == len(episode.steps) - 1)


def test_an_export_never_overwrites_a_dataset_or_starts_on_no_episodes(demos, tmp_path):
    with pytest.raises(ExportError, match="no episodes in .*pour-water.*scripts/demos.py"):
        export(demos, "pour-water-color-seen-colors", "train", tmp_path / "none")
    out = tmp_path / "ds"
    out.mkdir()
    (out / "mine.txt").write_text("keep")
    with pytest.raises(ExportError, match="exists.*overwrite=true"):
        export(demos, SIXDOF_TASK, "train", out)
    assert (out / "mine.txt").read_text() == "keep"
    assert [p.name for p in tmp_path.iterdir()] == ["ds"]  # no staging folder left behind
    export(demos, SIXDOF_TASK, "train", out, overwrite=True)
    assert not (out / "mine.txt").exists() and LeRobotDataset(f"cliport6d/{SIXDOF_TASK}-train", root=out).meta.total_episodes == 3
    assert [p.name for p in tmp_path.iterdir()] == ["ds"]
