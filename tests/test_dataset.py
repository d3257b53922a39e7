"""How DemoDataset draws its batches over several tasks."""

import collections

import numpy as np
import pytest

from cliport6d.actions import pick_place
from cliport6d.data.dataset import DemoDataset
from cliport6d.data.labels import LabelSpec
from conftest import label_sample, mode_config

SPEC = LabelSpec.from_config(mode_config("planar_tiny"))


def dataset(steps_per_task: dict[str, int]) -> DemoDataset:
    """A dataset of ``steps_per_task`` samples per task on empty maps (no episode files)."""
    action = pick_place([-0.1, 0.05, 0.02], [0.0, -0.2, 0.05])
    d = DemoDataset.__new__(DemoDataset)
    d.spec = SPEC
    d.samples = [label_sample(action, SPEC, f"{t} {i}", task=t) for t, n in steps_per_task.items() for i in range(n)]
    return d


def tasks_drawn(d: DemoDataset, balance: str, n_batches: int = 60) -> collections.Counter:
    seen = collections.Counter()
    for step in range(n_batches):
        batch = next(d.batches(8, np.random.default_rng([0, step]), augment=False, balance=balance))
        seen.update(s.split()[0] for s in batch["instruction"])
    return seen


def test_tasks_balance_draws_each_task_alike_whatever_its_steps():
    d = dataset({"six-steps": 600, "one-step": 100})
    balanced, by_steps = tasks_drawn(d, "tasks"), tasks_drawn(d, "steps")
    assert abs(balanced["one-step"] / 480 - 0.5) < 0.08
    assert abs(by_steps["one-step"] / 480 - 1 / 7) < 0.06


def test_one_task_draws_the_same_batches_either_way():
    d = dataset({"only": 50})
    for step in range(3):
        a, b = (next(d.batches(8, np.random.default_rng([0, step]), augment=False, balance=x)) for x in ("tasks", "steps"))
        assert a["instruction"] == b["instruction"]


def test_an_unknown_balance_is_refused():
    with pytest.raises(ValueError, match="task balance"):
        next(dataset({"a": 3, "b": 3}).batches(2, np.random.default_rng(0), balance="uniform"))


def test_a_multi_task_run_from_before_the_balance_resumes_only_as_it_was_trained(tmp_path):
    from cliport6d.train import check_resume_config

    stored = {"task": "cliport-planar-seen", "steps": 10}  # written before task_balance existed: all steps shuffled
    now = {"task": "cliport-planar-seen", "steps": 10}
    check_resume_config(stored, {**now, "task_balance": "steps"}, tmp_path / "last.pt", n_tasks=9)
    with pytest.raises(ValueError, match="task_balance: 'steps' -> 'tasks'"):
        check_resume_config(stored, {**now, "task_balance": "tasks"}, tmp_path / "last.pt", n_tasks=9)
    check_resume_config(stored, {**now, "task_balance": "tasks"}, tmp_path / "last.pt", n_tasks=1)  # one task: the same batches
