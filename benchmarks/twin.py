"""Twin benchmarks: real-time factor per scene against the bare ``mj_step`` loop, and publish jitter.

The real-time factor is measured on one core (the process pins itself to one
CPU), first for the bare ``mj_step`` loop of the scene's model (the baseline:
what MuJoCo alone costs), then for the twin's own loop on the same scene (the
interpolated commands, the observation with its facts and noise, each control
period), in the same run. Jitter is the lateness of observed states published
by a free-running twin process at 100 Hz, beside the lateness of a bare
``Event.wait`` timer loop in this process (what the OS gives any Python loop).
"""

from __future__ import annotations

import itertools
import os
import statistics
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import mujoco

from benchmarks.bus import _percentile
from common.bus import Bus, BusConfig
from common.messages import Header
from common.procs import PYTHON, Proc, private_router, wait_for
from common.topics import OBSERVED
from services.twin.scenes import SCENES
from services.twin.sim import Sim

__all__ = ["run"]

PERIOD_NS = 10_000_000


def _pin_to_one_core() -> int:
    cpu = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpu})
    return cpu


def _bare_rtf(sim: Sim, sim_s: float) -> float:
    model, data = sim.model, mujoco.MjData(sim.model)
    mujoco.mj_copyData(data, model, sim.data)
    steps = round(sim_s / model.opt.timestep)
    start = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(model, data)
    return sim_s / (time.perf_counter() - start)


def _twin_rtf(sim: Sim, sim_s: float) -> float:
    steps_per_period = PERIOD_NS // sim.dt_ns
    periods = round(sim_s * 1e9 / PERIOD_NS)
    start = time.perf_counter()
    for seq in range(periods):
        sim.observe(Header(robot="sim", seq=seq, stamp_ns=sim.time_ns))
        sim.step(steps_per_period)
    return sim_s / (time.perf_counter() - start)


def _scene_rtf(scene: str, sim_s: float) -> dict[str, float]:
    bare = _bare_rtf(Sim(scene, 0), sim_s)
    twin = _twin_rtf(Sim(scene, 0), sim_s)
    return {"rtf": twin, "rtf_baseline": bare, "rtf_ratio": round(twin / bare, 3)}


def _timer_lateness_ms(samples: int) -> list[float]:
    stop = threading.Event()
    start = time.monotonic()
    late = []
    for i in range(1, samples + 1):
        due = start + i * PERIOD_NS / 1e9
        stop.wait(max(0.0, due - time.monotonic()))
        late.append((time.monotonic() - due) * 1e3)
    return late


def _publish_jitter_ms(samples: int, scene: str) -> list[float]:
    """Inter-arrival deviation from the 10 ms period of a twin process's observed states."""
    arrivals: list[float] = []
    with tempfile.TemporaryDirectory(prefix="rtamp-bench-twin-") as tmp, private_router(Path(tmp)) as router:
        twin_args = [PYTHON, "-m", "services.twin", "--router", router, "--set", f"scene={scene}"]
        with Proc(twin_args, Path(tmp) / "twin.log"), Bus(BusConfig(router=router), "sim", "bench") as bus:
            bus.subscribe(OBSERVED, lambda _m: arrivals.append(time.perf_counter()))
            wait_for(lambda: len(arrivals) > samples + 50, timeout=120)
    gaps = [(b - a) * 1e3 for a, b in itertools.pairwise(arrivals)]
    return [abs(g - PERIOD_NS / 1e6) for g in gaps[:samples]]


def run(sim_s: float = 2.0, jitter_samples: int = 1000, jitter_scene: str = "coaster") -> dict[str, Any]:
    """Every twin benchmark once: an ``rtf`` figure per scene beside the bare loop, and jitter."""
    cpu = _pin_to_one_core()
    scenes = {name: _scene_rtf(name, sim_s) for name in SCENES}
    jitter = _publish_jitter_ms(jitter_samples, jitter_scene)
    timer = _timer_lateness_ms(jitter_samples)
    return {
        "machine": {"cpu": cpu, "cpus": os.cpu_count()},
        "scenes": scenes,
        "targets": {"pour_rtf": 2.0, "other_rtf": 20.0, "jitter_p99_ms": 2.0},
        "jitter": {
            "scene": jitter_scene,
            "p50_ms": statistics.median(jitter),
            "p99_ms": _percentile(jitter, 0.99),
            "p99_baseline_ms": _percentile(timer, 0.99),
            "baseline": "lateness of a bare Event.wait loop at 100 Hz in the benchmark process",
        },
    }
