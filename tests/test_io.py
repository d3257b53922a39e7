"""Result files are replaced atomically: a write that fails half-way leaves the old file and no
partial one; the result and picture names evaluation uses."""

import json
from pathlib import Path

import pytest

from cliport6d.io import episode_viz_dir, result_name, write_json_atomic


def test_failed_write_keeps_the_old_file_and_leaves_no_partial_one(tmp_path, monkeypatch):
    path = tmp_path / "results" / "r.json"
    write_json_atomic(path, {"score": 1})
    real_write_text = Path.write_text

    def write_half_then_die(self, text, *args, **kwargs):
        real_write_text(self, text[: len(text) // 2], *args, **kwargs)
        raise KeyboardInterrupt  # what a kill (Ctrl-C) raises mid-write

    monkeypatch.setattr(Path, "write_text", write_half_then_die)
    with pytest.raises(KeyboardInterrupt):
        write_json_atomic(path, {"score": 2, "episodes": list(range(100))})
    monkeypatch.undo()
    assert json.loads(path.read_text()) == {"score": 1}
    assert [p.name for p in path.parent.iterdir()] == ["r.json"]


def test_write_replaces_the_file_through_a_hidden_temporary_one(tmp_path, monkeypatch):
    import os

    seen = []
    real_replace = os.replace

    def spy(src, dst):
        seen.append((Path(src), Path(dst)))
        real_replace(src, dst)

    monkeypatch.setattr(os, "replace", spy)
    path = write_json_atomic(tmp_path / "r.json", {"score": 2})
    (src, dst), = seen
    assert dst == path and src.parent == path.parent and src.name.startswith(".") and src.suffix == ".tmp"
    assert json.loads(path.read_text()) == {"score": 2} and not src.exists()


def test_result_and_picture_names():
    name = result_name("put-blocks", "test", "model", 10, "step0000200.pt")
    assert name == "put-blocks-test-model-n10-step0000200.pt.json"
    assert result_name("put-blocks", "val", "random", None, "-") == "put-blocks-val-random-n---.json"
    assert episode_viz_dir(Path("run/results") / name, 3) == Path("run/results/viz/put-blocks-test-model-n10-step0000200.pt/episode003")
