"""The console's web app: one page, one WebSocket, the runs' reports (Starlette on uvicorn).

Routes
    ``GET /`` the page (:mod:`shakerlab.console` ``static/index.html``); ``GET /static/...``
    its script, style and the plotting library (uPlot, shipped in the package with its
    licence: nothing is fetched from the network); ``WS /ws`` the console protocol
    (:mod:`shakerlab.console.protocol`); ``GET /runs/RUN/report/...`` a run's report;
    ``POST /api/upload?kind=target|drive&name=FILE&client=ID`` a target or drive file
    (the request body), for the page that holds control.

Control
    one page at a time holds control (the rig server's lease rule): it takes it when no
    page holds it, keeps it while it sends a message at least every :data:`CONTROL_TTL` s
    (the page pings every second) and loses it when it closes or falls silent; every
    other page is view-only. E-stop is accepted from every page.

Security
    the console binds loopback by default (``127.0.0.1:8080``) and then answers only
    requests whose ``Host`` is a loopback name (a page of another site that a DNS name
    points at 127.0.0.1 gets 403). A bind beyond loopback is refused unless a token is
    given (``--token-file``); then every request, page and WebSocket needs it (the query
    ``?token=``, which sets a cookie for the page's own requests, the cookie, or
    ``Authorization: Bearer``). Control messages and uploads from a browser must come
    from the console's own origin (``Origin`` equal to ``http://`` + ``Host``), so that
    a page of another site the operator has open cannot drive the rig.
"""

from __future__ import annotations

import asyncio
import contextlib
import http.cookies
import logging
import secrets
import threading
import time
import urllib.parse
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shakerlab.console.protocol import (
    ConsoleProtocolError,
    ControlError,
    decode,
    encode,
    reply,
)
from shakerlab.console.session import ConsoleSession
from shakerlab.drivers.endpoints import is_loopback_host
from shakerlab.errors import ShakerlabError

log = logging.getLogger("shakerlab.console")

STATIC = Path(__file__).parent / "static"
DEFAULT_HTTP = "127.0.0.1:8080"
#: s a controlling page may stay silent before its control lapses
CONTROL_TTL = 5.0
COOKIE = "shakerlab_console_token"
#: replies and events queued for one page beyond which it is disconnected (it does not read)
MAX_QUEUED = 512


class ConsoleConfigError(ShakerlabError):
    """A console configuration that is refused (bind address, token file)."""


# --------------------------------------------------------------------------- binding
def parse_http(value: str) -> tuple[str, int]:
    """``(host, port)`` of ``HOST:PORT`` (``[v6]:PORT`` for IPv6; port 0 picks a free one)."""
    host, sep, port = value.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ConsoleConfigError(f"--http {value!r}: expected HOST:PORT, e.g. 127.0.0.1:8080")
    return host.strip("[]"), int(port)


def read_token(path: str | Path) -> str:
    """The token in a token file (its first line, at least 16 characters)."""
    try:
        text = Path(path).read_text(encoding="utf-8").strip().splitlines()
    except OSError as exc:
        raise ConsoleConfigError(f"--token-file {path}: {exc.strerror or exc}") from None
    token = text[0].strip() if text else ""
    if len(token) < 16 or any(c.isspace() for c in token):
        raise ConsoleConfigError(f"--token-file {path}: the first line must be a token of at least 16 "
                                 "characters without spaces (e.g. `python -c 'import secrets; "
                                 "print(secrets.token_urlsafe(32))' > F`)")
    return token


def check_bind(host: str, token: str | None) -> None:
    """Refuse a bind beyond loopback without a token."""
    if not is_loopback_host(host) and token is None:
        raise ConsoleConfigError(
            f"refusing to serve the console on {host}: it is not a loopback address and no token is "
            "given; bind 127.0.0.1 (the default), or give --token-file F (every page and WebSocket "
            "then needs the token)")


# --------------------------------------------------------------------------- pages
@dataclass(eq=False)
class Page:
    """One connected page (WebSocket)."""

    id: str
    name: str
    origin_ok: bool
    queue: asyncio.Queue[str] = field(default_factory=asyncio.Queue)
    telemetry: str | None = None
    wake: asyncio.Event = field(default_factory=asyncio.Event)
    last_seen: float = field(default_factory=time.monotonic)
    closed: bool = False

    def put(self, text: str) -> bool:
        if self.queue.qsize() >= MAX_QUEUED:
            return False
        self.queue.put_nowait(text)
        self.wake.set()
        return True


