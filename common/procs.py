"""Child processes for tests, benchmarks and tools that start real services.

Every process is started in its own session (process group) and killed with
its children on :meth:`Proc.stop`, so nothing that started it leaks a process
or a port.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
"""The repository root: child processes run there so ``python -m services.x`` resolves."""
PYTHON = sys.executable

__all__ = ["ROOT", "Proc", "free_port", "port_is_listening", "private_router", "wait_for"]


def free_port() -> int:
    """A TCP port nobody listens on right now (the kernel's choice)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def port_is_listening(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def wait_for(predicate: Callable[[], object], timeout: float = 30.0, period: float = 0.05) -> object:
    """Poll ``predicate`` until it returns something truthy; fail the test on timeout. The timeout is a
    budget for a loaded machine, never a figure a test asserts: it costs nothing when things work."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout} s waiting for {predicate}")
        time.sleep(period)


class Proc:
    """A child process with its output in a log file, stopped on :meth:`stop`."""

    def __init__(self, args: Sequence[str], log: Path, env: dict[str, str] | None = None) -> None:
        self.args = list(args)
        self.log = log
        self._out = open(log, "wb")  # noqa: SIM115 - closed in stop()
        self.popen = subprocess.Popen(
            self.args,
            cwd=ROOT,
            stdout=self._out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            env={**os.environ, **(env or {})},
        )

    @classmethod
    def module(cls, module: str, *args: str, log: Path, env: dict[str, str] | None = None) -> Proc:
        return cls([PYTHON, "-m", module, *args], log, env)

    def output(self) -> str:
        """Everything the process wrote so far, also after :meth:`stop`."""
        if not self._out.closed:
            self._out.flush()
        return self.log.read_text(errors="replace")

    def alive(self) -> bool:
        return self.popen.poll() is None

    def signal(self, sig: int) -> None:
        if self.alive():
            os.killpg(self.popen.pid, sig)

    def stop(self, timeout: float = 5.0) -> int:
        """SIGTERM, then SIGKILL after ``timeout``; returns the exit status."""
        self.signal(signal.SIGTERM)
        try:
            code = self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            self.signal(signal.SIGKILL)
            code = self.popen.wait()
        self._out.close()
        return code

    def exit_code(self, timeout: float = 15.0) -> int:
        """Wait for the process to end by itself (a refusal to start, say); stop it if it does not."""
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.popen.wait(timeout)
        return self.stop()

    def __enter__(self) -> Proc:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


@contextlib.contextmanager
def private_router(
    log_dir: Path, timeout: float = 15.0, access: Path | None = None, settings: Sequence[str] = ()
) -> Iterator[str]:
    """A zenoh router process of its own on a free local port; yields its endpoint.

    Tests and benchmarks each get one, so they never meet another run's traffic. With ``access`` (a
    router's access file, :mod:`cli.access`) it admits only the credentials named there; ``settings``
    are its ``--set`` overrides.
    """
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    args = [PYTHON, "-m", "services.router", "--router", endpoint]
    args += [arg for setting in settings for arg in ("--set", setting)]
    env = {"RTAMP_ACCESS": str(access)} if access else None
    with Proc(args, log_dir / "router.log", env) as proc:
        wait_for(lambda: port_is_listening(port) or not proc.alive(), timeout=timeout)
        if not proc.alive():
            raise RuntimeError(f"the router on {endpoint} exited at start:\n{proc.output()}")
        yield endpoint
