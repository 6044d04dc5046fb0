"""``rtamp``: the one command line for everything a user does with a stack.

Each concern lives in its own module and adds its commands to the app here.
"""

from __future__ import annotations

import typer

import cli.lfd
from cli import bench, campaign, demo, detector, introspect, plan, recording, rt, run, stack, teleop, twin

__all__ = ["app", "main"]

app = typer.Typer(
    name="rtamp",
    help="reactive-tamp: Reaction Templates for plan-based robots.",
    no_args_is_help=True,
    add_completion=False,
)

for module in (stack, introspect, recording, bench, demo, twin, rt, plan, teleop, run, campaign, detector):
    module.register(app)
cli.lfd.register(app)


def main() -> None:
    app()
