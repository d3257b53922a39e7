"""The markdown report: a cell with several results of one run shows the latest step and names the
others; seconds per episode come from the timing files evaluation writes beside its results."""

from __future__ import annotations

import json

from cliport6d.io import result_name, timing_file, write_json_atomic
from cliport6d.report import write_report

TASK = "open-drawer"


def _result(agent: str, step: int | None, score: float) -> dict:
    model = agent == "model"
    return {"task": TASK, "split": "test", "agent": agent, "model": "tiny" if model else agent,
            "n_demos": 100 if model else None, "checkpoint": f"step{step:07d}.pt" if model else "-", "step": step,
            "privileged": agent == "oracle",
            "summary": {"n_episodes": 2, "mean_score": score, "ci95": 1.0, "success_rate": score / 100, "mean_steps": 1.0,
                        "failure_reasons": {}},
            "episodes": [], "config": {}}


def test_report_names_hidden_steps_and_episode_seconds(tmp_path):
    results = tmp_path / "results"
    for agent, step, score in (("model", 300, 56.0), ("model", 1169, 74.0), ("oracle", None, 100.0)):
        r = _result(agent, step, score)
        path = write_json_atomic(results / result_name(TASK, "test", agent, r["n_demos"], r["checkpoint"]), r)
        if agent != "model" or step == 1169:  # the step-300 result has no timing file (evaluated before timings)
            write_json_atomic(timing_file(path), {"result": path.name, "threads": 2, "recorded_episodes": 0, "mean_s": 2.5,
                                                  "median_s": 2.0, "max_s": 3.5, "seconds": [1.5, 3.5] if step else [2.0, 3.0]})
    md = write_report([results], tmp_path / "out").read_text()
    assert "| tiny | 74.0 +- 1.0 (74%) |" in md  # the latest step is the one shown
    assert (f"tiny, open-drawer (100 demos): the cell shows step0001169.pt ({results}); also evaluated: "
            f"step0000300.pt ({results}): 56.0 +- 1.0 (56%).") in md
    assert "| tiny | open-drawer (100 demos) | 2 | 2.5 | 2.0 | 3.5 | 2 |" in md
    assert "| oracle (privileged) | open-drawer (100 demos) | 2 | 2.5 | 2.0 | 3.5 | 2 |" in md
    # timing files are not results: the table has one model row and one oracle row
    assert md.count("| tiny |") == 2 and json.loads(timing_file(path).read_text())["result"] == path.name


def test_a_multi_task_model_has_its_own_row_and_published_scores_sit_beside_ours(tmp_path):
    import pytest

    results = tmp_path / "results"
    single, multi = _result("model", 100, 60.0), {**_result("model", 200, 40.0), "trained_on": [TASK, "close-drawer"]}
    write_json_atomic(results / "single.json", {**single, "trained_on": [TASK]})
    write_json_atomic(results / "multi.json", multi)
    published = tmp_path / "theirs.yaml"
    published.write_text(f"source: a paper\nrows:\n  Theirs:\n    {TASK}: {{1: 5.0, 100: 88.5}}\n    close-drawer: {{100: 1.0}}\n")
    md = write_report([results], tmp_path / "out", mean_over=[TASK, "close-drawer"], published=published).read_text()
    assert "| tiny | 60.0 +- 1.0 (60%) | 60.0 (60%), 1 of 2 tasks |" in md
    assert "| tiny (multi-task, 2 tasks) | 40.0 +- 1.0 (40%) |" in md
    # only the table's columns: open-drawer at 100 demos (close-drawer has no column here)
    assert "| Theirs (theirs) | 88.5 | 88.5, 1 of 2 tasks |" in md
    assert "Rows marked (theirs): published mean scores, not run here (a paper; theirs.yaml)." in md
    published.write_text("rows: [1, 2]\n")
    with pytest.raises(ValueError, match="theirs.yaml"):
        write_report([results], tmp_path / "out", published=published)
