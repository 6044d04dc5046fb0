"""The Judge fed the message stream of real open-loop runs in the twin, beside the collector's recording of
the same run: one final verdict per execution, judged on the very window training cuts from the
collector's data, live verdicts in between, and unavailable verdicts without a model."""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import msgspec
import numpy as np
import pytest
import torch

from cli.detector.collect.episode import DEFAULT_TIMING, Episode, Recorder
from cli.detector.collect.faults import Fault
from cli.detector.collect.tasks import Task, staged
from cli.loop import PERIOD_NS, Loop
from common.messages import (
    DetectorVerdict,
    ExpectedState,
    Fact,
    InjectionKind,
    ObjectInHandOffset,
    ObservedState,
    Plan,
    PlanEvent,
    Pose,
    StepEvent,
    Vec3,
)
from services.detector.bundle import Bundle, load_bundle, model_file
from services.detector.checkpoint import Checkpoint, save_checkpoint
from services.detector.config import DETECT_LABELS, DetectModelConfig
from services.detector.errors import CheckpointError
from services.detector.examples import execution_end_windows
from services.detector.features import features_for
from services.detector.inputs import detect_names
from services.detector.judge import Judge, JudgeConfig
from services.detector.labels import label_map
from services.detector.models import DetectModel, build_model, probabilities
from services.executor.runner import Runner, RunnerConfig
from services.planner.hybrid import HybridPlanner
from services.twin.sim import Sim

TASK = Task("coaster", 0, (), (Fact("on", ("bottle", "coaster")),))
"""pick(right, bottle, table), place(right, bottle, coaster): <move, pick, transport, place>."""
LABELS = ["move", "pick", "transport", "place"]
TINY = {"window": 40, "downsample": 2, "d_model": 16, "heads": 4, "feedforward": 16, "layers": 1}
"""A Detect Model small enough to train in a test in seconds (window 0.4 s at 100 Hz)."""
FEATURES = tuple(features_for("openarm").names)
DETECT_FEATURES = detect_names(FEATURES)
SOURCE = JudgeConfig().source
"""Which fine-tuned models a judge asks the bundle for unless told."""


class Run(NamedTuple):
    """The messages the detector gets during one run (bus order), and the collector's recording of it."""

    stream: list[msgspec.Struct]
    episode: Episode


def drop(fraction: float) -> tuple[float, InjectionKind]:
    """The collector's drop (``faults.py``): the bottle pushed 8 cm along the approach axis (grasp-site
    -z), past the fingertips, ``fraction`` into the carry."""
    return fraction, ObjectInHandOffset("bottle", Pose(Vec3(0.0, 0.0, -0.08)))


def record(recorder: Recorder, plan_id: str, fault: tuple[float, InjectionKind] | None = None) -> Run:
    """``TASK`` run twice from the same start: by the collector (its episode) and by a loop of its own
    whose messages are collected as the detector's subscriptions would see them; ``fault`` fires in
    ``a1.carry`` in both."""
    plan = recorder.prepare(TASK, plan_id=plan_id)
    aimed = None if fault is None else Fault("drop", 1, "transport", "a1.carry", *fault)
    episode = recorder.record(plan, fault=aimed)
    sim = staged(TASK, noise=False)
    return Run(stream_of(sim, plan, recorder.kinematics, fault), episode)


def stream_of(sim: Sim, plan: Plan, kinematics, fault: tuple[float, InjectionKind] | None) -> list:
    """Each period's observed state, then what the executor said about it (expected state, events); the
    fault fires as the collector fires it (its fraction of the carry's duration after the carry began)."""
    loop = Loop(sim, Runner(RunnerConfig(mode="open_loop"), kinematics))
    stream: list[msgspec.Struct] = [plan]
    carry = next(s for s in plan.actions[1].steps if s.id == "a1.carry")
    duration = max(carry.duration_ns, carry.trajectory.points[-1].t_ns)
    fire: list[int] = []

    def tick() -> None:
        if fault is not None and len(fire) == 1 and sim.time_ns >= fire[0]:
            sim.inject(fault[1])
            fire.append(sim.time_ns)
        mark = len(loop.log)
        loop.tick()
        stream.append(loop.observed)
        said = [m.msg for m in loop.log[mark:]]
        stream.extend(said)
        running = [m for m in said if isinstance(m, ExpectedState) and m.step_id == carry.id]
        if fault is not None and not fire and running:
            fire.append(running[0].header.stamp_ns + round(fault[0] * duration))

    for _ in range(round(DEFAULT_TIMING.lead_s * 1e9 / PERIOD_NS)):
        tick()
    loop.start(plan)
    while loop.ended(plan.plan_id) is None:
        tick()
    for _ in range(round(DEFAULT_TIMING.settle_s * 1e9 / PERIOD_NS)):
        tick()
    return stream


