"""Virtual devices: six CiA 408 valve nodes on python-can's virtual bus and a serial DAQ
on a pseudo-terminal, both driven by the simulator's physics.

The host backends (:mod:`.canbus`, :mod:`.serialrig`) talk to these exactly as to the
hardware: CANopen frames through ``can.Bus(interface="virtual")`` and DAQ frames through
pyserial on the pty's slave path. Nothing here is reachable from the host except through
those bytes (fault injection hooks aside, which tests use).

Clocks
------
``lockstep``
    rig time advances one I/O sample per SYNC (CAN) or per setpoint the DAQ plays
    (serial); nothing happens between. Heartbeats and deadline monitoring count rig
    time. Fast and deterministic: a lockstep run steps :class:`Simulator` exactly as the
    in-process ``sim`` backend does.
``paced``
    the devices keep their own wall clock at the rig's rate and the physics runs on it:
    the DAQ samples and plays its FIFO on it (serial); the valves latch the bus
    setpoints on each SYNC and the DAQ samples on each SYNC (can), so a SYNC the host
    sends late holds the previous setpoint longer, as on a real rig. When the SYNC stops,
    the valves' deadline monitoring takes them to FAULT_HOLD and the stop trajectory
    brings the legs home.

Sampling convention: response ``k`` is the state at the end of the period setpoint ``k``
was applied in. Paced (and on hardware), the DAQ frame triggered by SYNC ``k + 1``
carries it; lockstep, where nothing happens between SYNCs, the frame of SYNC ``k``
already does (the sample is taken after the step).

Physics (:class:`VirtualPhysics`) is one :class:`~shakerlab.simulator.Simulator` stepped
one sample at a time (bit-identical to block stepping). Valve states map onto it as
follows: a node in HOLD, FAULT_HOLD or ACTIVE closes its position loop on its demand
value (the bus setpoint in ACTIVE, the stop trajectory then the hold setpoint in the
HOLD states); the spools are closed (``set_valves_active(False)``) when no node has a
closed loop; a DISABLED node among closed-loop ones keeps its last demand (the
simulator has one valve-enable for all six legs).
"""

from __future__ import annotations

import functools
import os
import select
import struct
import threading
import time
import tty
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from shakerlab.drivers import cia408 as c4
from shakerlab.drivers import daq as dq
from shakerlab.drivers.ramps import ramp_home
from shakerlab.drivers.streaming import RAMP_SHAPE
from shakerlab.units import STANDARD_GRAVITY

if TYPE_CHECKING:
    from shakerlab.rig import Rig

FloatArray = NDArray[np.float64]

LOCKSTEP = "lockstep"
PACED = "paced"
CLOCKS = (LOCKSTEP, PACED)

#: s a device holds home after a ramp before it reports the ramp done
SETTLE_TIME = 0.3

#: periods a paced device may fall behind its clock before rig time pauses instead of catching up
STALL_RESYNC = 4

#: paced: SYNC-latched setpoints a valve keeps for its next clock periods (older ones are dropped)
LATCH_DEPTH = 4

#: transport resolution of the virtual DAQ's inputs relative to the rig's ADC (a 24-bit
#: converter for a 16-bit sensor chain: values on the ADC grid pass exactly)
DAQ_EXTRA_BITS = 8

#: the EDS (CiA 306) of the virtual valve node, shipped with the rigs
VALVE_EDS = Path(__file__).resolve().parent.parent / "rigs" / "valves" / "shakerlab-valve.eds"

#: COB-IDs a virtual node accepts an RPDO on (both profiles' setpoint frames, shared or per
#: node, and their control words); which of them a node uses is what the host configured
RPDO_COB_IDS = tuple(range(0x210, 0x217))


