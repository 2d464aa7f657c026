"""The headset page's server: the page, the hologram and one WebSocket, on aiohttp.

:class:`PageServer` runs its own asyncio loop in a thread and is the real-time loop's
frame feed (:class:`hgcli.guidance.realtime_sources.FrameFeed`): binary frames from the page are
decoded (:mod:`hgcli.live.web.protocol`) on the loop's thread and queued, already mapped to
the OpenXR 26 in world. It records every decoded frame, mesh and seed for the session
(:class:`LiveRecording`), and sends each command back (``on_command``, called by the
command loop, only hands over to the event loop).

One page drives: the first to connect. A page that connects while another drives is
told it is a ``viewer``: it gets the commands, and what it sends is counted and ignored,
so there is never a second source of commands. A page may take its commands on a second
socket: its frame socket's hello asks for none, and the second one connects as a viewer
(``/ws?role=viewer``, which never drives).
When the driver's socket closes the
frames stop, the real-time watchdog stops the robot, and the next page to connect (the
same page reconnecting) drives again, from its next tracked frame.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import queue
import ssl
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hgcli.errors import GuidanceError
from hgcli.live.web.protocol import MAX_FRAME_BYTES, MAX_TEXT_BYTES, FrameDecoder, LiveFrame

STATIC = Path(__file__).parent / "static"
COMMAND_EVERY_S = 0.05        # without new frames (braking, idle) the page still sees motion
PAGE_FILES = {"/": "index.html", "/app.js": "app.js", "/emulate.js": "emulate.js",
              "/link.js": "link.js"}
# Cross-origin isolation: the page's link worker shares the newest command with the XR
# frame loop through a SharedArrayBuffer, which browsers give only to isolated pages.
ISOLATED = {"Cross-Origin-Opener-Policy": "same-origin",
            "Cross-Origin-Embedder-Policy": "require-corp"}
TYPES = {".html": "text/html", ".js": "text/javascript"}


@dataclass
class LiveRecording:
    """What came from the page, in arrival order: decoded frames, meshes (vertices (V, 3)
    and faces (F, 3) in world), seeds (base2world 4×4) and registration requests."""

    frames: list[LiveFrame] = field(default_factory=list)
    meshes: list[tuple[NDArray[np.float64], NDArray[np.int64]]] = field(default_factory=list)
    seeds: list[NDArray[np.float64]] = field(default_factory=list)


@dataclass
class StageTrace:
    """Where a frame's time goes in the server (the benchmark sets ``PageServer.trace``),
    ``perf_counter_ns`` stamps: per decoded frame (seq, received, queued for the frame
    worker), per command handed to the page (frame line, when the command loop handed it
    over), (frame line, when the event loop sends it) and (frame line, when a socket
    took it: each socket that gets commands)."""

    received: list[tuple[int, int, int]] = field(default_factory=list)
    told: list[tuple[int, int]] = field(default_factory=list)
    sent: list[tuple[int, int]] = field(default_factory=list)
    written: list[tuple[int, int]] = field(default_factory=list)


@dataclass(frozen=True)
class PageAssets:
    """What the page loads besides its scripts: the hologram (glTF binary) and
    ``robot.json`` (:func:`hgcli.live.web.hologram.robot_info`)."""

    glb: bytes
    info: dict[str, Any]


def check_static() -> None:
    """Raise unless the page's bundle was built (``sh dev.sh setup`` builds it)."""
    missing = [n for n in PAGE_FILES.values() if not (STATIC / n).is_file()]
    if missing:
        raise GuidanceError(f"the headset page is not built ({', '.join(missing)} missing "
                            f"in {STATIC})", hint="run 'sh dev.sh setup' (it runs npm ci "
                                                  "and the page's build)")


