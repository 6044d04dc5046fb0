"""Who may do what on a stack's bus: one credential per identity, and the router's access control,
both derived from the process graph.

A stack's router admits only sessions holding one of the credentials ``rtamp up`` writes into
``<run dir>/stack/credentials/`` (zenoh user/password authentication; files mode 0600, never logged or
recorded), and lets each do only what the graph grants it, everything else denied:

- a process puts only on the keys it ``publishes`` (and its health), declares subscribers only on the
  keys it ``subscribes`` (and receives only those), answers queries only on its own keys, declares only
  its own liveliness token, and watches the others';
- an external source of the graph (``operator``: plans, teleop answers, injections, the e-stop) puts on
  the keys it publishes and reads everything; ``observer`` (echo, topics, status, Foxglove) only reads;
  ``replay`` puts on every key of the robot, but only on a stack started for it (``rtamp up --replay``).

A subscriber declared wider than its grant is refused whole by zenoh, which is why every process
subscribes to its exact keys and the recorder's grant is ``rt/<robot>/**``. The rules are zenoh's
(``access_control``: rules, subjects by user name, policies); ``rtamp acl show`` prints them as a table.
"""

from __future__ import annotations

import os
import secrets
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Annotated, Any

import msgspec
import typer

from cli.console import USAGE, Table, fail, out
from cli.graph import ALL, DEFAULT_GRAPH, Graph, catalogued, check, load, uses
from cli.supervise import StackDir, StackDown, StackState
from common.errors import ConfigError
from common.topics import ROOT, alive_key, alive_pattern, health_pattern, health_topic, robot_pattern

__all__ = [
    "OBSERVER",
    "OPERATOR",
    "READ_ALL",
    "REPLAY",
    "Grant",
    "access_control",
    "credential_for",
    "grants",
    "register",
    "stack_of",
    "write",
]

OPERATOR = "operator"
OBSERVER = "observer"
REPLAY = "replay"
READ_ALL = f"{ROOT}/**"
"""What a reading identity may subscribe to and query: every topic on the stack's router."""


class Grant(msgspec.Struct, frozen=True, kw_only=True):
    """What one identity may do: ``puts`` (keys it may publish on), ``subscribes`` (key expressions it
    may declare subscribers on, and so receive), ``answers`` (keys it may declare queryables on and
    reply from), its liveliness ``token`` if it has one, and whether it ``reads`` everything."""

    identity: str
    about: str
    puts: tuple[str, ...] = ()
    subscribes: tuple[str, ...] = ()
    answers: tuple[str, ...] = ()
    token: str | None = None
    reads: bool = False


def _keys(refs: Iterable[Any], robot: str) -> tuple[str, ...]:
    out = []
    for use in uses(list(refs)):
        topic = catalogued(use.id)
        out.append(robot_pattern(robot) if use.id == ALL else topic.key(robot) if topic else use.id)
    return tuple(dict.fromkeys(out))


def grants(graph: Graph, robot: str, *, replay: bool = False) -> list[Grant]:
    """Every identity of a stack of ``graph`` for ``robot``: its processes, its external sources,
    ``observer`` and ``replay`` (who may put only when ``replay``)."""
    out = []
    for name, node in graph.processes.items():
        own = (*_keys(node.publishes, robot), health_topic(name).key(robot))
        out.append(
            Grant(
                identity=name,
                about=f"the {name} process",
                puts=tuple(dict.fromkeys(own)),
                subscribes=_keys(node.subscribes, robot),
                answers=tuple(dict.fromkeys(own)),
                token=alive_key(robot, name),
            )
        )
    for name, source in graph.external.items():
        out.append(Grant(identity=name, about=source.about, puts=_keys(source.publishes, robot), reads=True))
    replays = (robot_pattern(robot),) if replay else ()
    why = "re-publishes recordings" + ("" if replay else " (not on this stack: `rtamp up --replay`)")
    out.append(Grant(identity=OBSERVER, about="reads only: echo, topics, status, Foxglove", reads=True))
    out.append(Grant(identity=REPLAY, about=why, puts=replays, reads=True))
    return out


Rule = dict[str, Any]


def _rule(rules: list[Rule], name: str, messages: list[str], flow: str, keys: Iterable[str]) -> None:
    """Append an allow rule for ``messages`` in one direction on ``keys`` (none when there are none)."""
    if keys := list(keys):
        rules.append({"id": name, "permission": "allow", "flows": [flow], "messages": messages,
                      "key_exprs": keys})  # fmt: skip


