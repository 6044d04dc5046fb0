"""``live``: the recorder serves what it records on a Foxglove WebSocket, as a real client sees it.

The client here speaks just enough of RFC 6455 by hand (no WebSocket package
is a dependency): the upgrade, unmasked server frames, one masked text frame.
"""

from __future__ import annotations

import base64
import json
import os
import re
import socket
import struct
import time
from pathlib import Path

import msgspec
from mcap.reader import make_reader

from common.messages import ObservedState
from common.procs import Proc, free_port, wait_for
from common.recording import Recording
from common.topics import GEOMETRY, OBSERVED, WORLD
from tests.common.recording import test_views
from tests.common.recording.protobuf import Descriptors
from tests.services.recorder.test_service import observed, running_recorder, start_recorder

SUBPROTOCOL = "foxglove.sdk.v1"
TEXT, BINARY = 0x1, 0x2
MESSAGE_DATA = 0x01
"""First byte of a binary server frame that carries a message: then subscription id, log time, payload."""


class WsClient:
    """A WebSocket connection to ``port`` on localhost, after a successful upgrade."""

    def __init__(self, port: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=10)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall(
            f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
            f"Sec-WebSocket-Protocol: {SUBPROTOCOL}\r\n\r\n".encode()
        )
        self.response = b""
        while b"\r\n\r\n" not in self.response:
            self.response += self.sock.recv(1)

    def _exact(self, n: int) -> bytes:
        data = b""
        while len(data) < n:
            chunk = self.sock.recv(n - len(data))
            assert chunk, "the server closed the connection"
            data += chunk
        return data

    def frame(self) -> tuple[int, bytes]:
        """The next (opcode, payload) from the server, whose frames are never masked."""
        b0, b1 = self._exact(2)
        size = b1 & 0x7F
        if size == 126:
            (size,) = struct.unpack(">H", self._exact(2))
        elif size == 127:
            (size,) = struct.unpack(">Q", self._exact(8))
        return b0 & 0x0F, self._exact(size)

    def json_op(self, op: str) -> dict:
        """Skip frames until a JSON message with ``op``."""
        while True:
            opcode, data = self.frame()
            if opcode == TEXT and (msg := json.loads(data))["op"] == op:
                return msg

    def send_json(self, msg: dict) -> None:
        data = json.dumps(msg).encode()
        mask = os.urandom(4)
        header = bytes([0x80 | TEXT, 0x80 | 126]) + struct.pack(">H", len(data)) + mask
        self.sock.sendall(header + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))

    def close(self) -> None:
        self.sock.close()


def advertised(client: WsClient, topic: str) -> dict:
    while True:
        for channel in client.json_op("advertise")["channels"]:
            if channel["topic"] == topic:
                return channel


def advertised_all(client: WsClient, topics: set[str]) -> dict[str, dict]:
    """The channels of ``topics`` by topic, from as many advertisements as it takes."""
    found: dict[str, dict] = {}
    while set(found) < topics:
        found |= {c["topic"]: c for c in client.json_op("advertise")["channels"] if c["topic"] in topics}
    return found


def messages_for(client: WsClient, subscriptions: set[int]) -> dict[int, bytes]:
    """The first message each of ``subscriptions`` gets: its payload by subscription id."""
    got: dict[int, bytes] = {}
    while set(got) < subscriptions:
        try:
            opcode, data = client.frame()
        except TimeoutError:
            raise AssertionError(f"no message for subscriptions {sorted(subscriptions - set(got))}") from None
        if opcode == BINARY and data[0] == MESSAGE_DATA:
            (sub_id,) = struct.unpack("<I", data[1:5])
            got.setdefault(sub_id, data[13:])
    return got


def live_port(proc: Proc) -> int:
    """The port a recorder started with ``live_port=0`` said it serves on."""
    found = re.search(r"serving live on ws://127\.0\.0\.1:(\d+)", proc.output())
    assert found, proc.output()
    return int(found[1])


