"""Random executions collected in the twin: labels in the plan's order, a manifest that matches the arrays,
the same data for the same seed; demonstrations without labels; the command line."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

from cli.detector.collect.collector import collect, prepare_out
from cli.detector.collect.config import CollectConfig, DemoConfig
from cli.detector.collect.demos import record_demos
from cli.detector.collect.episode import Recorder
from cli.detector.collect.faults import FAILURE_KINDS, draw_fault
from cli.detector.collect.store import DEMOS_FILE, MANIFEST, load_dataset, load_datasets, load_demos
from cli.detector.collect.tasks import draw_task
from cli.main import app
from common.errors import ConfigError
from services.detector.errors import DatasetError
from services.detector.labels import IDLE, label_map
from services.planner.templates import load_template_params
from tests.services.detector.tiny import write_tiny_dataset

PLUG = CollectConfig(episodes=2, seed=3, scenes={"plug": 1.0}, failure_rate=1.0, episodes_per_shard=1)
"""Two unplugging episodes, each with a fault: the shortest plans the collector makes."""


@pytest.fixture(scope="module")
def plug_data(tmp_path_factory, hybrid):
    out = tmp_path_factory.mktemp("plug")
    collect(PLUG, out, planner=hybrid)
    return load_dataset(out)


def _runs(labels: np.ndarray) -> list[int]:
    edges = np.flatnonzero(np.diff(labels)) + 1
    return [int(labels[0]), *(int(labels[i]) for i in edges)]


def _expected_runs(actions: list[str]) -> list[int]:
    """The labels a plan of ``actions`` ("grasp(right, plug, socket)") runs through, from idle to idle."""
    labels = label_map()
    sequence = [IDLE]
    for action in actions:
        sequence += list(labels.steps[action.split("(")[0]].values())
    sequence.append(IDLE)
    indices = [labels.index(label) for label in sequence]
    return [x for i, x in enumerate(indices) if i == 0 or x != indices[i - 1]]


def test_samples_are_labelled_in_the_order_the_plan_ran_its_actions(plug_data):
    for entry in plug_data.manifest["episodes"]:
        labels = plug_data.labels[plug_data.episodes == entry["index"]]
        assert entry["plan_end"] == "finished"
        assert _runs(labels) == _expected_runs(entry["actions"])


def test_the_manifest_matches_the_arrays(plug_data):
    manifest, ex = plug_data.manifest, plug_data.executions
    counts = manifest["counts"]
    assert plug_data.features.shape == (counts["samples"], len(manifest["features"]))
    assert plug_data.features.dtype == np.float32
    by_label = np.bincount(plug_data.labels, minlength=len(manifest["labels"]))
    assert dict(zip(manifest["labels"], by_label.tolist(), strict=True)) == counts["samples_by_label"]
    assert [e["samples"] for e in manifest["episodes"]] == np.bincount(plug_data.episodes).tolist()
    features, labels = plug_data.episode(1)
    assert features.shape == (manifest["episodes"][1]["samples"], 103) and len(labels) == len(features)
    assert len(ex) == counts["executions"] == sum(s["executions"] for s in manifest["shards"])
    for label, row in counts["by_label"].items():
        mine = ex.label == manifest["labels"].index(label)
        assert (row["executions"], row["success"]) == (mine.sum(), (mine & ex.success).sum())
    for i in range(len(ex)):
        assert (plug_data.labels[ex.start[i] : ex.stop[i]] == ex.label[i]).all()
    covered = np.concatenate([np.arange(a, b) for a, b in zip(ex.start, ex.stop, strict=True)])
    assert sorted(covered.tolist()) == np.flatnonzero(plug_data.labels != 0).tolist()


def test_each_fault_is_aimed_at_an_execution_the_twin_judged_failed(plug_data):
    ex, manifest = plug_data.executions, plug_data.manifest
    aimed = np.flatnonzero(ex.fault >= 0)
    assert (
        len(aimed)
        == PLUG.episodes
        == len([e for e in manifest["episodes"] if e["fault"]["fired"]["applied"]])
    )
    assert not ex.success[aimed].any()
    assert {FAILURE_KINDS[k] for k in ex.fault[aimed]} <= {"missed_grasp", "stuck"}
    assert all(reason for reason in ex.reason[~ex.success])
    assert plug_data.trajectory(int(aimed[0])).shape[1] == len(manifest["features"])


def test_the_same_seed_gives_the_same_arrays(plug_data, tmp_path, hybrid):
    collect(PLUG, tmp_path, planner=hybrid)
    again = load_dataset(tmp_path)
    for name in ("features", "labels", "episodes", "t_ns"):
        assert np.array_equal(getattr(again, name), getattr(plug_data, name)), name
    for name, column in again.executions._asdict().items():
        assert np.array_equal(column, getattr(plug_data.executions, name)), name
    first, second = (dict(m, timing=None) for m in (plug_data.manifest, again.manifest))
    assert first == second


def test_demonstrations_are_stored_without_labels_and_their_segments_kept_aside(tmp_path, hybrid):
    record_demos(DemoConfig(n=1, seed=2), tmp_path, planner=hybrid)
    with np.load(tmp_path / DEMOS_FILE) as npz:
        assert sorted(npz.files) == ["demo", "features", "t_ns"]
    demos = load_demos(tmp_path)
    (trajectory,), (segments,) = demos.trajectories, demos.segments
    assert [s.label for s in segments] == ["idle", "move", "pick", "transport", "place", "idle"]
    assert segments[-1].stop == len(trajectory) == len(demos.t_ns[0])
    speeds = demos.manifest["demos"][0]["speed"]
    assert len(speeds) == 2 and all(0.85 <= f <= 1.3 for f in speeds)


def test_a_directory_that_is_no_dataset_is_refused(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(DatasetError, match="is not empty; choose another --out or pass --force"):
        prepare_out(tmp_path, force=False)
    with pytest.raises(DatasetError, match=r"no manifest\.json: not a dataset"):
        prepare_out(tmp_path, force=True)
    with pytest.raises(DatasetError, match=r"has no manifest\.json"):
        load_dataset(tmp_path)


runner = CliRunner()


def test_the_command_line_collects_a_tiny_dataset(tmp_path):
    """Seed 6's first episode unplugs: the quickest plan there is."""
    out = tmp_path / "data"
    done = runner.invoke(app, ["detector", "collect", "--episodes", "1", "--seed", "6", "--out", str(out)])
    assert done.exit_code == 0, done.output
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["counts"]["episodes"] == 1 and manifest["config"]["seed"] == 6
    assert "actions" in done.output and "injected faults" in done.output and str(out) in done.output
    again = runner.invoke(app, ["detector", "collect", "--episodes", "1", "--out", str(out)])
    assert again.exit_code == 2 and "not empty" in again.output


