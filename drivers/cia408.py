"""CiA 408 (CANopen device profile fluid power) protocol meaning for the valve nodes.

Protocol only (pymeasure's split): object indices, the device state machine, the
control/status words, the PDO layout and its byte encoding, frame sizes and bus load.
Bytes move in :mod:`.canbus` (host) and :mod:`.virtual` (devices); both use this module,
so host and devices cannot disagree about meaning.

Sources
-------
* CiA 408 is a CAN in Automation profile (the VDMA fluid-power profile); the object
  indices, state names and control-word bits below follow the profile as documented
  in the Moog *ACV with CANopen bus interface* user manual B99224-DV018-D-211 Rev. A
  (Oct. 2018): ch. 5.2 device state machine (Fig. 19: states and RMHD status codes;
  table of transitions TR2-TR15 caused by the control word, fault reset on the rising
  edge of the reset bit), ch. 5.2.3 status word bits (0 D, 1 H, 2 M, 3 R; 9 ramp
  running; 10 limit touched; 11 control deviation), ch. 6.2.1 0x6042 device mode
  (1 = setpoint via bus), ch. 6.2.3 0x6300/0x6301/0x6314 spool setpoint / actual / hold
  setpoint, ch. 6.2.5 0x6600 axis position setpoint, 0x6614 position hold setpoint
  (effective in HOLD and FAULT_HOLD) and the stop trajectory generated on leaving
  ACTIVE, ch. 7.14 0x6601 position actual value, 0x6610 position demand value; the
  control-mode list of its Table 33 (1 spool position open loop, 2 spool position
  closed loop, 5 p/Q, 7 axis velocity, 9 axis position control). The same manual's
  prose calls the axis position mode "8" in one place; we follow the table (9).
* CiA 301 (application layer): NMT command codes, SDO expedited transfer, PDO
  communication parameters 0x1400/0x1800 (sub 1 COB-ID, sub 2 transmission type,
  sub 5 event timer = RPDO deadline monitoring, sub 6 SYNC start value), mapping
  0x1600/0x1A00 including dummy entries (data-type indices 0x0002-0x0007), SYNC with
  counter (0x1019 overflow 240), heartbeat producer 0x1017, EMCY error codes 0x8130
  (heartbeat / life guard error), 0x8250 (RPDO timeout), and 0x8611 (following error,
  shared with CiA 402).
* Frame sizes: CAN 2.0A data frame = 47 + 8 n bits plus stuff bits; the worst case
  adds floor((34 + 8 n - 1) / 4) stuff bits (Davis, Burns, Bril, Lukkien, "Controller
  Area Network (CAN) schedulability analysis", Real-Time Systems 35, 2007, eq. 1).

Valve profiles (rig file ``[hardware] valve_profile``, :data:`PROFILES`)
-------------------------------------------------------------------------
``cia408`` (default)
    the objects every CiA 408 axis-position valve has: 0x6600 sub 1 axis position
    setpoint and 0x6601 sub 1 actual value, INTEGER32 in the unit of their sub 2 (unit,
    CiA 303-2: 0x01 metre) and sub 3 (prefix, a power of ten: -9 nano); the host reads
    unit and prefix from the device, and the RPDO mapping entry 0x66000120 is the one
    of the Moog manual's ch. 6.2.5 (0x3330 default).
``shakerlab16``
    devices with the manufacturer-specific 16-bit interface (modelled on the Moog
    16-bit-to-32-bit setpoint scaling): 0x2200 sub 1 INT16 setpoint, 0x2201 sub 1 INT16
    actual value, 0x2202 sub 1 U8 SYNC counter of the cycle a TPDO was sampled in; the
    scale is the rig's ``controller.setpoint_bits`` over the stroke.

Both: 0x2100 stop-trajectory limits are written only to a device whose EDS has them.

PDO layout at 800 Hz (:class:`PdoLayout`, :func:`bus_load`; worst-case bits of Davis et al.)
-------------------------------------------------------------------------------------------
=========  =============  =====  ================================================  =====
frame      COB-ID         bytes  content                                           bits
=========  =============  =====  ================================================  =====
SYNC       0x080          1      SYNC counter 1..240, every cycle                  65
``cia408``
CTRL       0x210          2      U16 0x6040 control word, all nodes, on change     (75)
SETP-A..C  0x211-0x213    8      INT32 0x6600:1 of legs 1-2, 3-4, 5-6 (dummy-      3 x 135
                                 mapped slots, CiA 301 dummy 0x0004 INT32)
TPDO1      0x180+id       6      U16 0x6041 status, INT32 0x6601:1 actual, every   3 x 115
                                 2nd SYNC, legs 1-3 on odd, 4-6 on even counts
           cyclic                                                                  815
``shakerlab16``
SETP-A/B   0x210, 0x211   8, 4   INT16 0x2200:1 of legs 1-4, 5-6 (dummy-mapped)    135 + 95
CTRL       0x212          2      U16 0x6040 control word, all nodes, on change     (75)
TPDO1      0x180+id       5      status, INT16 0x2201:1 actual, U8 0x2202:1        3 x 105
           cyclic                                                                  610
both
HB         0x700+id       1      heartbeat, 100 ms                                 6 x 65 / 0.1 s
EMCY       0x080+id       8      on faults
=========  =============  =====  ================================================  =====

At 800 Hz and 1 Mbit/s the standard profile occupies 815 x 800 + 3900 = 655 900 bit/s,
65.6 % worst case (53.8 % + 0.3 % without stuff bits); the 16-bit one 49.2 %. Six INT32
setpoints *and* six actuals every cycle (1160 bits, 93.2 %) do not fit 70 %: the actuals
come every 2nd SYNC (400 Hz; they are monitoring, the response comes from the DAQ). A
device without INT32 dummy mapping (EDS ``[DummyUsage] Dummy0004=0``) needs a frame per
node (``PdoLayout(shared=False)``: 980 bits, 78.8 %), which 1 Mbit/s carries up to
:func:`max_rate` = 710 Hz: the host refuses such a rig at 800 Hz before opening the bus
and names the rate it carries.

Setpoints take effect at the next SYNC (synchronous RPDO, transmission type 1); every
node runs deadline monitoring on SETP (event timer, 40 ms by default): no setpoint for that long
while ACTIVE is a fault -> FAULT_HOLD -> stop trajectory to the hold setpoint (home).

The EDS (CiA 306) of each node (rig file ``valve_eds``) is read with canopen
(:func:`load_eds`) and checked against the profile (:func:`check_eds`) before the bus is
used; ``rigs/valves/shakerlab-valve.eds`` is the EDS of the virtual valve.
"""

