"""Behaviour cloning of the two-stream model on demonstration files (the code behind scripts/train.py).

Each step's batch and augmentation come from ``np.random.default_rng([seed, step, rank])``, so a run
is reproducible and ``resume=true`` continues exactly: ``last.pt`` holds the model, optimiser,
scheduler and step, and nothing else carries state from one step to the next (the ``stepNNNNNNN.pt``
files that evaluation reads hold the same minus the optimiser).

Under ``torchrun --nproc_per_node=N`` the same code trains with torch DDP (one process per rank,
gradients all-reduced); run plainly it is one process.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from cliport6d import cpu
from cliport6d.data.dataset import BALANCES, DatasetError, DemoDataset
from cliport6d.data.labels import LabelSpec
from cliport6d.io import write_text_atomic
from cliport6d.models import build_model, load_checkpoint, save_checkpoint
from cliport6d.models.weights import check_weights
from cliport6d.optim import InBackwardAdamW, InBackwardAdamW8bit
from cliport6d.overrides import check_removed, check_types
from cliport6d.runlock import run_lock
from cliport6d.sim.cameras import CONFIG_DIR
from cliport6d.task import expand_tasks, task_source
from cliport6d.tracking import TrainingLog, check_loggers


class _LossModule(torch.nn.Module):
    """DDP needs gradients to come out of forward(); this makes forward the model's loss."""

    def __init__(self, model: torch.nn.Module):
        super().__init__()
        self.model = model

    def forward(self, batch: dict) -> tuple[torch.Tensor, dict]:
        return self.model.loss(batch)


def _dist() -> tuple[int, int]:
    """(rank, world size); initialises the process group under torchrun."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not torch.distributed.is_initialized():
        torch.distributed.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    return (torch.distributed.get_rank(), world) if world > 1 else (0, 1)


def _agreed(flags: list[bool], world: int, device: torch.device, by: str) -> list[bool]:
    """``flags`` as every rank sees them, in one collective: each true on ``by="all"`` ranks, or
    rank 0's (``by="rank 0"``). One rank leaving the training loop alone would leave the others
    waiting in an all-reduce."""
    if world == 1:
        return flags
    t = torch.tensor([float(f) for f in flags], device=device)
    if by == "all":
        torch.distributed.all_reduce(t, op=torch.distributed.ReduceOp.MIN)
    else:
        torch.distributed.broadcast(t, 0)
    return [bool(v) for v in t.tolist()]


MOMENTS = ("fp32", "int8")


def make_optimizer(params: list[torch.nn.Parameter], cfg: DictConfig, world: int) -> torch.optim.AdamW:
    """AdamW, stepped inside backward (:class:`InBackwardAdamW`, the same update with no gradient
    buffers) unless something needs every gradient at once: ``optim.step_in_backward`` is
    ``auto`` (in backward unless ``grad_clip`` is set or DDP runs), ``true`` or ``false``.
    ``optim.moments: int8`` stores the moments in 8 bits (:class:`InBackwardAdamW8bit`, an
    approximation; in backward only)."""
    choice = str(cfg.optim.step_in_backward).lower()
    if choice not in ("auto", "true", "false"):
        raise ValueError(f"optim.step_in_backward must be auto, true or false; got {choice!r}")
    moments = str(cfg.optim.moments)
    if moments not in MOMENTS:
        raise ValueError(f"optim.moments must be one of {MOMENTS}; got {moments!r}")
    blockers = " and ".join(why for why, on in (("optim.grad_clip is set", bool(cfg.optim.grad_clip)),
                                                (f"DDP all-reduces gradients ({world} processes)", world > 1)) if on)
    int8_only = "optim.moments=int8 is implemented in the in-backward optimiser only"
    if moments == "int8" and blockers:
        raise ValueError(f"{int8_only}, but {blockers}; set optim.moments=fp32")
    if moments == "int8" and choice == "false":
        raise ValueError(f"{int8_only}; set optim.step_in_backward=auto")
    if choice == "true" and blockers:
        raise ValueError(f"optim.step_in_backward=true updates each parameter during backward, but "
                         f"{blockers}; set optim.step_in_backward=auto or false")
    lr, wd = float(cfg.optim.lr), float(cfg.optim.weight_decay)
    if moments == "int8":
        return InBackwardAdamW8bit(params, lr=lr, weight_decay=wd)
    if choice == "true" or (choice == "auto" and not blockers):
        return InBackwardAdamW(params, lr=lr, weight_decay=wd)
    # fused: one kernel per step instead of a dozen passes over every parameter; on the 2-core CPU
    # this takes cliport_cpu's optimiser step (54M parameters) from ~0.7 s to ~0.1 s
    return torch.optim.AdamW(params, lr=lr, weight_decay=wd, fused=True)


def optimizer_step(total: torch.Tensor, opt: torch.optim.Optimizer, params: list[torch.nn.Parameter] = (),
                   grad_clip: float | None = None) -> None:
    """One update from the loss ``total``: gradients cleared, backward, clipped to ``grad_clip``
    (norm over ``params``) when set, then the optimiser's step (the training loop and the training
    benchmarks share it, so they time the same update)."""
    opt.zero_grad(set_to_none=True)
    total.backward()
    if grad_clip:
        torch.nn.utils.clip_grad_norm_(params, float(grad_clip))
    opt.step()


def make_scheduler(opt: torch.optim.Optimizer, cfg: DictConfig) -> torch.optim.lr_scheduler.LambdaLR:
    warm, total = int(cfg.optim.warmup_steps), int(cfg.steps)

    def factor(step: int) -> float:
        if step < warm:
            return (step + 1) / warm
        if cfg.optim.schedule == "cosine":
            return 0.5 * (1 + math.cos(math.pi * min(1.0, (step - warm) / max(1, total - warm))))
        return 1.0

    return torch.optim.lr_scheduler.LambdaLR(opt, factor)


def checkpoint_dir(run_dir: str | Path) -> Path:
    return Path(run_dir) / "checkpoints"


def _to_device(batch: dict, device: torch.device) -> dict:
    return {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}


@torch.no_grad()
def validation_loss(model: torch.nn.Module, data: DemoDataset, batch_size: int, device: torch.device) -> dict[str, float]:
    """Mean losses over every val sample, without augmentation."""
    from cliport6d.data.dataset import collate

    sums: dict[str, float] = {}
    n = 0
    for start in range(0, len(data), batch_size):
        samples = [data.sample(i) for i in range(start, min(len(data), start + batch_size))]
        total, parts = model.loss(_to_device(collate(samples, data.spec), device))
        for k, v in {"total": total, **parts}.items():
            sums[k] = sums.get(k, 0.0) + float(v) * len(samples)
        n += len(samples)
    return {k: v / n for k, v in sums.items()}


def _demo_sources(cfg: DictConfig, tasks: list[str]) -> dict[str, str] | None:
    """What each task's demos must have been made by (None: ``allow_stale_demos``, not checked)."""
    return None if cfg.allow_stale_demos else {t: task_source(t) for t in tasks}


