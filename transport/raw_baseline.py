"""The raw-zenoh baseline of `bench transport`: a bare session, a minimal asyncio bridge, raw bytes."""

from __future__ import annotations

import asyncio
import time

from transport.session import SessionConfig, open_raw_session


class RawPath:
    """The baseline: a bare zenoh session, callback -> loop.call_soon_threadsafe -> bounded asyncio.Queue, raw bytes.

    Publishers use zenoh's default congestion control, which is DROP (as Transport's publishers). `keys` names
    the ping, pong and stream key expressions; the measurer publishes ping and stream and hears pong, the echo
    the other way round. The path opens its own session and close() closes it.
    """

    def __init__(self, config: SessionConfig, keys, *, measurer: bool, loop: asyncio.AbstractEventLoop,
                 maxlen: int = 256) -> None:
        session = self._session = open_raw_session(config)
        self._handles = []
        self.dropped = 0
        self.queue: asyncio.Queue[bytes] = asyncio.Queue(maxlen)
        self.stream_queue: asyncio.Queue[bytes] = asyncio.Queue(maxlen)

        def bridge(queue: asyncio.Queue):
            def put(payload: bytes) -> None:
                try:
                    queue.put_nowait(payload)
                except asyncio.QueueFull:
                    self.dropped += 1

            def on_sample(sample) -> None:  # a zenoh thread
                loop.call_soon_threadsafe(put, sample.payload.to_bytes())
            return on_sample

        def publisher(key: str):
            handle = session.declare_publisher(key)
            self._handles.append(handle)
            return handle

        self.pub_ping = publisher(keys.ping) if measurer else None
        self.pub_pong = publisher(keys.pong) if not measurer else None
        self.pub_stream = publisher(keys.stream) if measurer else None
        self._handles.append(session.declare_subscriber(keys.pong if measurer else keys.ping,
                                                        bridge(self.queue)))
        if not measurer:
            self._handles.append(session.declare_subscriber(keys.stream, bridge(self.stream_queue)))

    @staticmethod
    async def _get(queue: asyncio.Queue, timeout_s: float) -> bytes | None:
        try:
            return queue.get_nowait()
        except asyncio.QueueEmpty:
            pass
        try:
            return await asyncio.wait_for(queue.get(), timeout_s)
        except TimeoutError:
            return None

    async def ping(self, seq: int, payload: bytes, timeout_s: float) -> bool:
        self.pub_ping.put(payload)
        deadline = time.monotonic() + timeout_s
        while True:
            reply = await self._get(self.queue, max(0.0, deadline - time.monotonic()))
            if reply is not None and reply[:8] == payload[:8]:
                return True
            if time.monotonic() >= deadline:
                return False

    async def echo_forever(self) -> None:
        while True:
            payload = await self._get(self.queue, 1.0)
            if payload is not None:
                self.pub_pong.put(payload)

    async def receive_stream(self, timeout_s: float) -> int:
        return 0 if await self._get(self.stream_queue, timeout_s) is None else 1

    def send_stream(self, seq: int, payload: bytes) -> None:
        self.pub_stream.put(payload)

    def close(self) -> None:
        """Undeclare every publisher and subscriber, then close the session."""
        for handle in reversed(self._handles):
            try:
                handle.undeclare()
            except Exception:  # noqa: BLE001 - shutdown goes on
                pass
        try:
            self._session.close()
        except Exception:  # noqa: BLE001
            pass
