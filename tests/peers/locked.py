"""A test peer whose main thread holds its stop event's lock when the signal comes: where a signal lands
inside ``Event.wait``. A handler that sets the event itself deadlocks there; the runtime's does not."""

from __future__ import annotations

import sys
import threading
import time

from common.runtime import Service, main_for

HELD_S = 1.0


class Locked(Service):
    name = "locked"

    def run(self, stop: threading.Event) -> None:
        with stop._cond:  # what Event.wait holds around its bookkeeping
            print("holding the stop's lock", flush=True)
            time.sleep(HELD_S)
        stop.wait()


if __name__ == "__main__":
    sys.exit(main_for(Locked))
