"""Loading a scenario file: the schema first, then everything it names, before anything starts.

The file is validated into :class:`~cli.scenario.schema.Scenario` by
:mod:`common.yamlfile` (the machinery RT files use), then every name in it is
checked against what exists: the scene, the objects and plugs its
perturbations touch, the action names its step events wait for, the measures
its criteria read, the RT directories (each RT file in them must load) and the
RTs it expects. Any refusal names the file, the line, the field and what would
be valid.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path
from typing import NamedTuple

import msgspec
import typer

from cli.plan import parse_fact
from cli.scenario import criteria
from cli.scenario.criteria import Criterion
from cli.scenario.schema import Perturbation, Scenario
from common.errors import ConfigError
from common.messages import Fact, MoveObject, ObjectInHandOffset, PerceptionBias, SetReleaseForce
from common.yamlfile import FieldError, FieldPath, FileError, YamlDoc
from services.reactivity.library import BUILTIN_DIR, load_library
from services.twin.scenes import SCENES, Scene, build_scene

__all__ = [
    "SCENARIO_DIR",
    "SHIPPED_LIBRARY",
    "Loaded",
    "ScenarioError",
    "find",
    "load",
    "shipped",
    "vary_field",
]

SCENARIO_DIR = Path(__file__).resolve().parents[2] / "deploy" / "scenarios"
"""The shipped scenarios: the paper's experiments (issue 7)."""
SHIPPED_LIBRARY = "shipped"
"""The word for the shipped RT library in a scenario's ``library`` list."""
ELAPSED = "elapsed_s"
"""The measure every Outcome carries beside the scene's (the twin adds it)."""
_ACTION_ID = re.compile(r"^a\d+$")
_WHAT = "a scenario file is a mapping with name, scene, perturbations, success, ..."


class ScenarioError(FileError):
    """A scenario file is refused: ``<file>:<line>: <field path>: <what was expected>``."""


class Loaded(NamedTuple):
    """A checked scenario and what its names resolved to."""

    scenario: Scenario
    path: Path
    goal: list[Fact]
    criteria: list[Criterion]
    library: list[Path]
    """RT directories, the shipped one included where the file says ``shipped``."""
    rts: list[str]
    """The RTs those directories hold."""
    plot_object: str


def shipped() -> list[Path]:
    """The shipped scenario files, by name."""
    return sorted(SCENARIO_DIR.glob("*.yaml"))


def find(name_or_path: str) -> Path:
    """A scenario file by path, or by the name of a shipped one (``pour``)."""
    path = Path(name_or_path)
    if path.is_file():
        return path
    candidate = SCENARIO_DIR / f"{name_or_path}.yaml"
    if candidate.is_file():
        return candidate
    names = ", ".join(p.stem for p in shipped())
    raise ConfigError(f"no scenario file {name_or_path!r}; shipped scenarios: {names}")


def load(path: str | Path) -> Loaded:
    """Read and check a scenario file; raise :class:`ScenarioError` with file, line, field, and what
    was expected."""
    doc = YamlDoc(path, what=_WHAT, error=ScenarioError)
    scenario = doc.convert(Scenario)
    try:
        return _check(scenario, doc.path)
    except FieldError as err:
        raise doc.refuse(err) from None


def _check(s: Scenario, path: Path) -> Loaded:
    if s.scene not in SCENES:
        raise FieldError(("scene",), f"unknown scene {s.scene!r}; scenes: {', '.join(SCENES)}")
    scene = build_scene(s.scene, s.seed, None)
    goal = _goal(s, scene)
    for i, p in enumerate(s.perturbations):
        _check_perturbation(p, scene, ("perturbations", i))
    measures = [*scene.measures, ELAPSED]
    judged = [_criterion(text, measures, i) for i, text in enumerate(s.success.outcome)]
    library = _library(s, path)
    rts = sorted(load_library(library).rts)
    for i, rt in enumerate(s.expect.rts):
        if rt not in rts:
            raise FieldError(("expect", "rts", i), f"unknown RT {rt!r}; the library has: {', '.join(rts)}")
    return Loaded(s, path, goal, judged, library, rts, _plot_object(s, scene, goal))


def _goal(s: Scenario, scene: Scene) -> list[Fact]:
    if not s.goal:
        return list(scene.goal)
    facts = []
    for i, text in enumerate(s.goal):
        try:
            fact = parse_fact(text)
        except typer.BadParameter as err:
            raise FieldError(("goal", i), err.message) from None
        for arg in fact.args:
            if arg not in scene.objects and arg not in _arms():
                known = ", ".join([*scene.objects, *_arms()])
                raise FieldError(("goal", i), f"{text!r} names {arg!r}, not in scene {s.scene}: {known}")
        facts.append(fact)
    return facts


