"""A Foxglove WebSocket protocol client for the tests (websockets' sync client, a reader thread).

Speaks the protocol as the Foxglove app does: subprotocol negotiation, `serverInfo`,
`advertise` / `unadvertise`, `subscribe` / `unsubscribe`, binary `Message Data` (opcode 1:
subscription id u32, log time u64, payload) and `Time` (opcode 2: u64) frames, all
little-endian. It knows nothing of comm_planner: what it checks comes from the wire.
"""
from __future__ import annotations

import json
import socket
import struct
import threading
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

SUBPROTOCOL = 'foxglove.sdk.v1'            # the SDK's name; the same protocol as the spec's
LEGACY_SUBPROTOCOL = 'foxglove.websocket.v1'  # foxglove.websocket.v1 (which the SDK refuses)
OP_MESSAGE_DATA = 0x01
OP_TIME = 0x02


class FoxgloveClient:
    """One connection; everything received is kept (per topic: (log time ns, payload))."""

    def __init__(self, url: str, subprotocols: tuple[str, ...] = (SUBPROTOCOL,
                                                                  LEGACY_SUBPROTOCOL),
                 timeout_s: float = 30.0) -> None:
        from websockets.sync.client import connect
        self.ws = connect(url, subprotocols=list(subprotocols), open_timeout=timeout_s,
                          max_size=None, close_timeout=2.0, legacy=True)
        self.subprotocol = self.ws.subprotocol
        self.server_info: dict[str, Any] | None = None
        self.channels: dict[int, dict[str, Any]] = {}     # channel id -> advertised channel
        self.messages: dict[str, list[tuple[int, bytes]]] = defaultdict(list)
        self.times: list[int] = []
        self.other_ops: list[dict[str, Any]] = []
        self.closed: BaseException | None = None
        self._subs: dict[int, str] = {}                     # subscription id -> topic
        self._next_sub = 1
        self._lock = threading.Lock()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        try:
            for frame in self.ws:
                if isinstance(frame, str):
                    self._on_text(json.loads(frame))
                elif frame[0] == OP_MESSAGE_DATA:
                    sub_id, log_time = struct.unpack_from('<IQ', frame, 1)
                    with self._lock:
                        topic = self._subs.get(sub_id)
                        if topic is not None:
                            self.messages[topic].append((log_time, bytes(frame[13:])))
                elif frame[0] == OP_TIME:
                    self.times.append(struct.unpack_from('<Q', frame, 1)[0])
        except Exception as exc:  # noqa: BLE001 - connection closed (cleanly or not)
            self.closed = exc
        else:
            self.closed = ConnectionError('closed by the server')

    def _on_text(self, msg: dict[str, Any]) -> None:
        op = msg.get('op')
        if op == 'serverInfo':
            self.server_info = msg
        elif op == 'advertise':
            with self._lock:
                for ch in msg['channels']:
                    self.channels[ch['id']] = ch
        elif op == 'unadvertise':
            with self._lock:
                for cid in msg['channelIds']:
                    self.channels.pop(cid, None)
        else:
            self.other_ops.append(msg)

    def topics(self) -> dict[str, dict[str, Any]]:
        with self._lock:
            return {ch['topic']: ch for ch in self.channels.values()}

    def wait(self, cond: Callable[[], bool], timeout_s: float, what: str) -> None:
        t_end = time.monotonic() + timeout_s
        while not cond():
            if time.monotonic() > t_end:
                raise AssertionError(f'timed out after {timeout_s} s waiting for {what}; '
                                     f'received {self.counts()}')
            time.sleep(0.02)

    def subscribe(self, topics: list[str]) -> None:
        chans = self.topics()
        subs = []
        with self._lock:
            for topic in topics:
                sub_id = self._next_sub
                self._next_sub += 1
                self._subs[sub_id] = topic
                subs.append({'id': sub_id, 'channelId': chans[topic]['id']})
        self.ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))

    def counts(self) -> dict[str, int]:
        with self._lock:
            return {t: len(m) for t, m in self.messages.items()}

    def payloads(self, topic: str) -> list[bytes]:
        with self._lock:
            return [p for _, p in self.messages[topic]]

    def close(self) -> None:
        self.ws.close()
        self._reader.join(timeout=5.0)

    def abort(self) -> None:
        """Drop the TCP connection without a WebSocket close handshake (a killed viewer)."""
        sock = self.ws.socket
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack('ii', 1, 0))  # RST
        sock.shutdown(socket.SHUT_RD)   # wakes our reader; sends nothing
        sock.close()                    # linger 0: a TCP reset, no close frame
        self._reader.join(timeout=5.0)
