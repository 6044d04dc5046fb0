"""Plots of a run like the RT paper's Fig. 4, read back from its MCAP log (matplotlib, PNG).

* Object trajectory (Fig. 4a/b): a point of the scenario's object (a
  container's rim, a bottle's bottom centre) as observed, against where the
  plan expected it, initial revision and updated ones apart, with the initial
  and the updated target (where each revision puts the object at its end):
  a top view and the height over sim time. Several runs (with and without
  reactions) overlay in one figure.
* Plug (Fig. 4c): the commanded minus the executed x of the pulling hand over
  sim time, with the release (the ``connected`` fact gone) and the end of the
  pull marked.

Times count from the executor accepting the run's first plan. Everything
comes from the recorded messages: observed and expected states, the plan and
its updates, step events.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from cli.scenario import Loaded, RunResult
from common.messages import (
    ExpectedState,
    Injection,
    InjectionResult,
    ObservedState,
    Plan,
    PlanEvent,
    PlanUpdate,
    Pose,
    ReactionRequest,
    StepEvent,
)
from common.recording import Recording
from common.robot.transforms import pose_to_arrays, quat_mul, quat_rotate

__all__ = ["Trace", "plot_run", "plot_runs", "plug_dx", "read_trace", "trajectories"]

_TOPICS = (
    "twin/observed",
    "executor/expected",
    "planner/plan",
    "planner/update",
    "executor/plan_event",
    "executor/step_event",
    "operator/injection",
    "twin/injection_result",
    "reactivity/reaction",
)
_INITIAL, _UPDATED, _OBSERVED = "tab:red", "tab:blue", "black"


@dataclass
class Trace:
    """What a plot needs from one run, times in sim seconds from the first plan's acceptance."""

    label: str
    t_obs: list[float] = field(default_factory=list)
    observed: list[np.ndarray] = field(default_factory=list)
    t_exp: list[float] = field(default_factory=list)
    expected: list[np.ndarray] = field(default_factory=list)
    revision: list[int] = field(default_factory=list)
    targets: dict[int, np.ndarray] = field(default_factory=dict)
    """Revision -> the object's point where that revision's last step expects it."""
    dx_t: list[float] = field(default_factory=list)
    dx: list[float] = field(default_factory=list)
    release_s: float | None = None
    pull_end_s: float | None = None
    marks: list[tuple[float, str]] = field(default_factory=list)
    """(time, what): each perturbation applied and each reaction requested."""


def _point(pose: Pose, local: np.ndarray) -> np.ndarray:
    p, q = pose_to_arrays(pose)
    return p + quat_rotate(q, local)


def _composed(hand: Pose, in_hand: Pose, local: np.ndarray) -> np.ndarray:
    """The point of an object held at ``in_hand`` (hand frame) by a hand at ``hand`` (world)."""
    (pe, qe), (pt, qt) = pose_to_arrays(hand), pose_to_arrays(in_hand)
    return pe + quat_rotate(qe, pt) + quat_rotate(quat_mul(qe, qt), local)


def _expected_point(msg: ExpectedState, obj: str, local: np.ndarray) -> np.ndarray | None:
    held = msg.in_hand.get(obj)
    if held is not None and held.hand in msg.commanded_ee:
        return _composed(msg.commanded_ee[held.hand], held.transform, local)
    pose = msg.objects.get(obj)
    return _point(pose, local) if pose is not None else None


def _target(actions, obj: str, local: np.ndarray) -> np.ndarray | None:
    """Where the last step that places ``obj`` expects its point: held (the step's end pose of the
    hand composed with the grasp) or free."""
    for action in reversed(actions):
        for step in reversed(action.steps):
            held = step.expected_in_hand.get(obj)
            if held is not None and step.arm in step.commanded_ee:
                return _composed(step.commanded_ee[step.arm], held, local)
            if obj in step.expected_objects:
                return _point(step.expected_objects[obj], local)
    return None


