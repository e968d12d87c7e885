"""`assist ui`'s web server: the pages, their scripts and the robot's meshes over HTTP, and one
websocket per page (aiohttp). Everything a page needs is served from this machine: three.js
and its URDF loader from the setup script's npm install, the Panda from pybullet_data.

Each websocket is one Page (ui/page.py) on the server's one Zenoh session. Zenoh's
callbacks hand events to the page's queue from their own threads; queries run in worker
threads so that one page's slow query (a new guessing scene takes ~20 s) holds up no
other page.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import time
from collections import deque
from pathlib import Path

import pybullet_data
import zenoh
from aiohttp import WSMsgType, web

from protocols.schema import ProtocolError, loads
from protocols.ui import EVENT, MAX_FRAME_BYTES, REPLY, REQUEST
from ui.page import Page, error_body

log = logging.getLogger("assist.ui")

HERE = Path(__file__).parent
STATIC = HERE / "static"
NODE_MODULES = HERE / "node_modules"
VENDOR = {  # what of the npm install a page may load: /vendor/<name>/...
    "three": NODE_MODULES / "three",
    "urdf-loader": NODE_MODULES / "urdf-loader" / "src",
}
ROBOT = Path(pybullet_data.getDataPath()) / "franka_panda"
QUEUE_LIMIT = 512  # events waiting for a slow page; past it, states are dropped (newest wins)
# at most this often to a page, the latest of each: the page draws no faster (the view at 30
# frames a second, the belief's text at 10), and every message costs its thread
RELAY_S = {"state": 1 / 30, "belief": 1 / 20}
LOOPBACK = ("127.0.0.1", "::1", "localhost")


def vendor_missing() -> list[str]:
    """The npm packages the pages need that are not installed (scripts/setup.sh installs
    them); empty when all are."""
    return [name for name, path in VENDOR.items() if not path.is_dir()]


def _event(topic: str, body_json: str) -> str:
    return f'{{"schema":"{EVENT.id}","topic":{json.dumps(topic)},"body":{body_json}}}'


def _reply(request_id: int, ok: bool, body) -> str:
    return json.dumps({"schema": REPLY.id, "id": request_id, "ok": ok, "body": body})


class InputHops:
    """Where an input's time goes before the robot has it, for every page: ms from its stamp
    (`sent_ns`, the page's clock) to the server reading its frame (the browser, the socket,
    the server's wait), and from then to its put (the server's own work). `/health` gives
    the percentiles; `assist bench ui` puts them beside the robot's figure."""

    def __init__(self, keep: int = 100_000):
        self.to_server: deque[float] = deque(maxlen=keep)
        self.in_server: deque[float] = deque(maxlen=keep)

    def add(self, sent_ns: int, read_ns: int, put_ns: int) -> None:
        self.to_server.append((read_ns - sent_ns) / 1e6)
        self.in_server.append((put_ns - read_ns) / 1e6)

    def summary(self) -> dict:
        return {
            "inputs": len(self.to_server),
            "page_to_server": _spread(self.to_server),
            "in_server": _spread(self.in_server),
        }


