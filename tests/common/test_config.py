"""Configs are strict: a typo or a wrong value names the field and the file."""

from __future__ import annotations

import pytest

from common.config import ServiceConfig, load_config
from common.errors import ConfigError


def test_defaults_need_no_file():
    cfg = load_config(ServiceConfig)
    assert cfg.robot == "sim" and cfg.bus.router == "tcp/127.0.0.1:7447"


def test_file_and_overrides_combine_with_overrides_last(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("robot: justin\nbus:\n  router: tcp/127.0.0.1:9000\n")
    cfg = load_config(ServiceConfig, path, ["bus.router=tcp/127.0.0.1:9001", "health_period_s=0.5"])
    assert (cfg.robot, cfg.bus.router, cfg.health_period_s) == ("justin", "tcp/127.0.0.1:9001", 0.5)


def test_unknown_field_is_named_with_its_path(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("bus:\n  routr: tcp/127.0.0.1:9000\n")
    with pytest.raises(ConfigError, match=r"c\.yaml.*unknown field `routr` - at `\$\.bus`"):
        load_config(ServiceConfig, path)


def test_wrong_value_type_is_named():
    with pytest.raises(ConfigError, match=r"Expected `int`.*\$\.bus\.lease_ms"):
        load_config(ServiceConfig, None, ["bus.lease_ms=soon"])


def test_lease_below_the_minimum_is_refused():
    with pytest.raises(ConfigError, match=r">= 100.*lease_ms"):
        load_config(ServiceConfig, None, ["bus.lease_ms=5"])


@pytest.mark.parametrize("text", ["robot", "=x", "bus.router"])
def test_malformed_override_is_explained(text):
    with pytest.raises(ConfigError, match=r"field\.path=value"):
        load_config(ServiceConfig, None, [text])


def test_missing_and_non_mapping_files_are_clear_errors(tmp_path):
    with pytest.raises(ConfigError, match="cannot read config"):
        load_config(ServiceConfig, tmp_path / "none.yaml")
    listed = tmp_path / "list.yaml"
    listed.write_text("- a\n- b\n")
    with pytest.raises(ConfigError, match="top level must be a mapping"):
        load_config(ServiceConfig, listed)
