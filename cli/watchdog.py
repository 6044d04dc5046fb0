"""The watchdog of a stack a command owns: it takes the stack down when its owner dies without doing so.

A command that brings a stack up for itself (``rtamp run``, ``rtamp lfd run``, a campaign worker, all
through :func:`cli.run.own_stack`, and ``rtamp demo``) takes it down in a ``finally``; a SIGKILL (a test's
timeout, ``kill -9``, a terminal that crashes) skips that, and supervisord, a daemon, would keep the whole
stack running for ever. So each starts this small process once the stack is up: in a session of its own (a
kill of the owner's process group leaves it be), it looks every :data:`POLL_S` whether the owner and the
stack's supervisord still run. The stack gone (the owner took it down): it exits at once. The owner gone and
the stack still up: it stops the stack as ``rtamp down`` does, and exits. It writes what it did and why to
``<run dir>/stack/watchdog.log``. A stack brought up with ``rtamp up`` has none: it runs
until ``rtamp down``.

Run as ``python -m cli.watchdog --owner PID --run-dir DIR``; it imports no more than the supervisor's
control, so it starts in a fraction of a second.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import subprocess
import sys
import time
import traceback
from collections.abc import Callable, Iterator
from pathlib import Path

from cli.supervise import StackDir, StackDown, daemon_pid, pid_alive, stop, wait_gone

__all__ = ["LOG_NAME", "POLL_S", "log_path", "reap", "spawn", "watch", "watched"]

POLL_S = 0.5
"""Seconds between two looks: a killed owner's stack starts going down within this."""
LOG_NAME = "watchdog.log"
_TERM_WAIT_S = 20.0
"""Seconds a supervisord that no longer answers gets to stop its programs on SIGTERM before SIGKILL."""


def log_path(run_dir: str | Path) -> Path:
    """Where the watchdog of the stack in ``run_dir`` says what it did."""
    return StackDir(run_dir).root / LOG_NAME


def spawn(run_dir: str | Path, *, owner: int) -> subprocess.Popen[bytes]:
    """Start the watchdog of the stack up in ``run_dir`` for the process ``owner``, its output appended
    to :func:`log_path` (so an import error is in the log too, and no pipe of the owner's is held)."""
    log = log_path(run_dir)
    log.parent.mkdir(parents=True, exist_ok=True)
    argv = [sys.executable, "-m", "cli.watchdog", "--owner", str(owner), "--run-dir", str(run_dir)]
    with log.open("ab") as out:
        return subprocess.Popen(
            argv, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
        )


def reap(watchdog: subprocess.Popen[bytes], timeout: float = 6 * POLL_S) -> None:
    """Wait for a watchdog whose stack the owner took down (it sees so within :data:`POLL_S`); kill it
    if it does not exit, so the owner never leaves it behind."""
    try:
        watchdog.wait(timeout)
    except subprocess.TimeoutExpired:
        watchdog.kill()
        watchdog.wait()


@contextlib.contextmanager
def watched(run_dir: str | Path, down: Callable[[], None]) -> Iterator[None]:
    """Run the block with the stack up in ``run_dir`` watched for this process; after it, ``down``
    takes the stack down (even if the watchdog did not start) and the watchdog is reaped."""
    guard: subprocess.Popen[bytes] | None = None
    try:
        guard = spawn(run_dir, owner=os.getpid())
        yield
    finally:
        down()
        if guard is not None:
            reap(guard)


def _say(message: str) -> None:
    stamp = time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime())
    print(f"{stamp} watchdog[{os.getpid()}] {message}", flush=True)


def _terminate(daemon: int) -> None:
    """Stop a supervisord that does not answer its socket: on SIGTERM it stops its programs and exits."""
    with contextlib.suppress(ProcessLookupError):
        os.kill(daemon, signal.SIGTERM)
    if not wait_gone([daemon], _TERM_WAIT_S):
        _say(f"supervisord {daemon} exited on SIGTERM")
        return
    with contextlib.suppress(ProcessLookupError):
        os.kill(daemon, signal.SIGKILL)
    _say(f"supervisord {daemon} did not exit on SIGTERM within {_TERM_WAIT_S:g} s: SIGKILLed it")


def _take_down(stack: StackDir, daemon: int) -> None:
    try:
        killed = stop(stack)
    except StackDown as error:
        _say(f"{error}; sending supervisord {daemon} SIGTERM")
        _terminate(daemon)
        return
    _say(f"the stack in {stack.run_dir} is down" + (f" (had to SIGKILL pids {killed})" if killed else ""))


def watch(run_dir: str | Path, owner: int, poll_s: float = POLL_S) -> None:
    """Watch until the stack in ``run_dir`` is down, taking it down first if ``owner`` dies."""
    stack = StackDir(run_dir)
    daemon = daemon_pid(stack)
    if not pid_alive(daemon):
        _say(f"no stack is up in {stack.run_dir} (no supervisord runs by {stack.pidfile}): nothing to watch")
        return
    _say(f"watching the stack in {stack.run_dir} (supervisord {daemon}) for its owner, pid {owner}")
    while True:
        if not pid_alive(daemon):
            _say(f"supervisord {daemon} is gone (the owner took the stack down): exiting")
            return
        if not pid_alive(owner):
            _say(f"the owner, pid {owner}, is gone and the stack is still up: taking it down")
            _take_down(stack, daemon)
            return
        time.sleep(poll_s)


def _owner(text: str) -> int:
    if not text.isdigit() or int(text) <= 0:
        raise argparse.ArgumentTypeError(f"the owner must be a process id (a positive integer), not {text!r}")
    return int(text)


def main(argv: list[str] | None = None) -> int:
    """``python -m cli.watchdog``: 0 once the stack is down (or was never up), 1 when watching failed."""
    parser = argparse.ArgumentParser(prog="python -m cli.watchdog", description=__doc__.splitlines()[0])
    parser.add_argument("--owner", type=_owner, required=True, help="pid of the process the stack is for")
    parser.add_argument("--run-dir", type=Path, required=True, help="run directory of the stack (stack/)")
    args = parser.parse_args(argv)
    try:
        watch(args.run_dir, args.owner)
    except Exception:  # whatever went wrong: say so and exit, never linger
        _say(f"failed, exiting; the stack in {args.run_dir} may still be up:\n{traceback.format_exc()}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