def test_the_command_line_injects_only_the_fault_kinds_asked_for(tmp_path):
    """Seed 6's first episode unplugs, which allows a missed grasp or a stuck plug: asked for, stuck."""
    out = tmp_path / "data"
    args = ["--episodes", "1", "--seed", "6", "--failure-rate", "1", "--fault", "stuck", "--out", str(out)]
    done = runner.invoke(app, ["detector", "collect", *args])
    assert done.exit_code == 0, done.output
    data = load_dataset(out)
    assert data.manifest["config"]["faults"] == ["stuck"]
    aimed = data.executions.fault[data.executions.fault >= 0]
    assert [FAILURE_KINDS[k] for k in aimed] == ["stuck"]
    refused = runner.invoke(app, ["detector", "collect", "--fault", "fall", "--out", str(tmp_path / "x")])
    assert refused.exit_code == 2 and "fault kinds must be a non-empty collection of" in refused.output
    assert "'fall'" in refused.output and not (tmp_path / "x").exists()


@pytest.mark.parametrize(
    ("option", "value", "message"),
    [("--failure-rate", "1.5", "less than or equal to 1"), ("--workers", "0", "greater than or equal to 1")],
)
def test_the_command_line_refuses_a_bad_option_naming_it(tmp_path, option, value, message):
    done = runner.invoke(app, ["detector", "collect", "--out", str(tmp_path / "x"), option, value])
    assert done.exit_code == 2
    assert option in done.output and message in done.output
    assert not (tmp_path / "x").exists()


