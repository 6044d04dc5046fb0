"""A tiny dataset and demonstrations on disk, in the collector's format (written with its ``write_shard`` and
``write_demos``), for tests of what reads them: training examples, the training pipeline, the command.

Each episode is idle, move, pick, transport, place, idle; every action raises a feature of its own and
ramps feature ``progress`` from 0 to 1 over its samples (so its end phase shows), and a failed execution
lifts feature ``failed`` over its last third. Six features, a few hundred samples an episode: cut into
windows of :data:`~tests.services.detector.conftest.WINDOW` and trained with the tiny configs in seconds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cli.detector.collect.episode import Episode, Execution
from cli.detector.collect.store import FORMAT, VERSION, write_demos, write_manifest, write_shard
from services.detector.labels import IDLE, label_map

FEATURES = ["move", "pick", "transport", "place", "progress", "failed"]
ACTIONS = ["move", "pick", "transport", "place"]
FAILS = {1: "pick", 3: "place"}
"""Episode index -> the execution that fails in it."""


def _episode(rng: np.random.Generator, failing: str = "", meta: dict | None = None) -> Episode:
    names = label_map().labels
    runs = [IDLE, *ACTIONS, IDLE]
    lengths = [int(rng.integers(55, 75)), *(int(n) for n in rng.integers(60, 110, len(ACTIONS))), 60]
    features, labels, executions, at = [], [], [], 0
    for k, (label, n) in enumerate(zip(runs, lengths, strict=True)):
        x = 0.05 * rng.standard_normal((n, len(FEATURES))).astype(np.float32)
        if label != IDLE:
            x[:, FEATURES.index(label)] += 1.0
            x[:, FEATURES.index("progress")] += np.linspace(0.0, 1.0, n, dtype=np.float32)
            failed = label == failing
            if failed:
                x[2 * n // 3 :, FEATURES.index("failed")] += 1.0
            executions.append(Execution(label, k - 1, at, at + n, not failed, "tiny fault" * failed))
        features.append(x)
        labels.append(np.full(n, names.index(label), dtype=np.int8))
        at += n
    t_ns = np.arange(at, dtype=np.int64) * 10_000_000
    return Episode(np.concatenate(features), np.concatenate(labels), t_ns, executions, meta or {})


def _manifest(kind: str, seed: int) -> dict:
    return {
        "format": FORMAT,
        "version": VERSION,
        "kind": kind,
        "features": FEATURES,
        "labels": list(label_map().labels),
        "config": {"seed": seed},
    }


def write_tiny_dataset(out: Path, episodes: int = 4, seed: int = 0) -> Path:
    """``episodes`` episodes in two shards into directory ``out`` (made); episodes in :data:`FAILS` fail."""
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    made = [(i, _episode(rng, FAILS.get(i, ""))) for i in range(episodes)]
    half = (episodes + 1) // 2
    first = write_shard(out / "shard-0000.npz", made[:half], 0)
    second = write_shard(out / "shard-0001.npz", made[half:], first["executions"])
    episodes = [{"index": i, "samples": len(episode.labels)} for i, episode in made]
    write_manifest(out, {**_manifest("random", seed), "shards": [first, second], "episodes": episodes})
    return out


def write_tiny_demos(out: Path, n: int = 2, seed: int = 1) -> Path:
    """``n`` successful pick-and-place demonstrations into directory ``out`` (made)."""
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    write_demos(out, [_episode(rng, meta={"index": i}) for i in range(n)], _manifest("demos", seed))
    return out
