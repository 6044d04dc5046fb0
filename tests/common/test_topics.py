"""Key expressions come from one module and refuse segments that would change their meaning."""

from __future__ import annotations

import pytest

from common.errors import KeyError_
from common.messages import MESSAGE_TYPES, Health, ObservedState
from common.topics import (
    OBSERVED,
    TOPICS,
    alive_key,
    alive_pattern,
    health_pattern,
    health_topic,
    key,
    robot_pattern,
    topic_by_key,
)


def test_keys_follow_the_robot_service_topic_layout():
    assert key("sim", "twin", "observed") == "rt/sim/twin/observed"
    assert OBSERVED.key("left_robot") == "rt/left_robot/twin/observed"
    assert OBSERVED.type is ObservedState


def test_liveliness_tokens_sit_under_a_verbatim_chunk():
    assert alive_key("sim", "twin") == "rt/sim/@alive/twin"
    assert alive_pattern() == "rt/*/@alive/*"
    assert robot_pattern("sim") == "rt/sim/**"


@pytest.mark.parametrize("segment", ["", "a/b", "*", "**", "x$y", "@alive", "what?", "#"])
def test_segments_that_are_wildcards_or_verbatim_are_refused(segment):
    with pytest.raises(KeyError_):
        key(segment, "twin", "observed")


def test_every_catalogued_topic_carries_a_registered_type_and_its_own_key():
    for topic_id, topic in TOPICS.items():
        assert topic.id == topic_id
        assert MESSAGE_TYPES[topic.type.__name__] is topic.type
        assert topic_by_key(topic.key("sim")) == topic


def test_health_topics_resolve_for_any_service():
    assert topic_by_key("rt/sim/recorder/health") == health_topic("recorder")
    assert health_topic("twin").type is Health
    assert topic_by_key("rt/sim/twin/nothing") is None
    assert topic_by_key("other/sim/twin/observed") is None


def test_one_health_pattern_reaches_every_service_of_a_robot():
    assert health_pattern("sim") == "rt/sim/*/health"
    with pytest.raises(KeyError_):
        health_pattern("*")