from __future__ import annotations

import enum
import functools
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from shakerlab.rig import Rig

# ------------------------------------------------------------------ object dictionary
DEVICE_TYPE = 0x1000            #: U32; low word 408 (0x0198) for a CiA 408 device
ERROR_REGISTER = 0x1001         #: U8
SYNC_COUNTER_OVERFLOW = 0x1019  #: U8, 2..240
HEARTBEAT_PRODUCER_TIME = 0x1017  #: U16 ms
RPDO_COMM = 0x1400              #: + n-1; sub 1 COB-ID, 2 transmission type, 5 event timer (ms)
RPDO_MAP = 0x1600
TPDO_COMM = 0x1800              #: sub 1 COB-ID, 2 transmission type, 6 SYNC start value
TPDO_MAP = 0x1A00

CONTROL_WORD = 0x6040           #: U16
STATUS_WORD = 0x6041            #: U16
DEVICE_MODE = 0x6042            #: I8
CONTROL_MODE = 0x6043           #: I8
SPOOL_SETPOINT = 0x6300         #: sub 1 I16 (valve spool position, not used for axis control)
SPOOL_ACTUAL = 0x6301           #: sub 1 I16
AXIS_POSITION_SETPOINT = 0x6600   #: sub 1 I32 setpoint, sub 2 U8 unit, sub 3 I8 prefix
AXIS_POSITION_ACTUAL = 0x6601     #: sub 1 I32 actual value, sub 2 unit, sub 3 prefix
AXIS_POSITION_DEMAND = 0x6610     #: sub 1 I32
AXIS_POSITION_HOLD_SETPOINT = 0x6614  #: sub 1 I32 (hold setpoint: home = 0)
IDENTITY = 0x1018               #: sub 1 vendor id, 2 product code, 3 revision, 4 serial (U32)

STOP_TRAJECTORY = 0x2100        #: sub 1 U32 max velocity um/s, sub 2 U32 max acceleration mm/s^2
SETPOINT_16 = 0x2200            #: sub 1 I16, axis position setpoint, 16-bit interface
ACTUAL_16 = 0x2201              #: sub 1 I16, axis position actual value, 16-bit interface
CYCLE_COUNTER = 0x2202          #: sub 1 U8, SYNC counter of the cycle the TPDO was sampled in

DEVICE_PROFILE_408 = 408
DEVICE_MODE_BUS = 1             #: setpoint input via bus
DEVICE_MODE_LOCAL = 2
CONTROL_MODE_AXIS_POSITION = 9  #: axis position control, closed loop


#: CiA 301 dummy-mapping entries (data-type index, 0, bit length)
DUMMY_INT16 = 0x00030010
DUMMY_INT32 = 0x00040020

#: CiA 303-2 unit code of the metre (sub 2 of the position objects)
UNIT_METRE = 0x01

# EMCY error codes (CiA 301 / CiA 402 / CiA 408)
EMCY_HEARTBEAT = 0x8130
EMCY_RPDO_TIMEOUT = 0x8250
EMCY_FOLLOWING_ERROR = 0x8611
EMCY_RESET = 0x0000

