"""Re-publish a recording onto the bus with its original spacing, or faster.

Each message goes back out on the key it was recorded from (or the same key of
another robot), as msgpack with its type in the encoding, so a service under
test cannot tell replayed traffic from live traffic. Spacing follows the log
times (when the recorder received each message), divided by ``rate``.
"""

from __future__ import annotations

import fnmatch
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence

from common import codec
from common.bus import Bus, Publisher
from common.recording.reader import Recorded, Recording
from common.topics import Topic

__all__ = ["DEFAULT_EXCLUDE", "replay", "topic_filter"]

DEFAULT_EXCLUDE = ("*/health",)
"""Health is introspection of processes that are not running now; replay leaves it out by default."""


def topic_filter(
    include: Sequence[str] = (), exclude: Sequence[str] = DEFAULT_EXCLUDE
) -> Callable[[str], bool]:
    """Select keys by topic id (``service/name``) glob patterns; no ``include`` means all."""

    def select(key: str) -> bool:
        topic_id = "/".join(key.split("/")[2:])
        if any(fnmatch.fnmatchcase(topic_id, p) for p in exclude):
            return False
        return not include or any(fnmatch.fnmatchcase(topic_id, p) for p in include)

    return select


class _Publishers:
    """One publisher per replayed key, declared on first use."""

    def __init__(self, bus: Bus, robot: str | None) -> None:
        self._bus = bus
        self._robot = robot
        self._by_key: dict[str, Publisher] = {}

    def get(self, rec: Recorded) -> Publisher:
        pub = self._by_key.get(rec.key)
        if pub is None:
            _, robot, service, name = rec.key.split("/")
            topic = Topic(service, name, codec.message_type(rec.type_name))
            pub = self._by_key[rec.key] = self._bus.publisher(topic, robot=self._robot or robot)
        return pub


def replay(
    bus: Bus,
    recording: Recording,
    *,
    rate: float = 1.0,
    select: Callable[[str], bool] | None = None,
    robot: str | None = None,
    stop: threading.Event | None = None,
) -> Counter[str]:
    """Publish the selected messages; ``rate`` 0 means as fast as the bus takes them.

    Returns how many messages went out per original key. ``stop`` ends the replay early.
    """
    stop = stop or threading.Event()
    publishers = _Publishers(bus, robot)
    sent: Counter[str] = Counter()
    start_wall = time.monotonic()
    first_ns: int | None = None
    for rec in recording.messages(select):
        first_ns = rec.log_time_ns if first_ns is None else first_ns
        if rate > 0:
            due = start_wall + (rec.log_time_ns - first_ns) / 1e9 / rate
            if stop.wait(max(0.0, due - time.monotonic())):
                break
        elif stop.is_set():
            break
        publishers.get(rec).put_raw(rec.msgpack())
        sent[rec.key] += 1
    return sent