class _Reader:
    """Folds a recording's messages into a :class:`Trace`."""

    def __init__(self, label: str, obj: str, local: np.ndarray, plug: str) -> None:
        self.trace = Trace(label)
        self.obj, self.local, self.plug = obj, local, plug
        self.origin: int | None = None
        self.plans: dict[str, Plan] = {}
        self.pull_arm, self.pull_steps = "", set()
        self.commanded: dict[int, float] = {}
        self.executed: dict[int, float] = {}
        self.connected_seen = False
        self.injections: dict[str, str] = {}

    def take(self, msg) -> None:
        match msg:
            case Plan():
                self.plans[msg.plan_id] = msg
                self._learn(msg.actions, msg.revision)
            case PlanUpdate():
                self._learn(msg.actions, msg.revision)
            case PlanEvent(event="accepted") if self.origin is None:
                self.origin = msg.header.stamp_ns
            case Injection():
                self.injections[msg.request_id] = type(msg.fault).__name__
            case _ if self.origin is None:
                return
            case InjectionResult(status="applied") if msg.request_id in self.injections:
                self.trace.marks.append((self._t(msg.header.stamp_ns), self.injections[msg.request_id]))
            case ReactionRequest():
                self.trace.marks.append((self._t(msg.header.stamp_ns), msg.policy))
            case ObservedState():
                self._observed(msg)
            case ExpectedState():
                self._expected(msg)
            case StepEvent(event="finished") if msg.step_id in self.pull_steps:
                self.trace.pull_end_s = self._t(msg.header.stamp_ns)

    def _t(self, stamp_ns: int) -> float:
        return (stamp_ns - self.origin) / 1e9

    def _learn(self, actions, revision: int) -> None:
        target = _target(actions, self.obj, self.local)
        if target is not None:
            self.trace.targets[revision] = target
        for action in actions:
            for step in action.steps:
                if "disconnect" in step.monitors:
                    self.pull_arm = step.arm
                    self.pull_steps.add(step.id)

    def _observed(self, msg: ObservedState) -> None:
        t = self._t(msg.header.stamp_ns)
        pose = msg.objects.get(self.obj)
        if pose is not None:
            self.trace.t_obs.append(t)
            self.trace.observed.append(_point(pose, self.local))
        if self.plug:
            connected = any(f.predicate == "connected" and f.args[:1] == (self.plug,) for f in msg.facts)
            if connected:
                self.connected_seen = True
            elif self.connected_seen and self.trace.release_s is None:
                self.trace.release_s = t
        ee = msg.end_effectors.get(self.pull_arm)
        if ee is not None:
            self.executed[msg.header.stamp_ns] = ee.position.x

    def _expected(self, msg: ExpectedState) -> None:
        point = _expected_point(msg, self.obj, self.local)
        if point is not None and msg.plan_id:
            self.trace.t_exp.append(self._t(msg.header.stamp_ns))
            self.trace.expected.append(point)
            self.trace.revision.append(msg.revision)
        ee = msg.commanded_ee.get(self.pull_arm)
        if ee is not None:
            self.commanded[msg.header.stamp_ns] = ee.position.x

    def finish(self) -> Trace:
        """The trace, with Δx where a commanded and an executed x share a stamp."""
        for stamp in sorted(self.commanded.keys() & self.executed.keys()):
            self.trace.dx_t.append(self._t(stamp))
            self.trace.dx.append(self.commanded[stamp] - self.executed[stamp])
        return self.trace


def read_trace(log: Path, loaded: Loaded, label: str = "") -> Trace:
    """The trace of one run's recording."""
    plot = loaded.scenario.plot
    local = np.array([plot.point.x, plot.point.y, plot.point.z])
    plug = loaded.plot_object if loaded.scenario.scene == "plug" else ""
    reader = _Reader(label or log.stem, loaded.plot_object, local, plug)
    for rec in Recording(log).messages(lambda key: key.split("/", 2)[-1] in _TOPICS):
        reader.take(rec.message())
    return reader.finish()


def trajectories(traces: Sequence[Trace], title: str, out: Path) -> Path:
    """Fig. 4a/b: the object's point observed and expected (top view, height over time), targets."""
    fig = Figure(figsize=(12, 5.2), layout="constrained")
    top, height = fig.subplots(1, 2, width_ratios=(1, 1.4))
    for i, trace in enumerate(traces):
        style = "-" if i == 0 else ":"
        name = f" ({trace.label})" if len(traces) > 1 else ""
        if trace.observed:
            obs = np.array(trace.observed)
            top.plot(obs[:, 0], obs[:, 1], style, color=_OBSERVED, lw=1.6, label=f"observed{name}")
            height.plot(trace.t_obs, obs[:, 2], style, color=_OBSERVED, lw=1.6, label=f"observed{name}")
        if trace.expected and i == len(traces) - 1:
            _expected(top, height, trace)
        for rev, target in sorted(trace.targets.items()):
            colour, what = (_INITIAL, "initial") if rev == 0 else (_UPDATED, f"updated (r{rev})")
            top.plot(target[0], target[1], "x", color=colour, ms=11, mew=2.5, label=f"{what} target")
    top.set(xlabel="x (m)", ylabel="y (m)", title="top view")
    top.set_aspect("equal", adjustable="datalim")
    top.invert_xaxis()
    _mark(height, traces[-1].marks)
    height.set(xlabel="sim time from the plan's start (s)", ylabel="z (m)", title="height")
    for ax in (top, height):
        ax.grid(alpha=0.3)
    _dedupe_legend(top, below=True)
    _dedupe_legend(height)
    fig.suptitle(title)
    fig.savefig(out, dpi=110)
    return out