def test_a_shard_lacking_an_array_is_refused_naming_it(plug_data, tmp_path):
    copy = tmp_path / "damaged"
    shutil.copytree(plug_data.path, copy)
    shard = copy / plug_data.manifest["shards"][0]["file"]
    with np.load(shard, allow_pickle=False) as npz:
        kept = {key: npz[key] for key in npz.files if key != "exec_success"}
    np.savez_compressed(shard, **kept)
    with pytest.raises(DatasetError, match=rf"{shard.name}: lacks the arrays exec_success"):
        load_dataset(copy)
    assert plug_data.executions.rt is not None, "the collector records which RTs fired"


def test_an_object_in_the_way_makes_the_move_to_it_fail_by_the_twins_ground_truth(hybrid):
    recorder = Recorder(hybrid)
    rng = np.random.default_rng(4)
    plan = recorder.prepare(draw_task(rng, {"pour": 1.0}), plan_id="in-the-way")
    approach = load_template_params().approach_axis
    fault = draw_fault(rng, plan.actions, recorder.sim.scene.movable, approach, kinds=["in_the_way"])
    assert (fault.kind, plan.actions[fault.action].name, fault.label) == ("in_the_way", "pick", "move")
    episode = recorder.record(plan, fault=fault)
    aimed = [e for e in episode.executions if e.fault == "in_the_way"]
    assert len(aimed) == 1 and (aimed[0].label, aimed[0].action) == ("move", fault.action)
    assert not aimed[0].success
    assert "pushed" in aimed[0].reason or "from its goal" in aimed[0].reason
    for kinds in (["fall"], [], "in_the_way"):
        with pytest.raises(ConfigError, match="fault kinds must be a non-empty collection"):
            draw_fault(rng, plan.actions, recorder.sim.scene.movable, approach, kinds=kinds)


def test_several_datasets_load_as_one_with_their_episodes_numbered_on(tmp_path):
    first = load_dataset(write_tiny_dataset(tmp_path / "a", episodes=4, seed=0))
    second = load_dataset(write_tiny_dataset(tmp_path / "b", episodes=2, seed=1))
    both = load_datasets([first.path, second.path])
    assert np.unique(both.episodes).tolist() == list(range(6))
    sources = [(s["path"], s["config"]["seed"]) for s in both.sources]
    assert sources == [(str(first.path), 0), (str(second.path), 1)]
    assert np.array_equal(both.episode(4)[0], second.episode(0)[0])
    assert [e["index"] for e in both.manifest["episodes"]] == list(range(6))
    assert both.manifest["episodes"][4]["samples"] == len(second.episode(0)[0])
    k = len(first.executions)
    assert len(both.executions) == k + len(second.executions)
    for i in range(len(second.executions)):
        assert np.array_equal(both.trajectory(k + i), second.trajectory(i))
        assert both.executions.success[k + i] == second.executions.success[i]
        assert both.executions.episode[k + i] == second.executions.episode[i] + 4
    assert "sources" not in load_datasets([first.path]).manifest, "one directory loads as it is"


def test_datasets_given_twice_or_of_other_features_are_not_loaded_together(tmp_path):
    first = write_tiny_dataset(tmp_path / "a")
    with pytest.raises(DatasetError, match="is given more than once"):
        load_datasets([first, tmp_path / "." / "a"])
    other = write_tiny_dataset(tmp_path / "b")
    manifest = json.loads((other / MANIFEST).read_text())
    (other / MANIFEST).write_text(json.dumps({**manifest, "features": [f"x{i}" for i in range(6)]}))
    with pytest.raises(DatasetError, match=r"b and .*a differ in their features"):
        load_datasets([first, other])
