"""Scenario files: the shipped ones load; a bad one is refused naming its file, line, field, what is valid."""

from __future__ import annotations

import pytest

from cli.scenario import ScenarioError, find, load, shipped
from cli.scenario.load import vary_field
from common.errors import ConfigError
from common.messages import Fact, SetReleaseForce
from services.reactivity.library import BUILTIN_DIR

GOOD = """\
name: probe
scene: coaster
seed: 2
perturbations:
  - name: nudge
    what:
      type: MoveObject
      object: coaster
      delta: [0.0, 0.05, 0.0]
    when:
      after: {action: pick, step: close}
      delay_s: 0.2
    vary:
      what.delta.y: [0.03, 0.06]
success:
  outcome: ["bottle_coaster_distance_m <= 0.02", bottle_upright]
expect:
  rts: [object_localization]
  policies: [geom.adapt]
"""
"""Line numbers below refer to this text: 8 is `object: coaster`, 11 `after:`, 16 `outcome`."""


def _refusal(tmp_path, text: str) -> ScenarioError:
    path = tmp_path / "probe.yaml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as info:
        load(path)
    return info.value


def test_every_shipped_scenario_loads_with_its_goal_and_the_shipped_rts():
    names = {p.stem for p in shipped()}
    assert {"pour", "coaster", "coaster_handover", "plug", "plug_stuck", "estop"} <= names
    for path in shipped():
        loaded = load(path)
        assert loaded.scenario.name == path.stem
        assert loaded.goal, path
        assert loaded.library == [BUILTIN_DIR]
        assert set(loaded.scenario.expect.rts) <= set(loaded.rts)


def test_a_good_file_resolves_the_scene_goal_criteria_and_plot_object(tmp_path):
    path = tmp_path / "probe.yaml"
    path.write_text(GOOD)
    loaded = load(path)
    assert loaded.goal == [Fact("on", ("bottle", "coaster"))]
    assert [c.measure for c in loaded.criteria] == ["bottle_coaster_distance_m", "bottle_upright"]
    assert loaded.plot_object == "bottle"
    assert loaded.scenario.perturbations[0].when.after.step == "close"


def test_find_takes_a_shipped_name_or_a_path_and_lists_the_shipped_ones_otherwise(tmp_path):
    assert find("plug").name == "plug.yaml"
    with pytest.raises(ConfigError, match=r"shipped scenarios: .*coaster.*pour"):
        find("no_such_scenario")


@pytest.mark.parametrize(
    ("old", "new", "line", "field", "says"),
    [
        ("scene: coaster", "scene: coasterr", 2, "scene", "scenes: pour, coaster, coaster_handover, plug"),
        ("object: coaster", "object: mug", 8, "perturbations[0].what.object", "movable: bottle, coaster"),
        (
            "type: MoveObject",
            "type: Teleport",
            7,
            "perturbations[0].what.type",
            "expected one of: ObjectInHand",
        ),
        (
            "      delta:",
            "      delt: 1\n      delta:",
            9,
            "perturbations[0].what.delt",
            "object, pose, delta, slide_s",
        ),
        ("seed: 2", "seed: 2\nmodes: reactive", 4, "modes", "expected one of: name, description, scene"),
        ("rts: [object_localization]", "rts: [object_localisation]", 18, "expect.rts[0]", "unknown RT"),
        ("policies: [geom.adapt]", "policies: [geom.adjust]", 19, "expect.policies[0]", "geom.replan"),
        ("distance_m <= 0.02", "distance <= 0.02", 16, "success.outcome[0]", "bottle_coaster_distance_m"),
        ("action: pick", "action: pickup", 11, "perturbations[0].when.after.action", "pick, grasp, place"),
        ("      delay_s: 0.2", "      at_s: 1.0", 10, "perturbations[0].when", "exactly one of before_plan"),
        ("what.delta.y", "what.delta.w", 14, "perturbations[0].vary.what.delta.w", "fields: x, y, z"),
        ("[0.03, 0.06]", "[0.06, 0.03]", 14, "perturbations[0].vary.what.delta.y", "is empty"),
        ("seed: 2", "seed: 2\nmode: fast", 4, "mode", "between_steps, open_loop, reactive"),
        ("seed: 2", "seed: 2\nlibrary: [my_rts]", 4, "library[0]", "not a directory of RT files"),
        ("seed: 2", "seed: 2\ngoal: ['on(bottle, tray)']", 4, "goal[0]", "names 'tray'"),
    ],
)
def test_a_bad_field_is_refused_naming_file_line_field_and_what_is_valid(
    tmp_path, old, new, line, field, says
):
    assert old in GOOD
    err = _refusal(tmp_path, GOOD.replace(old, new, 1))
    assert (err.line, err.path) == (line, field), str(err)
    assert says in err.message, str(err)
    assert str(err).startswith(f"{tmp_path / 'probe.yaml'}:{line}: {field}: ")


def test_a_plug_perturbation_names_the_scenes_plugs(tmp_path):
    text = GOOD.replace("scene: coaster", "scene: plug").replace(
        "type: MoveObject\n      object: coaster\n      delta: [0.0, 0.05, 0.0]",
        "type: SetReleaseForce\n      plug: socket\n      force_n: 30",
    )
    err = _refusal(tmp_path, text.replace("    vary:\n      what.delta.y: [0.03, 0.06]\n", ""))
    assert (err.line, err.path) == (8, "perturbations[0].what.plug")
    assert "plugs: plug" in err.message


def test_an_rt_file_the_library_refuses_refuses_the_scenario_at_its_library_entry(tmp_path):
    rts = tmp_path / "rts"
    rts.mkdir()
    (rts / "broken.yaml").write_text("activation: always\nmonitoring: {function: nope, state: x}\n")
    err = _refusal(tmp_path, GOOD.replace("seed: 2", "seed: 2\nlibrary: [shipped, rts]"))
    assert (err.line, err.path) == (4, "library[1]")
    assert "broken.yaml" in err.message


def test_not_yaml_and_not_a_mapping_are_refused_with_the_line(tmp_path):
    assert "not valid YAML" in str(_refusal(tmp_path, GOOD.replace("seed: 2", "seed: [2")))
    assert "a scenario file is a mapping" in str(_refusal(tmp_path, "- just\n- a list\n"))


def test_vary_sets_a_nested_number_and_refuses_a_value_the_message_refuses():
    plug = load(find("plug")).scenario.perturbations[0]
    assert vary_field(plug, "what.force_n", 25.0).what == SetReleaseForce("plug", 25.0)
    with pytest.raises(ConfigError, match="force_n = -1 is not valid"):
        vary_field(plug, "what.force_n", -1.0)
    with pytest.raises(ConfigError, match="not a number"):
        vary_field(plug, "what.plug", 1.0)
