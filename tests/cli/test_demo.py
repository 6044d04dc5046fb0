"""``rtamp demo`` (what ``make demo`` runs) brings a stack up, records, and leaves nothing behind."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from common.recording import Recording

RTAMP = str(Path(sys.executable).parent / "rtamp")


def test_demo_records_every_service_and_shuts_the_stack_down(tmp_path):
    env = {**os.environ, "COLUMNS": "400"}
    run = [RTAMP, "demo", "--seconds", "1.5", "--run-dir", str(tmp_path)]
    done = subprocess.run(run, capture_output=True, text=True, timeout=90, env=env, check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "is down" in done.stdout
    (mcap,) = (tmp_path / "recordings").glob("*.mcap")
    assert f"MCAP: {mcap.resolve()}" in done.stdout
    services = {msg.key.split("/")[2] for msg in Recording(mcap).messages()}
    assert services == {"router", "recorder", "twin", "planner", "executor", "reactivity", "detector"}
    leftover = subprocess.run(["pgrep", "-f", str(tmp_path)], capture_output=True, text=True, check=False)
    assert leftover.stdout == ""
