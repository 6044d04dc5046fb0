"""``rtamp bench executor`` runs end to end, each figure beside its baseline (no timing asserted)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

RTAMP = str(Path(sys.executable).parent / "rtamp")


def _finite_positive(value: object) -> bool:
    return isinstance(value, float) and math.isfinite(value) and value > 0


def test_bench_executor_json_has_rate_jitter_and_update_latency_beside_baselines_at_both_rates():
    args = [RTAMP, "bench", "executor", "--json", "--samples", "60", "--updates", "5"]
    done = subprocess.run(args, capture_output=True, text=True, timeout=180, check=False)
    assert done.returncode == 0, done.stderr
    figures = json.loads(done.stdout)
    for hz in ("100hz", "500hz"):
        rate = figures[f"expected_{hz}"]
        # a loaded machine may make the executor skip to the newest observed state: those ticks are missing
        assert rate["expected_states"] + rate["missing"] == 61 and rate["expected_states"] > 0, rate
        for name in ("rate", "jitter", "gap_p99"):
            assert _finite_positive(rate[f"{name}_ratio"]), (name, rate)
        assert _finite_positive(rate["lag_p99_ms"]), rate
        update = figures[f"update_{hz}"]
        assert update["updates"] == 5, update
        for name in ("p50", "p99"):
            assert _finite_positive(update[f"{name}_ms"]), update
            assert _finite_positive(update[f"{name}_ratio"]), update
