"""The rig interface: one small ABC every backend implements.

Modelled on python-can's ``BusABC``: a backend implements a few primitives
(:meth:`RigInterface._open`, :meth:`_close`, :meth:`_arm`, :meth:`_disarm`,
:meth:`_exchange`, :meth:`_stop`) and inherits the common behaviour: the state machine,
the context manager, drive validation (channels, rate, units, finiteness, the rig's
envelope) before anything is sent, whole-file :meth:`play` on top of block-wise
:meth:`stream`, status, abort and e-stop.

Data conventions:

* setpoints: ``(n, 6)`` float64, m of piston extension from mid-stroke, in the rig
  file's drive-channel order, at the rig's sample rate;
* responses: ``(n, n_response)`` float64 in the rig file's response-channel order and
  units (accelerometers as the sensors see them, gravity included), acquired
  synchronously with the setpoints (sample k of the response belongs to the period in
  which setpoint k was applied).
"""

from __future__ import annotations

import collections
import enum
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from shakerlab.drivecheck import check_envelope, playable_setpoints
from shakerlab.drivers.errors import DriveRejectedError, RigInterfaceError, RigStateError
from shakerlab.errors import ShakerlabError

if TYPE_CHECKING:
    from shakerlab.rig import Rig
    from shakerlab.signals import Channel, TimeHistory

FloatArray = NDArray[np.float64]

#: ``observer(setpoints, response)`` after each streamed block (:meth:`RigInterface.add_observer`)
BlockObserver = Callable[[FloatArray, FloatArray], None]


class RigState(enum.Enum):
    CLOSED = "closed"
    DISARMED = "disarmed"      #: open, valves in HOLD / not following setpoints
    ARMED = "armed"            #: valves ACTIVE, holding home, ready to play
    PLAYING = "playing"
    FAULT = "fault"            #: stopped after a fault; disarm to clear
    ESTOP = "estop"            #: emergency stop latched; disarm to clear


@dataclass
class RigStatus:
    """A snapshot of the rig's state.

    ``leg_positions`` are m from mid-stroke (``(6,)``, NaN where unknown); ``health`` holds
    backend-specific counters (lost frames, underruns, bus load, ...).
    """

    state: RigState
    backend: str
    leg_positions: FloatArray
    alarms: list[str] = field(default_factory=list)
    health: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "state": self.state.value,
            "backend": self.backend,
            "leg_positions": [float(v) for v in self.leg_positions],
            "alarms": list(self.alarms),
            "health": dict(self.health),
        }


