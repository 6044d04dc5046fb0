"""The campaign's results on disk: a rerun skips what is done, survives a cut line, refuses other settings."""

from __future__ import annotations

import pytest

from cli.campaign.plan import EpisodeKey
from cli.campaign.store import Record, ScenarioRef, Settings, Store, StoreError, scenario_ref
from cli.scenario import RunResult, find, load
from cli.scenario.result import PlanEnd, Reactions

PLUG = [ScenarioRef("plug", "/x/plug.yaml", "ab12")]
SETTINGS = Settings(scenarios=PLUG, modes=["reactive"], episodes=3, controls=1, seed=0)


def _record(index: int, success: bool = True) -> Record:
    result = RunResult(
        scenario="plug",
        file="/x/plug.yaml",
        mode="reactive",
        seed=index,
        success=success,
        outcome={"success": float(success)},
        criteria=[],
        plan=PlanEnd("finished"),
        reactions=Reactions(),
        latency=[],
        perturbations=[],
        expected={},
        errors=[],
        sim_s=3.0,
        wall_s=2.0,
    )
    key = EpisodeKey("plug", "reactive", "perturbed", index)
    return Record(key=key, seed=index, draws={"release force/what.force_n": 20.0 + index}, result=result)


def _append(out, *records: Record) -> None:
    with Store(out, SETTINGS) as store:
        for record in records:
            store.append(record)


def test_a_rerun_with_the_same_settings_knows_what_is_done(tmp_path):
    with Store(tmp_path, SETTINGS) as store:
        assert store.done == set() and (tmp_path / "campaign.json").is_file()
    _append(tmp_path, _record(0), _record(1, success=False))
    with Store(tmp_path, SETTINGS) as again:
        assert again.done == {EpisodeKey("plug", "reactive", "perturbed", i) for i in (0, 1)}
        assert [r.result.success for r in again.records] == [True, False]
        assert again.records[0].draws == {"release force/what.force_n": 20.0}
        assert again.warnings == []


def test_a_last_line_cut_short_is_dropped_with_a_warning_and_appending_goes_on(tmp_path):
    _append(tmp_path, _record(0))
    results = tmp_path / "results.jsonl"
    whole = results.read_bytes()
    results.write_bytes(whole + whole[: len(whole) // 2])  # a kill in the middle of the second write
    with Store(tmp_path, SETTINGS) as again:
        assert [str(r.key) for r in again.records] == ["plug/reactive/perturbed/0"]
        (warning,) = again.warnings
        assert "results.jsonl:2: the last line was cut short" in warning
        again.append(_record(1))
    with Store(tmp_path, SETTINGS) as store:
        assert [r.key.index for r in store.records] == [0, 1]
    assert results.read_bytes().count(b"\n") == 2


def test_a_last_line_without_its_line_break_is_kept_and_the_next_starts_a_line(tmp_path):
    _append(tmp_path, _record(0))
    results = tmp_path / "results.jsonl"
    results.write_bytes(results.read_bytes().rstrip(b"\n"))
    with Store(tmp_path, SETTINGS) as again:
        assert len(again.records) == 1 and again.warnings == []
        again.append(_record(1))
    with Store(tmp_path, SETTINGS) as store:
        assert [r.key.index for r in store.records] == [0, 1]


def test_a_damaged_line_before_the_last_is_refused_with_its_line_number(tmp_path):
    _append(tmp_path, _record(0))
    results = tmp_path / "results.jsonl"
    results.write_bytes(b'{"key": 3}\n' + results.read_bytes())
    with pytest.raises(StoreError, match=r"results.jsonl:1: a damaged result"):
        Store(tmp_path, SETTINGS)


def test_another_campaigns_settings_are_refused_naming_what_differs(tmp_path):
    _append(tmp_path, _record(0))
    other = Settings(scenarios=PLUG, modes=["reactive"], episodes=5, controls=1, seed=0)
    with pytest.raises(StoreError, match=r"another campaign \(episodes 3 there, 5 now\).*another --out"):
        Store(tmp_path, other)
    edited = [ScenarioRef("plug", "/x/plug.yaml", "cd34")]
    changed = Settings(scenarios=edited, modes=["reactive"], episodes=3, controls=1, seed=0)
    with pytest.raises(StoreError, match="scenario plug changed"):
        Store(tmp_path, changed)


def test_a_second_campaign_process_on_the_same_directory_is_refused_while_the_first_runs(tmp_path):
    with Store(tmp_path, SETTINGS), pytest.raises(StoreError, match="another rtamp campaign is running on"):
        Store(tmp_path, SETTINGS)
    with Store(tmp_path, SETTINGS) as after:
        assert after.records == []


def test_a_scenario_is_known_by_its_content_not_by_its_comments(tmp_path):
    text = find("plug").read_text()
    commented, edited = tmp_path / "commented" / "plug.yaml", tmp_path / "edited" / "plug.yaml"
    for path, content in ((commented, "# a note\n" + text), (edited, text.replace("30.0", "31.0"))):
        path.parent.mkdir()
        path.write_text(content)
    shipped = scenario_ref(load(find("plug")))
    assert scenario_ref(load(commented)).digest == shipped.digest
    assert scenario_ref(load(edited)).digest != shipped.digest
