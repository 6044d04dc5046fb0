"""``rtamp bench up`` brings the real stack up and down, and puts each figure beside its target and the
do-nothing baseline of the same run (no timing asserted)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from common.topics import SERVICES

RTAMP = str(Path(sys.executable).parent / "rtamp")


@pytest.mark.timeout(600)
def test_bench_up_json_gives_warm_cold_and_modelled_starts_per_service_beside_the_idle_baseline():
    args = [RTAMP, "bench", "up", "--json", "--starts", "1", "--cold-starts", "1"]
    done = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    figures = json.loads(done.stdout)
    for group in ("warm", "cold", "baseline_idle_services", "with_model"):
        median = figures[group]["median_s"]
        assert figures[group]["n"] == 1 and math.isfinite(median) and median > 0, figures[group]
    assert figures["warm"]["result"] in ("PASS", "FAIL") and figures["warm"]["ratio_to_baseline"] > 0
    services = figures["per_service_ready_s"]
    assert all(services[f"{when}_{name}"] > 0 for when in ("warm", "cold") for name in SERVICES), services
    times = {name: s for name, s in services.items() if name.startswith(("warm_", "cold_"))}
    assert services[services["slowest"]] == max(times.values()), services
    with_model = figures["with_model"]
    assert 0 < with_model["detector_s"] <= with_model["median_s"], with_model
    assert with_model["detector_result"] in ("PASS", "FAIL"), with_model
    # one start each: the median is it
    starts = (figures["warm"]["median_s"], figures["cold"]["median_s"], with_model["median_s"])
    budget = figures["budget"]
    assert budget["slowest_start_s"] == max(starts) and budget["result"] in ("PASS", "FAIL"), budget