SYNC_COB_ID = 0x080
SETPOINT_COB_IDS = (0x210, 0x211)
CONTROL_COB_ID = 0x212
TPDO1_BASE = 0x180
EMCY_BASE = 0x080
HEARTBEAT_BASE = 0x700
SDO_RX_BASE = 0x600             #: client -> server (node receives)
SDO_TX_BASE = 0x580
NMT_COB_ID = 0x000

NMT_START = 0x01
NMT_STOP = 0x02
NMT_PREOPERATIONAL = 0x80
NMT_RESET_NODE = 0x81
NMT_RESET_COMMUNICATION = 0x82
NMT_STATE_OPERATIONAL = 0x05
NMT_STATE_PREOPERATIONAL = 0x7F
NMT_STATE_STOPPED = 0x04
NMT_STATE_BOOTUP = 0x00

# control word bits
CW_DISABLED = 1 << 0            #: D
CW_HOLD = 1 << 1                #: H
CW_ACTIVE = 1 << 2              #: M (device mode active)
CW_RESET = 1 << 3               #: R: reset fault, on its rising edge

# status word bits beyond the state code
SW_LOCAL = 1 << 4
SW_RAMP_RUNNING = 1 << 9
SW_LIMIT_TOUCHED = 1 << 10
SW_CONTROL_DEVIATION = 1 << 11


class DeviceState(enum.Enum):
    """States of the CiA 408 device state machine (the valve's, not NMT's)."""

    NOT_READY = "NOT_READY"
    INIT = "INIT"
    DISABLED = "DISABLED"
    HOLD = "HOLD"
    ACTIVE = "ACTIVE"
    FAULT_REACTION = "FAULT_REACTION"
    FAULT_INIT = "FAULT_INIT"
    FAULT_DISABLED = "FAULT_DISABLED"
    FAULT_HOLD = "FAULT_HOLD"

    @property
    def is_fault(self) -> bool:
        return self.name.startswith("FAULT")

    @property
    def follows_hold_setpoint(self) -> bool:
        """Closed loop active on the hold setpoint (HOLD and FAULT_HOLD)."""
        return self in (DeviceState.HOLD, DeviceState.FAULT_HOLD)


#: status-word bits 3..0 (R M H D) of each state (Moog B99224-DV018, Fig. 19)
STATE_CODE: dict[DeviceState, int] = {
    DeviceState.NOT_READY: 0b0000,
    DeviceState.INIT: 0b1000,
    DeviceState.DISABLED: 0b1001,
    DeviceState.HOLD: 0b1011,
    DeviceState.ACTIVE: 0b1111,
    DeviceState.FAULT_REACTION: 0b0111,
    DeviceState.FAULT_INIT: 0b0000,     # shares the code of NOT_READY
    DeviceState.FAULT_DISABLED: 0b0001,
    DeviceState.FAULT_HOLD: 0b0011,
}
_CODE_STATE = {code: st for st, code in STATE_CODE.items() if st is not DeviceState.FAULT_INIT}

#: level of the non-fault states (requests move along this ladder one rung at a time)
_LADDER = (DeviceState.INIT, DeviceState.DISABLED, DeviceState.HOLD, DeviceState.ACTIVE)
_FAULT_OF = {
    DeviceState.INIT: DeviceState.FAULT_INIT,
    DeviceState.DISABLED: DeviceState.FAULT_DISABLED,
    DeviceState.HOLD: DeviceState.FAULT_HOLD,
}
_CLEAR_OF = {v: k for k, v in _FAULT_OF.items()}


def control_word(target: DeviceState, *, reset: bool = False) -> int:
    """The control word requesting ``target`` (INIT, DISABLED, HOLD or ACTIVE), R bit optional."""
    bits = {
        DeviceState.INIT: 0,
        DeviceState.DISABLED: CW_DISABLED,
        DeviceState.HOLD: CW_DISABLED | CW_HOLD,
        DeviceState.ACTIVE: CW_DISABLED | CW_HOLD | CW_ACTIVE,
    }
    try:
        cw = bits[target]
    except KeyError:
        raise ValueError(f"a control word cannot request {target.value}") from None
    return cw | (CW_RESET if reset else 0)


def requested_state(cw: int) -> DeviceState:
    """The non-fault state the M H D bits of a control word ask for."""
    if cw & CW_DISABLED == 0:
        return DeviceState.INIT
    if cw & CW_HOLD == 0:
        return DeviceState.DISABLED
    if cw & CW_ACTIVE == 0:
        return DeviceState.HOLD
    return DeviceState.ACTIVE


def status_word(state: DeviceState, *, ramp_running: bool = False, limit_touched: bool = False,
                control_deviation: bool = False) -> int:
    """The status word of a device in ``state`` with the given condition bits."""
    sw = STATE_CODE[state]
    if ramp_running:
        sw |= SW_RAMP_RUNNING
    if limit_touched:
        sw |= SW_LIMIT_TOUCHED
    if control_deviation:
        sw |= SW_CONTROL_DEVIATION
    return sw


