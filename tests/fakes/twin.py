"""A stand-in twin: the same service name and topics, observably another implementation.

``python -m tests.fakes.twin`` joins the bus as ``twin`` and publishes an
observed state carrying the fact ``fake_twin()`` every 50 ms, so a test can
tell from the bus alone that the swap took effect.
"""

from __future__ import annotations

import sys
import threading

from common.messages import Fact, ObservedState
from common.runtime import Service, main_for
from common.topics import OBSERVED

__all__ = ["MARK", "FakeTwin"]

MARK = Fact("fake_twin")
PERIOD_S = 0.05


class FakeTwin(Service):
    name = "twin"

    def setup(self) -> None:
        self._pub = self.bus.publisher(OBSERVED)

    def run(self, stop: threading.Event) -> None:
        step = 0
        while not stop.wait(PERIOD_S):
            step += 1
            stamp_ns = int(step * PERIOD_S * 1e9)
            self._pub.publish(ObservedState(header=self._pub.header(stamp_ns), facts=[MARK]))


if __name__ == "__main__":
    sys.exit(main_for(FakeTwin))
