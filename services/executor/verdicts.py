"""The detector's verdicts as the executor waits for them (``verdicts: wait``, the second seed's
execution system): which verdict answers the wait for an action, and the words the executor's plan
event, status and operator request say about it.

The detector judges each *execution* (consecutive samples of one basic-action label) and publishes a
final verdict at its end; an action's last execution ends with its last step, so the final verdict on
the action that arrives while the executor holds after that step is the one it waits for. Live
verdicts (``final=False``) judge an execution still running and never answer the wait. An unavailable
verdict (the detector has no model for it) ends the wait unjudged: a stack whose detector has no model
runs on, saying so once (:data:`NO_MODEL`).
"""

from __future__ import annotations

from common.messages import Action, DetectorVerdict

__all__ = ["NO_MODEL", "answers", "failed", "failure", "overdue", "waiting"]

NO_MODEL = "the detector's verdicts are unavailable (it has no model, or does not know the plan): not awaited"


def answers(verdict: DetectorVerdict, plan_id: str, action_id: str) -> bool:
    """Whether ``verdict`` is the final judgement of action ``action_id`` of plan ``plan_id``."""
    return verdict.final and verdict.plan_id == plan_id and verdict.action_id == action_id


def failed(verdict: DetectorVerdict, threshold: float) -> bool:
    """A failure probability above ``threshold`` fails the action (with softmax outputs and 0.5, the
    same as failure above success)."""
    return verdict.failure > threshold


def failure(verdict: DetectorVerdict, action: Action, threshold: float) -> str:
    """What a failed verdict says: the action, the label judged, the probability, the model."""
    label = f"{verdict.label} " if verdict.label else ""
    return (
        f"the detector judged action {action.id} ({action.name}) failed: {label}failure "
        f"p={verdict.failure:.2f} > {threshold:g} (model {verdict.model or 'unnamed'})"
    )


def waiting(action: Action) -> str:
    return f"waiting for the detector's verdict on action {action.id} ({action.name})"


def overdue(action: Action, verdict: DetectorVerdict | None, timeout_s: float, threshold: float) -> str:
    """What an operator is asked when the wait ran out: no verdict, or no reaction to a failed one."""
    if verdict is None:
        return f"no verdict from the detector on action {action.id} ({action.name}) within {timeout_s:g} s"
    return f"{failure(verdict, action, threshold)}; no reaction came within {timeout_s:g} s"
