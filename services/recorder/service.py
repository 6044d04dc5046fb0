"""The recorder service: writes everything a robot publishes to MCAP, and shows it live.

It subscribes to ``rt/<robot>/**`` (liveliness tokens excluded), decodes each
sample by the type its encoding names, and logs it as JSON on the channel of
its key, stamped with the wall time it arrived. Every ``flush_period_s`` it
closes the current chunk, so a killed recorder loses at most that much, and
then checks rotation: past ``rotate_mb`` on disk or ``rotate_s`` of age the
file is finished and the next part opened, and retention deletes the oldest
recordings in its directory beyond ``keep_mb`` or ``keep_days`` (also at
start). On a clean stop it writes the summary Foxglove uses to seek. With
``live`` the same channels are also served on a Foxglove WebSocket server, and
a viewer that subscribes to a 3D view is sent its latest message then, since
the scenes are only sent when they change.
"""

from __future__ import annotations

import logging
import os
import platform
import threading
import time
from collections.abc import Callable
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Annotated

import foxglove
import msgspec
from foxglove.websocket import ChannelView, Client, ServerListener

from common.bus import Bus
from common.config import ServiceConfig
from common.errors import ConfigError
from common.recording import McapLog, RecordingError, ViewError, retention
from common.recording.writer import DEFAULT_VIEW_RATE_HZ
from common.runtime import Service, State, software_version
from common.topics import robot_pattern

__all__ = ["RecorderConfig", "RecorderService"]

log = logging.getLogger(__name__)

NonNegative = Annotated[float, msgspec.Meta(ge=0)]
_PACKAGES = ("eclipse-zenoh", "msgspec", "foxglove-sdk", "mcap")
"""The libraries whose versions decide how a recording was written, named in its metadata."""


def _version(package: str) -> str:
    try:
        return version(package)
    except PackageNotFoundError:
        return "unknown"


def default_directory() -> str:
    """``$RTAMP_RUN_DIR/recordings``, the run directory convention (``./runs`` by default)."""
    return str(Path(os.environ.get("RTAMP_RUN_DIR", "runs")) / "recordings")


class RecorderConfig(ServiceConfig, kw_only=True, forbid_unknown_fields=True):
    """Where to write, how often to flush, when to rotate, and whether to serve live.

    ``file`` names the recording; empty means ``<robot>-<UTC date-time>.mcap``
    in ``directory``. A relative ``file`` is taken inside ``directory``.
    ``rotate_mb`` and ``rotate_s`` of 0 never rotate; ``keep_mb`` and
    ``keep_days`` of 0 keep everything. The stack (``deploy/graph.yaml``) turns
    both on; off by default, so a recorder given one file writes one file and
    deletes nothing beside it.
    """

    directory: str = msgspec.field(default_factory=default_directory)
    file: str = ""
    flush_period_s: Annotated[float, msgspec.Meta(gt=0, le=60)] = 1.0
    chunk_size: Annotated[int, msgspec.Meta(ge=4096)] = 1 << 20
    rotate_mb: NonNegative = 0.0
    rotate_s: NonNegative = 0.0
    keep_mb: NonNegative = 0.0
    keep_days: NonNegative = 0.0
    view_rate_hz: NonNegative = DEFAULT_VIEW_RATE_HZ
    live: bool = False
    live_host: str = "127.0.0.1"
    live_port: Annotated[int, msgspec.Meta(ge=0, le=65535)] = 8765

    def __post_init__(self) -> None:
        if self.keep_mb > 0 and self.rotate_mb >= self.keep_mb:
            raise ConfigError(
                f"RecorderConfig.keep_mb={self.keep_mb:g} must be above rotate_mb={self.rotate_mb:g}: "
                "the part being written grows to rotate_mb before it may be deleted"
            )

    def path(self) -> Path:
        name = self.file or f"{self.robot}-{time.strftime('%Y%m%d-%H%M%S', time.gmtime())}.mcap"
        return Path(self.directory) / name


class _LateViewers(ServerListener):
    """Sends a live client that subscribes to a 3D view the view's latest message (``McapLog.resend``).

    The SDK calls this on its own thread, which must not wait for the recording's write lock: the
    thread that writes holds that lock while it is inside the SDK, logging to the live server, and may
    need what the SDK holds while it calls here. So the re-send runs on a thread of its own (a viewer
    subscribes rarely), and an error there is logged, having nowhere else to go.
    """

    def __init__(self, resend: Callable[[str], None]) -> None:
        self._resend = resend

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        topic, client_id = channel.topic, client.id
        threading.Thread(target=self._send, args=(topic, client_id), name="resend", daemon=True).start()

    def _send(self, topic: str, client_id: int) -> None:
        try:
            self._resend(topic)
        except Exception:  # see the class docstring
            log.exception("cannot re-send %s to live client %d", topic, client_id)


