"""An independent CiA 408 valve for the tests: canopen's ``LocalNode`` built from the valve's EDS.

The host (:mod:`shakerlab.drivers.canbus`) and this device agree only through the bus:
nothing here imports :mod:`shakerlab.drivers.cia408` or the virtual valves of
:mod:`shakerlab.drivers.virtual`. The object dictionary, the SDO server, the PDO maps
(configured by the host over SDO, read back from the node's own dictionary when it is
started), the EMCY producer and the heartbeat producer (started by the library when
0x1017 is written) are canopen's. Written here, from the profile text:

* the device state machine of CiA 408 (the Moog ACV manual B99224-DV018-D-211, ch. 5.2,
  Fig. 19): states and their status-word codes R M H D, the control-word bits D H M R
  requesting INIT / DISABLED / HOLD / ACTIVE one rung at a time, fault reset on the
  rising edge of R without raising the state, lowering allowed in the fault states;
* axis position control (ch. 6.2.5): in ACTIVE the demand is the bus setpoint 0x6600:1
  latched at each SYNC (synchronous RPDO); leaving ACTIVE, and in HOLD and FAULT_HOLD, a
  stop trajectory (velocity and acceleration limited) takes the demand to the hold
  setpoint 0x6614:1; positions are INT32 counts of 10**prefix m (0x6600:3);
* setpoint deadline monitoring: RPDO1's event timer 0x1400:5 (CiA 301); no setpoint for
  that long in ACTIVE is a fault: EMCY 0x8250 (RPDO timeout), FAULT_HOLD, stop trajectory;
* device mode 0x6042 = 1 (setpoint via bus) and control mode 0x6043 = 9 (axis position
  control) are the only values this valve accepts (SDO abort 0x06090030 otherwise).

The axis the valves drive is the simulated rig (:class:`~shakerlab.drivers.virtual.VirtualPhysics`)
and the accelerometers come from the virtual DAQ, sampled on every SYNC: the plant and
the DAQ are not what this emulation is independent of. Clock: lockstep only -- rig time
is the SYNC count; the heartbeats are the library's, on the wall clock.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import canopen
import numpy as np

# ------------------------------------------------------------------ the profile, from its text
#: status-word bits 3..0 (R M H D) of each state
STATUS_CODE = {"NOT_READY": 0b0000, "INIT": 0b1000, "DISABLED": 0b1001, "HOLD": 0b1011, "ACTIVE": 0b1111,
               "FAULT_REACTION": 0b0111, "FAULT_DISABLED": 0b0001, "FAULT_HOLD": 0b0011, "FAULT_INIT": 0b0000}
RAMP_RUNNING = 1 << 9                      #: status word bit 9
D_BIT, H_BIT, M_BIT, R_BIT = 1, 2, 4, 8   #: control word bits 0..3
LADDER = ["INIT", "DISABLED", "HOLD", "ACTIVE"]
CLEARED = {"FAULT_INIT": "INIT", "FAULT_DISABLED": "DISABLED", "FAULT_HOLD": "HOLD"}
EMCY_RPDO_TIMEOUT = 0x8250                 #: CiA 301 "RPDO timeout"
ABORT_VALUE_RANGE = 0x06090030             #: CiA 301 SDO abort "value range of parameter exceeded"
NMT_RESET_NODE, NMT_RESET_COMMUNICATION, NMT_ENTER_PREOPERATIONAL = 0x81, 0x82, 0x80

#: the valve's own stop trajectory (a property of this valve, not of the host): m/s, m/s^2
STOP_VELOCITY = 0.1
STOP_ACCELERATION = 5.0

DEFAULT_EDS = Path(__file__).resolve().parents[2] / "rigs" / "valves" / "shakerlab-valve.eds"


def requested(cw: int) -> str:
    """The state the D H M bits of a control word request."""
    if not cw & D_BIT:
        return "INIT"
    if not cw & H_BIT:
        return "DISABLED"
    return "ACTIVE" if cw & M_BIT else "HOLD"


class LocalNodeValve:
    """One axis-position valve: a :class:`canopen.LocalNode` plus its state machine and position loop."""

    def __init__(self, net: LocalNodeValves, node_id: int, leg: int) -> None:
        self.net = net
        self.id = node_id
        self.leg = leg
        od = canopen.import_od(str(net.eds), node_id)
        if net.device_type is not None:
            od[0x1000].default = net.device_type
        self.local = canopen.LocalNode(node_id, od)
        self.lsb = 10.0 ** int(od[0x6600][3].default)        # m per count of 0x6600 / 0x6601
        self.local.add_write_callback(self._on_write)
        self.local.add_read_callback(self._on_read)
        self.state = "NOT_READY"
        self.log: list[str] = []                # states entered, in order
        self.emcy_codes: list[int] = []
        self._reset_bit = False
        self.demand = 0.0                       # m, the position loop's demand
        self.velocity = 0.0                     # m/s of the demand
        self.actual = 0.0
        self.pending: int | None = None         # counts received since the last SYNC
        self.setpoint = 0.0                     # m, latched
        self.last_setpoint = 0.0                # rig time of the last RPDO1
        self.ramping = False
        self.tpdo_every = 0
        self.tpdo_start = 1

    # ------------------------------------------------------------- object dictionary hooks
    def _on_read(self, index: int, subindex: int, od: Any) -> int | None:
        if index == 0x6041:
            return self.status_word()
        if index == 0x6601 and subindex == 1:
            return round(self.actual / self.lsb)
        return None

    def _on_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        value = od.decode_raw(data)
        if index == 0x6042 and value != 1:
            raise canopen.SdoAbortedError(ABORT_VALUE_RANGE)
        if index == 0x6043 and value != 9:
            raise canopen.SdoAbortedError(ABORT_VALUE_RANGE)
        if index == 0x6040:
            self.command(int(value))

    def hold_setpoint(self) -> float:
        return int(self.local.sdo[0x6614][1].raw) * self.lsb

    # ------------------------------------------------------------- state machine
    def status_word(self) -> int:
        return STATUS_CODE[self.state] | (RAMP_RUNNING if self.ramping else 0)

    def _enter(self, state: str) -> None:
        old = self.state
        self.state = state
        self.log.append(state)
        if old == "ACTIVE" and state != "ACTIVE":
            self.ramping = True                 # the stop trajectory from the present demand
        if state == "ACTIVE":
            self.ramping = False
            self.setpoint = self.demand         # bumpless until the next SYNC latches one
            self.pending = None
            self.last_setpoint = self.net.time
        if old.startswith("FAULT") and not state.startswith("FAULT"):
            self.local.emcy.reset()

    def command(self, cw: int) -> None:
        edge = bool(cw & R_BIT) and not self._reset_bit
        self._reset_bit = bool(cw & R_BIT)
        want = requested(cw)
        if self.state in ("NOT_READY", "FAULT_REACTION"):
            return
        if self.state.startswith("FAULT"):
            if self.state == "FAULT_HOLD" and want in ("DISABLED", "INIT"):
                self._enter("FAULT_DISABLED")
            if self.state == "FAULT_DISABLED" and want == "INIT":
                self._enter("FAULT_INIT")
            if edge:
                self._enter(CLEARED[self.state])
            return
        level, target = LADDER.index(self.state), LADDER.index(want)
        while level != target:
            level += 1 if target > level else -1
            self._enter(LADDER[level])

    def fault(self, code: int) -> None:
        if self.state.startswith("FAULT") or self.state == "NOT_READY":
            return
        self.emcy_codes.append(code)
        self.local.emcy.send(code, 0x11)
        before = self.state
        self._enter("FAULT_REACTION")
        self._enter("FAULT_HOLD" if before in ("HOLD", "ACTIVE") else
                    "FAULT_DISABLED" if before == "DISABLED" else "FAULT_INIT")
        if before == "ACTIVE":
            self.ramping = True

    # ------------------------------------------------------------- NMT and PDOs
    def boot(self) -> None:
        """(Re)initialised: communication parameters back to the EDS, boot-up message,
        PRE-OPERATIONAL and the heartbeat of 0x1017 -- the last three the library's."""
        for index in [i for i in self.local.data_store if 0x1000 <= i < 0x2000]:
            del self.local.data_store[index]
        self.local.nmt.send_command(NMT_RESET_COMMUNICATION)     # INITIALISING: the boot-up message
        self.local.nmt.send_command(NMT_ENTER_PREOPERATIONAL)    # and the heartbeat service
        if self.state == "NOT_READY":
            self._enter("INIT")

    def started(self) -> None:
        """OPERATIONAL: take the PDO configuration the host wrote into the dictionary."""
        self.local.rpdo.read()
        self.local.tpdo.read()
        self.local.rpdo[1].add_callback(self._on_setpoint)
        self.local.rpdo[2].add_callback(self._on_control)
        comm = self.local.sdo[0x1800]
        self.tpdo_every = int(comm[2].raw)
        self.tpdo_start = int(comm[6].raw)

    def stopped(self) -> None:
        for pdo in (self.local.rpdo[1], self.local.rpdo[2]):
            pdo.callbacks.clear()
            if pdo.enabled:
                self.net.network.unsubscribe(pdo.cob_id, pdo.on_message)
        self.tpdo_every = 0
        if self.state == "ACTIVE":
            self._enter("HOLD")

    def _mapped(self, pdo: Any, index: int, sub: int) -> Any:
        return next((v for v in pdo.map if v.index == index and v.subindex == sub), None)

    def _on_setpoint(self, pdo: Any) -> None:
        var = self._mapped(pdo, 0x6600, 1)
        if var is not None:
            self.pending = int(var.raw)
            self.last_setpoint = self.net.time

    def _on_control(self, pdo: Any) -> None:
        var = self._mapped(pdo, 0x6040, 0)
        if var is not None:
            self.command(int(var.raw))

    # ------------------------------------------------------------- one SYNC period
    def latch(self) -> None:
        if self.pending is not None:
            self.setpoint = self.pending * self.lsb
            self.pending = None

    def next_demand(self, dt: float) -> float:
        """The demand for the next sample: the setpoint (ACTIVE) or the stop trajectory."""
        if self.state == "ACTIVE":
            self.velocity = (self.setpoint - self.demand) / dt
            self.demand = self.setpoint
        elif self.ramping:
            self._ramp(self.hold_setpoint(), dt)
        elif self.state in ("HOLD", "FAULT_HOLD"):
            self.demand = self.hold_setpoint()
        return self.demand

    def _ramp(self, target: float, dt: float) -> None:
        """Brake and approach ``target`` within STOP_VELOCITY and STOP_ACCELERATION."""
        gap = target - self.demand
        v_stop = math.copysign(min(STOP_VELOCITY, math.sqrt(2.0 * STOP_ACCELERATION * abs(gap))), gap)
        dv = max(-STOP_ACCELERATION * dt, min(STOP_ACCELERATION * dt, v_stop - self.velocity))
        self.velocity += dv
        self.demand += self.velocity * dt
        # within one sample's braking of the target: there
        if abs(target - self.demand) <= STOP_ACCELERATION * dt * dt and abs(self.velocity) <= STOP_ACCELERATION * dt:
            self.demand, self.velocity, self.ramping = target, 0.0, False

    def monitor(self, actual: float) -> None:
        self.actual = actual
        timeout = int(self.local.sdo[0x1400][5].raw) / 1000.0
        if self.state == "ACTIVE" and timeout > 0 and self.net.time - self.last_setpoint > timeout:
            self.fault(EMCY_RPDO_TIMEOUT)

    def transmit(self, counter: int) -> None:
        if not self.tpdo_every or self.local.nmt.state != "OPERATIONAL" or (counter - self.tpdo_start) % self.tpdo_every:
            return
        pdo = self.local.tpdo[1]
        for var in pdo.map:
            if (var.index, var.subindex) == (0x6041, 0):
                var.raw = self.status_word()
            elif (var.index, var.subindex) == (0x6601, 1):
                var.raw = round(self.actual / self.lsb)
        pdo.transmit()


