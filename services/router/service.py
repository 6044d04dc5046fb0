"""A zenoh router in its own process, started first by the supervisor.

Clients (every other service) connect to its listen endpoint; with multicast
scouting off, this router is how they find each other.
"""

from __future__ import annotations

import msgspec

from common.config import ServiceConfig
from common.runtime import Service

__all__ = ["RouterConfig", "RouterService"]


class RouterConfig(ServiceConfig, kw_only=True, forbid_unknown_fields=True):
    """The router listens on ``bus.listen``, or else on the ``bus.router`` endpoint clients use."""

    def __post_init__(self) -> None:
        self.bus = msgspec.structs.replace(self.bus, mode="router")


class RouterService(Service[RouterConfig]):
    """Routes samples between clients; its own bus session *is* the router."""

    name = "router"
    Config = RouterConfig
