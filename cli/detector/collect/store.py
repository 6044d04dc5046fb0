"""The detector's datasets on disk: npz shards and a JSON manifest, and reading them back.

A dataset directory holds ``manifest.json`` and ``shard-NNNN.npz`` files (``np.savez_compressed``, no
pickles). Each shard concatenates whole episodes:

=====================  ===========  ===============================================================
array                  shape        meaning
=====================  ===========  ===============================================================
``features``           (S, F) f32   the state vector of every sample (``manifest.features`` names F)
``label``              (S,) i8      the action label index of every sample (``manifest.labels``)
``episode``            (S,) i32     the episode it belongs to (``manifest.episodes[i].index``)
``t_ns``               (S,) i64     its sim time within the episode
``execution``          (S,) i32     the execution it belongs to (dataset-wide index), -1 when idle
``exec_episode``       (E,) i32     per execution: its episode,
``exec_label``         (E,) i8      its label, ``exec_action`` (E,) i16 the plan action it is part of,
``exec_start/stop``    (E,) i64     its samples ``[start, stop)`` in this shard's arrays,
``exec_success``       (E,) bool    its ground truth, ``exec_reason`` (E,) str why it failed,
``exec_fault``         (E,) i8      the fault aimed at it (index in ``manifest.failure_kinds``, -1 none),
``exec_after_failure`` (E,) bool    whether an earlier execution of its episode failed (a consequence)
``exec_rt``            (E,) bool    whether some RT monitor triggered during it (collected with RTs only),
``exec_rts``           (E,) str     which: RT names joined by ``,`` (``manifest.rt_library`` lists all)
=====================  ===========  ===============================================================

``exec_rt``/``exec_rts`` are additive: a dataset collected without them loads with ``rt``/``rts`` None.

Demonstrations (:func:`write_demos`) are one ``demos.npz`` with ``features``, ``demo`` and ``t_ns``
only, no labels; their true boundaries are kept aside in the manifest, for judging a segmentation.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from cli.detector.collect.faults import FAILURE_KINDS
from services.detector.errors import DatasetError
from services.detector.labels import label_map
from services.detector.lfd import Segment

if TYPE_CHECKING:
    from cli.detector.collect.episode import Episode

__all__ = [
    "DEMOS_FILE",
    "FORMAT",
    "MANIFEST",
    "VERSION",
    "Dataset",
    "Demos",
    "Executions",
    "Segment",
    "load_dataset",
    "load_datasets",
    "load_demos",
    "read_manifest",
    "write_demos",
    "write_manifest",
    "write_shard",
]

FORMAT = "rtamp-detector-data"
VERSION = 1
MANIFEST = "manifest.json"
DEMOS_FILE = "demos.npz"
_SAMPLE_FIELDS = ("features", "label", "episode", "t_ns", "execution")
_EXEC_FIELDS = ("episode", "label", "action", "start", "stop", "success", "reason", "fault", "after_failure")
_SAME = ("kind", "robot", "rate_hz", "features", "labels", "failure_kinds")
"""What datasets trained on together must share (their manifests' keys)."""


class Executions(NamedTuple):
    """The executions of a dataset, one entry each (E,); ``start``/``stop`` index the dataset's samples."""

    episode: np.ndarray
    label: np.ndarray
    action: np.ndarray
    start: np.ndarray
    stop: np.ndarray
    success: np.ndarray
    reason: np.ndarray
    fault: np.ndarray
    after_failure: np.ndarray
    rt: np.ndarray | None = None
    """(E,) bool: some RT monitor triggered during it; None when the dataset was collected without RTs."""
    rts: np.ndarray | None = None
    """(E,) str: the RTs that triggered, joined by ``,``; None as ``rt``."""

    def __len__(self) -> int:
        return len(self.label)


@dataclass(frozen=True)
class Dataset:
    """A loaded dataset: every shard's samples concatenated (in episode order) and its executions; or
    several datasets' (:func:`load_datasets`), whose ``path`` is the first's."""

    path: Path
    manifest: dict[str, Any]
    features: np.ndarray
    """(S, F) float32."""
    labels: np.ndarray
    """(S,) int64 label index per sample."""
    episodes: np.ndarray
    t_ns: np.ndarray
    executions: Executions

    @property
    def feature_names(self) -> tuple[str, ...]:
        return tuple(self.manifest["features"])

    @property
    def label_names(self) -> tuple[str, ...]:
        return tuple(self.manifest["labels"])

    @property
    def sources(self) -> list[dict[str, Any]]:
        """Each dataset directory this holds: its ``path`` and collection ``config``."""
        return self.manifest.get("sources") or [{"path": str(self.path), "config": self.manifest["config"]}]

    def label_counts(self) -> dict[str, dict[str, int]]:
        """Per label with executions, in label order: how many, how many succeeded, how many failed."""
        ex, counts = self.executions, {}
        for i, name in enumerate(self.label_names):
            mine = ex.label == i
            if mine.any():
                total, success = int(mine.sum()), int((mine & ex.success).sum())
                counts[name] = {"executions": total, "success": success, "failure": total - success}
        return counts

    def episode(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """Episode ``index``'s (T, F) samples and (T,) labels, in time order."""
        mask = self.episodes == index
        if not mask.any():
            raise DatasetError(f"{self.path}: no episode {index}; episodes 0 to {self.episodes.max()}")
        return self.features[mask], self.labels[mask]

    def trajectory(self, execution: int) -> np.ndarray:
        """The (T, F) samples of one execution."""
        ex = self.executions
        return self.features[ex.start[execution] : ex.stop[execution]]

    def of_label(self, label: str) -> np.ndarray:
        """Indices of the executions labelled ``label``."""
        names = self.label_names
        if label not in names:
            raise DatasetError(f"unknown label {label!r}; labels: {', '.join(names)}")
        return np.flatnonzero(self.executions.label == names.index(label))


class Demos(NamedTuple):
    """Demonstrations: each one's (T_i, F) features and sim times, and the true segments kept aside."""

    trajectories: list[np.ndarray]
    t_ns: list[np.ndarray]
    segments: list[list[Segment]]
    manifest: dict[str, Any]


def write_shard(path: Path, episodes: list[tuple[int, Episode]], first_execution: int) -> dict[str, Any]:
    """Write ``(index, episode)`` pairs as one shard; executions are numbered from ``first_execution``.

    Returns the shard's entry of the manifest (file, episodes, samples, executions).
    """
    arrays: dict[str, list[np.ndarray]] = {k: [] for k in _SAMPLE_FIELDS}
    rows: dict[str, list] = {k: [] for k in _EXEC_FIELDS}
    rts: list[tuple[str, ...] | None] = []
    offset, number = 0, first_execution
    for index, episode in episodes:
        samples = len(episode.labels)
        execution = np.full(samples, -1, dtype=np.int32)
        failed = False
        for ex in episode.executions:
            execution[ex.start : ex.stop] = number
            values = (index, ex.label, ex.action, offset + ex.start, offset + ex.stop, ex.success, ex.reason)
            for key, value in zip(_EXEC_FIELDS, (*values, ex.fault, failed), strict=True):
                rows[key].append(value)
            failed |= not ex.success
            rts.append(ex.rts)
            number += 1
        arrays["features"].append(episode.features)
        arrays["label"].append(episode.labels)
        arrays["episode"].append(np.full(samples, index, dtype=np.int32))
        arrays["t_ns"].append(episode.t_ns)
        arrays["execution"].append(execution)
        offset += samples
    out = {key: np.concatenate(parts) for key, parts in arrays.items()}
    out.update(_execution_arrays(rows))
    if all(r is not None for r in rts):  # (a shard of no executions too: its empty arrays say RTs ran)
        out["exec_rt"] = np.asarray([bool(r) for r in rts], dtype=bool)
        out["exec_rts"] = np.asarray([",".join(r) for r in rts], dtype=str)
    np.savez_compressed(path, **out)
    return {
        "file": path.name,
        "episodes": [index for index, _ in episodes],
        "samples": offset,
        "executions": number - first_execution,
    }


def _execution_arrays(rows: dict[str, list]) -> dict[str, np.ndarray]:
    labels = label_map()
    return {
        "exec_episode": np.asarray(rows["episode"], dtype=np.int32),
        "exec_label": np.asarray([labels.index(x) for x in rows["label"]], dtype=np.int8),
        "exec_action": np.asarray(rows["action"], dtype=np.int16),
        "exec_start": np.asarray(rows["start"], dtype=np.int64),
        "exec_stop": np.asarray(rows["stop"], dtype=np.int64),
        "exec_success": np.asarray(rows["success"], dtype=bool),
        "exec_reason": np.asarray(rows["reason"], dtype=str),
        "exec_fault": np.asarray([FAILURE_KINDS.index(f) if f else -1 for f in rows["fault"]], dtype=np.int8),
        "exec_after_failure": np.asarray(rows["after_failure"], dtype=bool),
    }


def write_manifest(out: Path, manifest: dict[str, Any]) -> Path:
    path = out / MANIFEST
    path.write_text(json.dumps(manifest, indent=1) + "\n")
    return path


def read_manifest(path: Path, kind: str) -> dict[str, Any]:
    """The manifest of dataset directory ``path``, checked to be ours, of this version and of ``kind``."""
    file = Path(path) / MANIFEST
    if not file.is_file():
        raise DatasetError(
            f"{path} is not a dataset: it has no {MANIFEST} (make one with rtamp detector collect)"
        )
    try:
        manifest = json.loads(file.read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise DatasetError(f"{file}: cannot be read: {error}") from None
    if manifest.get("format") != FORMAT or manifest.get("version") != VERSION:
        got = f"{manifest.get('format')!r} version {manifest.get('version')!r}"
        raise DatasetError(f"{file}: is {got}; this code reads {FORMAT!r} version {VERSION}")
    if manifest.get("kind") != kind:
        raise DatasetError(f"{file}: holds {manifest.get('kind')!r} data, not {kind!r}")
    return manifest


def load_dataset(path: Path) -> Dataset:
    """Read a dataset written by the collector; an error names the file and what does not match."""
    path = Path(path)
    manifest = read_manifest(path, "random")
    parts: dict[str, list[np.ndarray]] = {}
    offset = 0
    for shard in manifest["shards"]:
        data = _open_shard(path / shard["file"], shard, len(manifest["features"]))
        for key, value in data.items():
            if key in ("exec_start", "exec_stop"):
                value = value + offset
            parts.setdefault(key, []).append(value)
        offset += shard["samples"]
    if not parts:
        raise DatasetError(f"{path}: the manifest lists no shards")
    complete = {key: values for key, values in parts.items() if len(values) == len(manifest["shards"])}
    cat = {key: np.concatenate(values) for key, values in complete.items()}
    columns = {name: cat.get(f"exec_{name}") for name in Executions._fields}
    executions = Executions(
        **{k: v.astype(np.int64) if v is not None and v.dtype.kind == "i" else v for k, v in columns.items()}
    )
    return Dataset(
        path=path,
        manifest=manifest,
        features=cat["features"],
        labels=cat["label"].astype(np.int64),
        episodes=cat["episode"].astype(np.int64),
        t_ns=cat["t_ns"],
        executions=executions,
    )


def load_datasets(paths: Sequence[Path]) -> Dataset:
    """The episodes of one or several dataset directories as one dataset, in the order given: a model
    can train on a collection and on one collected later (say, of the rarer faults: ``collect --fault``).

    Episodes are numbered on from the previous directory's (in the arrays and the manifest's
    ``episodes``); the manifest keeps the shared keys and lists the directories under ``sources``.
    Directories given twice, or whose robot, rate, features, labels or fault kinds differ, are refused.
    """
    if not paths:
        raise DatasetError("no dataset directories given")
    resolved = [Path(p).resolve() for p in paths]
    twice = sorted({str(p) for p in resolved if resolved.count(p) > 1})
    if twice:
        raise DatasetError(f"dataset {', '.join(twice)} is given more than once")
    datasets = [load_dataset(Path(p)) for p in paths]
    return datasets[0] if len(datasets) == 1 else _merge(datasets)


def _merge(datasets: list[Dataset]) -> Dataset:
    first = datasets[0]
    for other in datasets[1:]:
        differs = [key for key in _SAME if other.manifest.get(key) != first.manifest.get(key)]
        if differs:
            raise DatasetError(
                f"{other.path} and {first.path} differ in their {', '.join(differs)}: "
                "collected for another robot or by other code, they cannot be trained on together"
            )
    sample_offsets = np.cumsum([0, *(len(d.features) for d in datasets[:-1])])
    episode_offsets = np.cumsum([0, *(int(d.episodes.max()) + 1 for d in datasets[:-1])])
    columns: dict[str, np.ndarray | None] = {}
    for name in Executions._fields:
        values = [getattr(d.executions, name) for d in datasets]
        if name in ("start", "stop"):
            values = [v + o for v, o in zip(values, sample_offsets, strict=True)]
        elif name == "episode":
            values = [v + o for v, o in zip(values, episode_offsets, strict=True)]
        columns[name] = None if any(v is None for v in values) else np.concatenate(values)
    manifest = {key: first.manifest[key] for key in ("format", "version", *_SAME) if key in first.manifest}
    manifest["sources"] = [source for d in datasets for source in d.sources]
    manifest["episodes"] = [
        {**entry, "index": entry["index"] + int(offset)}
        for d, offset in zip(datasets, episode_offsets, strict=True)
        for entry in d.manifest.get("episodes", [])
    ]
    return Dataset(
        path=first.path,
        manifest=manifest,
        features=np.concatenate([d.features for d in datasets]),
        labels=np.concatenate([d.labels for d in datasets]),
        episodes=np.concatenate([d.episodes + o for d, o in zip(datasets, episode_offsets, strict=True)]),
        t_ns=np.concatenate([d.t_ns for d in datasets]),
        executions=Executions(**columns),
    )


def _open_shard(file: Path, entry: dict[str, Any], n_features: int) -> dict[str, np.ndarray]:
    if not file.is_file():
        raise DatasetError(f"{file}: listed in the manifest but missing")
    with np.load(file, allow_pickle=False) as npz:
        data = {key: npz[key] for key in npz.files}
    missing = [key for key in (*_SAMPLE_FIELDS, *(f"exec_{k}" for k in _EXEC_FIELDS)) if key not in data]
    if missing:
        raise DatasetError(f"{file}: lacks the arrays {', '.join(missing)} (a damaged or foreign shard)")
    features = data.get("features")
    if features is None or features.ndim != 2 or features.shape[1] != n_features:
        shape = None if features is None else features.shape
        raise DatasetError(f"{file}: features have shape {shape}; the manifest names {n_features} features")
    if len(features) != entry["samples"]:
        raise DatasetError(f"{file}: holds {len(features)} samples; the manifest says {entry['samples']}")
    if len(data["exec_label"]) != entry["executions"]:
        raise DatasetError(
            f"{file}: holds {len(data['exec_label'])} executions; the manifest says {entry['executions']}"
        )
    return data


def write_demos(out: Path, demos: list[Episode], manifest: dict[str, Any]) -> dict[str, Any]:
    """Write demonstrations: their samples without labels, the true segments into the manifest."""
    names = label_map().labels
    features = np.concatenate([d.features for d in demos])
    demo = np.concatenate([np.full(len(d.labels), i, dtype=np.int32) for i, d in enumerate(demos)])
    np.savez_compressed(
        out / DEMOS_FILE, features=features, demo=demo, t_ns=np.concatenate([d.t_ns for d in demos])
    )
    manifest["demos"] = [
        {**d.meta, "samples": len(d.labels), "segments": [list(s) for s in _segments(d.labels, names)]}
        for d in demos
    ]
    write_manifest(out, manifest)
    return manifest


def _segments(labels: np.ndarray, names: tuple[str, ...]) -> list[Segment]:
    """Runs of equal labels as (label, start, stop)."""
    edges = np.flatnonzero(np.diff(labels)) + 1
    starts, stops = np.concatenate([[0], edges]), np.concatenate([edges, [len(labels)]])
    return [Segment(names[labels[a]], int(a), int(b)) for a, b in zip(starts, stops, strict=True)]


def load_demos(path: Path) -> Demos:
    """Read demonstrations written by ``rtamp detector demos``."""
    path = Path(path)
    manifest = read_manifest(path, "demos")
    file = path / DEMOS_FILE
    if not file.is_file():
        raise DatasetError(f"{file}: listed in the manifest but missing")
    with np.load(file, allow_pickle=False) as npz:
        features, demo, t_ns = npz["features"], npz["demo"], npz["t_ns"]
    if features.shape[1:] != (len(manifest["features"]),):
        raise DatasetError(
            f"{file}: features have shape {features.shape}; the manifest names {len(manifest['features'])}"
        )
    trajectories = [features[demo == i] for i in range(len(manifest["demos"]))]
    for i, (entry, trajectory) in enumerate(zip(manifest["demos"], trajectories, strict=True)):
        if len(trajectory) != entry["samples"]:
            raise DatasetError(
                f"{file}: demo {i} has {len(trajectory)} samples; the manifest says {entry['samples']}"
            )
    segments = [[Segment(*s) for s in entry["segments"]] for entry in manifest["demos"]]
    return Demos(trajectories, [t_ns[demo == i] for i in range(len(trajectories))], segments, manifest)