class PageServer:
    """Serve the page on ``host:port`` (port 0: any free one) until :meth:`close`.

    ``ssl_context``: HTTPS / WSS (a headset needs a secure context), None for plain HTTP
    (localhost and tests). ``on_register(seed_base2world)`` runs off the event loop (a
    worker thread) and returns the reply for the page (``registration`` message fields).
    """

    def __init__(self, assets: PageAssets, *, host: str = "127.0.0.1", port: int = 0,
                 ssl_context: ssl.SSLContext | None = None, max_rate_hz: float = 240.0,
                 mesh_to_world: Callable[[list[Any]], tuple[NDArray[np.float64],
                                                             NDArray[np.int64]]] | None = None,
                 seed_to_world: Callable[[Any], NDArray[np.float64]] | None = None,
                 on_register: Callable[[NDArray[np.float64]], dict[str, Any]] | None = None
                 ) -> None:
        check_static()
        from hgcli.live.web.protocol import warm

        warm()      # the frame kernel compiled (or loaded) before a frame can arrive
        self.assets = assets
        self.frames: queue.Queue[LiveFrame | None] = queue.Queue()
        self.decoder = FrameDecoder(max_rate_hz=max_rate_hz)
        self.recording = LiveRecording()
        self.connections = 0
        self.refused_messages = 0
        self.text_errors = 0
        self._mesh_to_world = mesh_to_world
        self._seed_to_world = seed_to_world
        self._on_register = on_register
        self._driver: Any = None
        self._sockets: set[Any] = set()
        self._no_commands: set[Any] = set()   # sockets whose hello asked for none
        self._last_sent = (-2, 0)          # frame line, perf ns
        self.trace: StageTrace | None = None
        # permessage-deflate (which browsers offer) off: a frame is 1.6 kB at 90 Hz, a
        # command 200 bytes, nothing a LAN notices, and deflating and inflating every
        # message on both ends costs each of them time on its way (True: the benchmark's
        # before)
        self.deflate = False
        self._ssl = ssl_context
        self._loop = asyncio.new_event_loop()
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._runner: Any = None
        self.port = 0
        self.host = host
        self._thread = threading.Thread(target=self._serve, args=(host, port),
                                        name="page-server", daemon=True)
        self._thread.start()
        self._ready.wait(30.0)
        if self._error is not None:
            raise GuidanceError(f"cannot serve the page on {host}:{port}: {self._error}",
                                hint="pick a free port, or another address") from None

    @property
    def url(self) -> str:
        scheme = "https" if self._ssl is not None else "http"
        return f"{scheme}://{self.host}:{self.port}/"

    # ---- the feed (called by the real-time loop) -----------------------------------------
    def start(self) -> None:
        """Nothing to start: the page is served from construction, so the URL can be
        shown and the page loaded while the guidance warms up."""

    def stop(self) -> None:
        """End the feed (the real-time loop is stopping)."""

    def end(self) -> None:
        """End the stream: the real-time loop settles and returns."""
        self.frames.put(None)

    def stats(self) -> dict[str, Any]:
        out = self.decoder.stats.to_dict()
        out["lines"] = out["messages"]
        out["connections"] = self.connections
        out["refused_messages"] = self.refused_messages
        out["bad_text_messages"] = self.text_errors
        return out

    def on_command(self, line: int, link: int, position: NDArray[np.float64], gain: float,
                   stop: str) -> None:
        """Hand a command to the page: one per new frame, else every 50 ms."""
        now = time.perf_counter_ns()
        last_line, last_ns = self._last_sent
        if line == last_line and now - last_ns < COMMAND_EVERY_S * 1e9:
            return
        self._last_sent = (line, now)
        if self.trace is not None:
            self.trace.told.append((line, now))
        self._loop.call_soon_threadsafe(self._send_command, line, link, position.copy(),
                                        gain, stop)

    def close(self) -> None:
        if self._loop.is_running():
            fut = asyncio.run_coroutine_threadsafe(self._shutdown(), self._loop)
            with contextlib.suppress(Exception):
                fut.result(timeout=5.0)
            self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(timeout=5.0)

    # ---- the event loop ------------------------------------------------------------------
    def _serve(self, host: str, port: int) -> None:
        from aiohttp import web

        asyncio.set_event_loop(self._loop)
        app = web.Application(client_max_size=MAX_TEXT_BYTES)
        app.router.add_get("/ws", self._websocket)
        app.router.add_get("/robot.glb", self._glb)
        app.router.add_get("/robot.json", self._info)
        for route in PAGE_FILES:
            app.router.add_get(route, self._page)
        try:
            self._runner = web.AppRunner(app, access_log=None)
            self._loop.run_until_complete(self._runner.setup())
            site = web.TCPSite(self._runner, host, port, ssl_context=self._ssl)
            self._loop.run_until_complete(site.start())
            self.port = int(self._runner.addresses[0][1])
        except (OSError, RuntimeError) as err:
            self._error = err
            self._ready.set()
            return
        self._ready.set()
        self._loop.run_forever()
        self._loop.close()

    async def _shutdown(self) -> None:
        for ws in list(self._sockets):
            with contextlib.suppress(Exception):
                await ws.close()
        if self._runner is not None:
            await self._runner.cleanup()

    async def _page(self, request: Any) -> Any:
        from aiohttp import web

        name = PAGE_FILES[request.path]
        return web.Response(body=(STATIC / name).read_bytes(),
                            content_type=TYPES[Path(name).suffix],
                            headers={"Cache-Control": "no-store", **ISOLATED})

    async def _glb(self, request: Any) -> Any:
        from aiohttp import web

        return web.Response(body=self.assets.glb, content_type="model/gltf-binary")

    async def _info(self, request: Any) -> Any:
        from aiohttp import web

        return web.json_response(self.assets.info)

    async def _websocket(self, request: Any) -> Any:
        from aiohttp import WSMsgType, web

        ws = web.WebSocketResponse(max_msg_size=MAX_TEXT_BYTES, heartbeat=2.0,
                                   compress=self.deflate)
        await ws.prepare(request)
        self.connections += 1
        self._sockets.add(ws)
        # a socket that asks to be a viewer (the page's commands-only socket) never drives,
        # so it cannot take the role from the page's frame socket when both reconnect
        wants_view = request.query.get("role") == "viewer"
        role = "driver" if self._driver is None and not wants_view else "viewer"
        if role == "driver":
            self._driver = ws
        await ws.send_str(json.dumps({"type": "welcome", "role": role,
                                      "max_frame_bytes": MAX_FRAME_BYTES}))
        try:
            async for msg in ws:
                arrival = time.perf_counter_ns()
                if ws is not self._driver:
                    self.refused_messages += 1
                    continue
                if msg.type == WSMsgType.BINARY:
                    frame = self.decoder.decode(msg.data, arrival)
                    if frame is not None:
                        self.frames.put(frame)
                        if self.trace is not None:
                            self.trace.received.append((frame.seq, arrival,
                                                        time.perf_counter_ns()))
                        self.recording.frames.append(frame)
                elif msg.type == WSMsgType.TEXT:
                    await self._text(ws, msg.data)
        finally:
            self._sockets.discard(ws)
            self._no_commands.discard(ws)
            if ws is self._driver:
                self._driver = None
        return ws

    async def _text(self, ws: Any, data: str) -> None:
        try:
            msg = json.loads(data)
            kind = msg["type"]
        except (ValueError, KeyError, TypeError):
            self.text_errors += 1
            return
        try:
            if kind == "hello":
                self.decoder.declare(msg.get("joints"))
                if msg.get("commands") is False:   # the page takes them on another socket
                    self._no_commands.add(ws)
            elif kind == "mesh" and self._mesh_to_world is not None:
                self.recording.meshes.append(self._mesh_to_world(msg["meshes"]))
            elif kind == "seed" and self._seed_to_world is not None:
                self.recording.seeds.append(self._seed_to_world(msg["base2xr"]))
            elif kind == "register" and self._on_register is not None:
                seed = self.recording.seeds[-1] if self.recording.seeds else None
                if seed is None:
                    await ws.send_str(json.dumps({"type": "error", "text": "no seed yet"}))
                    return
                reply = await self._loop.run_in_executor(None, self._on_register, seed)
                await ws.send_str(json.dumps({"type": "registration", **reply}))
            elif kind == "end":
                self.end()
            else:
                self.text_errors += 1
        except (ValueError, KeyError, TypeError, IndexError):
            self.text_errors += 1

    def _send_command(self, line: int, link: int, position: NDArray[np.float64],
                      gain: float, stop: str) -> None:
        info = self.assets.info
        zones = info["zones"]
        limits = [j["name"] for j, q in zip(info["joints"], position.tolist(), strict=True)
                  if q <= j["lower"] + 1e-3 or q >= j["upper"] - 1e-3]
        text = json.dumps({"type": "command", "seq": line, "q": position.tolist(),
                           "gain": gain, "link": zones[link] if 0 <= link < len(zones)
                           else None, "stop": stop, "limits": limits})
        if self.trace is not None:
            self.trace.sent.append((line, time.perf_counter_ns()))
        for ws in list(self._sockets - self._no_commands):
            if not ws.closed:
                self._loop.create_task(self._send_text(ws, text, line))

    async def _send_text(self, ws: Any, text: str, line: int) -> None:
        await ws.send_str(text)
        if self.trace is not None:
            self.trace.written.append((line, time.perf_counter_ns()))