def decode_status_word(sw: int) -> DeviceState:
    """The device state a status word reports (code 0000 reads as NOT_READY / FAULT_INIT)."""
    code = sw & 0x0F
    try:
        return _CODE_STATE[code]
    except KeyError:
        raise ValueError(f"status word 0x{sw:04X}: state bits {code:04b} are not a CiA 408 state") from None


#: transitions by name: (from, to) -- numbering of Moog B99224-DV018 Fig. 19
TRANSITIONS: dict[str, tuple[DeviceState, DeviceState]] = {
    "TR1": (DeviceState.NOT_READY, DeviceState.INIT),
    "TR2": (DeviceState.INIT, DeviceState.DISABLED),
    "TR3": (DeviceState.DISABLED, DeviceState.HOLD),
    "TR4": (DeviceState.HOLD, DeviceState.ACTIVE),
    "TR5": (DeviceState.ACTIVE, DeviceState.HOLD),
    "TR6": (DeviceState.HOLD, DeviceState.DISABLED),
    "TR7": (DeviceState.DISABLED, DeviceState.INIT),
    "TR8": (DeviceState.ACTIVE, DeviceState.FAULT_REACTION),   # from any state; logged per origin
    "TR9": (DeviceState.FAULT_REACTION, DeviceState.FAULT_HOLD),
    "TR10": (DeviceState.FAULT_DISABLED, DeviceState.DISABLED),
    "TR11": (DeviceState.FAULT_HOLD, DeviceState.HOLD),
    "TR12": (DeviceState.FAULT_REACTION, DeviceState.FAULT_DISABLED),
    "TR13": (DeviceState.FAULT_REACTION, DeviceState.FAULT_INIT),
    "TR14": (DeviceState.FAULT_INIT, DeviceState.INIT),
    "TR15": (DeviceState.FAULT_HOLD, DeviceState.FAULT_DISABLED),
    "TR16": (DeviceState.FAULT_DISABLED, DeviceState.FAULT_INIT),
}
_BY_PAIR = {pair: name for name, pair in TRANSITIONS.items() if name != "TR8"}


@dataclass
class StateMachine:
    """The device side of the CiA 408 state machine (one valve).

    :meth:`command` applies a control word: every transition between the actual and
    the requested state is taken, one rung at a time (INIT - DISABLED - HOLD - ACTIVE);
    in a fault state the control word can only lower the state (TR15, TR16) or, on the
    rising edge of the reset bit, clear the fault (TR10, TR11, TR14) -- the reset never
    raises the state in the same control word. :meth:`fault` runs TR8 and the fault
    reaction (TR9 to FAULT_HOLD from HOLD/ACTIVE, TR12 to FAULT_DISABLED from DISABLED,
    TR13 to FAULT_INIT otherwise). ``log`` lists the transitions taken, by name.
    """

    state: DeviceState = DeviceState.NOT_READY
    log: list[str] = field(default_factory=list)
    _last_reset_bit: bool = False

    def _go(self, new: DeviceState, name: str | None = None) -> None:
        self.log.append(name or _BY_PAIR[(self.state, new)])
        self.state = new

    def boot(self) -> DeviceState:
        """Initialisation finished (TR1)."""
        if self.state is DeviceState.NOT_READY:
            self._go(DeviceState.INIT)
        return self.state

    def command(self, cw: int) -> DeviceState:
        """Apply control word ``cw`` and return the resulting state."""
        reset_edge = bool(cw & CW_RESET) and not self._last_reset_bit
        self._last_reset_bit = bool(cw & CW_RESET)
        want = requested_state(cw)
        st = self.state
        if st is DeviceState.NOT_READY or st is DeviceState.FAULT_REACTION:
            return st
        if st.is_fault:
            # lowering is allowed in the fault states
            if st is DeviceState.FAULT_HOLD and want in (DeviceState.DISABLED, DeviceState.INIT):
                self._go(DeviceState.FAULT_DISABLED)
            if self.state is DeviceState.FAULT_DISABLED and want is DeviceState.INIT:
                self._go(DeviceState.FAULT_INIT)
            if reset_edge:
                self._go(_CLEAR_OF[self.state])
            return self.state
        level = _LADDER.index(st)
        target = _LADDER.index(want)
        while level != target:
            level += 1 if target > level else -1
            self._go(_LADDER[level])
        return self.state

    def fault(self) -> DeviceState:
        """A fault was detected (TR8) and the fault reaction ran (TR9/TR12/TR13)."""
        st = self.state
        if st.is_fault or st is DeviceState.NOT_READY:
            return st
        self.log.append("TR8")
        self.state = DeviceState.FAULT_REACTION
        if st in (DeviceState.HOLD, DeviceState.ACTIVE):
            self._go(DeviceState.FAULT_HOLD)
        elif st is DeviceState.DISABLED:
            self._go(DeviceState.FAULT_DISABLED)
        else:
            self._go(DeviceState.FAULT_INIT)
        return self.state


