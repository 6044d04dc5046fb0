"""The rule-based baseline: thresholds fitted from successes, failures past them flagged, on made-up
feature vectors and on a tiny dataset collected in the twin."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from cli.detector.collect.collector import collect
from cli.detector.collect.config import CollectConfig
from cli.detector.collect.store import load_dataset, load_datasets
from cli.detector.evaluate.benchmark import fit_baseline
from services.detector.baseline import CHECKS, Baseline, check_values
from services.detector.errors import DatasetError, DetectorError
from services.detector.features import features_for
from services.detector.metrics import auroc

NAMES = features_for("openarm").names


def _vectors(n: int, *, in_hand: float, rise: float, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """n picks: the object ``in_hand`` m from the right hand at the end, ``rise`` m above its start."""
    start, end = np.zeros((n, len(NAMES))), np.zeros((n, len(NAMES)))
    index = {name: i for i, name in enumerate(NAMES)}
    for v in (start, end):
        v[:, index["object.present"]] = 1.0
        v[:, index["object_in_left.x"]] = 0.5
    start[:, index["object.z"]] = 0.1
    end[:, index["object.z"]] = 0.1 + rise + rng.normal(0, 0.002, n)
    end[:, index["object_in_right.x"]] = in_hand + rng.normal(0, 0.002, n)
    return start, end


def test_thresholds_are_quantiles_of_the_successes_and_failures_fall_past_them():
    rng = np.random.default_rng(0)
    start, end = _vectors(50, in_hand=0.01, rise=0.05, rng=rng)
    baseline = Baseline(NAMES, quantile=0.9).fit(
        start, end, ["pick"] * 50, ["bottle"] * 50, np.ones(50, bool)
    )
    values = check_values("pick", NAMES, start, end)
    fitted = baseline.fitted[("pick", "bottle")]
    assert fitted.threshold[0] == pytest.approx(np.quantile(values[:, 0], 0.9))  # near_hand: below
    assert fitted.threshold[1] == pytest.approx(np.quantile(values[:, 1], 0.1))  # rose: above
    missed_start, missed_end = _vectors(5, in_hand=0.08, rise=0.0, rng=rng)
    assert (baseline.p_failure("pick", "bottle", missed_start, missed_end) > 0.5).all()
    ok = baseline.p_failure("pick", "bottle", *_vectors(50, in_hand=0.01, rise=0.05, rng=rng))
    assert (ok < 0.5).mean() >= 0.6
    assert baseline.describe()["pick"]["bottle"]["successes"] == 50
    lost = end.copy()
    lost[:, NAMES.index("object.present")] = 0.0
    assert (baseline.p_failure("pick", "bottle", start, lost) == 1.0).all()


def test_an_unseen_object_uses_the_label_wide_thresholds_and_an_unfitted_label_is_refused():
    rng = np.random.default_rng(1)
    start, end = _vectors(6, in_hand=0.01, rise=0.05, rng=rng)
    baseline = Baseline(NAMES, min_group=10).fit(start, end, ["pick"] * 6, ["bottle"] * 6, np.ones(6, bool))
    assert set(baseline.fitted) == {("pick", "")}
    assert baseline.p_failure("pick", "cup", start, end).shape == (6,)
    with pytest.raises(DetectorError, match="fitted on no successful 'place'"):
        baseline.p_failure("place", "bottle", start, end)
    with pytest.raises(DetectorError, match="no checks for label 'idle'"):
        check_values("idle", NAMES, start, end)
    with pytest.raises(DatasetError, match=r"must be \(N, 103\) feature vectors"):
        check_values("pick", NAMES, start[:, :5], end[:, :5])


def test_every_label_but_idle_has_checks():
    assert set(CHECKS) == {"move", "pick", "transport", "place", "pour", "pull", "handover"}


@pytest.fixture(scope="module")
def episodes(tmp_path_factory, hybrid):
    """Four episodes with a fault each (a pour, a dropped pour, a handover dropped, a missed plug grasp)."""
    out = tmp_path_factory.mktemp("baseline")
    collect(CollectConfig(episodes=4, seed=5, failure_rate=1.0), out, planner=hybrid)
    return load_dataset(out)


def test_fitted_on_a_collected_dataset_it_ranks_the_failures_above_the_successes(episodes):
    ex = episodes.executions
    names = episodes.label_names
    objects = {e["index"]: e["context"]["object"] for e in episodes.manifest["episodes"]}
    labels = [names[i] for i in ex.label]
    obj = [objects[int(e)] for e in ex.episode]
    start, end = episodes.features[ex.start], episodes.features[ex.stop - 1]
    baseline = Baseline(episodes.feature_names).fit(start, end, labels, obj, ex.success)
    judged = [i for i in range(len(ex)) if (labels[i], "") in baseline.fitted]
    p = np.array([baseline.p_failure(labels[i], obj[i], start[i : i + 1], end[i : i + 1])[0] for i in judged])
    failed = ~ex.success[judged]
    assert failed.sum() >= 2 and (p[failed] > 0.5).all()
    assert auroc(failed, p) >= 0.9


def test_fitted_on_several_datasets_it_counts_the_successes_of_each(episodes, tmp_path):
    """The same four episodes twice (a copy elsewhere): every group has twice the successes."""
    shutil.copytree(episodes.path, tmp_path / "copy")
    one = fit_baseline(episodes).describe()
    both = fit_baseline(load_datasets([episodes.path, tmp_path / "copy"])).describe()
    assert set(both) == set(one)
    for label, groups in one.items():
        for obj, entry in groups.items():
            assert both[label][obj]["successes"] == 2 * entry["successes"], (label, obj)


def test_the_collector_records_the_rts_that_triggered_during_each_execution(episodes):
    """The RT monitors watch the open-loop episodes: a dropped object trips the in-hand RT in its carry."""
    ex, manifest = episodes.executions, episodes.manifest
    assert ex.rt is not None and np.array_equal(ex.rt, ex.rts != "")
    named = {name for names in ex.rts for name in names.split(",") if name}
    assert named and named <= set(manifest["rt_library"])
    dropped = np.flatnonzero(ex.fault == manifest["failure_kinds"].index("drop"))
    assert len(dropped) and all("in_hand" in ex.rts[i].split(",") for i in dropped)
