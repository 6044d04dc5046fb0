"""The planner service loop on the bus.

It joins the bus, reports health and liveliness and stops cleanly; its domain
logic (planning) lands with the issue that builds it, on this same lifecycle.
"""

from __future__ import annotations

from common.runtime import Service

__all__ = ["PlannerService"]


class PlannerService(Service):
    name = "planner"
