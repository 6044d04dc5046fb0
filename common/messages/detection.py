"""The failure detector's judgement of an action."""

from __future__ import annotations

from typing import Annotated

import msgspec

from common.messages.base import Header

__all__ = ["DetectorVerdict"]

Probability = Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]


class DetectorVerdict(msgspec.Struct, frozen=True):
    """Success/failure probabilities for one execution of a plan action: ``label`` (the basic action judged,
    ``services/detector/labels.toml``) of action ``action_id``.

    ``final`` at the execution's end (the seed's sensing interface), else a live judgement of the window
    so far while it runs. ``available`` False: the detector has no model (or cannot judge this plan), so
    ``success`` and ``failure`` are 0.0 and say nothing; the message still tells a waiting executor the
    execution ended. ``model`` is the version of the checkpoint that judged it.
    """

    header: Header
    plan_id: str
    action_id: str
    action_name: str
    success: Probability
    failure: Probability
    model: str = ""
    final: bool = True
    label: str = ""
    available: bool = True
