"""Loading Reaction Templates: YAML files into checked, compiled RTs, with precise errors.

Every refusal names the file, the line, the field path and what was expected:
the file is read and validated into
:class:`~services.reactivity.template.ReactionTemplate` by
:mod:`common.yamlfile` (the machinery scenario files share), then checked
further (condition grammar, monitoring function, its state and parameters,
ladders); a field path from either step is walked back to its line. One bad
file never hides the others:
:func:`load_library` returns the good RTs and every error.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Literal, NamedTuple

from common.messages.reactivity import SEVERITY
from common.yamlfile import YamlDoc
from services.reactivity import monitors
from services.reactivity.conditions import Condition, ConditionError, parse
from services.reactivity.errors import FieldPath, RtError, RtFileError
from services.reactivity.monitors import MonitorFunction, StateError
from services.reactivity.template import ParamSet, ReactionTemplate

__all__ = ["BUILTIN_DIR", "Library", "Rt", "compile_template", "load_file", "load_library", "rt_files"]

BUILTIN_DIR = Path(__file__).resolve().parent / "library"
"""The shipped RTs: in_hand, object_localization, estop, disconnect."""

Path_ = FieldPath
_WHAT = "an RT file is a mapping with activation, monitoring, reaction"
Mode = Literal["always", "explicit", "condition"]


class Rt(NamedTuple):
    """A checked RT, its activation and monitored state parsed, its function looked up."""

    name: str
    file: str
    template: ReactionTemplate
    mode: Mode
    activation: Condition | None
    state: Condition
    function: type[MonitorFunction]


class Library(NamedTuple):
    """The RTs that loaded, by name, and the files that were refused."""

    rts: dict[str, Rt]
    errors: list[RtFileError]


def load_file(path: str | Path) -> Rt:
    """Load and check one RT file; raise :class:`RtFileError` with file, line, field and what was expected."""
    doc = YamlDoc(path, what=_WHAT, error=RtFileError)
    template = doc.convert(ReactionTemplate)
    try:
        return compile_template(template, doc.path.stem, str(doc.path))
    except RtError as err:
        raise doc.refuse(err) from None


def _activation(text: str) -> tuple[Mode, Condition | None]:
    word = text.strip()
    if word in ("always", "explicit"):
        return word, None  # type: ignore[return-value]
    try:
        return "condition", parse(text)
    except ConditionError as err:
        raise RtError(("activation",), f"{err} (activation is always, explicit, or a condition)") from None


def _function(name: str) -> type[MonitorFunction]:
    try:
        return monitors.lookup(name)
    except LookupError as err:
        raise RtError(("monitoring", "function"), str(err)) from None


def _state(text: str, function: type[MonitorFunction], mode: Mode, activation: Condition | None) -> Condition:
    where = ("monitoring", "state")
    try:
        state = parse(text)
        function.check_state(state)
    except (ConditionError, StateError) as err:
        raise RtError(where, str(err)) from None
    named = state.named_variables()
    if mode == "always" and named:
        raise RtError(
            where, f"an always-active RT has no binding, so {', '.join(sorted(named))} cannot be read"
        )
    if mode == "condition":
        unbound = named - activation.variables()
        if unbound:
            shown = ", ".join("?" + v for v in sorted(unbound))
            raise RtError(where, f"{shown} not bound by the activation {activation.text!r}")
    return state


def _check_ladders(template: ReactionTemplate, mode: Mode) -> None:
    reaction = template.reaction
    if not reaction.trigger and not reaction.timeout:
        raise RtError(("reaction",), "expected a trigger ladder (or, for an explicit RT, a timeout ladder)")
    if mode != "explicit" and (reaction.timeout or reaction.timeout_s is not None):
        field = "timeout" if reaction.timeout else "timeout_s"
        raise RtError(("reaction", field), "timeout reactions are for explicit RTs (activation: explicit)")
    for field in ("trigger", "timeout"):
        ladder = getattr(reaction, field)
        for i in range(1, len(ladder)):
            if SEVERITY[ladder[i]] <= SEVERITY[ladder[i - 1]]:
                raise RtError(
                    ("reaction", field, i),
                    f"a ladder escalates: {ladder[i]} does not come after {ladder[i - 1]}; "
                    "list policies least severe first (step.complete < geom.adapt < geom.replan "
                    "< symb.replan < teleop.error < exec.halt)",
                )


def _check_set(params: ParamSet, function: type[MonitorFunction], where: Path_) -> None:
    known = function.parameters()
    for name, value in params.items():
        spec = known.get(name)
        if spec is None:
            raise RtError(
                (*where, name),
                f"{function.name} has no parameter {name!r}; expected one of: {', '.join(known)}",
            )
        if not spec.ge <= value <= spec.le:
            raise RtError(
                (*where, name), f"expected a value in [{spec.ge:g}, {spec.le:g}] ({spec.doc}), got {value:g}"
            )


def _check_parameters(
    template: ReactionTemplate, function: type[MonitorFunction], variables: set[str]
) -> None:
    params = template.parameters
    _check_set(params.default, function, ("parameters", "default"))
    for name, spec in function.parameters().items():
        if spec.default is None and name not in params.default:
            raise RtError(
                ("parameters", "default"), f"{function.name} needs {name} ({spec.doc}); set it here"
            )
    for action, for_action in params.actions.items():
        base: Path_ = ("parameters", "actions", action)
        _check_set(for_action.params, function, (*base, "params"))
        for i, override in enumerate(for_action.args):
            _check_set(override.params, function, (*base, "args", i, "params"))
            for key in override.match:
                if key.startswith("?") and variables and key[1:] not in variables:
                    shown = ", ".join("?" + v for v in sorted(variables))
                    raise RtError(
                        (*base, "args", i, "match", key), f"{key} is not a variable of this RT ({shown})"
                    )


def compile_template(template: ReactionTemplate, default_name: str, file: str = "") -> Rt:
    """Check an RT beyond its schema and compile it; raise :class:`RtError` with the field path."""
    mode, activation = _activation(template.activation)
    function = _function(template.monitoring.function)
    state = _state(template.monitoring.state, function, mode, activation)
    _check_ladders(template, mode)
    variables = activation.variables() if activation else set()
    if mode == "explicit":
        variables = set()
    _check_parameters(template, function, variables)
    name = template.name or default_name
    return Rt(name, file, template, mode, activation, state, function)


def rt_files(dirs: Iterable[str | Path]) -> list[Path]:
    """RT files (``*.yaml``, ``*.yml``) of each directory, in name order, directories in order."""
    found: list[Path] = []
    for d in dirs:
        d = Path(d)
        if not d.is_dir():
            raise RtFileError(str(d), 0, "", "not a directory of RT files")
        found += sorted(p for p in d.iterdir() if p.suffix in (".yaml", ".yml") and p.is_file())
    return found


def load_library(dirs: Iterable[str | Path]) -> Library:
    """Every RT of ``dirs``; a refused file is reported and never hides the others."""
    rts: dict[str, Rt] = {}
    errors: list[RtFileError] = []
    for path in rt_files(dirs):
        try:
            rt = load_file(path)
        except RtFileError as err:
            errors.append(err)
            continue
        if rt.name in rts:
            errors.append(
                RtFileError(str(path), 1, "name", f"RT {rt.name!r} is already defined in {rts[rt.name].file}")
            )
            continue
        rts[rt.name] = rt
    return Library(rts, errors)
