"""The rig server: one process owns the rig; clients command it and watch it over ZeroMQ.

Two threads, so that nothing a client does can stall the rig or the other clients:

* the **network thread** owns the sockets: a ROUTER command socket (any number of
  DEALER or REQ clients; replies are never blocking — a client that does not read them
  loses them), a PUB telemetry socket (small send high-water mark, non-blocking sends: a
  slow subscriber loses telemetry, never delays control), and an inproc PULL socket that
  carries the rig thread's replies. It validates every request against
  :data:`~shakerlab.drivers.protocol.OPERATIONS`, keeps the control lease (one client
  at a time, renewed by heartbeat) and publishes telemetry at ``telemetry_rate`` Hz;
* the **rig thread** is the only thread that touches the backend: it opens it, runs
  arm/disarm, validates and plays drives block by block (``block_size`` samples, so
  that an abort, e-stop or lease expiry takes effect at the next block boundary), and
  refreshes the status snapshot the network thread answers ``status`` from.

Watchdog: when the lease holder stops renewing (client killed, network gone), the lease
expires after its ``ttl`` and the rig is aborted (ramped home) and disarmed.

Security: a bind to anything but loopback (or ``ipc://``/``inproc://``) is refused
unless CURVE is configured with a server key pair and an allow-list of client public
keys (:mod:`shakerlab.drivers.keys`); the ZAP handler then rejects every other client on
both sockets.
"""

from __future__ import annotations

import collections
import ipaddress
import logging
import math
import queue
import re
import secrets
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zmq

from shakerlab.drivers.base import RigInterface, RigState
from shakerlab.drivers.errors import RigInterfaceError, RigStateError, RigTimeoutError
from shakerlab.drivers.protocol import (
    MAX_CHUNK_SAMPLES,
    MAX_FRAME_BYTES,
    OPERATIONS,
    PROTOCOL_VERSION,
    FloatArray,
    LeaseError,
    ProtocolError,
    Request,
    ServerConfigError,
    decode_request,
    encode_reply,
    encode_telemetry,
    json_safe,
)
from shakerlab.drivers.supervisor import SupervisedRig, supervise
from shakerlab.errors import ShakerlabError

log = logging.getLogger("shakerlab.server")

DEFAULT_BIND = "tcp://127.0.0.1:5555"
ZAP_DOMAIN = "shakerlab"

_TCP_RE = re.compile(r"^tcp://(?P<host>\[[0-9A-Fa-f:.]+\]|[^:/\[\];]+):(?P<port>\d{1,5}|\*)$")


# --------------------------------------------------------------------------- endpoints
def parse_tcp_endpoint(endpoint: str) -> tuple[str, str]:
    """``(host, port)`` of ``tcp://HOST:PORT`` (``port`` may be ``*``); ServerConfigError otherwise."""
    m = _TCP_RE.match(endpoint)
    if not m:
        raise ServerConfigError(
            f"endpoint {endpoint!r}: expected tcp://HOST:PORT (PORT a number or *), ipc://PATH or inproc://NAME")
    port = m["port"]
    if port != "*" and not 0 <= int(port) <= 65535:
        raise ServerConfigError(f"endpoint {endpoint!r}: port {port} out of range")
    return m["host"].strip("[]"), ("*" if port in ("*", "0") else port)


def is_loopback_endpoint(endpoint: str) -> bool:
    """True when binding ``endpoint`` exposes nothing beyond this host.

    ``ipc://`` and ``inproc://`` are local. For ``tcp://`` the host must be a loopback IP
    literal (127.0.0.0/8, ::1) or ``localhost``; ``*``, ``0.0.0.0``, interface names and
    other host names count as non-loopback (no name is resolved: that could reach DNS).
    """
    if endpoint.startswith(("ipc://", "inproc://")):
        return True
    host, _ = parse_tcp_endpoint(endpoint)
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def default_telemetry_bind(bind: str) -> str:
    """The telemetry endpoint paired with a command endpoint: same host, port + 1 (or ``*``)."""
    if bind.startswith("ipc://"):
        return bind + ".telemetry"
    if bind.startswith("inproc://"):
        return bind + "-telemetry"
    host, port = parse_tcp_endpoint(bind)
    h = f"[{host}]" if ":" in host else host
    return f"tcp://{h}:{'*' if port == '*' else int(port) + 1}"


# --------------------------------------------------------------------------- records
@dataclass
class _Lease:
    token: str
    client: str
    ttl: float
    expires: float                    #: time.monotonic() deadline
    acquired: float = field(default_factory=time.time)

    def info(self, now: float) -> dict[str, Any]:
        return {"held": True, "client": self.client, "ttl": self.ttl,
                "expires_in": max(0.0, self.expires - now)}


@dataclass
class _Upload:
    token: str
    channels: list[str]
    units: list[str]
    sample_rate: float
    data: FloatArray                  #: (n, 6) in the upload's channel order
    received: int = 0


@dataclass
class _Play:
    token: str
    n_samples: int
    response: FloatArray              #: (n, n_response)
    block_size: int
    done: int = 0
    #: starting | validating | playing | done | rejected | aborted | estopped | failed
    state: str = "starting"
    error: dict[str, str] | None = None
    started: float = field(default_factory=time.time)
    finished: float | None = None
    lead: tuple[int, int] = (0, 0)    #: samples of lead-in / lead-out the supervisor added

    def info(self) -> dict[str, Any]:
        return {"id": self.token, "kind": "play", "state": self.state, "done": self.done,
                "total": self.n_samples, "error": self.error, "started": self.started,
                "finished": self.finished, "lead_in": self.lead[0], "lead_out": self.lead[1]}


@dataclass
class _Stream:
    token: str
    blocks: queue.Queue[tuple[list[bytes], Any, FloatArray | None]]
    done: int = 0
    state: str = "starting"
    error: dict[str, str] | None = None
    started: float = field(default_factory=time.time)
    finished: float | None = None

    def info(self) -> dict[str, Any]:
        return {"id": self.token, "kind": "stream", "state": self.state, "done": self.done,
                "total": None, "error": self.error, "started": self.started,
                "finished": self.finished}


