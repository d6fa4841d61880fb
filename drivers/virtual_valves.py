"""Six virtual CiA 408 valve nodes on python-can's virtual bus, on the shared
:class:`~shakerlab.drivers.virtual.VirtualPhysics` (the clocks and how valve states map
onto the physics: :mod:`shakerlab.drivers.virtual`).

The host's :mod:`.canbus` backend talks to them exactly as to the hardware, in CANopen
frames; nothing here is reachable from the host except through those bytes (fault
injection hooks aside, which tests use).
"""

from __future__ import annotations

import os
import struct
import threading
import time
from collections import deque
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from shakerlab.drivers import cia408 as c4
from shakerlab.drivers.ramps import ramp_home
from shakerlab.drivers.streaming import RAMP_SHAPE
from shakerlab.drivers.virtual import (
    LATCH_DEPTH,
    LOCKSTEP,
    PACED,
    RPDO_COB_IDS,
    VALVE_EDS,
    FloatArray,
    VirtualCanBus,
    VirtualPhysics,
    check_clock,
    run_paced,
    send_frame,
)

if TYPE_CHECKING:
    from shakerlab.drivers.virtual_daq import VirtualDaq
    from shakerlab.rig import Rig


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
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_response: FloatArray | None = None
        self._rx_realtime = False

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
        run_paced(self._stop, self.physics, self._tick)
