"""Loading RT files: the shipped four, a user's own directory, and precise refusals."""

from __future__ import annotations

import re

import pytest

from services.reactivity.errors import RtFileError
from services.reactivity.library import BUILTIN_DIR, load_file, load_library
from services.reactivity.monitors import PoseDeviation
from tests.services.reactivity.builders import SYMBOLIC_RT, write_rt

GOOD = """\
activation: "expected: bound(?object, ?hand)"
monitoring:
  function: pose_deviation
  state: in_hand(?object, ?hand)
reaction:
  trigger: [geom.adapt, geom.replan]
parameters:
  default:
    position_m: 0.02
  actions:
    pour:
      params: {position_m: 0.01}
      args:
        - match: {target: narrow_bottle}
          params: {position_m: 0.005}
"""


def test_the_shipped_library_holds_the_papers_four_rts():
    library = load_library([BUILTIN_DIR])
    assert library.errors == []
    assert set(library.rts) == {"in_hand", "object_localization", "estop", "disconnect"}
    modes = {name: rt.mode for name, rt in library.rts.items()}
    assert modes == {
        "in_hand": "condition",
        "object_localization": "condition",
        "estop": "always",
        "disconnect": "explicit",
    }


def test_in_hand_and_object_localization_reuse_one_function_and_one_ladder():
    rts = load_library([BUILTIN_DIR]).rts
    in_hand, located = rts["in_hand"], rts["object_localization"]
    assert in_hand.function is located.function is PoseDeviation
    assert in_hand.template.reaction.trigger == located.template.reaction.trigger


def test_an_rt_from_a_users_directory_loads_beside_the_shipped_ones(tmp_path):
    write_rt(tmp_path, "upright", SYMBOLIC_RT)
    library = load_library([BUILTIN_DIR, tmp_path])
    assert library.errors == [] and "upright" in library.rts


def _refusal(tmp_path, text: str, name: str = "bad") -> RtFileError:
    path = write_rt(tmp_path, name, text)
    with pytest.raises(RtFileError) as info:
        load_file(path)
    assert info.value.file == str(path)
    assert str(info.value).startswith(f"{path}:{info.value.line}: ")
    return info.value


def _edit(old: str, new: str) -> str:
    assert old in GOOD
    return GOOD.replace(old, new)


@pytest.mark.parametrize(
    ("text", "line", "path", "expected"),
    [
        (
            _edit("position_m: 0.02", "position_m: tight"),
            9,
            "parameters.default.position_m",
            "Expected `float`, got `str`",
        ),
        (
            _edit("geom.replan]", "geom.replanx]"),
            6,
            "reaction.trigger[1]",
            "Invalid enum value 'geom.replanx'",
        ),
        (
            _edit("  state:", "  stat:"),
            4,
            "monitoring.stat",
            "unknown field; expected one of: function, state",
        ),
        (
            _edit("function: pose_deviation", "function: pose_deviatoin"),
            3,
            "monitoring.function",
            "registered: fact, learned_failure, pose_deviation, signal_drop",
        ),
        (
            _edit("in_hand(?object, ?hand)", "in_hand(?object)"),
            4,
            "monitoring.state",
            "expected in_hand(object, hand)",
        ),
        (
            _edit("in_hand(?object, ?hand)", "in_hand(?object, ?arm)"),
            4,
            "monitoring.state",
            "?arm not bound by the activation",
        ),
        (
            _edit("bound(?object, ?hand)", "bound(?object, ?hand"),
            1,
            "activation",
            "column 31: expected ',' or ')'",
        ),
        (
            _edit("[geom.adapt, geom.replan]", "[geom.replan, geom.adapt]"),
            6,
            "reaction.trigger[1]",
            "a ladder escalates: geom.adapt does not come after geom.replan",
        ),
        (
            _edit("    position_m: 0.02", "    position_mm: 0.02"),
            9,
            "parameters.default.position_mm",
            "pose_deviation has no parameter 'position_mm'; expected one of: debounce_s, position_m",
        ),
        (
            _edit("    position_m: 0.02", "    debounce_s: 0.1"),
            8,
            "parameters.default",
            "pose_deviation needs position_m",
        ),
        (
            _edit("{position_m: 0.005}", "{position_m: -1}"),
            15,
            "parameters.actions.pour.args[0].params.position_m",
            "expected a value in [0, 10]",
        ),
        (
            _edit("{target: narrow_bottle}", '{"?vessel": narrow_bottle}'),
            14,
            "parameters.actions.pour.args[0].match.?vessel",
            "?vessel is not a variable of this RT",
        ),
        (
            _edit("{position_m: 0.01}", "{position_m: [1]}"),
            12,
            "parameters.actions.pour.params.position_m",
            "Expected `float`, got `array`",
        ),
        (
            _edit("  trigger: [geom.adapt, geom.replan]", "  trigger: [geom.adapt]\n  timeout_s: 3"),
            7,
            "reaction.timeout_s",
            "timeout reactions are for explicit RTs",
        ),
        (_edit("monitoring:", "monitoring: [\n"), 5, "", "not valid YAML: expected ',' or ']'"),
    ],
    ids=lambda v: v if isinstance(v, str) and "\n" not in v and len(v) < 50 else None,
)
def test_a_broken_rt_is_refused_with_its_file_line_field_and_what_was_expected(
    tmp_path, text, line, path, expected
):
    err = _refusal(tmp_path, text)
    assert (err.line, err.path) == (line, path), str(err)
    assert expected in err.message, str(err)


def test_a_missing_section_is_reported_at_the_top_level(tmp_path):
    err = _refusal(tmp_path, "activation: always\nmonitoring: {function: fact, state: estop}\n")
    assert err.line == 1 and re.search("missing required field `reaction`", err.message)


def test_one_bad_file_never_hides_the_good_ones(tmp_path):
    write_rt(tmp_path, "a_good", GOOD)
    write_rt(tmp_path, "b_bad", _edit("position_m: 0.02", "position_m: tight"))
    write_rt(tmp_path, "c_good", SYMBOLIC_RT)
    library = load_library([tmp_path])
    assert set(library.rts) == {"a_good", "c_good"}
    assert [e.file for e in library.errors] == [str(tmp_path / "b_bad.yaml")]


def test_two_rts_of_one_name_are_refused_naming_the_first(tmp_path):
    write_rt(tmp_path, "in_hand", GOOD)
    library = load_library([BUILTIN_DIR, tmp_path])
    (err,) = library.errors
    assert err.path == "name" and str(BUILTIN_DIR / "in_hand.yaml") in err.message
