"""A stack fuzzed on every subscribed key comes back: nothing crashes, every bad payload is counted where
it arrived, and the services are ready and the planner answering again (no time asserted: the bench
prints those against its 5 s target)."""

from __future__ import annotations

import random

import pytest

from benchmarks.fuzz import example, payloads, run
from common import codec
from common.errors import DecodeError
from common.topics import TOPICS


@pytest.mark.parametrize("topic", TOPICS.values(), ids=list(TOPICS))
def test_no_fuzzed_payload_decodes_as_the_type_its_encoding_names(topic):
    rng = random.Random(0)
    kinds = set()
    for kind, payload, said in payloads(topic.type, rng, 80):
        kinds.add(kind)
        if said != topic.type.__name__:  # refused by its encoding before any decoding
            assert kind == "wrong type"
            continue
        with pytest.raises(DecodeError):
            codec.decode(payload, topic.type)
    assert kinds == {"random", "truncated", "wrong type", "broken field"}
    codec.encode(example(topic.type))


def test_a_fuzzed_stack_counts_every_bad_payload_and_comes_back_ready():
    figures = run(per_key=120)["fuzz"]
    assert figures["crashes"] == 0, figures
    assert figures["payloads"] == figures["keys"] * 120 and figures["keys"] >= 20
    assert figures["rejected"] == figures["expected"], figures
    assert figures["ready_after_s"] >= 0 and figures["planner_answer_s"] > 0
