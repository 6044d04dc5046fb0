"""YAML files into strict Structs, with errors that name the file, the line and the field.

Shared by every file format a person writes (RT files, scenario files): the
YAML is composed into nodes, which keep their line, built into plain data and
validated into a Struct by msgspec. A field path from msgspec's error (or from
a format's own checks, raised as :class:`FieldError`) is walked back through
the nodes to its line. Message Structs nested in a file (an injection inside a
scenario) do not forbid unknown fields, as wire types must not; :func:`convert`
refuses unknown fields everywhere anyway, since a typo in a file must not be a
silent default.
"""

from __future__ import annotations

import copy
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TypeVar

import msgspec
import msgspec.inspect as mi
import yaml

from common.errors import ConfigError

__all__ = [
    "FieldError",
    "FieldPath",
    "FileError",
    "YamlDoc",
    "convert",
    "line_of",
    "load_plain",
    "read_text",
    "show",
]

S = TypeVar("S", bound=msgspec.Struct)

FieldPath = tuple[str | int, ...]
"""A field of a file: ``("parameters", "actions", "pour", "args", 0)``."""


def read_text(path: Path) -> str:
    """The text of a file a person wrote. Raises :class:`OSError` when it cannot be read, and
    :class:`ValueError` saying why when it is not text (NUL bytes, or not UTF-8: a binary file given by
    mistake), so a YAML reader never sees one."""
    data = path.read_bytes()
    if b"\0" in data:
        raise ValueError(f"not a text file (a NUL byte at offset {data.index(0)}): is it the file you meant?")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ValueError(f"not UTF-8 text (byte 0x{data[err.start]:02x} at offset {err.start})") from None


def load_plain(path: Path, what: str) -> Any:
    """The plain data of a YAML file (a config, a process graph: files without line-by-line errors);
    whatever keeps it from being read is a :class:`ConfigError` naming the file and ``what`` it is."""
    try:
        return yaml.safe_load(read_text(path))
    except OSError as err:
        raise ConfigError(f"cannot read {what} {path}: {err.strerror}") from None
    except ValueError as err:
        raise ConfigError(f"{path}: {err}") from None
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: not valid YAML: {err}") from None


def show(path: FieldPath) -> str:
    """``("parameters", "actions", "pour", "args", 0)`` -> ``parameters.actions.pour.args[0]``."""
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


class FieldError(ConfigError):
    """A file's content is invalid at field ``path``; the loader adds the file and the line."""

    def __init__(self, path: FieldPath, message: str) -> None:
        super().__init__(f"{show(path) or '(top level)'}: {message}")
        self.path = path
        self.message = message


class FileError(ConfigError):
    """A file is refused: ``<file>:<line>: <field path>: <what was expected>``."""

    def __init__(self, file: str, line: int, path: str, message: str) -> None:
        where = f"{file}:{line}" if line else file
        super().__init__(f"{where}: {path}: {message}" if path else f"{where}: {message}")
        self.file = file
        self.line = line
        self.path = path
        self.message = message


# -- msgspec's errors as field paths ----------------------------------------------------------------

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


def _name_dict_keys(data: Any, parts: list[str | int | None], message: str, type_: type) -> FieldPath:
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
                msgspec.convert(trial, type_)
            except msgspec.ValidationError as err:
                if str(err) == message:
                    continue
            resolved.append(key)
            break
        else:
            break
    return tuple(resolved)


def _unwrap(info: mi.Type) -> mi.Type:
    while isinstance(info, mi.Metadata):
        info = info.type
    return info


def _structs(info: mi.Type) -> list[mi.StructType]:
    """The Structs a (possibly optional or union) type can decode a mapping into."""
    info = _unwrap(info)
    if isinstance(info, mi.StructType):
        return [info]
    if isinstance(info, mi.UnionType):
        return [s for t in info.types for s in _structs(t)]
    return []


def _child(info: mi.Type, part: str | int, data: Any) -> mi.Type | None:
    """The type of ``data[part]`` when ``data`` has type ``info``."""
    info = _unwrap(info)
    if isinstance(info, mi.DictType):
        return info.value_type
    if isinstance(info, (mi.ListType, mi.TupleType, mi.VarTupleType)):
        return info.item_type if not isinstance(info, mi.TupleType) else info.item_types[part]
    struct = _struct_for(info, data)
    if struct is None:
        return None
    return next((f.type for f in struct.fields if f.encode_name == part), None)


def _struct_for(info: mi.Type, data: Any) -> mi.StructType | None:
    """The Struct of ``info`` that a mapping ``data`` decodes into (a tagged union picks by tag)."""
    structs = _structs(info)
    if len(structs) <= 1 or not isinstance(data, dict):
        return structs[0] if structs else None
    for struct in structs:
        if struct.tag_field is not None and data.get(struct.tag_field) == struct.tag:
            return struct
    return None


def _type_at(type_: type, data: Any, path: FieldPath) -> tuple[mi.Type | None, Any]:
    """The type expected at ``path`` of ``data`` (a file of ``type_``) and the data there."""
    info: mi.Type | None = mi.type_info(type_)
    for part in path:
        if info is None:
            return None, None
        info, data = _child(info, part, data), _safe_get(data, part)
    return info, data


def _safe_get(data: Any, part: str | int) -> Any:
    try:
        return data[part]
    except (KeyError, IndexError, TypeError):
        return None


def _fields(struct: mi.StructType) -> list[str]:
    return [f.encode_name for f in struct.fields]


