"""Supervisord for one stack: its run directory, generated configuration, and control.

A stack lives in ``<run dir>/stack/``: the generated ``supervisord.conf``, the
daemon's pid file and log, one ``logs/<service>.log`` per process, and
``stack.json`` (router, robot, processes) so later commands need no options.
supervisord is driven through its XML-RPC interface on a unix socket.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import xmlrpc.client
from pathlib import Path
from typing import Any

import msgspec
from supervisor.xmlrpc import SupervisorTransport

from cli.graph import Graph, program_argv
from common.errors import ConfigError, RtampError

__all__ = [
    "StackDir",
    "StackDown",
    "StackState",
    "daemon_pid",
    "pid_alive",
    "render_config",
    "start",
    "stop",
    "wait_gone",
]

_SOCKET_MAX = 100
"""Unix socket paths are limited to 108 bytes; longer run dirs get a socket in the temp dir."""

_STOPWAIT_S = 5
_BUSY = {"STARTING", "RUNNING", "BACKOFF", "STOPPING"}
_AUTORESTART = {"always": "true", "on-failure": "unexpected", "never": "false"}


class StackDown(RtampError):
    """No supervisord answers for this run directory."""


class StackState(msgspec.Struct, frozen=True, kw_only=True):
    """What ``rtamp up`` started, remembered so ``status`` and ``down`` need no options."""

    router: str
    robot: str
    graph: str
    processes: list[str]
    started_unix: float
    replay: bool = False
    """Started for replay or swap testing: the ``replay`` identity may publish (:mod:`cli.access`)."""


class StackDir:
    """The paths of one stack under a run directory."""

    def __init__(self, run_dir: str | Path) -> None:
        self.run_dir = Path(run_dir).resolve()
        self.root = self.run_dir / "stack"
        self.conf = self.root / "supervisord.conf"
        self.pidfile = self.root / "supervisord.pid"
        self.daemon_log = self.root / "supervisord.log"
        self.state_file = self.root / "stack.json"
        self.logs = self.root / "logs"
        self.credentials = self.root / "credentials"
        self.access = self.root / "access.json"

    @property
    def socket(self) -> Path:
        own = self.root / "supervisor.sock"
        if len(str(own)) <= _SOCKET_MAX:
            return own
        digest = hashlib.sha1(str(self.root).encode()).hexdigest()[:16]
        return Path(tempfile.gettempdir()) / f"rtamp-{digest}.sock"

    def fresh_logs(self) -> None:
        """Keep the previous stack's logs in ``logs.previous`` so a new stack's logs start empty."""
        previous = self.root / "logs.previous"
        if self.logs.is_dir():
            shutil.rmtree(previous, ignore_errors=True)
            self.logs.rename(previous)
        self.logs.mkdir(parents=True)

    def log(self, service: str) -> Path:
        return self.logs / f"{service}.log"

    def rpc(self) -> Any:
        """A proxy on supervisord's ``supervisor`` namespace (call ``.getState()`` etc.)."""
        transport = SupervisorTransport(None, None, serverurl=f"unix://{self.socket}")
        return xmlrpc.client.ServerProxy("http://127.0.0.1", transport=transport).supervisor

    def processes(self) -> list[dict[str, Any]]:
        """supervisord's info on every program; raises :class:`StackDown` when none answers."""
        try:
            return self.rpc().getAllProcessInfo()
        except (OSError, xmlrpc.client.Fault) as err:
            raise StackDown(f"no stack is up in {self.run_dir} ({err})") from None

    def is_up(self) -> bool:
        try:
            self.processes()
        except StackDown:
            return False
        return True

    def read_state(self) -> StackState:
        try:
            return msgspec.json.decode(self.state_file.read_bytes(), type=StackState)
        except FileNotFoundError:
            raise StackDown(f"no stack was started in {self.run_dir} (no {self.state_file})") from None
        except msgspec.DecodeError as err:
            raise ConfigError(f"{self.state_file}: {err}") from None

    def write_state(self, state: StackState) -> None:
        self.state_file.write_bytes(msgspec.json.encode(state))


def _esc(value: object) -> str:
    """Protect a value from supervisord's ``%(name)s`` expansion; refuse line breaks."""
    text = str(value)
    if "\n" in text or "\r" in text:
        raise ConfigError(f"a supervisord value cannot contain a line break: {text!r}")
    return text.replace("%", "%%")


def _env(values: dict[str, str]) -> str:
    merged = {"PYTHONUNBUFFERED": "1", **values}
    for key, value in merged.items():
        if '"' in value:
            raise ConfigError(f"environment {key}: a value cannot contain a double quote: {value!r}")
    return ",".join(f'{key}="{_esc(value)}"' for key, value in merged.items())


def _header(stack: StackDir, workdir: Path) -> list[str]:
    return [
        "; generated by `rtamp up` from the process graph; edits are overwritten",
        "[unix_http_server]",
        f"file={_esc(stack.socket)}",
        "chmod=0700",
        "",
        "[supervisord]",
        f"logfile={_esc(stack.daemon_log)}",
        f"pidfile={_esc(stack.pidfile)}",
        f"childlogdir={_esc(stack.logs)}",
        f"directory={_esc(workdir)}",
        "identifier=rtamp",
        "nodaemon=false",
        "",
        "[rpcinterface:supervisor]",
        "supervisor.rpcinterface_factory = supervisor.rpcinterface:make_main_rpcinterface",
        "",
        "[supervisorctl]",
        f"serverurl=unix://{_esc(stack.socket)}",
    ]


