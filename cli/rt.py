"""``rtamp rt``: lint, list and explain Reaction Templates; print the RT JSON Schema for editors."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer

from cli.console import Table, out, refuse
from services.reactivity.errors import RtFileError
from services.reactivity.library import BUILTIN_DIR, Library, Rt, load_library
from services.reactivity.parameters import levels, resolve
from services.reactivity.template import json_schema

__all__ = ["register"]

rt_app = typer.Typer(help="Reaction Templates: check, list, explain, schema.", no_args_is_help=True)

Dirs = Annotated[
    list[Path] | None,
    typer.Argument(help="RT directories (default: only the shipped library)", show_default=False),
]
Builtin = Annotated[
    bool, typer.Option("--builtin/--no-builtin", help="also load the shipped library (as the service does)")
]


def _load(dirs: list[Path] | None, builtin: bool) -> Library:
    chosen = ([BUILTIN_DIR] if builtin or not dirs else []) + list(dirs or [])
    try:
        return load_library(chosen)
    except RtFileError as err:
        raise refuse(str(err)) from None


@rt_app.command("check")
def check(dirs: Dirs = None, builtin: Builtin = True) -> None:
    """Validate every RT file; print each error with file, line and field; exit 1 if any."""
    library = _load(dirs, builtin)
    for err in library.errors:
        typer.echo(f"error: {err}", err=True)
    for rt in sorted(library.rts.values(), key=lambda r: r.file):
        typer.echo(f"ok: {rt.file} ({rt.name})")
    typer.echo(f"{len(library.rts)} RT(s) valid, {len(library.errors)} refused")
    if library.errors:
        raise typer.Exit(1)


def _ladder(policies: list[str]) -> str:
    return " -> ".join(policies) or "-"


@rt_app.command("list")
def list_(
    dirs: Dirs = None,
    builtin: Builtin = True,
    as_json: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
) -> None:
    """The RTs that load, each with its activation, monitoring function and state, ladders and file (a
    block per RT, so nothing is cut short at any width)."""
    library = _load(dirs, builtin)
    rows = [_row(rt) for rt in sorted(library.rts.values(), key=lambda r: r.name)]
    if as_json:
        sys.stdout.write(json.dumps(rows, indent=2) + "\n")
    else:
        for r in rows:
            timeout = _ladder(r["timeout"]) + (f" ({r['timeout_s']:g} s)" if r["timeout_s"] else "")
            print(r["name"])
            fields = {
                "activation": r["activation"],
                "monitoring": f"{r['function']}: {r['state']}",
                "trigger": _ladder(r["trigger"]),
                "timeout": timeout,
                "file": r["file"],
            }
            for field, value in fields.items():
                print(f"  {field:<11} {value}")
    for err in library.errors:
        typer.echo(f"error: {err}", err=True)


def _short(file: str) -> str:
    """A path relative to the working directory when it is below it."""
    path = Path(file).resolve()
    try:
        return str(path.relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def _row(rt: Rt) -> dict:
    t = rt.template
    return {
        "name": rt.name,
        "activation": t.activation,
        "function": rt.function.name,
        "state": t.monitoring.state,
        "trigger": list(t.reaction.trigger),
        "timeout": list(t.reaction.timeout),
        "timeout_s": t.reaction.timeout_s,
        "file": _short(rt.file),
    }


def _pairs(items: list[str], what: str) -> dict[str, str]:
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise typer.BadParameter(f"{what} {item!r} is not of the form key=value")
        out[key.lstrip("?")] = value
    return out


@rt_app.command("explain")
def explain(
    name: Annotated[str, typer.Argument(help="the RT's name")],
    action: Annotated[str, typer.Option("--action", help="action type, e.g. pour")],
    arg: Annotated[list[str] | None, typer.Option("--arg", help="action argument key=value (repeat)")] = None,
    bind: Annotated[list[str] | None, typer.Option("--bind", help="binding variable=value (repeat)")] = None,
    dirs: Dirs = None,
    builtin: Builtin = True,
    as_json: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
) -> None:
    """The parameter set in effect for an action (and arguments, bindings), and where each value came from."""
    library = _load(dirs, builtin)
    rt = library.rts.get(name)
    if rt is None:
        known = ", ".join(sorted(library.rts)) or "none"
        raise refuse(f"no RT {name!r}; loaded: {known} (`rtamp rt list` shows them)")
    args, binding = _pairs(arg or [], "--arg"), _pairs(bind or [], "--bind")
    params = rt.template.parameters
    resolved = resolve(rt.function.parameters(), params, action, args, binding)
    applied = [
        lv.source + (f" (match {dict(lv.match)})" if lv.match else "")
        for lv in levels(params, action, args, binding)
    ]
    if as_json:
        doc = {"rt": name, "action": action, "args": args, "bindings": binding, "level": resolved.level}
        doc |= {"levels": applied, "parameters": resolved.values, "sources": resolved.sources}
        sys.stdout.write(json.dumps(doc, indent=2) + "\n")
        return
    table = Table("parameter", "value", "from", "meaning", title=f"{name} during {action}({_show(args)})")
    specs = rt.function.parameters()
    for key, value in resolved.values.items():
        table.add_row(key, f"{value:g}", resolved.sources[key], specs[key].doc if key in specs else "")
    out.print(table)
    typer.echo(f"levels that apply, least specific first: {', '.join(applied)}")
    typer.echo(f"most specific level in effect: {resolved.level}")


def _show(args: dict[str, str]) -> str:
    return ", ".join(f"{k}={v}" for k, v in args.items())


@rt_app.command("schema")
def schema() -> None:
    """The JSON Schema of an RT file (point your editor's YAML support at it)."""
    sys.stdout.write(json.dumps(json_schema(), indent=2) + "\n")


def register(app: typer.Typer) -> None:
    app.add_typer(rt_app, name="rt")