def tiny_model(seed: int, fit_to: np.ndarray | None = None) -> DetectModel:
    """A fresh tiny Detect Model; its input scaling fitted to windows ``fit_to`` so its outputs vary."""
    torch.manual_seed(seed)
    model = build_model(DetectModelConfig(n_features=len(DETECT_FEATURES), **TINY))
    if fit_to is not None:
        model.normalizer.fit(torch.from_numpy(fit_to))
    return model.eval()


def save_bundle(path: Path, pretrained: DetectModel, tuned: dict[str, DetectModel] | None = None) -> Bundle:
    """A model directory (``bundle.py`` layout) holding ``pretrained`` and ``tuned`` as the fine-tuned ones
    of the source a judge uses by default."""
    for name, model, action in [
        ("detect.pt", pretrained, ""),
        *((model_file(k, SOURCE), m, k) for k, m in (tuned or {}).items()),
    ]:
        save_checkpoint(
            path / name,
            Checkpoint(
                model.config, DETECT_FEATURES, DETECT_LABELS, model.state_dict(), step=1, action=action
            ),
        )
    return load_bundle(path, features=FEATURES)


def judge_all(judge: Judge, stream: list) -> list[DetectorVerdict]:
    return [v for msg in stream for v in judge.handle(msg)]


def finals(verdicts: list[DetectorVerdict]) -> list[DetectorVerdict]:
    return [v for v in verdicts if v.final]


class _Executions(NamedTuple):
    label: np.ndarray
    success: np.ndarray
    start: np.ndarray
    stop: np.ndarray


class _Data(NamedTuple):
    """The collector's episode as the one episode of a dataset (what ``execution_end_windows`` reads)."""

    features: np.ndarray
    executions: _Executions
    feature_names: tuple[str, ...] = FEATURES


def end_windows(episode: Episode, window: int) -> np.ndarray:
    """The window training and evaluation judge at each of the collector's executions' end."""
    ex = episode.executions
    executions = _Executions(
        np.array([label_map().index(e.label) for e in ex]),
        np.array([e.success for e in ex]),
        np.array([e.start for e in ex]),
        np.array([e.stop for e in ex]),
    )
    return execution_end_windows(_Data(episode.features, executions), window).x


def new_recorder() -> Recorder:
    """The collector's recorder, noise off (so two runs from one start see the same states)."""
    return Recorder(HybridPlanner(), noise=False)


@pytest.fixture(scope="module")
def recorder() -> Recorder:
    return new_recorder()


@pytest.fixture(scope="module")
def clean(recorder) -> Run:
    return record(recorder, "clean")


@pytest.fixture(scope="module")
def bundle(clean, tmp_path_factory) -> Bundle:
    """Untrained tiny models (a pre-trained one and a transport one): what matters is which window they
    are given, not what they make of it."""
    x = end_windows(clean.episode, TINY["window"])
    path = tmp_path_factory.mktemp("model")
    return save_bundle(path, tiny_model(0, x), {"transport": tiny_model(1, x)})


def test_one_final_verdict_per_execution_judged_on_the_window_training_cuts(clean, bundle):
    verdicts = finals(judge_all(Judge(bundle), clean.stream))
    assert [v.label for v in verdicts] == LABELS == [e.label for e in clean.episode.executions]
    assert [(v.plan_id, v.action_id, v.action_name) for v in verdicts] == [
        ("clean", "a0", "pick"),
        ("clean", "a0", "pick"),
        ("clean", "a1", "place"),
        ("clean", "a1", "place"),
    ]
    windows = end_windows(clean.episode, TINY["window"])
    for verdict, window in zip(verdicts, windows, strict=True):
        model, version = bundle.judge(verdict.label, SOURCE)
        p = probabilities(model, window[None])[0]
        assert verdict.model == version and verdict.available
        assert (verdict.failure, verdict.success) == pytest.approx((p[0], p[1]), abs=1e-6)
    versions = {v.label: v.model for v in verdicts}
    assert versions["transport"] != versions["move"] == bundle.checkpoints["detect.pt"].version


