"""A stack that ``rtamp run`` brings up for itself does not outlive it, even SIGKILLed (:mod:`cli.watchdog`).

The first test starts a real ``rtamp run pour`` on a stack of its own, waits until its stack is up and
watched, SIGKILLs the command (its ``finally`` never runs) and sees supervisord, every program it ran and
the watchdog exit. The others need no stack: a watchdog with nothing to watch exits at once, and a bad
owner is refused.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

from cli import watchdog
from cli.supervise import StackDir, StackDown, daemon_pid, pid_alive, stop

RTAMP = str(Path(sys.executable).parent / "rtamp")
UP_S = 90.0
"""Wall seconds ``rtamp run`` gets to bring its stack up (about 10 s on an idle machine)."""
GONE_S = 30.0


def _wait(condition, timeout: float, what: str, proc: subprocess.Popen | None = None) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert proc is None or proc.poll() is None, f"rtamp run exited ({proc.returncode}) before {what}"
        assert time.monotonic() < deadline, f"not {what} within {timeout:g} s"
        time.sleep(0.1)


def _watched(run_dir: Path) -> int:
    """The pid of the watchdog once it watches the stack in ``run_dir`` (0 before)."""
    log = watchdog.log_path(run_dir)
    found = re.search(r"watchdog\[(\d+)\] watching", log.read_text()) if log.is_file() else None
    return int(found.group(1)) if found else 0


def _programs(stack: StackDir) -> list[int]:
    with contextlib.suppress(StackDown):
        return [info["pid"] for info in stack.processes() if info["statename"] == "RUNNING"]
    return []


def test_a_sigkilled_rtamp_run_leaves_no_stack_behind(tmp_path):
    stack = StackDir(tmp_path)
    argv = [RTAMP, "run", "pour", "--json", "--no-plots", "--run-dir", str(tmp_path)]
    with (tmp_path / "run.out").open("w") as out:
        proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    pids: list[int] = []
    try:
        _wait(lambda: _watched(tmp_path), UP_S, "a watchdog watched its stack", proc)
        watchdog_pid = _watched(tmp_path)
        pids = [daemon_pid(stack), watchdog_pid, *_programs(stack)]
        assert len(pids) >= 8, f"supervisord, the watchdog and the router and six services: {pids}"
        assert all(pid_alive(pid) for pid in pids)

        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        _wait(lambda: not any(pid_alive(pid) for pid in pids), GONE_S, "every process of the stack gone")

        said = watchdog.log_path(tmp_path).read_text()
        assert f"watchdog[{watchdog_pid}] the owner, pid {proc.pid}, is gone" in said
        assert "is down" in said.splitlines()[-1], said
        leftover = subprocess.run(["pgrep", "-f", str(tmp_path)], capture_output=True, text=True, check=False)
        assert leftover.stdout == "", "nothing with the run dir in its command line runs"
    finally:
        proc.kill()
        proc.wait()
        if stack.is_up():
            stop(stack)
        for pid in pids:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


def test_a_watchdog_whose_owner_is_dead_and_with_no_stack_exits_0_at_once(tmp_path):
    dead = subprocess.Popen(["true"])
    dead.wait()
    began = time.monotonic()
    guard = watchdog.spawn(tmp_path, owner=dead.pid)
    try:
        assert guard.wait(10) == 0
    finally:
        guard.kill()
    assert time.monotonic() - began < 5
    assert "no stack is up" in watchdog.log_path(tmp_path).read_text()


def test_a_watchdog_refuses_an_owner_that_is_not_a_pid(tmp_path):
    argv = [sys.executable, "-m", "cli.watchdog", "--owner", "-3", "--run-dir", str(tmp_path)]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=30, check=False)
    assert done.returncode == 2
    assert "--owner: the owner must be a process id (a positive integer), not '-3'" in done.stderr
