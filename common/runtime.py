"""The one way a service process starts, runs and stops.

Lifecycle (after py_trees): construct from a validated config with no bus
around, ``setup()`` declares publishers and subscribers, ``run(stop)`` blocks
until asked to stop, ``shutdown()`` releases what setup took. The runtime
reports ``starting`` until setup returns, then declares the liveliness token
and reports ``ready``; SIGTERM and Ctrl-C set the stop event, and the session
is closed on every path so no zenoh thread outlives the process's work. A
process still alive ``stop_report_s`` after the signal writes every thread's
stack to its log (:mod:`faulthandler`): a stop that hangs says where.

A stack's processes start at once: a service imports its libraries at the
top of its modules, while the router is starting too, and ``setup()`` warms
what must be warm (compiles the scene, builds the planner, loads the models)
with the health saying ``starting``, so ``rtamp up`` shows it starting rather
than silent. A library only some runs need (torch, for a detector with a
model) is imported by the code that needs it. Health carries the time from the
process's start to ``ready``.
"""

from __future__ import annotations

import argparse
import contextlib
import faulthandler
import functools
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Sequence
from typing import ClassVar, Generic, Literal, TypeVar

from common.bus import Bus, Publisher
from common.config import ServiceConfig, load_config
from common.errors import RtampError
from common.messages import Health
from common.topics import health_topic

__all__ = ["Service", "main_for", "software_version"]

log = logging.getLogger(__name__)

C = TypeVar("C", bound=ServiceConfig)
State = Literal["starting", "ready", "degraded"]


def process_age_s() -> float:
    """Seconds since this process started, its interpreter's start and imports included (Linux's
    ``/proc``; elsewhere, since this module was imported)."""
    try:
        with open("/proc/self/stat") as stat, open("/proc/uptime") as uptime:
            start_ticks = int(stat.read().rpartition(")")[2].split()[19])
            return float(uptime.read().split()[0]) - start_ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return time.monotonic() - _IMPORTED


_IMPORTED = time.monotonic()


