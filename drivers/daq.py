"""Serial DAQ: a documented binary framing (protocol) and a pyserial client (transport).

The DAQ is device-clocked: it samples its inputs (the accelerometers) on its own clock
or on an external trigger (the CAN SYNC in the ``can`` rig configuration), and, in the
``serial`` configuration, plays leg setpoints from an on-device FIFO on the same clock
(analog outputs into the rig's controllers), so host scheduling jitter never reaches
the rig: the host only has to keep the FIFO from running empty.

Frame (all fields little-endian)
--------------------------------
======  ====  =====================================================================
offset  size  field
======  ====  =====================================================================
0       2     sync word ``A5 5A``
2       1     frame type (:class:`FrameType`)
3       2     payload length L, bytes (at most :data:`MAX_PAYLOAD`)
5       4     sequence counter: DATA -> sample index since START; SETPOINTS -> index
              of the first row; COMMAND/REPLY -> command id (echoed); EVENT -> event
              count
9       8     device timestamp, microseconds since START (the device clock)
17      L     payload
17+L    2     CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF; ``binascii.crc_hqx``) of
              bytes 2 .. 17+L-1 (type through payload)
======  ====  =====================================================================

Payloads: DATA ``status u16, fifo level u16, setpoint index u32 (the FIFO row played at
this sample, 0xFFFFFFFF when holding or ramping), n_in x i32 input counts, n_out x i32
output counts`` (the outputs it applied at that sample); SETPOINTS ``k x n_out x i32``
(k rows, k <= :data:`MAX_ROWS_PER_FRAME`); COMMAND ``opcode u8, arguments``; REPLY
``opcode u8, result u8, data``; EVENT ``code u16, sample index u32``. Physical values are
``counts * lsb`` with the per-channel ``lsb`` the INFO reply declares.

Errors the parser detects: a CRC mismatch (*corrupt*, the parser re-synchronises on
the next sync word), junk between frames (*resync bytes*), and, for DATA, sequence
gaps (*lost* samples), repeated or backward sequence numbers (*duplicate*).
"""

from __future__ import annotations

import binascii
import enum
import struct
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shakerlab.drivers.errors import RigFaultError, RigInterfaceError, RigTimeoutError

SYNC = b"\xa5\x5a"
HEADER = struct.Struct("<2sBHIQ")   # sync, type, length, seq, timestamp
HEADER_SIZE = HEADER.size           # 17
CRC_SIZE = 2
MAX_PAYLOAD = 1024
MAX_ROWS_PER_FRAME = 8


class FrameType(enum.IntEnum):
    DATA = 0x01
    SETPOINTS = 0x02
    COMMAND = 0x03
    REPLY = 0x04
    EVENT = 0x05


class Op(enum.IntEnum):
    """COMMAND opcodes."""

    INFO = 0x01           #: reply: n_in u8, n_out u8, fifo capacity u32, rate f64, lsb f64 x (n_in + n_out)
    START = 0x02          #: args: clock u8 (0 internal, 1 external trigger), outputs u8 (0/1),
                          #: host watchdog u16 ms (0 off); sample and setpoint indices := 0
    STOP = 0x03           #: drop the FIFO, ramp the outputs home, keep sampling (holding home)
    ESTOP = 0x04          #: as STOP, latched (setpoints refused) until START
    END_OF_STREAM = 0x05  #: the FIFO may run empty now: hold the last setpoint, no underrun
    SET_RAMP = 0x06       #: args: max velocity f64, max acceleration f64 (output units/s, /s^2)
    HALT = 0x07           #: stop sampling at once (outputs hold)
    KEEPALIVE = 0x08      #: no reply; any frame from the host restarts the host watchdog


class Clock(enum.IntEnum):
    INTERNAL = 0
    EXTERNAL = 1


