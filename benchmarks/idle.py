"""A service that does nothing, under any name: the baseline of ``rtamp bench up``.

``python -m benchmarks.idle NAME [service options]`` joins the bus as ``NAME`` on the shared runtime
(interpreter, bus session, health, liveliness token) and sets nothing up, so a stack whose services are
all idle ones starts in what any stack of that many Python processes on this bus costs.
"""

from __future__ import annotations

import sys

from common.runtime import Service, main_for


def idle_service(name: str) -> type[Service]:
    return type(f"Idle_{name}", (Service,), {"name": name})


if __name__ == "__main__":
    sys.exit(main_for(idle_service(sys.argv[1]), sys.argv[2:]))