ROUTER = "router"
"""The graph's process that is the stack's zenoh router: the one given the access file."""


def _bus_env(stack: StackDir, name: str) -> dict[str, str]:
    """Where a process finds its bus credential (its name's: a component swapped in gets the one of
    the process it replaces), and the router its access file (:mod:`cli.access`)."""
    env = {"RTAMP_CREDENTIAL": str(stack.credentials / name)}
    return {**env, "RTAMP_ACCESS": str(stack.access)} if name == ROUTER else env


def render_config(graph: Graph, stack: StackDir, *, router: str, robot: str, workdir: Path) -> str:
    """supervisord.conf for ``graph``: one program per process."""
    lines = _header(stack, workdir)
    for name, node in graph.processes.items():
        argv = program_argv(
            name, node, python=sys.executable, run_dir=stack.run_dir, router=router, robot=robot
        )
        lines += [
            "",
            f"[program:{name}]",
            f"command={_esc(shlex.join(argv))}",
            f"directory={_esc(workdir)}",
            f"priority={node.priority}",
            f"autorestart={_AUTORESTART[node.restart]}",
            f"startsecs={node.startsecs}",
            "startretries=3",
            "stopsignal=TERM",
            f"stopwaitsecs={_STOPWAIT_S}",
            "stopasgroup=true",
            "killasgroup=true",
            "redirect_stderr=true",
            f"stdout_logfile={_esc(stack.log(name))}",
            "stdout_logfile_maxbytes=20MB",
            "stdout_logfile_backups=2",
            f"environment={_env({**node.env, **_bus_env(stack, name)})}",
        ]
    return "\n".join(lines) + "\n"


def start(stack: StackDir, config: str) -> None:
    """Write the configuration and start supervisord as a daemon; return once it answers."""
    stack.logs.mkdir(parents=True, exist_ok=True)
    stack.conf.write_text(config)
    done = subprocess.run(
        [sys.executable, "-m", "supervisor.supervisord", "-c", str(stack.conf)],
        capture_output=True,
        text=True,
        check=False,
    )
    if done.returncode != 0:
        raise RtampError(f"supervisord did not start ({stack.conf}): {(done.stderr or done.stdout).strip()}")
    deadline = time.monotonic() + 10
    while not stack.is_up():
        if time.monotonic() > deadline:
            raise RtampError(f"supervisord did not answer on {stack.socket}; see {stack.daemon_log}")
        time.sleep(0.05)


def pid_alive(pid: int) -> bool:
    """True while ``pid`` runs; a zombie (exited, not yet reaped) counts as gone."""
    if pid <= 0:
        return False
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    except OSError:
        return _signal_zero(pid)
    return stat.rpartition(")")[2].split()[0] != "Z"


def _signal_zero(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def wait_gone(pids: list[int], timeout: float) -> list[int]:
    """Wait until every one of ``pids`` has exited, at most ``timeout`` s; the ones still running."""
    deadline = time.monotonic() + timeout
    while True:
        left = [pid for pid in pids if pid_alive(pid)]
        if not left or time.monotonic() > deadline:
            return left
        time.sleep(0.05)


def daemon_pid(stack: StackDir) -> int:
    """supervisord's pid from its pid file (0 when there is none): the stack's identity while it runs."""
    with contextlib.suppress(OSError, ValueError):
        return int(stack.pidfile.read_text().strip())
    return 0


def _priority_groups(stack: StackDir) -> list[list[str]]:
    """Program names ("group:name") grouped by priority, highest (stopped first) first."""
    groups: dict[int, list[str]] = {}
    for info in stack.rpc().getAllConfigInfo():
        groups.setdefault(info["process_prio"], []).append(f"{info['group']}:{info['name']}")
    return [groups[prio] for prio in sorted(groups, reverse=True)]


def _stop_group(stack: StackDir, names: list[str], timeout: float) -> None:
    """SIGTERM a priority group at once (supervisord alone stops one program per 1 s tick)."""
    for name in names:
        with contextlib.suppress(xmlrpc.client.Fault):  # already stopped
            stack.rpc().stopProcess(name, False)
    wanted = {name.partition(":")[2] for name in names}
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        busy = [i for i in stack.processes() if i["name"] in wanted and i["statename"] in _BUSY]
        if not busy:
            return
        time.sleep(0.05)


def stop(stack: StackDir, timeout: float = 15.0) -> list[int]:
    """Stop the programs in reverse priority, then supervisord; returns the pids it had to SIGKILL."""
    children = [info["pid"] for info in stack.processes() if info["pid"]]
    daemon = daemon_pid(stack) or stack.rpc().getPID()
    with contextlib.suppress(OSError, xmlrpc.client.Fault):
        for names in _priority_groups(stack):
            _stop_group(stack, names, _STOPWAIT_S + 1)
        stack.rpc().shutdown()
    left = wait_gone([daemon, *children], timeout)
    for pid in left:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    wait_gone(left, 2.0)
    return left
