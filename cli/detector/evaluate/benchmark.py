"""The benchmark of ``rtamp detector eval``: every method's verdicts on held-out executions, and the rest.

Held-out executions are a dataset collected with another seed than the training data's (model.json
names it). Each execution is judged at its end on the window the service judges there
(:func:`services.detector.examples.execution_end_windows`). The methods (issue 8, "Evaluation"):

==========================  =====================================================================
method                      failure probability of an execution of label L
==========================  =====================================================================
``pretrained``              ``detect.pt`` (Reptile, no fine-tuning)
``finetuned``               ``detect-L.pt`` (fine-tuned from the demonstrations: the seed's way)
``finetuned_executions``    ``detect-L-executions.pt`` (fine-tuned from labelled executions)
``scratch``                 ``scratch-L.pt`` (the same architecture from random weights, same data)
``baseline``                effect checks fitted on the training data's successes (:mod:`~services.
                            detector.baseline`), from the execution's first and last sample
``rt_monitors``             1 if a shipped RT's monitor triggered during it (the collector's ``exec_rt``)
==========================  =====================================================================

A method that lacks what it needs for a label (no file, no training data) is reported with the reason
instead of numbers; nothing falls back silently to another model.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from cli.detector.collect.store import Dataset, load_dataset, load_datasets, load_demos
from services.detector.baseline import CHECKS, Baseline
from services.detector.bundle import PRETRAINED_FILE, Bundle, model_file, read_bundle_manifest
from services.detector.config import DETECT_LABELS
from services.detector.errors import CheckpointError, DatasetError, DetectorError
from services.detector.examples import EndWindows, execution_end_windows
from services.detector.labels import IDLE
from services.detector.metrics import binary_metrics
from services.detector.models import probabilities

__all__ = [
    "F1_TARGET",
    "INFERENCE_TARGET_MS",
    "METHODS",
    "STAGES",
    "Judged",
    "baseline_verdicts",
    "check_held_out",
    "model_verdicts",
    "rt_verdicts",
    "score",
    "segmentation",
    "targets",
    "training_data",
]

MODELS = ("pretrained", "finetuned", "finetuned_executions", "scratch")
"""The methods that are model files of the bundle."""
METHODS = (*MODELS, "baseline", "rt_monitors")
STAGES = (*METHODS, "segmentation", "lfd", "inference")
"""What :func:`evaluate` reports to ``on_stage``, in order."""
SOURCES = {"finetuned": "demos", "finetuned_executions": "executions", "scratch": "scratch"}
F1_TARGET = 0.9
INFERENCE_TARGET_MS = 2.0
FAILURE = DETECT_LABELS.index("failure")


class Judged(NamedTuple):
    """One method's failure probability per held-out execution (NaN where it did not judge), what judged
    each label (a model version, or a description), and why a label was not judged."""

    p_failure: np.ndarray
    judge: dict[str, str]
    missing: dict[str, str]


def training_data(info: dict[str, Any]) -> dict[str, Any]:
    """What model.json says of the random executions the model was trained on (``paths``, ``seeds``;
    a model.json from before training took several datasets names one ``path`` and ``seed``)."""
    data = dict((info.get("data") or {}).get("random", {}))
    if "path" in data:
        data["paths"], data["seeds"] = [data.pop("path")], [data.pop("seed", None)]
    return data


def check_held_out(info: dict[str, Any], seed: int, where: str) -> None:
    """Refuse held-out data of a training dataset's seed: the same seed is the same episodes."""
    if seed in training_data(info).get("seeds", []):
        raise DatasetError(
            f"{where} has seed {seed}, a seed of the data the model was trained on (model.json): "
            "held-out executions need another seed (--seed)"
        )


def labels_of(data: Dataset) -> list[str]:
    """The labels of the held-out executions, in label order."""
    present = set(np.unique(data.executions.label).tolist())
    return [name for i, name in enumerate(data.label_names) if i in present and name != IDLE]