class Status(enum.IntFlag):
    """Bits of a DATA frame's status word."""

    RUNNING = 0x0001
    OUTPUTS = 0x0002        #: outputs follow the FIFO
    UNDERRUN = 0x0004       #: the FIFO ran empty while streaming (latched until START)
    RAMPING = 0x0008        #: outputs ramping home (stop, e-stop or underrun)
    EXTERNAL_CLOCK = 0x0010
    ESTOP = 0x0020
    OVERRANGE = 0x0040
    WATCHDOG = 0x0080       #: nothing from the host within the watchdog time: ramped home (latched)


class Event(enum.IntEnum):
    UNDERRUN = 0x0001
    RAMP_DONE = 0x0002
    FIFO_OVERFLOW = 0x0003
    WATCHDOG = 0x0004
    SEQUENCE_ERROR = 0x0005   #: a SETPOINTS frame did not continue the previous one (lost frame)


class Result(enum.IntEnum):
    OK = 0
    BAD_COMMAND = 1
    BAD_ARGUMENT = 2
    BAD_STATE = 3


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (check value of b"123456789" is 0x29B1)."""
    return binascii.crc_hqx(data, 0xFFFF)


@dataclass(frozen=True)
class Frame:
    type: int
    seq: int
    timestamp_us: int
    payload: bytes


def encode_frame(ftype: int, seq: int, timestamp_us: int, payload: bytes = b"") -> bytes:
    """The bytes of one frame."""
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    head = HEADER.pack(SYNC, int(ftype), len(payload), seq & 0xFFFFFFFF, timestamp_us & 0xFFFFFFFFFFFFFFFF)
    body = head[2:] + payload
    return head[:2] + body + struct.pack("<H", crc16(body))


DATA_HEAD = struct.Struct("<HHI")
NO_INDEX = 0xFFFFFFFF


def encode_data(seq: int, timestamp_us: int, status: int, fifo_level: int, setpoint_index: int,
                inputs: NDArray[np.int64] | Sequence[int],
                outputs: NDArray[np.int64] | Sequence[int] = ()) -> bytes:
    """A DATA frame (counts are clipped to int32 by the caller's range)."""
    vals = np.concatenate([np.asarray(inputs, dtype=np.int64), np.asarray(outputs, dtype=np.int64)])
    head = DATA_HEAD.pack(status & 0xFFFF, min(int(fifo_level), 0xFFFF), int(setpoint_index) & 0xFFFFFFFF)
    return encode_frame(FrameType.DATA, seq, timestamp_us, head + vals.astype("<i4").tobytes())


def decode_data(payload: bytes, n_in: int, n_out: int) -> tuple[int, int, int, NDArray[np.int32], NDArray[np.int32]]:
    """``(status, fifo level, setpoint index, input counts (n_in,), output counts (n_out,))``."""
    expect = DATA_HEAD.size + 4 * (n_in + n_out)
    if len(payload) != expect:
        raise ValueError(f"DATA payload has {len(payload)} bytes, expected {expect}")
    status, fifo, index = DATA_HEAD.unpack_from(payload)
    vals = np.frombuffer(payload, dtype="<i4", offset=DATA_HEAD.size)
    return status, fifo, index, vals[:n_in], vals[n_in:]


def encode_setpoints(first_index: int, rows: NDArray[np.int64]) -> list[bytes]:
    """SETPOINTS frames for ``(k, n_out)`` output counts starting at sample ``first_index``."""
    rows = np.asarray(rows, dtype="<i4")
    out = []
    for i in range(0, rows.shape[0], MAX_ROWS_PER_FRAME):
        chunk = rows[i:i + MAX_ROWS_PER_FRAME]
        out.append(encode_frame(FrameType.SETPOINTS, first_index + i, 0, chunk.tobytes()))
    return out


def decode_setpoints(payload: bytes, n_out: int) -> NDArray[np.int32]:
    if n_out <= 0 or len(payload) % (4 * n_out):
        raise ValueError(f"SETPOINTS payload of {len(payload)} bytes is not whole rows of {n_out} i32")
    return np.frombuffer(payload, dtype="<i4").reshape(-1, n_out)


@dataclass(frozen=True)
class DaqInfo:
    n_in: int
    n_out: int
    fifo_capacity: int
    sample_rate: float
    in_lsb: NDArray[np.float64]
    out_lsb: NDArray[np.float64]

    def encode(self) -> bytes:
        return (struct.pack("<BBId", self.n_in, self.n_out, self.fifo_capacity, self.sample_rate)
                + np.asarray(self.in_lsb, dtype="<f8").tobytes() + np.asarray(self.out_lsb, dtype="<f8").tobytes())

    @classmethod
    def decode(cls, data: bytes) -> DaqInfo:
        n_in, n_out, cap, rate = struct.unpack_from("<BBId", data)
        off = struct.calcsize("<BBId")
        if len(data) != off + 8 * (n_in + n_out):
            raise ValueError("INFO reply length does not match its channel counts")
        lsb = np.frombuffer(data, dtype="<f8", offset=off)
        return cls(n_in, n_out, cap, rate, lsb[:n_in].copy(), lsb[n_in:].copy())


# ------------------------------------------------------------------ parsing
@dataclass
class ParserStats:
    frames: int = 0
    corrupt: int = 0          #: CRC mismatches
    resync_bytes: int = 0     #: bytes skipped to find a sync word
    oversize: int = 0         #: headers announcing a payload above MAX_PAYLOAD


class FrameParser:
    """Incremental frame parser: :meth:`feed` bytes, get whole, CRC-checked frames."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.stats = ParserStats()

    def feed(self, data: bytes) -> list[Frame]:
        buf = self._buf
        buf += data
        out: list[Frame] = []
        while True:
            i = buf.find(SYNC)
            if i < 0:
                keep = 1 if buf[-1:] == SYNC[:1] else 0
                self.stats.resync_bytes += len(buf) - keep
                del buf[:len(buf) - keep]
                return out
            if i:
                self.stats.resync_bytes += i
                del buf[:i]
            if len(buf) < HEADER_SIZE:
                return out
            _, ftype, length, seq, ts = HEADER.unpack_from(buf)
            if length > MAX_PAYLOAD:
                self.stats.oversize += 1
                self.stats.resync_bytes += 1
                del buf[:1]
                continue
            total = HEADER_SIZE + length + CRC_SIZE
            if len(buf) < total:
                return out
            body = bytes(buf[2:HEADER_SIZE + length])
            (crc,) = struct.unpack_from("<H", buf, HEADER_SIZE + length)
            if crc != crc16(body):
                # not a frame (or a damaged one): skip this sync word and search again
                self.stats.corrupt += 1
                del buf[:1]
                continue
            out.append(Frame(ftype, seq, ts, body[HEADER_SIZE - 2:]))
            self.stats.frames += 1
            del buf[:total]


@dataclass
class SequenceStats:
    received: int = 0
    lost: int = 0             #: samples missing (sum of the gaps)
    duplicate: int = 0        #: repeated or backward sequence numbers
    last: int = -1


class SequenceTracker:
    """Detects lost and duplicated DATA frames from their sequence numbers."""

    def __init__(self) -> None:
        self.stats = SequenceStats()

    def reset(self) -> None:
        self.stats = SequenceStats()

    def accept(self, seq: int) -> bool:
        """Account for ``seq``; False if it is a duplicate (to be dropped)."""
        st = self.stats
        if seq <= st.last:
            st.duplicate += 1
            return False
        st.lost += seq - st.last - 1
        st.last = seq
        st.received += 1
        return True


# ------------------------------------------------------------------ transport + client
class SerialTransport:
    """Bytes over pyserial: a device path or any pyserial URL (``loop://``, ``socket://...``)."""

    def __init__(self, port: str, baudrate: int, *, timeout: float = 0.02) -> None:
        import serial

        if not port:
            raise RigInterfaceError("DAQ port is empty: give daq_port (a device path or pyserial URL) or use --virtual")
        try:
            self._ser = serial.serial_for_url(port, baudrate=baudrate, timeout=timeout, write_timeout=2.0)
        except (serial.SerialException, ValueError) as exc:
            raise RigInterfaceError(f"DAQ port {port!r}: cannot open: {exc}") from None
        self.port = port

    def read(self) -> bytes:
        ser = self._ser
        n = ser.in_waiting
        return ser.read(n if n else 1)

    def write(self, data: bytes) -> None:
        self._ser.write(data)

    def close(self) -> None:
        try:
            self._ser.close()
        except Exception:  # noqa: BLE001 - closing must not raise
            pass


#: on_data(seq, timestamp_us, status, fifo_level, setpoint_index, input counts, output counts)
DataCallback = Callable[[int, int, int, int, int, NDArray[np.int32], NDArray[np.int32]], None]


@dataclass
class _Pending:
    done: threading.Event = field(default_factory=threading.Event)
    reply: Frame | None = None


class DaqClient:
    """Host side of the DAQ protocol over a :class:`SerialTransport`.

    A reader thread parses frames: DATA goes to the ``on_data(seq, timestamp_us, status,
    fifo_level, setpoint_index, inputs, outputs)`` callback (counts, after the duplicate filter), REPLY
    completes the matching :meth:`command`, EVENT is logged in ``events``.
    """

    def __init__(self, port: str, baudrate: int = 3_000_000, *, reply_timeout: float = 2.0) -> None:
        self.transport = SerialTransport(port, baudrate)
        self.parser = FrameParser()
        self.sequence = SequenceTracker()
        self.reply_timeout = reply_timeout
        self.on_data: DataCallback | None = None
        self.events: list[tuple[int, int]] = []
        self.last_status = 0
        self.last_fifo = 0
        self.info: DaqInfo | None = None
        self._next_id = 1
        self._pending: dict[int, _Pending] = {}
        self._lock = threading.Lock()
        self._write_lock = threading.Lock()
        self._running = True
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._reader, name="shakerlab-daq-reader", daemon=True)
        self._thread.start()

    # -------------------------------------------------------------- reader
    def _reader(self) -> None:
        from shakerlab.drivers.streaming import realtime_priority

        realtime_priority()         # frames arrive every 1.25 ms: keep the receive path prompt
        try:
            while self._running:
                data = self.transport.read()
                if data:
                    for frame in self.parser.feed(data):
                        self._dispatch(frame)
        except Exception as exc:  # noqa: BLE001 - reported through check()
            if self._running:
                self._error = exc

    def _dispatch(self, frame: Frame) -> None:
        if frame.type == FrameType.DATA:
            info = self.info
            if info is None:
                return
            try:
                status, fifo, index, ins, outs = decode_data(frame.payload, info.n_in, info.n_out)
            except ValueError:
                self.parser.stats.corrupt += 1
                return
            self.last_status, self.last_fifo = status, fifo
            if not self.sequence.accept(frame.seq):
                return
            cb = self.on_data
            if cb is not None:
                cb(frame.seq, frame.timestamp_us, status, fifo, index, ins, outs)
        elif frame.type == FrameType.REPLY:
            with self._lock:
                pending = self._pending.get(frame.seq)
            if pending is not None:
                pending.reply = frame
                pending.done.set()
        elif frame.type == FrameType.EVENT and len(frame.payload) >= 6:
            code, index = struct.unpack_from("<HI", frame.payload)
            self.events.append((code, index))

    def check(self) -> None:
        if self._error is not None:
            raise RigInterfaceError(f"DAQ on {self.transport.port}: reader failed: {self._error}")

    # -------------------------------------------------------------- commands
    def command(self, op: Op, args: bytes = b"", *, timeout: float | None = None) -> bytes:
        """Send a COMMAND and wait for its REPLY; returns the reply data."""
        self.check()
        with self._lock:
            cid = self._next_id
            self._next_id = (self._next_id + 1) & 0xFFFFFFFF or 1
            pending = self._pending[cid] = _Pending()
        try:
            self.write(encode_frame(FrameType.COMMAND, cid, 0, bytes([int(op)]) + args))
            if not pending.done.wait(self.reply_timeout if timeout is None else timeout):
                raise RigTimeoutError(f"DAQ on {self.transport.port}: no reply to {op.name} "
                                      f"within {self.reply_timeout if timeout is None else timeout:g} s")
        finally:
            with self._lock:
                self._pending.pop(cid, None)
        reply = pending.reply
        assert reply is not None
        if len(reply.payload) < 2 or reply.payload[0] != int(op):
            raise RigFaultError(f"DAQ on {self.transport.port}: malformed reply to {op.name}")
        result = reply.payload[1]
        if result != Result.OK:
            name = Result(result).name if result in Result._value2member_map_ else str(result)
            raise RigFaultError(f"DAQ on {self.transport.port}: {op.name} refused ({name})")
        return reply.payload[2:]

    def write(self, data: bytes) -> None:
        with self._write_lock:
            self.transport.write(data)

    def read_info(self) -> DaqInfo:
        self.info = DaqInfo.decode(self.command(Op.INFO))
        return self.info

    def start(self, clock: Clock, outputs: bool, watchdog: float = 0.0) -> None:
        """Start sampling; ``watchdog`` s without any host frame ramps the outputs home (0: off)."""
        self.sequence.reset()
        self.command(Op.START, struct.pack("<BBH", int(clock), 1 if outputs else 0, int(round(watchdog * 1000))))

    def keepalive(self) -> None:
        self.write(encode_frame(FrameType.COMMAND, 0, 0, bytes([int(Op.KEEPALIVE)])))

    def stop(self) -> None:
        self.command(Op.STOP)

    def estop(self) -> None:
        self.command(Op.ESTOP)

    def halt(self) -> None:
        self.command(Op.HALT)

    def halt_on_the_way_out(self) -> None:
        """HALT while disarming: a DAQ that does not answer then is no error of its own (the
        fault that made the host disarm, if any, is already reported)."""
        try:
            self.halt()
        except RigInterfaceError:
            pass

    def end_of_stream(self) -> None:
        self.command(Op.END_OF_STREAM)

    def set_ramp(self, max_velocity: float, max_acceleration: float) -> None:
        self.command(Op.SET_RAMP, struct.pack("<dd", max_velocity, max_acceleration))

    def send_setpoints(self, first_index: int, counts: NDArray[np.int64]) -> None:
        data = b"".join(encode_setpoints(first_index, counts))
        self.write(data)

    def stats(self) -> dict[str, Any]:
        p, s = self.parser.stats, self.sequence.stats
        return {"frames": p.frames, "corrupt_frames": p.corrupt, "resync_bytes": p.resync_bytes,
                "lost_samples": s.lost, "duplicate_frames": s.duplicate, "events": len(self.events)}

    def bad_frames(self) -> int:
        """Corrupt + lost + duplicated frames so far."""
        return self.parser.stats.corrupt + self.sequence.stats.lost + self.sequence.stats.duplicate

    def close(self) -> None:
        self._running = False
        self.transport.close()
        self._thread.join(timeout=1.0)


def wait_until(predicate: Callable[[], bool], timeout: float, poll: float = 0.0005) -> bool:
    """Poll ``predicate`` until true or ``timeout`` s; returns its last value."""
    end = time.monotonic() + timeout
    while True:
        if predicate():
            return True
        if time.monotonic() >= end:
            return bool(predicate())
        time.sleep(poll)
