"""The examples of docs/reaction_templates.md run: the new monitoring function and the new RT."""

from __future__ import annotations

import re
import textwrap

import msgspec

from common.messages import Pose, Vec3
from common.procs import ROOT
from tests.services.reactivity.builders import PERIOD_NS, engine, expected, observed, requests, write_rt

DOC = ROOT / "docs" / "reaction_templates.md"


def _block(after: str, language: str) -> str:
    text = DOC.read_text().split(after, 1)[1]
    return re.search(rf"```{language}\n(.*?)```", text, re.S)[1]


def test_the_documented_monitoring_function_works_from_an_rt_that_names_it(tmp_path, monkeypatch):
    (tmp_path / "speed_example.py").write_text(_block("## Writing a new monitoring function", "python"))
    monkeypatch.syspath_prepend(str(tmp_path))
    write_rt(
        tmp_path / "rts",
        "speed",
        'activation: "expected: bound(?object, ?hand)"\n'
        "monitoring:\n  function: speed_example:SpeedLimit\n  state: ee_speed(?hand)\n"
        "reaction: {trigger: [exec.halt]}\nparameters: {default: {max_m_s: 1.0}}\n",
    )
    eng = engine(tmp_path / "rts", builtin=False)
    eng.handle(expected("pick"))
    slow = [observed(i * PERIOD_NS) for i in range(5)]
    assert requests([m for o in slow for m in eng.handle(o)]) == []
    fast = msgspec.structs.replace(
        observed(5 * PERIOD_NS), end_effectors={"right": Pose(position=Vec3(0.31, 0, 0.1))}
    )
    (req,) = requests(eng.handle(fast))
    assert req.policy == "exec.halt" and req.triggers[0].detail == "right moves too fast"


def test_the_documented_rt_loads(tmp_path):
    write_rt(tmp_path, "upright", textwrap.dedent(_block("## Writing a new RT", "yaml")))
    eng = engine(tmp_path)
    assert "upright" in eng.library.rts
