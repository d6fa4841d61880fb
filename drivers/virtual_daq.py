"""A virtual serial DAQ on a pseudo-terminal, on the shared
:class:`~shakerlab.drivers.virtual.VirtualPhysics` (the clocks and the sampling
convention: :mod:`shakerlab.drivers.virtual`).

The host's :mod:`.serialrig` backend talks to it through pyserial on the pty's slave path,
exactly as to the hardware; in the ``can`` configuration the valve network samples it on
each SYNC.
"""

from __future__ import annotations

import os
import select
import struct
import threading
import time
import tty
from collections import deque
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from shakerlab.drivers import cia408 as c4
from shakerlab.drivers import daq as dq
from shakerlab.drivers.ramps import ramp_home
from shakerlab.drivers.streaming import RAMP_SHAPE
from shakerlab.drivers.virtual import (
    DAQ_EXTRA_BITS,
    LOCKSTEP,
    PACED,
    SETTLE_TIME,
    FloatArray,
    VirtualPhysics,
    adc_lsb,
    check_clock,
    run_paced,
)
from shakerlab.units import STANDARD_GRAVITY

if TYPE_CHECKING:
    from shakerlab.rig import Rig


class VirtualDaq:
    """A virtual serial DAQ on a pseudo-terminal (``port`` is the slave's path for pyserial).

    Inputs: the rig's response channels from the physics. Outputs (``outputs=True``, the
    ``serial`` configuration): six leg setpoints played from a FIFO on the device clock
    into the physics. Clock: internal (its own sample clock, lockstep or paced) or
    external (:meth:`trigger`, called by the valve network on each SYNC).

    Fault injection: ``corrupt`` / ``drop`` / ``duplicate`` are sets of DATA sequence
    numbers to damage (one byte flipped), omit or send twice; ``stall`` stops the device
    from reading the host (its FIFO then runs dry).
    """

    def __init__(self, rig: Rig, physics: VirtualPhysics, *, clock: str = LOCKSTEP, outputs: bool = False,
                 fifo_capacity: int = 8192) -> None:
        self.rig = rig
        self.physics = physics
        self.clock = check_clock(clock)
        self.outputs = outputs
        self.fifo_capacity = fifo_capacity
        self.codec = c4.PositionCodec.for_rig(rig)
        lsb = adc_lsb(rig) / 2.0**DAQ_EXTRA_BITS
        scale = np.array([1.0 if c.unit != "g" else 1.0 / STANDARD_GRAVITY for c in rig.response_channels])
        self.in_lsb = lsb * scale
        self.info = dq.DaqInfo(physics.n_response, 6 if outputs else 0, fifo_capacity, physics.sample_rate,
                               self.in_lsb, np.full(6 if outputs else 0, self.codec.lsb))
        self.corrupt: set[int] = set()
        self.drop: set[int] = set()
        self.duplicate: set[int] = set()
        self.stall = False
        self.running = False
        self.clock_source = dq.Clock.INTERNAL
        self.seq = 0
        self.t0 = 0.0
        self.status = 0
        self.fifo: deque[NDArray[np.int64]] = deque()
        self.next_setpoint = 0
        self.out_counts = np.zeros(6, dtype=np.int64)
        self.out_prev = np.zeros(6)
        self.out_index = 0xFFFFFFFF
        self.streaming = False
        self.end_of_stream = False
        self.ramp: deque[FloatArray] = deque()
        self.ramp_vmax = 0.2
        self.ramp_amax = 10.0
        self.events = 0
        self.watchdog = 0.0
        self.last_host_frame = 0.0
        self.watchdog_time: float | None = None
        self.watchdog_silence: float | None = None    #: s of host silence when the watchdog acted
        self.parser = dq.FrameParser()
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.port = os.ttyname(self._slave)
        self._write_lock = threading.Lock()
        self._stop = threading.Event()
        self._reader = threading.Thread(target=self._read_loop, name="shakerlab-virtual-daq", daemon=True)
        self._clock_thread: threading.Thread | None = None

    def start(self) -> VirtualDaq:
        self._reader.start()
        if self.clock == PACED and self.outputs:
            self._clock_thread = threading.Thread(target=self._paced_loop, name="shakerlab-virtual-daq-clock",
                                                  daemon=True)
            self._clock_thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._reader.join(timeout=2.0)
        if self._clock_thread is not None:
            self._clock_thread.join(timeout=2.0)
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass

    # -------------------------------------------------------------- host -> device
    def _read_loop(self) -> None:
        if self.clock == PACED:
            from shakerlab.drivers.streaming import realtime_priority

            realtime_priority(20)
        while not self._stop.is_set():
            if self.stall:
                time.sleep(0.001)
                continue
            try:
                r, _, _ = select.select([self._master], [], [], 0.01)
            except (OSError, ValueError):
                return
            if not r:
                continue
            try:
                data = os.read(self._master, 65536)
            except OSError:
                return
            with self.physics.lock:
                for frame in self.parser.feed(data):
                    self._handle(frame)
                if self.clock == LOCKSTEP and self.outputs:
                    while self.running and self.clock_source == dq.Clock.INTERNAL and (self.fifo or self.ramp):
                        self._internal_tick()

    def _write(self, data: bytes) -> None:
        with self._write_lock:
            view = memoryview(data)
            while view:
                try:
                    n = os.write(self._master, view)
                except BlockingIOError:
                    time.sleep(0.0005)
                    continue
                except OSError:
                    return
                view = view[n:]

    def _reply(self, cid: int, op: int, result: int, data: bytes = b"") -> None:
        self._write(dq.encode_frame(dq.FrameType.REPLY, cid, self._timestamp(), bytes([op, result]) + data))

    def _event(self, code: int) -> None:
        self.events += 1
        self._write(dq.encode_frame(dq.FrameType.EVENT, self.events, self._timestamp(),
                                    struct.pack("<HI", code, self.seq)))

    def _handle(self, frame: dq.Frame) -> None:
        self.last_host_frame = self.physics.time
        if frame.type == dq.FrameType.SETPOINTS:
            self._on_setpoints(frame)
            return
        if frame.type != dq.FrameType.COMMAND or not frame.payload:
            return
        op, args, cid = frame.payload[0], frame.payload[1:], frame.seq
        if op == dq.Op.KEEPALIVE:
            return
        if op == dq.Op.INFO:
            self._reply(cid, op, dq.Result.OK, self.info.encode())
        elif op == dq.Op.START:
            if len(args) != 4 or args[0] not in (0, 1) or (args[1] and not self.outputs):
                self._reply(cid, op, dq.Result.BAD_ARGUMENT)
                return
            self.watchdog = struct.unpack_from("<H", args, 2)[0] / 1000.0
            self.clock_source = dq.Clock(args[0])
            self.running = True
            self.seq = 0
            self.t0 = time.monotonic()
            self._t0_samples = self.physics.samples
            self.fifo.clear()
            self.ramp.clear()
            self.next_setpoint = 0
            self.streaming = False
            self.end_of_stream = False
            self.status = dq.Status.RUNNING | (dq.Status.OUTPUTS if args[1] else 0) | (
                dq.Status.EXTERNAL_CLOCK if args[0] else 0)
            self._reply(cid, op, dq.Result.OK)
        elif op in (dq.Op.STOP, dq.Op.ESTOP):
            if self.outputs:
                self.fifo.clear()
                self._start_ramp()
                if op == dq.Op.ESTOP:
                    self.status |= dq.Status.ESTOP
            self.streaming = False
            self._reply(cid, op, dq.Result.OK)
        elif op == dq.Op.END_OF_STREAM:
            self.end_of_stream = True
            self._reply(cid, op, dq.Result.OK)
        elif op == dq.Op.SET_RAMP:
            if len(args) != 16:
                self._reply(cid, op, dq.Result.BAD_ARGUMENT)
                return
            vmax, amax = struct.unpack("<dd", args)
            if not (vmax > 0 and amax > 0):
                self._reply(cid, op, dq.Result.BAD_ARGUMENT)
                return
            self.ramp_vmax, self.ramp_amax = vmax, amax
            self._reply(cid, op, dq.Result.OK)
        elif op == dq.Op.HALT:
            self.running = False
            self.status &= ~dq.Status.RUNNING
            self._reply(cid, op, dq.Result.OK)
        else:
            self._reply(cid, op, dq.Result.BAD_COMMAND)

    def _on_setpoints(self, frame: dq.Frame) -> None:
        if not (self.running and self.outputs) or self.status & (dq.Status.UNDERRUN | dq.Status.ESTOP
                                                                  | dq.Status.WATCHDOG):
            return
        try:
            rows = dq.decode_setpoints(frame.payload, 6)
        except ValueError:
            return
        if frame.seq != self.next_setpoint:
            # a lost SETPOINTS frame: never play a gap -- ramp home as on an underrun
            self._event(dq.Event.SEQUENCE_ERROR)
            self._underrun()
            return
        if len(self.fifo) + rows.shape[0] > self.fifo_capacity:
            self._event(dq.Event.FIFO_OVERFLOW)
            self._underrun()
            return
        for r in rows:
            self.fifo.append(r.astype(np.int64))
        self.next_setpoint += rows.shape[0]
        self.streaming = True
        self.end_of_stream = False

    # -------------------------------------------------------------- device clock
    def _timestamp(self) -> int:
        if self.clock == LOCKSTEP:
            return int(round((self.physics.samples - getattr(self, "_t0_samples", 0)) * 1e6 / self.physics.sample_rate))
        return int((time.monotonic() - self.t0) * 1e6)

    def _start_ramp(self) -> None:
        cur = self.codec.decode(self.out_counts)
        vel = (cur - self.out_prev) * self.physics.sample_rate
        r = ramp_home(cur, vel, sample_rate=self.physics.sample_rate, max_velocity=self.ramp_vmax,
                      max_acceleration=self.ramp_amax, **RAMP_SHAPE)
        if r.shape[0]:
            # hold home for the settling time before reporting RAMP_DONE (legs lag their setpoints)
            r = np.vstack([r, np.zeros((int(round(SETTLE_TIME * self.physics.sample_rate)), 6))])
        self.ramp = deque(r)
        if self.ramp:
            self.status |= dq.Status.RAMPING
        else:
            self.status &= ~dq.Status.RAMPING
            self._event(dq.Event.RAMP_DONE)

    def _underrun(self) -> None:
        self.fifo.clear()
        self.streaming = False
        self.status |= dq.Status.UNDERRUN
        self._event(dq.Event.UNDERRUN)
        self._start_ramp()

    def _internal_tick(self) -> None:
        """One sample of the serial configuration: output a setpoint, sample the inputs."""
        if self.fifo:
            counts = self.fifo.popleft()
            self.out_index = self.next_setpoint - len(self.fifo) - 1
        elif self.ramp:
            counts = self.codec.encode(self.ramp.popleft())
            self.out_index = 0xFFFFFFFF
            if not self.ramp:
                self.status &= ~dq.Status.RAMPING
                self._event(dq.Event.RAMP_DONE)
        else:
            if self.streaming and not self.end_of_stream:
                self._underrun()
                counts = self.codec.encode(self.ramp.popleft()) if self.ramp else self.out_counts
            else:
                counts = self.out_counts
            self.out_index = 0xFFFFFFFF
        self.out_prev = self.codec.decode(self.out_counts)
        self.out_counts = np.asarray(counts, dtype=np.int64)
        self.physics.set_valves_active(True)
        resp = self.physics.step(self.codec.decode(self.out_counts))
        self._emit(resp, self.out_counts)

    def trigger(self, response: FloatArray) -> None:
        """External clock: sample ``response`` now (called on each SYNC)."""
        if self.running and self.clock_source == dq.Clock.EXTERNAL:
            self._emit(response, np.zeros(0, dtype=np.int64))

    def _emit(self, response: FloatArray, outputs: NDArray[np.int64]) -> None:
        seq = self.seq
        self.seq += 1
        ins = np.rint(np.asarray(response, dtype=float) / self.in_lsb).astype(np.int64)
        frame = dq.encode_data(seq, self._timestamp(), int(self.status), len(self.fifo), self.out_index,
                               ins, outputs)
        if seq in self.drop:
            return
        if seq in self.corrupt:
            b = bytearray(frame)
            b[len(b) // 2] ^= 0x5A
            frame = bytes(b)
        self._write(frame)
        if seq in self.duplicate:
            self._write(frame)

    def _paced_loop(self) -> None:
        run_paced(self._stop, self.physics, self._paced_tick)

    def _paced_tick(self) -> None:
        """One sample of the internal clock (``physics.lock`` held); the host watchdog first."""
        if not (self.running and self.clock_source == dq.Clock.INTERNAL):
            return
        if (self.watchdog > 0 and self.streaming and not self.status & dq.Status.WATCHDOG
                and self.physics.time - self.last_host_frame > self.watchdog):
            # rig time, as for the valves' deadlines
            self.watchdog_time = self.physics.time
            self.watchdog_silence = self.watchdog_time - self.last_host_frame
            self.status |= dq.Status.WATCHDOG
            self._event(dq.Event.WATCHDOG)
            self.fifo.clear()
            self.streaming = False
            self._start_ramp()
        self._internal_tick()


def start_virtual_daq(rig: Rig, *, payload: str | None, seed: int, clock: str,
                      outputs: bool) -> tuple[VirtualPhysics, VirtualDaq]:
    """The virtual rig a ``virtual=True`` backend opens: fresh physics at rest with its
    valves closed and a started :class:`VirtualDaq` on it (``outputs``: the DAQ plays the
    setpoints, the ``serial`` configuration; without, the valve network does, ``can``).
    The caller stops the DAQ when it closes."""
    physics = VirtualPhysics(rig, payload=payload, seed=seed)
    physics.reset()
    return physics, VirtualDaq(rig, physics, clock=clock, outputs=outputs).start()
