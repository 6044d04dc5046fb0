"""``rtamp rt check|list|explain|schema`` on the shipped library and on a user's directory."""

from __future__ import annotations

import json

import jsonschema
import yaml
from typer.testing import CliRunner

from cli.main import app
from services.reactivity.library import BUILTIN_DIR
from tests.services.reactivity.builders import SYMBOLIC_RT, write_rt

runner = CliRunner()


def rtamp(*args: str):
    return runner.invoke(app, ["rt", *args])


def test_check_passes_on_the_shipped_library():
    done = rtamp("check")
    assert done.exit_code == 0, done.output
    assert "4 RT(s) valid, 0 refused" in done.output


def test_check_fails_on_a_broken_file_naming_file_line_and_field(tmp_path):
    write_rt(tmp_path, "good", SYMBOLIC_RT)
    bad = write_rt(tmp_path, "bad", SYMBOLIC_RT.replace("function: fact", "function: facts"))
    done = rtamp("check", str(tmp_path))
    assert done.exit_code == 1
    assert f"{bad}:5: monitoring.function: no monitoring function 'facts'" in done.output
    assert "5 RT(s) valid, 1 refused" in done.output


def test_check_of_a_missing_directory_says_so(tmp_path):
    done = rtamp("check", str(tmp_path / "nope"))
    assert done.exit_code == 2 and "not a directory of RT files" in done.output


def test_list_shows_each_rt_with_its_function_and_ladders(tmp_path):
    write_rt(tmp_path, "upright", SYMBOLIC_RT)
    done = rtamp("list", str(tmp_path), "--json")
    assert done.exit_code == 0, done.output
    rows = {r["name"]: r for r in json.loads(done.output)}
    assert set(rows) == {"in_hand", "object_localization", "estop", "disconnect", "upright"}
    assert (
        rows["disconnect"]["timeout"] == ["symb.replan", "teleop.error"]
        and rows["disconnect"]["timeout_s"] == 1.5
    )
    assert rows["object_localization"]["function"] == rows["in_hand"]["function"] == "pose_deviation"


def test_explain_gives_the_parameter_set_in_effect_and_its_level():
    done = rtamp("explain", "in_hand", "--action", "pour", "--arg", "r=narrow_bottle", "--json")
    assert done.exit_code == 0, done.output
    out = json.loads(done.output)
    assert out["parameters"]["position_m"] == 0.006
    assert out["sources"]["position_m"] == "actions.pour.args[0]"
    assert out["sources"]["debounce_s"] == "default"
    assert out["level"] == "actions.pour.args[0]"
    pick = json.loads(rtamp("explain", "in_hand", "--action", "pick", "--json").output)
    assert pick["parameters"]["position_m"] == 0.03 and pick["level"] == "default"


def test_explain_matches_bindings_and_prints_a_table():
    done = rtamp("explain", "object_localization", "--action", "place", "--bind", "?object=coaster")
    assert done.exit_code == 0, done.output
    assert "actions.place.args[0]" in done.output and "0.005" in done.output


def test_explain_of_an_unknown_rt_lists_the_loaded_ones():
    done = rtamp("explain", "in_hands", "--action", "pour")
    assert done.exit_code == 2 and "loaded: disconnect, estop, in_hand, object_localization" in done.output


def test_schema_validates_the_shipped_rts_and_refuses_a_typo():
    schema = json.loads(rtamp("schema").output)
    for path in BUILTIN_DIR.glob("*.yaml"):
        jsonschema.validate(yaml.safe_load(path.read_text()), schema)
    broken = yaml.safe_load(SYMBOLIC_RT) | {"reactoin": {}}
    assert not jsonschema.Draft202012Validator(schema).is_valid(broken)
