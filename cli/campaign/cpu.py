"""CPU seconds of a stack's services, from ``/proc/<pid>/stat`` of each process supervisord runs.

A sample is taken before and after each episode; the difference is what each
service spent on it. User and system time of the process and of its children
it waited for (the planner's search runs as a child process) are counted. A
process that restarted in between (another pid) is counted from its start.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple

from cli.supervise import StackDir, StackDown

__all__ = ["Sample", "sample", "spent"]

_TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")


class Sample(NamedTuple):
    pid: int
    cpu_s: float


def _cpu_s(pid: int) -> float | None:
    """utime + stime + cutime + cstime of ``pid`` in seconds; None when it is gone."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat.rpartition(")")[2].split()  # fields from the 3rd (state) on; comm may hold spaces
    return sum(int(fields[i]) for i in (11, 12, 13, 14)) * _TICK_S


def sample(run_dir: Path) -> dict[str, Sample]:
    """Each supervised process's CPU seconds so far (nothing when the stack does not answer)."""
    try:
        infos = StackDir(run_dir).processes()
    except StackDown:
        return {}
    out = {}
    for info in infos:
        cpu = _cpu_s(info["pid"]) if info["pid"] else None
        if cpu is not None:
            out[info["name"]] = Sample(info["pid"], cpu)
    return out


def spent(before: dict[str, Sample], after: dict[str, Sample]) -> dict[str, float]:
    """CPU seconds per service between two samples."""
    out = {}
    for name, now in after.items():
        then = before.get(name)
        start = then.cpu_s if then is not None and then.pid == now.pid else 0.0
        out[name] = round(max(0.0, now.cpu_s - start), 3)
    return out