@functools.cache
def _can_bus_class() -> type:
    from can.interfaces.virtual import VirtualBus

    class _VirtualCanBus(VirtualBus):
        """python-can's virtual bus with a shallow per-receiver copy of each frame.

        python-can deep-copies every frame for every receiver (24 us here, 2.6 us for a
        new :class:`can.Message`); at 800 Hz with six cyclic frames per cycle, plus the
        TPDOs, the deep copies alone took a tenth of the one core (GIL) the whole virtual
        rig -- host, six valves, physics, DAQ -- runs on.
        """

        def send(self, msg: Any, timeout: float | None = None) -> None:
            import can

            self._check_if_open()
            timestamp = msg.timestamp if self.preserve_timestamps else time.time()
            data = bytes(msg.data)
            failed = False
            for q in self.channel:
                if q is self.queue and not self.receive_own_messages:
                    continue
                copy = can.Message(timestamp=timestamp, arbitration_id=msg.arbitration_id,
                                   is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                                   is_error_frame=msg.is_error_frame, dlc=msg.dlc, data=data,
                                   channel=self.channel_id, is_rx=q is not self.queue, check=False)
                try:
                    q.put(copy, block=True, timeout=timeout)
                except Exception:  # noqa: BLE001 - queue.Full
                    failed = True
            if failed:
                raise can.CanOperationError("Could not send message to one or more recipients")

    return _VirtualCanBus


def VirtualCanBus(**kwargs: Any) -> Any:  # noqa: N802 - a class factory, used like a class
    """A python-can virtual bus (``channel=...``) for the virtual devices and the host talking to them."""
    return _can_bus_class()(**kwargs)


def send_frame(network: Any, cob_id: int, data: bytes) -> None:
    """Put one CAN 2.0A data frame on a connected :class:`canopen.Network`'s bus.

    What ``network.send_message`` does for the cyclic frames, without its per-frame
    argument validation (the layout built the frame) and notifier check (the streams
    check the notifier themselves).
    """
    import can

    msg = can.Message(arbitration_id=cob_id, data=data, is_extended_id=False, check=False)
    with network.send_lock:
        network.bus.send(msg)


def run_paced(stop: threading.Event, period: float, tick: Callable[[], None],
              stalled: Callable[[], None]) -> None:
    """A virtual device's own clock: ``tick()`` once per ``period`` (s) on absolute
    deadlines until ``stop`` is set; ``stalled()`` each time the simulation fell behind.

    Sleeps, never spins (a spinning thread holds the GIL from every other one). When the
    simulation falls more than :data:`STALL_RESYNC` periods behind (a real device would
    not), rig time pauses with it instead of bursting through the missed samples.
    """
    from shakerlab.drivers.streaming import realtime_priority

    realtime_priority(20)       # the devices' own clock: above the host's transmitter
    nxt = time.monotonic()
    while not stop.is_set():
        now = time.monotonic()
        if now < nxt:
            time.sleep(nxt - now)
            continue
        tick()
        nxt += period
        if time.monotonic() - nxt > STALL_RESYNC * period:
            nxt = time.monotonic() + period
            stalled()


def check_clock(clock: str) -> str:
    if clock not in CLOCKS:
        raise ValueError(f"clock must be one of {CLOCKS}, got {clock!r}")
    return clock


def adc_lsb(rig: Rig) -> float:
    """m/s^2 per count of the rig's accelerometer chain (``2 range / 2**adc_bits``)."""
    return 2.0 * rig.sensors.range / 2.0 ** rig.sensors.adc_bits


