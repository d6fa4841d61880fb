"""Talking to a rig server: the protocol client, the telemetry subscriber and the ``remote`` backend.

:class:`RemoteBackend` is a :class:`~shakerlab.drivers.base.RigInterface` whose rig is
behind a :class:`~shakerlab.drivers.server.RigServer`, so code written for any backend
(``shakerlab replicate --backend remote --connect tcp://host:5555``) runs unchanged::

    with open_backend("remote", rig, connect="tcp://127.0.0.1:5555") as r:
        r.arm()
        response = r.play(drive)       # upload in chunks, play on the server, fetch
        r.disarm()

Opening takes the server's control lease (unless ``read_only``) and a background thread
renews it; if this process dies the lease expires and the server ramps the rig home.
The server state is the truth: every reply carries it and the local state mirrors it.
"""

from __future__ import annotations

import collections
import itertools
import logging
import math
import os
import socket
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import zmq
from zmq.utils.monitor import recv_monitor_message

from shakerlab.drivers.base import RigInterface, RigState, RigStatus
from shakerlab.drivers.errors import RigFaultError, RigInterfaceError, RigTimeoutError
from shakerlab.drivers.protocol import (
    ERROR_TYPES,
    MAX_CHUNK_SAMPLES,
    TELEMETRY_TOPIC,
    AuthenticationError,
    FloatArray,
    LeaseError,
    ProtocolError,
    Reply,
    Telemetry,
    decode_reply,
    decode_telemetry,
    encode_request,
)

if TYPE_CHECKING:
    from shakerlab.rig import Rig
    from shakerlab.signals import TimeHistory

log = logging.getLogger("shakerlab.remote")

DEFAULT_CONNECT = "tcp://127.0.0.1:5555"

#: consecutive failed security handshakes after which a request gives up (libzmq retries
#: the connection every 100 ms by itself)
HANDSHAKE_FAILURES = 3

_HANDSHAKE_EVENTS = (zmq.EVENT_HANDSHAKE_FAILED_AUTH | zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL
                     | zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL | zmq.EVENT_HANDSHAKE_SUCCEEDED)


def _curve_keys(curve_server_key: str | Path | None,
                curve_secret: str | Path | None) -> tuple[bytes, bytes, bytes] | None:
    """``(server_public, client_public, client_secret)`` or None when CURVE is not used."""
    if curve_server_key is None and curve_secret is None:
        return None
    if curve_server_key is None or curve_secret is None:
        raise AuthenticationError(
            "CURVE needs both curve_server_key (the server's public key file) and curve_secret "
            "(this client's .key_secret file)")
    from shakerlab.drivers.keys import load_public_key, load_secret_key

    server = load_public_key(curve_server_key)
    public, secret = load_secret_key(curve_secret)
    return server, public, secret


def _apply_curve(sock: zmq.Socket[Any], curve: tuple[bytes, bytes, bytes] | None) -> None:
    if curve is not None:
        sock.curve_serverkey, sock.curve_publickey, sock.curve_secretkey = curve


