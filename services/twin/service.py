"""The twin service loop on the bus.

It joins the bus, reports health and liveliness and stops cleanly; its domain
logic (MuJoCo) lands with the issue that builds it, on this same lifecycle.
"""

from __future__ import annotations

from common.runtime import Service

__all__ = ["TwinService"]


class TwinService(Service):
    name = "twin"
