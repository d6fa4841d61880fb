"""Buffer-ahead cyclic transmission: the host's cycle clock between the application and the bus.

The application (TWR, a server client, a file player) pushes setpoint rows into a
queue; a :class:`CycleTransmitter` takes exactly one row per cycle and hands it to the
bus. Paced, the transmitter is its own thread on absolute deadlines, so the
application's scheduling jitter (GC pauses, file I/O, numpy work) is absorbed by the
queue and only the transmitter's own lateness reaches the rig; that lateness is
measured (:class:`JitterStats`). A transmitter held up for more than :data:`CATCH_UP`
periods does not burst the cycles it missed: the valves hold the last setpoint for the
lost time and the rows resume one per period (a burst would move the legs through that
many setpoints at once). Lockstep, the caller drives :meth:`CycleTransmitter.step`.

What is sent each cycle, in order of precedence:

1. a ramp home, if one is running (abort, or after an underrun);
2. the next queued row, once the stream's prefill is reached (``buffer_ahead``);
3. if the stream is live and the queue is empty: an **underrun** -- the transmitter
   records where, stops taking rows and ramps home from the last setpoint and its
   velocity (:func:`~shakerlab.drivers.ramps.ramp_home`); never a silent gap;
4. otherwise the last setpoint again (hold).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shakerlab.drivers.ramps import ramp_home

FloatArray = NDArray[np.float64]

#: periods a paced transmitter may fall behind and still catch up by sending at once; later
#: than that it holds the last setpoint for the lost time and resumes one row per period
CATCH_UP = 2

#: shape of the host's ramps home (abort, underrun): brake hard, return gently, >= 0.5 s
RAMP_SHAPE = {"brake_fraction": 0.9, "return_fraction": 0.25, "min_duration": 0.5}

#: s, the thread switch interval while a paced transmitter runs: below CPython's 5 ms (a
#: busy thread delays a real-time one at most this long) but not so short that the
#: real-time threads waiting for the GIL convoy: at 0.5 ms each waiter wakes every 0.5 ms
#: to force a switch, and on a loaded 2-core machine the one-process virtual CAN rig
#: then sustained 300-550 of its 800 cycles/s (its devices fell seconds behind the host);
#: at 2 ms, 660-800 (the same machine, interleaved runs)
SWITCH_INTERVAL = 0.002
_switch_users = 0
_switch_saved = 0.005
_switch_lock = threading.Lock()


def realtime_priority(priority: int = 10) -> bool:
    """Put the calling thread under SCHED_FIFO at ``priority`` if the OS permits; True if it did.

    Only for threads that sleep between cycles (a SCHED_FIFO thread that spins would
    starve the machine).
    """
    import os

    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError):
        return False
    return True


def _lower_switch_interval(delta: int) -> None:
    """Reference-counted real-time tuning of the interpreter while paced threads run.

    * ``sys.setswitchinterval`` lowered to :data:`SWITCH_INTERVAL`: with CPython's default
      5 ms a busy thread keeps a real-time thread waiting for the GIL up to 5 ms;
    * ``gc.freeze()`` after one full collection: every object alive then (modules, the
      simulator, the protocol stacks) leaves the garbage collector's generations, so an
      oldest-generation collection during the stream scans only new objects. Unfrozen, it
      scans them all and stops every thread for 40-60 ms -- longer than the valves'
      setpoint deadline.
    """
    import gc
    import sys

    global _switch_users, _switch_saved
    with _switch_lock:
        if delta > 0:
            if _switch_users == 0:
                _switch_saved = sys.getswitchinterval()
                sys.setswitchinterval(min(_switch_saved, SWITCH_INTERVAL))
                gc.collect()
                gc.freeze()
            _switch_users += 1
        elif _switch_users > 0:
            _switch_users -= 1
            if _switch_users == 0:
                sys.setswitchinterval(_switch_saved)
                gc.unfreeze()


class thread_boost:
    """Context manager: the calling thread at a lower nice value (-10) while inside, if permitted.

    The paced streams' own thread (the application's) holds the GIL whenever it runs; if
    the OS preempts it while other processes load the machine, every real-time thread of
    the process waits for it. A CFS boost (not SCHED_FIFO: the application's own
    computation runs in this thread too) shortens those waits.
    """

    def __init__(self, nice: int = -10) -> None:
        self.nice = nice
        self._saved: int | None = None

    def __enter__(self) -> thread_boost:
        import os
        import threading

        tid = threading.get_native_id()
        try:
            self._saved = os.getpriority(os.PRIO_PROCESS, tid)
            os.setpriority(os.PRIO_PROCESS, tid, min(self._saved, self.nice))
        except (AttributeError, OSError):
            self._saved = None
        return self

    def __exit__(self, *exc: object) -> None:
        import os
        import threading

        if self._saved is not None:
            try:
                os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), self._saved)
            except OSError:
                pass


def realtime_session(enter: bool) -> None:
    """Enter (True) or leave (False) the real-time tuning of :func:`_lower_switch_interval`."""
    _lower_switch_interval(+1 if enter else -1)


class JitterStats:
    """Lateness of cycles against their deadlines (s), kept in a bounded ring."""

    def __init__(self, capacity: int = 1 << 20) -> None:
        self._buf = np.zeros(capacity)
        self._n = 0
        self.late = 0          #: cycles sent more than one period after their deadline

    def reset(self) -> None:
        self._n = 0
        self.late = 0

    def add(self, lateness: float, period: float) -> None:
        self._buf[self._n % self._buf.size] = lateness
        self._n += 1
        if lateness > period:
            self.late += 1

    @property
    def count(self) -> int:
        return self._n

    def summary(self) -> dict[str, float]:
        """Lateness statistics in microseconds (mean, p50, p99, p99.9, max) and late cycles."""
        n = min(self._n, self._buf.size)
        if n == 0:
            return {"cycles": 0}
        x = self._buf[:n] * 1e6
        return {"cycles": self._n, "mean_us": float(x.mean()), "p50_us": float(np.percentile(x, 50)),
                "p99_us": float(np.percentile(x, 99)), "p999_us": float(np.percentile(x, 99.9)),
                "max_us": float(x.max()), "late_cycles": self.late}


@dataclass
class Underrun:
    cycle: int             #: cycle in which the queue was found empty
    row: int               #: stream rows played before it


class CycleTransmitter:
    """One setpoint row per cycle from a queue, with prefill, underrun ramp and abort ramp.

    Args:
        send: ``send(cycle, row)`` puts one ``(6,)`` row (m) on the wire for cycle ``cycle``.
        sample_rate: cycles per second.
        max_velocity, max_acceleration: limits of the ramps home (m/s, m/s^2).
    """

    def __init__(self, send: Callable[[int, FloatArray], None], *, sample_rate: float,
                 max_velocity: float | FloatArray, max_acceleration: float) -> None:
        self._send = send
        self.sample_rate = float(sample_rate)
        self.period = 1.0 / self.sample_rate
        self._limits: dict[str, Any] = {"sample_rate": self.sample_rate, "max_velocity": max_velocity,
                                        "max_acceleration": max_acceleration, **RAMP_SHAPE}
        self.lock = threading.Lock()
        self.cycle = 0
        self.last = np.zeros(6)
        self.prev = np.zeros(6)
        self._queue: deque[FloatArray] = deque()
        self._ramp: deque[FloatArray] = deque()
        self.streaming = False
        self._gate_open = True
        self._prefill = 0
        self._end = False
        self.rows_played = 0
        self.first_cycle: int | None = None
        self.underrun: Underrun | None = None
        self.underruns = 0
        self.jitter = JitterStats()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._frozen = False
        self.realtime = False           #: the paced thread got SCHED_FIFO priority
        self.worst_lateness = 0.0       #: s, and when (time.monotonic()) it happened
        self.worst_at = 0.0
        self.error: BaseException | None = None

    # -------------------------------------------------------------- stream control
    def begin_stream(self, prefill: int = 0) -> None:
        with self.lock:
            self._queue.clear()
            self.streaming = True
            self._end = False
            self._prefill = int(prefill)
            self._gate_open = self._prefill <= 0
            self.rows_played = 0
            self.first_cycle = None
            self.underrun = None

    def push(self, rows: FloatArray) -> None:
        with self.lock:
            if not self.streaming:
                return
            self._queue.extend(np.asarray(rows, dtype=float))
            if not self._gate_open and len(self._queue) >= self._prefill:
                self._gate_open = True

    def end_stream(self) -> None:
        with self.lock:
            self._end = True
            self._gate_open = True

    @property
    def queued(self) -> int:
        return len(self._queue)

    @property
    def busy(self) -> bool:
        """A ramp is running or stream rows are still queued."""
        with self.lock:
            return bool(self._ramp) or (self.streaming and bool(self._queue))

    def abort(self) -> None:
        """Drop the queue and ramp home from the last setpoint (no-op if already at rest at home)."""
        with self.lock:
            self._queue.clear()
            self.streaming = False
            self._start_ramp()

    def hold_home(self) -> None:
        """Forget the last setpoint: from now on hold home (after the valves took themselves home)."""
        with self.lock:
            self._queue.clear()
            self._ramp.clear()
            self.streaming = False
            self.last = np.zeros(6)
            self.prev = np.zeros(6)

    def _start_ramp(self) -> None:
        vel = (self.last - self.prev) * self.sample_rate
        self._ramp = deque(ramp_home(self.last, vel, **self._limits))

    # -------------------------------------------------------------- one cycle
    def step(self) -> int:
        """Select this cycle's row and send it; returns the cycle index."""
        with self.lock:
            if self._ramp:
                row = self._ramp.popleft()
            elif self.streaming and self._gate_open and self._queue:
                row = self._queue.popleft()
                if self.first_cycle is None:
                    self.first_cycle = self.cycle
                self.rows_played += 1
            elif self.streaming and self._gate_open and not self._end:
                self.underrun = Underrun(self.cycle, self.rows_played)
                self.underruns += 1
                self.streaming = False
                self._start_ramp()
                row = self._ramp.popleft() if self._ramp else self.last
            else:
                if self.streaming and self._end and not self._queue:
                    self.streaming = False
                row = self.last
            self.prev = self.last
            self.last = np.asarray(row, dtype=float)
            c = self.cycle
            self.cycle += 1
        self._send(c, self.last)
        return c

    # -------------------------------------------------------------- paced thread
    def start(self) -> None:
        """Run :meth:`step` on absolute deadlines in a thread (paced operation).

        While it runs, the interpreter is tuned for it (:func:`realtime_session`: thread
        switch interval, garbage-collector freeze), restored by :meth:`stop`.
        """
        if self._thread is not None:
            return
        self._stop.clear()
        _lower_switch_interval(+1)
        self._thread = threading.Thread(target=self._run, name="shakerlab-cycle-transmitter", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            _lower_switch_interval(-1)
        self._thread = None

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def freeze(self) -> None:
        """Test hook: the host stops sending without any cleanup (a hung process)."""
        self._frozen = True

    def unfreeze(self) -> None:
        """Test hook: the hung host comes back (its deadlines restart from now)."""
        self._frozen = False

    def _run(self) -> None:
        self.realtime = realtime_priority()
        period = self.period
        deadline = time.perf_counter() + period
        try:
            while not self._stop.is_set():
                now = time.perf_counter()
                if now < deadline:
                    # sleep, never spin: a spinning thread holds the GIL from every other one
                    time.sleep(deadline - now)
                    continue
                if self._frozen:
                    self._stop.wait(0.01)
                    deadline = time.perf_counter() + period
                    continue
                sent_at = time.perf_counter()
                self.step()
                late = sent_at - deadline
                self.jitter.add(late, period)
                if late > self.worst_lateness:
                    self.worst_lateness, self.worst_at = late, time.monotonic()
                deadline += period
                if sent_at - deadline > CATCH_UP * period:
                    # late by more than the catch-up allowance (the process was held up):
                    # resynchronise instead of bursting the missed cycles -- a burst of SYNCs
                    # makes the valves take that many setpoints at once, a jump of the legs
                    # at many times the drive's velocity
                    deadline = time.perf_counter() + period
        except BaseException as exc:  # noqa: BLE001 - reported to the stream thread
            self.error = exc