class RigClient:
    """A request/reply client of a rig server (one DEALER socket; not thread-safe).

    A request that gets no reply within ``timeout`` s raises :class:`RigTimeoutError`
    and the socket is replaced, so that a restarted server is reached afresh and stale
    replies are never taken for new ones (the "lazy pirate" pattern). A CURVE handshake
    the server refuses raises :class:`AuthenticationError` at once.

    Args:
        connect: the server's command endpoint, e.g. ``tcp://127.0.0.1:5555``.
        curve_server_key: the server's public key (file or Z85), with ``curve_secret``.
        curve_secret: this client's ``*.key_secret`` file.
        timeout: default reply timeout, s.
    """

    def __init__(self, connect: str = DEFAULT_CONNECT, *, curve_server_key: str | Path | None = None,
                 curve_secret: str | Path | None = None, timeout: float = 5.0,
                 context: zmq.Context[Any] | None = None) -> None:
        if not isinstance(connect, str) or "://" not in connect:
            raise RigInterfaceError(f"connect {connect!r}: expected an endpoint like tcp://HOST:PORT")
        if not (isinstance(timeout, (int, float)) and math.isfinite(timeout) and timeout > 0):
            raise RigInterfaceError(f"timeout {timeout!r}: must be a positive number of seconds")
        self.endpoint = connect
        self.timeout = float(timeout)
        self.curve = _curve_keys(curve_server_key, curve_secret)
        self._ctx = context or zmq.Context.instance()
        self._ids = itertools.count(1)
        self._sock: zmq.Socket[Any] | None = None
        self._mon: zmq.Socket[Any] | None = None
        self._handshake: str | None = None
        self._handshake_failures = 0
        self._reset()

    def _reset(self) -> None:
        self._close_socket()
        s = self._ctx.socket(zmq.DEALER)
        s.linger = 0
        s.setsockopt(zmq.RCVHWM, 100)
        _apply_curve(s, self.curve)
        self._mon = s.get_monitor_socket(_HANDSHAKE_EVENTS)
        s.connect(self.endpoint)
        self._sock = s
        self._handshake = None
        self._handshake_failures = 0
        self._expected: set[int] = set()     # ids sent on this socket, reply not yet read
        self._replies: dict[int, Reply] = {}  # replies read, not yet collected

    def _close_socket(self) -> None:
        if self._sock is not None:
            try:
                self._sock.disable_monitor()
            except zmq.ZMQError:
                pass
            self._sock.close(linger=0)
        if self._mon is not None:
            self._mon.close(linger=0)
        self._sock = self._mon = None

    def close(self) -> None:
        self._close_socket()

    def __enter__(self) -> RigClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _monitor_event(self) -> None:
        assert self._mon is not None
        while self._mon.poll(0):
            ev = recv_monitor_message(self._mon)
            e = ev["event"]
            if e == zmq.EVENT_HANDSHAKE_SUCCEEDED:
                self._handshake = None
                self._handshake_failures = 0
            elif e == zmq.EVENT_HANDSHAKE_FAILED_AUTH:
                self._reset()
                raise AuthenticationError(
                    f"{self.endpoint}: the server rejected this client (its CURVE public key is not "
                    f"on the server's allow-list; status {ev['value']})")
            elif e == zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL:
                self._reset()
                raise AuthenticationError(
                    f"{self.endpoint}: security handshake failed (mechanism mismatch): the server "
                    "requires CURVE (give curve_server_key and curve_secret), or it does not use CURVE "
                    "and this client does")
            else:
                # the peer hung up mid-handshake: a mechanism mismatch seen early, or a CURVE
                # server key that is not the server's; a few in a row is not a network blip
                self._handshake_failures += 1
                self._handshake = ("security handshake failed: the server requires CURVE (give "
                                   "curve_server_key and curve_secret), or curve_server_key is not "
                                   "the server's key")
                if self._handshake_failures >= HANDSHAKE_FAILURES:
                    msg = self._handshake
                    self._reset()
                    raise AuthenticationError(
                        f"{self.endpoint}: {msg} ({HANDSHAKE_FAILURES} attempts failed)")

    def send(self, op: str, args: Mapping[str, Any] | None = None, *, arrays: Sequence[FloatArray] = (),
             lease: str | None = None) -> tuple[int, str]:
        """Send a request without waiting; returns a ticket for :meth:`wait`."""
        assert self._sock is not None
        rid = next(self._ids)
        frames = encode_request(op, args, id=rid, lease=lease, arrays=arrays)
        try:
            self._sock.send_multipart(frames, zmq.NOBLOCK)
        except zmq.Again:
            self._reset()
            raise RigTimeoutError(f"{self.endpoint}: send queue full (server unreachable?)") from None
        self._expected.add(rid)
        return rid, op

    def wait(self, ticket: tuple[int, str], *, timeout: float | None = None, check: bool = True) -> Reply:
        """The reply to a request sent with :meth:`send` (replies to others are kept for them).

        Raises:
            RigTimeoutError: no reply in time (the server is down, busy or unreachable).
            AuthenticationError: the CURVE handshake was refused.
            the error class the server reported (``check=True``).
        """
        assert self._sock is not None and self._mon is not None
        rid, op = ticket
        wait = self.timeout if timeout is None else float(timeout)
        deadline = time.monotonic() + wait
        poller = zmq.Poller()
        poller.register(self._sock, zmq.POLLIN)
        poller.register(self._mon, zmq.POLLIN)
        while rid not in self._replies:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                why = f"; {self._handshake}" if self._handshake else " (is the server running?)"
                self._reset()
                raise RigTimeoutError(f"{self.endpoint}: no reply to {op!r} within {wait:g} s{why}")
            events = dict(poller.poll(int(math.ceil(remaining * 1000.0))))
            if self._mon in events:
                self._monitor_event()
            if self._sock in events:
                reply = decode_reply(self._sock.recv_multipart())
                if reply.id in self._expected:  # anything else is late, from a timed-out request
                    self._replies[int(reply.id)] = reply
        self._expected.discard(rid)
        reply = self._replies.pop(rid)
        if check:
            reply.raise_for_error()
        return reply

    def forget(self, ticket: tuple[int, str]) -> None:
        """Drop the reply to ``ticket`` whenever it comes."""
        self._expected.discard(ticket[0])
        self._replies.pop(ticket[0], None)

    def request(self, op: str, args: Mapping[str, Any] | None = None, *, arrays: Sequence[FloatArray] = (),
                lease: str | None = None, timeout: float | None = None, check: bool = True) -> Reply:
        """Send one request and wait for its reply (:meth:`send` then :meth:`wait`)."""
        return self.wait(self.send(op, args, arrays=arrays, lease=lease), timeout=timeout, check=check)

    def call(self, op: str, args: Mapping[str, Any] | None = None, **kw: Any) -> dict[str, Any]:
        """:meth:`request` and return the reply's ``result``."""
        return self.request(op, args, **kw).result

    def telemetry_endpoint(self, hello: Mapping[str, Any] | None = None) -> str:
        """Where the server publishes telemetry, as seen from this client."""
        info = (hello or self.call("hello"))["telemetry"]
        if self.endpoint.startswith("tcp://") and info.get("port"):
            host = self.endpoint[len("tcp://"):].rsplit(":", 1)[0]
            return f"tcp://{host}:{int(info['port'])}"
        return str(info["endpoint"])


