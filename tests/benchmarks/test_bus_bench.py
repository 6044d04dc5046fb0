"""The bus benchmark runs end to end and reports each figure beside its baseline (no timing asserted)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

RTAMP = str(Path(sys.executable).parent / "rtamp")


def test_bench_bus_json_puts_every_figure_beside_a_baseline_and_loses_nothing():
    args = [RTAMP, "bench", "bus", "--json", "--rounds", "50", "--flood", "2000", "--recorded", "2000"]
    done = subprocess.run(args, capture_output=True, text=True, timeout=180, check=False)
    assert done.returncode == 0, done.stderr
    figures = json.loads(done.stdout)
    for group, names in {
        "latency": ("p50", "p99"),
        "throughput": ("rate",),
        "recorder": ("rate",),
        "access": ("p50", "p99", "rate"),
        "codec": ("encode", "decode"),
    }.items():
        for name in names:
            ratio = figures[group][f"{name}_ratio"]
            assert math.isfinite(ratio) and ratio > 0, (group, name, figures[group])
    assert figures["throughput"]["lost"] == 0
    assert figures["access"]["lost"] == 0 and figures["access"]["baseline_lost"] == 0
    assert figures["recorder"]["lost"] == 0 and figures["recorder"]["recorded"] == 2000