class _Stopped(Exception):
    """Raised inside the block iterator after the rig thread aborted or e-stopped the rig."""

    def __init__(self, kind: str) -> None:
        super().__init__(kind)
        self.kind = kind


def response_channels(backend: RigInterface) -> list[dict[str, str]]:
    """Name, unit and description of each response column of ``backend``.

    A wrapper (the supervisor) answers with its backend's channels, extra payload
    sensors included.
    """
    return [{"name": str(c.name), "unit": str(c.unit), "description": str(c.description)}
            for c in backend.response_channels()]


def _error_dict(exc: BaseException) -> dict[str, str]:
    from shakerlab.drivers.protocol import _error_type

    return {"type": _error_type(exc), "message": " ".join(str(exc).split())}


# --------------------------------------------------------------------------- server
class RigServer:
    """Serve one :class:`~shakerlab.drivers.base.RigInterface` to remote clients.

    Args:
        backend: the rig (not yet opened; the server opens, owns and closes it). Wrap it
            in the safety supervisor first (:func:`supervised`) — :func:`serve_backend` does.
        bind: command endpoint (ROUTER), default loopback ``tcp://127.0.0.1:5555``;
            ``tcp://127.0.0.1:*`` picks a free port (see :attr:`endpoint`).
        telemetry_bind: telemetry endpoint (PUB); default same host, port + 1.
        curve_secret: the server's ``*.key_secret`` file; enables CURVE on both sockets.
        allow: client public keys (files, directories of ``*.key``, Z85 strings); needed
            with ``curve_secret``.
        telemetry_rate: telemetry messages per second, Hz (>= 1).
        live_rate: sample rate of the decimated live channels in telemetry, Hz.
        block_size: samples per block the rig thread streams (an abort waits at most one block).
        realtime: pace plays to the wall clock (for in-process models such as ``sim``,
            which otherwise run as fast as they compute; hardware backends pace themselves).
        max_drive_seconds: longest drive accepted, s.
        stream_timeout: a block-wise stream that receives no block for this long is
            aborted (underrun), s.
        context: ZeroMQ context to use (default: a private one, terminated on :meth:`stop`).

    Raises:
        ServerConfigError: non-loopback bind without CURVE, CURVE without allow-list, bad endpoint.
    """

    def __init__(
        self,
        backend: RigInterface,
        *,
        bind: str = DEFAULT_BIND,
        telemetry_bind: str | None = None,
        curve_secret: str | Path | None = None,
        allow: Sequence[str | Path] = (),
        telemetry_rate: float = 25.0,
        live_rate: float = 100.0,
        block_size: int = 40,
        realtime: bool = False,
        max_drive_seconds: float = 3600.0,
        stream_timeout: float = 2.0,
        context: zmq.Context[Any] | None = None,
    ) -> None:
        self.backend = supervised(backend)
        self.rig = backend.rig
        self.bind = bind
        self.telemetry_bind = telemetry_bind or default_telemetry_bind(bind)
        if not 1.0 <= telemetry_rate <= 1000.0:
            raise ServerConfigError(f"telemetry_rate {telemetry_rate!r} Hz: must be within 1..1000")
        if not 1 <= int(block_size) <= MAX_CHUNK_SAMPLES:
            raise ServerConfigError(f"block_size {block_size!r}: must be within 1..{MAX_CHUNK_SAMPLES}")
        if not max_drive_seconds > 0 or not stream_timeout > 0:
            raise ServerConfigError("max_drive_seconds and stream_timeout must be > 0")
        self.telemetry_rate = float(telemetry_rate)
        self.decimation = max(1, int(round(self.rig.sample_rate / float(live_rate))))
        self.block_size = int(block_size)
        self.realtime = bool(realtime)
        self.max_drive_samples = int(max_drive_seconds * self.rig.sample_rate)
        self.channels = response_channels(backend)
        self.n_response = len(self.channels)
        self.stream_timeout = float(stream_timeout)

        # security is checked before anything is bound
        self._curve: tuple[bytes, bytes] | None = None
        self._allow = None
        if curve_secret is not None or allow:
            from shakerlab.drivers.keys import AllowList, load_secret_key

            if curve_secret is None:
                raise ServerConfigError("--allow needs --curve-secret (the server's key pair)")
            if not allow:
                raise ServerConfigError(
                    "--curve-secret needs --allow: the public keys of the clients that may connect")
            self._curve = load_secret_key(curve_secret)
            self._allow = AllowList(allow)
        for ep in (self.bind, self.telemetry_bind):
            if not is_loopback_endpoint(ep) and self._curve is None:
                raise ServerConfigError(
                    f"refusing to bind {ep}: it is not a loopback address and CURVE is not configured; "
                    "bind tcp://127.0.0.1:PORT, or give --curve-secret SERVER.key_secret and "
                    "--allow CLIENT_KEYS (see `shakerlab keys generate`)")

        self._own_context = context is None
        self._ctx: zmq.Context[Any] | None = context
        self._auth: Any = None
        self._router: zmq.Socket[Any] | None = None
        self._pub: zmq.Socket[Any] | None = None
        self._pull: zmq.Socket[Any] | None = None
        self._inproc = f"inproc://shakerlab-server-{id(self):x}-{secrets.token_hex(4)}"
        self.endpoint = ""
        self.telemetry_endpoint = ""

        self._cmds: queue.Queue[tuple[Any, ...]] = queue.Queue()
        self._urgent: queue.Queue[tuple[str, list[bytes] | None, Any]] = queue.Queue()
        self._urgent_wake = threading.Event()
        self._live: collections.deque[FloatArray] = collections.deque(maxlen=4096)
        self._live_index = 0
        self._stop = threading.Event()
        self._opened = threading.Event()
        self._open_error: BaseException | None = None
        self._net_thread: threading.Thread | None = None
        self._rig_thread: threading.Thread | None = None

        self._lease: _Lease | None = None
        self._lapsed: collections.OrderedDict[str, str] = collections.OrderedDict()
        self._upload: _Upload | None = None
        self._active: _Play | _Stream | None = None
        self._last: _Play | _Stream | None = None
        self._events: collections.deque[dict[str, Any]] = collections.deque(maxlen=50)
        self._snapshot: dict[str, Any] = {"state": RigState.CLOSED.value, "backend": backend.name,
                                          "leg_positions": [None] * 6, "alarms": [], "health": {}}
        self._peak_leg = 0.0
        self._seq = 0
        self._stop_request: tuple[str, list[bytes] | None, Any] | None = None
        self.counters: collections.Counter[str] = collections.Counter()
        self._handlers = {name: getattr(self, f"_op_{name}") for name in OPERATIONS}

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> RigServer:
        """Bind the sockets, open the backend (in the rig thread) and start serving."""
        if self._net_thread is not None:
            return self
        self._ctx = self._ctx or zmq.Context()
        try:
            if self._curve is not None:
                from zmq.auth.thread import ThreadAuthenticator

                self._auth = ThreadAuthenticator(self._ctx, log=logging.getLogger("shakerlab.server.auth"))
                self._auth.start()
                self._auth.configure_curve_callback(ZAP_DOMAIN, credentials_provider=self._allow)
            self._router = self._socket(zmq.ROUTER)
            self._router.setsockopt(zmq.MAXMSGSIZE, MAX_FRAME_BYTES)
            self._router.setsockopt(zmq.RCVHWM, 200)
            self._router.setsockopt(zmq.SNDHWM, 200)
            self._pub = self._socket(zmq.PUB)
            self._pub.setsockopt(zmq.SNDHWM, 8)
            self._pull = self._ctx.socket(zmq.PULL)
            self._pull.linger = 0
            self._pull.bind(self._inproc)
            self._router.bind(self.bind)
            self.endpoint = self._router.getsockopt_string(zmq.LAST_ENDPOINT)
            self._pub.bind(self.telemetry_bind)
            self.telemetry_endpoint = self._pub.getsockopt_string(zmq.LAST_ENDPOINT)
        except zmq.ZMQError as exc:
            self._close_sockets()
            raise ServerConfigError(f"cannot bind {self.bind} / {self.telemetry_bind}: {exc}") from None
        except BaseException:
            self._close_sockets()
            raise
        self._rig_thread = threading.Thread(target=self._rig_main, name="shakerlab-rig", daemon=True)
        self._rig_thread.start()
        self._opened.wait()
        if self._open_error is not None:
            self._close_sockets()
            err = self._open_error
            raise RigInterfaceError(f"backend {self.backend.name!r} failed to open: {err}") from err
        self._net_thread = threading.Thread(target=self._net_main, name="shakerlab-net", daemon=True)
        self._net_thread.start()
        log.info("serving rig %s (backend %s) on %s, telemetry on %s, CURVE %s",
                 self.rig.name, self.backend.name, self.endpoint, self.telemetry_endpoint,
                 f"on ({len(self._allow or ())} client keys)" if self._curve else "off (loopback only)")
        return self

    def stop(self, timeout: float = 10.0) -> None:
        """Stop serving: abort a play, disarm and close the backend, close the sockets."""
        self._stop.set()
        self._post_urgent(("shutdown", None, None))
        stuck = []
        for t in (self._net_thread, self._rig_thread):
            if t is not None:
                t.join(timeout)
                if t.is_alive():
                    stuck.append(t.name)
        if stuck:
            log.error("threads %s did not stop within %g s; closing the sockets under them", stuck, timeout)
        self._close_sockets(force=bool(stuck))
        self._net_thread = self._rig_thread = None

    def request_stop(self) -> None:
        """Ask the server to stop (safe from a signal handler or any thread); see :meth:`serve_forever`."""
        self._stop.set()
        self._post_urgent(("shutdown", None, None))

    def serve_forever(self) -> None:
        """Start (if needed) and block until :meth:`stop` is called from elsewhere (or a signal)."""
        self.start()
        try:
            while not self._stop.wait(0.2):
                pass
        finally:
            self.stop()

    @property
    def running(self) -> bool:
        return self._net_thread is not None and self._net_thread.is_alive()

    def __enter__(self) -> RigServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _socket(self, kind: int) -> zmq.Socket[Any]:
        assert self._ctx is not None
        s = self._ctx.socket(kind)
        s.linger = 0
        if self._curve is not None:
            public, secret = self._curve
            s.curve_publickey = public
            s.curve_secretkey = secret
            s.curve_server = True
            s.zap_domain = ZAP_DOMAIN.encode()
        return s

    def _close_sockets(self, *, force: bool = False) -> None:
        for s in (self._router, self._pub, self._pull):
            if s is not None:
                s.close(linger=0)
        self._router = self._pub = self._pull = None
        if self._auth is not None:
            self._auth.stop()
            self._auth = None
        if self._own_context and self._ctx is not None:
            if force:
                self._ctx.destroy(linger=0)
            else:
                self._ctx.term()
            self._ctx = None

    def _post_urgent(self, item: tuple[str, list[bytes] | None, Any]) -> None:
        """Queue an abort/e-stop/lease event for the rig thread and wake it from pacing."""
        self._urgent.put(item)
        self._urgent_wake.set()

    def _event(self, message: str, level: int = logging.WARNING) -> None:
        log.log(level, "%s", message)
        self._events.append({"time": time.time(), "message": message})

    # ------------------------------------------------------------------ network thread
    def _net_main(self) -> None:
        router, pub, pull = self._router, self._pub, self._pull
        assert router is not None and pub is not None and pull is not None
        poller = zmq.Poller()
        poller.register(router, zmq.POLLIN)
        poller.register(pull, zmq.POLLIN)
        period = 1.0 / self.telemetry_rate
        next_tick = time.monotonic()
        try:
            while not self._stop.is_set():
                before = time.monotonic()
                wait = max(0.0, min(next_tick - before, 0.05))
                events = dict(poller.poll(int(math.ceil(wait * 1000.0))))
                stall = time.monotonic() - before - wait
                if stall > 0.05 and self._lease is not None:
                    # this process was not scheduled: heartbeats may still sit unread in the
                    # transport, so the stall is not held against the lease holder
                    self._lease.expires += stall
                if pull in events:
                    for _ in range(1000):
                        try:
                            msg = pull.recv_multipart(zmq.NOBLOCK)
                        except zmq.Again:
                            break
                        n_env = int(msg[0])
                        self._send(router, msg[1:1 + n_env], msg[1 + n_env:])
                if router in events:
                    # bounded so that a flood cannot starve telemetry or the watchdog
                    for _ in range(500):
                        try:
                            frames = router.recv_multipart(zmq.NOBLOCK, copy=False)
                        except zmq.Again:
                            break
                        self._handle(router, frames)
                now = time.monotonic()
                self._watchdog(now)
                if now >= next_tick:
                    self._publish(pub, now)
                    next_tick = next_tick + period if now - next_tick < period else now + period
        except Exception:  # pragma: no cover - a bug here must still stop the rig safely
            log.exception("network thread failed; stopping the rig")
            self._stop.set()
            self._post_urgent(("shutdown", None, None))

    def _send(self, router: zmq.Socket[Any], envelope: Sequence[bytes], frames: Sequence[bytes]) -> None:
        try:
            router.send_multipart([*envelope, *frames], zmq.NOBLOCK)
        except zmq.ZMQError as exc:  # unroutable or HWM: the client loses this reply
            self.counters["replies_dropped"] += 1
            log.debug("reply dropped: %s", exc)

    def _handle(self, router: zmq.Socket[Any], frames: list[zmq.Frame]) -> None:
        self.counters["requests"] += 1
        envelope = [frames[0].bytes]
        body = frames[1:]
        if body and len(body[0]) == 0:  # a REQ client's empty delimiter
            envelope.append(b"")
            body = body[1:]
        user = ""
        if self._curve is not None and body:
            try:
                user = str(body[0].get("User-Id"))
            except zmq.ZMQError:
                user = ""
        rid: Any = None
        state = self._snapshot["state"]
        try:
            req = decode_request([f.bytes for f in body])
            rid = req.id
            if OPERATIONS[req.op].needs_lease:
                self._check_lease(req.lease)
            if self._lease is not None and req.lease == self._lease.token:
                # every request of the holder is a sign of life, not only 'renew'
                self._lease.expires = time.monotonic() + self._lease.ttl
            out = self._handlers[req.op](req, envelope, user)
            if out is None:  # the rig thread replies
                return
            result, arrays = out
            reply = encode_reply(rid, ok=True, state=self._snapshot["state"], result=result, arrays=arrays)
        except (ShakerlabError, ValueError) as exc:
            self.counters["errors"] += 1
            rid = getattr(exc, "request_id", rid)
            reply = encode_reply(rid, ok=False, state=state, error=exc)
        except Exception as exc:  # a bug must not take the server down
            self.counters["errors"] += 1
            self.counters["internal_errors"] += 1
            log.exception("internal error handling a request")
            reply = encode_reply(rid, ok=False, state=state, error_type="RigInterfaceError",
                                 error=RuntimeError(f"internal server error: {type(exc).__name__}: {exc}"))
        self._send(router, envelope, reply)

    # lease ---------------------------------------------------------------
    def _check_lease(self, token: str | None) -> _Lease:
        lease = self._lease
        if lease is not None and token == lease.token:
            return lease
        if token is not None and token in self._lapsed:
            raise LeaseError(f"your control lease {self._lapsed[token]}; acquire it again")
        if lease is None:
            raise LeaseError("no client holds the control lease; acquire it first")
        if token is None:
            raise LeaseError(
                f"this client does not hold the control lease: {lease.client!r} does (expires in "
                f"{max(0.0, lease.expires - time.monotonic()):.2f} s unless renewed); read-only")
        raise LeaseError(
            f"the control lease is held by {lease.client!r} (expires in "
            f"{max(0.0, lease.expires - time.monotonic()):.2f} s unless renewed); this client is read-only")

    def _lapse(self, lease: _Lease, why: str) -> None:
        self._lapsed[lease.token] = why
        while len(self._lapsed) > 64:
            self._lapsed.popitem(last=False)

    def _watchdog(self, now: float) -> None:
        lease = self._lease
        if lease is not None and now > lease.expires:
            self._lease = None
            self._lapse(lease, "expired (no heartbeat)")
            self._event(f"lease of {lease.client!r} expired after {lease.ttl:g} s without a heartbeat: "
                        f"rig {self._snapshot['state']}, aborting and disarming")
            self._post_urgent(("expire", None, None))

    # status --------------------------------------------------------------
    def _status(self) -> dict[str, Any]:
        now = time.monotonic()
        snap = dict(self._snapshot)
        snap["lease"] = self._lease.info(now) if self._lease else {"held": False}
        rec = self._active or self._last
        snap["play"] = rec.info() if rec is not None else None
        snap["events"] = list(self._events)[-10:]
        snap["peak_leg_excursion"] = self._peak_leg
        snap["counters"] = dict(self.counters)
        return snap

    def _publish(self, pub: zmq.Socket[Any], now: float) -> None:
        blocks = []
        while True:
            try:
                blocks.append(self._live.popleft())
            except IndexError:
                break
        n_resp = self.n_response
        if blocks:
            data = np.vstack(blocks)
            first = (-self._live_index) % self.decimation
            samples = data[first::self.decimation]
            peak = np.max(np.abs(data), axis=0).tolist()
            self._live_index += data.shape[0]
        else:
            samples = np.zeros((0, n_resp))
            peak = [None] * n_resp
        self._seq += 1
        rec = self._active or self._last
        header = {
            "seq": self._seq, "time": time.time(), "rig": self.rig.name,
            "backend": self._snapshot["backend"], "state": self._snapshot["state"],
            "leg_positions": self._snapshot["leg_positions"], "alarms": self._snapshot["alarms"],
            "lease": self._lease.info(now) if self._lease else {"held": False},
            "play": rec.info() if rec is not None else None,
            "events": [e["message"] for e in list(self._events)[-3:]],
            "channels": [c["name"] for c in self.channels],
            "live_rate": self.rig.sample_rate / self.decimation, "peak": peak,
        }
        try:
            pub.send_multipart(encode_telemetry(header, samples), zmq.NOBLOCK)
        except zmq.Again:
            self.counters["telemetry_dropped"] += 1

    # operations (network thread) -----------------------------------------
    def _rig_summary(self) -> dict[str, Any]:
        env = self.rig.envelope
        return {"name": self.rig.name, "sample_rate": self.rig.sample_rate,
                "drive_names": list(self.rig.drive_names),
                "response_names": list(self.rig.response_names),
                "response_channels": self.channels,
                "half_stroke": env.half_stroke, "max_velocity": [float(v) for v in env.max_velocity],
                "max_acceleration": env.max_acceleration}

    def _op_hello(self, req: Request, envelope: list[bytes], user: str) -> tuple[dict[str, Any], list[Any]]:
        from shakerlab import __version__

        port = None
        if self.telemetry_endpoint.startswith("tcp://"):
            port = int(self.telemetry_endpoint.rsplit(":", 1)[1])
        return {"protocol": PROTOCOL_VERSION, "server": f"shakerlab {__version__}",
                "rig": self._rig_summary(), "backend": self._snapshot["backend"],
                "telemetry": {"endpoint": self.telemetry_endpoint, "port": port,
                              "rate": self.telemetry_rate},
                "curve": self._curve is not None, "you": user or None,
                "limits": {"max_chunk_samples": MAX_CHUNK_SAMPLES,
                           "max_drive_samples": self.max_drive_samples,
                           "block_size": self.block_size}}, []

    def _op_status(self, req: Request, envelope: list[bytes], user: str) -> tuple[dict[str, Any], list[Any]]:
        return self._status(), []

    def _op_acquire(self, req: Request, envelope: list[bytes], user: str) -> tuple[dict[str, Any], list[Any]]:
        now = time.monotonic()
        lease = self._lease
        name = req.args.get("client") or "anonymous"
        if user:
            name = f"{name} [{user[:8]}]"
        if lease is not None and req.lease != lease.token:
            raise LeaseError(
                f"cannot acquire the control lease: it is held by {lease.client!r} (expires in "
                f"{max(0.0, lease.expires - now):.2f} s unless renewed)")
        if lease is None:
            lease = _Lease(secrets.token_hex(16), name, req.args["ttl"], now + req.args["ttl"])
            self._lease = lease
            self._event(f"lease acquired by {name!r} (ttl {lease.ttl:g} s)", logging.INFO)
        else:
            lease.ttl = req.args["ttl"]
            lease.expires = now + lease.ttl
        return {"lease": lease.token, "ttl": lease.ttl}, []

    def _op_renew(self, req: Request, envelope: list[bytes], user: str) -> tuple[dict[str, Any], list[Any]]:
        lease = self._check_lease(req.lease)
        lease.expires = time.monotonic() + lease.ttl
        return {"ttl": lease.ttl}, []

    def _op_release(self, req: Request, envelope: list[bytes], user: str) -> None:
        lease = self._check_lease(req.lease)
        self._lease = None
        self._lapse(lease, "was released")
        self._event(f"lease released by {lease.client!r}", logging.INFO)
        self._post_urgent(("release", envelope, req.id))
        return None

    def _require_idle(self, what: str) -> None:
        if self._active is not None:
            raise RigStateError(f"cannot {what}: a {self._active.info()['kind']} is running (abort it first)")

    def _op_arm(self, req: Request, envelope: list[bytes], user: str) -> None:
        self._require_idle("arm")
        self._cmds.put(("arm", envelope, req.id))
        return None

    def _op_disarm(self, req: Request, envelope: list[bytes], user: str) -> None:
        self._require_idle("disarm")
        self._cmds.put(("disarm", envelope, req.id))
        return None

    def _op_abort(self, req: Request, envelope: list[bytes], user: str) -> None:
        self._post_urgent(("abort", envelope, req.id))
        return None

    def _op_estop(self, req: Request, envelope: list[bytes], user: str) -> None:
        self._event(f"emergency stop requested by {user or 'a client'}")
        self._post_urgent(("estop", envelope, req.id))
        return None

    def _op_upload(self, req: Request, envelope: list[bytes], user: str) -> tuple[dict[str, Any], list[Any]]:
        a = req.args
        names = list(self.rig.drive_names)
        if sorted(a["channels"]) != sorted(names):
            raise ProtocolError(f"upload: channels {a['channels']} are not the rig's drive channels {names}")
        if abs(a["sample_rate"] - self.rig.sample_rate) > 1e-9 * self.rig.sample_rate:
            raise ProtocolError(f"upload: sample rate {a['sample_rate']:g} Hz is not the rig's "
                                f"{self.rig.sample_rate:g} Hz")
        if a["n_samples"] > self.max_drive_samples:
            raise ProtocolError(f"upload: {a['n_samples']} samples exceed the server's limit of "
                                f"{self.max_drive_samples} ({self.max_drive_samples / self.rig.sample_rate:g} s)")
        self._upload = None  # free the previous one first
        up = _Upload(secrets.token_hex(16), a["channels"], a["units"], a["sample_rate"],
                     np.empty((a["n_samples"], 6)))
        self._upload = up
        return {"upload": up.token, "n_samples": a["n_samples"], "max_chunk_samples": MAX_CHUNK_SAMPLES}, []

    def _op_chunk(self, req: Request, envelope: list[bytes], user: str) -> tuple[dict[str, Any], list[Any]]:
        up = self._upload
        if up is None or up.token != req.args["upload"]:
            raise ProtocolError("chunk: unknown upload (superseded by a newer upload, or never begun)")
        block = req.arrays[0]
        off = req.args["offset"]
        if off != up.received:
            raise ProtocolError(f"chunk: offset {off} but the upload continues at {up.received}")
        n = up.data.shape[0]
        if off + block.shape[0] > n:
            raise ProtocolError(f"chunk: samples {off}..{off + block.shape[0]} run past the "
                                f"announced {n} samples")
        if not np.all(np.isfinite(block)):
            k = off + int(np.argwhere(~np.isfinite(block))[0][0])
            raise ProtocolError(f"chunk: setpoint sample {k} is NaN or inf")
        up.data[off:off + block.shape[0]] = block
        up.received += block.shape[0]
        return {"received": up.received, "n_samples": n}, []

    def _op_play(self, req: Request, envelope: list[bytes], user: str) -> tuple[dict[str, Any], list[Any]]:
        up = self._upload
        if up is None or up.token != req.args["upload"]:
            raise ProtocolError("play: unknown upload (superseded by a newer upload, or never begun)")
        if up.received != up.data.shape[0]:
            raise ProtocolError(f"play: upload incomplete ({up.received} of {up.data.shape[0]} samples)")
        self._require_idle("play")
        if self._snapshot["state"] != RigState.ARMED.value:
            raise RigStateError(f"cannot play: rig is {self._snapshot['state']} (must be armed)")
        rec = _Play(secrets.token_hex(16), up.data.shape[0],
                    np.zeros((up.data.shape[0], self.n_response)),
                    int(req.args.get("block_size", self.block_size)))
        self._active = rec
        self._upload = None
        # answered now: the checks (the supervisor runs the whole drive on its rig model)
        # take long for long drives; the client follows the play's state in status
        self._cmds.put(("play", None, req.id, rec, up))
        return {"play": rec.token, "n_samples": rec.n_samples, "block_size": rec.block_size}, []

    def _op_fetch(self, req: Request, envelope: list[bytes], user: str) -> tuple[dict[str, Any], list[Any]]:
        rec = self._active if self._active is not None else self._last
        if not isinstance(rec, _Play) or rec.token != req.args["play"]:
            raise ProtocolError("fetch: unknown play (only the latest play's response is kept)")
        off, count = req.args["offset"], req.args["count"]
        if off + count > rec.done:
            raise ProtocolError(f"fetch: samples {off}..{off + count} requested, "
                                f"{rec.done} of {rec.n_samples} available")
        return {"offset": off, "count": count, "state": rec.state}, [rec.response[off:off + count]]

    def _op_stream_begin(self, req: Request, envelope: list[bytes], user: str) -> None:
        self._require_idle("stream")
        if self._snapshot["state"] != RigState.ARMED.value:
            raise RigStateError(f"cannot stream: rig is {self._snapshot['state']} (must be armed)")
        st = _Stream(secrets.token_hex(16), queue.Queue(maxsize=8))
        self._active = st
        self._cmds.put(("stream", envelope, req.id, st))
        return None

    def _stream_for(self, token: str, op: str) -> _Stream:
        st = self._active
        if not isinstance(st, _Stream) or st.token != token:
            last = self._last
            if isinstance(last, _Stream) and last.token == token:
                why = (last.error or {}).get("message", last.state)
                raise RigStateError(f"{op}: the stream has ended ({why})")
            raise ProtocolError(f"{op}: unknown stream")
        return st

    def _op_stream_block(self, req: Request, envelope: list[bytes], user: str) -> None:
        st = self._stream_for(req.args["stream"], "stream_block")
        try:
            st.blocks.put_nowait((envelope, req.id, np.array(req.arrays[0])))
        except queue.Full:
            raise RigStateError("stream_block: the stream queue is full; wait for replies") from None
        return None

    def _op_stream_end(self, req: Request, envelope: list[bytes], user: str) -> None:
        st = self._stream_for(req.args["stream"], "stream_end")
        try:
            st.blocks.put_nowait((envelope, req.id, None))
        except queue.Full:
            raise RigStateError("stream_end: the stream queue is full; wait for replies") from None
        return None

    # ------------------------------------------------------------------ rig thread
    def _rig_main(self) -> None:
        assert self._ctx is not None
        self._push = self._ctx.socket(zmq.PUSH)
        self._push.linger = 0
        self._push.connect(self._inproc)
        try:
            try:
                self.backend.open()
            except BaseException as exc:  # reported by start()
                self._open_error = exc
                return
            finally:
                self._refresh()
                self._opened.set()
            self._warm_up()
            while not self._stop.is_set() or not self._urgent.empty():
                if self._service_urgent(idle=True):
                    continue
                try:
                    cmd = self._cmds.get(timeout=0.01)
                except queue.Empty:
                    self._refresh()
                    continue
                self._run(cmd)
                self._refresh()
        finally:
            self._shutdown_backend()
            self._push.close(linger=0)

    def _warm_up(self) -> None:
        """Run the supervisor's rig model once at rest, so that compiling its kernels (a
        first call can take seconds) happens now and not in the middle of a client's play."""
        if not self.backend.predict:
            return
        try:
            self.backend.predict_legs(np.zeros((2, 6)))
        except Exception as exc:
            log.warning("warming up the supervisor's rig model failed: %s", exc)

    def _shutdown_backend(self) -> None:
        try:
            if self.backend.state in (RigState.PLAYING, RigState.ARMED):
                self.backend.abort()
        except Exception:
            log.exception("abort at shutdown failed")
        try:
            self.backend.close()
        except Exception:
            log.exception("closing the backend failed")
        self._refresh()

    def _reply(self, envelope: list[bytes] | None, rid: Any, *, ok: bool = True,
               result: dict[str, Any] | None = None, error: BaseException | None = None,
               arrays: Sequence[FloatArray] = ()) -> None:
        self._refresh()  # a status request right after this reply must see its effect
        if envelope is None:
            return
        frames = encode_reply(rid, ok=ok, state=self.backend.state.value, result=result, error=error,
                              arrays=arrays)
        try:
            self._push.send_multipart([str(len(envelope)).encode(), *envelope, *frames], zmq.NOBLOCK)
        except zmq.Again:  # the network thread has stopped reading (shutdown): drop, never block
            self.counters["replies_dropped"] += 1

    def _refresh(self) -> None:
        try:
            st = self.backend.status()
            legs = np.asarray(st.leg_positions, dtype=float)
            finite = legs[np.isfinite(legs)]
            if finite.size:
                self._peak_leg = max(self._peak_leg, float(np.max(np.abs(finite))))
            state = st.state.value
            active = self._active
            if active is not None and active.state == "playing" and st.state is RigState.ARMED:
                state = RigState.PLAYING.value  # between the play's start reply and its first block
            self._snapshot = json_safe({"state": state, "backend": st.backend,
                                        "leg_positions": legs, "alarms": list(st.alarms),
                                        "health": dict(st.health), "time": time.time()})
        except Exception as exc:
            log.debug("status refresh failed: %s", exc)
            self._snapshot = {**self._snapshot, "state": self.backend.state.value}

    def _service_urgent(self, *, idle: bool) -> bool:
        """Handle queued abort/e-stop/lease events while no play runs. True when one was handled."""
        try:
            kind, envelope, rid = self._urgent.get_nowait()
        except queue.Empty:
            self._urgent_wake.clear()
            if not self._urgent.empty():  # posted between get_nowait and clear
                self._urgent_wake.set()
            return False
        try:
            if kind == "estop":
                self.backend.estop()
            elif kind == "abort":
                self.backend.abort()
            elif kind in ("expire", "release", "shutdown"):
                if self.backend.state is RigState.ARMED:
                    self.backend.disarm()
            self._reply(envelope, rid, result={})
        except Exception as exc:
            self._note_unexpected(exc)
            self._event(f"{kind} failed: {exc}", logging.ERROR)
            self._reply(envelope, rid, ok=False, error=exc)
        self._refresh()
        return True

    def _check_urgent(self) -> None:
        """Inside a play/stream, between blocks: act on abort, e-stop, lease loss, shutdown."""
        try:
            kind, envelope, rid = self._urgent.get_nowait()
        except queue.Empty:
            self._urgent_wake.clear()
            if not self._urgent.empty():  # posted between get_nowait and clear
                self._urgent_wake.set()
            return
        self._stop_request = (kind, envelope, rid)
        if kind == "estop":
            self.backend.estop()
        else:
            self.backend.abort()
        raise _Stopped(kind)

    def _run(self, cmd: tuple[Any, ...]) -> None:
        kind, envelope, rid = cmd[:3]
        try:
            if kind == "arm":
                self.backend.arm()
                self._reply(envelope, rid, result={})
            elif kind == "disarm":
                self.backend.disarm()
                self._reply(envelope, rid, result={})
            elif kind == "play":
                self._play(envelope, rid, cmd[3], cmd[4])
            elif kind == "stream":
                self._stream(envelope, rid, cmd[3])
        except Exception as exc:
            self._note_unexpected(exc)
            self._reply(envelope, rid, ok=False, error=exc)

    def _note_unexpected(self, exc: BaseException) -> None:
        if not isinstance(exc, (ShakerlabError, ValueError)):
            self.counters["internal_errors"] += 1
            log.error("rig thread: unexpected %s: %s", type(exc).__name__, exc, exc_info=exc)

    def _finish(self, rec: _Play | _Stream, exc: BaseException | None) -> None:
        """Record how a play/stream ended and answer the abort/e-stop that ended it."""
        rec.finished = time.time()
        stop, self._stop_request = self._stop_request, None
        if exc is None:
            rec.state = "done"
        elif isinstance(exc, _Stopped):
            rec.state = {"estop": "estopped"}.get(exc.kind, "aborted")
            why = {"estop": "emergency stop", "abort": "aborted by the client",
                   "expire": "control lease expired (client gone?)", "release": "lease released",
                   "shutdown": "server shutting down"}[exc.kind]
            rec.error = {"type": "EmergencyStopError" if exc.kind == "estop" else "RigFaultError",
                         "message": f"{rec.info()['kind']} stopped at sample {rec.done}: {why}"}
        else:
            rec.state = "failed"
            rec.error = _error_dict(exc)
            self._event(f"{rec.info()['kind']} failed at sample {rec.done}: {rec.error['message']}")
        self._last = rec
        self._active = None
        if stop is not None:
            kind, envelope, rid = stop
            if kind in ("expire", "release") and self.backend.state is not RigState.ESTOP:
                try:
                    self.backend.disarm()
                except Exception as e:
                    self._event(f"disarm after {kind} failed: {e}", logging.ERROR)
            self._reply(envelope, rid, result={})

    def _pace(self, t0: float, sample: int) -> None:
        """Wait until ``sample`` is due on the wall clock (``realtime``); an urgent event cuts it short."""
        if self.realtime:
            delay = t0 + sample / self.rig.sample_rate - time.monotonic()
            if delay > 0:
                self._urgent_wake.wait(delay)

    def _play(self, envelope: list[bytes], rid: Any, rec: _Play, up: _Upload) -> None:
        """Check and fade the drive as the supervisor's ``play`` does
        (:meth:`SupervisedRig.prepare <shakerlab.drivers.supervisor.SupervisedRig.prepare>`),
        then stream it block-wise, so that the rig thread keeps control between blocks;
        the response kept is the drive's samples only, as ``play`` returns it."""
        from shakerlab.signals import Channel, TimeHistory

        rec.state = "validating"
        try:
            drive = TimeHistory(up.data, up.sample_rate,
                                [Channel(n, u) for n, u in zip(up.channels, up.units, strict=True)])
            full, n_in, n_out = self.backend.prepare(drive)
        except Exception as exc:
            rec.state, rec.error, rec.finished = "rejected", _error_dict(exc), time.time()
            self._last, self._active = rec, None
            self._reply(envelope, rid, ok=False, error=exc)
            return
        n, bs, total = rec.n_samples, rec.block_size, full.shape[0]
        t0 = time.monotonic()

        def blocks() -> Iterator[FloatArray]:
            for start in range(0, total, bs):
                self._pace(t0, start)
                self._check_urgent()
                yield full[start:start + bs]

        rec.lead = (n_in, n_out)
        rec.state = "playing"
        self._refresh()
        error: BaseException | None = None
        streamed = 0
        try:
            # responses come in block order; a buffer-ahead backend may already have pulled
            # later blocks, so positions are counted from the responses, not the blocks
            for resp in self.backend.stream(blocks()):
                k = resp.shape[0]
                lo, hi = max(streamed, n_in), min(streamed + k, n_in + n)
                if hi > lo:
                    rec.response[lo - n_in:hi - n_in] = resp[lo - streamed:hi - streamed]
                streamed += k
                rec.done = min(max(streamed - n_in, 0), n)
                self._live.append(resp)
                self._refresh()
        except Exception as exc:
            if not isinstance(exc, _Stopped):
                self._note_unexpected(exc)
            error = exc
        self._finish(rec, error)

    def _stream(self, envelope: list[bytes], rid: Any, st: _Stream) -> None:
        if self.backend.state is not RigState.ARMED:
            exc = RigStateError(f"cannot stream: rig is {self.backend.state.value} (must be armed)")
            st.state, st.error, st.finished = "rejected", _error_dict(exc), time.time()
            self._last, self._active = st, None
            self._reply(envelope, rid, ok=False, error=exc)
            return
        waiting: collections.deque[tuple[list[bytes], Any]] = collections.deque()  # sent, not answered
        end: list[Any] = []

        def blocks() -> Iterator[FloatArray]:
            last = time.monotonic()
            while True:
                self._check_urgent()
                try:
                    env, r, block = st.blocks.get(timeout=0.005)
                except queue.Empty:
                    if time.monotonic() - last > self.stream_timeout:
                        raise RigTimeoutError(
                            f"stream underrun: no setpoint block for {self.stream_timeout:g} s; "
                            "rig ramped home") from None
                    continue
                if block is None:
                    end.extend([env, r])
                    return
                waiting.append((env, r))
                last = time.monotonic()
                yield block

        st.state = "playing"
        self._reply(envelope, rid, result={"stream": st.token})
        error: BaseException | None = None
        try:
            for resp in self.backend.stream(blocks()):
                st.done += resp.shape[0]
                self._live.append(resp)
                env, r = waiting.popleft()
                self._reply(env, r, result={"done": st.done}, arrays=[resp])
        except Exception as exc:
            if not isinstance(exc, _Stopped):
                self._note_unexpected(exc)
            error = exc
        while waiting and error is not None:
            env, r = waiting.popleft()
            self._reply(env, r, ok=False, error=error)
        self._finish(st, error)
        if end:
            self._reply(end[0], end[1], result={"done": st.done})
        # blocks still queued after an abort get a clear error instead of silence
        while True:
            try:
                env, r, _ = st.blocks.get_nowait()
            except queue.Empty:
                break
            self._reply(env, r, ok=False, error=RigStateError(
                f"the stream has ended ({(st.error or {}).get('message', st.state)})"))


