"""``live``: the recorder serves what it records on a Foxglove WebSocket, as a real client sees it.

The client here speaks just enough of RFC 6455 by hand (no WebSocket package
is a dependency): the upgrade, unmasked server frames, one masked text frame.
"""

from __future__ import annotations

import base64
import json
import os
import socket
import struct
import time
from pathlib import Path

import msgspec

from common.messages import ObservedState
from common.procs import free_port
from common.topics import OBSERVED
from tests.services.recorder.test_service import observed, running_recorder, start_recorder

SUBPROTOCOL = "foxglove.sdk.v1"
TEXT, BINARY = 0x1, 0x2
MESSAGE_DATA = 0x01
"""First byte of a binary server frame that carries a message: then subscription id, log time, payload."""


class WsClient:
    """A WebSocket connection to ``port`` on localhost, after a successful upgrade."""

    def __init__(self, port: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=5)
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