def _val_dataset(cfg: DictConfig, tasks: list[str], spec: LabelSpec) -> DemoDataset | None:
    """The val split's first ``n_val_demos`` episodes per task, or None (one line printed) when
    validation is off: ``val_every=0`` or ``n_val_demos=0``."""
    if int(cfg.val_every) <= 0 or int(cfg.n_val_demos) <= 0:
        why = "val_every=0" if int(cfg.val_every) <= 0 else "n_val_demos=0"
        print(f"validation off ({why}): no val losses in metrics.jsonl or TensorBoard")
        return None
    try:
        return DemoDataset(cfg.data_dir, tasks, "val", int(cfg.n_val_demos), spec, _demo_sources(cfg, tasks))
    except DatasetError as e:
        raise DatasetError(f"validation (val_every={cfg.val_every}) reads n_val_demos={cfg.n_val_demos} episodes per "
                           f"task from the val split: {e}; or set n_val_demos=0 to train without validation") from e


# Training stops after `steps` or once `train_minutes` are spent; `stop_at` splits a run into jobs.
REMOVED_KEYS = {"time_limit_min": "train_minutes=M (the run's training budget, counted across resumes) or "
                                  "stop_at=STEP (end this process after that step; resume=true continues)"}

# train.yaml keys a resumed run may change: where files are, how long and how often this process
# works, what it logs; everything else decides the weights, so a resume that changes it is refused.
RESUMABLE_KEYS = ("resume", "trust_checkpoint", "stop_at", "train_minutes", "log_every", "val_every",
                  "save_every", "n_val_demos", "device", "threads", "data_dir", "run_dir", "log_level", "logger",
                  "allow_stale_demos")


