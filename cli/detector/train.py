"""``rtamp detector train``: a dataset and demonstrations in, a model directory out
(:func:`services.detector.pipeline.train_bundle`; the layout is :mod:`services.detector.bundle`).

``--quick`` is the fresh clone's way to a model in minutes: the ``smoke`` preset, and a small dataset
and demonstrations collected first where ``--data`` / ``--demos`` hold none. Without it a missing
dataset is refused, naming the command that makes one. The data is read and checked
(``pipeline.check_inputs``) before ``--out`` is touched, so ``--force`` does not delete a model for
data it then cannot train from.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer

from cli.console import Table, out, progress, refuse
from cli.detector.collect import DEFAULT_DATA, DEFAULT_DEMOS
from cli.options import writable_dir
from services.detector.paths import MODEL_DIR

__all__ = ["QUICK_DEMOS", "QUICK_EPISODES", "train"]

QUICK_EPISODES, QUICK_DEMOS = 30, 5
"""What ``--quick`` collects where there is no data: random executions and demonstrations."""
STAGE_TITLES = {
    "action": "Action Model",
    "reptile": "Reptile pre-training",
    "demos": "fine-tuning (demos)",
    "executions": "fine-tuning (executions)",
    "scratch": "from scratch",
}


def _has_data(directory: Path) -> bool:
    return (directory / "manifest.json").is_file()


def _collect_missing(data: Path, demos: Path, seed: int) -> None:
    """``--quick``: a small dataset and demonstrations where there are none (the collect commands)."""
    from cli.detector import collect
    from cli.detector import demos as record

    if not _has_data(data):
        collect(episodes=QUICK_EPISODES, seed=seed, out_dir=data, failure_rate=0.5, workers=1, force=False)
    if not _has_data(demos):
        record(n=QUICK_DEMOS, seed=seed, out_dir=demos, force=False)


def _refuse_missing(data: list[Path], demos: Path) -> None:
    for directory, command in (*((d, "collect") for d in data), (demos, "demos")):
        if not _has_data(directory):
            raise refuse(
                f"{directory}: no dataset there; make one with `rtamp detector {command} --out {directory}` "
                "(or pass --quick to collect a small one first)"
            )


def _table(info: dict[str, Any], directory: Path) -> Table:
    table = Table(
        "file", "version", "windows", "loss", "train acc.", title=str(directory), title_justify="left"
    )
    for file, version in info["versions"].items():
        entry = info["files"].get(file, {})
        metrics = entry.get("metrics", {})
        shown = [f"{metrics[k]:.3f}" if k in metrics else "-" for k in ("loss", "train_accuracy")]
        table.add_row(file, version, str(entry.get("windows", "")), *shown)
    return table


def _with_bars(run: Callable[[Callable[[Any], None]], dict[str, Any]]) -> dict[str, Any]:
    """``run(progress)`` with a bar per training stage, each added as the stage reports first."""
    with progress("{task.fields[loss]}") as bar:
        tasks: dict[str, Any] = {}

        def show(p: Any) -> None:
            if p.stage not in tasks:
                tasks[p.stage] = bar.add_task(STAGE_TITLES[p.stage], total=p.total, loss="")
            bar.update(tasks[p.stage], completed=p.step, total=p.total, loss=f"loss {p.loss:.4f}")

        return run(show)


def train(
    data: Annotated[
        list[Path] | None,
        typer.Option(
            help="the random executions (rtamp detector collect; default runs/detector/data/random); "
            "repeat to train on several"
        ),
    ] = None,
    demos: Annotated[Path, typer.Option(help="the demonstrations (rtamp detector demos)")] = DEFAULT_DEMOS,
    out_dir: Annotated[
        Path, typer.Option("--out", callback=writable_dir, help="model directory to write")
    ] = MODEL_DIR,
    seed: Annotated[int, typer.Option(min=0, help="seeds every loop (and what --quick collects)")] = 0,
    paper: Annotated[bool, typer.Option(help="the paper's counts (preset paper: hours on a CPU)")] = False,
    quick: Annotated[
        bool, typer.Option(help="a small model in minutes (preset smoke), collecting data first if none")
    ] = False,
    resume: Annotated[bool, typer.Option(help="continue the run in --out from its checkpoints")] = False,
    force: Annotated[bool, typer.Option(help="replace the model directory in --out")] = False,
) -> None:
    """Train the detector: Action Model, Reptile-pre-trained Detect Model, its fine-tunings per action
    (from the demonstrations and from the labelled executions), the same model from scratch per action.

    The default preset is quick; --paper restores the seed's counts. model.json, written last, says what
    made the models: preset, seed, data, per-file metrics, segmentation accuracy, time per stage.
    """
    from cli.detector.collect.store import load_datasets, load_demos
    from common.errors import RtampError
    from services.detector.pipeline import check_inputs, prepare_model_dir, train_bundle

    data = data or [DEFAULT_DATA]
    if paper and quick:
        raise refuse("--paper and --quick pick different presets: choose one")
    if quick and len(data) > 1:
        raise refuse("--quick collects one small dataset: give one --data")
    if not quick:
        _refuse_missing(data, demos)
    try:
        if quick:
            _collect_missing(data[0], demos, seed)
        dataset, demonstrations = load_datasets(data), load_demos(demos)
        check_inputs(dataset, demonstrations)
        directory = prepare_model_dir(out_dir, resume=resume, force=force)
    except RtampError as error:
        raise refuse(str(error)) from None
    name = "paper" if paper else "smoke" if quick else "quick"
    try:
        info = _with_bars(
            lambda show: train_bundle(
                dataset,
                demonstrations,
                directory,
                name,
                seed=seed,
                resume=resume,
                progress=show,
                demos_path=demos,
            )
        )
    except RtampError as error:
        raise refuse(str(error)) from None
    out.print(_table(info, directory))
    segmentation, timing = info["segmentation"], info["timing"]
    out.print(
        f"preset {name}, seed {seed}; segmentation of the {len(segmentation['per_demo'])} demonstrations: "
        f"{segmentation['accuracy']:.1%} of samples right, the action sequence of "
        f"{segmentation['actions_matched']} found; {timing['total_s']:.0f} s -> {directory}"
    )