class Hub:
    """The pages, the control lease among them, and the dispatch of their messages."""

    def __init__(self, session: ConsoleSession) -> None:
        self.session = session
        self.pages: dict[str, Page] = {}
        self.holder: Page | None = None
        self.seq = 0

    def control_info(self) -> dict[str, Any]:
        h = self.holder
        return {"held": h is not None, "holder": h.id if h else None, "name": h.name if h else None,
                "pages": len(self.pages)}

    def broadcast(self, text: str) -> None:
        for page in list(self.pages.values()):
            if not page.put(text):
                log.warning("page %s does not read its messages; dropped", page.id)
                self.drop(page)

    def drop(self, page: Page) -> None:
        self.pages.pop(page.id, None)
        if self.holder is page:
            self.holder = None
            self.session._event(f"control released ({page.name} left)")
        page.closed = True    # the sender closes the socket
        page.wake.set()

    def tick(self) -> None:
        """Publish one telemetry message and the session's pending messages; the control watchdog."""
        now = time.monotonic()
        h = self.holder
        if h is not None and now - h.last_seen > CONTROL_TTL:
            self.holder = None
            self.session._event(f"control of {h.name} lapsed (no message for {CONTROL_TTL:g} s)")
        for msg in self.session.drain():
            self.broadcast(encode(msg))
        if not self.pages:               # nobody watches: nothing to encode
            self.session.clear_trace()
            return
        self.seq += 1
        t = self.session.telemetry()
        t["seq"] = self.seq
        t["sent"] = time.time()
        t["control"] = self.control_info()
        text = encode(t)
        for page in self.pages.values():
            page.telemetry = text          # only the latest: a slow page skips telemetry
            page.wake.set()

    async def handle(self, page: Page, raw: str | bytes) -> str:
        """The reply to one message of ``page`` (never raises)."""
        page.last_seen = time.monotonic()
        mid = None
        try:
            msg = decode(raw)
            mid = msg.id
            result = await self._dispatch(page, msg)
            return reply(mid, result=result)
        except ConsoleProtocolError as exc:
            return reply(getattr(exc, "message_id", mid), error=exc)
        except (ShakerlabError, OSError, ValueError) as exc:
            return reply(mid, error=exc)
        except Exception as exc:  # noqa: BLE001 - a bug must not take the console down
            log.exception("internal error handling a page message")
            return reply(mid, error=RuntimeError(f"internal console error: {type(exc).__name__}: {exc}"))

    async def _dispatch(self, page: Page, msg: Any) -> dict[str, Any]:
        s = self.session
        op = msg.op
        if op == "ping":
            return {}
        if op == "runs":
            return {"runs": await asyncio.to_thread(s.listing)}
        if op == "estop":
            await asyncio.to_thread(s.estop, page.name)
            return {}
        if op == "control":
            return self._control(page, msg.args["take"])
        self.require_control(page, op)
        if op == "abort":
            await asyncio.to_thread(s.abort, page.name)
            return {}
        if op == "reset":
            await asyncio.to_thread(s.reset, page.name)
            return {}
        job = s.start_job(op, msg.args, page.name)
        return {"job": job.id}

    def require_control(self, page: Page, what: str) -> None:
        if not page.origin_ok:
            raise ControlError(f"{what}: this page's origin may not control the rig (open the console's own address)")
        if self.holder is not page:
            who = f"{self.holder.name} holds control" if self.holder else "no page holds control (take it first)"
            raise ControlError(f"{what}: this page is view-only; {who}")

    def _control(self, page: Page, take: bool) -> dict[str, Any]:
        if not take:
            if self.holder is page:
                self.holder = None
                self.session._event(f"control released by {page.name}")
            return self.control_info()
        if not page.origin_ok:
            raise ControlError("control: this page's origin may not control the rig")
        if self.holder is not None and self.holder is not page:
            raise ControlError(f"control is held by {self.holder.name}; this page stays view-only "
                               f"until it releases it or falls silent for {CONTROL_TTL:g} s")
        if self.holder is not page:
            self.holder = page
            self.session._event(f"control taken by {page.name}")
        return self.control_info()


