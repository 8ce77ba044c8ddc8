"""The VR page and its WebSocket, served on one origin from a thread of its own.

``GET /`` is the page (resources/vr/index.html), ``/ws`` takes the page's hand messages. Every
message is stamped with its arrival time and checked; a refused one is counted with its
reason and the connection stays up. Only the newest message is kept (like the camera's newest
frame): a reader that was busy gets the latest hands, and the older ones count as dropped.
When the last page disconnects, the reader is told at once, so the arm holds.

Two ways to reach it: plain ``http://localhost:PORT`` (a browser on this machine, or a headset
tethered with ``adb reverse tcp:PORT tcp:PORT``), or HTTPS on every interface with a self-signed
certificate (``lan=True``: a headset on the network; WebXR needs a secure context). On the
network anyone could reach the socket, so there the URL carries a key made at start, and a
WebSocket without it is turned away (and counted).
"""

from __future__ import annotations

import asyncio
import secrets
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from handteach.paths import resources_dir, user_config_path
from handteach.tracking.vr_protocol import MAX_MESSAGE_BYTES, HandsMessage, RefusedMessageError, parse_message

DEFAULT_PORT = 8765
# aiohttp closes a connection that sends more than this in one message; up to it, an oversized
# message is refused and counted while the connection goes on
HARD_MESSAGE_LIMIT_BYTES = 16 * MAX_MESSAGE_BYTES


class VrServerError(RuntimeError):
    """The server cannot start (port in use, certificate unwritable)."""


@dataclass(frozen=True)
class Delivery:
    """What the reader takes: the newest message, or the news that the headset is gone."""

    message: HandsMessage | None      # None: the last page disconnected (the hands are lost)
    arrival_s: float                  # time.monotonic() when it arrived


@dataclass
class VrServerStats:
    messages: int = 0                 # text messages received
    accepted: int = 0
    invalid: int = 0                  # refused: bad JSON, wrong counts, non-finite, oversized
    detected: int = 0                 # accepted with a right or left hand
    dropped: int = 0                  # replaced by a newer one before the reader took it
    connections: int = 0              # pages connected so far
    connected: int = 0                # pages connected now
    last_refusal: str = ""
    first_arrival_s: float | None = None   # of the first accepted message (time.monotonic())
    last_arrival_s: float | None = None
    arrivals_s: deque[float] = field(default_factory=lambda: deque(maxlen=512))


