"""``rtamp bench reactivity`` runs end to end, each figure beside its baseline (no timing asserted)."""

from __future__ import annotations

import math

from benchmarks.reactivity import run


def test_the_benchmark_runs_and_reports_figures_beside_baselines():
    figures = run(samples_per_size=40, sizes=(10, 100), e2e_samples=25)
    for n in (10, 100):
        group = figures[f"per_sample_{n}"]
        assert group["monitors"] == n
        assert math.isfinite(group["p50_speedup"]) and group["p50_speedup"] > 0
    e2e = figures["end_to_end"]
    assert e2e["deviations"] == 5 and e2e["requests"] == 5
    assert math.isfinite(e2e["p99_ms"]) and math.isfinite(e2e["p50_baseline_ms"])