# --------------------------------------------------------------------------- helpers
def supervised(backend: RigInterface) -> SupervisedRig:
    """``backend`` behind the safety supervisor (returned as is when it already is behind one)."""
    return supervise(backend)


def serve_backend(backend_name: str, rig: Any, *, config: dict[str, Any] | None = None,
                  **server_options: Any) -> RigServer:
    """Create ``backend_name`` for ``rig`` (through the supervisor) and a server for it (not started)."""
    from shakerlab.drivers import open_backend

    if backend_name == "remote":
        raise ServerConfigError("a rig server cannot serve the 'remote' backend (it would serve itself)")
    backend = open_backend(backend_name, rig, supervised=True, **(config or {}))
    return RigServer(backend, **server_options)


def bench_server(*, quick: bool = True) -> dict[str, Any]:
    """Loopback figures of a ``sim``-backed server: request latency, transfer, telemetry rate.

    Returns a dict: ``drive_seconds``; ``remote_play_s`` / ``local_play_s`` (wall time of
    one unpaced play of that drive through ``remote`` and in process); ``transfer_mb_s``
    (drive upload plus response fetch, MB of float64 payload per s of the remote play);
    ``status_rtt_median_ms`` / ``status_rtt_p99_ms`` (round trips of ``status`` while a
    paced play runs) and ``telemetry_rate_hz`` (messages received per s meanwhile).
    """
    from shakerlab.drivers import open_backend
    from shakerlab.drivers.remote import RemoteBackend, RigClient, TelemetrySubscriber
    from shakerlab.rig import load
    from shakerlab.signals import Channel, TimeHistory

    rig = load()
    fs = rig.sample_rate

    def faded(seconds: float) -> TimeHistory:
        t = np.arange(int(seconds * fs)) / fs
        x = 0.005 * np.sin(np.pi * t / t[-1]) ** 2 * np.sin(2 * np.pi * 1.5 * t)
        return TimeHistory(np.tile(x[:, None], 6), fs, [Channel(n, "m") for n in rig.drive_names])

    seconds = 20.0 if quick else 120.0
    drive = faded(seconds)
    with supervised(open_backend("sim", rig, seed=0)) as local:
        local.arm()
        local.play(faded(0.5))  # compile / load the model's kernels first
        t0 = time.perf_counter()
        local.play(drive)
        local_s = time.perf_counter() - t0
    out: dict[str, Any] = {"drive_seconds": seconds, "local_play_s": local_s}
    with RigServer(supervised(open_backend("sim", rig, seed=0)), bind="tcp://127.0.0.1:*") as server, \
            RemoteBackend(rig, connect=server.endpoint) as remote:
        remote.arm()
        t0 = time.perf_counter()
        remote.play(drive)
        out["remote_play_s"] = time.perf_counter() - t0
        payload = drive.data.nbytes + drive.n_samples * server.n_response * 8
        out["transfer_mb_s"] = payload / 1e6 / out["remote_play_s"]
    paced = faded(3.0)
    with RigServer(supervised(open_backend("sim", rig, seed=0)), bind="tcp://127.0.0.1:*",
                   realtime=True) as server, RemoteBackend(rig, connect=server.endpoint) as remote, \
            RigClient(server.endpoint) as probe, TelemetrySubscriber(server.telemetry_endpoint) as sub:
        remote.arm()
        done = threading.Event()

        def play() -> None:
            try:
                remote.play(paced)
            finally:
                done.set()

        worker = threading.Thread(target=play)
        worker.start()
        rtt: list[float] = []
        count = 0
        time.sleep(0.3)
        while sub.receive(0.0) is not None:  # what queued before the measurement
            pass
        t0 = time.perf_counter()
        while not done.is_set():
            t1 = time.perf_counter()
            probe.call("status")
            rtt.append(time.perf_counter() - t1)
            while sub.receive(0.0) is not None:
                count += 1
            time.sleep(0.005)
        elapsed = time.perf_counter() - t0
        worker.join()
    out["status_rtt_median_ms"] = 1e3 * float(np.median(rtt))
    out["status_rtt_p99_ms"] = 1e3 * float(np.percentile(rtt, 99))
    out["telemetry_rate_hz"] = count / elapsed
    return out


__all__ = ["DEFAULT_BIND", "RigServer", "bench_server", "default_telemetry_bind", "is_loopback_endpoint",
           "parse_tcp_endpoint", "serve_backend", "supervised"]
