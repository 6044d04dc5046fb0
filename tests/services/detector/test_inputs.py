"""The Detect Model's inputs over an execution: each state vector, then its object's displacement since
the execution's first sample and that distance's log; 0 where the object is not seen."""

from __future__ import annotations

import numpy as np
import pytest

from services.detector.errors import DatasetError
from services.detector.features import LOG_FLOOR, features_for
from services.detector.inputs import FROM_START, detect_names, execution_inputs, state_names
from services.detector.windows import last_window

STATE = features_for("openarm").names
PRESENT, X, Y, Z = (STATE.index(f"object.{c}") for c in ("present", "x", "y", "z"))


def pushed(path: list[tuple[float, float, float]], seen: list[bool] | None = None) -> np.ndarray:
    """State vectors whose object goes along ``path`` (seen where ``seen`` says, everywhere by default)."""
    samples = np.zeros((len(path), len(STATE)), dtype=np.float32)
    samples[:, [X, Y, Z]] = path
    samples[:, PRESENT] = 1.0 if seen is None else np.array(seen, dtype=np.float32)
    return samples


def test_each_sample_gets_its_objects_displacement_since_the_first_and_its_log_distance():
    samples = pushed([(0.3, -0.2, 0.8), (0.3, -0.2, 0.8), (0.33, -0.16, 0.8)])
    inputs = execution_inputs(samples, STATE)
    assert inputs.shape == (3, len(STATE) + 4) and inputs.dtype == np.float32
    assert np.array_equal(inputs[:, : len(STATE)], samples)
    assert inputs[:2, len(STATE) : len(STATE) + 3] == pytest.approx(np.zeros((2, 3)))
    assert inputs[2, len(STATE) : len(STATE) + 3] == pytest.approx([0.03, 0.04, 0.0], abs=1e-6)
    assert inputs[:, -1] == pytest.approx(np.log([LOG_FLOOR, LOG_FLOOR, 0.05 + LOG_FLOOR]), abs=1e-5)
    assert detect_names(STATE) == (*STATE, *FROM_START)
    assert state_names(detect_names(STATE)) == STATE and state_names(STATE) is None


def test_a_window_given_its_executions_first_sample_reads_as_the_whole_execution_cut():
    """The service keeps an execution's first sample beside its last window: the same inputs."""
    samples = pushed([(0.3, -0.2, 0.8 + 0.01 * k) for k in range(10)])
    whole = execution_inputs(samples, STATE)
    assert np.array_equal(execution_inputs(samples[6:], STATE, first=samples[0]), whole[6:])


def test_a_short_execution_padded_as_the_service_pads_it_reads_as_training_cuts_it():
    """Fewer samples than the window: the service pads its samples with the first, then adds the inputs;
    training adds them over the execution, then pads. The padding's displacement is 0 either way."""
    samples = pushed([(0.3, -0.2 + 0.02 * k, 0.8) for k in range(5)])
    service = execution_inputs(last_window(samples, 8)[0], STATE, first=samples[0])
    training = last_window(execution_inputs(samples, STATE), 8)[0]
    assert np.array_equal(service, training) and (service[:4, len(STATE) : len(STATE) + 3] == 0).all()


def test_where_the_object_is_unseen_at_either_sample_its_displacement_is_0():
    samples = pushed([(0.3, -0.2, 0.8), (0.0, 0.0, 0.0), (0.5, 0.1, 0.8)], seen=[True, False, True])
    inputs = execution_inputs(samples, STATE)
    assert (inputs[1, len(STATE) :] == 0).all()
    assert inputs[2, len(STATE) :] == pytest.approx([0.2, 0.3, 0.0, np.log(np.hypot(0.2, 0.3) + LOG_FLOOR)])
    unseen_first = execution_inputs(samples[1:], STATE)
    assert (unseen_first[:, len(STATE) :] == 0).all()


def test_a_state_vector_without_an_object_gets_zeros_and_a_wrong_shape_is_refused():
    assert (execution_inputs(np.ones((4, 3)), ["a", "b", "c"])[:, 3:] == 0).all()
    with pytest.raises(DatasetError, match=r"shape \(T >= 1, 3\); got \(4, 2\)"):
        execution_inputs(np.ones((4, 2)), ["a", "b", "c"])
    with pytest.raises(DatasetError, match=r"got \(0, 3\)"):
        execution_inputs(np.ones((0, 3)), ["a", "b", "c"])
