"""Random executions, collected: the dataset the Action Model trains on and the Detect Model pre-trains on.

:func:`collect` runs ``config.episodes`` episodes (each: a random task, its plan, maybe one fault, all
recorded at 100 Hz and judged by the twin, :mod:`.episode`), in this process or in ``workers``
processes, and writes them in episode order as npz shards with a manifest (:mod:`.store`). Episode
``i`` draws everything from ``numpy.random.default_rng([config.seed, i])``, so the dataset does not
depend on the number of workers. The shipped RT library's monitors watch every episode (open loop: they
react to nothing), so each execution also records whether the RT monitors alone would have flagged it.
"""

from __future__ import annotations

import multiprocessing
import shutil
import time
from collections import Counter
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any, NamedTuple

import msgspec
import numpy as np

from cli.detector.collect.config import CollectConfig
from cli.detector.collect.episode import Episode, Recorder, Timing
from cli.detector.collect.faults import FAILURE_KINDS, draw_fault
from cli.detector.collect.store import FORMAT, MANIFEST, VERSION, write_manifest, write_shard
from cli.detector.collect.tasks import ATTEMPTS, draw_task
from services.detector.errors import DatasetError
from services.detector.features import features_for
from services.detector.labels import label_map
from services.planner.errors import PlannerError
from services.planner.hybrid import HybridPlanner
from services.planner.templates import load_template_params
from services.reactivity.library import BUILTIN_DIR, Library, load_library

__all__ = ["EpisodeSummary", "builtin_rts", "collect", "counts", "prepare_out", "run_episode"]


def builtin_rts() -> Library:
    """The shipped RT library, whose monitors the recorder runs; a refused RT file is an error."""
    library = load_library([BUILTIN_DIR])
    if library.errors:
        raise DatasetError(f"the shipped RT library has refused files: {'; '.join(map(str, library.errors))}")
    return library


class EpisodeSummary(NamedTuple):
    """What one finished episode gave, for a progress display."""

    index: int
    scene: str
    samples: int
    executions: int
    failed: int
    fault: str


def prepare_out(out: Path, *, force: bool) -> Path:
    """``out`` as an empty directory: an existing dataset there is refused unless ``force`` replaces it."""
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        if not force:
            raise DatasetError(f"{out} is not empty; choose another --out or pass --force to replace it")
        if not (out / MANIFEST).is_file():
            raise DatasetError(
                f"{out} holds files but no {MANIFEST}: not a dataset, so --force leaves it alone"
            )
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    return out


def run_episode(recorder: Recorder, config: CollectConfig, index: int) -> Episode:
    """Episode ``index`` of ``config``: a task the planner can ground (drawn again up to
    :data:`~.tasks.ATTEMPTS` times), its plan recorded with a fault at ``config.failure_rate``."""
    rng = np.random.default_rng([config.seed, index])
    failures = []
    for _ in range(ATTEMPTS):
        task = draw_task(rng, config.scenes)
        try:
            plan = recorder.prepare(task, plan_id=f"episode-{index}")
            break
        except PlannerError as error:
            failures.append(f"{task.scene}: {error}")
    else:
        raise DatasetError(
            f"episode {index}: no task of {ATTEMPTS} draws could be planned; last: {failures[-1]}"
        )
    wants_fault = rng.random() < config.failure_rate
    approach = load_template_params().approach_axis
    movable = recorder.sim.scene.movable
    fault = draw_fault(rng, plan.actions, movable, approach, config.faults) if wants_fault else None
    episode = recorder.record(
        plan, fault=fault, timing=Timing(config.lead_s, config.settle_s, config.timeout_s)
    )
    meta = {
        "index": index,
        "scene": task.scene,
        "seed": task.seed,
        "goal": [str(fact) for fact in task.goal],
        "moves": msgspec.to_builtins(task.moves),
        "attempts": len(failures) + 1,
        **episode.meta,
    }
    return episode._replace(meta=meta)


