"""A test peer process whose shutdown never finishes (until killed): what a service hung on stop does."""

from __future__ import annotations

import sys
import threading

from common.runtime import Service, main_for


class Stuck(Service):
    name = "stuck"

    def shutdown(self) -> None:
        hold_the_stop()


def hold_the_stop() -> None:
    threading.Event().wait()


if __name__ == "__main__":
    sys.exit(main_for(Stuck))
