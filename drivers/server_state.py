"""The rig server's shared state: the records of leases, uploads, plays and streams, and the
attributes both of its threads use (:class:`_ServerBase`, completed by
:class:`shakerlab.drivers.server.RigServer`)."""

from __future__ import annotations

import collections
import logging
import queue
import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import zmq

from shakerlab.drivers.protocol import FloatArray

if TYPE_CHECKING:
    from shakerlab.drivers.keys import AllowList
    from shakerlab.drivers.supervisor import SupervisedRig
    from shakerlab.rig import Rig

log = logging.getLogger("shakerlab.server")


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


def _error_dict(exc: BaseException) -> dict[str, str]:
    from shakerlab.drivers.protocol import _error_type

    return {"type": _error_type(exc), "message": " ".join(str(exc).split())}


class _ServerBase:
    """Attributes and helpers shared by the network thread and the rig thread."""

    backend: SupervisedRig
    rig: Rig
    bind: str
    telemetry_bind: str
    telemetry_rate: float
    decimation: int
    block_size: int
    realtime: bool
    max_drive_samples: int
    channels: list[dict[str, str]]
    n_response: int
    stream_timeout: float
    endpoint: str
    telemetry_endpoint: str
    counters: collections.Counter[str]
    _curve: tuple[bytes, bytes] | None
    _allow: AllowList | None
    _ctx: zmq.Context[Any] | None
    _router: zmq.Socket[Any] | None
    _pub: zmq.Socket[Any] | None
    _pull: zmq.Socket[Any] | None
    _push: zmq.Socket[Any]
    _inproc: str
    _cmds: queue.Queue[tuple[Any, ...]]
    _urgent: queue.Queue[tuple[str, list[bytes] | None, Any]]
    _urgent_wake: threading.Event
    _live: collections.deque[FloatArray]
    _live_index: int
    _stop: threading.Event
    _opened: threading.Event
    _open_error: BaseException | None
    _lease: _Lease | None
    _lapsed: collections.OrderedDict[str, str]
    _upload: _Upload | None
    _active: _Play | _Stream | None
    _last: _Play | _Stream | None
    _events: collections.deque[dict[str, Any]]
    _snapshot: dict[str, Any]
    _peak_leg: float
    _seq: int
    _stop_request: tuple[str, list[bytes] | None, Any] | None

    if TYPE_CHECKING:
        # the lease keeping (shakerlab.drivers.server_leases) the network thread calls
        def _check_lease(self, token: str | None) -> _Lease: ...
        def _watchdog(self, now: float) -> None: ...

    def _post_urgent(self, item: tuple[str, list[bytes] | None, Any]) -> None:
        """Queue an abort/e-stop/lease event for the rig thread and wake it from pacing."""
        self._urgent.put(item)
        self._urgent_wake.set()

    def _next_urgent(self) -> tuple[str, list[bytes] | None, Any] | None:
        """The next queued abort/e-stop/lease event, or None (the wake flag then cleared)."""
        try:
            return self._urgent.get_nowait()
        except queue.Empty:
            self._urgent_wake.clear()
            if not self._urgent.empty():  # posted between get_nowait and clear
                self._urgent_wake.set()
            return None

    def _event(self, message: str, level: int = logging.WARNING) -> None:
        log.log(level, "%s", message)
        self._events.append({"time": time.time(), "message": message})