class TelemetrySubscriber:
    """Receives the server's telemetry (a SUB socket; reconnects by itself after a restart)."""

    def __init__(self, endpoint: str, *, curve_server_key: str | Path | None = None,
                 curve_secret: str | Path | None = None, context: zmq.Context[Any] | None = None,
                 rcvhwm: int = 100) -> None:
        self.endpoint = endpoint
        self._ctx = context or zmq.Context.instance()
        s = self._ctx.socket(zmq.SUB)
        s.linger = 0
        s.setsockopt(zmq.RCVHWM, int(rcvhwm))
        _apply_curve(s, _curve_keys(curve_server_key, curve_secret))
        s.setsockopt(zmq.SUBSCRIBE, TELEMETRY_TOPIC)
        s.connect(endpoint)
        self._sock = s

    def receive(self, timeout: float | None = None) -> Telemetry | None:
        """The next telemetry message, or None after ``timeout`` s (None: wait forever)."""
        if not self._sock.poll(None if timeout is None else timeout * 1000.0):
            return None
        return decode_telemetry(self._sock.recv_multipart())

    def close(self) -> None:
        self._sock.close(linger=0)

    def __enter__(self) -> TelemetrySubscriber:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class RemoteBackend(RigInterface):
    """The rig behind a rig server, driven over the network.

    Args:
        rig: the local rig definition; it must match the server's (rate, channels, envelope).
        connect: the server's command endpoint (config key ``connect``).
        curve_server_key: the server's public key file, for a CURVE server.
        curve_secret: this client's ``*.key_secret`` file, for a CURVE server.
        timeout: reply timeout, s.
        lease_ttl: the control lease lasts this long without a heartbeat, s; the heartbeat
            renews it every ``lease_ttl / 5``.
        client_name: shown to other clients as the lease holder.
        read_only: do not take the lease (status only; commands are refused).
        chunk_samples: samples per upload/fetch chunk.
        poll_interval: status polling interval while a play runs, s.
        stream_window: blocks in flight ahead during :meth:`stream` (the server queues 8).
    """

    name = "remote"

    def __init__(self, rig: Rig, *, connect: str = DEFAULT_CONNECT,
                 curve_server_key: str | Path | None = None, curve_secret: str | Path | None = None,
                 timeout: float = 5.0, lease_ttl: float = 0.4, client_name: str | None = None,
                 read_only: bool = False, chunk_samples: int = 8192, poll_interval: float = 0.02,
                 stream_window: int = 4) -> None:
        super().__init__(rig)
        self._state: RigState = RigState.CLOSED  # the server's state, mirrored from every reply
        for key, value, lo, hi in (("timeout", timeout, 1e-3, 3600.0), ("lease_ttl", lease_ttl, 0.05, 60.0),
                                   ("poll_interval", poll_interval, 1e-3, 10.0)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not lo <= value <= hi:
                raise RigInterfaceError(f"remote backend option {key}={value!r}: must be within {lo:g}..{hi:g} s")
        if isinstance(chunk_samples, bool) or not isinstance(chunk_samples, int) \
                or not 1 <= chunk_samples <= MAX_CHUNK_SAMPLES:
            raise RigInterfaceError(f"remote backend option chunk_samples={chunk_samples!r}: "
                                    f"must be an integer within 1..{MAX_CHUNK_SAMPLES}")
        self.connect = connect
        self._client_kw: dict[str, Any] = {"curve_server_key": curve_server_key,
                                           "curve_secret": curve_secret}
        self.timeout = float(timeout)
        self.lease_ttl = float(lease_ttl)
        self.client_name = client_name or f"{socket.gethostname()}:{os.getpid()}"
        self.read_only = bool(read_only)
        self.chunk_samples = int(chunk_samples)
        self.poll_interval = float(poll_interval)
        if isinstance(stream_window, bool) or not isinstance(stream_window, int) or not 1 <= stream_window <= 8:
            raise RigInterfaceError(f"remote backend option stream_window={stream_window!r}: must be 1..8")
        self.stream_window = stream_window
        self._client: RigClient | None = None
        self._lease: str | None = None
        self._lease_lost: str | None = None
        self._hb_stop = threading.Event()
        self._hb: threading.Thread | None = None
        self._stream_token: str | None = None
        self.server_info: dict[str, Any] = {}

    @property
    def setpoint_step(self) -> FloatArray | None:
        """The server's backend's setpoint grid (its ``hello``), m per count for each leg; None
        when it takes setpoints unrounded, or sends no usable grid."""
        raw = self.server_info.get("rig", {}).get("setpoint_step")
        try:
            step = np.asarray(raw, dtype=float)
        except (TypeError, ValueError):
            return None
        if raw is None or step.shape != (len(self.rig.drive_names),) or not np.all(np.isfinite(step) & (step > 0)):
            return None
        return step

    # ------------------------------------------------------------------ connection
    def _open(self) -> None:
        client = RigClient(self.connect, timeout=self.timeout, **self._client_kw)
        try:
            hello = client.call("hello")
            self._check_rig(hello.get("rig", {}))
            if not self.read_only:
                self._lease = client.call("acquire", {"ttl": self.lease_ttl,
                                                      "client": _clean_name(self.client_name)})["lease"]
        except BaseException:
            client.close()
            raise
        self._client = client
        self.server_info = hello
        self._lease_lost = None
        if self._lease is not None:
            self._hb_stop.clear()
            self._hb = threading.Thread(target=self._heartbeat, args=(self._lease,),
                                        name="shakerlab-remote-heartbeat", daemon=True)
            self._hb.start()

    def open(self) -> RemoteBackend:
        was_closed = self._state is RigState.CLOSED
        super().open()
        if was_closed:
            self.status()  # mirror the server's state (it may be armed, faulted, ...)
        return self

    def _close(self) -> None:
        self._hb_stop.set()
        if self._hb is not None:
            self._hb.join(2.0)
            self._hb = None
        if self._client is not None:
            if self._lease is not None and self._lease_lost is None:
                try:
                    self._client.request("release", lease=self._lease, timeout=min(self.timeout, 1.0))
                except Exception as exc:  # closing must not raise
                    log.debug("lease release failed: %s", exc)
            self._client.close()
            self._client = None
        self._lease = None

    def close(self) -> None:
        if self._state is RigState.CLOSED:
            return
        try:
            if (self._state in (RigState.ARMED, RigState.PLAYING) and self._lease is not None
                    and self._lease_lost is None):
                self._call("disarm", timeout=min(self.timeout, 1.0))
        except Exception as exc:
            log.warning("disarm on close failed: %s", exc)
        finally:
            self._close()
            self._state = RigState.CLOSED

    def _heartbeat(self, lease: str) -> None:
        interval = self.lease_ttl / 5.0
        # a late reply still renews the lease: wait a whole ttl before giving up on the socket
        client = RigClient(self.connect, timeout=self.lease_ttl, **self._client_kw)
        try:
            while not self._hb_stop.wait(interval):
                try:
                    client.request("renew", lease=lease)
                except LeaseError as exc:
                    self._lease_lost = f"lost the control lease: {exc}"
                    log.warning("%s", self._lease_lost)
                    return
                except (RigTimeoutError, AuthenticationError, ProtocolError) as exc:
                    log.debug("heartbeat missed: %s", exc)
        finally:
            client.close()

    def _check_rig(self, summary: Mapping[str, Any]) -> None:
        rig, env = self.rig, self.rig.envelope
        problems = []
        for key, mine in (("sample_rate", rig.sample_rate), ("half_stroke", env.half_stroke),
                          ("max_acceleration", env.max_acceleration)):
            theirs = summary.get(key)
            if not isinstance(theirs, (int, float)) or not math.isclose(theirs, mine, rel_tol=1e-9):
                problems.append(f"{key} {theirs!r} (local {mine!r})")
        for key, mine_names in (("drive_names", rig.drive_names), ("response_names", rig.response_names)):
            if list(summary.get(key, [])) != list(mine_names):
                problems.append(f"{key} {summary.get(key)!r} (local {list(mine_names)!r})")
        mv = summary.get("max_velocity")
        if not (isinstance(mv, list) and len(mv) == 6
                and np.allclose(np.asarray(mv, dtype=float), env.max_velocity, rtol=1e-9, atol=0)):
            problems.append(f"max_velocity {mv!r} (local {[float(v) for v in env.max_velocity]})")
        if problems:
            raise RigInterfaceError(
                f"{self.connect}: the server's rig {summary.get('name')!r} does not match the local rig "
                f"{rig.name!r}: " + "; ".join(problems))

    # ------------------------------------------------------------------ requests
    def _call(self, op: str, args: Mapping[str, Any] | None = None, *,
              arrays: Sequence[FloatArray] = (), timeout: float | None = None) -> Reply:
        if self._client is None:
            raise RigInterfaceError(f"remote backend {self.connect}: not open")
        if self._lease_lost is not None and op not in ("status", "hello", "fetch", "estop"):
            raise LeaseError(f"{self.connect}: {self._lease_lost} (the server may have restarted; "
                             "close and open the backend again)")
        reply = self._client.request(op, args, arrays=arrays, lease=self._lease, timeout=timeout,
                                     check=False)
        if reply.state in _STATES:
            self._state = RigState(reply.state)
        reply.raise_for_error()
        return reply

    def _arm(self) -> None:
        self._call("arm")

    def _disarm(self) -> None:
        self._call("disarm")

    def _stop(self, emergency: bool) -> None:
        self._call("estop" if emergency else "abort")

    def _exchange(self, setpoints: FloatArray) -> FloatArray:
        """One block of the current stream, waiting for its response (:meth:`stream` pipelines instead)."""
        if self._stream_token is None:
            raise RigInterfaceError("remote backend: _exchange outside a stream")
        return self._call("stream_block", {"stream": self._stream_token},
                          arrays=[np.ascontiguousarray(setpoints, dtype=float)]).arrays[0].copy()

    def arm(self) -> None:
        """Arm on the server (which checks state and lease; the local state then mirrors it)."""
        self._require(*[s for s in RigState if s is not RigState.CLOSED], action="arm")
        self._call("arm")

    def disarm(self) -> None:
        """Disarm on the server (valves to HOLD; clears a fault or e-stop there)."""
        if self._state is not RigState.CLOSED:
            self._call("disarm")

    def _require_armed(self, action: str) -> None:
        if self._state is not RigState.ARMED:
            self.status()  # the local mirror may be stale: ask the server
        self._require(RigState.ARMED, action=action)

    def abort(self) -> None:
        """Ask the server to ramp the rig home (sent whatever the local state says)."""
        if self._state is not RigState.CLOSED:
            self._stop(emergency=False)

    def estop(self) -> None:
        """Emergency stop on the server (sent whatever the local state says; needs no lease)."""
        if self._state is not RigState.CLOSED:
            self._stop(emergency=True)

    def status(self) -> RigStatus:
        """The server's status; ``health`` carries the lease, the play progress and server events."""
        if self._client is None:
            return super().status()
        r = self._call("status").result
        health = dict(r.get("health") or {})
        for key in ("lease", "play", "events", "peak_leg_excursion", "counters"):
            health[key] = r.get(key)
        legs = np.array([np.nan if v is None else float(v) for v in r.get("leg_positions", [None] * 6)])
        return RigStatus(RigState(r["state"]), f"remote:{r.get('backend')}", legs,
                         list(r.get("alarms", [])), health)

    # ------------------------------------------------------------------ playing
    def stream(self, blocks: Iterable[FloatArray]) -> Iterator[FloatArray]:
        """Block-wise play on the server; yields each ``(n_i, n_response)`` response in order.

        Up to ``stream_window`` blocks are in flight ahead of the response being yielded,
        so the server's rig (and a buffer-ahead backend behind it) is fed while this
        client works on a response. Each block is checked here against the envelope and
        for continuity, and again on the server. A stream that stalls longer than the
        server's ``stream_timeout`` is aborted there (underrun); an error or an abandoned
        generator aborts it from here.
        """
        self._require_armed("stream")
        token = self._call("stream_begin").result["stream"]
        self._stream_token = token
        self._state = RigState.PLAYING
        pending: collections.deque[tuple[int, str]] = collections.deque()
        last = np.zeros((1, 6))
        source = iter(blocks)
        end_ticket: tuple[int, str] | None = None
        try:
            while True:
                while end_ticket is None and len(pending) < self.stream_window:
                    try:
                        block = next(source)
                    except StopIteration:
                        end_ticket = self._send("stream_end", {"stream": token})
                        break
                    sp = np.ascontiguousarray(block, dtype=float)
                    self.check_envelope(np.vstack([last, sp]) if sp.size else last, what="setpoint block")
                    if sp.size == 0:
                        continue
                    last = sp[-1:]
                    pending.append(self._send("stream_block", {"stream": token}, arrays=[sp]))
                if not pending:
                    break
                yield self._collect(pending.popleft()).arrays[0].copy()
            if end_ticket is not None:
                self._collect(end_ticket)
        except BaseException:
            if self._client is not None:
                for ticket in pending:
                    self._client.forget(ticket)
            if self._state is RigState.PLAYING:  # the server has not stopped it by itself
                try:
                    self._call("abort", timeout=min(self.timeout, 2.0))
                except Exception as exc:
                    log.warning("abort after an interrupted stream failed: %s", exc)
            raise
        finally:
            self._stream_token = None

    def _send(self, op: str, args: Mapping[str, Any], *, arrays: Sequence[FloatArray] = ()) -> tuple[int, str]:
        if self._client is None:
            raise RigInterfaceError(f"remote backend {self.connect}: not open")
        if self._lease_lost is not None:
            raise LeaseError(f"{self.connect}: {self._lease_lost}")
        return self._client.send(op, args, arrays=arrays, lease=self._lease)

    def _collect(self, ticket: tuple[int, str]) -> Reply:
        assert self._client is not None
        reply = self._client.wait(ticket, check=False)
        if reply.state in _STATES:
            self._state = RigState(reply.state)
        reply.raise_for_error()
        return reply

    def play(self, drive: TimeHistory, *, block_size: int | None = None,
             progress: Callable[[int, int], None] | None = None) -> TimeHistory:
        """Upload ``drive`` in chunks, play it on the server and fetch the response.

        The drive is validated here (channels, rate, units, envelope) and again on the
        server. While it plays, ``KeyboardInterrupt`` or an error aborts it on the server.
        ``progress(done, total)`` is called as the server reports samples played.

        Raises:
            DriveRejectedError: the drive does not fit the rig; nothing was played.
            RigFaultError / EmergencyStopError: the play was aborted or e-stopped on the server.
            RigTimeoutError: the server stopped answering.
        """
        from shakerlab.signals import TimeHistory

        setpoints = self.validate_drive(drive)
        self._require_armed("play")
        if block_size is not None and not 1 <= int(block_size) <= MAX_CHUNK_SAMPLES:
            raise RigInterfaceError(f"block_size must be within 1..{MAX_CHUNK_SAMPLES}")
        n = setpoints.shape[0]
        up = self._call("upload", {"n_samples": n, "sample_rate": self.rig.sample_rate,
                                   "channels": list(self.rig.drive_names),
                                   "units": ["m"] * 6}).result["upload"]
        for off in range(0, n, self.chunk_samples):
            self._call("chunk", {"upload": up, "offset": off},
                       arrays=[setpoints[off:off + self.chunk_samples]])
        args: dict[str, Any] = {"upload": up}
        if block_size is not None:
            args["block_size"] = int(block_size)
        play = self._call("play", args).result
        token = play["play"]
        try:
            info = self._wait_play(token, n, progress)
        except BaseException:
            try:
                self._call("abort", timeout=min(self.timeout, 2.0))
            except Exception as exc:
                log.warning("abort after an interrupted play failed: %s", exc)
            raise
        if info["state"] != "done":
            err = info.get("error") or {}
            cls = ERROR_TYPES.get(str(err.get("type")), RigFaultError)
            raise cls(f"rig server: {err.get('message', 'play ' + str(info['state']))}")
        channels = self._response_channels()
        data = np.empty((n, len(channels)))
        for off in range(0, n, self.chunk_samples):
            count = min(self.chunk_samples, n - off)
            data[off:off + count] = self._call(
                "fetch", {"play": token, "offset": off, "count": count}).arrays[0]
        return TimeHistory(data, self.rig.sample_rate, channels)

    def _response_channels(self) -> list[Any]:
        from shakerlab.signals import Channel

        theirs = (self.server_info.get("rig") or {}).get("response_channels")
        if isinstance(theirs, list) and theirs:
            return [Channel(str(c["name"]), str(c.get("unit", "")), str(c.get("description", "")))
                    for c in theirs]
        return [Channel(c.name, c.unit, c.description) for c in self.rig.response_channels]

    def _wait_play(self, token: str, n: int,
                   progress: Callable[[int, int], None] | None) -> dict[str, Any]:
        """Follow the play in ``status`` until it ends; its final info.

        The server first checks the drive (for a supervised rig: runs it on the rig model,
        some 0.1 ms per sample), allowed ``timeout + 1 ms`` per sample; then it must make
        progress at least every ``timeout`` s.
        """
        t0 = last_change = time.monotonic()
        last_done = -1
        check_limit = self.timeout + 1e-3 * n
        while True:
            r = self._call("status").result
            info = r.get("play") or {}
            if info.get("id") != token:
                raise RigInterfaceError("rig server: the play is no longer known (server restarted?)")
            state = info["state"]
            if state not in ("starting", "validating", "playing"):
                if progress is not None and state == "done":
                    progress(n, n)
                return info
            now = time.monotonic()
            if state != "playing":
                if now - t0 > check_limit:
                    raise RigTimeoutError(f"{self.connect}: the server is still checking the drive "
                                          f"after {now - t0:.1f} s")
                last_change = now
            elif info["done"] != last_done:
                last_done, last_change = info["done"], now
                if progress is not None:
                    progress(int(last_done), n)
            elif now - last_change > self.timeout:
                raise RigTimeoutError(f"{self.connect}: play stalled at sample {last_done} of {n} "
                                      f"for {self.timeout:g} s")
            time.sleep(self.poll_interval)

    # ------------------------------------------------------------------ telemetry
    def telemetry(self) -> TelemetrySubscriber:
        """A subscriber to this server's telemetry (close it when done)."""
        if self._client is None:
            raise RigInterfaceError(f"remote backend {self.connect}: not open")
        return TelemetrySubscriber(self._client.telemetry_endpoint(self.server_info), **self._client_kw)


_STATES = {s.value for s in RigState}


def _clean_name(name: str) -> str:
    cleaned = "".join(c if (c.isalnum() or c in "._-+/ ") else "_" for c in name)
    return cleaned[:64]


__all__ = ["DEFAULT_CONNECT", "RemoteBackend", "RigClient", "TelemetrySubscriber"]