class LocalNodeValves:
    """Six :class:`LocalNodeValve` on a python-can virtual bus, stepping the simulated rig on each SYNC.

    Called like :class:`shakerlab.drivers.virtual_valves.VirtualValveNetwork` (the ``valve_network``
    factory of the ``can`` backend); ``eds`` and ``device_type`` (a 0x1000 override) are
    bound with :func:`functools.partial`.
    """

    def __init__(self, rig: Any, physics: Any, *, channel: str, clock: str = "lockstep", node_ids: Any = None,
                 daq: Any = None, eds: str | Path = DEFAULT_EDS, device_type: int | None = None) -> None:
        if clock != "lockstep":
            raise ValueError("the LocalNode valves run lockstep only (rig time = SYNC count)")
        self.rig = rig
        self.physics = physics
        self.channel = channel
        self.daq = daq
        self.eds = Path(eds)
        self.device_type = device_type
        self.fs = float(rig.sample_rate)
        ids = list(node_ids if node_ids is not None else rig.hardware.valve_node_ids)
        self.nodes = [LocalNodeValve(self, nid, leg) for leg, nid in enumerate(ids)]
        self.network: Any = None
        self.syncs = 0
        self._last_response: Any = None

    @property
    def time(self) -> float:
        """s of rig time: SYNCs received / rate."""
        return self.syncs / self.fs

    def node(self, node_id: int) -> LocalNodeValve:
        return next(n for n in self.nodes if n.id == node_id)

    def start(self) -> LocalNodeValves:
        import can

        self.network = canopen.Network(can.Bus(interface="virtual", channel=self.channel))
        for node in self.nodes:
            self.network.add_node(node.local)
        self.network.subscribe(0x000, self._on_nmt)
        self.network.subscribe(0x080, self._on_sync)
        self.network.connect()
        for node in self.nodes:
            node.boot()
        return self

    def stop(self) -> None:
        if self.network is not None:
            for node in self.nodes:
                node.local.nmt.stop_heartbeat()
            self.network.disconnect()
            self.network = None

    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        # the library's NMT slave has taken the state already (it is subscribed first)
        if len(data) < 2:
            return
        cmd, target = data[0], data[1]
        for node in self.nodes:
            if target not in (0, node.id):
                continue
            if cmd in (NMT_RESET_NODE, NMT_RESET_COMMUNICATION):
                node.stopped()
                node.boot()
            elif node.local.nmt.state == "OPERATIONAL":
                node.started()
            else:
                node.stopped()

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        counter = data[0] if len(data) else 0
        self.syncs += 1
        dt = 1.0 / self.fs
        for node in self.nodes:
            node.latch()
        row = np.array([node.next_demand(dt) for node in self.nodes])
        self.physics.set_valves_active(any(n.state in ("HOLD", "ACTIVE", "FAULT_HOLD") for n in self.nodes))
        self._last_response = self.physics.step(row)
        pos = self.physics.leg_positions
        for node in self.nodes:
            node.monitor(float(pos[node.leg]))
        if self.daq is not None:
            self.daq.trigger(self._last_response)
        for node in self.nodes:
            node.transmit(counter)



__all__ = ["DEFAULT_EDS", "LocalNodeValve", "LocalNodeValves"]