def _rules_of(grant: Grant, robot: str) -> list[Rule]:
    rules: list[Rule] = []
    who = grant.identity
    _rule(rules, f"{who} puts", ["put"], "ingress", grant.puts)
    # a declared publisher sends only while it knows of a matching subscriber: it must hear of all
    _rule(
        rules,
        f"{who} hears of subscribers",
        ["declare_subscriber"],
        "egress",
        [READ_ALL] if grant.puts else [],
    )
    _rule(rules, f"{who} subscribes", ["declare_subscriber"], "ingress", grant.subscribes)
    _rule(rules, f"{who} receives", ["put"], "egress", grant.subscribes)
    _rule(rules, f"{who} answers", ["declare_queryable", "reply"], "ingress", grant.answers)
    # a query for every service's health (`rtamp status`) must be let through to each one's queryable
    asked = (*grant.answers, health_pattern(robot)) if grant.answers else ()
    _rule(rules, f"{who} is asked", ["query"], "egress", asked)
    _rule(rules, f"{who} token", ["liveliness_token"], "ingress", [grant.token] if grant.token else [])
    watched = alive_pattern("*") if grant.reads else alive_pattern(robot)
    watching = ["declare_liveliness_subscriber", "liveliness_query"]
    _rule(rules, f"{who} watches", watching, "ingress", [watched])
    _rule(rules, f"{who} sees tokens", ["liveliness_token"], "egress", [watched])
    if grant.reads:
        _rule(rules, f"{who} reads", ["declare_subscriber", "query"], "ingress", [READ_ALL])
        _rule(rules, f"{who} is sent", ["put", "reply"], "egress", [READ_ALL])
    return rules


def access_control(granted: list[Grant], robot: str) -> dict[str, Any]:
    """zenoh's ``access_control`` section for ``granted``: default deny, one policy per identity."""
    rules, policies = [], []
    for grant in granted:
        own = _rules_of(grant, robot)
        rules += own
        policies.append({"id": grant.identity, "rules": [r["id"] for r in own], "subjects": [grant.identity]})
    subjects = [{"id": g.identity, "usernames": [g.identity]} for g in granted]
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}  # fmt: skip


def _private(path: Path, text: str) -> None:
    """Write ``text`` readable by this user only (also over a file a previous stack left)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        os.fchmod(f.fileno(), 0o600)
        f.write(text)


def write(stack: StackDir, granted: list[Grant], robot: str) -> None:
    """Fresh credentials for every identity and the router's access file, in the stack's directory."""
    stack.credentials.mkdir(parents=True, exist_ok=True)
    os.chmod(stack.credentials, 0o700)
    for old in stack.credentials.iterdir():
        old.unlink()
    lines = []
    for grant in granted:
        line = f"{grant.identity}:{secrets.token_urlsafe(24)}"
        _private(stack.credentials / grant.identity, line + "\n")
        lines.append(line)
    users = stack.root / "users"
    _private(users, "\n".join(lines) + "\n")
    access = {"users": str(users), "access_control": access_control(granted, robot)}
    _private(stack.access, msgspec.json.encode(access).decode())


def stack_of(router: str, run_dir: Path | None = None) -> tuple[StackDir, StackState] | None:
    """The stack whose router is ``router`` as started in ``run_dir`` (default ``$RTAMP_RUN_DIR``, else
    ``runs``), or None when no stack of that router was started there."""
    stack = StackDir(run_dir or Path(os.environ.get("RTAMP_RUN_DIR", "runs")))
    try:
        state = stack.read_state()
    except (StackDown, ConfigError):
        return None
    return (stack, state) if state.router == router else None


def credential_for(router: str, identity: str, run_dir: Path | None = None) -> str:
    """The credential file of ``identity`` for the stack of ``router`` (:func:`stack_of`); ``""`` when
    there is none (a private router admits sessions without one)."""
    found = stack_of(router, run_dir)
    path = found[0].credentials / identity if found else None
    return str(path) if path and path.is_file() else ""


acl_app = typer.Typer(help="Who may do what on a stack's bus.", no_args_is_help=True)


def _short(keys: Iterable[str], robot: str) -> str:
    prefix = f"{ROOT}/{robot}/"
    return ", ".join(key.removeprefix(prefix) for key in keys) or "-"


@acl_app.command("show")
def show(
    graph: Annotated[Path, typer.Option("--graph", help="process graph file.")] = DEFAULT_GRAPH,
    robot: Annotated[str, typer.Option("--robot", envvar="RTAMP_ROBOT", help="robot name.")] = "sim",
    replay: Annotated[bool, typer.Option("--replay", help="as for a stack started with --replay.")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="print zenoh's access control section.")] = False,
) -> None:
    """Each identity of a stack of the graph and what it may publish, subscribe to and answer; keys
    are shown without their rt/<robot>/ prefix. Everything not shown is denied."""
    try:
        loaded = check(load(graph), graph)
    except ConfigError as error:
        raise fail(str(error), USAGE) from None
    granted = grants(loaded, robot, replay=replay)
    if as_json:
        sys.stdout.write(msgspec.json.encode(access_control(granted, robot)).decode() + "\n")
        return
    title = f"access control of a stack of {graph} for robot {robot} (everything else denied)"
    table = Table("identity", "may publish (and answer on)", "may subscribe to", "reads all", title=title)
    for g in granted:
        reads = "yes" if g.reads else "no"
        table.add_row(g.identity, _short(g.puts, robot), _short(g.subscribes, robot), reads)
    out.print(table)


def register(app: typer.Typer) -> None:
    app.add_typer(acl_app, name="acl")
