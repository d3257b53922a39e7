"""One training per run directory: a lock file naming its holder.

Two trainings writing one run directory would interleave their checkpoints and metrics. Training
holds ``<run_dir>/train.lock`` (JSON: pid, host, start time) while it runs; a second one stops at
once naming the holder. A lock left by a killed process (same host, pid no longer running) is
stale and taken over with a message. Evaluation takes no lock: it only reads checkpoints.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import time
from pathlib import Path
from typing import Iterator

LOCK_NAME = "train.lock"


class RunLockedError(RuntimeError):
    """The run directory is held by another training process."""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


def _holder(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None  # removed meanwhile, or cut short by a kill between create and write


def _mtime(path: Path) -> float:
    try:
        return path.stat().st_mtime
    except OSError:
        return 0.0


@contextlib.contextmanager
def run_lock(run_dir: str | Path) -> Iterator[Path]:
    """Hold ``run_dir/train.lock`` for the block; raises :class:`RunLockedError` if a live
    process holds it."""
    path = Path(run_dir) / LOCK_NAME
    path.parent.mkdir(parents=True, exist_ok=True)
    me = {"pid": os.getpid(), "host": socket.gethostname(), "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    for _ in range(3):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            held = _holder(path)
            if held is None and time.time() - _mtime(path) < 2.0:  # its holder may be writing it now
                time.sleep(0.5)
                continue
            if held is not None and held.get("host") != me["host"]:
                raise RunLockedError(
                    f"{path}: run directory held by pid {held.get('pid')} on host {held.get('host')} since "
                    f"{held.get('started')}; use another run_dir, or delete the lock file if that training has ended") from None
            if held is not None and _alive(int(held.get("pid", -1))):
                raise RunLockedError(
                    f"{path}: run directory held by training pid {held['pid']} (this host) since {held.get('started')}; "
                    f"wait for it, stop it, or use another run_dir") from None
            print(f"{path}: stale lock of pid {held.get('pid') if held else '?'} (no longer running): taken over")
            path.unlink(missing_ok=True)
            continue
        with os.fdopen(fd, "w") as f:
            json.dump(me, f)
        break
    else:
        raise RunLockedError(f"{path}: could not take the lock (another process keeps re-creating it)")
    try:
        yield path
    finally:
        if _holder(path) == me:
            path.unlink(missing_ok=True)
