"""A thin typed layer over one zenoh session per process.

Publish a Struct and it travels as msgpack with its type name in the encoding
schema; subscribe with a topic and a callback and receive decoded Structs. A
payload that does not decode is counted and logged with its key and the decode
error, and the process keeps handling good messages. Multicast scouting is off:
processes meet only through the router named in :class:`BusConfig`.
"""

from __future__ import annotations

import contextlib
import json
import logging
import threading
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, Generic, Literal, TypeVar

import msgspec
import zenoh

from common import codec
from common.errors import BusError, ConfigError, DecodeError, RejectedError
from common.messages import Header
from common.topics import Topic, alive_key, alive_pattern, topic_by_key

__all__ = [
    "MSGPACK",
    "Access",
    "Bus",
    "BusConfig",
    "BusStats",
    "Publisher",
    "encoding_for",
    "read_access",
    "read_credential",
    "schema_of",
]

log = logging.getLogger(__name__)

MSGPACK = "application/msgpack"
_LOG_FIRST = 10
_LOG_EVERY = 1000

M = TypeVar("M", bound=msgspec.Struct)


def _in_wire_order(on_sample: Callable[[zenoh.Sample], None]) -> zenoh.handlers.Callback:
    """Run the callback on the session's receiving thread, not on a Python thread of its own.

    zenoh-python's default hands each subscription its own thread, so samples of two topics sent one
    after the other could reach their callbacks in either order. Lockstep and replay depend on that
    order (a plan update published before a tick-ack must reach the executor before the tick it
    released), so typed subscriptions are delivered in the order their link received them. Their
    callbacks must therefore be quick (the services' decode and queue): zenoh counts the lease on the
    receiving task, so a batch whose callbacks take longer than ``lease_ms`` closes the link, and what
    arrives before it reopens is lost (seen in a test process whose piled-up watchers decoded every
    observed state five times over on a loaded machine: its link dropped every 4-5 s). Subscriptions
    to every key (recorder, echo), whose callbacks write files or print, keep a thread of their own.
    """
    return zenoh.handlers.Callback(on_sample, indirect=False)


class BusConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """How a process joins the bus.

    ``router`` is the endpoint clients connect to; a process in ``router`` mode
    listens on ``listen`` instead. ``lease_ms`` bounds how long a hung peer
    keeps its liveliness token; a client waits up to ``connect_timeout_ms``
    for the router, so start order under the supervisor does not matter.

    ``credential`` is the file of this process's identity (one ``user:password``
    line, zenoh's user/password authentication); ``access`` (router only) the
    file of who may connect and what each may do (:mod:`cli.access` writes both
    for a stack; ``RTAMP_CREDENTIAL`` and ``RTAMP_ACCESS`` name them to a
    service). Neither file's content is ever logged.
    """

    router: str = "tcp/127.0.0.1:7447"
    mode: Literal["client", "peer", "router"] = "client"
    listen: list[str] = []
    lease_ms: Annotated[int, msgspec.Meta(ge=100)] = 1000
    connect_timeout_ms: Annotated[int, msgspec.Meta(ge=0)] = 10000
    credential: str = ""
    access: str = ""
    stuck_close_ms: Annotated[int, msgspec.Meta(ge=1, le=60_000)] = 40
    """(Router) How long a sample that must not be dropped waits for room toward a peer that no longer
    reads before the router closes that peer's link (zenoh's ``wait_before_close``, 5 s by default, in
    which one stopped subscriber held up everyone's commands). Shorter than the twin's command lease
    (50 ms), so a stuck reader cannot cost the arm its lease; long enough for a reader's pause under load
    once its socket's buffers and the router's queue toward it (:data:`ROUTER_QUEUE_BATCHES`) are full.
    A flood faster than its reader can take is cut rather than slowed: the throughput benchmarks start
    their routers with zenoh's 5 s (``rtamp bench bus``; ``rtamp bench stall`` measures this default)."""

    def zenoh_config(self) -> zenoh.Config:
        cfg = zenoh.Config()
        cfg.insert_json5("mode", json.dumps(self.mode))
        cfg.insert_json5("scouting/multicast/enabled", "false")
        cfg.insert_json5("transport/link/tx/lease", str(self.lease_ms))
        cfg.insert_json5("transport/link/tx/keep_alive", "4")
        if self.credential:
            user, password = read_credential(self.credential)
            cfg.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
            cfg.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
        if self.mode == "router":
            cfg.insert_json5("listen/endpoints", json.dumps(self.listen or [self.router]))
            cfg.insert_json5("connect/endpoints", "[]")
            block = "transport/link/tx/queue/congestion_control/block/wait_before_close"
            cfg.insert_json5(block, str(self.stuck_close_ms * 1000))
            for priority in _DEEP_QUEUES:
                cfg.insert_json5(f"transport/link/tx/queue/size/{priority}", str(ROUTER_QUEUE_BATCHES))
            if self.access:
                users, acl = read_access(self.access)
                cfg.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(users))
                cfg.insert_json5("access_control", json.dumps(acl))
        else:
            cfg.insert_json5("connect/endpoints", json.dumps([self.router]))
            cfg.insert_json5("connect/timeout_ms", str(self.connect_timeout_ms))
            cfg.insert_json5(
                "connect/retry",
                '{"period_init_ms": 50, "period_max_ms": 250, "period_increase_factor": 2}',
            )
            cfg.insert_json5("listen/endpoints", "[]")
        return cfg


