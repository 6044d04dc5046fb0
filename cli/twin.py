"""``rtamp scene list`` and ``rtamp twin snapshot``: the twin's scenes, without starting a stack."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich import box

from cli.console import Table, out

__all__ = ["register"]

twin_app = typer.Typer(help="The digital twin's scenes.", no_args_is_help=True)
scene_app = typer.Typer(
    help="The twin's scenes: what `rtamp up --scene` and a scenario's `scene` name.", no_args_is_help=True
)


@scene_app.command("list")
def list_scenes() -> None:
    """Every scene with the goal it asks for and its objects (`rtamp up --scene NAME` runs one)."""
    from services.twin.scenes import SCENES, build_scene

    table = Table("scene", "goal", "objects", box=box.SIMPLE_HEAD)
    for name in SCENES:
        scene = build_scene(name, 0, None)
        table.add_row(name, ", ".join(map(str, scene.goal)), ", ".join(scene.objects))
    out.print(table)


@twin_app.command("snapshot")
def snapshot(
    scene: Annotated[str, typer.Argument(help="scene name (pour, coaster, coaster_handover, plug)")],
    out: Annotated[Path, typer.Option("-o", "--out", help="PNG file to write")] = Path("snapshot.png"),
    seed: Annotated[int, typer.Option(help="scene seed")] = 0,
    settle_s: Annotated[float, typer.Option(help="sim seconds to run before the picture")] = 0.5,
    width: int = 960,
    height: int = 720,
) -> None:
    """Render a scene offscreen (MuJoCo EGL) after letting it settle, and save a PNG."""
    from matplotlib import image

    from cli.options import writable_file
    from common.errors import RtampError
    from services.twin.render import render
    from services.twin.sim import Sim

    writable_file(out, "--out")
    try:
        sim = Sim(scene, seed)
    except RtampError as err:
        raise typer.BadParameter(str(err), param_hint="SCENE") from None
    sim.step(round(settle_s * 1e9 / sim.dt_ns))
    image.imsave(out, render(sim.model, sim.data, width=width, height=height))
    typer.echo(f"wrote {out} ({width}x{height}, scene {scene}, seed {seed}, after {settle_s:g} s)")


def register(app: typer.Typer) -> None:
    app.add_typer(twin_app, name="twin")
    app.add_typer(scene_app, name="scene")