# --------------------------------------------------------------------------- the app
def create_app(session: ConsoleSession, *, token: str | None = None, loopback: bool = True) -> Any:
    """The Starlette app serving ``session`` (the session is started and stopped with the app)."""
    from starlette.applications import Starlette
    from starlette.requests import Request
    from starlette.responses import FileResponse, JSONResponse, Response
    from starlette.routing import Mount, Route, WebSocketRoute
    from starlette.staticfiles import StaticFiles
    from starlette.websockets import WebSocket

    hub = Hub(session)

    @contextlib.asynccontextmanager
    async def lifespan(app: Any) -> AsyncIterator[None]:
        task = asyncio.create_task(_publisher(hub))
        try:
            yield
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task

    async def index(request: Request) -> Response:
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

    async def report(request: Request) -> Response:
        rel = request.path_params["path"]
        root = session.runs.root
        path = (root / rel).resolve()
        parts = path.relative_to(root).parts if root in path.parents else ()
        if "report" not in parts[:-1] or not path.is_file():
            return Response("not a report file of the runs folder", status_code=404)
        return FileResponse(path)

    async def upload(request: Request) -> Response:
        q = request.query_params
        page = hub.pages.get(q.get("client", ""))
        try:
            if page is None:
                raise ControlError("upload: unknown client (open the console page first)")
            if not _same_origin(request.headers):
                raise ControlError("upload: cross-origin request refused")
            hub.require_control(page, "upload")
            body = await _body(request)
            name = await asyncio.to_thread(session.runs.save_upload, q.get("kind", ""), q.get("name", ""), body)
        except (ShakerlabError, OSError) as exc:
            return JSONResponse({"ok": False, "error": {"type": type(exc).__name__,
                                                         "message": " ".join(str(exc).split())}},
                                status_code=403 if isinstance(exc, ControlError) else 400)
        session._post({"type": "runs", "runs": session.listing()})
        return JSONResponse({"ok": True, "name": name})

    async def ws(websocket: WebSocket) -> None:
        origin_ok = _same_origin(websocket.headers)
        pid = secrets.token_hex(8)
        name = websocket.query_params.get("name", "")
        name = "".join(c for c in name if c.isalnum() or c in " ._-")[:40] or "page"
        page = Page(pid, f"{name} ({pid[:4]})", origin_ok)
        await websocket.accept()
        hub.pages[pid] = page
        welcome = {"type": "welcome", "client": pid, "name": page.name, "origin_ok": origin_ok,
                   "control": hub.control_info(), **await asyncio.to_thread(session.state_for_new_page)}
        # the welcome goes first: broadcasts queued while it was assembled follow it
        early = [page.queue.get_nowait() for _ in range(page.queue.qsize())]
        for text in (encode(welcome), *early):
            page.put(text)
        sender = asyncio.create_task(_sender(websocket, page))
        try:
            while True:
                message = await websocket.receive()
                if message["type"] == "websocket.disconnect":
                    break
                raw = message.get("text")
                if raw is None:
                    raw = message.get("bytes") or b""
                if not page.put(await hub.handle(page, raw)):
                    break
        except Exception as exc:  # noqa: BLE001 - a broken connection ends this page only
            log.debug("websocket %s: %s", pid, exc)
        finally:
            hub.drop(page)
            sender.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await sender

    routes = [Route("/", index), Route("/api/upload", upload, methods=["POST"]),
              Route("/runs/{path:path}", report), WebSocketRoute("/ws", ws),
              Mount("/static", StaticFiles(directory=STATIC), name="static")]
    app = Starlette(routes=routes, lifespan=lifespan)
    app.state.hub = hub
    return Guard(app, token=token, loopback=loopback)


async def _body(request: Any) -> bytes:
    """The request body, refused as soon as it grows beyond :data:`~shakerlab.console.runs.MAX_UPLOAD_BYTES`."""
    from shakerlab.console.runs import MAX_UPLOAD_BYTES, RunsError

    chunks: list[bytes] = []
    size = 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > MAX_UPLOAD_BYTES:
            raise RunsError(f"upload larger than {MAX_UPLOAD_BYTES} bytes")
        chunks.append(chunk)
    return b"".join(chunks)


async def _publisher(hub: Hub) -> None:
    period = 1.0 / hub.session.telemetry_rate
    loop = asyncio.get_running_loop()
    next_tick = loop.time()
    while True:
        try:
            hub.tick()
        except Exception:  # noqa: BLE001 - keep publishing
            log.exception("telemetry tick failed")
        next_tick += period
        delay = next_tick - loop.time()
        if delay < 0:
            next_tick = loop.time()
            delay = 0.0
        await asyncio.sleep(delay)


async def _sender(websocket: Any, page: Page) -> None:
    """Send a page its replies and events in order, then the latest telemetry."""
    while True:
        await page.wake.wait()
        page.wake.clear()
        if page.closed:
            with contextlib.suppress(Exception):
                await websocket.close(code=1008)
            return
        while not page.queue.empty():
            await websocket.send_text(page.queue.get_nowait())
        if page.telemetry is not None:
            text, page.telemetry = page.telemetry, None
            await websocket.send_text(text)


def _header(headers: Any, name: str) -> str | None:
    value = headers.get(name)
    return None if value is None else str(value)


def _same_origin(headers: Any) -> bool:
    """True when the request carries no Origin (not a browser) or the console's own origin."""
    origin = _header(headers, "origin")
    if origin is None:
        return True
    host = _header(headers, "host") or ""
    return origin in (f"http://{host}", f"https://{host}")


