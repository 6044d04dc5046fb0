"""A stack brought up and down many times (``rtamp bench cycles``): shutdown must never hang.

Each cycle is :func:`cli.stack.bring_up` of the shipped graph on a private port and run directory, then
:func:`cli.supervise.stop`, which SIGTERMs the processes in reverse priority and SIGKILLs any still
running 5 s after (supervisord's ``stopwaitsecs``); a SIGKILL means a service ignored SIGTERM or hung
in its shutdown (that cycle's logs are kept in :data:`KEPT`). ``busy`` runs that many busy CPU loops
throughout (load). Figures: the processes SIGKILLed over all cycles, and each ``down``'s time (median,
p99, slowest) beside each ``up``'s.

Targets: no process ever SIGKILLed; every ``down`` within 3 s.
"""

from __future__ import annotations

import shutil
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from rich.console import Console

from benchmarks.bus import _percentile
from benchmarks.up import _busy_loops
from cli.stack import DEFAULT_BUDGET_S, bring_up
from cli.supervise import StackDir, stop
from common.procs import free_port

__all__ = ["TARGET_DOWN_S", "run"]

TARGET_DOWN_S = 3.0
KEPT = Path("runs/bench/cycles")
"""Where the logs of a cycle that had to SIGKILL are kept (each service's, its stop report included)."""
_QUIET = Console(quiet=True)


def _cycle(work: Path) -> tuple[float, float, list[str]]:
    """One up and down: their times, and what was SIGKILLed (by supervisord after its wait, or by
    :func:`stop` after its own)."""
    run_dir = Path(tempfile.mkdtemp(prefix="cycle-", dir=work))
    began = time.monotonic()
    bring_up(run_dir, router=f"tcp/127.0.0.1:{free_port()}", timeout=DEFAULT_BUDGET_S, console=_QUIET)
    up_s = time.monotonic() - began
    stack = StackDir(run_dir)
    began = time.monotonic()
    left = stop(stack)
    down_s = time.monotonic() - began
    by_supervisor = [line for line in stack.daemon_log.read_text().splitlines() if "SIGKILL" in line]
    killed = by_supervisor + [f"pid {pid} (by rtamp down)" for pid in left]
    if killed:  # keep the evidence: a service still alive 3 s after SIGTERM wrote its threads' stacks
        shutil.copytree(stack.logs, KEPT / run_dir.name, dirs_exist_ok=True)
    return up_s, down_s, killed


def run(*, cycles: int = 100, busy: int = 0) -> dict[str, Any]:
    ups, downs, killed = [], [], []
    with tempfile.TemporaryDirectory(prefix="rtamp-cycles-") as tmp, _busy_loops(busy):
        for _ in range(cycles):
            up_s, down_s, pids = _cycle(Path(tmp))
            ups.append(up_s)
            downs.append(down_s)
            killed += pids
    return {
        "cycles": {
            "cycles": cycles,
            "busy_loops": busy,
            "sigkilled": len(killed),
            "killed": "; ".join(killed[:3]) or "-",
            "logs_kept_in": str(KEPT.resolve()) if killed else "-",
            "down_median_s": statistics.median(downs),
            "down_p99_s": _percentile(downs, 0.99),
            "down_max_s": max(downs),
            "up_median_s": statistics.median(ups),
            "target_down_s": TARGET_DOWN_S,
            "verdict": "PASS" if not killed and max(downs) <= TARGET_DOWN_S else "FAIL",
        }
    }
