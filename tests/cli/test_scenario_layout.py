"""The shipped Foxglove layout shows channels a run's MCAP has: recorded topics and the recorder's views."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

from common.recording.channels import view_topic
from common.topics import TOPICS

LAYOUT = Path(__file__).resolve().parents[2] / "deploy" / "foxglove_layout.json"
VIEWS = {view_topic("sim", v) for v in ("tf", "scene", "robot", "robot_tf", "log")}
RECORDED = {topic.key("sim") for topic in TOPICS.values()}


def _panels(node) -> Iterator[str]:
    """Panel ids a layout tree names."""
    if isinstance(node, str):
        yield node
    elif isinstance(node, dict):
        yield from _panels(node["first"])
        yield from _panels(node["second"])


def _topics(config: dict) -> Iterator[str]:
    for key in ("topicPath", "topicToRender"):
        if key in config:
            yield config[key]
    yield from config.get("topics", {})
    for path in config.get("paths", []):
        yield path["value"].partition(".")[0]


def test_every_panel_of_the_layout_is_configured_and_every_tab_too():
    layout = json.loads(LAYOUT.read_text())
    configs = layout["configById"]
    named = set(_panels(layout["layout"]))
    for panel in [p for p in named if p.startswith("Tab!")]:
        for tab in configs[panel]["tabs"]:
            named |= set(_panels(tab["layout"]))
    assert named == set(configs)


def test_the_layout_shows_only_channels_a_recording_has_and_covers_scene_states_plans_reactions_logs():
    configs = json.loads(LAYOUT.read_text())["configById"]
    shown = {topic for config in configs.values() for topic in _topics(config)}
    assert shown <= RECORDED | VIEWS, shown - RECORDED - VIEWS
    wanted = {"/sim/scene", "/sim/robot", "/sim/log", "rt/sim/twin/observed", "rt/sim/executor/expected"}
    wanted |= {"rt/sim/planner/plan", "rt/sim/planner/update", "rt/sim/reactivity/reaction"}
    assert wanted <= shown