class RigInterface(ABC):
    """A rig that plays drive files and returns synchronously acquired responses.

    Use as a context manager::

        with open_backend("sim", rig) as r:
            r.arm()
            response = r.play(drive)
            r.disarm()
    """

    #: registry name of the backend (set by subclasses)
    name: str = "abstract"
    #: factor (0, 1] on the velocity and acceleration limits of :meth:`check_envelope`
    envelope_margin: float = 1.0

    def __init__(self, rig: Rig) -> None:
        self.rig = rig
        self._state = RigState.CLOSED
        self._alarms: list[str] = []
        self._observers: list[BlockObserver] = []

    # ------------------------------------------------------------- primitives
    @abstractmethod
    def _open(self) -> None:
        """Connect to the hardware / build the model. Leaves the valves not following setpoints."""

    @abstractmethod
    def _close(self) -> None:
        """Release every resource. Must not raise."""

    @abstractmethod
    def _arm(self) -> None:
        """Bring the valves to following the setpoints at home (e.g. CiA 408 ACTIVE)."""

    @abstractmethod
    def _disarm(self) -> None:
        """Bring the valves to HOLD / disabled. Must leave no valve ACTIVE, even on error."""

    @abstractmethod
    def _exchange(self, setpoints: FloatArray) -> FloatArray:
        """Apply ``(n, 6)`` setpoints at the rig rate and return the ``(n, n_response)`` response."""

    @abstractmethod
    def _stop(self, emergency: bool) -> None:
        """Ramp the rig to home (abort) or stop it at once (e-stop); the rig ends at rest."""

    def _stream_blocks(self, blocks: Iterator[FloatArray]) -> Iterator[FloatArray]:
        """Exchange already-checked blocks, yielding each block's response in order.

        The default is one :meth:`_exchange` per block. Backends that keep a buffer of
        setpoints ahead of the rig override this to pull blocks from ``blocks`` before
        the previous block's response is yielded (the envelope check still runs on each
        block as it is pulled, before it is sent).
        """
        for sp in blocks:
            yield self._exchange(sp)

    @property
    def watchdog_timeout(self) -> float | None:
        """s after which the rig acts by itself (valves to HOLD, home) when the host stops
        sending; None when rig time does not run without the host (in-process simulation)."""
        return None

    @property
    def setpoint_step(self) -> float | FloatArray | None:
        """m per count of the leg setpoints the controllers take (a scalar, or ``(6,)``
        per leg), or None when setpoints reach the rig unrounded. The engine rounds its
        drives onto this grid itself, with the error shaped out of the band
        (:mod:`shakerlab.twr.setpoints`)."""
        return None

    def _start_stream(self) -> None:
        """Called once before the first block of every stream or play (default: nothing)."""
        return None

    def response_channels(self) -> list[Channel]:
        """The channels of :meth:`_exchange`'s columns (default: the rig file's response channels)."""
        from shakerlab.signals import Channel

        return [Channel(c.name, c.unit, c.description) for c in self.rig.response_channels]

    def _leg_positions(self) -> FloatArray:
        """Latest measured leg extensions, ``(6,)`` m (NaN when the backend cannot tell)."""
        return np.full(6, np.nan)

    def _health(self) -> dict[str, Any]:
        return {}

    # ------------------------------------------------------------- lifecycle
    @property
    def state(self) -> RigState:
        return self._state

    def open(self) -> RigInterface:
        if self._state is RigState.CLOSED:
            self._open()
            self._state = RigState.DISARMED
        return self

    def close(self) -> None:
        if self._state is RigState.CLOSED:
            return
        try:
            if self._state in (RigState.ARMED, RigState.PLAYING):
                self._disarm()
        finally:
            self._close()
            self._state = RigState.CLOSED

    def __enter__(self) -> RigInterface:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def arm(self) -> None:
        self._require(RigState.DISARMED, RigState.ARMED, action="arm")
        if self._state is RigState.DISARMED:
            self._arm()
            self._state = RigState.ARMED

    def disarm(self) -> None:
        """Valves to HOLD; also clears a FAULT or ESTOP state."""
        if self._state is RigState.CLOSED:
            return
        self._disarm()
        self._state = RigState.DISARMED
        self._alarms.clear()

    def abort(self) -> None:
        """Ramp the rig home and stop (state FAULT until disarmed)."""
        if self._state in (RigState.CLOSED, RigState.DISARMED):
            return
        self._stop(emergency=False)
        self._state = RigState.FAULT
        self._alarms.append("aborted")

    def estop(self) -> None:
        """Emergency stop: valves stopped at once; latched until disarm."""
        if self._state is RigState.CLOSED:
            return
        self._stop(emergency=True)
        self._state = RigState.ESTOP
        self._alarms.append("emergency stop")

    def status(self) -> RigStatus:
        return RigStatus(self._state, self.name, self._leg_positions(), list(self._alarms), self._health())

    def add_observer(self, observer: BlockObserver) -> None:
        """Call ``observer(setpoints, response)`` after every block this rig streams.

        ``setpoints`` is the ``(n, 6)`` block sent, ``response`` its ``(n, n_response)``
        response; the call runs in the thread that streams, between blocks, so it may
        read :meth:`status`. An exception it raises stops the stream as any error does
        (the rig is ramped home). Used by live monitors (the operator console).
        """
        self._observers.append(observer)

    def remove_observer(self, observer: BlockObserver) -> None:
        """Stop calling ``observer`` (no error when it was not added)."""
        if observer in self._observers:
            self._observers.remove(observer)

    def _require(self, *states: RigState, action: str) -> None:
        if self._state not in states:
            allowed = " or ".join(s.value for s in states)
            raise RigStateError(f"cannot {action}: rig is {self._state.value} (must be {allowed})")

    # ------------------------------------------------------------- playing
    def validate_drive(self, drive: TimeHistory) -> FloatArray:
        """Check a drive against the rig and return its ``(n, 6)`` setpoints in drive order.

        Raises:
            DriveRejectedError: channels, rate, units, empty, NaN/inf, or the envelope.
        """
        # from rest at home, as the stream will play it: refused here, before the rig moves
        try:
            return playable_setpoints(self.rig, drive, margin=self.envelope_margin)
        except ShakerlabError as exc:
            raise DriveRejectedError(str(exc)) from None

    def check_envelope(self, setpoints: FloatArray, what: str = "drive") -> None:
        """Refuse ``(n, 6)`` setpoints that leave stroke, velocity or acceleration limits
        (:func:`shakerlab.drivecheck.check_envelope`, velocity and acceleration limits
        scaled by :attr:`envelope_margin`)."""
        try:
            check_envelope(self.rig, setpoints, what=what, margin=self.envelope_margin)
        except ShakerlabError as exc:
            raise DriveRejectedError(str(exc)) from None

    def stream(self, blocks: Iterable[FloatArray]) -> Iterator[FloatArray]:
        """Play ``(n_i, 6)`` setpoint blocks in sequence and yield each ``(n_i, n_response)`` response.

        Each block is checked against the envelope (and for continuity with the previous
        one) before it is sent. On any error the rig is aborted (ramped home).
        """
        self._require(RigState.ARMED, action="stream")
        self._state = RigState.PLAYING

        sent: collections.deque[FloatArray] = collections.deque()

        def checked() -> Iterator[FloatArray]:
            last = np.zeros((1, 6))
            for block in blocks:
                sp = np.asarray(block, dtype=float)
                if sp.ndim != 2 or sp.shape[1] != 6:
                    raise DriveRejectedError(f"setpoint block must have shape (n, 6), got {sp.shape}")
                self.check_envelope(np.vstack([last, sp]) if sp.size else last, what="setpoint block")
                if sp.size == 0:
                    continue
                last = sp[-1:]
                sent.append(sp)
                yield sp

        try:
            self._start_stream()
            for response in self._stream_blocks(checked()):
                block = sent.popleft()
                for observer in list(self._observers):
                    observer(block, response)
                yield response
        except BaseException:
            if self._state is RigState.PLAYING:
                try:
                    self._stop(emergency=False)
                finally:
                    self._state = RigState.FAULT
                    self._alarms.append("stream interrupted")
            raise
        else:
            self._state = RigState.ARMED

    def play(
        self,
        drive: TimeHistory,
        *,
        block_size: int | None = None,
        progress: Callable[[int, int], None] | None = None,
    ) -> TimeHistory:
        """Play a whole drive file and return the response as a :class:`TimeHistory`.

        The drive must start and end at (or fade to) home within the envelope; it is
        validated completely before the first sample is sent. ``progress(done, total)``
        is called after each block (samples).
        """
        from shakerlab.signals import TimeHistory

        setpoints = self.validate_drive(drive)
        self._require(RigState.ARMED, action="play")
        n = setpoints.shape[0]
        if block_size is None:
            block_size = n if progress is None else max(1, int(self.rig.sample_rate))
        size = int(block_size)
        if size <= 0:
            raise RigInterfaceError("block_size must be positive")
        out = []
        for block in self.stream(setpoints[i:i + size] for i in range(0, n, size)):
            out.append(block)
            if progress is not None:
                progress(sum(len(b) for b in out), n)
        return TimeHistory(np.vstack(out), self.rig.sample_rate, self.response_channels())


class RigWrapper(RigInterface):
    """A rig interface in front of another one, ``inner`` (the safety supervisor, the
    workflow's progress report): the rig, the name, the watchdog, the setpoint grid and
    the response channels are the inner backend's, and backend-specific attributes
    (``simulator``, ``bus_load()``, ...) stay reachable through the wrapper. A subclass
    says what it adds around the primitives.
    """

    def __init__(self, inner: RigInterface) -> None:
        super().__init__(inner.rig)
        self.inner = inner
        self.name = inner.name

    def __getattr__(self, item: str) -> Any:
        if item.startswith("_") or item == "inner":
            raise AttributeError(item)
        return getattr(self.inner, item)

    @property
    def watchdog_timeout(self) -> float | None:
        return self.inner.watchdog_timeout

    @property
    def setpoint_step(self) -> float | FloatArray | None:
        return self.inner.setpoint_step

    def response_channels(self) -> list[Channel]:
        return self.inner.response_channels()
