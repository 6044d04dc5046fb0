"""``rtamp detector``: the learned failure detector's data (and, with its models, training and evaluation).

``collect`` runs random executions in the twin (the services connected in one process, no stack
needed) and writes a labelled dataset; ``demos`` records pick-and-place demonstrations without labels.
Exit status: 0 done, 2 an option refused (or ``--out`` holds something it will not replace).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from cli.console import Table, out, progress, refuse
from cli.detector.collect import DEFAULT_DATA, DEFAULT_DEMOS
from cli.detector.evaluate.command import evaluate
from cli.detector.train import train
from cli.options import writable_dir

__all__ = ["detector_app", "register"]

detector_app = typer.Typer(
    help="The learned failure detector: its data (collect, demos), its models.", no_args_is_help=True
)


def _size_mb(directory: Path) -> float:
    return sum(f.stat().st_size for f in directory.iterdir() if f.is_file()) / 1e6


@detector_app.command("collect")
def collect(
    episodes: Annotated[int, typer.Option(min=1, help="random executions to run")] = 200,
    seed: Annotated[int, typer.Option(min=0, help="the dataset's seed: the same seed, the same data")] = 0,
    out_dir: Annotated[
        Path, typer.Option("--out", callback=writable_dir, help="dataset directory")
    ] = DEFAULT_DATA,
    failure_rate: Annotated[
        float, typer.Option(min=0.0, max=1.0, help="chance that an episode gets an injected fault")
    ] = 0.5,
    fault: Annotated[
        list[str] | None,
        typer.Option(help="a kind of fault to inject (repeat for several; default: every kind)"),
    ] = None,
    workers: Annotated[int, typer.Option(min=1, help="processes running episodes side by side")] = 1,
    force: Annotated[bool, typer.Option(help="replace a dataset already in --out")] = False,
) -> None:
    """Random executions in the twin, labelled, judged by its ground truth, stored as npz shards.

    Each sample is labelled with the action the executor ran; each action's success comes from the
    twin's privileged state. The same seed gives the same dataset, whatever --workers.
    """
    from cli.detector.collect.collector import collect as run_collect
    from cli.detector.collect.collector import prepare_out
    from cli.detector.collect.config import CollectConfig
    from common.errors import RtampError

    try:
        kinds = {"faults": tuple(fault)} if fault else {}
        config = CollectConfig(episodes=episodes, seed=seed, failure_rate=failure_rate, **kinds)
        directory = prepare_out(out_dir, force=force)
    except RtampError as error:
        raise refuse(str(error)) from None
    failed = 0
    with progress("{task.fields[note]}") as bar:
        task = bar.add_task("episodes", total=episodes, note="")

        def show(summary: Any) -> None:
            nonlocal failed
            failed += summary.failed
            fault = f", {summary.fault}" if summary.fault else ""
            note = f"last: {summary.scene}{fault}; {failed} failed executions so far"
            bar.update(task, advance=1, note=note)

        manifest = run_collect(config, directory, workers=workers, on_episode=show)
    _collect_tables(manifest)
    counts = manifest["counts"]
    out.print(
        f"{counts['episodes']} episodes, {counts['samples']} samples ({counts['samples'] / 6000:.1f} min at "
        f"100 Hz), {counts['executions']} executions, {_size_mb(directory):.1f} MB, "
        f"{manifest['timing']['wall_s']:.0f} s wall -> {directory}"
    )


def _collect_tables(manifest: dict[str, Any]) -> None:
    counts = manifest["counts"]
    labels = Table(
        "label", "samples", "executions", "success", "failure", title="actions", title_justify="left"
    )
    for label, row in counts["by_label"].items():
        samples = counts["samples_by_label"][label]
        labels.add_row(label, str(samples), str(row["executions"]), str(row["success"]), str(row["failure"]))
    labels.add_row("idle", str(counts["samples_by_label"]["idle"]), "-", "-", "-")
    out.print(labels)
    faults = Table("fault", "aimed", "really failed", title="injected faults", title_justify="left")
    for kind, row in counts["by_fault"].items():
        faults.add_row(kind, str(row["aimed"]), str(row["failed"]))
    out.print(faults)


@detector_app.command("demos")
def demos(
    n: Annotated[int, typer.Option("--n", min=1, help="demonstrations to record")] = 5,
    seed: Annotated[int, typer.Option(min=0, help="their seed")] = 0,
    out_dir: Annotated[
        Path, typer.Option("--out", callback=writable_dir, help="demonstrations directory")
    ] = DEFAULT_DEMOS,
    force: Annotated[bool, typer.Option(help="replace demonstrations already in --out")] = False,
) -> None:
    """Pick-and-place demonstrations with varied poses and speeds, stored without labels.

    The true segments are kept aside in the manifest, for judging a segmentation.
    """
    from cli.detector.collect.collector import prepare_out
    from cli.detector.collect.config import DemoConfig
    from cli.detector.collect.demos import record_demos
    from common.errors import RtampError

    try:
        config = DemoConfig(n=n, seed=seed)
        directory = prepare_out(out_dir, force=force)
    except RtampError as error:
        raise refuse(str(error)) from None
    with progress("{task.fields[note]}") as bar:
        task = bar.add_task("demonstrations", total=n, note="")
        manifest = record_demos(config, directory, on_demo=lambda i, _: bar.update(task, advance=1))
    table = Table("demo", "samples", "speed factors", "segments (true, kept aside)", title_justify="left")
    for entry in manifest["demos"]:
        speeds = ", ".join(f"{f:.2f}" for f in entry["speed"])
        segments = " ".join(label for label, _, _ in entry["segments"] if label != "idle")
        table.add_row(str(entry["index"]), str(entry["samples"]), speeds, segments)
    out.print(table)
    out.print(f"{n} demonstrations, {manifest['timing']['wall_s']:.0f} s wall -> {directory}")


detector_app.command("train")(train)
detector_app.command("eval")(evaluate)


def register(app: typer.Typer) -> None:
    app.add_typer(detector_app, name="detector")
