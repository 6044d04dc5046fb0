"""Training examples cut from a dataset on disk: every window from its own episode's or execution's samples,
ending where the service judges, labelled as each model learns; demonstrations segmented and judged."""

from __future__ import annotations

import numpy as np
import pytest

from cli.detector.collect.store import load_dataset, load_demos
from services.detector.config import SupervisedConfig
from services.detector.errors import DatasetError
from services.detector.examples import (
    action_windows,
    demo_examples,
    execution_end_windows,
    execution_windows,
)
from services.detector.inputs import detect_names, execution_inputs
from services.detector.training import train_supervised
from services.detector.windows import END, phase_windows
from tests.services.detector.conftest import WINDOW
from tests.services.detector.tiny import ACTIONS, FAILS, FEATURES, write_tiny_dataset, write_tiny_demos

STRIDE = 15


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return load_dataset(write_tiny_dataset(tmp_path_factory.mktemp("data")))


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    return load_demos(write_tiny_demos(tmp_path_factory.mktemp("demos")))


def test_action_windows_end_at_an_episodes_samples_and_carry_the_label_of_their_middle(data):
    x, label = action_windows(data, WINDOW, STRIDE)
    lengths = np.bincount(data.episodes)
    assert len(x) == len(label) == sum((n - 1) // STRIDE + 1 for n in lengths)
    assert x.dtype == np.float32 and x.shape[1:] == (WINDOW, len(FEATURES))
    for k in range(len(x)):
        (end,) = np.flatnonzero((data.features == x[k, -1]).all(axis=1))
        (middle,) = np.flatnonzero((data.features == x[k, WINDOW // 2 - 1]).all(axis=1))
        assert label[k] == data.labels[middle] and data.episodes[middle] == data.episodes[end]
    start, first = 0, 0
    for n in lengths[:2]:  # each episode's first window: its own first samples, its first one before them
        e = (n - 1) % STRIDE
        assert np.array_equal(x[first][-e - 1 :], data.features[start : start + e + 1])
        assert (x[first][: -e - 1] == data.features[start]).all()
        start, first = start + n, first + (n - 1) // STRIDE + 1


def inputs(data, execution: int) -> np.ndarray:
    """What the Detect Model reads over one execution: its samples and their execution inputs."""
    return execution_inputs(data.trajectory(execution), data.feature_names)


def test_execution_windows_come_from_each_executions_own_samples_with_its_label_and_success(data):
    w = execution_windows(data, WINDOW, STRIDE)
    ex = data.executions
    for i in range(len(ex)):
        own, phase = phase_windows(inputs(data, i), WINDOW, STRIDE)
        mine = w.execution == i
        assert np.array_equal(w.x[mine], own) and np.array_equal(w.phase[mine], phase)
        assert (w.label[mine] == ex.label[i]).all() and (w.success[mine] == ex.success[i]).all()
        assert w.phase[mine][-1] == END


def test_fine_tuning_labels_from_executions_are_their_success_at_their_ends(data):
    ends = execution_end_windows(data, WINDOW, count=3, spacing=10)
    pick = data.label_names.index("pick")
    x, y = ends.of_label(pick)
    mine = ends.label == pick
    assert len(x) == mine.sum() == 3 * (data.executions.label == pick).sum()
    assert np.array_equal(y.astype(bool), ends.success[mine])
    failed = set(ends.execution[mine][~ends.success[mine]].tolist())  # the pick of episode 1 fails
    assert FAILS[1] == "pick" and failed == {int(np.flatnonzero(~data.executions.success)[0])}


def test_several_end_windows_step_back_from_the_judged_one_each_cut_from_its_own_samples(data):
    judged = execution_end_windows(data, WINDOW)
    ends = execution_end_windows(data, WINDOW, count=3, spacing=10)
    for i in range(len(data.executions)):
        mine = np.flatnonzero(ends.execution == i)
        trajectory = inputs(data, i)
        assert len(mine) == 3 and np.array_equal(ends.x[mine[0]], judged.x[i])
        for j, row in enumerate(mine):
            stop = len(trajectory) - 10 * j
            assert np.array_equal(ends.x[row, -1], trajectory[stop - 1])
            assert np.array_equal(ends.x[row, -min(WINDOW, stop) :], trajectory[max(0, stop - WINDOW) : stop])
    short = execution_end_windows(data, WINDOW, executions=np.array([0]), count=50, spacing=40)
    assert len(short.x) == -(-len(data.trajectory(0)) // 40)  # no window before the execution's start
    with pytest.raises(DatasetError, match="count and spacing"):
        execution_end_windows(data, WINDOW, count=0)


def test_the_end_window_of_an_execution_is_its_last_window_as_the_service_judges_it(data):
    end = execution_end_windows(data, WINDOW)
    ex = data.executions
    assert len(end.x) == len(ex) and np.array_equal(end.execution, np.arange(len(ex)))
    assert np.array_equal(end.label, ex.label) and np.array_equal(end.success, ex.success)
    for i in range(len(ex)):
        assert np.array_equal(end.x[i], phase_windows(inputs(data, i), WINDOW, STRIDE)[0][-1])
    long = execution_end_windows(data, 500, executions=np.array([2]))
    trajectory = inputs(data, 2)
    assert (long.x[0, : 500 - len(trajectory)] == trajectory[0]).all()
    assert np.array_equal(long.x[0, -len(trajectory) :], trajectory)


def test_demonstrations_segmented_by_the_action_model_give_end_phase_examples_per_label(
    data, demos, action_config
):
    x, y = action_windows(data, WINDOW, 5)
    config = type(action_config)(
        n_features=len(FEATURES),
        n_labels=len(data.label_names),
        window=WINDOW,
        downsample=2,
        hidden=16,
        fc=(16, 8),
    )
    model = train_supervised(
        config, x, y, SupervisedConfig(steps=150, lr=3e-3), features=FEATURES, labels=list(data.label_names)
    ).model
    found = demo_examples(model, demos, data.label_names, WINDOW, STRIDE, state=FEATURES)
    assert list(found.by_label) == ACTIONS
    for windows, labels in found.by_label.values():
        assert windows.shape[1:] == (WINDOW, len(detect_names(FEATURES))) and 0 < labels.sum() < len(labels)
    seg = found.segmentation
    assert seg["accuracy"] > 0.9 and len(seg["per_demo"]) == 2
    assert seg["sequences"][0]["true"] == ["idle", *ACTIONS, "idle"]
    assert seg["sequences_matched"] == sum(s["true"] == s["found"] for s in seg["sequences"])
    assert seg["actions_matched"] == 2 and seg["sequences"][0]["found"][1:-1] == ACTIONS