# train.yaml keys added after runs were made, with the value that reproduces how those runs trained.
EARLIER_BEHAVIOUR = {"task_balance": "steps"}


def check_resume_config(stored: dict | None, current: dict, where: Path, n_tasks: int = 1) -> None:
    """Refuse to resume the run whose last checkpoint ``where`` was written under ``stored`` with
    ``current``, a config that differs outside :data:`RESUMABLE_KEYS`. Keys newer than the
    checkpoint are compared with :data:`EARLIER_BEHAVIOUR` where it has them and not at all
    otherwise, nor are ``model`` / ``mode`` (:func:`load_checkpoint` compares those);
    ``task_balance`` only with several tasks (``n_tasks``), since with one task every balance draws
    the same batches."""
    if stored is None:
        return
    stored = {**EARLIER_BEHAVIOUR, **stored}
    if n_tasks == 1:
        stored, current = ({k: v for k, v in d.items() if k != "task_balance"} for d in (stored, current))

    def changed(a: dict, b: dict, prefix: str) -> list[str]:
        out = []
        for k in sorted(set(a) & set(b)):
            if not prefix and k in (*RESUMABLE_KEYS, "model", "mode"):
                continue
            if isinstance(a[k], dict) and isinstance(b[k], dict):
                out += changed(a[k], b[k], f"{prefix}{k}.")
            elif a[k] != b[k]:
                out.append(f"{prefix}{k}: {a[k]!r} -> {b[k]!r}")
        return out

    diffs = changed(stored, current, "")
    if diffs:
        raise ValueError(f"resume=true with another config than {where} was trained with: " + "; ".join(diffs[:8])
                         + f". Restore those settings, or train into a new run_dir (a resume may change only "
                         f"{', '.join(RESUMABLE_KEYS)})")


class NonFiniteLossError(FloatingPointError):
    """Training met a NaN or infinite loss."""


class TrainingStopped(Exception):
    """A signal (a scheduler's SIGTERM before it kills the job, Ctrl-C) ended training after step
    ``step``, whose checkpoint is written: ``resume=true`` continues from it."""

    def __init__(self, signum: int, step: int, checkpoint: Path):
        self.signum, self.step, self.checkpoint = signum, step, checkpoint
        super().__init__(f"{signal.Signals(signum).name} after step {step}: {checkpoint} is written; "
                         f"resume=true with the same run_dir continues the run from it")


STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT)


@contextlib.contextmanager
def _stop_requests():
    """-> a list that gets the number of the first of :data:`STOP_SIGNALS` this process receives.
    The training loop ends at the next step's end with a checkpoint, so a pre-empted job loses no
    steps; a second signal interrupts at once (KeyboardInterrupt). Off outside the main thread,
    where Python cannot install handlers."""
    got: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield got
        return

    def request(signum: int, frame) -> None:
        if got:
            raise KeyboardInterrupt
        got.append(signum)

    previous = {s: signal.signal(s, request) for s in STOP_SIGNALS}
    try:
        yield got
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def train(cfg: DictConfig) -> Path:
    """Train per ``cfg`` (configs/train.yaml); returns the run folder. Rank 0 holds the run
    folder's lock (:func:`cliport6d.runlock.run_lock`) throughout: one training per folder."""
    check_types(cfg, CONFIG_DIR / "train.yaml")
    check_removed(cfg, REMOVED_KEYS)
    check_weights(cfg.model)  # a missing pretrained encoder stops here, before demos are read
    check_loggers(cfg.logger)
    if cfg.task_balance not in BALANCES:
        raise ValueError(f"task_balance={cfg.task_balance!r}: expected one of {list(BALANCES)} (configs/train.yaml)")
    cpu.configure(cfg.threads or None)  # first: threads started later inherit its settings
    rank, world = _dist()
    with run_lock(cfg.run_dir) if rank == 0 else contextlib.nullcontext():
        return _train(cfg, rank, world)


