"""The failure detector's judgement of an action."""

from __future__ import annotations

from typing import Annotated

import msgspec

from common.messages.base import Header

__all__ = ["DetectorVerdict"]

Probability = Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]


class DetectorVerdict(msgspec.Struct, frozen=True):
    """Success/failure probabilities for one action, judged at its end (or live, as a monitor)."""

    header: Header
    plan_id: str
    action_id: str
    action_name: str
    success: Probability
    failure: Probability
    model: str = ""
    final: bool = True
