"""Loading Reaction Templates: YAML files into checked, compiled RTs, with precise errors.

Every refusal names the file, the line, the field path and what was expected:
the YAML is composed into nodes (which keep their line), built into plain data,
validated into :class:`~services.reactivity.template.ReactionTemplate` by
msgspec, then checked further (condition grammar, monitoring function, its
state and parameters, ladders). A field path from either step is walked back
through the nodes to its line. One bad file never hides the others:
:func:`load_library` returns the good RTs and every error.
"""

from __future__ import annotations

import copy
import re
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, Literal, NamedTuple

import msgspec
import msgspec.inspect as mi
import yaml

from common.messages.reactivity import SEVERITY
from services.reactivity import monitors
from services.reactivity.conditions import Condition, ConditionError, parse
from services.reactivity.errors import FieldPath, RtError, RtFileError, show
from services.reactivity.monitors import MonitorFunction, StateError
from services.reactivity.template import ParamSet, ReactionTemplate

__all__ = ["BUILTIN_DIR", "Library", "Rt", "compile_template", "load_file", "load_library", "rt_files"]

BUILTIN_DIR = Path(__file__).resolve().parent / "library"
"""The shipped RTs: in_hand, object_localization, estop, disconnect."""

Path_ = FieldPath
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


_SEGMENT = re.compile(r"\.([A-Za-z_][A-Za-z0-9_]*)|\[(\d+)\]|\[(\.\.\.)\]")


def _msgspec_path(text: str) -> list[str | int | None]:
    """``$.a[...].b[0]`` -> ``["a", None, "b", 0]``; None stands for an unnamed dict key."""
    return [
        m[1] if m[1] else (int(m[2]) if m[2] else None) for m in _SEGMENT.finditer(text.removeprefix("$"))
    ]


def _get(data: Any, path: Sequence[str | int]) -> Any:
    for part in path:
        data = data[part]
    return data


def _name_dict_keys(data: Any, parts: list[str | int | None], message: str) -> Path_:
    """Replace each unnamed key by the one whose removal changes msgspec's error."""
    resolved: list[str | int] = []
    for part in parts:
        if part is not None:
            resolved.append(part)
            continue
        mapping = _get(data, resolved)
        for key in mapping:
            trial = copy.deepcopy(data)
            del _get(trial, resolved)[key]
            try:
                msgspec.convert(trial, ReactionTemplate)
            except msgspec.ValidationError as err:
                if str(err) == message:
                    continue
            resolved.append(key)
            break
        else:
            break
    return tuple(resolved)


def _validation_error(data: Any, err: msgspec.ValidationError) -> RtError:
    text = str(err)
    what, _, where = text.rpartition(" - at `")
    if not what:
        return RtError((), text)
    path = _name_dict_keys(data, _msgspec_path(where.rstrip("`")), text)
    unknown = re.match(r"Object contains unknown field `(.+)`", what)
    if unknown:
        fields = ", ".join(_fields_at(path))
        return RtError((*path, unknown[1]), f"unknown field; expected one of: {fields}")
    return RtError(path, what)


def _unwrap(info: mi.Type) -> mi.Type:
    while isinstance(info, mi.Metadata):
        info = info.type
    return info


def _fields_at(path: Path_) -> list[str]:
    """Field names of the Struct found at ``path`` of an RT (for "unknown field" errors)."""
    info: mi.Type | None = mi.type_info(ReactionTemplate)
    for part in path:
        info = _unwrap(info)
        if isinstance(info, mi.StructType):
            info = next((f.type for f in info.fields if f.encode_name == part), None)
        elif isinstance(info, mi.DictType):
            info = info.value_type
        elif isinstance(info, mi.ListType):
            info = info.item_type
        else:
            return []
        if info is None:
            return []
    info = _unwrap(info)
    return [f.encode_name for f in info.fields] if isinstance(info, mi.StructType) else []


def _line(node: yaml.Node | None, path: Path_) -> int:
    """The 1-based line of the deepest node along ``path`` (a key's own line for mappings)."""
    if node is None:
        return 0
    line = node.start_mark.line + 1
    for part in path:
        child = None
        if isinstance(node, yaml.MappingNode):
            for key_node, value_node in node.value:
                if key_node.value == part:
                    line, child = key_node.start_mark.line + 1, value_node
                    break
        elif isinstance(node, yaml.SequenceNode) and isinstance(part, int) and part < len(node.value):
            child = node.value[part]
            line = child.start_mark.line + 1
        if child is None:
            break
        node = child
    return line


def _read(path: Path) -> tuple[Any, yaml.Node | None]:
    try:
        text = path.read_text()
    except OSError as err:
        raise RtFileError(str(path), 0, "", f"cannot read: {err.strerror}") from None
    try:
        loader = yaml.SafeLoader(text)
        try:
            node = loader.get_single_node()
            data = loader.construct_document(node) if node is not None else None
        finally:
            loader.dispose()
    except yaml.MarkedYAMLError as err:
        mark = err.problem_mark or err.context_mark
        line = mark.line + 1 if mark else 0
        raise RtFileError(str(path), line, "", f"not valid YAML: {err.problem or err.context}") from None
    if not isinstance(data, dict):
        raise RtFileError(
            str(path), _line(node, ()), "", "an RT file is a mapping with activation, monitoring, reaction"
        )
    return data, node


def load_file(path: str | Path) -> Rt:
    """Load and check one RT file; raise :class:`RtFileError` with file, line, field and what was expected."""
    path = Path(path)
    data, node = _read(path)
    try:
        try:
            template = msgspec.convert(data, ReactionTemplate)
        except msgspec.ValidationError as err:
            raise _validation_error(data, err) from None
        return compile_template(template, path.stem, str(path))
    except RtError as err:
        raise RtFileError(str(path), _line(node, err.path), show(err.path), err.message) from None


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
