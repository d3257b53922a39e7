"""The experiment scripts that make the committed tables, end to end on a tiny config."""

import json
import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _sixdof_table(out: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "TASKS": "pick-cube-color-seen-colors open-drawer", "MODE": "sixdof_tiny", "MODEL": "tiny",
           "N_VAL": "1", "N_TEST": "1", "CHECKPOINTS": "1", "TRAIN_MINUTES": "10",
           "SIM_ARGS": "camera.width=64 camera.height=64"}
    # a mode override reaches the demos and evaluations too (a checkpoint refuses another mode)
    p = subprocess.run([str(ROOT / "scripts/experiments/sixdof_table.sh"), str(out), "2", "1", "log_every=1",
                        "mode.n_rotations=4"],
                       env=env, cwd=ROOT, capture_output=True, text=True, timeout=1500)
    assert p.returncode == 0, f"sixdof_table.sh failed:\n{p.stdout[-4000:]}\n{p.stderr[-4000:]}"
    return p


@pytest.mark.slow
def test_sixdof_table_makes_the_table_and_resumes(tmp_path):
    out = tmp_path / "table"
    _sixdof_table(out)
    md = (out / "report.md").read_text()
    header = next(line for line in md.splitlines() if line.startswith("| agent |"))
    assert "open-drawer (1 demos)" in header and "pick-cube-color-seen-colors (1 demos)" in header
    assert "mean over 8 tasks" in header
    table = md.split("\n\n")[2].splitlines()  # the results table: title, legend, then it
    rows = {line.split(" | ")[0].lstrip("| "): line for line in table[2:]}
    assert {"tiny", "random", "oracle (privileged)"} <= set(rows)
    assert rows["oracle (privileged)"].rstrip(" |").endswith("1 of 8 tasks")  # open-drawer is not a category's task
    assert (out / "index.html").is_file()
    for task in ("pick-cube-color-seen-colors", "open-drawer"):
        results = list((out / task / "run-n1" / "results").glob("*-test-model-*.json"))
        assert len(results) == 1 and json.loads(results[0].read_text())["summary"]["n_episodes"] == 1
        assert (out / task / "run-n1" / "learning_curves.png").is_file()
        assert "n_rotations: 4" in (out / task / "run-n1" / "config.yaml").read_text()
    written = {p: p.stat().st_mtime_ns for p in [*out.rglob("*.pt"), *out.rglob("*.h5"), *out.rglob("results/*.json")]}

    again = _sixdof_table(out)  # everything is done: nothing is trained or evaluated again
    assert again.stdout.count("already evaluated") == 8  # val, test, random, oracle per task
    assert {p: p.stat().st_mtime_ns for p in written} == written
    assert (out / "report.md").read_text() == md


def _cliport_table(out: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "MODE": "planar_tiny", "MODEL": "tiny", "N_VAL": "1", "N_TEST": "1", "CHECKPOINTS": "1",
           "TRAIN_MINUTES": "10", "MULTI_MINUTES": "10", "MULTI_STEPS": "2", "SIM_ARGS": "camera.width=64 camera.height=64",
           "SINGLE": "put-blocks-in-bowls-seen-colors", "DEMO_COUNTS": "1",
           "MULTI": "[put-blocks-in-bowls-seen-colors,towers-of-hanoi-seq-seen-colors]",
           "UNSEEN": "put-blocks-in-bowls-unseen-colors"}
    p = subprocess.run([str(ROOT / "scripts/experiments/cliport_table.sh"), str(out), "2", "1", "log_every=1",
                        "mode.n_rotations=4"],
                       env=env, cwd=ROOT, capture_output=True, text=True, timeout=1500)
    assert p.returncode == 0, f"cliport_table.sh failed:\n{p.stdout[-4000:]}\n{p.stderr[-4000:]}"
    return p


@pytest.mark.slow
def test_cliport_table_makes_the_table_and_resumes(tmp_path):
    out = tmp_path / "table"
    _cliport_table(out)
    md = (out / "report.md").read_text()
    header = next(line for line in md.splitlines() if line.startswith("| agent |"))
    for task in ("put-blocks-in-bowls-seen-colors", "towers-of-hanoi-seq-seen-colors", "put-blocks-in-bowls-unseen-colors"):
        assert f"{task} (1 demos)" in header
    assert "mean over 2 tasks" in header
    table = md.split("\n\n")[2].splitlines()  # the results table: title, legend, then it
    rows = {line.split(" | ")[0].lstrip("| "): line.split(" | ") for line in table[2:]}
    assert {"tiny", "tiny (multi-task, 2 tasks)", "random", "oracle (privileged)",
            "CLIPort single-task (theirs)", "CLIPort multi-task (theirs)"} <= set(rows)
    # CLIPort's published 1-demo put-blocks score, in the put-blocks column
    col = header.split(" | ").index("put-blocks-in-bowls-seen-colors (1 demos)")
    assert rows["CLIPort single-task (theirs)"][col] == "23.5"
    assert rows["tiny"][header.split(" | ").index("towers-of-hanoi-seq-seen-colors (1 demos)")] == "-"  # no single-task run
    multi = list((out / "multi" / "run-n1" / "results").glob("*-test-model-*.json"))
    assert sorted(json.loads(f.read_text())["task"] for f in multi) == [
        "put-blocks-in-bowls-seen-colors", "put-blocks-in-bowls-unseen-colors", "towers-of-hanoi-seq-seen-colors"]
    assert "(theirs)" in (out / "index.html").read_text()
    assert "n_rotations: 4" in (out / "multi" / "run-n1" / "config.yaml").read_text()
    written = {p: p.stat().st_mtime_ns for p in [*out.rglob("*.pt"), *out.rglob("*.h5"), *out.rglob("results/*.json")]}

    again = _cliport_table(out)  # everything is done: nothing is trained or evaluated again
    assert "already evaluated" in again.stdout
    assert {p: p.stat().st_mtime_ns for p in written} == written
    assert (out / "report.md").read_text() == md