def test_each_final_verdict_is_stamped_with_its_executions_last_sample(clean, bundle):
    t = clean.episode.t_ns
    stamps = [v.header.stamp_ns for v in finals(judge_all(Judge(bundle), clean.stream))]
    assert stamps == [int(t[e.stop - 1]) for e in clean.episode.executions]


def test_an_actions_last_step_finishing_gives_its_final_verdict_without_waiting_for_the_next_sample(
    clean, bundle
):
    lifted = next(
        i
        for i, m in enumerate(clean.stream)
        if isinstance(m, StepEvent) and m.step_id == "a0.lift" and m.event == "finished"
    )
    judge = Judge(bundle)
    before = judge_all(judge, clean.stream[:lifted])
    (verdict,) = judge.handle(clean.stream[lifted])
    assert [v.label for v in finals(before)] == ["move"] and (verdict.label, verdict.final) == ("pick", True)
    held = [m for m in clean.stream[:lifted] if isinstance(m, ExpectedState) and m.step_id == "a0.lift"][-1]
    seen = [m for m in clean.stream[:lifted] if isinstance(m, ObservedState)][-1]
    start = seen.header.stamp_ns + PERIOD_NS
    later = [  # an executor holding the finished action while it waits for the verdict: nothing more
        msgspec.structs.replace(m, header=msgspec.structs.replace(m.header, stamp_ns=t))
        for t in range(start, start + 40 * PERIOD_NS, PERIOD_NS)
        for m in (seen, held)
    ]
    assert judge_all(judge, later) == []


def test_live_verdicts_come_every_live_period_while_an_execution_runs(clean, bundle):
    verdicts = judge_all(Judge(bundle, JudgeConfig(live_period_s=0.1)), clean.stream)
    executions = clean.episode.executions
    t = clean.episode.t_ns
    for execution, final in zip(executions, finals(verdicts), strict=True):
        live = [
            v
            for v in verdicts
            if not v.final and t[execution.start] <= v.header.stamp_ns <= t[execution.stop - 1]
        ]
        assert {(v.action_id, v.label) for v in live} == {(final.action_id, final.label)}
        assert np.diff([v.header.stamp_ns for v in live]).tolist() == [100_000_000] * (len(live) - 1)
        assert len(live) == (execution.stop - execution.start - 1) // 10
    index = [verdicts.index(f) for f in finals(verdicts)]
    assert all(not v.final for v in verdicts[: index[0]]), "live ones come before each final one"


def test_without_a_model_each_execution_ends_with_an_unavailable_verdict_and_none_live(clean):
    verdicts = judge_all(Judge(None), clean.stream)
    assert [v.label for v in verdicts] == LABELS
    assert all(v.final and not v.available and v.success == v.failure == 0.0 for v in verdicts)


def test_the_expected_state_may_arrive_before_its_observed_state(clean, bundle):
    swapped = list(clean.stream)
    for i in range(len(swapped) - 1):
        if isinstance(swapped[i], ObservedState) and isinstance(swapped[i + 1], ExpectedState):
            swapped[i], swapped[i + 1] = swapped[i + 1], swapped[i]
    assert judge_all(Judge(bundle), swapped) == judge_all(Judge(bundle), clean.stream)


def _carrying(msg: msgspec.Struct) -> bool:
    return isinstance(msg, ExpectedState) and msg.step_id == "a1.carry"


