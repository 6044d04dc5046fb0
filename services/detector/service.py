"""The detector service loop: the bus in front of :class:`~services.detector.judge.Judge`.

Zenoh callbacks only queue the decoded messages; one thread (the one that calls
:meth:`DetectorService.run`) feeds them to the judge in arrival order and publishes the verdicts it
returns, so the domain needs no locks. In lockstep (the twin lists ``detector`` in ``clocked``) the tick
of sim time t is acknowledged once sample t is taken, i.e. once the observed state *and* the executor's
expected state of t are in and their verdicts are out, so the twin never advances past a sample whose
live verdict the RTs have not been sent; a tick the twin re-sends (no expected state came) is
acknowledged as it is, so a stack without an executor is slowed, never stopped.

At start the model directory is loaded (``bundle.load_bundle``, the features checked against the
robot's state vector). Without one the service still runs, ``degraded: no model``, and every
execution's end gives an unavailable verdict; a directory whose checkpoints do not fit is logged as an
error naming what differs and gives ``degraded: model refused: ...``, the process staying up. The
health is degraded too while the running plans have something that cannot be judged (the judge's
problems, a plan's gone with it), and after a message whose handling failed (its sim time named) until
the next message of its kind is handled; ready, it names the models' version, the fine-tuned source and
the labels a model fine-tuned from it judges.
"""

from __future__ import annotations

import logging
import queue
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import msgspec

from common.bus import Bus
from common.config import ServiceConfig
from common.messages import ObservedState, TickAck
from common.runtime import Service, State
from common.topics import (
    EXPECTED,
    OBSERVED,
    OPERATOR_PLAN,
    PLAN,
    PLAN_EVENT,
    PLAN_UPDATE,
    STEP_EVENT,
    VERDICT,
    tick_ack_topic,
)
from services.detector.errors import CheckpointError
from services.detector.features import features_for
from services.detector.judge import Judge, JudgeConfig
from services.detector.paths import DEFAULT_SOURCE, MODEL_DIR, PRETRAINED_FILE, Source

if TYPE_CHECKING:
    from services.detector.bundle import Bundle

__all__ = ["INPUTS", "DetectorConfig", "DetectorService", "load_model_dir"]

log = logging.getLogger(__name__)

INPUTS = (PLAN, PLAN_UPDATE, OPERATOR_PLAN, OBSERVED, EXPECTED, STEP_EVENT, PLAN_EVENT)


class DetectorConfig(ServiceConfig, kw_only=True, forbid_unknown_fields=True):
    """Where the models are, which fine-tuned ones judge, how often live verdicts go out.

    ``model_dir``: a directory ``rtamp detector train`` wrote (``services/detector/bundle.py``);
    ``source``: the per-label models fine-tuned from labelled ``executions`` (the default: the only ones
    that pass eval's targets, README "Measured"), from the ``demos`` (the seed's way), or trained from
    ``scratch`` (a label without one is judged by the pre-trained model);
    ``live_period_s``: sim time between live verdicts of a running execution; ``model``: the robot whose
    state vector the features are; ``threads``: torch's threads (1: see ``models.configure_cpu``).
    """

    model_dir: str = str(MODEL_DIR)
    source: Source = DEFAULT_SOURCE
    live_period_s: Annotated[float, msgspec.Meta(gt=0, le=60)] = 0.1
    model: str = "openarm"
    threads: Annotated[int, msgspec.Meta(ge=1, le=64)] = 1


def load_model_dir(path: str | Path, robot: str, threads: int = 1) -> tuple[Bundle | None, str]:
    """The bundle in ``path`` for ``robot``'s features, or None and why not (the health's reason).

    Torch is imported, and set up for ``threads``, only when there is a model to load: without one the
    service starts in a fraction of the time (torch's import is most of a start).
    """
    path = Path(path)
    if not (path / PRETRAINED_FILE).is_file():
        missing = path if not path.is_dir() else path / PRETRAINED_FILE
        return None, f"no model: {missing} missing (run `rtamp detector train --quick`)"
    from services.detector.bundle import load_bundle
    from services.detector.models import configure_cpu

    configure_cpu(threads)
    try:
        return load_bundle(path, features=features_for(robot).names), ""
    except CheckpointError as error:
        return None, f"model refused: {error}"


