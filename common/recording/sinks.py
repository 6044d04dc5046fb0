"""Where what is recorded goes: the file, and the live server when there is one.

The file and the live server sit on Foxglove contexts of their own rather than
sharing one. A viewer that joins late has to be sent the views that are only
sent when they change (the scene, the robot) again, and the SDK's Python
binding cannot log to one client: ``Channel.log`` takes a sink id, but the
``Client`` its server listener is given carries only a client id, not its
sink's. So a re-send is logged on the live context, whose only sinks are the
WebSocket server's clients, and the file never holds a message twice; every
other message is logged on both contexts, the same bytes, so a live client sees
exactly what is recorded. A client already watching gets the re-sent view
again too, which changes nothing it shows: each such view is whole in itself.
"""

from __future__ import annotations

import foxglove

__all__ = ["Outlet", "Sinks"]


class Outlet:
    """One topic: a channel on the file's context, and one on the live context when there is one.

    A ``latched`` outlet keeps its last message, for :meth:`resend`.
    """

    def __init__(
        self,
        contexts: tuple[foxglove.Context, ...],
        topic: str,
        *,
        schema: foxglove.Schema,
        message_encoding: str,
        metadata: dict[str, str],
        latched: bool,
    ) -> None:
        self._channels = tuple(
            foxglove.Channel(
                topic, schema=schema, message_encoding=message_encoding, context=context, metadata=metadata
            )
            for context in contexts
        )
        self._latched = latched
        self._last: tuple[bytes, int] | None = None

    def log(self, data: bytes, log_time_ns: int) -> None:
        """Log ``data`` on every context, stamped ``log_time_ns``."""
        for channel in self._channels:
            channel.log(data, log_time=log_time_ns)
        if self._latched:
            self._last = (data, log_time_ns)

    def resend(self) -> None:
        """Log the last message again, with its own log time, on the live channel only."""
        if self._last is not None and len(self._channels) > 1:
            data, log_time_ns = self._last
            self._channels[1].log(data, log_time=log_time_ns)


class Sinks:
    """The file's context, the live server's (``live``, None when not serving live), and their outlets."""

    def __init__(self, live: foxglove.Context | None) -> None:
        self.file = foxglove.Context()
        self._contexts = (self.file,) if live is None else (self.file, live)
        self._latched: dict[str, Outlet] = {}

    def outlet(
        self,
        topic: str,
        *,
        schema: foxglove.Schema,
        message_encoding: str,
        metadata: dict[str, str],
        latched: bool = False,
    ) -> Outlet:
        """A new outlet on ``topic``; a ``latched`` one can be re-sent by topic, so its topic is unique."""
        outlet = Outlet(
            self._contexts,
            topic,
            schema=schema,
            message_encoding=message_encoding,
            metadata=metadata,
            latched=latched,
        )
        if latched:
            self._latched[topic] = outlet
        return outlet

    def resend(self, topic: str) -> None:
        """Re-send the last message of the latched outlet on ``topic`` to the live server; others: nothing."""
        outlet = self._latched.get(topic)
        if outlet is not None:
            outlet.resend()
