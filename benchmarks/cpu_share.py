"""How much of the CPU a benchmark actually had: steal and other processes' load distort timings.

Shared virtual machines lose time to the host ("steal"); on the 2-core machine this project was
measured on, steal reached 50 % at times. Every benchmark records what it saw so a table can be read
against it (and reruns compared).
"""

from __future__ import annotations

import os
from pathlib import Path

_STAT = Path("/proc/stat")


def _cpu_jiffies() -> list[int] | None:
    """The aggregate ``cpu`` line of /proc/stat (user nice system idle iowait irq softirq steal), or
    None where there is no /proc (not Linux)."""
    try:
        return [int(v) for v in _STAT.read_text().splitlines()[0].split()[1:9]]
    except (OSError, ValueError, IndexError):
        return None


class CpuShare:
    """``with CpuShare() as c: ...`` then ``c.summary()``: steal %, busy % of all CPUs and load over
    the block (None where /proc/stat cannot be read)."""

    def __enter__(self) -> "CpuShare":
        self._start = _cpu_jiffies()
        self._end = None
        return self

    def __exit__(self, *exc) -> None:
        self._end = _cpu_jiffies()

    def summary(self) -> dict:
        if self._start is None or self._end is None:
            return {"steal_pct": None, "busy_pct": None, "load_1min": None, "cpus": os.cpu_count()}
        d = [b - a for a, b in zip(self._start, self._end)]
        total = max(sum(d), 1)
        busy = total - d[3] - d[4] - d[7]  # not idle, not iowait, not stolen
        return {"steal_pct": round(100 * d[7] / total, 1), "busy_pct": round(100 * busy / total, 1),
                "load_1min": round(os.getloadavg()[0], 2), "cpus": os.cpu_count()}

    def line(self) -> str:
        s = self.summary()
        if s["steal_pct"] is None:
            return "CPU share: unknown (no /proc/stat)"
        return (f"CPU share during the run: {s['steal_pct']}% stolen by the host, {s['busy_pct']}% of "
                f"{s['cpus']} CPUs busy, load {s['load_1min']}")
