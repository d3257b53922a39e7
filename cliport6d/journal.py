"""An evaluation's append-only record of finished episodes, so that a killed evaluation resumes.

Each finished episode is one JSON line, flushed and fsynced as the episode ends, in
``<results>/journal/<result file name>l`` (:func:`journal_file`). The first line is the journal's
key: what the episodes depend on (the result file, the checkpoint's SHA-256, the evaluation config
apart from keys that change only speed or pictures; the result JSON keeps the SHA-256 too). A re-run with the same key takes the recorded
episodes instead of running them again; a journal with another key is set aside (renamed
``*.stale``) and the evaluation starts over. Once the result JSON is written the journal is removed.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from pathlib import Path
from typing import Any

from cliport6d.io import write_text_atomic

# eval.yaml keys that do not change an episode's outcome: a journal written under other values of
# these still holds the same episodes (``n_episodes``: the seeds are a prefix of a longer list).
NOT_IN_KEY = ("threads", "n_episodes", "save_viz", "save_video", "viz_episodes", "video_camera", "log_level",
              "checkpoint", "best_by", "best_over", "skip_done", "trust_checkpoint", "backend", "ray")


def journal_file(result_file: str | Path) -> Path:
    """Where evaluation journals the episodes of ``result_file``: ``<results>/journal/<name>l``."""
    result_file = Path(result_file)
    return result_file.parent / "journal" / (result_file.name + "l")


def file_sha256(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes (a checkpoint retrained under the same name differs)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


# eval.yaml keys added after results were written -> the value that repeats what those results ran
# (the executor before the option), so that an older result or journal still matches its config.
LATER_KEYS = {"turn_unreachable": False, "lift_below_table": False}


def _outcome_config(config: dict[str, Any]) -> dict[str, Any]:
    """``config`` without :data:`NOT_IN_KEY`, with :data:`LATER_KEYS` it lacks filled in, as it
    reads back from JSON (lists, not tuples)."""
    return json.loads(json.dumps({**LATER_KEYS, **{k: v for k, v in config.items() if k not in NOT_IN_KEY}}))


def journal_key(result_file: Path, config: dict[str, Any], checkpoint_sha256: str | None) -> dict[str, Any]:
    """What the journaled episodes of ``result_file`` depend on (``checkpoint_sha256``:
    :func:`file_sha256` of the checkpoint evaluated, None for the baselines)."""
    return {"result": result_file.name, "checkpoint_sha256": checkpoint_sha256, "config": _outcome_config(config)}


def holds_episodes(result_file: Path, key: dict[str, Any], seeds: list[int]) -> bool:
    """Whether ``result_file`` exists and holds exactly ``seeds``' episodes under ``key`` (what
    ``skip_done=true`` keeps instead of evaluating again)."""
    if not result_file.is_file():
        return False
    try:
        r = json.loads(result_file.read_text())
    except json.JSONDecodeError:
        return False
    return (r.get("checkpoint_sha256") == key["checkpoint_sha256"]
            and _outcome_config(r.get("config", {})) == key["config"]
            and [e["seed"] for e in r.get("episodes", [])] == list(seeds))


class EpisodeJournal:
    """Finished episodes of one result file: ``done[seed]`` is ``{"episode": ..., "seconds": ...}``
    read back from an earlier, interrupted run with the same key; :meth:`append` records one more."""

    def __init__(self, path: Path, key: dict[str, Any]):
        self.path, self.key = path, key
        self.done: dict[int, dict[str, Any]] = {}
        self._file = None
        if path.is_file():
            self._read()

    def _read(self) -> None:
        lines = self.path.read_text().splitlines()
        header = _json_or_none(lines[0]) if lines else None
        if header != {"key": self.key}:
            stale = self.path.with_name(self.path.name + ".stale")
            os.replace(self.path, stale)
            print(f"{self.path}: recorded under another checkpoint or config; set aside as {stale.name}, starting over")
            return
        rows = []
        for line in lines[1:]:
            row = _json_or_none(line)
            if row is None:  # a kill can cut the last line short; what follows it is not trusted
                break
            rows.append(line)
            self.done[int(row["episode"]["seed"])] = row
        if len(rows) < len(lines) - 1:
            write_text_atomic(self.path, "\n".join(lines[:1] + rows) + "\n")

    def append(self, episode: dict[str, Any], seconds: float) -> None:
        """Record one finished episode durably (flushed and fsynced before returning)."""
        if self._file is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fresh = not self.path.is_file()
            self._file = open(self.path, "a")
            if fresh:
                self._write({"key": self.key})
        self._write({"episode": episode, "seconds": seconds})
        self.done[int(episode["seed"])] = {"episode": episode, "seconds": seconds}

    def _write(self, row: dict[str, Any]) -> None:
        self._file.write(json.dumps(row) + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())

    def remove(self) -> None:
        """Close and delete the journal (its episodes are in the result JSON now)."""
        if self._file is not None:
            self._file.close()
            self._file = None
        self.path.unlink(missing_ok=True)
        with contextlib.suppress(OSError):  # the folder goes too once no other journal is in it
            self.path.parent.rmdir()


def _json_or_none(line: str) -> Any:
    try:
        return json.loads(line)
    except json.JSONDecodeError:
        return None