def _train(cfg: DictConfig, rank: int, world: int) -> Path:
    device = torch.device(cfg.device if cfg.device != "auto" else ("cuda" if torch.cuda.is_available() else "cpu"))
    if device.type == "cuda" and world > 1:
        device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", 0)))
        torch.cuda.set_device(device)  # NCCL's collectives run on the current device
    run = Path(cfg.run_dir)
    ckdir = checkpoint_dir(run)
    tasks = expand_tasks(cfg.task)
    mode = OmegaConf.to_container(cfg.mode, resolve=True)
    spec = LabelSpec.from_config(mode)
    data = DemoDataset(cfg.data_dir, tasks, "train", int(cfg.n_demos), spec, _demo_sources(cfg, tasks))
    val = _val_dataset(cfg, tasks, spec)

    torch.manual_seed(int(cfg.seed))
    start = 0
    elapsed0 = 0.0  # training seconds before this process (resume), for curves against wall-clock
    last = ckdir / "last.pt"
    if cfg.resume and last.exists():
        ck = load_checkpoint(last, cfg.model, mode, map_location=device, trust=bool(cfg.trust_checkpoint))
        check_resume_config(ck.extra.get("config"), OmegaConf.to_container(cfg, resolve=True), last, len(tasks))
        model = ck.model
        start = int(ck.extra["step"])
        elapsed0 = float(ck.extra.get("elapsed_s", 0.0))
    else:
        if cfg.resume:
            print(f"resume=true but {last} does not exist: starting from step 0")
        model = build_model(cfg.model, mode).to(device)
        ck = None
    params = list(model.trainable_parameters())
    opt = make_optimizer(params, cfg, world)
    sched = make_scheduler(opt, cfg)
    if ck is not None:
        opt.load_state_dict(ck.extra["optimizer"])
        sched.load_state_dict(ck.extra["scheduler"])
    net: torch.nn.Module = _LossModule(model)
    if world > 1:
        net = torch.nn.parallel.DistributedDataParallel(net, device_ids=[device.index] if device.type == "cuda" else None)

    log = None
    if rank == 0:
        run.mkdir(parents=True, exist_ok=True)
        write_text_atomic(run / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True))
        # A killed run logged steps after the checkpoint this one starts from (a fresh start: step 0);
        # they are logged again below, so drop them from metrics.jsonl and hide them in TensorBoard.
        _truncate_metrics(run / "metrics.jsonl", start)
        log = TrainingLog(run, cfg.logger, start, OmegaConf.to_container(cfg, resolve=True), resume=bool(cfg.resume))
    metrics_path = run / "metrics.jsonl"
    t_start = time.perf_counter()

    def elapsed() -> float:
        return elapsed0 + time.perf_counter() - t_start

    def save(step: int, val_losses: dict | None, step_file: bool = True) -> None:
        extra = {"step": step, "elapsed_s": elapsed(), "scheduler": sched.state_dict(), "val": val_losses,
                 "tasks": tasks, "n_demos": int(cfg.n_demos), "config": OmegaConf.to_container(cfg, resolve=True)}
        # Evaluation reads only weights; AdamW's two moments would triple every step file, so only
        # last.pt (what resume=true reads) carries the optimiser.
        if step_file:
            save_checkpoint(ckdir / f"step{step:07d}.pt", model, extra)
        save_checkpoint(last, model, {**extra, "optimizer": opt.state_dict()})

    with _stop_requests() as stops:
        try:
            model.train()
            max_rotation = np.deg2rad(float(cfg.mode.augment_rotation_deg))  # the mode's (configs/mode/*.yaml)
            # stop_at ends this process early (a checkpoint is written) so a long run can be split into jobs
            # that each fit a time limit; resume=true continues it on the same schedule.
            end = int(cfg.steps) if cfg.stop_at is None else min(int(cfg.steps), int(cfg.stop_at))
            budget_s = None if cfg.train_minutes is None else 60 * float(cfg.train_minutes)
            if budget_s is not None and elapsed0 >= budget_s and start < end:
                print(f"train_minutes={cfg.train_minutes} already spent by step {start} ({elapsed0 / 60:.1f} min): no further steps")
                end = start
            bar = tqdm(range(start, end), initial=start, total=int(cfg.steps), desc="train", disable=rank != 0)
            t_last = time.perf_counter()
            for step in bar:
                rng = np.random.default_rng([int(cfg.seed), step, rank])
                # Under DDP every rank draws the step's order from the same generator and takes its own
                # slice of it, so no sample is in two ranks' batches; each rank augments its own.
                order_rng = np.random.default_rng([int(cfg.seed), step]) if world > 1 else None
                torch.manual_seed(int(cfg.seed) * 1_000_003 + step)
                batch = _to_device(next(data.batches(int(cfg.batch_size), rng, augment=bool(cfg.augment), max_rotation=max_rotation,
                                                     order_rng=order_rng, shard=(rank, world),
                                                     balance=str(cfg.task_balance))), device)
                total, parts = net(batch)
                if not _agreed([bool(torch.isfinite(total))], world, device, by="all")[0]:  # before backward: the optimiser steps inside it
                    raise NonFiniteLossError(
                        f"step {step + 1}: the loss is {float(total.detach())} ("
                        + ", ".join(f"{k} {float(v.detach()):.4g}" for k, v in parts.items())
                        + f"); stopped before updating the weights. The last good checkpoint is kept "
                        f"({ckdir / 'last.pt'} if it exists); lower optim.lr, set optim.grad_clip, or check the demos of this batch")
                optimizer_step(total, opt, params, cfg.optim.grad_clip)
                sched.step()
                done = step + 1
                val_losses = None
                if rank == 0:
                    if done % int(cfg.log_every) == 0 or done == int(cfg.steps):
                        now = time.perf_counter()
                        rate = int(cfg.log_every) / max(now - t_last, 1e-9)
                        t_last = now
                        logs = {"step": done, "elapsed_s": elapsed(), "loss": float(total.detach()), "lr": sched.get_last_lr()[0],
                                "steps_per_s": rate,
                                **{f"loss/{k}": float(v) for k, v in parts.items()}}
                        log.scalars("train", {k: v for k, v in logs.items() if k != "step"}, done)
                        _append_jsonl(metrics_path, logs)
                        bar.set_postfix(loss=f"{float(total.detach()):.3f}", it_s=f"{rate:.2f}")
                    if val is not None and (done % int(cfg.val_every) == 0 or done == int(cfg.steps)):
                        val_losses = validation_loss(model, val, int(cfg.batch_size), device)
                        model.train()
                        log.scalars("val", val_losses, done)
                        _append_jsonl(metrics_path, {"step": done, "elapsed_s": elapsed(), **{f"val/{k}": v for k, v in val_losses.items()}})
                # train_minutes counts the run's minutes across resumes. Rank 0's clock decides for every
                # rank, which must stop after the same step; so does rank 0's stop signal.
                out_of_budget, stopping = _agreed([budget_s is not None and elapsed() > budget_s, bool(stops)],
                                                  world, device, by="rank 0")
                stopping = stopping and done < end and not out_of_budget  # else the run ends as planned
                scheduled = done % int(cfg.save_every) == 0 or done == end or out_of_budget
                if rank == 0 and (scheduled or stopping):
                    # a stop writes last.pt only: the step files, which evaluation compares, stay
                    # those of the run's schedule, whether or not it was interrupted
                    save(done, val_losses, step_file=scheduled)
                if stopping:
                    raise TrainingStopped(stops[0] if stops else signal.SIGTERM, done, last)
                if out_of_budget:
                    if rank == 0:
                        print(f"train_minutes={cfg.train_minutes} spent after step {done}: the run's training budget")
                    break
        except BaseException as e:
            if log is not None:  # TensorBoard flushed, the MLflow run KILLED or FAILED
                log.close("KILLED" if isinstance(e, (TrainingStopped, KeyboardInterrupt)) else "FAILED")
            raise
    if log is not None:
        log.close()
    if world > 1:
        torch.distributed.destroy_process_group()
    return run


def _truncate_metrics(path: Path, step: int) -> None:
    """Keep only the rows of ``path`` (metrics.jsonl) logged at or before ``step`` (the checkpoint
    a resumed run starts from; 0 for a fresh start), rewriting it atomically."""
    if not path.is_file():
        return
    lines = path.read_text().splitlines(keepends=True)
    # A kill can cut the last row short; it is after the checkpoint, so it goes with the others.
    kept = [line for line in lines if (s := _row_step(line)) is not None and s <= step]
    if len(kept) < len(lines):
        write_text_atomic(path, "".join(kept))


def _row_step(line: str) -> int | None:
    """The ``step`` of one metrics.jsonl line; None for a blank or cut-short line."""
    try:
        return int(json.loads(line)["step"])
    except (json.JSONDecodeError, KeyError, TypeError, ValueError):
        return None


def _append_jsonl(path: Path, row: dict[str, Any]) -> None:
    with open(path, "a") as f:
        f.write(json.dumps(row) + "\n")
