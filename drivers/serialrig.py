"""The ``serial`` backend: setpoints and accelerometers both through the serial DAQ.

For rigs whose controllers take analog setpoints (the thesis' PLC, ch. 7.1.1 / 7.1.3):
the DAQ plays the six leg setpoints from its FIFO on its own sample clock and samples
the accelerometers on the same clock; each DATA frame names the FIFO row it played, so
response sample k is exactly the one of setpoint k. Protocol: :mod:`.daq`.

Host side:

* a writer keeps ``buffer_ahead`` s of setpoints in the device FIFO (a thread when paced;
  the stream itself in lockstep); stalls of the application shorter than that never
  reach the rig;
* the writer also sends a keepalive every 10 ms; the DAQ's host watchdog
  (``watchdog``, default 40 ms) ramps the outputs home when nothing arrives -- so when
  the host process stops, the rig goes home within 50 ms without waiting for the FIFO
  to run dry;
* an underrun (the FIFO ran empty while streaming) is a ramp home on the device and a
  :class:`~shakerlab.drivers.errors.RigFaultError` here; never a silent gap;
* abort = DAQ STOP (device ramp home), e-stop = DAQ ESTOP (the same, latched).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from shakerlab.drivers.base import RigInterface
from shakerlab.drivers.daq import NO_INDEX, Clock, DaqClient, Event, Status
from shakerlab.drivers.errors import (
    EmergencyStopError,
    RigFaultError,
    RigInterfaceError,
    RigTimeoutError,
)
from shakerlab.drivers.streaming import (
    JitterStats,
    realtime_priority,
    realtime_session,
    thread_boost,
)
from shakerlab.drivers.virtual import LOCKSTEP, PACED, check_clock

if TYPE_CHECKING:
    from shakerlab.rig import Rig

FloatArray = NDArray[np.float64]


class SerialRig(RigInterface):
    """Setpoints out of and accelerometers into one serial DAQ.

    Args:
        rig: rig definition (``hardware.daq_port`` / ``daq_baudrate`` are the defaults).
        daq_port: device path or pyserial URL.
        virtual, clock, payload, seed: as for :class:`~shakerlab.drivers.canbus.CanRig`.
        buffer_ahead: s of setpoints kept in the DAQ's FIFO.
        watchdog: s of host silence after which the DAQ ramps home (<= 0.05).
        daq_error_limit: corrupt + lost + duplicated frames tolerated per stream.
    """

    name = "serial"

    def __init__(self, rig: Rig, *, daq_port: str | None = None, daq_baudrate: int | None = None,
                 virtual: bool = False, clock: str = LOCKSTEP, payload: str | None = None, seed: int = 0,
                 buffer_ahead: float = 0.25, watchdog: float = 0.04, daq_error_limit: int = 10,
                 window: int = 256, settle_timeout: float = 10.0) -> None:
        super().__init__(rig)
        self.virtual = bool(virtual)
        self.clock = check_clock(clock) if self.virtual else PACED
        self.payload = payload
        self.seed = int(seed)
        self.daq_port = daq_port if daq_port is not None else rig.hardware.daq_port
        self.daq_baudrate = int(daq_baudrate or rig.hardware.daq_baudrate)
        self.buffer_ahead = float(buffer_ahead)
        self.watchdog = float(watchdog)
        if not 0 < self.watchdog <= 0.05:
            raise RigInterfaceError("watchdog must be in (0, 0.05] s")
        self.daq_error_limit = int(daq_error_limit)
        self.window = max(8, int(window))
        self.settle_timeout = float(settle_timeout)
        self.fs = float(rig.sample_rate)
        self.daq: DaqClient | None = None
        self.physics: Any = None
        self.virtual_daq: Any = None
        self._cap = 1 << 17
        n = len(rig.response_names)
        self._resp = np.zeros((self._cap, n))
        self._have = np.zeros(self._cap, dtype=bool)
        self._played = -1                    # highest FIFO row index reported played
        self._cond = threading.Condition()
        self._in_lsb = np.ones(n)
        self._out_lsb = np.ones(6)
        self._sent = 0                       # rows sent to the device since START
        self._queue: deque[NDArray[np.int64]] = deque()
        self._qlock = threading.Lock()
        self._gate = True
        self._end_pending = False
        self._writer: threading.Thread | None = None
        self._writer_stop = threading.Event()
        self._writer_frozen = False
        self._writer_error: BaseException | None = None
        self._estop = threading.Event()
        self._last_status = 0
        self._stream_health: dict[str, Any] = {}
        self.jitter = JitterStats()
        self._last_ts: int | None = None

    @property
    def watchdog_timeout(self) -> float | None:
        return self.watchdog

    # ============================================================ open / close
    def _open(self) -> None:
        try:
            if self.virtual:
                from shakerlab.drivers.virtual_daq import start_virtual_daq

                self.physics, self.virtual_daq = start_virtual_daq(
                    self.rig, payload=self.payload, seed=self.seed, clock=self.clock, outputs=True)
                port = self.virtual_daq.port
            else:
                port = self.daq_port
            self.daq = DaqClient(port, self.daq_baudrate)
            info = self.daq.read_info()
            n = len(self.rig.response_names)
            where = f"DAQ on {self.daq.transport.port}"
            if info.n_in != n:
                raise RigInterfaceError(f"{where}: {info.n_in} input channels, the rig has {n} response channels")
            if info.n_out != 6:
                raise RigInterfaceError(f"{where}: {info.n_out} output channels, the serial configuration needs 6")
            if abs(info.sample_rate - self.fs) > 1e-9 * self.fs:
                raise RigInterfaceError(f"{where}: samples at {info.sample_rate:g} Hz, the rig at {self.fs:g} Hz")
            need = int(round(self.buffer_ahead * self.fs)) + self.window
            if info.fifo_capacity < need:
                raise RigInterfaceError(f"{where}: FIFO of {info.fifo_capacity} samples is smaller than "
                                        f"buffer_ahead + window ({need})")
            self._in_lsb = info.in_lsb.astype(float)
            self._out_lsb = info.out_lsb.astype(float)
            env = self.rig.envelope
            self.daq.set_ramp(0.5 * float(np.min(env.max_velocity)), 0.5 * env.max_acceleration)
            self.daq.on_data = self._on_data
        except BaseException:
            self._close()
            raise

    def _close(self) -> None:
        self._stop_writer()
        if self.daq is not None:
            try:
                self.daq.halt()
            except Exception:  # noqa: BLE001 - closing must not raise
                pass
            self.daq.close()
            self.daq = None
        if self.virtual_daq is not None:
            self.virtual_daq.stop()
            self.virtual_daq = None

    # ============================================================ data
    def _on_data(self, seq: int, ts: int, status: int, fifo: int, index: int, ins: Any, outs: Any) -> None:
        self._last_status = status
        if self._last_ts is not None and self.clock == PACED:
            self.jitter.add(abs((ts - self._last_ts) * 1e-6 - 1.0 / self.fs), 1.0 / self.fs)
        self._last_ts = ts
        if index != NO_INDEX:
            i = index % self._cap
            self._resp[i] = ins * self._in_lsb
            self._have[i] = True
        with self._cond:
            if index != NO_INDEX:
                self._played = max(self._played, index)
            self._cond.notify_all()

    def _encode(self, rows: FloatArray) -> NDArray[np.int64]:
        return np.clip(np.rint(np.asarray(rows, dtype=float) / self._out_lsb), -32768, 32767).astype(np.int64)

    # ============================================================ writer
    def _send_rows(self, counts: NDArray[np.int64]) -> None:
        assert self.daq is not None
        self.daq.send_setpoints(self._sent, counts)
        self._sent += counts.shape[0]

    def _writer_loop(self) -> None:
        realtime_priority()
        target = int(round(self.buffer_ahead * self.fs))
        last_tx = time.monotonic()
        try:
            while not self._writer_stop.is_set():
                if self._writer_frozen:
                    time.sleep(0.005)
                    continue
                sent_any = False
                end_now = False
                with self._qlock:
                    if self._gate and self._queue:
                        in_device = self._sent - (self._played + 1)
                        k = min(target - in_device, len(self._queue))
                        if k > 0:
                            rows = np.array([self._queue.popleft() for _ in range(k)])
                            self._send_rows(rows)
                            sent_any = True
                    if self._gate and not self._queue and self._end_pending:
                        self._end_pending = False
                        end_now = True
                if end_now:
                    # after the last SETPOINTS frame, so the FIFO may run empty without an underrun
                    assert self.daq is not None
                    self.daq.end_of_stream()
                    sent_any = True
                now = time.monotonic()
                if sent_any:
                    last_tx = now
                elif now - last_tx > 0.01:
                    assert self.daq is not None
                    self.daq.keepalive()
                    last_tx = now
                time.sleep(0.002)
        except BaseException as exc:  # noqa: BLE001 - reported to the stream
            self._writer_error = exc

    def _start_writer(self) -> None:
        if self._writer is None:
            realtime_session(True)
            self._writer_stop.clear()
            self._writer = threading.Thread(target=self._writer_loop, name="shakerlab-daq-writer", daemon=True)
            self._writer.start()

    def _stop_writer(self) -> None:
        self._writer_stop.set()
        if self._writer is not None:
            self._writer.join(timeout=2.0)
            realtime_session(False)
        self._writer = None

    def freeze_host(self) -> None:
        """Test hook: the host stops sending anything (a hung process)."""
        self._writer_frozen = True

    # ============================================================ arm / disarm / stop
    def _arm(self) -> None:
        assert self.daq is not None
        self._estop.clear()
        self._have[:] = False
        self._played = -1
        self._sent = 0
        self._last_ts = None
        self._writer_frozen = False
        self._writer_error = None
        with self._qlock:
            self._queue.clear()
        self.daq.start(Clock.INTERNAL, outputs=True, watchdog=self.watchdog if self.clock == PACED else 0.0)
        if self.clock == PACED:
            self._start_writer()

    def _disarm(self) -> None:
        try:
            if self.daq is not None and not self._estop.is_set():
                n_ev = len(self.daq.events)
                self.daq.stop()
                self._wait_ramp(n_ev, "disarming")
        finally:
            self._stop_writer()
            if self.daq is not None:
                self.daq.halt_on_the_way_out()
            self._estop.clear()

    def _wait_ramp(self, events_before: int, when: str) -> None:
        """Wait for the DAQ's RAMP_DONE event after the command that started the ramp."""
        assert self.daq is not None
        daq = self.daq
        end = time.monotonic() + self.settle_timeout
        while not any(code == Event.RAMP_DONE for code, _ in daq.events[events_before:]):
            daq.check()
            if time.monotonic() > end:
                raise RigTimeoutError(f"{when}: DAQ outputs still ramping home after {self.settle_timeout:g} s")
            with self._cond:
                self._cond.wait(0.005)

    def _stop(self, emergency: bool) -> None:
        with self._qlock:
            self._queue.clear()
        if self.daq is None:
            return
        n_ev = len(self.daq.events)
        if emergency:
            self._estop.set()
            self.daq.estop()
        else:
            self.daq.stop()
        self._wait_ramp(n_ev, "stopping")

    # ============================================================ checks
    def _check(self) -> None:
        daq = self.daq
        assert daq is not None
        daq.check()
        if self._writer_error is not None:
            raise RigInterfaceError(f"DAQ writer failed: {self._writer_error}")
        if self._estop.is_set():
            raise EmergencyStopError("emergency stop: DAQ outputs ramped home")
        st = self._last_status
        if st & Status.UNDERRUN:
            raise RigFaultError(f"setpoint underrun on the DAQ at row {self._played + 1}: the host did not keep "
                                f"{self.buffer_ahead:g} s ahead; rig ramped home")
        if st & Status.WATCHDOG:
            raise RigTimeoutError(f"DAQ host watchdog: nothing from the host for {self.watchdog:g} s; rig ramped home")
        bad = daq.bad_frames() - self._stream_health.get("daq_bad_at_start", 0)
        if bad > self.daq_error_limit:
            s = daq.stats()
            raise RigFaultError(
                f"DAQ on {daq.transport.port}: {bad} bad frames this stream (corrupt {s['corrupt_frames']}, "
                f"lost {s['lost_samples']}, duplicated {s['duplicate_frames']}) > limit {self.daq_error_limit}")

    # ============================================================ streaming
    def _collect(self, first: int, n: int) -> FloatArray:
        idx = np.arange(first, first + n) % self._cap
        have = self._have[idx]
        out = self._resp[idx].copy()
        if not have.all():
            missing = np.flatnonzero(~have)
            good = np.flatnonzero(have)
            if good.size == 0:
                raise RigFaultError(f"DAQ delivered no frame for setpoint rows {first}..{first + n - 1}")
            self._stream_health["interpolated_samples"] = self._stream_health.get("interpolated_samples", 0) + \
                int(missing.size)
            for j in range(out.shape[1]):
                out[missing, j] = np.interp(missing, good, out[good, j])
        self._have[idx] = False
        return out

    def _wait_played(self, row: int, timeout: float = 5.0) -> None:
        end = time.monotonic() + timeout
        with self._cond:
            while self._played < row:
                self._cond.release()
                try:
                    self._check()
                finally:
                    self._cond.acquire()
                left = end - time.monotonic()
                if left <= 0:
                    raise RigTimeoutError(f"DAQ: setpoint row {row} not played within {timeout:g} s "
                                          f"(last {self._played})")
                self._cond.wait(min(left, 0.01))

    def _stream_blocks(self, blocks: Iterator[FloatArray]) -> Iterator[FloatArray]:
        assert self.daq is not None
        self._stream_health = {"daq_bad_at_start": self.daq.bad_frames(), "interpolated_samples": 0}
        t0 = time.monotonic()
        if self.clock == LOCKSTEP:
            yield from self._stream_lockstep(blocks)
            self.daq.end_of_stream()
        else:
            with thread_boost():
                yield from self._stream_paced(blocks)
        self._stream_health["duration"] = time.monotonic() - t0

    def _stream_lockstep(self, blocks: Iterator[FloatArray]) -> Iterator[FloatArray]:
        for block in blocks:
            self._check()
            counts = self._encode(block)
            first = self._sent
            for i in range(0, counts.shape[0], self.window):
                self._send_rows(counts[i:i + self.window])
                self._wait_played(self._sent - 1 - self.window // 2 if i + self.window < counts.shape[0]
                                  else self._sent - 1)
            self._check()
            yield self._collect(first, counts.shape[0])

    def _stream_paced(self, blocks: Iterator[FloatArray]) -> Iterator[FloatArray]:
        prefill = int(round(self.buffer_ahead * self.fs))
        pending: list[tuple[int, int]] = []
        it = iter(blocks)
        exhausted = False
        with self._qlock:
            self._queue.clear()
            self._gate = False
            self._end_pending = False
        base = self._sent
        pushed = 0

        def fill() -> None:
            nonlocal exhausted, pushed
            while not exhausted and pushed - (self._played + 1 - base) < max(prefill, 1) * 2:
                try:
                    block = next(it)
                except StopIteration:
                    exhausted = True
                    with self._qlock:
                        self._gate = True
                        self._end_pending = True
                    return
                counts = self._encode(block)
                with self._qlock:
                    self._queue.extend(counts)
                    if len(self._queue) >= prefill:
                        self._gate = True
                pending.append((base + pushed, counts.shape[0]))
                pushed += counts.shape[0]

        fill()
        while pending:
            first, n = pending[0]
            while self._played < first + n - 1:
                self._check()
                fill()
                with self._cond:
                    self._cond.wait(0.005)
            self._check()
            pending.pop(0)
            yield self._collect(first, n)
            fill()

    def _exchange(self, setpoints: FloatArray) -> FloatArray:
        return np.vstack(list(self._stream_blocks(iter([setpoints]))))

    # ============================================================ status
    def _leg_positions(self) -> FloatArray:
        if self.physics is not None:
            return self.physics.leg_positions
        return np.full(6, np.nan)

    def _health(self) -> dict[str, Any]:
        h: dict[str, Any] = {"clock": self.clock, "virtual": self.virtual, "rows_sent": self._sent,
                             "rows_played": self._played + 1, "status": f"0x{self._last_status:04X}",
                             "stream": dict(self._stream_health)}
        if self.daq is not None:
            h["daq"] = self.daq.stats()
        if self.clock == PACED:
            h["device_clock_jitter"] = self.jitter.summary()
        return h