def last_messages(path: Path, topics: set[str]) -> tuple[dict[str, int], dict[str, bytes]]:
    """How many messages each of ``topics`` has in the file, and the data of its last one."""
    counts: dict[str, int] = dict.fromkeys(topics, 0)
    last: dict[str, bytes] = {}
    with path.open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=list(topics)):
            counts[channel.topic] += 1
            last[channel.topic] = message.data
    return counts, last


def test_live_server_advertises_and_streams_what_is_recorded(router, bus, tmp_path):
    port = free_port()
    with running_recorder(router, bus, tmp_path, "--set", "live=true", "--set", f"live_port={port}"):
        client = WsClient(port)
        try:
            assert client.response.startswith(b"HTTP/1.1 101")
            assert SUBPROTOCOL.encode() in client.response.lower()
            assert client.json_op("serverInfo")["name"].startswith("rtamp recorder")
            pub = bus.publisher(OBSERVED)
            pub.publish(observed(0))
            channel = advertised(client, OBSERVED.key("sim"))
            assert (channel["encoding"], channel["schemaName"]) == ("json", "ObservedState")
            client.send_json({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": channel["id"]}]})
            time.sleep(0.3)  # let the subscription land before the message it should see
            pub.publish(observed(1))
            opcode, data = client.frame()
            while not (opcode == BINARY and data[0] == MESSAGE_DATA):
                opcode, data = client.frame()
        finally:
            client.close()
    (sub_id,) = struct.unpack("<I", data[1:5])
    state = msgspec.json.decode(data[13:], type=ObservedState)
    assert (sub_id, state.header.seq) == (7, 1)


def test_refuses_to_start_when_the_live_port_is_taken(router, tmp_path: Path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        proc = start_recorder(router, tmp_path, "--set", "live=true", "--set", f"live_port={port}")
        code = proc.exit_code(15)
    assert code == 1
    assert f"cannot serve live on 127.0.0.1:{port}" in proc.log.read_text()
    assert not (tmp_path / "rec.mcap").exists()


def test_a_viewer_that_joins_late_is_sent_the_scene_and_the_robot_and_the_file_gains_nothing(
    router, bus, tmp_path
):
    views = {"/sim/scene", "/sim/robot"}
    with running_recorder(router, bus, tmp_path, "--set", "live=true", "--set", "live_port=0") as proc:
        port = live_port(proc)
        bus.publisher(WORLD).publish(test_views.WORLD)
        bus.publisher(GEOMETRY).publish(test_views.geometry(0.0))
        bus.publisher(OBSERVED).publish(test_views.observed())
        keys = {WORLD.key("sim"), GEOMETRY.key("sim"), OBSERVED.key("sim")}
        wait_for(lambda: keys <= {r.key for r in Recording(tmp_path / "rec.mcap").messages()}, timeout=30)
        client = WsClient(port)  # joins after the scenes were sent: no scene changes from here on
        try:
            channels = advertised_all(client, views)
            subscriptions = {1: channels["/sim/scene"], 2: channels["/sim/robot"]}
            client.send_json({
                "op": "subscribe",
                "subscriptions": [{"id": i, "channelId": c["id"]} for i, c in subscriptions.items()],
            })  # fmt: skip
            got = messages_for(client, set(subscriptions))
        finally:
            client.close()
        assert proc.stop() == 0
    counts, last = last_messages(tmp_path / "rec.mcap", views)
    assert counts == {"/sim/scene": 2, "/sim/robot": 1}, "the world and the state each changed the scene"
    assert (got[1], got[2]) == (last["/sim/scene"], last["/sim/robot"]), "the latest views, unchanged"
    scene, robot = (
        Descriptors(base64.b64decode(c["schema"])).decode(c["schemaName"], got[i])
        for i, c in subscriptions.items()
    )
    assert set(test_views.entities(scene)) == {"table", "bottle", "cup", "ee/left"}
    assert set(test_views.entities(robot)) == {"body/upper_arm", "body/wrist"}