@functools.cache
def software_version() -> str:
    """This package's version, read once: every health message carries it. ``importlib.metadata`` is
    imported here, not at the top, since every process pays its import at start otherwise."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("reactive-tamp")
    except PackageNotFoundError:
        return "unknown"


class Service(Generic[C]):
    """Base of every service; subclasses set ``name`` and ``Config`` and override hooks."""

    name: ClassVar[str]
    Config: ClassVar[type[ServiceConfig]] = ServiceConfig

    def __init__(self, config: C, bus: Bus) -> None:
        self.config = config
        self.bus = bus

    def setup(self) -> None:
        """Declare publishers and subscribers; raise to refuse to start."""

    def run(self, stop: threading.Event) -> None:
        """Block until ``stop`` is set; event-driven services need nothing more."""
        stop.wait()

    def shutdown(self) -> None:
        """Release what :meth:`setup` took (files, threads)."""

    def condition(self) -> tuple[State, str]:
        """``("ready", "")`` unless the service knows it is degraded, and why."""
        return "ready", ""


class _Health:
    """Publishes health periodically and answers health queries with the same message."""

    def __init__(self, bus: Bus, service: Service, period_s: float) -> None:
        self._bus = bus
        self._service = service
        self._period_s = period_s
        self._started = time.monotonic() - process_age_s()
        self.ready_s = 0.0
        topic = health_topic(bus.service)
        self._pub: Publisher = bus.publisher(topic)
        bus.serve(topic.key(bus.robot), self.message)

    def message(self) -> Health:
        state, reason = self._service.condition() if self.ready_s else ("starting", "")
        return Health(
            header=self._pub.header(0),
            service=self._bus.service,
            state=state,
            reason=reason,
            pid=os.getpid(),
            version=software_version(),
            uptime_s=time.monotonic() - self._started,
            ready_s=self.ready_s,
            counters=self._bus.stats.totals(),
            rejected=self._bus.stats.rejected(),
        )

    def mark_ready(self) -> None:
        self.ready_s = max(time.monotonic() - self._started, 1e-9)
        self.publish()

    def publish(self) -> None:
        self._pub.publish(self.message())

    def loop(self, stop: threading.Event) -> None:
        while not stop.wait(self._period_s):
            self.publish()


def _parse_args(name: str, argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog=f"rtamp-{name}", description=f"reactive-tamp {name} service")
    parser.add_argument("--config", help="YAML config file")
    parser.add_argument("--robot", help="robot name (the <robot> key segment)")
    parser.add_argument("--router", help="zenoh router endpoint, e.g. tcp/127.0.0.1:7447")
    parser.add_argument(
        "--set", action="append", default=[], metavar="FIELD=VALUE", help="override a config field"
    )
    return parser.parse_args(argv)


_BUS_FILES = {"RTAMP_CREDENTIAL": "credential", "RTAMP_ACCESS": "access"}
"""Environment variables by which a supervisor names a process its bus credential, and a router its
access file (:class:`common.bus.BusConfig`): any component started in a process's place gets them,
whatever its command line."""


def _install_signals(stop: threading.Event, report_after_s: float) -> None:
    """SIGTERM and SIGINT set ``stop`` from a thread of their own, never from the handler.

    A Python signal handler runs in the main thread between two bytecodes, possibly while that thread
    holds a lock the handler would take: ``stop.set()`` there deadlocked a main thread waiting in
    ``stop.wait()``, and logging could do the same. So the handler does nothing; the interpreter writes
    the signal's number to a pipe (:func:`signal.set_wakeup_fd`, at C level, no lock) and a daemon thread
    reading that pipe logs, arms the stop report and sets ``stop``.
    """
    read_fd, write_fd = os.pipe()
    os.set_blocking(write_fd, False)
    signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, _ignore_here)
    watcher = threading.Thread(
        target=_on_signals, args=(read_fd, stop, report_after_s), name="signals", daemon=True
    )
    watcher.start()


def _ignore_here(_signum: int, _frame: object) -> None:
    """The Python-level handler: nothing (see :func:`_install_signals`)."""


def _on_signals(read_fd: int, stop: threading.Event, report_after_s: float) -> None:
    while True:
        for signum in os.read(read_fd, 64):
            if signum not in (signal.SIGTERM, signal.SIGINT):
                continue
            log.info("received %s, stopping", signal.Signals(signum).name)
            if not stop.is_set():
                _report_if_still_alive(report_after_s)
            stop.set()


def _report_if_still_alive(after_s: float) -> None:
    """Every thread's stack to stderr (the log) if the process still runs ``after_s`` from now. Armed by
    the first signal only, so a second cannot put it off past the supervisor's kill; it stays armed
    through the interpreter's exit, where a hang is reported too. A stderr without a file descriptor
    (an embedding that replaced it) gets no report."""
    with contextlib.suppress(ValueError, OSError):
        faulthandler.dump_traceback_later(after_s)


def main_for(service_type: type[Service], argv: Sequence[str] | None = None) -> int:
    """Entry point body of a service process; returns the exit status."""
    args = _parse_args(service_type.name, argv)
    overrides = list(args.set)
    if args.robot:
        overrides.append(f"robot={args.robot}")
    if args.router:
        overrides.append(f"bus.router={args.router}")
    overrides += [f"bus.{field}={os.environ[var]}" for var, field in _BUS_FILES.items() if var in os.environ]
    try:
        config = load_config(service_type.Config, args.config, overrides)
    except RtampError as err:
        print(f"rtamp-{service_type.name}: {err}", file=sys.stderr)
        return 2
    logging.basicConfig(
        level=config.log_level.upper(),
        format=f"%(asctime)s {service_type.name} %(levelname)s %(name)s: %(message)s",
    )
    sys.setswitchinterval(0.001)
    stop = threading.Event()
    _install_signals(stop, config.stop_report_s)
    try:
        return _serve(service_type, config, stop)
    except RtampError as err:
        log.error("%s", err)
        return 1


def _serve(service_type: type[Service], config: ServiceConfig, stop: threading.Event) -> int:
    with Bus(config.bus, config.robot, service_type.name) as bus:
        service = service_type(config, bus)
        health = _Health(bus, service, config.health_period_s)
        health.publish()
        service.setup()
        try:
            bus.declare_alive()
            health.mark_ready()
            log.info(
                "%s ready in %.2f s on %s (robot %s)",
                service_type.name,
                health.ready_s,
                config.bus.router,
                config.robot,
            )
            beat = threading.Thread(target=health.loop, args=(stop,), name="health", daemon=True)
            beat.start()
            service.run(stop)
            stop.set()
            beat.join()
        finally:
            service.shutdown()
    log.info("%s stopped", service_type.name)
    return 0
