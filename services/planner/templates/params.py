"""The numbers of the geometric templates, read from :file:`domain/templates.toml` (data users edit)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import msgspec

from services.planner.errors import DomainError

__all__ = ["DEFAULT_TEMPLATES", "TemplateParams", "load_template_params"]

DEFAULT_TEMPLATES = Path(__file__).parent.parent / "domain" / "templates.toml"

Vec = tuple[float, float, float]


class _Strict(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    pass


class GripperParams(_Strict):
    open: float = 1.0
    closed: float = 0.0
    settle_s: float = 0.4


class PickParams(_Strict):
    standoff_m: float = 0.10
    lift_m: float = 0.08
    depth_m: dict[str, float] = {}

    def depth(self, lineage: Sequence[str]) -> float:
        """How much deeper than its centre a thing is grasped: by its name, then its types."""
        return next((self.depth_m[key] for key in lineage if key in self.depth_m), 0.0)


class PlaceParams(_Strict):
    above_m: float = 0.08
    clearance_m: float = 0.02
    lower_speed_m_s: float = 0.05
    retreat_m: float = 0.10


class PourParams(_Strict):
    at: Vec = (0.02, -0.08, 0.12)
    yaw_deg: float = 30.0
    rolls_deg: tuple[float, ...] = (-20.0, -130.0)
    dwell_s: float = 1.0


class PullParams(_Strict):
    distance_m: float = 0.10
    speed_m_s: float = 0.04


class HandoverParams(_Strict):
    object_at: Vec = (0.0, 0.0, -0.04)
    take_below_top_m: float = 0.015
    give_yaw_deg: float = 60.0
    take_yaw_deg: float = 15.0
    standoff_m: float = 0.10
    retreat_m: float = 0.10


class TemplateParams(_Strict):
    """Every template's parameters; see the comments in :file:`domain/templates.toml`."""

    approach_axis: Vec = (0.0, 0.0, -1.0)
    expected_predicates: tuple[str, ...] = ("bound", "on", "connected", "free")
    gripper: GripperParams = GripperParams()
    pick: PickParams = PickParams()
    place: PlaceParams = PlaceParams()
    pour: PourParams = PourParams()
    pull: PullParams = PullParams()
    handover: HandoverParams = HandoverParams()


def load_template_params(path: Path = DEFAULT_TEMPLATES) -> TemplateParams:
    """Read template parameters; a missing file or a wrong field raises :class:`DomainError` naming it."""
    try:
        return msgspec.toml.decode(Path(path).read_bytes(), type=TemplateParams)
    except (OSError, msgspec.DecodeError) as error:
        raise DomainError(f"cannot read template parameters {path}: {error}") from None
