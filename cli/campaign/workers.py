"""Running a campaign's episodes: K workers, each on stacks of its own.

A stack's executor mode and RT library are its configuration, so a worker
brings up one stack per (mode, library) through :func:`cli.run.own_stack`
(``<out>/stacks/w<k>``, a free port, the twin in lockstep, the recorder writing
``recordings/<mode>-<time>-<n>.mcap`` there) and runs every episode of that
group it can take from the shared queue on it through
:func:`cli.run.run_episode`, which resets the twin to the episode's scene and
seed. Workers are threads: the work is in the stacks' processes. An episode
that ends with errors (a stalled stack among them) is kept as the failure it
is, and the worker brings its stack up afresh for the next one. A stack that
does not come up stops the campaign: what finished is kept, a rerun continues.
"""

from __future__ import annotations

import contextlib
import io
import queue
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import msgspec
import typer

from cli.access import OPERATOR
from cli.campaign import cpu
from cli.campaign.plan import Episode
from cli.campaign.store import Record
from cli.options import join
from cli.run import own_stack, run_episode, stack_settings
from cli.supervise import StackDir, stop
from common.errors import BusError, RtampError

__all__ = ["StackFailed", "run_all"]

_UP_DOWN = threading.Lock()
"""Stacks come up and go down one at a time: what ``rtamp up``/``down`` print is captured, and
capturing replaces ``sys.stdout``/``sys.stderr`` for the whole process."""


class StackFailed(RtampError):
    """A worker's stack did not come up or stopped answering the bus."""


@contextlib.contextmanager
def _captured() -> Iterator[io.StringIO]:
    text = io.StringIO()
    with _UP_DOWN, contextlib.redirect_stdout(text), contextlib.redirect_stderr(text):
        yield text


def _tail(text: str, lines: int = 12) -> str:
    return "\n".join(text.strip().splitlines()[-lines:])


class _Stack:
    """One worker's stack for one group of episodes, with a bus client on it."""

    def __init__(self, run_dir: Path, robot: str, episode: Episode, starts: int) -> None:
        self.run_dir = run_dir
        mode = episode.key.mode
        name = f"{mode}-{time.strftime('%Y%m%d-%H%M%S', time.gmtime())}-{starts}.mcap"
        self.recording = str((run_dir / "recordings" / name).resolve())
        settings = stack_settings(episode.loaded, mode=mode, seed=episode.seed, recording=name)
        self._exit = contextlib.ExitStack()
        with _captured() as said:
            left = StackDir(run_dir)
            if left.is_up():  # by a campaign killed outright (the store keeps a second one out of the dir)
                stop(left)
            try:
                router = self._exit.enter_context(own_stack(run_dir, robot, settings, quiet=False))
                self.bus = self._exit.enter_context(join(router, robot, OPERATOR, run_dir=run_dir))
            except (typer.Exit, BusError) as error:
                self._exit.close()
                why = str(error) if isinstance(error, BusError) else _tail(said.getvalue())
                raise StackFailed(f"the {mode} stack in {run_dir} did not come up: {why}") from None

    def close(self) -> None:
        with _captured():
            self._exit.close()


def _run_one(stack: _Stack, episode: Episode, worker: str, timeout_s: float) -> Record:
    before = cpu.sample(stack.run_dir)
    result = run_episode(
        stack.bus, episode.loaded, mode=episode.key.mode, seed=episode.seed, wall_timeout_s=timeout_s
    )
    spent = cpu.spent(before, cpu.sample(stack.run_dir))
    result = msgspec.structs.replace(result, log=stack.recording)
    return Record(
        key=episode.key, seed=episode.seed, draws=episode.draws, result=result, cpu_s=spent, worker=worker
    )


def _group(episodes: Sequence[Episode]) -> dict[tuple[str, ...], queue.SimpleQueue[Episode]]:
    """Episodes by the stack they need (mode, RT directories), in order."""
    groups: dict[tuple[str, ...], queue.SimpleQueue[Episode]] = {}
    for e in episodes:
        key = (e.key.mode, *(str(d) for d in e.loaded.library))
        groups.setdefault(key, queue.SimpleQueue()).put(e)
    return groups


class _Workers:
    def __init__(self, out: Path, robot: str, timeout_s: float, on_record: Callable[[Record], None]) -> None:
        self.out, self.robot, self.timeout_s, self.on_record = out, robot, timeout_s, on_record
        self.stop = threading.Event()
        self.failures: list[str] = []
        self.groups: dict[tuple[str, ...], queue.SimpleQueue[Episode]] = {}

    def work(self, k: int) -> None:
        """Worker ``k``: group after group, a stack for each while the group has episodes left."""
        run_dir, worker, starts = self.out / "stacks" / f"w{k}", f"w{k}", 0
        for pending in self.groups.values():
            stack: _Stack | None = None
            try:
                while not self.stop.is_set():
                    try:
                        episode = pending.get_nowait()
                    except queue.Empty:
                        break
                    if stack is None:
                        stack, starts = _Stack(run_dir, self.robot, episode, starts), starts + 1
                    record = _run_one(stack, episode, worker, self.timeout_s)
                    self.on_record(record)
                    if record.result.errors:  # maybe a stalled stack: the next episode gets a fresh one
                        stack.close()
                        stack = None
            except Exception as error:  # the thread's end: say why where the campaign reports, and stop
                why = str(error) if isinstance(error, RtampError) else f"{type(error).__name__}: {error}"
                self.failures.append(f"{worker}: {why}")
                self.stop.set()
            finally:
                if stack is not None:
                    stack.close()


def run_all(
    episodes: Sequence[Episode],
    *,
    out: Path,
    workers: int,
    robot: str,
    timeout_s: float,
    on_record: Callable[[Record], None],
) -> list[str]:
    """Run ``episodes`` on ``workers`` workers, each record handed to ``on_record`` as it comes
    (from the workers' threads); what stopped the campaign early, if anything."""
    pool = _Workers(out, robot, timeout_s, on_record)
    pool.groups = _group(episodes)
    threads = [threading.Thread(target=pool.work, args=(k,), name=f"w{k}") for k in range(workers)]
    for t in threads:
        t.start()
    try:
        while any(t.is_alive() for t in threads):
            for t in threads:
                t.join(0.2)
    except KeyboardInterrupt:
        pool.stop.set()
        for t in threads:
            t.join()
        pool.failures.append("interrupted: the episodes running finished, a rerun continues")
    return pool.failures