class VirtualPhysics:
    """The simulated rig behind the virtual devices, one I/O sample at a time.

    Args:
        rig: rig definition.
        payload, seed: passed to :class:`~shakerlab.simulator.Simulator`.
        simulator: an existing simulator to drive instead (same duck type).

    Attributes:
        samples: rig time in samples since construction.
        peak_position, peak_velocity: ``(6,)`` running maxima of ``|leg position|`` (m)
            and ``|leg velocity|`` (m/s) at the sample instants, since :meth:`reset_peaks`.
        trace: when not None, a list that gets ``(leg positions (6,), velocities (6,))``
            after every sample.
    """

    def __init__(self, rig: Rig, *, payload: str | None = None, seed: int = 0,
                 simulator: Any | None = None) -> None:
        if simulator is None:
            from shakerlab.simulator import Simulator

            simulator = Simulator(rig, payload=payload, seed=seed)
        self.rig = rig
        self.sim = simulator
        self.lock = threading.RLock()
        self.sample_rate = float(rig.sample_rate)
        self.n_response = int(simulator.n_response)
        self.samples = 0
        self.peak_position = np.zeros(6)
        self.peak_velocity = np.zeros(6)
        self.trace: list[tuple[FloatArray, FloatArray]] | None = None
        self._valves_active = True
        self._pos = np.asarray(simulator.leg_positions, dtype=float)

    @property
    def time(self) -> float:
        """s of rig time."""
        return self.samples / self.sample_rate

    def reset(self) -> None:
        with self.lock:
            self.sim.reset()
            self.sim.set_valves_active(False)
            self._valves_active = False
            self._pos = np.asarray(self.sim.leg_positions, dtype=float)

    def set_valves_active(self, active: bool) -> None:
        if active != self._valves_active:
            self.sim.set_valves_active(active)
            self._valves_active = active

    def reset_peaks(self) -> None:
        self.peak_position[:] = 0.0
        self.peak_velocity[:] = 0.0

    def step(self, setpoints: FloatArray) -> FloatArray:
        """Apply ``(6,)`` setpoints (m) for one sample; returns the ``(n_response,)`` response."""
        out = self.sim.step(np.asarray(setpoints, dtype=float).reshape(1, 6))
        pos = self._pos = self.sim.leg_positions
        vel = self.sim.leg_velocities
        np.maximum(self.peak_position, np.abs(pos), out=self.peak_position)
        np.maximum(self.peak_velocity, np.abs(vel), out=self.peak_velocity)
        if self.trace is not None:
            self.trace.append((pos, vel))
        self.samples += 1
        return out[0, :self.n_response]

    @property
    def leg_positions(self) -> FloatArray:
        """``(6,)`` m, the legs at the last sample (kept from :meth:`step`: the kinematics once a sample)."""
        return np.array(self._pos, dtype=float)


