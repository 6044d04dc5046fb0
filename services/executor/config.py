"""The executor's settings and the status it reports (the Runner's contract types)."""

from __future__ import annotations

from typing import Annotated, Literal, NamedTuple

import msgspec

from common.errors import ConfigError
from common.messages import OperatorRequest

__all__ = ["Mode", "RunnerConfig", "RunnerStatus", "State"]

Mode = Literal["open_loop", "between_steps", "reactive"]
State = Literal["idle", "running", "holding", "halted", "paused", "finished", "aborted", "failed"]
Positive = Annotated[float, msgspec.Meta(gt=0)]
Probability = Annotated[float, msgspec.Meta(ge=0, le=1)]


class RunnerConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """How the executor runs plans.

    ``lease_s`` (sim time) is how long the twin may go on following the arm
    segment it was sent without word from the executor: every control period
    extends it (:class:`~common.messages.CommandLease`), so a dead or silent
    executor stops the arm within it. ``max_step_rad`` is the largest change of
    a joint's command in one control period (``control_period_s``, the twin's observe period) at a join or
    splice; ``pending_timeout_s`` (sim time) is how long the arms wait for a
    plan update (or a ``between_steps`` plan) before an operator is asked;
    ``after_halt`` is what follows a halt whose cause cleared. The tolerances
    are ``between_steps``'s, for an object's observed pose against the one the
    next action expects (m, rad).

    ``verdicts``: ``wait`` holds the arms after each action until the
    detector's final verdict on it (the second seed's execution system);
    ``ignore`` runs on. A verdict whose failure probability is above
    ``verdict_threshold`` fails the action: ``on_failed_verdict`` ``stop``
    ends the plan ``failed``, ``react`` keeps holding for the reaction an
    ``action_success`` RT raises. No verdict (or no reaction) within
    ``verdict_timeout_s`` (sim time) asks an operator.
    """

    robot: str = "sim"
    mode: Mode = "reactive"
    max_step_rad: Positive = 0.01
    control_period_s: Positive = 0.01
    lease_s: Positive = 0.05
    pending_timeout_s: Positive = 10.0
    after_halt: Literal["resume", "replan"] = "resume"
    position_tolerance_m: Positive = 0.02
    orientation_tolerance_rad: Positive = 0.3
    verdicts: Literal["ignore", "wait"] = "ignore"
    on_failed_verdict: Literal["stop", "react"] = "stop"
    verdict_timeout_s: Positive = 5.0
    verdict_threshold: Probability = 0.5

    def __post_init__(self) -> None:
        for name in ("max_step_rad", "control_period_s", "lease_s", "pending_timeout_s", "verdict_timeout_s"):
            value = getattr(self, name)
            if not value > 0:
                raise ConfigError(f"RunnerConfig.{name} must be a positive number, got {value!r}")
        if not 0 <= self.verdict_threshold <= 1:
            value = self.verdict_threshold
            raise ConfigError(f"RunnerConfig.verdict_threshold must be in [0, 1], got {value!r}")
        if self.verdicts == "wait" and self.on_failed_verdict == "react" and self.mode != "reactive":
            raise ConfigError(
                f"RunnerConfig.on_failed_verdict='react' needs mode='reactive' (got {self.mode!r}): "
                "only reactive mode takes the reaction an RT raises; use on_failed_verdict='stop'"
            )


class RunnerStatus(NamedTuple):
    """Where the executor stands: its state and why, the step it is at, and the operator request open."""

    state: State
    why: str = ""
    plan_id: str = ""
    revision: int = 0
    action_id: str = ""
    step_id: str = ""
    operator_request: OperatorRequest | None = None