def _expected(top, height, trace: Trace) -> None:
    exp, rev = np.array(trace.expected), np.array(trace.revision)
    t = np.array(trace.t_exp)
    for updated, colour, label in (
        (False, _INITIAL, "expected, initial plan"),
        (True, _UPDATED, "expected, updated"),
    ):
        mask = (rev > 0) if updated else (rev == 0)
        if mask.any():
            series = np.where(mask[:, None], exp, np.nan)
            top.plot(series[:, 0], series[:, 1], "--", color=colour, lw=1.2, label=label)
            height.plot(t, series[:, 2], "--", color=colour, lw=1.2, label=label)


def _mark(ax, marks: list[tuple[float, str]]) -> None:
    """Vertical lines at the perturbations and reactions, labelled at the top."""
    for t, what in marks:
        ax.axvline(t, color="tab:gray", lw=0.8, alpha=0.6)
        ax.annotate(
            what,
            (t, 1.0),
            xycoords=("data", "axes fraction"),
            rotation=90,
            va="top",
            ha="right",
            fontsize=7,
            color="dimgray",
        )


def _dedupe_legend(ax, *, below: bool = False) -> None:
    handles, labels = ax.get_legend_handles_labels()
    seen = dict(zip(labels, handles, strict=True))
    if seen and below:
        ax.legend(
            seen.values(), seen.keys(), fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2
        )
    elif seen:
        ax.legend(seen.values(), seen.keys(), fontsize=8)


def plug_dx(traces: Sequence[Trace], title: str, out: Path) -> Path:
    """Fig. 4c: commanded minus executed x of the pulling hand, the release and the pull's end marked."""
    fig = Figure(figsize=(8, 4), layout="constrained")
    ax = fig.subplots()
    for i, trace in enumerate(traces):
        name = f" ({trace.label})" if len(traces) > 1 else ""
        ax.plot(
            trace.dx_t,
            np.array(trace.dx) * 1e3,
            "-" if i == 0 else ":",
            color=_UPDATED if i == 0 else _INITIAL,
            label=f"Δx{name}",
        )
        if trace.release_s is not None:
            ax.axvline(trace.release_s, color="tab:green", ls="--", label=f"plug released{name}")
        if trace.pull_end_s is not None:
            ax.axvline(trace.pull_end_s, color="tab:gray", ls=":", label=f"pull ended{name}")
    ax.set(xlabel="sim time from the plan's start (s)", ylabel="commanded - executed x (mm)", title=title)
    _mark(ax, traces[-1].marks if traces else [])
    ax.grid(alpha=0.3)
    _dedupe_legend(ax)
    fig.savefig(out, dpi=110)
    return out


def plot_runs(logs: Sequence[tuple[str, Path]], loaded: Loaded, out_stem: Path) -> list[Path]:
    """The scenario's figures for one or more runs (label, log), as ``<out_stem>-<figure>.png``."""
    traces = [read_trace(log, loaded, label) for label, log in logs]
    title = f"{loaded.scenario.name}: {loaded.plot_object}"
    if loaded.scenario.scene == "plug":
        return [
            plug_dx(
                traces, f"{loaded.scenario.name}: pulling hand", out_stem.with_name(out_stem.name + "-dx.png")
            )
        ]
    return [trajectories(traces, title, out_stem.with_name(out_stem.name + "-trajectory.png"))]


def plot_run(log: Path, loaded: Loaded, result: RunResult) -> list[Path]:
    """The figures of one run, next to its log."""
    return plot_runs([(f"{result.mode}", log)], loaded, log.with_suffix(""))
