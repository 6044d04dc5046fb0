"""Start-up benchmark: how long ``rtamp up`` takes until every process is ready, warm and cold.

Every start is :func:`cli.stack.bring_up` of the shipped graph on a private port and run directory (the
real stack: supervisord, the router, every service), then the stack is stopped. Figures:

- ``warm``: starts after another one (the OS holds the libraries in its page cache), median and p99;
- ``cold``: starts right after asking the kernel to drop its cached pages of every file of the
  interpreter, its packages and the repository (``posix_fadvise(DONTNEED)``, which needs no root; pages
  a running process has mapped, this benchmark's own libraries among them, stay; so does the byte code
  pip and earlier starts compiled, as it does on disk). On a virtual machine whose host caches the disk,
  cold costs little more than warm;
- each service's own time from its process's start to ready (its health's ``ready_s``), median;
- the baseline, measured in the same run: the same stack with every service swapped for one that does
  nothing (:mod:`benchmarks.idle`), the floor of this many Python processes on this bus; the ratio of
  the warm start to it;
- ``with_model``: warm starts whose detector loads a Detect Model (an untrained one of the served
  architecture, written by this benchmark), so it imports torch; the other figures are of the stack as
  ``make demo`` runs it, whose detector has no model and never imports torch (each start is told
  which model directory to read, so a model a user trained does not change them).

Targets (on an idle 2-core machine): the whole stack ready in at most 3 s warm and 5 s cold, each
service in at most 3 s; and every start within ``rtamp up``'s default budget. ``busy`` runs that many
busy CPU loops throughout, to show that budget holding on a loaded machine.
"""

from __future__ import annotations

import contextlib
import os
import statistics
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from rich.console import Console

from benchmarks.bus import _percentile
from cli import graph as graph_mod
from cli.stack import DEFAULT_BUDGET_S, bring_up
from cli.supervise import StackDir, stop
from common.procs import ROOT, free_port
from services.detector.paths import PRETRAINED_FILE

__all__ = ["TARGETS_S", "run"]

TARGETS_S = {"warm": 3.0, "cold": 5.0, "service": 3.0}
_QUIET = Console(quiet=True)


def _start(work: Path, swaps: dict[str, str] | None = None) -> dict[str, Any]:
    """One start to ready and its stop: the whole stack's time and each process's own."""
    run_dir = Path(tempfile.mkdtemp(prefix="up-", dir=work))
    state, startup = bring_up(
        run_dir, router=f"tcp/127.0.0.1:{free_port()}", swaps=swaps, timeout=DEFAULT_BUDGET_S, console=_QUIET
    )
    stop(StackDir(run_dir))
    own = {name: startup.ready_s(name) or 0.0 for name in state.processes}
    return {"stack_s": max(startup.up_at.values()), "services": own}


def _detector_reading(model_dir: Path) -> dict[str, str]:
    """The swap that points the stack's detector at ``model_dir``."""
    return {"detector": f"$python -m services.detector --set model_dir={model_dir}"}


def write_untrained_model(model_dir: Path) -> Path:
    """A model directory holding an untrained Detect Model of the served architecture and features: its
    start costs what a trained one's does (torch, the checkpoint), its verdicts mean nothing."""
    from services.detector.checkpoint import Checkpoint, save_checkpoint
    from services.detector.config import DETECT_LABELS, DetectModelConfig
    from services.detector.features import features_for
    from services.detector.inputs import detect_names
    from services.detector.models import build_model

    features = detect_names(tuple(features_for("openarm").names))
    model = build_model(DetectModelConfig(n_features=len(features)))
    checkpoint = Checkpoint(model.config, features, DETECT_LABELS, model.state_dict(), step=0)
    save_checkpoint(model_dir / PRETRAINED_FILE, checkpoint)
    return model_dir


def _idle_swaps() -> dict[str, str]:
    graph = graph_mod.load(graph_mod.DEFAULT_GRAPH)
    return {name: f"$python -m benchmarks.idle {name}" for name in graph.processes if name != "router"}


