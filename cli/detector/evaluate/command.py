"""The typer command ``rtamp detector eval``: held-out data (collected if missing), every method, tables.

Exit status: 0 evaluated (targets are reported, PASS or FAIL, not turned into a status), 2 an option or
a file refused (no model directory, held-out data of the training seed, data without what a method needs).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

from cli.console import Table, err, out, progress, refuse
from cli.detector.collect import DEFAULT_DEMOS
from cli.detector.evaluate import DEFAULT_TEST
from services.detector.paths import MODEL_DIR

__all__ = ["EVAL_FILE", "evaluate"]

EVAL_FILE = "eval.json"
"""Written into the model directory beside model.json."""
ROWS = {
    "accuracy": "acc",
    "precision": "prec",
    "recall": "recall",
    "f1": "F1",
    "f1_success": "F1 ok",
    "auroc": "AUROC",
    "n": "n(fail)",
}
"""The metrics' short names: eight labels and ``all`` fit 80 columns."""


def _cell(row: dict[str, Any], key: str) -> str:
    if key == "n":
        return f"{row['n']}({row['failures']})"
    return "-" if row.get(key) is None else f"{row[key]:.2f}"


def _tables(result: dict[str, Any]) -> None:
    labels = list(result["data"]["test"]["by_label"])
    for method, rows in result["metrics"].items():
        shown = [label for label in [*labels, "all"] if label in rows]
        for label in shown:
            if "not_measured" in rows[label]:
                out.print(f"{method} {label}: not measured ({rows[label]['not_measured']})")
        shown = [label for label in shown if "not_measured" not in rows[label]]
        if not shown:
            continue
        table = Table("", *shown, title=method, title_justify="left", padding=(0, 1))
        for key, name in ROWS.items():
            table.add_row(name, *(_cell(rows[label], key) for label in shown))
        out.print(table)


def _summary(result: dict[str, Any]) -> None:
    seg, lfd = result["segmentation"], result["lfd"]
    if "not_measured" in seg:
        out.print(f"segmentation: not measured ({seg['not_measured']})")
    else:
        out.print(
            f"segmentation of {seg['demos']} demonstrations: {seg['accuracy']:.1%} of samples, "
            f"{seg['sequences_matched']} sequences matched"
        )
    if "not_measured" in lfd:
        out.print(f"DMP plan success: not measured ({lfd['not_measured']})")
    else:
        how = "Action Model's" if lfd["segments"] == "model" else "TRUE (the Action Model's gave nothing)"
        out.print(
            f"DMP plan success: {lfd['successes']}/{lfd['trials']} ({' '.join(lfd['sequence'])}; learned "
            f"from the {how} segments)"
        )
    inference = result["inference"]
    out.print(
        f"inference: {inference['model_ms']:.2f} ms per window "
        f"(baseline matmul {inference['baseline_ms']:.4f} ms, ratio {inference['ratio']:.0f})"
    )
    table = Table("target", "status", "numbers", title="targets", title_justify="left")
    for t in result["targets"]:
        colour = {"PASS": "green", "FAIL": "red"}.get(t["status"], "dim")
        table.add_row(t["target"], f"[{colour}]{t['status']}[/{colour}]", t["detail"])
    out.print(table)


def evaluate(
    model: Annotated[Path, typer.Option(help="model directory (rtamp detector train)")] = MODEL_DIR,
    test_data: Annotated[
        Path, typer.Option(help="held-out executions; collected here first when it holds none")
    ] = DEFAULT_TEST,
    episodes: Annotated[int, typer.Option(min=1, help="episodes to collect when --test-data is empty")] = 60,
    seed: Annotated[int, typer.Option(min=0, help="the held-out data's seed (not the training data's)")] = 1,
    demos: Annotated[
        Path, typer.Option(help="demonstrations, for segmentation and the DMP plan")
    ] = DEFAULT_DEMOS,
    lfd_trials: Annotated[int, typer.Option(min=0, help="new placements the DMP plan runs on (0: skip)")] = 3,
    as_json: Annotated[bool, typer.Option("--json", help="print one JSON object instead of tables")] = False,
) -> None:
    """Benchmark the detector on held-out executions: per action, accuracy, precision, recall, F1
    (failure positive) and AUROC of the pre-trained, fine-tuned and from-scratch models, the rule-based
    baseline and the RT monitors alone; segmentation accuracy, DMP plan success, inference time.
    Writes the result to <model>/eval.json too."""
    from cli.detector.evaluate.benchmark import STAGES, held_out
    from cli.detector.evaluate.benchmark import evaluate as run_benchmark
    from common.errors import RtampError
    from services.detector.bundle import load_bundle, read_bundle_manifest

    try:
        bundle = load_bundle(model)
        info = read_bundle_manifest(model)
    except RtampError as error:
        raise refuse(f"{error}; make one with `rtamp detector train --out {model}`") from None
    try:
        with progress("{task.fields[note]}", console=err) as bar:
            task = bar.add_task("held-out episodes", total=episodes, note="")
            data = held_out(
                info, test_data, episodes, seed, lambda s: bar.update(task, advance=1, note=s.scene)
            )
            bar.update(task, completed=episodes)
            steps = bar.add_task("evaluating", total=len(STAGES), note="")
            result = run_benchmark(
                bundle,
                data,
                demos=demos,
                lfd_trials=lfd_trials,
                lfd_seed=seed,
                on_stage=lambda name: bar.update(steps, advance=1, note=name),
            )
    except RtampError as error:
        raise refuse(str(error)) from None
    (Path(model) / EVAL_FILE).write_text(json.dumps(result, indent=1) + "\n")
    if as_json:
        typer.echo(json.dumps(result))
        return
    _tables(result)
    _summary(result)
    out.print(f"-> {Path(model) / EVAL_FILE}")