class VrServer:
    def __init__(self, port: int = DEFAULT_PORT, lan: bool = False, host: str | None = None,
                 cert_folder: Path | None = None, page_folder: Path | None = None) -> None:
        if not 0 <= port <= 65535:
            raise VrServerError(f"port {port} is not a TCP port (0–65535)")
        self.requested_port = port
        self.lan = lan
        # HTTPS for the network listens everywhere; plain HTTP only on loopback (a LAN address
        # over plain HTTP is not a secure context, so serving it there would only mislead)
        self.host = host or ("0.0.0.0" if lan else "127.0.0.1")
        self.cert_folder = cert_folder or user_config_path()
        self.page_folder = page_folder or resources_dir() / "vr"
        self.stats = VrServerStats()
        self.port: int | None = None
        # the network's page must show it knows the URL (the QR code carries it)
        self.key: str | None = secrets.token_urlsafe(12) if lan else None
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._slot: Delivery | None = None
        self._interrupted = False
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._runner: Any = None
        self._sockets: set[Any] = set()

    # -- life ---------------------------------------------------------------------------
    def start(self, timeout_s: float = 10.0) -> None:
        if self._thread is not None:
            return
        if not (self.page_folder / "index.html").is_file():
            raise VrServerError(f"the VR page is missing from {self.page_folder}")
        ssl_context = self._ssl_context() if self.lan else None
        started = threading.Event()
        failure: list[BaseException] = []
        self._loop = asyncio.new_event_loop()

        def run() -> None:
            assert self._loop is not None
            asyncio.set_event_loop(self._loop)
            try:
                self._loop.run_until_complete(self._start_site(ssl_context))
            except BaseException as exc:  # the port is taken, or the address cannot be bound
                failure.append(exc)
                started.set()
                self._loop.close()
                return
            started.set()
            self._loop.run_forever()
            self._loop.run_until_complete(self._shutdown())
            self._loop.close()

        self._thread = threading.Thread(target=run, name="handteach-vr-server", daemon=True)
        self._thread.start()
        if not started.wait(timeout_s):
            raise VrServerError("the VR server did not start in time")
        if failure:
            self._thread.join(1.0)
            self._thread = None
            exc = failure[0]
            raise VrServerError(f"cannot serve the VR page on {self.host}:{self.requested_port}: {exc}") from exc

    def stop(self) -> None:
        loop, thread = self._loop, self._thread
        if loop is not None and thread is not None and thread.is_alive():
            loop.call_soon_threadsafe(loop.stop)
            thread.join(5.0)
        self._thread = None
        self.interrupt()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def url(self) -> str:
        """The address to open on the headset."""
        port = self.port or self.requested_port
        if not self.lan:
            return f"http://localhost:{port}/"
        from handteach.tracking.vr_certificate import lan_addresses

        addresses = lan_addresses()
        return f"https://{addresses[0] if addresses else 'localhost'}:{port}/?key={self.key}"

    # -- the reader's side ----------------------------------------------------------------
    def take(self, timeout_s: float | None = None) -> Delivery | None:
        """The newest delivery since the last take; None on timeout or after interrupt()."""
        with self._cond:
            if not self._cond.wait_for(lambda: self._slot is not None or self._interrupted, timeout_s):
                return None
            if self._interrupted:
                self._interrupted = False
                return None
            delivery, self._slot = self._slot, None
            return delivery

    def interrupt(self) -> None:
        """Wake a waiting take() (it returns None)."""
        with self._cond:
            self._interrupted = True
            self._cond.notify_all()

    def streamed_rate_hz(self) -> float:
        """Accepted messages per second between the first and the last (0 with fewer than two)."""
        s = self.stats
        if s.first_arrival_s is None or s.last_arrival_s is None or s.last_arrival_s <= s.first_arrival_s:
            return 0.0
        return (s.accepted - 1) / (s.last_arrival_s - s.first_arrival_s)

    def rate_hz(self, window_s: float = 1.0) -> float:
        """Accepted messages per second over the last window."""
        now = time.monotonic()
        with self._lock:
            recent = [t for t in self.stats.arrivals_s if now - t <= window_s]
        return len(recent) / window_s

    # -- internals ----------------------------------------------------------------------
    def _ssl_context(self) -> Any:
        import ssl

        from handteach.tracking.vr_certificate import ensure_certificate

        try:
            cert, key = ensure_certificate(self.cert_folder)
        except OSError as exc:
            raise VrServerError(f"cannot write the VR certificate in {self.cert_folder}: {exc}") from exc
        context = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
        context.load_cert_chain(str(cert), str(key))
        return context

    async def _start_site(self, ssl_context: Any) -> None:
        from aiohttp import web

        app = web.Application()
        app.router.add_get("/", self._page)
        app.router.add_get("/index.html", self._page)
        app.router.add_get("/ws", self._websocket)
        app.router.add_get("/favicon.ico", self._no_icon)
        app.router.add_static("/", self.page_folder, show_index=False, follow_symlinks=False)
        self._runner = web.AppRunner(app, access_log=None, handle_signals=False)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.requested_port, ssl_context=ssl_context)
        await site.start()
        addresses = self._runner.addresses      # the bound (host, port): port 0 picks a free one
        self.port = int(addresses[0][1]) if addresses else self.requested_port

    async def _shutdown(self) -> None:
        for ws in list(self._sockets):
            await ws.close()
        if self._runner is not None:
            await self._runner.cleanup()

    async def _page(self, request: Any) -> Any:
        from aiohttp import web

        return web.FileResponse(self.page_folder / "index.html", headers={"Cache-Control": "no-store"})

    async def _no_icon(self, request: Any) -> Any:
        from aiohttp import web

        return web.Response(status=204)

    async def _websocket(self, request: Any) -> Any:
        from aiohttp import WSMsgType, web

        if self.key is not None and not secrets.compare_digest(request.query.get("key", ""), self.key):
            self._refuse("a connection without the page's key")
            return web.Response(status=403, text="open the address the application shows (it carries a key)")
        ws = web.WebSocketResponse(max_msg_size=HARD_MESSAGE_LIMIT_BYTES, heartbeat=5.0)
        await ws.prepare(request)
        self._sockets.add(ws)
        with self._lock:
            self.stats.connections += 1
            self.stats.connected += 1
        try:
            async for msg in ws:
                if msg.type in (WSMsgType.TEXT, WSMsgType.BINARY):
                    self._receive(msg.data)
                elif msg.type == WSMsgType.ERROR:
                    self._refuse(f"connection error: {ws.exception()}")
        finally:
            self._sockets.discard(ws)
            with self._cond:
                self.stats.connected -= 1
                if self.stats.connected == 0:
                    # the headset is gone: the reader must hold the arm now, not at a timeout
                    self._put(Delivery(None, time.monotonic()))
        return ws

    def _receive(self, data: str | bytes) -> None:
        arrival = time.monotonic()
        try:
            message = parse_message(data)
        except RefusedMessageError as exc:
            self._refuse(str(exc))
            return
        with self._cond:
            self.stats.messages += 1
            self.stats.accepted += 1
            if message.hands:
                self.stats.detected += 1
            self.stats.arrivals_s.append(arrival)
            if self.stats.first_arrival_s is None:
                self.stats.first_arrival_s = arrival
            self.stats.last_arrival_s = arrival
            self._put(Delivery(message, arrival))

    def _refuse(self, reason: str) -> None:
        with self._lock:
            self.stats.messages += 1
            self.stats.invalid += 1
            self.stats.last_refusal = reason

    def _put(self, delivery: Delivery) -> None:
        """With the lock held: replace what is in the slot."""
        if self._slot is not None and self._slot.message is not None:
            self.stats.dropped += 1
        self._slot = delivery
        self._cond.notify_all()