def model_verdicts(bundle: Bundle, method: str, ends: EndWindows, label_names: tuple[str, ...]) -> Judged:
    """A Detect Model method's failure probabilities on the executions' end windows: the pre-trained
    model for every label, or the label's own file for a fine-tuned / scratch method."""
    p = np.full(len(ends.label), np.nan)
    judge, missing = {}, {}
    for index in np.unique(ends.label):
        label, mine = label_names[index], ends.label == index
        if label == IDLE:
            continue
        if method == "pretrained":
            model, version = bundle.pretrained, bundle.checkpoints[PRETRAINED_FILE].version
        else:
            source = SOURCES[method]
            model = bundle.tuned[source].get(label)
            if model is None:
                missing[label] = f"no {model_file(label, source)} in {bundle.path}"
                continue
            version = bundle.checkpoints[model_file(label, source)].version
        p[mine] = probabilities(model, ends.x[mine])[:, FAILURE]
        judge[label] = version
    return Judged(p, judge, missing)


def _objects(data: Dataset) -> list[str]:
    """The object each execution's episode works with (its feature context)."""
    context = {entry["index"]: entry["context"]["object"] for entry in data.manifest["episodes"]}
    return [context[int(e)] for e in data.executions.episode]


def _ends(data: Dataset) -> tuple[np.ndarray, np.ndarray, list[str]]:
    ex = data.executions
    return data.features[ex.start], data.features[ex.stop - 1], [data.label_names[i] for i in ex.label]


def fit_baseline(train: Dataset) -> Baseline:
    """The baseline's thresholds from the training data's successful executions."""
    start, end, labels = _ends(train)
    return Baseline(train.feature_names).fit(start, end, labels, _objects(train), train.executions.success)


def baseline_verdicts(baseline: Baseline, data: Dataset) -> Judged:
    start, end, labels = _ends(data)
    objects = np.asarray(_objects(data))
    labels = np.asarray(labels)
    p = np.full(len(labels), np.nan)
    judge, missing = {}, {}
    for label in labels_of(data):
        if (label, "") not in baseline.fitted:
            missing[label] = f"no successful {label} execution in the training data to fit its checks"
            continue
        for obj in sorted(set(objects[labels == label].tolist())):
            mine = (labels == label) & (objects == obj)
            p[mine] = baseline.p_failure(label, obj, start[mine], end[mine])
        judge[label] = "checks " + ", ".join(c.name for c in CHECKS[label])
    return Judged(p, judge, missing)


def rt_verdicts(data: Dataset) -> Judged:
    """1 where a shipped RT's monitor triggered during the execution; refused on data without it."""
    ex = data.executions
    if ex.rt is None:
        raise DatasetError(
            f"{data.path}: has no exec_rt array (collected before the collector ran the RT monitors); "
            "collect the held-out data again to evaluate rt_monitors"
        )
    library = ", ".join(data.manifest.get("rt_library", []))
    return Judged(ex.rt.astype(float), dict.fromkeys(labels_of(data), f"RTs {library}"), {})


def score(judged: dict[str, Judged], data: Dataset) -> dict[str, dict[str, Any]]:
    """Per method and label (and ``all`` over the labels it judged): the binary metrics, or the reason
    it was not measured; failure is the positive class."""
    failed = ~data.executions.success.astype(bool)
    out: dict[str, dict[str, Any]] = {}
    for method, verdicts in judged.items():
        rows: dict[str, Any] = {}
        for label in labels_of(data):
            if label in verdicts.missing:
                rows[label] = {"not_measured": verdicts.missing[label]}
                continue
            mine = data.executions.label == data.label_names.index(label)
            rows[label] = {
                **binary_metrics(failed[mine], verdicts.p_failure[mine]),
                "judge": verdicts.judge[label],
            }
        judged_any = ~np.isnan(verdicts.p_failure)
        if judged_any.any():
            rows["all"] = binary_metrics(failed[judged_any], verdicts.p_failure[judged_any])
        out[method] = rows
    return out