def evict_page_cache(roots: list[Path]) -> int:
    """Ask the kernel to drop its cached pages of every file under ``roots``; how many files."""
    count = 0
    for root in roots:
        for folder, _, files in os.walk(root):
            for name in files:
                with contextlib.suppress(OSError):
                    fd = os.open(os.path.join(folder, name), os.O_RDONLY)
                    try:
                        os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
                        count += 1
                    finally:
                        os.close(fd)
    return count


@contextlib.contextmanager
def _busy_loops(n: int) -> Iterator[None]:
    loops = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        yield
    finally:
        for loop in loops:
            loop.kill()
            loop.wait()


def _summary(starts: list[dict[str, Any]], target: str | None = None) -> dict[str, Any]:
    totals = [s["stack_s"] for s in starts]
    median = statistics.median(totals)
    figures: dict[str, Any] = {"median_s": median, "p99_s": _percentile(totals, 0.99), "n": len(totals)}
    if target is not None:
        figures |= {"target_s": TARGETS_S[target], "result": _verdict(median, TARGETS_S[target])}
    return figures


def _per_service(starts: list[dict[str, Any]]) -> dict[str, float]:
    names = starts[0]["services"]
    return {name: statistics.median(s["services"][name] for s in starts) for name in names}


def _verdict(value: float, target: float) -> str:
    return "PASS" if value <= target else "FAIL"


def run(*, starts: int = 5, cold_starts: int = 2, busy: int = 0) -> dict[str, dict[str, Any]]:
    """The figures (see the module docstring): the cold starts first, then ``starts`` warm ones (after
    one unmeasured start when there is no cold one), then as many of the baseline."""
    roots = sorted({Path(sys.prefix), Path(sys.base_prefix), ROOT})
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="rtamp-bench-up-") as tmp, _busy_loops(busy):
        work = Path(tmp)
        no_model = _detector_reading(work / "no-model")
        with_model = _detector_reading(write_untrained_model(work / "model"))
        cold = []
        for _ in range(cold_starts):
            evict_page_cache(roots)
            cold.append(_start(work, no_model))
        if not cold:
            _start(work, no_model)  # a first start fills the page cache for the warm ones
        warm = [_start(work, no_model) for _ in range(starts)]
        baseline = [_start(work, _idle_swaps()) for _ in range(starts)]
        modelled = [_start(work, with_model) for _ in range(starts)]
    base = _summary(baseline)
    figures: dict[str, dict[str, Any]] = {"warm": _summary(warm, "warm"), "baseline_idle_services": base}
    figures["warm"]["ratio_to_baseline"] = figures["warm"]["median_s"] / base["median_s"]
    detector_s = _per_service(modelled)["detector"]
    figures["with_model"] = _summary(modelled, "warm") | {
        "detector_s": detector_s,
        "detector_target_s": TARGETS_S["service"],
        "detector_result": _verdict(detector_s, TARGETS_S["service"]),
    }
    services = {f"warm_{name}": s for name, s in _per_service(warm).items()}
    if cold:
        figures["cold"] = _summary(cold, "cold")
        services |= {f"cold_{name}": s for name, s in _per_service(cold).items()}
    slowest = max(services, key=services.__getitem__)
    figures["per_service_ready_s"] = {
        **services,
        "slowest": slowest,
        "target_s": TARGETS_S["service"],
        "result": _verdict(services[slowest], TARGETS_S["service"]),
    }
    slowest_start = max(start["stack_s"] for start in warm + cold + modelled)
    figures["budget"] = {
        "default_s": DEFAULT_BUDGET_S,
        "slowest_start_s": slowest_start,
        "result": _verdict(slowest_start, DEFAULT_BUDGET_S),
    }
    figures["conditions"] = {
        "cpus": os.cpu_count() or 0,
        "busy_loops": busy,
        "load_1min_before": load_before,
    }
    return figures
