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


class Session:
    """A connection to Ray made when first needed (:meth:`connect`): a run with nothing left to do
    starts no Ray. ``with Session(address, num_cpus) as ray_session: ...`` shuts down a local Ray
    instance it started on leaving; a cluster it joined keeps running."""

    def __init__(self, address: str | None, num_cpus: int | None) -> None:
        if num_cpus is not None and int(num_cpus) < 1:
            raise ValueError(f"ray.num_cpus={num_cpus}: a Ray instance needs at least 1 CPU (null: every core)")
        self.address, self.num_cpus = address, num_cpus
        self.started: bool | None = None  # None: not connected yet

    def connect(self) -> None:
        """Join the Ray cluster at ``address`` (``auto``: the one ``ray start`` made on this machine;
        ``HOST:PORT``: a head node) or, with ``address=None``, start a local Ray instance with
        ``num_cpus`` CPUs (None: every core; ignored with an address). A process already connected
        is left as it is."""
        if self.started is not None:
            return
        try:
            import ray
        except ImportError as e:
            raise ClusterError("backend=ray needs the ray package: run ./scripts/setup.sh (it installs the 'cluster' "
                               "extra) or pip install -e '.[cluster]'") from e
        if ray.is_initialized():
            self.started = False
            return
        options: dict[str, Any] = {"include_dashboard": False, "logging_level": logging.WARNING, "configure_logging": True}
        if self.address:
            _probe(str(self.address))
            try:
                ray.init(address=str(self.address), **options)
            except (ConnectionError, RuntimeError, ValueError) as e:
                raise ClusterError(f"no Ray cluster at ray.address={self.address}: {e}. Start one with `ray start --head` "
                                   f"(docs/usage.md, 'On a cluster'), or leave ray.address unset for a local Ray "
                                   f"instance on this machine") from e
        else:
            ray.init(num_cpus=self.num_cpus, **options)
        self.started = True

    def close(self) -> None:
        if self.started:
            import ray

            ray.shutdown()
        self.started = None

    def __enter__(self) -> "Session":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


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


class Ordered:
    """``fn(*args)`` for each ``args`` of ``calls`` as Ray tasks; iterating gives the results in
    the order of ``calls``. The first ``window`` tasks (default: twice the cluster's CPUs) are
    submitted at once, so the cluster works while the caller does something else, and at most
    ``window`` run ahead of the one awaited, so that a caller who stops early (demo generation once
    it has ``n`` episodes) has few to cancel. ``with Ordered(...) as results:`` cancels those still
    pending on leaving. ``fn`` must be a module-level function (Ray imports it by name in each
    worker)."""

    def __init__(self, fn: Callable[..., Any], calls: Iterable[tuple], window: int | None = None) -> None:
        import ray

        self._ray = ray
        self._remote = ray.remote(num_cpus=1, max_retries=RETRIES, retry_exceptions=False)(fn)
        self._window = window or max(1, 2 * int(ray.cluster_resources().get("CPU", 1)))
        self._calls = iter(calls)
        self._pending: collections.deque = collections.deque()
        self._submit()

    def _submit(self) -> None:
        while len(self._pending) < self._window:
            args = next(self._calls, None)
            if args is None:
                return
            self._pending.append(self._remote.remote(*args))

    def __iter__(self) -> Iterator[Any]:
        while self._pending:
            out = self._ray.get(self._pending.popleft())
            self._submit()
            yield out

    def close(self) -> None:
        for ref in self._pending:
            self._ray.cancel(ref, force=True)
        self._pending.clear()

    def __enter__(self) -> "Ordered":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