def segmentation(bundle: Bundle, demos_dir: Path, stride: int) -> dict[str, Any]:
    """The Action Model's segmentation of the demonstrations against their true segments (per-sample
    accuracy, whether each sequence matches), or why it was not measured."""
    from services.detector.examples import demo_examples

    try:
        action, labels = bundle.segmenter()
    except CheckpointError as error:
        return {"not_measured": str(error)}
    if not (Path(demos_dir) / "manifest.json").is_file():
        return {"not_measured": f"{demos_dir}: no demonstrations (rtamp detector demos --out {demos_dir})"}
    demos = load_demos(demos_dir)
    found = demo_examples(action, demos, labels, action.config.window, stride, state=bundle.features)
    return {**found.segmentation, "demos": len(demos.trajectories), "path": str(demos_dir)}


def lfd(bundle: Bundle, demos_dir: Path, trials: int, seed: int) -> dict[str, Any]:
    """The success rate of the plan of DMP-controlled actions learned from the demonstrations over
    ``trials`` new placements, or why it was not measured. The demonstrations are segmented by the
    Action Model (the seed's pipeline); when nothing can be learned from that segmentation, the DMPs are
    learned from the true segments instead, and the result says so (``segments``: ``true``)."""
    if trials < 1:
        return {"not_measured": "--lfd-trials 0"}
    if bundle.action is None or not (Path(demos_dir) / "manifest.json").is_file():
        return {"not_measured": f"needs action.pt in {bundle.path} and demonstrations in {demos_dir}"}
    from cli.lfd.trials import lfd_success_rate
    from services.detector.lfd import learn_demos

    demos = load_demos(demos_dir)
    out: dict[str, Any] = {}
    for kind, segmented_by in (("model", bundle), ("true", None)):
        try:
            learned = learn_demos(demos, segmented_by)
            break
        except DetectorError as error:
            out[f"{kind}_segments_error"] = str(error)
    else:
        return {"not_measured": "nothing learned from the demonstrations", **out}
    rate = lfd_success_rate(learned, trials, seed)
    return {
        "segments": kind,
        "sequence": list(learned.sequence),
        "trials": rate.n,
        "successes": rate.successes,
        "rate": rate.rate,
        "plan_ends": [t.plan_end for t in rate.trials],
        **out,
    }


def _target(name: str, ok: bool | None, detail: str) -> dict[str, str]:
    status = "not measured" if ok is None else "PASS" if ok else "FAIL"
    return {"target": name, "status": status, "detail": detail}


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}"


TARGETED = {
    "finetuned": "fine-tuned from the demonstrations",
    "finetuned_executions": "fine-tuned from labelled executions",
}
"""The fine-tuned methods the F1 targets judge, each on every action in the data: a label it has no file
for (the demonstrations show pick and place only) is ``not measured``."""


def targets(metrics: dict[str, dict[str, Any]], labels: list[str], inference_ms: float | None) -> list[dict]:
    """Each fine-tuned method's F1 >= 0.9 and above the baseline's on every action (a tie at 1 passes),
    and inference <= 2 ms per window."""
    out = []
    for method, what in TARGETED.items():
        for label in labels:
            mine, base = metrics[method][label].get("f1"), metrics["baseline"][label].get("f1")
            name = f"{method} ({what})"
            out.append(
                _target(
                    f"{name} F1 >= {F1_TARGET} on {label}",
                    None if mine is None else mine >= F1_TARGET,
                    f"F1 {_fmt(mine)}",
                )
            )
            out.append(_above(f"{name} F1 above the baseline's on {label}", mine, base))
    ok = None if inference_ms is None else inference_ms <= INFERENCE_TARGET_MS
    out.append(_target(f"inference <= {INFERENCE_TARGET_MS} ms per window", ok, f"{_fmt(inference_ms)} ms"))
    return out


def _above(name: str, mine: float | None, base: float | None) -> dict[str, str]:
    """Strictly above, except where the baseline is perfect: nothing is above 1, so matching it passes
    (and says so)."""
    if mine is None or base is None:
        return _target(name, None, f"{_fmt(mine)} vs {_fmt(base)}")
    if mine == base == 1.0:
        return _target(name, True, "both 1.000: tied at the ceiling")
    return _target(name, mine > base, f"{_fmt(mine)} vs {_fmt(base)}")