class Guard:
    """ASGI middleware: the Host check on loopback, the token on every request and WebSocket."""

    def __init__(self, app: Any, *, token: str | None, loopback: bool) -> None:
        self.app = app
        self.token = token
        self.loopback = loopback

    @property
    def state(self) -> Any:
        return self.app.state

    async def __call__(self, scope: dict[str, Any], receive: Callable[..., Any], send: Callable[..., Any]) -> None:
        kind = scope["type"]
        if kind not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
        host = headers.get("host", "")
        if self.loopback and not is_loopback_host(_host_name(host)):
            await _deny(kind, send, 403, f"host {host[:80]!r} is not this console's loopback address")
            return
        if self.token is not None:
            query = urllib.parse.parse_qs(scope.get("query_string", b"").decode("latin-1"))
            given = (query.get("token") or [None])[0]
            cookie = http.cookies.SimpleCookie()
            with contextlib.suppress(http.cookies.CookieError):
                cookie.load(headers.get("cookie", ""))
            candidates = [given, cookie[COOKIE].value if COOKIE in cookie else None]
            auth = headers.get("authorization", "")
            if auth.lower().startswith("bearer "):
                candidates.append(auth[7:].strip())
            if not any(c is not None and secrets.compare_digest(c.encode(), self.token.encode())
                       for c in candidates):
                await _deny(kind, send, 401, "this console needs its token (open the address with ?token=...)")
                return
            if kind == "http" and given is not None and scope.get("path") == "/":
                # the token from the address goes into a cookie; the address loses it (and keeps the rest)
                rest = urllib.parse.urlencode({k: v for k, v in query.items() if k != "token"}, doseq=True)
                location = ("/?" + rest if rest else "/").encode("latin-1")
                await send({"type": "http.response.start", "status": 303, "headers": [
                    (b"location", location), (b"cache-control", b"no-store"),
                    (b"set-cookie", f"{COOKIE}={self.token}; Path=/; HttpOnly; SameSite=Strict".encode())]})
                await send({"type": "http.response.body", "body": b""})
                return
        await self.app(scope, receive, send)


def _host_name(host: str) -> str:
    if host.startswith("["):
        return host[1:].split("]", 1)[0]
    return host.rsplit(":", 1)[0] if host.count(":") == 1 else host


async def _deny(kind: str, send: Callable[..., Any], status: int, text: str) -> None:
    if kind == "websocket":
        await send({"type": "websocket.close", "code": 1008, "reason": text[:120]})
        return
    body = text.encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"text/plain; charset=utf-8"),
                            (b"content-length", str(len(body)).encode())]})
    await send({"type": "http.response.body", "body": body})


# --------------------------------------------------------------------------- serving
class ConsoleServer:
    """The console on uvicorn: :meth:`serve` blocks until SIGINT/SIGTERM or :meth:`request_stop`.

    Args:
        session: the rig session (started here, before the port listens; stopped at exit).
        http: ``HOST:PORT`` to bind.
        token: the token (from ``--token-file``); required beyond loopback.
        on_ready: called with the URL once the port listens.
    """

    def __init__(self, session: ConsoleSession, *, http: str = DEFAULT_HTTP, token: str | None = None,
                 on_ready: Callable[[str], None] | None = None) -> None:
        self.host, self.port = parse_http(http)
        check_bind(self.host, token)
        self.session = session
        self.token = token
        self.on_ready = on_ready
        self.url = ""
        self._server: Any = None
        self.ready = threading.Event()

    def serve(self) -> None:
        import socket

        import uvicorn

        family = socket.AF_INET6 if ":" in self.host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((self.host, self.port))
        except OSError as exc:
            sock.close()
            raise ConsoleConfigError(f"--http {self.host}:{self.port}: cannot bind: {exc.strerror or exc}") from None
        port = sock.getsockname()[1]
        h = f"[{self.host}]" if ":" in self.host else self.host
        self.url = f"http://{h}:{port}/"
        try:
            self._run(uvicorn, sock)
        finally:
            sock.close()
            self.session.stop()

    def _run(self, uvicorn: Any, sock: Any) -> None:
        self.session.start()
        app = create_app(self.session, token=self.token, loopback=is_loopback_host(self.host))
        config = uvicorn.Config(app, log_level="warning", access_log=False, ws="websockets-sansio",
                                ws_max_size=1 << 16, ws_ping_interval=10.0, lifespan="on",
                                timeout_graceful_shutdown=3)
        owner = self

        class Server(uvicorn.Server):
            async def startup(self, sockets: Any = None) -> None:
                await super().startup(sockets)
                if self.started:
                    owner.ready.set()
                    if owner.on_ready is not None:
                        owner.on_ready(owner.url)

        self._server = server = Server(config)
        server.run(sockets=[sock])

    def request_stop(self) -> None:
        if self._server is not None:
            self._server.should_exit = True
