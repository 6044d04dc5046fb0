"""What a collection is made of, as strict Structs: they go verbatim into the dataset's manifest.

The same config and seed give the same dataset (the arrays, the manifest but for its timing): every
episode draws from its own generator ``(seed, episode index)``, so neither the number of workers nor
the order they finish in changes what an episode is.
"""

from __future__ import annotations

from typing import Annotated

import msgspec

from cli.detector.collect.faults import FAILURE_KINDS, check_kinds
from cli.detector.collect.tasks import FAMILIES
from common.errors import ConfigError

__all__ = ["DEFAULT_SCENES", "CollectConfig", "DemoConfig"]

DEFAULT_SCENES = {"coaster": 0.5, "pour": 0.25, "plug": 0.25}
"""Half the episodes pick and place (with handovers), a quarter each pour and unplug."""

Count = Annotated[int, msgspec.Meta(ge=1, le=1_000_000)]
Seconds = Annotated[float, msgspec.Meta(ge=0.0, le=600.0)]
Fraction = Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]
Seed = Annotated[int, msgspec.Meta(ge=0, le=2**63 - 1)]


class CollectConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Random executions: ``episodes`` of them, ``failure_rate`` the chance an episode gets a fault,
    ``faults`` the kinds it may be (:data:`~.faults.FAILURE_KINDS`; fewer to collect more of the rare
    ones, e.g. the slips, target moves and spills few actions of a random dataset end in: an episode
    whose plan allows none of them then gets no fault, so fewer than ``failure_rate`` have one),
    ``scenes`` the weight of each scene family (:data:`~.tasks.FAMILIES`), ``lead_s``/``settle_s`` the
    idle sim time before the plan and after its end, ``noise`` the twin's observation noise (on, as the
    detector will see it), ``episodes_per_shard`` how many episodes one npz file holds."""

    episodes: Count = 200
    seed: Seed = 0
    failure_rate: Fraction = 0.5
    faults: tuple[str, ...] = FAILURE_KINDS
    scenes: dict[str, float] = msgspec.field(default_factory=lambda: dict(DEFAULT_SCENES))
    lead_s: Seconds = 0.3
    settle_s: Seconds = 0.5
    timeout_s: Annotated[float, msgspec.Meta(gt=0.0, le=600.0)] = 60.0
    noise: bool = True
    robot: str = "openarm"
    episodes_per_shard: Count = 50

    def __post_init__(self) -> None:
        check_kinds(self.faults)
        unknown = sorted(set(self.scenes) - set(FAMILIES))
        if unknown:
            raise ConfigError(f"scenes {unknown} have no random tasks; scenes: {', '.join(FAMILIES)}")
        if not self.scenes or any(not w >= 0 for w in self.scenes.values()) or sum(self.scenes.values()) <= 0:
            raise ConfigError(f"scene weights must be >= 0 with a positive sum; got {self.scenes}")


class DemoConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Pick-and-place demonstrations: ``n`` of them in the coaster scene, objects placed at random, each
    action's motion played ``speed`` times slower or faster (a factor drawn per action: 1.2 is 20 % slower),
    after ``lead_s`` of standing still (drawn), without faults."""

    n: Count = 5
    seed: Seed = 0
    speed: tuple[float, float] = (0.85, 1.3)
    lead_s: tuple[float, float] = (0.2, 0.8)
    settle_s: Seconds = 0.5
    noise: bool = True
    robot: str = "openarm"

    def __post_init__(self) -> None:
        for name in ("speed", "lead_s"):
            low, high = getattr(self, name)
            if not 0 <= low <= high:
                raise ConfigError(
                    f"{name} must be a range [low, high] with 0 <= low <= high; got {[low, high]}"
                )
        if self.speed[0] <= 0:
            raise ConfigError(f"speed factors must be positive; got {list(self.speed)}")
