"""``rtamp run``: a real stack brought up through the supervisor runs a scenario end to end.

The end-to-end test runs the shipped plug scenario in reactive mode (lockstep twin, seed 0), with
one more perturbation first that turns the twin's sensor noise off, so the episode is the same
every run (with noise the disconnect RT at times ends the pull at its start, before the plug
moves): the plug physically comes out, the disconnect RT ends the pull at the release
(step.complete), and the JSON result, the MCAP log and the plot say so; nothing is left running.
A second test runs two episodes on one stack through :func:`cli.run.run_episode`, as a campaign
will. The other tests need no stack.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import msgspec
import pytest

from cli.access import OPERATOR
from cli.options import join
from cli.run import own_stack, run_episode, stack_settings
from cli.scenario import find, load
from common.recording import Recording
from services.reactivity.library import BUILTIN_DIR

RTAMP = str(Path(sys.executable).parent / "rtamp")
ENV = {**os.environ, "COLUMNS": "200"}


def _rtamp(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [RTAMP, *args], capture_output=True, text=True, timeout=timeout, env=ENV, check=False
    )


def _quiet_plug(tmp_path: Path) -> Path:
    """The shipped plug scenario with the twin's sensor noise off first: the same episode every run."""
    quiet = tmp_path / "plug_quiet.yaml"
    noise_off = "  - name: no sensor noise\n    what: {type: SetNoise}\n    when: {before_plan: true}\n"
    quiet.write_text(find("plug").read_text().replace("perturbations:\n", "perturbations:\n" + noise_off, 1))
    return quiet


def test_the_plug_scenario_runs_end_to_end_in_reactive_mode_and_succeeds_physically(tmp_path):
    scenario = str(_quiet_plug(tmp_path))
    done = _rtamp("run", scenario, "--mode", "reactive", "--seed", "0", "--json", "--run-dir", str(tmp_path))
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    result = json.loads(done.stdout)
    assert (result["scenario"], result["mode"], result["seed"], result["success"]) == (
        "plug",
        "reactive",
        0,
        True,
    )
    assert result["outcome"]["plug_disconnected"] == 1.0
    assert result["plan"]["end"] == "finished"
    assert [p["status"] for p in result["perturbations"]] == ["applied", "applied"]
    assert result["reactions"]["triggered"] == {"disconnect": 1}
    assert result["reactions"]["policies"] == {"step.complete": 1}
    noise, latency = result["latency"]
    assert noise == {**noise, "perturbation": "no sensor noise", "rt": ""}, "nothing triggers on it"
    assert (latency["perturbation"], latency["rt"]) == ("release force", "disconnect")
    assert latency["reacted_by"] == "step a1.pull finished", "the pull ended at the release"
    assert 0 < latency["detection_sim_s"] < 0.3 and 0 < latency["reaction_sim_s"] < 0.1
    assert result["outcome"]["plug_travel_m"] < 0.05, "the pull stopped short of its 10 cm"
    assert result["errors"] == [] and result["expected"] == {"missing_rts": [], "missing_policies": []}

    log = Path(result["log"])
    assert log.parent == (tmp_path / "recordings").resolve()
    keys = {rec.key for rec in Recording(log).messages()}
    assert {"rt/sim/executor/plan_event", "rt/sim/reactivity/reaction", "rt/sim/operator/injection"} <= keys
    (plot,) = result["plots"]
    assert plot.endswith("-dx.png") and Path(plot).read_bytes().startswith(b"\x89PNG")
    leftover = subprocess.run(["pgrep", "-f", str(tmp_path)], capture_output=True, text=True, check=False)
    assert leftover.stdout == "", "the stack went down"


@pytest.mark.parametrize(
    ("shipped", "old", "new", "refusal"),
    [
        ("plug", "scene: plug", "scene: kitchen", "scene: unknown scene 'kitchen'; scenes: pour, coaster"),
        (
            "coaster",
            "object: coaster, delta",
            "object: mug, delta",
            "perturbations[1].what.object: 'mug' is not a movable object of scene coaster",
        ),
        ("plug", "plug: plug", "plug: socket", "perturbations[0].what.plug: 'socket' is not a plug of"),
        ("plug", "rts: [disconnect]", "rts: [unplug]", "expect.rts[0]: unknown RT 'unplug'; the library"),
        (
            "plug",
            "type: SetReleaseForce",
            "type: SetGravity",
            "perturbations[0].what.type: 'SetGravity' is not a kind; expected one of: ObjectInHandOffset",
        ),
    ],
    ids=["scene", "object", "plug", "rt", "perturbation"],
)
def test_a_refused_scenario_file_exits_2_with_file_line_and_field_and_starts_nothing(
    tmp_path, shipped, old, new, refusal
):
    bad = tmp_path / "bad.yaml"
    text = find(shipped).read_text()
    assert old in text
    bad.write_text(text.replace(old, new, 1))
    line = text[: text.index(old)].count("\n") + 1
    done = _rtamp("run", str(bad), "--run-dir", str(tmp_path / "run"), timeout=60)
    assert done.returncode == 2, done.stdout + done.stderr
    assert f"{bad}:{line}: {refusal}" in done.stderr
    assert not (tmp_path / "run").exists(), "no run directory, so no stack and no recording"


def test_the_stack_gets_the_scenarios_scene_seed_mode_rts_and_recording():
    settings = stack_settings(load(find("coaster")), mode="open_loop", seed=7, recording="r.mcap")
    clocked = 'clocked=["executor", "reactivity", "planner", "detector"]'
    assert settings["twin"] == ["clock=lockstep", clocked, "scene=coaster", "seed=7"]
    assert settings["executor"] == ["mode=open_loop"]
    assert settings["planner"] == ["clocked=true"]
    assert settings["reactivity"] == ["builtin_library=false", f'library=["{BUILTIN_DIR}"]']
    assert settings["recorder"] == ["file=r.mcap", "rotate_mb=0", "rotate_s=0", "keep_mb=0", "keep_days=0"]


def test_scenario_check_accepts_the_shipped_files_and_refuses_a_bad_one(tmp_path):
    assert _rtamp("scenario", "check", "pour", "coaster", timeout=60).returncode == 0
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nscene: kitchen\n")
    done = _rtamp("scenario", "check", str(bad), timeout=60)
    assert done.returncode == 2 and f"{bad}:2: scene: unknown scene 'kitchen'" in done.stderr


def test_run_episode_runs_episode_after_episode_on_one_stack_each_with_its_own_result(tmp_path):
    plug = load(_quiet_plug(tmp_path))
    settings = stack_settings(plug, mode="reactive", seed=0, recording="shared.mcap")
    with (
        own_stack(tmp_path, "sim", settings, quiet=True) as router,
        join(router, "sim", OPERATOR, run_dir=tmp_path) as bus,
    ):
        first = run_episode(bus, plug, wall_timeout_s=120)
        second = run_episode(bus, plug, seed=0, wall_timeout_s=120)
    for result in (first, second):
        assert result.success and result.outcome["plug_disconnected"] == 1.0, msgspec.json.encode(
            result
        ).decode()[:1500]
        assert result.reactions.policies == {"step.complete": 1}, (
            "each result has its own episode's reactions"
        )
    assert first.plan.plan_id != second.plan.plan_id
    assert first.reactions.requests[0].request_id != second.reactions.requests[0].request_id