def _tag_choices(type_: type, data: Any, path: FieldPath) -> list[str]:
    """The tags of the tagged union whose tag field is ``path`` (empty if it is not one)."""
    if not path or not isinstance(path[-1], str):
        return []
    info, _ = _type_at(type_, data, path[:-1])
    structs = _structs(info) if info is not None else []
    return [str(s.tag) for s in structs if s.tag_field == path[-1]]


def _choices(type_: type, data: Any, path: FieldPath) -> list[str]:
    """The values a Literal (or Enum) field at ``path`` takes (empty if it is neither)."""
    info, _ = _type_at(type_, data, path)
    info = _unwrap(info) if info is not None else None
    if isinstance(info, mi.UnionType):
        info = next(
            (t for t in map(_unwrap, info.types) if isinstance(t, (mi.LiteralType, mi.EnumType))), None
        )
    if isinstance(info, mi.LiteralType):
        return [str(v) for v in info.values]
    if isinstance(info, mi.EnumType):
        return [str(m.value) for m in info.cls]
    return []


def _validation_error(type_: type, data: Any, err: msgspec.ValidationError) -> FieldError:
    text = str(err)
    what, _, where = text.rpartition(" - at `")
    if not what:
        what, where = text, "$"
    path = _name_dict_keys(data, _msgspec_path(where.rstrip("`")), text, type_)
    unknown = re.match(r"Object contains unknown field `(.+)`", what)
    if unknown:
        info, at = _type_at(type_, data, path)
        struct = _struct_for(info, at) if info is not None else None
        fields = ", ".join(_fields(struct)) if struct else ""
        return FieldError((*path, unknown[1]), f"unknown field; expected one of: {fields}")
    tags = _tag_choices(type_, data, path)
    if tags and what.startswith("Invalid value"):
        kind = what.removeprefix("Invalid value ")
        return FieldError(path, f"{kind} is not a kind; expected one of: {', '.join(tags)}")
    choices = _choices(type_, data, path) if what.startswith("Invalid enum value") else []
    if choices:
        return FieldError(path, f"{what}; expected one of: {', '.join(choices)}")
    return FieldError(path, what)


def _unknown_fields(info: mi.Type, data: Any, path: FieldPath) -> FieldError | None:
    """The first field of ``data`` that no Struct of ``info`` has (msgspec passed it over)."""
    info = _unwrap(info)
    if isinstance(data, dict):
        struct = _struct_for(info, data)
        if struct is not None:
            known = {f.encode_name: f.type for f in struct.fields}
            for key, value in data.items():
                if key == struct.tag_field:
                    continue
                if key not in known:
                    return FieldError((*path, key), f"unknown field; expected one of: {', '.join(known)}")
                found = _unknown_fields(known[key], value, (*path, key))
                if found is not None:
                    return found
            return None
        if isinstance(info, mi.DictType):
            for key, value in data.items():
                found = _unknown_fields(info.value_type, value, (*path, key))
                if found is not None:
                    return found
    elif isinstance(data, list) and isinstance(info, (mi.ListType, mi.VarTupleType)):
        for i, item in enumerate(data):
            found = _unknown_fields(info.item_type, item, (*path, i))
            if found is not None:
                return found
    elif isinstance(info, mi.UnionType):
        for member in info.types:
            if isinstance(_unwrap(member), (mi.ListType, mi.VarTupleType)) and isinstance(data, list):
                return _unknown_fields(member, data, path)
    return None


def convert(data: Any, type_: type[S]) -> S:
    """Validate plain ``data`` into ``type_``; raise :class:`FieldError` naming the field and what was
    expected (an unknown field, in any nested Struct, lists the known ones)."""
    try:
        value = msgspec.convert(data, type_)
    except msgspec.ValidationError as err:
        raise _validation_error(type_, data, err) from None
    unknown = _unknown_fields(mi.type_info(type_), data, ())
    if unknown is not None:
        raise unknown
    return value


# -- files ----------------------------------------------------------------------------------------


def line_of(node: yaml.Node | None, path: FieldPath) -> int:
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


class YamlDoc:
    """One YAML file read for validation: its data, its nodes (with lines) and its path.

    ``error`` is the :class:`FileError` subclass the format raises (``RtFileError``, ...);
    ``what`` says what the top level must be, for a file that is not a mapping.
    """

    def __init__(self, path: str | Path, *, what: str, error: type[FileError] = FileError) -> None:
        self.path = Path(path)
        self.error = error
        try:
            text = read_text(self.path)
        except OSError as err:
            raise error(str(self.path), 0, "", f"cannot read: {err.strerror}") from None
        except ValueError as err:
            raise error(str(self.path), 0, "", str(err)) from None
        try:
            loader = yaml.SafeLoader(text)
            try:
                self.node = loader.get_single_node()
                self.data = loader.construct_document(self.node) if self.node is not None else None
            finally:
                loader.dispose()
        except yaml.MarkedYAMLError as err:
            mark = err.problem_mark or err.context_mark
            line = mark.line + 1 if mark else 0
            raise error(str(self.path), line, "", f"not valid YAML: {err.problem or err.context}") from None
        if not isinstance(self.data, dict):
            raise error(str(self.path), line_of(self.node, ()), "", what)

    def line(self, path: FieldPath) -> int:
        return line_of(self.node, path)

    def refuse(self, err: FieldError) -> FileError:
        """``err`` as this file's error: with the file, the line of its field, the field and the message."""
        return self.error(str(self.path), self.line(err.path), show(err.path), err.message)

    def convert(self, type_: type[S]) -> S:
        """The file as ``type_``; raise the file's error with the line of the field at fault."""
        try:
            return convert(self.data, type_)
        except FieldError as err:
            raise self.refuse(err) from None
