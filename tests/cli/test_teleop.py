"""``rtamp teleop`` when there is nothing to answer; answering a real pause is in
tests/services/executor/test_service.py (it needs a whole stack)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from common.procs import Proc, wait_for

RTAMP = str(Path(sys.executable).parent / "rtamp")


def rtamp(*args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "COLUMNS": "200"}
    return subprocess.run([RTAMP, *args], capture_output=True, text=True, timeout=60, check=False, env=env)


def test_without_an_executor_it_says_none_is_alive_and_exits_3(router):
    out = rtamp("teleop", "resume", "--router", router, "--timeout", "1")
    assert out.returncode == 3
    assert f"no executor answers for robot 'sim' on {router} (none is alive)" in out.stderr


def test_with_nothing_pending_it_says_so_and_sends_no_answer(router, bus, tmp_path):
    with Proc.module("services.executor", "--router", router, log=tmp_path / "executor.log") as executor:
        wait_for(lambda: ("sim", "executor") in bus.alive() or not executor.alive(), timeout=30)
        assert executor.alive(), executor.output()
        out = rtamp("teleop", "abort", "--router", router)
    assert out.returncode == 1
    assert "nothing is pending: the executor asks no operator (no plan)" in out.stderr
    assert "answered" not in out.stdout


def test_an_unknown_decision_is_a_usage_error():
    out = rtamp("teleop", "retry", "--router", "tcp/127.0.0.1:1")
    assert out.returncode == 2 and "No such command 'retry'" in out.stderr