# ------------------------------------------------------------------ scaling
@dataclass(frozen=True)
class PositionCodec:
    """Leg extension (m) <-> signed integer counts of a ``bits``-wide setpoint interface.

    ``lsb`` is m per count; values are rounded to the nearest count and saturate at
    the interface's range. :meth:`for_rig` spans the cylinder stroke with the rig's
    ``controller.setpoint_bits`` (the 16-bit profile); :meth:`from_unit` is the scale a
    CiA 408 device states for its INT32 position objects (unit, prefix).
    """

    lsb: float
    bits: int = 16

    @classmethod
    def for_rig(cls, rig: Rig, bits: int | None = None) -> PositionCodec:
        b = int(rig.controller.setpoint_bits if bits is None else bits)
        return cls(rig.count_step(b), b)

    @classmethod
    def from_unit(cls, unit: int, prefix: int, bits: int = 32) -> PositionCodec:
        """The codec of a position object in CiA 303-2 ``unit`` (must be the metre) x 10**``prefix``."""
        if unit != UNIT_METRE:
            raise ValueError(f"unit code 0x{unit:02X} is not the metre (0x{UNIT_METRE:02X})")
        if not -12 <= prefix <= 0:
            raise ValueError(f"prefix {prefix} (10**{prefix} m) is not a usable position resolution")
        return cls(10.0**prefix, bits)

    @functools.cached_property
    def limits(self) -> tuple[int, int]:
        return -(2 ** (self.bits - 1)), 2 ** (self.bits - 1) - 1

    def encode(self, x: np.ndarray | float) -> np.ndarray:
        lo, hi = self.limits
        return np.clip(np.rint(np.asarray(x, dtype=float) / self.lsb), lo, hi).astype(np.int64)

    def encode_one(self, x: float) -> int:
        """:meth:`encode` of one value, as a Python int (the per-frame path: no numpy overhead)."""
        lo, hi = self.limits
        return min(max(round(x / self.lsb), lo), hi)

    def decode(self, counts: np.ndarray | int) -> np.ndarray:
        return np.asarray(counts, dtype=np.int64) * self.lsb

    def quantize(self, x: np.ndarray | float) -> np.ndarray:
        return self.decode(self.encode(x))


def mapping_entry(index: int, sub: int, bits: int) -> int:
    """A PDO mapping entry (CiA 301): index << 16 | sub << 8 | bit length."""
    return (index << 16) | (sub << 8) | bits


def split_entry(entry: int) -> tuple[int, int, int]:
    """``(index, sub, bits)`` of a PDO mapping entry."""
    return entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF


# ------------------------------------------------------------------ profiles
@dataclass(frozen=True)
class ValveProfile:
    """The objects through which the host drives a valve (rig file ``valve_profile``).

    ``setpoint`` and ``actual`` are ``(index, sub)`` of the cyclic position objects,
    ``bits`` their width; ``counter`` the optional object a TPDO carries the SYNC counter
    in; ``base_cob_id`` the first setpoint frame's COB-ID, ``control_cob_id`` the
    broadcast control word's. ``scale`` is where the position resolution comes from:
    ``"device"`` (unit and prefix, sub 2 and 3 of the position objects, read by SDO) or
    ``"rig"`` (``controller.setpoint_bits`` over the stroke).
    """

    name: str
    setpoint: tuple[int, int]
    actual: tuple[int, int]
    bits: int
    base_cob_id: int
    control_cob_id: int
    counter: tuple[int, int] | None = None
    scale: str = "device"

    @property
    def dummy(self) -> int:
        """The CiA 301 dummy entry that skips one other leg's setpoint in a shared frame."""
        return DUMMY_INT16 if self.bits == 16 else DUMMY_INT32

    @property
    def setpoint_entry(self) -> int:
        return mapping_entry(*self.setpoint, self.bits)

    @property
    def tpdo_mapping(self) -> tuple[int, ...]:
        """TPDO1: status word, actual value (and the SYNC counter where the profile has one)."""
        entries = [mapping_entry(STATUS_WORD, 0, 16), mapping_entry(*self.actual, self.bits)]
        if self.counter is not None:
            entries.append(mapping_entry(*self.counter, 8))
        return tuple(entries)

    @property
    def tpdo_format(self) -> struct.Struct:
        return struct.Struct("<H" + ("h" if self.bits == 16 else "i") + ("B" if self.counter else ""))


CIA408 = ValveProfile("cia408", (AXIS_POSITION_SETPOINT, 1), (AXIS_POSITION_ACTUAL, 1), 32,
                      base_cob_id=0x211, control_cob_id=0x210)
SHAKERLAB16 = ValveProfile("shakerlab16", (SETPOINT_16, 1), (ACTUAL_16, 1), 16, base_cob_id=0x210,
                           control_cob_id=0x212, counter=(CYCLE_COUNTER, 1), scale="rig")