def _spread(samples) -> dict:
    """p50 and p99 (nearest rank) of ms samples; empty without any."""
    ordered = sorted(samples)
    if not ordered:
        return {}
    last = len(ordered) - 1
    return {
        "p50_ms": ordered[min(last, len(ordered) // 2)],
        "p99_ms": ordered[min(last, int(0.99 * len(ordered)))],
    }


class UiServer:
    """The app, its Zenoh session, the store `assist eval` scores (None: no scores) and the
    experimenter's assignments (user -> session settings, kept while the server runs)."""

    def __init__(
        self,
        zsession: zenoh.Session,
        store: Path | None = None,
        study=None,
        logins: Path | None = None,
    ):
        self.zenoh = zsession
        self.store = store
        self.logins = logins  # the secure profile's users file: every page logs in
        self.study = study  # a study's host (ui/study_page.py): its participants' pages
        self.assignments: dict[str, dict] = {}
        self.pages: set[Page] = set()
        self.hops = InputHops()
        self.app = web.Application(client_max_size=MAX_FRAME_BYTES)
        self.app.router.add_get("/", self._participant)
        self.app.router.add_get("/experimenter", self._experimenter)
        self.app.router.add_get("/ws", self._websocket)
        self.app.router.add_get("/health", self._health)
        self.app.router.add_static("/static/", STATIC)
        self.app.router.add_static("/robot/", ROBOT)
        for name, path in VENDOR.items():
            if path.is_dir():
                self.app.router.add_static(f"/vendor/{name}/", path)

    async def _participant(self, request: web.Request) -> web.FileResponse:
        return web.FileResponse(STATIC / "participant.html")

    async def _experimenter(self, request: web.Request) -> web.FileResponse:
        return web.FileResponse(STATIC / "experimenter.html")

    async def _health(self, request: web.Request) -> web.Response:
        return web.json_response(
            {"pages": len(self.pages), "missing": vendor_missing(), "inputs": self.hops.summary()}
        )

    async def _websocket(self, request: web.Request) -> web.WebSocketResponse:
        # frames past the limit are read whole (up to 16x) so the page can be told, not cut
        ws = web.WebSocketResponse(max_msg_size=16 * MAX_FRAME_BYTES, heartbeat=20.0)
        await ws.prepare(request)
        loop = asyncio.get_running_loop()
        queue: asyncio.Queue[str] = asyncio.Queue()
        relay = Relay(loop, queue)

        def emit(topic: str, body_json: str) -> None:  # from Zenoh's threads
            loop.call_soon_threadsafe(relay.offer, topic, body_json)

        page = Page(self.zenoh, emit, self.assignments, self.study, self.logins)
        self.pages.add(page)
        writer = asyncio.create_task(_write(ws, queue))
        try:
            async for frame in ws:
                if frame.type != WSMsgType.TEXT:
                    break
                await self._frame(page, frame.data, queue)
        finally:
            self.pages.discard(page)
            writer.cancel()
            await asyncio.to_thread(page.close)
        return ws

    async def _frame(self, page: Page, text: str, queue: asyncio.Queue) -> None:
        """One frame from a page: its hello, an experimenter's request or a wire message. A
        refusal is an error event, and the request's reply too where its id could be read."""
        request_id = None
        read_ns = time.time_ns()
        try:
            if len(text.encode("utf-8")) > MAX_FRAME_BYTES:
                raise ProtocolError("out_of_range", f"a frame is at most {MAX_FRAME_BYTES} bytes")
            message = loads(text)
            if isinstance(message, dict) and message.get("schema", "").startswith("ui.hello"):
                welcome = page.hello(message)
                if page.role == "experimenter":
                    welcome["assignments"] = self.assignments
                queue.put_nowait(_event("welcome", json.dumps(welcome)))
                return
            request = REQUEST.validate(message)
            body = request["body"]
            if (
                page.role != "experimenter"
                and isinstance(body, dict)
                and body.get("schema") == "assist.input/1"
            ):
                reply = page.handle(body)  # a put: no wait, and no reply, a refusal's event only
                if isinstance(body.get("sent_ns"), int):
                    self.hops.add(body["sent_ns"], read_ns, time.time_ns())
            else:
                request_id = request["id"]
                handler = self._experimenter_request if page.role == "experimenter" else page.handle
                reply = await asyncio.to_thread(handler, body)
            if reply is not None:
                queue.put_nowait(_reply(request_id, True, reply))
        except ProtocolError as error:
            log.info("page refused user=%r code=%s", page.user, error.code)
            body = error_body(error)
            if request_id is not None:
                queue.put_nowait(_reply(request_id, False, body))
            queue.put_nowait(_event("error", json.dumps(body)))

    def _experimenter_request(self, body) -> dict:
        from ui.experimenter import handle

        return handle(self, body)


class Relay:
    """A page's events into its queue, on the server's loop: replies, errors, feedback and
    demos as they come; states and beliefs at most every RELAY_S, the latest of each, the
    last one sent at most RELAY_S late (never held back); and past QUEUE_LIMIT waiting, a
    state is dropped, never a reply or an error."""

    def __init__(self, loop: asyncio.AbstractEventLoop, queue: asyncio.Queue):
        self.loop, self.queue = loop, queue
        self.latest: dict[str, str] = {}
        self.sent_at: dict[str, float] = {}
        self.held: set[str] = set()  # topics with a send scheduled

    def offer(self, topic: str, body_json: str) -> None:
        """One event of the page's session; its frame is made only when it is sent."""
        interval = RELAY_S.get(topic)
        if interval is None:
            self.queue.put_nowait(_event(topic, body_json))
            return
        self.latest[topic] = body_json
        if topic in self.held:
            return
        wait = self.sent_at.get(topic, -interval) + interval - self.loop.time()
        if wait <= 0:
            self._send(topic)
        else:
            self.held.add(topic)
            self.loop.call_later(wait, self._send, topic)

    def _send(self, topic: str) -> None:
        self.held.discard(topic)
        body_json = self.latest.pop(topic, None)
        if body_json is None:
            return
        self.sent_at[topic] = self.loop.time()
        if topic == "state" and self.queue.qsize() >= QUEUE_LIMIT:
            return
        self.queue.put_nowait(_event(topic, body_json))


async def _write(ws: web.WebSocketResponse, queue: asyncio.Queue) -> None:
    with contextlib.suppress(ConnectionResetError, asyncio.CancelledError):
        while True:
            text = await queue.get()
            if ws.closed:
                return
            await ws.send_str(text)


def check_bind(host: str, public: bool) -> None:
    """Loopback unless asked: a page drives a robot (and logs in only under --auth)."""
    if host not in LOOPBACK and not public:
        raise ValueError(
            f"--bind {host} listens beyond this machine; add --public to mean it "
            "(anyone who reaches the port can drive the robot)"
        )


async def serve(
    zsession: zenoh.Session,
    host: str,
    port: int,
    ready=None,
    store: Path | None = None,
    study=None,
    logins: Path | None = None,
    tls=None,
) -> None:
    """Serve until cancelled; `ready(url)` once listening (port 0: the port bound); with
    `study` (ui/study_page.py StudyHost), its participants' pages run its trials; with `tls`
    (an ssl.SSLContext: services/certs.py pages_tls), over HTTPS and WSS."""
    server = UiServer(zsession, store, study, logins)
    runner = web.AppRunner(server.app, access_log=None)
    await runner.setup()
    site = web.TCPSite(runner, host, port, reuse_address=False, ssl_context=tls)
    await site.start()
    bound = runner.addresses[0][1]  # the port bound (port 0: the one the kernel chose)
    scheme = "https" if tls is not None else "http"
    if ready is not None:
        ready(f"{scheme}://{'[' + host + ']' if ':' in host else host}:{bound}/")
    try:
        await asyncio.Event().wait()
    except asyncio.CancelledError:
        pass  # the way it is stopped
    finally:
        await runner.cleanup()