def load_training(info: dict[str, Any]) -> Dataset | str:
    """The training data model.json names, or why it cannot be read (the baseline then is not fitted)."""
    paths = training_data(info).get("paths")
    if not paths:
        return "model.json names no training data"
    try:
        return load_datasets([Path(p) for p in paths])
    except DatasetError as error:
        return f"the training data cannot be read: {error}"


def model_info(bundle: Bundle, info: dict[str, Any]) -> dict[str, Any]:
    return {"path": str(bundle.path), "versions": info.get("versions", {}), "preset": info.get("preset", {})}


def held_out(
    info: dict[str, Any], directory: Path, episodes: int, seed: int, on_episode: Callable[[Any], None] | None
) -> Dataset:
    """The held-out dataset in ``directory``, collected there first (``episodes`` of ``seed``) when it
    holds none; either way its seed must differ from the training data's."""
    from cli.detector.collect.collector import collect, prepare_out
    from cli.detector.collect.config import CollectConfig

    if (Path(directory) / "manifest.json").is_file():
        data = load_dataset(directory)
        check_held_out(info, data.manifest["config"]["seed"], str(directory))
        return data
    check_held_out(info, seed, "--seed")
    config = CollectConfig(episodes=episodes, seed=seed)
    collect(config, prepare_out(directory, force=False), on_episode=on_episode)
    return load_dataset(directory)


def _data_summary(data: Dataset, info: dict[str, Any]) -> dict[str, Any]:
    ex = data.executions
    by_label = {
        label: {"executions": n["executions"], "failures": n["failure"]}
        for label, n in data.label_counts().items()
        if label != IDLE
    }
    test = {
        "path": str(data.path),
        "seed": data.manifest["config"]["seed"],
        "episodes": len(np.unique(data.episodes)),
        "executions": len(ex),
        "failures": int((~ex.success).sum()),
        "by_label": by_label,
    }
    return {"test": test, "train": training_data(info)}


def evaluate(
    bundle: Bundle,
    data: Dataset,
    *,
    demos: Path,
    lfd_trials: int = 3,
    lfd_seed: int = 1,
    on_stage: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Every measure of the benchmark on held-out ``data`` (module docstring); the JSON object."""
    from services.detector.timing import inference_time

    stage = on_stage or (lambda _: None)
    info = read_bundle_manifest(bundle.path)
    if bundle.features != data.feature_names:
        raise DatasetError(
            f"{data.path}: its {len(data.feature_names)} features are not the {len(bundle.features)} the "
            f"models in {bundle.path} read (collected by other code?)"
        )
    ends = execution_end_windows(data, bundle.pretrained.config.window)
    judged: dict[str, Judged] = {}
    for method in MODELS:
        stage(method)
        judged[method] = model_verdicts(bundle, method, ends, data.label_names)
    stage("baseline")
    train = load_training(info)
    notes: dict[str, str] = {}
    if isinstance(train, str):
        notes["baseline"] = train
        judged["baseline"] = Judged(
            np.full(len(data.executions), np.nan), {}, dict.fromkeys(labels_of(data), train)
        )
        thresholds: dict[str, Any] = {}
    else:
        baseline = fit_baseline(train)
        judged["baseline"] = baseline_verdicts(baseline, data)
        thresholds = baseline.describe()
    stage("rt_monitors")
    judged["rt_monitors"] = rt_verdicts(data)
    metrics = score(judged, data)
    labels = labels_of(data)
    stage("segmentation")
    stride = int((info.get("preset") or {}).get("window_stride", 10))
    seg = segmentation(bundle, demos, stride)
    stage("lfd")
    learned = lfd(bundle, demos, lfd_trials, lfd_seed)
    stage("inference")
    timing = inference_time(bundle.pretrained)
    return {
        "f1": {m: {label: metrics[m][label].get("f1") for label in labels} for m in METHODS},
        "metrics": metrics,
        "segmentation": seg,
        "lfd": learned,
        "inference_ms": round(timing.model_ms, 4),
        "inference": {k: round(v, 4) if isinstance(v, float) else v for k, v in timing._asdict().items()},
        "targets": targets(metrics, labels, timing.model_ms),
        "data": _data_summary(data, info),
        "model": model_info(bundle, info),
        "baseline": {"thresholds": thresholds, **notes},
    }
