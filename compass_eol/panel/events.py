"""One state, many viewers: every published event goes to each subscriber's own bounded queue.

A viewer that cannot keep up (a stalled tab, a slow link) never holds the
station back: when its queue is full it is emptied and the viewer gets a
"resync" marker instead, which its stream answers with a fresh snapshot.
"""

from __future__ import annotations

import asyncio
import json
import math

#: Events a viewer may lag behind before it is resynchronised.
QUEUE_EVENTS = 64
RESYNC = "resync"
CLOSED = "closed"


class Subscriber:
    def __init__(self, hub: Hub):
        self.hub = hub
        self.queue: asyncio.Queue = asyncio.Queue(QUEUE_EVENTS)
        self.resyncs = 0

    def put(self, event: str, data: str) -> None:
        try:
            self.queue.put_nowait((event, data))
        except asyncio.QueueFull:
            while not self.queue.empty():
                self.queue.get_nowait()
            self.resyncs += 1
            self.queue.put_nowait((RESYNC, ""))

    async def get(self, timeout_s: float) -> tuple[str, str] | None:
        """The next event, or None after ``timeout_s`` (time for a keep-alive)."""
        try:
            return await asyncio.wait_for(self.queue.get(), timeout_s)
        except TimeoutError:
            return None

    def close(self) -> None:
        self.hub.subscribers.discard(self)


class Hub:
    def __init__(self):
        self.subscribers: set[Subscriber] = set()
        self.closed = False

    def subscribe(self) -> Subscriber:
        s = Subscriber(self)
        if self.closed:
            s.put(CLOSED, "")
        else:
            self.subscribers.add(s)
        return s

    def publish(self, event: str, data: dict) -> None:
        """To every viewer (called on the event loop; never blocks)."""
        text = dumps(data)
        for s in list(self.subscribers):
            s.put(event, text)

    def close(self) -> None:
        """End every stream (the server is shutting down)."""
        self.closed = True
        for s in list(self.subscribers):
            s.put(CLOSED, "")
        self.subscribers.clear()


def dumps(data) -> str:
    """Compact JSON the browser can parse: NaN and infinities (not JSON) become null."""
    try:
        return json.dumps(data, separators=(",", ":"), allow_nan=False, default=str)
    except ValueError:
        return json.dumps(_finite(data), separators=(",", ":"), allow_nan=False, default=str)


def _finite(x):
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    return x


async def stream(hub: Hub, event: str, snapshot, keepalive_s: float):
    """One viewer's server-sent events: ``event`` with ``snapshot()`` on connect (and after a resync), then
    what the hub publishes, a keep-alive comment when idle, and "closed" when the server stops."""
    sub = hub.subscribe()
    try:
        yield b"retry: 1000\n\n"              # a lost viewer reconnects within a second
        if hub.closed:                      # the panel is stopping: no state that looks like it is back
            yield sse("closed", "{}")
            return
        yield sse(event, dumps(snapshot()))
        while True:
            item = await sub.get(keepalive_s)
            if item is None:
                yield b": keep-alive\n\n"
                continue
            name, data = item
            if name == CLOSED:
                yield sse("closed", "{}")
                return
            yield sse(event, dumps(snapshot())) if name == RESYNC else sse(name, data)
    finally:
        sub.close()


def sse(event: str, data: str) -> bytes:
    """One server-sent event; ``data`` is one line of JSON (json.dumps never emits a newline)."""
    return f"event: {event}\ndata: {data}\n\n".encode()