class RecorderService(Service[RecorderConfig]):
    """Records the robot's traffic; degraded, with why, if the file cannot be written."""

    name = "recorder"
    Config = RecorderConfig

    def __init__(self, config: RecorderConfig, bus: Bus) -> None:
        super().__init__(config, bus)
        self._failure = ""
        self._server: foxglove.WebSocketServer | None = None

    def setup(self) -> None:
        path = self.config.path()
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise RecordingError(
                f"cannot create the recordings directory {path.parent}: {err.strerror}"
            ) from None
        live = foxglove.Context() if self.config.live else None
        if live is not None:
            self._server = self._serve_live(live)
        try:
            self.mcap = McapLog(
                path,
                chunk_size=self.config.chunk_size,
                metadata=self._metadata(),
                view_rate_hz=self.config.view_rate_hz,
                live=live,
            )
        except RecordingError:
            if self._server is not None:
                self._server.stop()
            raise
        self._part_opened = time.monotonic()
        self._guard(self._prune)
        self.bus.subscribe_any(robot_pattern(self.config.robot), self._on_message, catalogued=True)

    def run(self, stop: threading.Event) -> None:
        while not stop.wait(self.config.flush_period_s):
            self._guard(self._tick)

    def shutdown(self) -> None:
        if self._server is not None:
            self._server.stop()
        self._guard(self.mcap.close)

    def condition(self) -> tuple[State, str]:
        if self._failure:
            return "degraded", self._failure
        return "ready", ""

    def _on_message(self, key: str, msg: msgspec.Struct) -> None:
        """Record one message; one the views cannot show is counted by the bus (its handler failed)
        and the recording goes on, while a write that fails degrades the service (see _failed)."""
        try:
            self.mcap.write(key, msg, time.time_ns())
        except ViewError:
            raise
        except Exception as err:  # see _failed
            self._failed(err)

    def _tick(self) -> None:
        """Flush, then rotate and prune if the part is due; all on the one thread that calls run()."""
        self.mcap.flush()
        if self._rotation_due():
            path = self.mcap.rotate()
            self._part_opened = time.monotonic()
            log.info("rotated to %s", path)
            self._prune()

    def _prune(self) -> None:
        """Keep the recording's directory within ``keep_mb`` and ``keep_days``; retention logs each file."""
        cfg = self.config
        if cfg.keep_mb > 0 or cfg.keep_days > 0:
            retention.prune(
                self.mcap.path.parent,
                current=self.mcap.path,
                keep_bytes=cfg.keep_mb * 1e6,
                keep_age_s=cfg.keep_days * 86400,
                reserve_bytes=cfg.rotate_mb * 1e6,
                now_s=time.time(),
            )

    def _rotation_due(self) -> bool:
        cfg = self.config
        too_big = cfg.rotate_mb > 0 and self.mcap.size_bytes() >= cfg.rotate_mb * 1e6
        too_old = cfg.rotate_s > 0 and time.monotonic() - self._part_opened >= cfg.rotate_s
        return too_big or too_old

    def _serve_live(self, context: foxglove.Context) -> foxglove.WebSocketServer:
        host, port = self.config.live_host, self.config.live_port
        try:
            server = foxglove.start_server(
                name=f"rtamp recorder ({self.config.robot})",
                host=host,
                port=port,
                context=context,
                server_listener=_LateViewers(self._resend),
            )
        except Exception as err:  # the SDK's bind errors have no public type
            raise RecordingError(f"cannot serve live on {host}:{port}: {err}") from err
        log.info("serving live on ws://%s:%d", host, server.port)
        return server

    def _resend(self, topic: str) -> None:
        """Called only once a client subscribes, which needs a channel, which ``self.mcap`` makes first."""
        self.mcap.resend(topic)

    def _guard(self, action: Callable[[], None]) -> None:
        try:
            action()
        except Exception as err:  # see _failed
            self._failed(err)

    def _failed(self, err: Exception) -> None:
        """A write that fails (disk full, file gone) degrades the service instead of stopping it.

        The SDK's I/O errors have no public type, hence the broad catches; the
        error is logged with its traceback once and shown in health.
        """
        if not self._failure:
            log.error("cannot write %s", self.mcap.path, exc_info=err)
        self._failure = f"cannot write {self.mcap.path}: {err}"

    def _metadata(self) -> dict[str, str]:
        return {
            "robot": self.config.robot,
            "router": self.config.bus.router,
            "python": platform.python_version(),
            "version": software_version(),
            "versions": msgspec.json.encode({name: _version(name) for name in _PACKAGES}).decode(),
            "started_ns": str(time.time_ns()),
            "config": msgspec.json.encode(self.config).decode(),
        }
