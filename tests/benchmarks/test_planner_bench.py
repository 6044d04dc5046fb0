"""The planner benchmark runs end to end and reports every figure it promises (no timing asserted)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

RTAMP = str(Path(sys.executable).parent / "rtamp")
SCENES = ("pour", "coaster", "coaster_handover", "plug")


def _positive(value: object) -> bool:
    return isinstance(value, float) and math.isfinite(value) and value > 0


def test_bench_planner_json_has_plan_ik_collision_ompl_and_policy_figures_for_every_scene():
    args = [RTAMP, "bench", "planner", "--json", "--reps", "1", "--ik-samples", "5"]
    args += ["--checks", "20", "--transits", "1"]
    done = subprocess.run(args, capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    figures = json.loads(done.stdout)
    for scene in SCENES:
        plan = figures["plan"][scene]
        for name in ("median_ms", "symbolic_ms", "fast_downward_ms", "geometric_ms"):
            assert math.isfinite(plan[name]), (scene, name, plan)
        assert _positive(plan["median_ms"]) and _positive(plan["symbolic_ms"]), plan
        assert _positive(figures["collision"][scene]["random_ratio"]), figures["collision"][scene]
        ompl = figures["ompl"][scene]
        if ompl["failed"] == 0:  # a search may miss its budget on a loaded machine
            assert _positive(ompl["ompl_ms"]) and math.isfinite(ompl["overhead_ms"]), ompl
    for arm in ("left", "right"):
        ik = figures["ik"][arm]
        assert 0.0 <= ik["success_rate"] <= 1.0 and _positive(ik["median_ms"]), ik
    targets = {"geom.adapt": 10.0, "geom.replan": 300.0, "symb.replan": 2000.0}
    for policy, target in targets.items():
        figures_of = figures["policies"][policy]
        assert figures_of["target_ms"] == target and set(figures_of["scenes"]) == set(SCENES), figures_of
        for scene, answer in figures_of["scenes"].items():
            assert "not_applicable" in answer or _positive(answer["median_ms"]), (policy, scene, answer)
