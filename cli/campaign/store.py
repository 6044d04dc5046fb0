"""A campaign's results on disk: appended as they come, so a rerun continues where one stopped.

``<out>/campaign.json`` holds the settings the episodes were planned from
(scenarios with a digest of their content, modes, sizes, seed);
``<out>/results.jsonl`` one :class:`Record` per line, in the order episodes
finished. Reopening a directory with other settings is refused (its results
would not be one campaign's); a last line cut short by a kill is dropped with a
warning and the file truncated to its last whole line before anything is
appended; a damaged line before it is refused with its line number. A second
campaign process on the same directory is refused while the first runs.
"""

from __future__ import annotations

import fcntl
import hashlib
import io
import threading
from pathlib import Path
from typing import IO

import msgspec

from cli.campaign.plan import EpisodeKey
from cli.scenario import Loaded, RunResult
from common.errors import ConfigError

__all__ = ["Record", "ScenarioRef", "Settings", "Store", "StoreError", "scenario_ref"]

SETTINGS_FILE = "campaign.json"
RESULTS_FILE = "results.jsonl"
LOCK_FILE = ".lock"


class StoreError(ConfigError):
    """A campaign directory cannot be used as asked: what is wrong and what to do."""


class ScenarioRef(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """A scenario of the campaign: its name, file, and the SHA-256 of its content."""

    name: str
    file: str
    digest: str


class Settings(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """What decides a campaign's episodes (the worker count and timeouts do not)."""

    scenarios: list[ScenarioRef]
    modes: list[str]
    episodes: int
    controls: int
    seed: int


class Record(msgspec.Struct, frozen=True, kw_only=True):
    """One finished episode: its key, twin seed and drawn values, the run's result, the CPU seconds
    each service spent on it, and the worker that ran it."""

    key: EpisodeKey
    seed: int
    draws: dict[str, float]
    result: RunResult
    cpu_s: dict[str, float] = {}
    worker: str = ""


def scenario_ref(loaded: Loaded) -> ScenarioRef:
    """The scenario as the campaign runs it: the digest is of its content as decoded (a comment
    edited in the file changes nothing), so a rerun notices a changed value."""
    digest = hashlib.sha256(msgspec.json.encode(loaded.scenario)).hexdigest()
    return ScenarioRef(loaded.scenario.name, str(loaded.path.resolve()), digest)


def _differences(old: Settings, new: Settings) -> list[str]:
    out = []
    names = [s.name for s in old.scenarios], [s.name for s in new.scenarios]
    if names[0] != names[1]:
        out.append(f"scenarios {names[0]} there, {names[1]} now")
    else:
        edited = [a.name for a, b in zip(old.scenarios, new.scenarios, strict=True) if a != b]
        out += [f"scenario {name} changed" for name in edited]
    for field in ("modes", "episodes", "controls", "seed"):
        there, now = getattr(old, field), getattr(new, field)
        if there != now:
            out.append(f"{field} {there} there, {now} now")
    return out


class Store:
    """The results of one campaign directory; :meth:`append` is safe from several threads."""

    def __init__(self, out: Path, settings: Settings) -> None:
        self.out = out
        self.settings_path, self.results_path = out / SETTINGS_FILE, out / RESULTS_FILE
        self.warnings: list[str] = []
        self._lock = threading.Lock()
        out.mkdir(parents=True, exist_ok=True)
        self._held = self._hold()
        try:
            self._claim(settings)
            self.records = self._read()
        except StoreError:
            self.close()
            raise

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Let another campaign process use the directory."""
        self._held.close()

    def _hold(self) -> IO[str]:
        """One campaign process per directory (its workers' stacks live there), until :meth:`close`."""
        held = (self.out / LOCK_FILE).open("w")
        try:
            fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return held
        except BlockingIOError:
            held.close()
            raise StoreError(
                f"another rtamp campaign is running on {self.out}; wait for it, or give another --out"
            ) from None

    def _claim(self, settings: Settings) -> None:
        if self.settings_path.is_file():
            try:
                there = msgspec.json.decode(self.settings_path.read_bytes(), type=Settings)
            except msgspec.DecodeError as err:
                raise StoreError(f"{self.settings_path}: not a campaign's settings ({err})") from None
            if there != settings:
                diff = "; ".join(_differences(there, settings))
                raise StoreError(
                    f"{self.out} holds another campaign ({diff}); rerun with its settings to continue "
                    "it, or give another --out"
                )
            return
        self.settings_path.write_bytes(msgspec.json.format(msgspec.json.encode(settings)) + b"\n")

    def _read(self) -> list[Record]:
        if not self.results_path.is_file():
            return []
        lines = io.BytesIO(self.results_path.read_bytes()).readlines()
        records, whole = [], 0
        decoder = msgspec.json.Decoder(Record)
        for number, line in enumerate(lines, 1):
            try:
                records += [decoder.decode(line)] if line.strip() else []
            except msgspec.DecodeError as err:
                if number < len(lines) or line.endswith(b"\n"):  # only an unended last line is a cut write
                    raise StoreError(f"{self.results_path}:{number}: a damaged result ({err})") from None
                self.warnings.append(
                    f"{self.results_path}:{number}: the last line was cut short ({err}); dropped, "
                    "that episode runs again"
                )
                break
            whole += len(line)
        with self.results_path.open("r+b") as f:  # appends must start on a line of their own
            f.truncate(whole)
            if whole and not lines[-1].endswith(b"\n") and not self.warnings:
                f.seek(whole)
                f.write(b"\n")
        return records

    @property
    def done(self) -> set[EpisodeKey]:
        return {r.key for r in self.records}

    def append(self, record: Record) -> None:
        """Keep ``record``: on disk (one line, flushed) and in :attr:`records`."""
        line = msgspec.json.encode(record) + b"\n"
        with self._lock:
            with self.results_path.open("ab") as f:
                f.write(line)
            self.records.append(record)
