"""A test peer process: acknowledges every observed state it receives with a tick-ack.

It is a real service on the shared runtime, so tests that use it exercise the
bus, the codec and the lifecycle across a process boundary.
"""

from __future__ import annotations

import sys

from common.messages import ObservedState, TickAck
from common.runtime import Service, main_for
from common.topics import OBSERVED, tick_ack_topic


class Ticker(Service):
    name = "ticker"

    def setup(self) -> None:
        self._acks = self.bus.publisher(tick_ack_topic(self.name))
        self.bus.subscribe(OBSERVED, self._on_observed)

    def _on_observed(self, msg: ObservedState) -> None:
        header = self._acks.header(msg.header.stamp_ns)
        self._acks.publish(TickAck(header=header, service=self.name, stamp_ns=msg.header.stamp_ns))


if __name__ == "__main__":
    sys.exit(main_for(Ticker))
