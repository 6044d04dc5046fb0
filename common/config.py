"""Strict configuration loading: YAML files and ``--set`` overrides into Structs.

Config Structs forbid unknown fields, so a typo is an error that names the
field instead of a default silently taking its place.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, TypeVar

import msgspec
import yaml

from common.bus import BusConfig
from common.errors import ConfigError
from common.yamlfile import load_plain

__all__ = ["ServiceConfig", "load_config", "parse_override"]

C = TypeVar("C", bound=msgspec.Struct)


class ServiceConfig(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    """Fields every service has; a service's own config subclasses this."""

    robot: str = "sim"
    bus: BusConfig = BusConfig()
    health_period_s: float = msgspec.field(default=1.0)
    log_level: str = "INFO"
    stop_report_s: Annotated[float, msgspec.Meta(gt=0)] = 3.0
    """A service still running this long after SIGTERM or Ctrl-C writes every thread's stack to its log,
    so a stop that hangs (and is then killed by its supervisor) says where it hung."""


def parse_override(text: str) -> tuple[list[str], Any]:
    """``bus.router=tcp/127.0.0.1:7448`` -> (["bus", "router"], "tcp/127.0.0.1:7448")."""
    path, sep, value = text.partition("=")
    if not sep or not path:
        raise ConfigError(f"override {text!r} is not of the form field.path=value")
    try:
        parsed = yaml.safe_load(value) if value else ""
    except yaml.YAMLError as err:
        raise ConfigError(f"override {text!r}: value is not valid YAML: {err}") from None
    return path.split("."), parsed


def _apply(data: dict[str, Any], path: list[str], value: Any) -> None:
    node = data
    for part in path[:-1]:
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ConfigError(f"override {'.'.join(path)}: {part!r} is not a section")
        node = child
    node[path[-1]] = value


def load_config(type_: type[C], path: str | Path | None = None, overrides: list[str] = ()) -> C:
    """Read ``path`` (YAML, optional), apply ``overrides``, validate into ``type_``."""
    data: dict[str, Any] = {}
    where = "defaults"
    if path is not None:
        where = str(path)
        loaded = load_plain(Path(path), "config")
        if loaded is not None and not isinstance(loaded, dict):
            raise ConfigError(f"{path}: the top level must be a mapping of fields")
        data = loaded or {}
    for text in overrides:
        _apply(data, *parse_override(text))
    try:
        return msgspec.convert(data, type_)
    except msgspec.ValidationError as err:
        raise ConfigError(f"{where}: invalid {type_.__name__}: {err}") from None
