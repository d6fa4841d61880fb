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

The jobs live in their own modules: :mod:`.endpoints` (where it listens, the CURVE
policy), :mod:`.server_leases` (the control lease, uploads), :mod:`.server_net` (the
network thread), :mod:`.server_rig` (the rig thread), :mod:`.server_state` (what both
threads share); its loopback benchmark is :mod:`.serverbench`.

Security: a bind to anything but loopback (or ``ipc://``/``inproc://``) is refused
unless CURVE is configured with a server key pair and an allow-list of client public
keys (:mod:`shakerlab.drivers.keys`); the ZAP handler then rejects every other client on
both sockets.
"""

from __future__ import annotations

import collections
import logging
import queue
import secrets
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import zmq

from shakerlab.drivers.base import RigInterface, RigState
from shakerlab.drivers.endpoints import (
    DEFAULT_BIND,
    ZAP_DOMAIN,
    curve_policy,
    default_telemetry_bind,
    is_loopback_endpoint,
    parse_tcp_endpoint,
)
from shakerlab.drivers.errors import RigInterfaceError
from shakerlab.drivers.protocol import (
    MAX_CHUNK_SAMPLES,
    MAX_FRAME_BYTES,
    OPERATIONS,
    FloatArray,
    ServerConfigError,
)
from shakerlab.drivers.server_leases import _Leases
from shakerlab.drivers.server_net import _NetworkThread
from shakerlab.drivers.server_rig import _RigThread
from shakerlab.drivers.server_state import _Lease, _Play, _Stream, _Upload, log
from shakerlab.drivers.supervisor import SupervisedRig, supervise


def response_channels(backend: RigInterface) -> list[dict[str, str]]:
    """Name, unit and description of each response column of ``backend``.

    A wrapper (the supervisor) answers with its backend's channels, extra payload
    sensors included.
    """
    return [{"name": str(c.name), "unit": str(c.unit), "description": str(c.description)}
            for c in backend.response_channels()]


class RigServer(_Leases, _NetworkThread, _RigThread):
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
        self._curve, self._allow = curve_policy((self.bind, self.telemetry_bind), curve_secret, allow)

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


__all__ = ["DEFAULT_BIND", "RigServer", "default_telemetry_bind", "is_loopback_endpoint",
           "parse_tcp_endpoint", "serve_backend", "supervised"]
