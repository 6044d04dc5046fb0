"""``rtamp campaign`` end to end: a small campaign on a stack of its own, then a rerun that runs nothing.

One perturbed plug episode (its release force drawn from the scenario's
range) and one control, in reactive mode, through the command line: the
results are appended, the report and its figures written, the JSON summary
printed; the rerun with the same options finds both episodes done, runs no
stack and writes the same report; no process is left running. The refusals run
in-process: they need no stack.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner, Result

from cli.main import app

RTAMP = str(Path(sys.executable).parent / "rtamp")
ENV = {**os.environ, "COLUMNS": "200"}
KEYS = {
    "campaign",
    "success",
    "latency",
    "policies",
    "completion",
    "controls",
    "cpu",
    "lines",
    "rts_by_scenario",
    "shared_rts",
    "errors",
    "targets",
    "report",
}


def _campaign(*args: str, out: Path, timeout: float = 200) -> subprocess.CompletedProcess:
    """``rtamp campaign ... --out out``; whatever happens, no stack of it is left running."""
    try:
        return subprocess.run(
            [RTAMP, "campaign", *args, "--out", str(out)],
            capture_output=True,
            text=True,
            timeout=timeout,
            env=ENV,
            check=False,
        )
    finally:
        for run_dir in (out / "stacks").glob("w*"):
            subprocess.run([RTAMP, "down", "--run-dir", str(run_dir)], capture_output=True, check=False)


def _invoke(*args: str | Path) -> Result:
    """In-process, for what is refused before any stack starts."""
    return CliRunner().invoke(app, ["campaign", *map(str, args)])


@pytest.mark.timeout(300)
def test_a_small_campaign_runs_reports_and_a_rerun_continues_without_running_anything(tmp_path):
    out = tmp_path / "c"
    args = ("--scenarios", "plug", "--episodes", "1", "--modes", "reactive", "--controls", "1")
    done = _campaign(*args, "--json", out=out)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    summary = json.loads(done.stdout)
    assert set(summary) >= KEYS
    lines = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert sorted((r["key"]["kind"], r["key"]["mode"]) for r in lines) == [
        ("control", "reactive"),
        ("perturbed", "reactive"),
    ]
    perturbed = next(r for r in lines if r["key"]["kind"] == "perturbed")
    (force,) = perturbed["draws"].values()
    assert 20.0 <= force <= 45.0 and perturbed["result"]["perturbations"][0]["status"] == "applied"
    assert set(perturbed["cpu_s"]) >= {"twin", "planner", "executor", "reactivity"}
    assert perturbed["cpu_s"]["twin"] > 0
    (row,) = summary["success"]
    assert (row["scenario"], row["mode"], row["n"]) == ("plug", "reactive", 1)
    assert summary["controls"]["episodes"] == 1 and summary["campaign"]["done"] == 2
    report = (out / "report.md").read_text()
    assert "## Targets" in report and "| plug |" in report
    for figure in summary["report"]["figures"]:
        assert Path(figure).read_bytes().startswith(b"\x89PNG")
    leftover = subprocess.run(["pgrep", "-f", str(tmp_path)], capture_output=True, text=True, check=False)
    assert leftover.stdout == "", "every stack went down"

    began = time.monotonic()
    again = _campaign(*args, "--json", out=out, timeout=60)
    assert again.returncode == 0, again.stderr[-3000:]
    assert time.monotonic() - began < 30, "nothing ran again"
    assert json.loads(again.stdout) == summary and (out / "report.md").read_text() == report
    assert len((out / "results.jsonl").read_text().splitlines()) == 2


def test_other_options_for_the_same_out_dir_are_refused_with_what_differs(tmp_path):
    out = tmp_path / "c"
    out.mkdir()
    settings = {"scenarios": [], "modes": ["reactive"], "episodes": 1, "controls": 0, "seed": 0}
    (out / "campaign.json").write_text(json.dumps(settings))
    done = _invoke(
        "--scenarios", "plug", "--modes", "reactive", "--episodes", "1", "--controls", "0", "--out", out
    )
    assert done.exit_code == 2
    assert "holds another campaign (scenarios [] there, ['plug'] now)" in done.output
    assert "another --out" in done.output


def test_an_unknown_scenario_or_mode_is_refused_before_anything_starts(tmp_path):
    done = _invoke("--scenarios", "plug,kitchen", "--out", tmp_path / "c")
    assert done.exit_code == 2 and "no scenario file 'kitchen'" in done.output
    done = _invoke("--scenarios", "plug", "--modes", "reactive,fast", "--out", tmp_path / "c")
    assert done.exit_code == 2 and "--modes: 'fast' is not a mode; modes: open_loop" in done.output
    assert not (tmp_path / "c").exists()