# ===================================================================== CiA 408 valve nodes
class VirtualValveNode:
    """One virtual CiA 408 valve (axis position control) on a :class:`VirtualValveNetwork`.

    The object dictionary is the valve's EDS (:data:`VALVE_EDS`, CiA 306); SDO and NMT
    come from :class:`canopen.LocalNode`; the PDO, SYNC, heartbeat, EMCY and
    device-state behaviour is this class's, for both valve profiles
    (:data:`~.cia408.PROFILES`: the host's PDO mapping says which). Fault injection: :attr:`heartbeat_enabled`,
    :meth:`inject_fault`.
    """

    def __init__(self, net: VirtualValveNetwork, node_id: int, leg: int) -> None:
        import canopen

        self.net = net
        self.id = node_id
        self.leg = leg
        self.sm = c4.StateMachine()
        od = net.object_dictionary(node_id)
        self.local = canopen.LocalNode(node_id, od)
        #: m per count of the INT32 position objects (their unit and prefix in the EDS)
        self.lsb32 = c4.PositionCodec.from_unit(int(od[c4.AXIS_POSITION_SETPOINT][2].default),
                                                int(od[c4.AXIS_POSITION_SETPOINT][3].default)).lsb
        # heartbeats are produced by the network on its clock, not by canopen's timer
        self.local._write_callbacks.remove(self.local.nmt.on_write)
        self.local.add_write_callback(self._on_sdo_write)
        self.local.add_read_callback(self._on_sdo_read)
        self.heartbeat_enabled = True
        self.heartbeat_period = 0.0         # s, 0: off
        self._last_heartbeat = -1e30
        self.rpdo_timeout = 0.0             # s, 0: no deadline monitoring
        self.follow_limit = 0.05            # m, control deviation that is a fault
        self.profile: c4.ValveProfile | None = None   # the interface the host configured
        self.setpoint_cob = -1               # RPDO1 COB-ID and the byte offset of its setpoint
        self.setpoint_offset = 0
        self.control_cob = -1                # RPDO2 (the control word)
        self.tpdo_cob = 0
        self.tpdo_every = 0
        self.tpdo_start = 1
        self.configured = False
        self.demand = 0.0
        self.prev_demand = 0.0
        self.active_setpoint = 0.0
        self.pending: int | None = None
        #: paced: setpoints latched by SYNCs the receive path has not yet given a period of
        #: the device clock (see :meth:`latch`)
        self.latched: deque[float] = deque(maxlen=LATCH_DEPTH)
        self.hold_setpoint = 0.0
        self.actual = 0.0
        self.ramp: FloatArray | None = None
        self._ramp_i = 0
        self.last_setpoint_time = 0.0
        self.state_log: list[tuple[float, c4.DeviceState]] = []
        self.fault_silence: float | None = None
        self.emcy_log: list[tuple[float, int]] = []
        self.ramp_vmax = 0.2
        self.ramp_amax = 10.0

    # -------------------------------------------------------------- SDO hooks
    def _on_sdo_read(self, index: int, subindex: int, od: Any) -> int | None:
        if index == c4.STATUS_WORD:
            return self.status_word()
        if index == c4.AXIS_POSITION_ACTUAL and subindex == 1:
            return round(self.actual / self.lsb32)
        if index == c4.AXIS_POSITION_DEMAND and subindex == 1:
            return round(self.demand / self.lsb32)
        if index == c4.ACTUAL_16 and subindex == 1:
            return self.net.codec.encode_one(self.actual)
        if index == c4.CONTROL_WORD:
            return None
        return None

    def _on_sdo_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        from canopen import SdoAbortedError

        value = od.decode_raw(data)
        if index == c4.CONTROL_WORD:
            self.command(int(value))
        elif index == c4.DEVICE_MODE and value != c4.DEVICE_MODE_BUS:
            raise SdoAbortedError(0x06090030)       # value range exceeded: only bus setpoints
        elif index == c4.CONTROL_MODE and value != c4.CONTROL_MODE_AXIS_POSITION:
            raise SdoAbortedError(0x06090030)
        elif index == c4.HEARTBEAT_PRODUCER_TIME:
            self.heartbeat_period = int(value) / 1000.0
        elif index == c4.AXIS_POSITION_HOLD_SETPOINT and subindex == 1:
            self.hold_setpoint = int(value) * self.lsb32
        elif index == c4.STOP_TRAJECTORY:
            if subindex == 1:
                self.ramp_vmax = max(int(value), 1) * 1e-6
            elif subindex == 2:
                self.ramp_amax = max(int(value), 1) * 1e-3
        elif (index in (c4.RPDO_COMM, c4.RPDO_COMM + 1, c4.TPDO_COMM, c4.RPDO_MAP, c4.RPDO_MAP + 1, c4.TPDO_MAP)
              and self.local.nmt.state == "OPERATIONAL"):
            raise SdoAbortedError(0x08000022)       # not in the present device state

    def _value(self, index: int, sub: int | None = None) -> int:
        entry: Any = self.local.sdo[index]
        return int((entry if sub is None else entry[sub]).raw)

    def parse_pdo_configuration(self) -> bool:
        """Read the PDO parameters the host wrote; False (and an EMCY) if they are not usable."""
        try:
            cob1 = self._value(c4.RPDO_COMM, 1)
            n1 = self._value(c4.RPDO_MAP, 0)
            map1 = [self._value(c4.RPDO_MAP, i) for i in range(1, n1 + 1)]
            cob2 = self._value(c4.RPDO_COMM + 1, 1)
            map2 = [self._value(c4.RPDO_MAP + 1, i) for i in range(1, self._value(c4.RPDO_MAP + 1, 0) + 1)]
            tcob = self._value(c4.TPDO_COMM, 1)
            ttype = self._value(c4.TPDO_COMM, 2)
            tstart = self._value(c4.TPDO_COMM, 6)
            tmap = [self._value(c4.TPDO_MAP, i) for i in range(1, self._value(c4.TPDO_MAP, 0) + 1)]
            self.rpdo_timeout = self._value(c4.RPDO_COMM, 5) / 1000.0
        except Exception:  # noqa: BLE001 - an unreadable configuration is a configuration error
            self.configured = False
            return False
        # which interface: the object the host mapped last into RPDO1 names it
        profile = next((p for p in c4.PROFILES.values() if map1 and map1[-1] == p.setpoint_entry), None)
        ok = profile is not None and not cob1 & 0x80000000
        if profile is not None and any(m != profile.dummy for m in map1[:-1]):
            ok = False
        if cob2 & 0x80000000 or tuple(map2) != c4.CONTROL_MAPPING:
            ok = False
        if profile is not None and (tcob & 0x80000000 or tuple(tmap) != profile.tpdo_mapping
                                    or not 1 <= ttype <= 240):
            ok = False
        if ok and profile is not None:
            self.profile = profile
            self.setpoint_cob = cob1 & 0x7FF
            self.setpoint_offset = (len(map1) - 1) * profile.bits // 8
            self.control_cob = cob2 & 0x7FF
            self.tpdo_cob = tcob & 0x7FF
            self.tpdo_every = ttype
            self.tpdo_start = max(tstart, 1)
        else:
            self.emcy(0x8200)                       # protocol error: PDO configuration
        self.configured = ok
        return ok

    # -------------------------------------------------------------- state machine
    def status_word(self) -> int:
        half = self.net.rig.envelope.half_stroke
        dev = abs(self.demand - self.actual)
        return c4.status_word(self.sm.state, ramp_running=self.ramp is not None,
                              limit_touched=abs(self.actual) > half,
                              control_deviation=dev > 0.5 * self.follow_limit)

    def command(self, cw: int) -> None:
        old = self.sm.state
        self.sm.command(cw)
        self._entered(old)

    def fault(self, code: int) -> None:
        old = self.sm.state
        if old.is_fault:
            return
        #: s since the last bus setpoint when the fault was detected
        self.fault_silence = self.net.now() - self.last_setpoint_time
        self.emcy(code)
        self.sm.fault()
        self._entered(old)

    def inject_fault(self, code: int = 0xFF00) -> None:
        """Test hook: the device detects a fault with EMCY ``code``."""
        with self.net.physics.lock:
            self.fault(code)

    def _entered(self, old: c4.DeviceState) -> None:
        new = self.sm.state
        if new is old:
            return
        now = self.net.now()
        self.state_log.append((now, new))
        if new.follows_hold_setpoint:
            if old is c4.DeviceState.ACTIVE:
                vel = (self.demand - self.prev_demand) * self.net.physics.sample_rate
                self._start_ramp(self.demand, vel)
            elif old in (c4.DeviceState.DISABLED, c4.DeviceState.INIT, c4.DeviceState.FAULT_DISABLED):
                self._start_ramp(self.demand, 0.0)
        elif new is c4.DeviceState.ACTIVE:
            self.ramp = None
            # bumpless: the present demand until the next SYNC latches a bus setpoint
            self.active_setpoint = self.demand
            self.pending = None
            self.latched.clear()
            self.last_setpoint_time = now
        else:
            self.ramp = None
        if old.is_fault and not new.is_fault:
            self.emcy(c4.EMCY_RESET)

    def _start_ramp(self, position: float, velocity: float) -> None:
        h = self.hold_setpoint
        if abs(position - h) < self.net.codec.lsb and abs(velocity) < 1e-9:
            self.ramp = None
            self.demand = h
            return
        r = ramp_home(np.array([position - h]), np.array([velocity]), sample_rate=self.net.physics.sample_rate,
                      max_velocity=self.ramp_vmax, max_acceleration=self.ramp_amax, **RAMP_SHAPE)
        self.ramp = r[:, 0] + h if r.shape[0] else None
        self._ramp_i = 0

    def emcy(self, code: int) -> None:
        self.emcy_log.append((self.net.now(), code))
        reg = 0x00 if code == c4.EMCY_RESET else (0x10 if code & 0xFF00 in (0x8100, 0x8200) else 0x01)
        self.net.send(c4.EMCY_BASE + self.id, struct.pack("<HB5s", code, reg, b"\0" * 5))

    # -------------------------------------------------------------- cyclic behaviour
    def on_frame(self, cob_id: int, data: bytes) -> None:
        """An RPDO candidate: this node's setpoint frame or its control word (when OPERATIONAL)."""
        profile = self.profile
        if profile is None or self.local.nmt.state != "OPERATIONAL":
            return
        if cob_id == self.setpoint_cob:
            off = self.setpoint_offset
            if profile.bits == 16 and len(data) >= off + 2:
                self.pending = int(struct.unpack_from("<h", data, off)[0])
            elif profile.bits == 32 and len(data) >= off + 4:
                self.pending = int(struct.unpack_from("<i", data, off)[0])
        elif cob_id == self.control_cob and len(data) >= 2:
            self.command(int(struct.unpack_from("<H", data)[0]))

    def _decode(self, counts: int) -> float:
        """m of a setpoint in the configured interface's counts."""
        if self.profile is not None and self.profile.bits == 32:
            return counts * self.lsb32
        return counts * self.net.codec.lsb

    def latch(self, now: float) -> None:
        """SYNC: the pending bus setpoint takes effect (synchronous RPDO).

        Paced, it takes effect for the next period of the device clock, in SYNC order:
        the emulation's receive path can fall behind and hand over several SYNCs at
        once, which the bus, serialising the host's cycles, cannot; applying only the
        last of them would move the leg through all their setpoints in one period.
        """
        if self.pending is not None:
            value = self._decode(self.pending)
            if self.net.clock == PACED:
                self.latched.append(value)
            else:
                self.active_setpoint = value
            self.pending = None
            self.last_setpoint_time = now

    def next_demand(self) -> float:
        st = self.sm.state
        if st is c4.DeviceState.ACTIVE:
            if self.latched:
                self.active_setpoint = self.latched.popleft()
            target = self.active_setpoint
        elif self.ramp is not None:
            target = float(self.ramp[self._ramp_i])
            self._ramp_i += 1
            if self._ramp_i >= self.ramp.shape[0]:
                self.ramp = None
        elif st.follows_hold_setpoint:
            target = self.hold_setpoint
        else:
            target = self.demand
        self.prev_demand = self.demand
        self.demand = target
        return target

    def monitor(self, now: float, actual: float) -> None:
        """After the physics step: actual value, deadline and following-error monitoring."""
        self.actual = actual
        if self.sm.state is c4.DeviceState.ACTIVE:
            if self.rpdo_timeout > 0 and now - self.last_setpoint_time > self.rpdo_timeout:
                self.fault(c4.EMCY_RPDO_TIMEOUT)
            elif abs(self.demand - actual) > self.follow_limit:
                self.fault(c4.EMCY_FOLLOWING_ERROR)

    def tpdo(self, counter: int) -> None:
        profile = self.profile
        if (profile is None or not self.tpdo_every or self.local.nmt.state != "OPERATIONAL"
                or (counter - self.tpdo_start) % self.tpdo_every):
            return
        if profile.bits == 32:
            data = profile.tpdo_format.pack(self.status_word(), round(self.actual / self.lsb32))
        else:
            data = profile.tpdo_format.pack(self.status_word(), self.net.codec.encode_one(self.actual), counter)
        self.net.send(self.tpdo_cob, data)

    def heartbeat(self, now: float) -> None:
        if self.heartbeat_enabled and self.heartbeat_period > 0 and now - self._last_heartbeat >= self.heartbeat_period:
            self._last_heartbeat = now
            self.net.send(c4.HEARTBEAT_BASE + self.id, bytes([self.local.nmt._state & 0x7F]))