def test_a_failed_step_ends_its_execution_and_its_later_samples_are_not_judged(clean, bundle):
    carrying = [
        i for i, m in enumerate(clean.stream) if isinstance(m, ExpectedState) and m.step_id == "a1.carry"
    ]
    last = clean.stream[carrying[20]]
    failed = StepEvent(last.header, "clean", 0, "a1", "a1.carry", "failed", "a test's failure")
    stream = [*clean.stream[: carrying[20] + 1], failed, *clean.stream[carrying[20] + 1 :]]
    verdicts = judge_all(Judge(bundle), stream)
    assert [v.label for v in finals(verdicts)] == LABELS
    transport = [v for v in verdicts if v.label == "transport"]
    assert transport[-1].final and transport[-1].header.stamp_ns == last.header.stamp_ns
    assert len(transport) == 1 + 2, "live at 0.1 s and 0.2 s, then the final one: nothing after the failure"


def test_sim_time_going_back_ends_the_running_execution_and_starts_afresh(clean, bundle):
    carry = next(i for i, m in enumerate(clean.stream) if _carrying(m))
    judge = Judge(bundle)
    cut = judge_all(judge, clean.stream[: carry + 20])
    assert [v.label for v in finals(cut)] == ["move", "pick"]
    again = judge_all(judge, clean.stream[1:])  # the twin reset: the same episode from its start
    assert again[0].final and again[0].label == "transport", "the cut-off execution ended"
    assert again[1:] == judge_all(Judge(bundle), clean.stream)


def test_a_plan_never_seen_is_not_judged_and_says_so_while_it_runs(clean, bundle):
    judge = Judge(bundle)
    ended = next(i for i, m in enumerate(clean.stream) if isinstance(m, PlanEvent) and m.event == "finished")
    verdicts = judge_all(judge, clean.stream[1:ended])
    assert judge.problems == [
        "not judged: plan 'clean' was never seen (sent before the detector started?), "
        "so its feature context is unknown"
    ]
    verdicts += judge_all(judge, clean.stream[ended:])
    assert [v.label for v in verdicts] == LABELS and not any(v.available for v in verdicts)
    assert judge.problems == [], "the plan's problem goes with it"
    again = [
        msgspec.structs.replace(m, plan_id="again") if hasattr(m, "plan_id") else m for m in clean.stream
    ]
    later = judge_all(judge, again)  # the twin reset, a plan the judge is sent: judged, no problem
    assert [v.label for v in finals(later)] == LABELS and all(v.available for v in later)
    assert judge.problems == []


def test_a_step_without_a_label_is_not_judged_and_named(clean, bundle):
    renamed = [
        msgspec.structs.replace(m, step_id="a1.wiggle")
        if isinstance(m, ExpectedState) and m.step_id == "a1.carry"
        else m
        for m in clean.stream
    ]
    ended = next(i for i, m in enumerate(renamed) if isinstance(m, PlanEvent) and m.event == "finished")
    judge = Judge(bundle)
    verdicts = judge_all(judge, renamed[:ended])
    (problem,) = judge.problems
    assert "'wiggle'" in problem and "'place'" in problem
    verdicts += judge_all(judge, renamed[ended:])
    assert [v.label for v in finals(verdicts)] == ["move", "pick", "place"]
    assert judge.problems == [], "the plan's problem goes with it"


def test_a_drop_in_the_carry_is_judged_on_the_collectors_windows(recorder, bundle):
    dropped = record(recorder, "dropped", drop(0.3))
    assert [e.success for e in dropped.episode.executions] == [True, True, False, False]
    verdicts = finals(judge_all(Judge(bundle), dropped.stream))
    windows = end_windows(dropped.episode, TINY["window"])
    for verdict, window in zip(verdicts, windows, strict=True):
        p = probabilities(bundle.judge(verdict.label, SOURCE)[0], window[None])[0]
        assert verdict.failure == pytest.approx(p[0], abs=1e-6)


def test_a_bundle_for_another_state_vector_is_refused_naming_the_features(tmp_path):
    model = tiny_model(0)
    renamed = tuple("object.seen" if f == "object.present" else f for f in DETECT_FEATURES)
    save_checkpoint(
        tmp_path / "detect.pt", Checkpoint(model.config, renamed, DETECT_LABELS, model.state_dict())
    )
    with pytest.raises(CheckpointError, match="other features than openarm's state vector"):
        Judge(load_bundle(tmp_path))
    with pytest.raises(
        CheckpointError, match=r"missing \['object.present'\]\W+not expected \['object.seen'\]"
    ):
        load_bundle(tmp_path, features=FEATURES)