def _arms() -> list[str]:
    from common.robot import load_robot  # only for a goal that names something other than an object

    return list(load_robot("openarm").arms)


def _check_perturbation(p: Perturbation, scene: Scene, at: FieldPath) -> None:
    what = p.what
    if (
        isinstance(what, (MoveObject, ObjectInHandOffset, PerceptionBias))
        and what.object not in scene.movable
    ):
        raise FieldError(
            (*at, "what", "object"),
            f"{what.object!r} is not a movable object of scene {scene.name}; movable: "
            + ", ".join(scene.movable),
        )
    if isinstance(what, SetReleaseForce):
        plugs = [link.plug for link in scene.plugs]
        if what.plug not in plugs:
            raise FieldError(
                (*at, "what", "plug"),
                f"{what.plug!r} is not a plug of scene {scene.name}; plugs: {', '.join(plugs) or 'none'}",
            )
    after = p.when.after
    if after is not None and after.action and not _ACTION_ID.match(after.action):
        from services.planner.templates.actions import TEMPLATES  # the action names the planner grounds

        if after.action not in TEMPLATES:
            raise FieldError(
                (*at, "when", "after", "action"),
                f"unknown action {after.action!r}; actions: {', '.join(TEMPLATES)} (or an id such as a0)",
            )
    for field, (low, high) in p.vary.items():
        _check_vary(p, field, low, high, (*at, "vary", field))


def vary_field(p: Perturbation, field: str, value: float) -> Perturbation:
    """``p`` with the numeric ``field`` (``what.offset.position.z``, ``when.delay_s``) set to ``value``;
    raise :class:`ConfigError` naming what is wrong with the field or the value."""
    parts = field.split(".")
    if parts[0] not in ("what", "when") or len(parts) < 2:
        raise ConfigError(f"{field!r} is not a field of what or when (write what.force_n, when.delay_s, ...)")
    try:
        replaced = _replaced(getattr(p, parts[0]), parts[1:], value, parts[0])
        built = msgspec.structs.replace(p, **{parts[0]: replaced})
        return msgspec.convert(msgspec.to_builtins(built), Perturbation)
    except msgspec.ValidationError as err:
        raise ConfigError(f"{field} = {value:g} is not valid: {err}") from None


def _replaced(struct: msgspec.Struct | None, parts: list[str], value: float, where: str) -> msgspec.Struct:
    names = [f.name for f in msgspec.structs.fields(struct)] if isinstance(struct, msgspec.Struct) else []
    if parts[0] not in names:
        raise ConfigError(f"{where} has no field {parts[0]!r}; fields: {', '.join(names) or 'none'}")
    current = getattr(struct, parts[0])
    if len(parts) > 1:
        child = _replaced(current, parts[1:], value, f"{where}.{parts[0]}")
        return msgspec.structs.replace(struct, **{parts[0]: child})
    if not isinstance(current, (int, float)) or isinstance(current, bool):
        raise ConfigError(f"{where}.{parts[0]} is not a number ({type(current).__name__}); vary a number")
    return msgspec.structs.replace(struct, **{parts[0]: value})


def _check_vary(p: Perturbation, field: str, low: float, high: float, at: FieldPath) -> None:
    if low > high:
        raise FieldError(at, f"the range [{low:g}, {high:g}] is empty: write [low, high]")
    for value in (low, high):
        try:
            vary_field(p, field, value)
        except ConfigError as err:
            raise FieldError(at, str(err)) from None


def _criterion(text: str, measures: list[str], i: int) -> Criterion:
    try:
        return criteria.parse(text, measures)
    except ConfigError as err:
        raise FieldError(("success", "outcome", i), str(err)) from None


def _library(s: Scenario, path: Path) -> list[Path]:
    dirs = []
    for i, entry in enumerate(s.library):
        d = BUILTIN_DIR if entry == SHIPPED_LIBRARY else (path.parent / entry).resolve()
        if not d.is_dir():
            raise FieldError(
                ("library", i),
                f"{entry!r} is not a directory of RT files ({d}); "
                f"write a directory relative to the scenario file, or {SHIPPED_LIBRARY!r}",
            )
        errors = load_library([d]).errors
        if errors:
            raise FieldError(("library", i), f"an RT file there is refused: {errors[0]}")
        dirs.append(d)
    return dirs


def _plot_object(s: Scenario, scene: Scene, goal: list[Fact]) -> str:
    if s.plot.object:
        if s.plot.object not in scene.movable:
            raise FieldError(
                ("plot", "object"),
                f"{s.plot.object!r} is not a movable object of scene {scene.name}; movable: "
                + ", ".join(scene.movable),
            )
        return s.plot.object
    named: Iterator[str] = (a for fact in goal for a in fact.args if a in scene.movable)
    return next(named, scene.movable[0] if scene.movable else "")