ROUTER_QUEUE_BATCHES = 16
"""Batches (64 KiB each, allocated as needed) a router queues toward one peer per priority of the
stack's traffic, zenoh's default being 2: a reader's short pause is absorbed before anyone waits."""
_DEEP_QUEUES = ("real_time", "data")


class Access(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """A router's access file: the credentials it admits (zenoh's dictionary file, ``user:password``
    lines) and its access control (zenoh's ``access_control`` section, default deny)."""

    users: str
    access_control: dict[str, Any]


def read_credential(path: str) -> tuple[str, str]:
    """``(user, password)`` from a credential file; the error names the file, never its content."""
    try:
        text = Path(path).read_text().strip()
    except OSError as err:
        raise ConfigError(f"cannot read the bus credential {path}: {err.strerror or err}") from None
    user, sep, password = text.partition(":")
    if not sep or not user or not password or "\n" in text:
        raise ConfigError(f"the bus credential {path} is not one line of the form user:password")
    return user, password


def read_access(path: str) -> tuple[str, dict[str, Any]]:
    """The dictionary file and the access control of a router's access file."""
    try:
        access = msgspec.json.decode(Path(path).read_bytes(), type=Access)
    except OSError as err:
        raise ConfigError(f"cannot read the router's access file {path}: {err.strerror or err}") from None
    except msgspec.DecodeError as err:
        raise ConfigError(f"the router's access file {path} is not valid: {err}") from None
    return access.users, access.access_control


def _session_error(config: BusConfig, err: zenoh.ZError) -> str:
    """What went wrong opening a session, in words: zenoh's text names a source file and line of its own."""
    text = str(err)
    if "Unable to connect" in text:
        why = (
            f"or it does not accept the credential of {read_credential(config.credential)[0]}"
            if config.credential
            else "or it admits only sessions with a credential (a stack's router does)"
        )
        waited = f"waited {config.connect_timeout_ms} ms"
        return f"no zenoh router answers at {config.router} ({waited}), {why}"
    if "Endpoints must be of the form" in text:
        bad = config.router if config.mode != "router" else ", ".join(config.listen or [config.router])
        return f"{bad!r} is not a zenoh endpoint: write <protocol>/<address>, e.g. tcp/127.0.0.1:7447"
    return f"cannot open zenoh session ({config.mode} -> {config.router}): {text.split(' at /')[0]}"


def encoding_for(type_: type) -> zenoh.Encoding:
    """``application/msgpack;<TypeName>``: any tool can decode any sample from this."""
    return zenoh.Encoding(MSGPACK).with_schema(type_.__name__)


def schema_of(sample: zenoh.Sample) -> str | None:
    """The type name a sample's encoding carries, or None for untyped payloads."""
    text = str(sample.encoding)
    if not text.startswith(MSGPACK + ";"):
        return None
    return text.split(";", 1)[1] or None


class BusStats:
    """Counters a service exposes in its health: samples received, bad payloads, failing callbacks.

    ``received`` is counted per subscription by the thread that delivers it
    (zenoh's, or a publishing thread of the same session), without a lock on the
    hot path: a count may rarely be lost to a race. Errors are rare and counted
    per key.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._received: list[list[int]] = []
        self.decode_errors: Counter[str] = Counter()
        self.callback_errors: Counter[str] = Counter()
        self._rejected: Counter[tuple[str, str]] = Counter()

    def receive_counter(self) -> list[int]:
        """A one-element counter for one subscription's callback to increment."""
        cell = [0]
        with self._lock:
            self._received.append(cell)
        return cell

    def count(self, counter: Counter[str], key: str, reason: str) -> int:
        """Count one sample on ``key`` that was not handled, in ``counter`` and by ``reason``."""
        with self._lock:
            counter[key] += 1
            self._rejected[(key, reason)] += 1
            return counter[key]

    def reject(self, key: str, reason: str) -> int:
        """Count one message on ``key`` a service decoded but would not take (its queue full, ...)."""
        with self._lock:
            self._rejected[(key, reason)] += 1
            return self._rejected[(key, reason)]

    def rejected(self) -> dict[str, dict[str, int]]:
        """Samples not handled, per key and reason (``does not decode``, ``wrong type``, ...)."""
        with self._lock:
            out: dict[str, dict[str, int]] = {}
            for (key, reason), n in self._rejected.items():
                out.setdefault(key, {})[reason] = n
            return out

    def totals(self) -> dict[str, int]:
        with self._lock:
            return {
                "received": sum(cell[0] for cell in self._received),
                "decode_errors": sum(self.decode_errors.values()),
                "callback_errors": sum(self.callback_errors.values()),
            }


def _check_catalogued(key: str, schema: str) -> None:
    """:class:`RejectedError` unless ``key`` is a catalogued topic's and ``schema`` is the type it names."""
    topic = topic_by_key(key)
    if topic is None:
        raise RejectedError("not catalogued", f"{key} is not a key of the topic catalogue")
    if topic.type.__name__ != schema:
        raise RejectedError("wrong type", f"{key} carries {topic.type.__name__}, the sample says {schema}")


QOS: dict[str, tuple[zenoh.CongestionControl, zenoh.Priority, bool]] = {
    "safety": (zenoh.CongestionControl.BLOCK, zenoh.Priority.REAL_TIME, True),
    "command": (zenoh.CongestionControl.BLOCK, zenoh.Priority.DATA, False),
    "state": (zenoh.CongestionControl.DROP, zenoh.Priority.DATA, False),
}
"""Congestion control, priority and express of each traffic class (:data:`common.topics.Traffic`; why
command and state share a priority is said there)."""


class Publisher(Generic[M]):
    """Publishes one topic's type on one key, numbering headers in sequence, with its class's QoS."""

    def __init__(self, bus: Bus, topic: Topic, robot: str) -> None:
        self.topic = topic
        self.key = topic.key(robot)
        self._robot = robot
        self._seq = 0
        self._lock = threading.Lock()
        congestion, priority, express = QOS[topic.traffic]
        self._pub = bus.session.declare_publisher(
            self.key,
            encoding=encoding_for(topic.type),
            congestion_control=congestion,
            priority=priority,
            express=express,
        )

    def header(self, stamp_ns: int) -> Header:
        """The next header of this publisher's sequence, stamped with sim time."""
        with self._lock:
            seq = self._seq
            self._seq += 1
        return Header(robot=self._robot, seq=seq, stamp_ns=stamp_ns)

    def publish(self, msg: M, *, check: bool = True) -> None:
        """Encode and send; refuses a message of the wrong type or with non-finite numbers."""
        if type(msg) is not self.topic.type:
            raise BusError(f"{self.key} carries {self.topic.type.__name__}, not {type(msg).__name__}")
        self._pub.put(codec.encode(msg, check=check))

    def put_raw(self, payload: bytes) -> None:
        """Send already-encoded bytes (replay, benchmarks); the encoding still names the type."""
        self._pub.put(payload)

    def undeclare(self) -> None:
        self._pub.undeclare()


class Bus:
    """One zenoh session for one process, its typed publishers and subscribers.

    Use as a context manager, or call :meth:`close`: a zenoh callback thread
    keeps the interpreter alive until the session is closed.
    """

    def __init__(self, config: BusConfig, robot: str, service: str) -> None:
        self.config = config
        self.robot = robot
        self.service = service
        self.stats = BusStats()
        self._entities: list[Any] = []
        self._token: zenoh.LivelinessToken | None = None
        try:
            self.session = zenoh.open(config.zenoh_config())
        except zenoh.ZError as err:
            raise BusError(_session_error(config, err)) from err

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def publisher(self, topic: Topic, *, robot: str | None = None) -> Publisher:
        pub = Publisher(self, topic, robot or self.robot)
        self._entities.append(pub)
        return pub

    def subscribe(
        self,
        topic: Topic,
        callback: Callable[[Any], None],
        *,
        robot: str | None = None,
    ) -> zenoh.Subscriber:
        """Receive ``topic``'s messages decoded; a bad payload is counted, logged and skipped."""
        return self.subscribe_key(topic.key(robot or self.robot), topic.type, callback)

    def subscribe_key(self, key_expr: str, type_: type[M], callback: Callable[[M], None]) -> zenoh.Subscriber:
        """Like :meth:`subscribe` for any key expression whose samples are all ``type_``."""
        expected = encoding_for(type_)
        name = type_.__name__

        def decode(sample: zenoh.Sample) -> M:
            if sample.encoding != expected and schema_of(sample) not in (None, name):
                raise DecodeError(f"expected {name}, the sample says it is {schema_of(sample)}")
            return codec.decode(sample.payload.to_bytes(), type_)

        return self._subscribe_decoded(key_expr, decode, lambda _key, msg: callback(msg), ordered=True)

    def subscribe_any(
        self, key_expr: str, callback: Callable[[str, msgspec.Struct], None], *, catalogued: bool = False
    ) -> zenoh.Subscriber:
        """Receive ``(key, message)`` of any registered type, decoded by the type its encoding names.

        For the recorder and introspection, which take every topic; a sample that
        names no type, or does not decode as the one it names, is counted and skipped.
        With ``catalogued`` a sample is taken only on a key of the topic catalogue
        (:mod:`common.topics`) and only as the type the catalogue names for it.
        """

        def decode(sample: zenoh.Sample) -> msgspec.Struct:
            schema = schema_of(sample)
            if schema is None:
                raise DecodeError(f"the encoding {sample.encoding} names no message type")
            if catalogued:
                _check_catalogued(str(sample.key_expr), schema)
            return codec.decode_named(sample.payload.to_bytes(), schema)

        return self._subscribe_decoded(key_expr, decode, callback, ordered=False)

    def _subscribe_decoded(
        self,
        key_expr: str,
        decode: Callable[[zenoh.Sample], Any],
        callback: Callable[[str, Any], None],
        *,
        ordered: bool,
    ) -> zenoh.Subscriber:
        """The one decode-count-deliver path of every typed subscription; ``ordered``: see
        :func:`_in_wire_order`."""
        received = self.stats.receive_counter()

        def on_sample(sample: zenoh.Sample) -> None:
            received[0] += 1
            try:
                msg = decode(sample)
            except RejectedError as err:
                self._report(self.stats.decode_errors, str(sample.key_expr), f"dropped: {err}", err.reason)
                return
            except DecodeError as err:
                key = str(sample.key_expr)
                text = f"dropped a payload that does not decode: {err}"
                self._report(self.stats.decode_errors, key, text, "does not decode")
                return
            try:
                callback(str(sample.key_expr), msg)
            except Exception as err:  # one failing handler must not stop the session's thread
                self._callback_failed(str(sample.key_expr), err)

        handler = _in_wire_order(on_sample) if ordered else on_sample
        return self._declare(self.session.declare_subscriber(key_expr, handler))

    def subscribe_raw(self, key_expr: str, callback: Callable[[zenoh.Sample], None]) -> zenoh.Subscriber:
        """Receive raw samples (recorder, introspection); callback errors are still contained."""

        received = self.stats.receive_counter()

        def on_sample(sample: zenoh.Sample) -> None:
            received[0] += 1
            self._deliver(str(sample.key_expr), callback, sample)

        return self._declare(self.session.declare_subscriber(key_expr, on_sample))

    def serve(self, key_expr: str, answer: Callable[[], msgspec.Struct]) -> zenoh.Queryable:
        """Answer queries on ``key_expr`` with a fresh message (introspection only)."""

        def on_query(query: zenoh.Query) -> None:
            try:
                msg = answer()
                query.reply(key_expr, codec.encode(msg), encoding=encoding_for(type(msg)))
            except Exception as err:  # an introspection failure must not take the service down
                self._report(
                    self.stats.callback_errors, key_expr, f"query handler failed: {err!r}", "handler failed"
                )

        return self._declare(self.session.declare_queryable(key_expr, on_query))

    def query(self, selector: str, *, timeout: float = 1.0) -> list[tuple[str, msgspec.Struct]]:
        """Ask every matching queryable; replies that do not decode are reported and skipped."""
        out: list[tuple[str, msgspec.Struct]] = []
        for reply in self.session.get(selector, timeout=timeout):
            if reply.ok is None:
                continue
            sample, schema = reply.ok, schema_of(reply.ok)
            try:
                if schema is None:
                    raise DecodeError(f"the reply's encoding {sample.encoding} names no message type")
                out.append((str(sample.key_expr), codec.decode_named(sample.payload.to_bytes(), schema)))
            except DecodeError as err:
                self._report(self.stats.decode_errors, str(sample.key_expr), f"bad reply: {err}", "bad reply")
        return out

    def declare_alive(self) -> None:
        """Declare this service's liveliness token; call once the service is ready."""
        if self._token is None:
            self._token = self.session.liveliness().declare_token(alive_key(self.robot, self.service))

    def alive(self, robot: str = "*", *, timeout: float = 1.0) -> set[tuple[str, str]]:
        """``(robot, service)`` of every live token right now."""
        found = set()
        for reply in self.session.liveliness().get(alive_pattern(robot), timeout=timeout):
            if reply.ok is not None:
                parts = str(reply.ok.key_expr).split("/")
                found.add((parts[1], parts[3]))
        return found

    def watch_alive(self, callback: Callable[[str, str, bool], None], robot: str = "*") -> zenoh.Subscriber:
        """Call ``callback(robot, service, alive)`` for present tokens, then on every change."""

        def on_token(sample: zenoh.Sample) -> None:
            key = str(sample.key_expr)
            _, robot_name, _, service = key.split("/")
            self._deliver(key, callback, robot_name, service, sample.kind == zenoh.SampleKind.PUT)

        sub = self.session.liveliness().declare_subscriber(alive_pattern(robot), on_token, history=True)
        return self._declare(sub)

    def close(self) -> None:
        """Undeclare everything and close the session; safe to call twice."""
        if self.session.is_closed():
            return
        if self._token is not None:
            self._token.undeclare()
            self._token = None
        for entity in reversed(self._entities):
            with contextlib.suppress(zenoh.ZError):
                entity.undeclare()
        self._entities.clear()
        self.session.close()

    def undeclare(self, entity: Any) -> None:
        """Undeclare one publisher or subscription before the session closes (a watcher that is done,
        on a session that lives on)."""
        self._entities.remove(entity)
        entity.undeclare()

    def _declare(self, entity: Any) -> Any:
        self._entities.append(entity)
        return entity

    def _deliver(self, key: str, callback: Callable[..., None], *args: Any) -> None:
        try:
            callback(*args)
        except Exception as err:  # one failing handler must not stop the session's thread
            self._callback_failed(key, err)

    def _callback_failed(self, key: str, err: Exception) -> None:
        log.error("callback for %s failed", key, exc_info=err)
        text = f"callback failed: {err!r}"
        self._report(self.stats.callback_errors, key, text, "handler failed", logged=True)

    def _report(
        self, counter: Counter[str], key: str, text: str, reason: str, *, logged: bool = False
    ) -> None:
        n = self.stats.count(counter, key, reason)
        if not logged and (n <= _LOG_FIRST or n % _LOG_EVERY == 0):
            log.warning("%s on %s (%d so far)", text, key, n)