class DetectorService(Service[DetectorConfig]):
    """Judges every execution of the running plan; degraded without a model, or while it cannot judge."""

    name = "detector"
    Config = DetectorConfig

    def __init__(self, config: DetectorConfig, bus: Bus) -> None:
        super().__init__(config, bus)
        self._inbox: queue.SimpleQueue[msgspec.Struct] = queue.SimpleQueue()
        self._last_observed = -1
        self._acked = -1
        self._failure: tuple[type, str] | None = None
        """The kind of message whose handling failed last, and the health's reason; cleared once one of
        that kind is handled again (a one-off failure does not degrade the health for good)."""
        self._problems: tuple[str, ...] = ()
        """The judge's problems as of the last message (the health thread must not read the judge)."""

    def setup(self) -> None:
        cfg = self.config
        self.bundle, self._why = load_model_dir(cfg.model_dir, cfg.model, cfg.threads)
        if self.bundle is None:
            (log.error if self._why.startswith("model refused") else log.warning)("%s", self._why)
        else:
            log.info("judging with %s", self._version())
        judged = JudgeConfig(cfg.robot, cfg.source, cfg.live_period_s)
        self.judge = Judge(self.bundle, judged, robot_model=cfg.model)
        self._verdicts = self.bus.publisher(VERDICT)
        self._acks = self.bus.publisher(tick_ack_topic(self.name))
        for topic in INPUTS:
            self.bus.subscribe(topic, self._inbox.put)

    def run(self, stop: threading.Event) -> None:
        while not stop.is_set():
            try:
                msg = self._inbox.get(timeout=0.1)
            except queue.Empty:
                continue
            self._process(msg)

    def condition(self) -> tuple[State, str]:
        if self.bundle is None:
            return "degraded", self._why
        failure = self._failure
        if failure is not None:
            return "degraded", failure[1]
        if self._problems:
            return "degraded", "; ".join(self._problems[-3:])
        return "ready", self._version()

    def _version(self) -> str:
        """The pre-trained model's version, and which labels the ``source`` fine-tuned ones judge."""
        version = self.bundle.checkpoints[PRETRAINED_FILE].version
        source = self.config.source
        tuned = ", ".join(self.bundle.tuned_labels(source)) or "none"
        return (
            f"model {version} ({self.bundle.path}; source {source}: fine-tuned for {tuned}, "
            f"the other labels by {PRETRAINED_FILE})"
        )

    def _process(self, msg: msgspec.Struct) -> None:
        resent = isinstance(msg, ObservedState) and msg.header.stamp_ns == self._last_observed
        if isinstance(msg, ObservedState):
            self._last_observed = msg.header.stamp_ns
        try:
            for verdict in self.judge.handle(msg):
                header = self._verdicts.header(verdict.header.stamp_ns)
                self._verdicts.publish(msgspec.structs.replace(verdict, header=header))
        except Exception as err:  # one bad message must not stop the judging or the lockstep
            log.exception("handling %s failed", type(msg).__name__)
            at = msg.header.stamp_ns / 1e9
            self._failure = (
                type(msg),
                f"handling a {type(msg).__name__} (sim time {at:.2f} s) failed: {err!r}",
            )
        else:
            if self._failure is not None and self._failure[0] is type(msg):
                self._failure = None
        self._problems = tuple(self.judge.problems)
        if resent:
            self._ack(msg.header.stamp_ns)
        elif self.judge.last_sample_ns not in (-1, self._acked):
            self._ack(self.judge.last_sample_ns)

    def _ack(self, stamp: int) -> None:
        self._acked = stamp
        self._acks.publish(TickAck(header=self._acks.header(stamp), service=self.name, stamp_ns=stamp))