class VirtualValveNetwork:
    """Six virtual CiA 408 valve nodes on one python-can virtual bus, on the simulator's physics.

    Args:
        rig: rig definition (node ids from ``rig.hardware.valve_node_ids`` unless given).
        physics: the shared :class:`VirtualPhysics`.
        channel: python-can virtual channel name the host must use too.
        clock: ``"lockstep"`` or ``"paced"``.
        daq: a :class:`VirtualDaq` in external-trigger mode, sampled on every SYNC.
        eds: the nodes' EDS (default :data:`VALVE_EDS`); ``device_type`` overrides its 0x1000
            (fault injection: a device of another profile).

    Each node learns its interface (:data:`~.cia408.PROFILES`) from the PDO mapping the
    host writes, and answers both.
    """

    def __init__(self, rig: Rig, physics: VirtualPhysics, *, channel: str, clock: str = LOCKSTEP,
                 node_ids: Sequence[int] | None = None, daq: VirtualDaq | None = None,
                 eds: str | os.PathLike[str] | None = None, device_type: int | None = None) -> None:
        self.rig = rig
        self.physics = physics
        self.channel = channel
        self.clock = check_clock(clock)
        self.eds = eds if eds is not None else VALVE_EDS
        self.device_type = device_type
        self.codec = c4.PositionCodec.for_rig(rig)
        self.daq = daq
        ids = list(node_ids if node_ids is not None else rig.hardware.valve_node_ids)
        self.nodes = [VirtualValveNode(self, nid, leg) for leg, nid in enumerate(ids)]
        self.network: Any = None
        self.syncs = 0
        self._last_sync_wall = 0.0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_response: FloatArray | None = None
        self._rx_realtime = False
        self.ticks = 0
        self.stalls = 0             #: paced: times this simulation fell behind and rig time paused

    # -------------------------------------------------------------- lifecycle
    def now(self) -> float:
        """The devices' clock, s: rig time (samples / rate), which runs on the wall clock when paced.

        Deadlines count rig time, so a stall of this (in-process) device simulation does
        not count as silence of the host: a real device would not stall.
        """
        return self.physics.time

    def heartbeat_clock(self) -> float:
        """s, the clock heartbeats are produced on: rig time lockstep (the host counts cycles
        then), the wall clock paced -- a valve's communication timer, which a stall of the
        simulated control loop does not hold up (the host's consumer time is wall time)."""
        return time.monotonic() if self.clock == PACED else self.physics.time

    def start(self) -> VirtualValveNetwork:
        import canopen

        net = canopen.Network(VirtualCanBus(channel=self.channel))
        for node in self.nodes:
            net[node.id] = node.local
        net.subscribe(c4.SYNC_COB_ID, self._on_sync)
        for cob in RPDO_COB_IDS:
            net.subscribe(cob, self._on_rpdo)
        net.subscribe(c4.NMT_COB_ID, self._on_nmt)
        net.connect()
        self.network = net
        with self.physics.lock:
            for node in self.nodes:
                node.sm.boot()
                node.local.nmt._state = c4.NMT_STATE_PREOPERATIONAL
                self.send(c4.HEARTBEAT_BASE + node.id, b"\x00")      # boot-up
        if self.clock == PACED:
            self._last_sync_wall = time.monotonic()
            self._thread = threading.Thread(target=self._clock_loop, name="shakerlab-virtual-valves", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self.network is not None:
            try:
                self.network.disconnect()
            except Exception:  # noqa: BLE001 - shutting down
                pass
            self.network = None

    def send(self, cob_id: int, data: bytes) -> None:
        net = self.network
        if net is not None:
            send_frame(net, cob_id, data)

    def node(self, node_id: int) -> VirtualValveNode:
        for n in self.nodes:
            if n.id == node_id:
                return n
        raise KeyError(node_id)

    # -------------------------------------------------------------- frame handlers
    def object_dictionary(self, node_id: int) -> Any:
        """A node's object dictionary, from the EDS."""
        od = c4.load_eds(self.eds, node_id)
        if self.device_type is not None:
            od[c4.DEVICE_TYPE].default = self.device_type
        return od

    def _on_rpdo(self, can_id: int, data: bytearray, timestamp: float) -> None:
        d = bytes(data)
        with self.physics.lock:
            for node in self.nodes:
                node.on_frame(can_id, d)

    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        # canopen's NmtSlave already updated the state; configure PDOs on entering OPERATIONAL
        with self.physics.lock:
            for node in self.nodes:
                if node.local.nmt._state == c4.NMT_STATE_BOOTUP:
                    # reset node / reset communication: defaults, boot-up, PRE-OPERATIONAL
                    node.configured = False
                    node.profile = None
                    node.tpdo_every = 0
                    for index in list(node.local.data_store):
                        if 0x1000 <= index < 0x2000 or (len(data) and data[0] == c4.NMT_RESET_NODE):
                            del node.local.data_store[index]
                    if node.sm.state is c4.DeviceState.ACTIVE:
                        node.command(c4.control_word(c4.DeviceState.HOLD))
                    node.local.nmt._state = c4.NMT_STATE_PREOPERATIONAL
                    self.send(c4.HEARTBEAT_BASE + node.id, b"\x00")
                    continue
                if node.local.nmt.state == "OPERATIONAL" and not node.configured:
                    if not node.parse_pdo_configuration():
                        node.local.nmt._state = c4.NMT_STATE_PREOPERATIONAL
                elif node.local.nmt.state != "OPERATIONAL":
                    node.configured = False
                    if node.sm.state is c4.DeviceState.ACTIVE:
                        node.command(c4.control_word(c4.DeviceState.HOLD))
                self._heartbeat_now(node)

    def _heartbeat_now(self, node: VirtualValveNode) -> None:
        node._last_heartbeat = -1e30
        node.heartbeat(self.heartbeat_clock())

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if self.clock == PACED and not self._rx_realtime:
            # the receive path is part of the device: it runs at the devices' priority
            # (canopen's notifier thread calls this; set once, from inside it)
            from shakerlab.drivers.streaming import realtime_priority

            self._rx_realtime = realtime_priority(20) or True
        counter = data[0] if len(data) else 0
        with self.physics.lock:
            self.syncs += 1
            self._last_sync_wall = time.monotonic()
            now = self.now()
            if self.clock == LOCKSTEP:
                # rig time is the SYNC count: latch, one sample of physics, sample it
                for node in self.nodes:
                    node.latch(now)
                self._tick()
            else:
                # the devices' own clock runs the physics; the SYNC samples the present
                # (the end of the period the previous setpoint was applied in) and latches
                for node in self.nodes:
                    node.latch(now)
            if self.daq is not None and self._last_response is not None:
                self.daq.trigger(self._last_response)
            for node in self.nodes:
                node.tpdo(counter)

    def _tick(self) -> None:
        """One sample of the rig: each node's demand into the physics, then monitoring."""
        phys = self.physics
        row = np.array([node.next_demand() for node in self.nodes])
        phys.set_valves_active(any(n.sm.state in (c4.DeviceState.ACTIVE, c4.DeviceState.HOLD,
                                                  c4.DeviceState.FAULT_HOLD) for n in self.nodes))
        self._last_response = phys.step(row)
        pos = phys.leg_positions
        now = self.now()
        hb_now = self.heartbeat_clock()
        for node in self.nodes:
            node.monitor(now, float(pos[node.leg]))
            node.heartbeat(hb_now)

    def _clock_loop(self) -> None:
        """Paced: the devices' clock -- one physics sample per period on absolute deadlines."""
        run_paced(self._stop, 1.0 / self.physics.sample_rate, self._paced_tick, self._stalled)

    def _stalled(self) -> None:
        self.stalls += 1

    def _paced_tick(self) -> None:
        with self.physics.lock:
            self._tick()
            self.ticks += 1


# ===================================================================== serial DAQ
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
        self.frames_sent = 0
        self.stalls = 0
        self.tick_times: list[float] | None = None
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
        if self.tick_times is not None:
            self.tick_times.append(time.monotonic())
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
        self.frames_sent += 1
        if seq in self.duplicate:
            self._write(frame)

    def _paced_loop(self) -> None:
        run_paced(self._stop, 1.0 / self.physics.sample_rate, self._paced_tick, self._stalled)

    def _stalled(self) -> None:
        self.stalls += 1

    def _paced_tick(self) -> None:
        with self.physics.lock:
                if self.running and self.clock_source == dq.Clock.INTERNAL:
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
