"""Episodes on a Ray cluster (``backend=ray`` of scripts/demos.py and scripts/eval.py).

Each episode is one Ray task. A task runs in a Ray worker process that builds its simulator (and
policy) on its first task and keeps it for the next ones (a per-process cache in the caller's
module), runs its seed and returns the episode to the driver, which writes every file itself: the
workers need no shared file system, and a task killed mid-episode has written nothing. Ray retries
a task whose worker died (:data:`RETRIES`), so a lost worker costs its episode's time, not the run.

``ray`` is an optional dependency (the ``cluster`` extra, installed by scripts/setup.sh); this
module imports it only when a Ray backend is used.
"""

from __future__ import annotations

import collections
import logging
import socket
from typing import Any, Callable, Iterable, Iterator

BACKENDS = ("local", "ray")
# Ray re-runs a task this many times when its worker process or node dies (not when the task raises).
RETRIES = 3


class ClusterError(RuntimeError):
    """Ray is missing, or the cluster named by ``ray.address`` cannot be reached."""


def check_backend(backend: str) -> str:
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend={backend!r}; expected one of {list(BACKENDS)}")
    return backend


def connect(address: str | None, num_cpus: int | None) -> bool:
    """Join the Ray cluster at ``address`` (``auto``: the one ``ray start`` made on this machine;
    ``HOST:PORT``: a head node) or, with ``address=None``, start a local Ray instance with
    ``num_cpus`` CPUs (None: every core). Returns whether this call started Ray (then call
    :func:`disconnect` when done); a process already connected is left as it is."""
    try:
        import ray
    except ImportError as e:
        raise ClusterError("backend=ray needs the ray package: run ./scripts/setup.sh (it installs the 'cluster' "
                           "extra) or pip install -e '.[cluster]'") from e
    if ray.is_initialized():
        return False
    options: dict[str, Any] = {"include_dashboard": False, "logging_level": logging.WARNING, "configure_logging": True}
    if address:
        _probe(str(address))
        try:
            ray.init(address=str(address), **options)
        except (ConnectionError, RuntimeError, ValueError) as e:
            raise ClusterError(f"no Ray cluster at ray.address={address}: {e}. Start one with `ray start --head` "
                               f"(docs/usage.md, 'On a cluster'), or leave ray.address unset for a local Ray "
                               f"instance on this machine") from e
    else:
        ray.init(num_cpus=num_cpus, **options)
    return True


def _probe(address: str, timeout_s: float = 5.0) -> None:
    """Fail fast on a ``HOST:PORT`` nobody listens on: ``ray.init`` would retry for minutes."""
    hostport = address.removeprefix("ray://")
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        return  # "auto" and other forms: ray.init itself fails fast on them
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as e:
        raise ClusterError(f"no Ray cluster at ray.address={address}: cannot connect to {host}:{port} ({e}). Start one "
                           f"with `ray start --head` (docs/usage.md, 'On a cluster'), check the address and that the "
                           f"port is open, or leave ray.address unset for a local Ray instance on this machine") from e


def disconnect(started: bool) -> None:
    if started:
        import ray

        ray.shutdown()


def run_ordered(fn: Callable[..., Any], calls: Iterable[tuple], window: int | None = None) -> Iterator[Any]:
    """``fn(*args)`` for each ``args`` of ``calls`` as Ray tasks, yielding the results in the order
    of ``calls``. At most ``window`` tasks are submitted ahead (default: twice the cluster's CPUs),
    so that a caller who stops early (demo generation once it has ``n`` episodes) has few to
    cancel; closing the iterator cancels those still running. ``fn`` must be a module-level
    function (Ray imports it by name in each worker)."""
    import ray

    remote = ray.remote(num_cpus=1, max_retries=RETRIES, retry_exceptions=False)(fn)
    window = window or max(1, 2 * int(ray.cluster_resources().get("CPU", 1)))
    pending: collections.deque = collections.deque()
    calls = iter(calls)
    try:
        while True:
            while len(pending) < window:
                args = next(calls, None)
                if args is None:
                    break
                pending.append(remote.remote(*args))
            if not pending:
                return
            yield ray.get(pending.popleft())
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
