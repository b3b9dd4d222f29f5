"""A minimal client of the Foxglove WebSocket protocol: what the tests and bench/live_cost.py use
to watch `pam-live` as the Foxglove app would (needs `websockets`, a dev dependency).

    FoxgloveClient(8765).subscribe(["/pam/state"])

Subprotocol `foxglove.sdk.v1` (the one foxglove-sdk 0.30 accepts; the framing is the ws-protocol
v1's): JSON control messages, binary message data (op 1: subscription id u32, log time u64,
payload), service calls (op 2 / response op 3: service id, call id, encoding, payload).
"""

from __future__ import annotations

import json
import struct
import threading
import time

from websockets.sync.client import ClientConnection, connect
from websockets.typing import Subprotocol

SUBPROTOCOL = Subprotocol("foxglove.sdk.v1")


class FoxgloveClient:
    """The client side of the Foxglove WebSocket protocol v1, enough for these tests."""

    def __init__(self, port: int, timeout_s: float = 30.0, read: bool = True) -> None:
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                self.ws: ClientConnection = connect(
                    f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], max_size=None, open_timeout=2
                )
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
        self.channels: dict[int, dict] = {}
        self.services: dict[str, dict] = {}
        self.messages: dict[int, list[tuple[int, bytes]]] = {}  # subscription id -> (log time, payload)
        self.statuses: list[dict] = []
        self.responses: dict[int, bytes] = {}
        self.advertised = threading.Event()
        self._subscriptions: dict[int, int] = {}  # channel id -> subscription id
        self._thread = threading.Thread(target=self._read, daemon=True)
        if read:
            self._thread.start()

    def _read(self) -> None:
        try:
            for frame in self.ws:
                if isinstance(frame, str):
                    self._on_text(json.loads(frame))
                elif frame[0] == 1:  # message data: sub id u32, log time u64, payload
                    sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
                    self.messages.setdefault(sub_id, []).append((log_time, bytes(frame[13:])))
                elif frame[0] == 3:  # service call response: service id, call id, encoding, payload
                    _, call_id, length = struct.unpack_from("<III", frame, 1)
                    self.responses[call_id] = bytes(frame[13 + length :])
        except Exception:  # closed
            return

    def _on_text(self, message: dict) -> None:
        if message["op"] == "advertise":
            self.channels.update({c["id"]: c for c in message["channels"]})
            self.advertised.set()
        elif message["op"] == "advertiseServices":
            self.services.update({s["name"]: s for s in message["services"]})
        elif message["op"] == "status":
            self.statuses.append(message)

    def channel(self, topic: str) -> dict:
        return next(c for c in self.channels.values() if c["topic"] == topic)

    def subscribe(self, topics: list[str]) -> None:
        subs = []
        for topic in topics:
            channel_id = self.channel(topic)["id"]
            self._subscriptions[channel_id] = len(self._subscriptions) + 1
            subs.append({"id": self._subscriptions[channel_id], "channelId": channel_id})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def received(self, topic: str) -> list[tuple[int, bytes]]:
        return self.messages.get(self._subscriptions[self.channel(topic)["id"]], [])

    def advertise(self, channel_id: int, topic: str, encoding: str, schema_name: str) -> None:
        self.ws.send(
            json.dumps(
                {
                    "op": "advertise",
                    "channels": [{"id": channel_id, "topic": topic, "encoding": encoding, "schemaName": schema_name}],
                }
            )
        )

    def publish(self, channel_id: int, payload: bytes) -> None:
        self.ws.send(struct.pack("<BI", 1, channel_id) + payload)

    def call(self, service: str, call_id: int, timeout_s: float = 10.0) -> dict:
        service_id = self.services[service]["id"]
        self.ws.send(struct.pack("<BIII", 2, service_id, call_id, 4) + b"json" + b"{}")
        deadline = time.monotonic() + timeout_s
        while call_id not in self.responses:
            assert time.monotonic() < deadline, f"no answer from {service}"
            time.sleep(0.02)
        return json.loads(self.responses[call_id])

    def close(self) -> None:
        self.ws.close()