def counts(executions: list[dict[str, Any]]) -> dict[str, Any]:
    """Per label: executions, successes and failures; per fault kind: how often it was aimed at an
    execution, and how often that execution really failed."""
    by_label: dict[str, Counter] = {name: Counter() for name in label_map().labels[1:]}
    by_fault: dict[str, Counter] = {kind: Counter() for kind in FAILURE_KINDS}
    for ex in executions:
        by_label[ex["label"]]["executions"] += 1
        by_label[ex["label"]]["success" if ex["success"] else "failure"] += 1
        if ex["fault"]:
            by_fault[ex["fault"]]["aimed"] += 1
            by_fault[ex["fault"]]["failed"] += not ex["success"]
    keys = {"label": ("executions", "success", "failure"), "fault": ("aimed", "failed")}
    return {
        "by_label": {k: {f: c[f] for f in keys["label"]} for k, c in by_label.items()},
        "by_fault": {k: {f: c[f] for f in keys["fault"]} for k, c in by_fault.items()},
    }


def collect(
    config: CollectConfig,
    out: Path,
    *,
    workers: int = 1,
    on_episode: Callable[[EpisodeSummary], None] | None = None,
    planner: HybridPlanner | None = None,
) -> dict[str, Any]:
    """Collect the dataset of ``config`` into directory ``out`` (which must exist, empty); its manifest.

    ``planner`` is used when one worker runs the episodes here (else one is built for the robot);
    ``on_episode`` hears of each episode as it is added, in order.
    """
    started = time.monotonic()
    names = label_map().labels
    manifest: dict[str, Any] = {
        "format": FORMAT,
        "version": VERSION,
        "kind": "random",
        "robot": config.robot,
        "rate_hz": 100,
        "features": list(features_for(config.robot).names),
        "labels": list(names),
        "failure_kinds": list(FAILURE_KINDS),
        "rt_library": sorted(builtin_rts().rts),
        "config": msgspec.to_builtins(config),
        "shards": [],
        "episodes": [],
    }
    batch: list[tuple[int, Episode]] = []
    executions: list[dict[str, Any]] = []
    label_samples: Counter = Counter()
    for index, episode in enumerate(_episodes(config, workers, planner)):
        batch.append((index, episode))
        manifest["episodes"].append({**episode.meta, "samples": len(episode.labels)})
        executions += [{"label": e.label, "success": e.success, "fault": e.fault} for e in episode.executions]
        label_samples.update(names[i] for i in episode.labels)
        if on_episode is not None:
            on_episode(_summary(index, episode))
        if len(batch) == config.episodes_per_shard or index == config.episodes - 1:
            shard = out / f"shard-{len(manifest['shards']):04d}.npz"
            first = sum(s["executions"] for s in manifest["shards"])
            manifest["shards"].append(write_shard(shard, batch, first))
            batch = []
    manifest["counts"] = {
        "episodes": config.episodes,
        "samples": sum(label_samples.values()),
        "executions": len(executions),
        "samples_by_label": {name: label_samples[name] for name in names},
        **counts(executions),
    }
    manifest["timing"] = {"wall_s": round(time.monotonic() - started, 1), "workers": workers}
    write_manifest(out, manifest)
    return manifest


def _summary(index: int, episode: Episode) -> EpisodeSummary:
    failed = sum(not e.success for e in episode.executions)
    fault = (episode.meta.get("fault") or {}).get("kind", "")
    return EpisodeSummary(
        index, episode.meta["scene"], len(episode.labels), len(episode.executions), failed, fault
    )


def _episodes(config: CollectConfig, workers: int, planner: HybridPlanner | None) -> Iterator[Episode]:
    """The episodes in index order, from this process or from a pool of ``workers``."""
    if workers < 1:
        raise DatasetError(f"workers must be at least 1; got {workers}")
    if workers == 1:
        recorder = Recorder(planner or HybridPlanner(config.robot), noise=config.noise, rts=builtin_rts())
        for index in range(config.episodes):
            yield run_episode(recorder, config, index)
        return
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(
        workers, mp_context=context, initializer=_init_worker, initargs=(config,)
    ) as pool:
        yield from pool.map(_worker_episode, range(config.episodes))


def _new_recorder(config: CollectConfig) -> Recorder:
    return Recorder(HybridPlanner(config.robot), noise=config.noise, rts=builtin_rts())


_WORKER: tuple[Recorder, CollectConfig] | None = None


def _init_worker(config: CollectConfig) -> None:
    global _WORKER
    _WORKER = (_new_recorder(config), config)


def _worker_episode(index: int) -> Episode:
    recorder, config = _WORKER
    return run_episode(recorder, config, index)