#: valve profiles by rig-file name
PROFILES: dict[str, ValveProfile] = {p.name: p for p in (CIA408, SHAKERLAB16)}

CONTROL_MAPPING = (mapping_entry(CONTROL_WORD, 0, 16),)
#: the 16-bit profile's frames (kept as names: the frame tests are written against them)
SETPOINT_COB_IDS = (0x210, 0x211)
CONTROL_COB_ID = SHAKERLAB16.control_cob_id
TPDO1_MAPPING = SHAKERLAB16.tpdo_mapping


# ------------------------------------------------------------------ PDO layout
@dataclass(frozen=True)
class PdoLayout:
    """Where each leg's setpoint sits in the setpoint frames, and the TPDO phase.

    ``shared`` frames carry ``64 // bits`` legs each (each node maps dummies before its
    own slot: the device must support the dummy entry); otherwise every leg has its own
    frame. ``slot(i) = (frame, offset)`` for leg ``i`` (0-based, rig drive order): the
    offset counts setpoint widths into frame ``cob_id(frame)``. TPDO1 of leg ``i`` is
    sent on SYNC counters with ``(counter - tpdo_start(i)) % every == 0``.
    """

    profile: ValveProfile = SHAKERLAB16
    n_legs: int = 6
    every: int = 2
    shared: bool = True

    @property
    def per_frame(self) -> int:
        return 64 // self.profile.bits if self.shared else 1

    @property
    def width(self) -> int:
        """Bytes of one setpoint."""
        return self.profile.bits // 8

    def slot(self, leg: int) -> tuple[int, int]:
        return divmod(leg, self.per_frame)

    @property
    def n_frames(self) -> int:
        return -(-self.n_legs // self.per_frame)

    def cob_id(self, frame: int) -> int:
        return self.profile.base_cob_id + frame

    @property
    def cob_ids(self) -> tuple[int, ...]:
        return tuple(self.cob_id(f) for f in range(self.n_frames))

    def frame_len(self, frame: int) -> int:
        return self.width * min(self.per_frame, self.n_legs - frame * self.per_frame)

    def tpdo_start(self, leg: int) -> int:
        """SYNC start value (0x1800 sub 6): first counter on which the leg's TPDO1 goes out."""
        part = -(-self.n_legs // self.every)
        return 1 + leg // part

    def tpdo_due(self, leg: int, counter: int) -> bool:
        return (counter - self.tpdo_start(leg)) % self.every == 0

    def rpdo_mapping(self, leg: int) -> list[int]:
        """0x1600 entries of leg ``leg``'s node: dummies before its own setpoint."""
        _, off = self.slot(leg)
        return [self.profile.dummy] * off + [self.profile.setpoint_entry]

    def pack_setpoints(self, counts: Sequence[int] | np.ndarray) -> list[tuple[int, bytes]]:
        """``(cob_id, data)`` of the setpoint frames for one cycle of ``n_legs`` counts."""
        vals = [int(c) for c in counts]
        code = "h" if self.profile.bits == 16 else "i"
        k = self.per_frame
        return [(self.cob_id(f), struct.pack(f"<{len(chunk)}{code}", *chunk))
                for f in range(self.n_frames) for chunk in (vals[f * k:(f + 1) * k],)]

    def unpack_setpoint(self, leg: int, data: bytes) -> int:
        _, off = self.slot(leg)
        return int(struct.unpack_from("<h" if self.profile.bits == 16 else "<i", data, self.width * off)[0])

    @property
    def tpdo_len(self) -> int:
        return self.profile.tpdo_format.size

    def pack_tpdo(self, status: int, actual_counts: int, counter: int) -> bytes:
        fmt = self.profile.tpdo_format
        if self.profile.counter is not None:
            return fmt.pack(status & 0xFFFF, int(actual_counts), counter & 0xFF)
        return fmt.pack(status & 0xFFFF, int(actual_counts))

    def unpack_tpdo(self, data: bytes) -> tuple[int, int]:
        """``(status word, actual counts)`` of a TPDO1."""
        fmt = self.profile.tpdo_format
        if len(data) != fmt.size:
            raise ValueError(f"TPDO1 has {len(data)} bytes, expected {fmt.size}")
        values = fmt.unpack(data)
        return int(values[0]), int(values[1])


TPDO1_FORMAT = SHAKERLAB16.tpdo_format   #: status word, actual position (16-bit counts), counter
SYNC_COUNTER_MAX = 240


def next_sync_counter(counter: int) -> int:
    """SYNC counter after ``counter``: 1, 2, ..., 240, 1, ... (CiA 301, 0x1019 = 240)."""
    return counter % SYNC_COUNTER_MAX + 1


# ------------------------------------------------------------------ frame bits and bus load
def _crc15(bits: Sequence[int]) -> int:
    crc = 0
    for b in bits:
        nxt = b ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if nxt:
            crc ^= 0x4599
    return crc


def frame_bits(arbitration_id: int, data: bytes) -> int:
    """Exact length in bits of a CAN 2.0A data frame on the wire, stuff bits included.

    Builds the frame's bits (SOF, 11-bit id, RTR, IDE, r0, DLC, data, CRC-15), counts
    the stuff bits the transmitter inserts after five equal bits, and adds the fixed
    tail (CRC delimiter, ACK slot and delimiter, 7-bit EOF, 3-bit intermission).
    """
    n = len(data)
    bits: list[int] = [0]
    bits += [(arbitration_id >> (10 - i)) & 1 for i in range(11)]
    bits += [0, 0, 0]
    bits += [(n >> (3 - i)) & 1 for i in range(4)]
    for byte in data:
        bits += [(byte >> (7 - i)) & 1 for i in range(8)]
    crc = _crc15(bits)
    bits += [(crc >> (14 - i)) & 1 for i in range(15)]
    stuffed = 0
    run_bit, run = bits[0], 1
    i = 1
    seq = list(bits)
    while i < len(seq):
        if seq[i] == run_bit:
            run += 1
        else:
            run_bit, run = seq[i], 1
        if run == 5:
            stuffed += 1
            # the stuff bit (complement) starts a new run
            run_bit, run = 1 - run_bit, 1
        i += 1
    return len(bits) + stuffed + 1 + 2 + 7 + 3


def frame_bits_worst(n_bytes: int) -> int:
    """Worst-case bits of a CAN 2.0A data frame with ``n_bytes`` of data (Davis et al. 2007)."""
    return 8 * n_bytes + 47 + (34 + 8 * n_bytes - 1) // 4


def frame_bits_nominal(n_bytes: int) -> int:
    """Bits of a CAN 2.0A data frame without stuff bits."""
    return 8 * n_bytes + 47


def bus_load(layout: PdoLayout, *, rate: float, bitrate: float, heartbeat_period: float = 0.1,
             worst_case: bool = True) -> dict[str, float]:
    """Share of ``bitrate`` the cyclic traffic of ``layout`` occupies at ``rate`` cycles/s.

    Returns bits per cycle and the load as a fraction, with and without the heartbeats.
    """
    size = frame_bits_worst if worst_case else frame_bits_nominal
    per_cycle: float = size(1)                                  # SYNC with counter
    per_cycle += sum(size(layout.frame_len(f)) for f in range(layout.n_frames))
    per_cycle += layout.n_legs / layout.every * size(layout.tpdo_len)
    cyclic = per_cycle * rate / bitrate
    hb = layout.n_legs * size(1) / heartbeat_period / bitrate
    return {"bits_per_cycle": per_cycle, "cyclic_load": cyclic, "heartbeat_load": hb,
            "load": cyclic + hb}


#: the share of the bit rate the cyclic traffic may take (the rest: SDO, EMCY, margins)
MAX_BUS_LOAD = 0.70


def max_rate(layout: PdoLayout, *, bitrate: float, limit: float = MAX_BUS_LOAD,
             heartbeat_period: float = 0.1) -> float:
    """The highest cycle rate (Hz) at which ``layout`` stays within ``limit`` of ``bitrate`` (worst case)."""
    one = bus_load(layout, rate=1.0, bitrate=bitrate, heartbeat_period=heartbeat_period)
    return (limit - one["heartbeat_load"]) / one["cyclic_load"]


# ------------------------------------------------------------------ EDS (CiA 306)
#: canopen data-type codes (CiA 301) by name, for messages
DATA_TYPE_NAMES = {0x01: "BOOLEAN", 0x02: "INTEGER8", 0x03: "INTEGER16", 0x04: "INTEGER32",
                   0x05: "UNSIGNED8", 0x06: "UNSIGNED16", 0x07: "UNSIGNED32", 0x09: "VISIBLE_STRING"}
_I8, _I16, _I32, _U8, _U16, _U32 = 0x02, 0x03, 0x04, 0x05, 0x06, 0x07


@dataclass(frozen=True)
class Need:
    """An object the host needs: ``(index, sub)``, data type, whether it writes it, whether a PDO maps it."""

    index: int
    sub: int
    data_type: int
    name: str
    write: bool = False
    pdo: bool = False

    @property
    def label(self) -> str:
        return f"0x{self.index:04X}:{self.sub}"


def _pdo_needs() -> list[Need]:
    needs = [Need(DEVICE_TYPE, 0, _U32, "device type"),
             Need(HEARTBEAT_PRODUCER_TIME, 0, _U16, "producer heartbeat time", write=True)]
    for n, what in ((0, "RPDO1"), (1, "RPDO2")):
        needs += [Need(RPDO_COMM + n, 1, _U32, f"{what} COB-ID", True),
                  Need(RPDO_COMM + n, 2, _U8, f"{what} transmission type", True),
                  Need(RPDO_MAP + n, 0, _U8, f"{what} number of mapped objects", True),
                  Need(RPDO_MAP + n, 1, _U32, f"{what} mapped object 1", True)]
    needs.append(Need(RPDO_COMM, 5, _U16, "RPDO1 event timer (deadline)", True))
    needs += [Need(TPDO_COMM, 1, _U32, "TPDO1 COB-ID", True), Need(TPDO_COMM, 2, _U8, "TPDO1 transmission type", True),
              Need(TPDO_COMM, 6, _U8, "TPDO1 SYNC start value", True),
              Need(TPDO_MAP, 0, _U8, "TPDO1 number of mapped objects", True)]
    needs += [Need(TPDO_MAP, i, _U32, f"TPDO1 mapped object {i}", True) for i in (1, 2)]
    needs += [Need(CONTROL_WORD, 0, _U16, "control word", True, pdo=True),
              Need(STATUS_WORD, 0, _U16, "status word", pdo=True),
              Need(DEVICE_MODE, 0, _I8, "device mode", True), Need(CONTROL_MODE, 0, _I8, "control mode", True)]
    return needs


def required_objects(profile: ValveProfile, layout: PdoLayout | None = None) -> list[Need]:
    """Every object the host reads, writes or maps for ``profile`` (and the layout's dummy, if shared)."""
    width = _I16 if profile.bits == 16 else _I32
    needs = _pdo_needs()
    needs.append(Need(profile.setpoint[0], profile.setpoint[1], width, "axis position setpoint", True, pdo=True))
    needs.append(Need(profile.actual[0], profile.actual[1], width, "axis position actual value", pdo=True))
    needs.append(Need(AXIS_POSITION_HOLD_SETPOINT, 1, _I32, "axis position hold setpoint", True))
    if profile.scale == "device":
        for index in (profile.setpoint[0], profile.actual[0]):
            needs += [Need(index, 2, _U8, "unit"), Need(index, 3, _I8, "prefix")]
    if profile.counter is not None:
        needs.append(Need(profile.counter[0], profile.counter[1], _U8, "SYNC counter", pdo=True))
    if len(profile.tpdo_mapping) > 2:
        needs.append(Need(TPDO_MAP, 3, _U32, "TPDO1 mapped object 3", True))
    if layout is not None and layout.shared and layout.per_frame > 1:
        needs.append(Need(profile.dummy >> 16, 0, profile.dummy >> 16, "dummy mapping entry (DummyUsage)"))
    return needs


def load_eds(path: str | Any, node_id: int) -> Any:
    """The :class:`canopen.ObjectDictionary` of the EDS at ``path`` for node ``node_id``.

    Raises ValueError naming the file when canopen cannot read it.
    """
    import canopen

    if not Path(path).is_file():
        raise ValueError(f"{path}: no such EDS file")
    try:
        return canopen.import_od(str(path), node_id)
    except Exception as exc:  # noqa: BLE001 - configparser, KeyError, ValueError...: one message
        raise ValueError(f"{path}: not a readable EDS ({type(exc).__name__}: {exc})") from None


def eds_entry(od: Any, index: int, sub: int) -> Any:
    """The OD variable ``index:sub`` of ``od`` or None."""
    from canopen import objectdictionary as odm

    try:
        obj = od[index]
    except KeyError:
        return None
    if isinstance(obj, (odm.ODRecord, odm.ODArray)):
        try:
            return obj[sub]
        except KeyError:
            return None
    return obj if sub == 0 else None


def check_eds(od: Any, profile: ValveProfile, layout: PdoLayout | None = None) -> list[str]:
    """The mismatches between the EDS ``od`` and what the host needs for ``profile`` (empty: fit)."""
    problems = []
    for need in required_objects(profile, layout):
        var = eds_entry(od, need.index, need.sub)
        if var is None:
            where = f"0x{need.index:04X}" if need.sub == 0 and need.index < 0x20 else need.label
            problems.append(f"object {where} ({need.name}) missing")
            continue
        if need.index < 0x20:           # a dummy entry: its presence is what matters
            continue
        if var.data_type != need.data_type:
            problems.append(f"object {need.label} ({need.name}) is "
                            f"{DATA_TYPE_NAMES.get(var.data_type, hex(var.data_type))}, expected "
                            f"{DATA_TYPE_NAMES[need.data_type]}")
        elif need.write and not var.writable:
            problems.append(f"object {need.label} ({need.name}) is not writable ({var.access_type})")
        elif not need.write and not var.readable:
            problems.append(f"object {need.label} ({need.name}) is not readable ({var.access_type})")
        elif need.pdo and not var.pdo_mappable:
            problems.append(f"object {need.label} ({need.name}) is not PDO-mappable")
    return problems


def data_type_size(data_type: int) -> int:
    """Bytes of a CiA 301 basic data type."""
    return {0x01: 1, 0x02: 1, 0x03: 2, 0x04: 4, 0x05: 1, 0x06: 2, 0x07: 4}[data_type]
