"""The CAN backend's valve nodes over SDO (:class:`~shakerlab.drivers.canbus.CanRig`): their
EDS files (CiA 306) and the PDO layout and bus load they allow, the live check of each
device against its EDS and the CiA 408 profile, the PDO mapping and device configuration
written before arming, and the probe that reads all of it without moving anything.

Functions of the :class:`~shakerlab.drivers.canbus.CanRig` whose nodes they configure; the
streaming, health checks and arming stay there.
"""

from __future__ import annotations

import functools
import struct
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from shakerlab.drivers import cia408 as c4
from shakerlab.drivers.base import RigState
from shakerlab.drivers.errors import RigFaultError, RigInterfaceError

if TYPE_CHECKING:

    from shakerlab.drivers.canbus import CanRig


#: NMT states in a heartbeat (CiA 301)
NMT_STATE_NAMES = {c4.NMT_STATE_BOOTUP: "BOOTUP", c4.NMT_STATE_STOPPED: "STOPPED",
                   c4.NMT_STATE_OPERATIONAL: "OPERATIONAL", c4.NMT_STATE_PREOPERATIONAL: "PRE-OPERATIONAL"}


class NodeView:
    """What the host knows about one valve node."""

    def __init__(self, node_id: int, leg: int, name: str) -> None:
        self.id = node_id
        self.leg = leg
        self.name = name
        self.status = 0
        self.actual = 0
        self.tpdo_time = -1.0
        self.tpdos = 0
        self.heartbeat_time: float | None = None
        self.nmt_state = -1
        self.emcy: list[tuple[float, int]] = []

    def label(self) -> str:
        return f"valve node {self.id} ({self.name})"


def eds_paths(can: CanRig, given: Any) -> list[Path]:
    """One EDS path per node: the argument, the rig file's, or (virtual only) the virtual valve's."""
    from shakerlab.drivers.virtual import VALVE_EDS

    if given is None:
        paths = list(can.rig.hardware.valve_eds)
    elif isinstance(given, (str, Path)):
        paths = [Path(given)] * 6
    else:
        paths = [Path(p) for p in given]
    if not paths and can.virtual:
        paths = [VALVE_EDS] * 6
    if len(paths) != 6:
        raise RigInterfaceError(f"{can.rig.source}: hardware.valve_eds: name the EDS (CiA 306) of the valve "
                                "nodes (one path for all, or six)")
    return paths


def read_eds(can: CanRig) -> list[list[str]]:
    """Read every node's EDS, choose the PDO layout they allow; per node, what does not fit the profile."""
    can.eds = []
    shared = True
    for v, path in zip(can.views, can.eds_paths, strict=True):
        try:
            od = c4.load_eds(path, v.id)
        except ValueError as exc:
            raise RigInterfaceError(f"{v.label()}: {exc}") from None
        can.eds.append(od)
        # shared setpoint frames need the device to skip the other legs' slots
        shared = shared and c4.eds_entry(od, can.profile.dummy >> 16, 0) is not None
    can.layout = c4.PdoLayout(can.profile, shared=shared)
    return [c4.check_eds(od, can.profile, can.layout) for od in can.eds]


def plan(can: CanRig) -> None:
    """Read and check the EDS of every node; choose the PDO layout and check it fits the bus.

    Raises RigInterfaceError (one line: node, file, object, mismatch) before the bus is used.
    """
    for v, path, problems in zip(can.views, can.eds_paths, read_eds(can), strict=True):
        if problems:
            raise RigInterfaceError(f"{v.label()}: EDS {path}: {problems[0]} for valve profile "
                                    f"{can.profile.name!r}" + (f" (and {len(problems) - 1} more)"
                                                                if len(problems) > 1 else ""))
    bitrate = float(can.bus_settings.get("bitrate") or 1e6)
    load = c4.bus_load(can.layout, rate=can.fs, bitrate=bitrate, heartbeat_period=can.heartbeat_period)
    if load["load"] > c4.MAX_BUS_LOAD:
        top = c4.max_rate(can.layout, bitrate=bitrate, heartbeat_period=can.heartbeat_period)
        how = ("setpoint frames per node (the EDS has no INT32 dummy mapping, [DummyUsage] Dummy0004)"
               if not can.layout.shared else "shared setpoint frames")
        raise RigInterfaceError(
            f"{can.rig.source}: valve profile {can.profile.name!r} with {how} needs "
            f"{load['load']:.1%} of {bitrate / 1e6:g} Mbit/s at {can.fs:g} Hz (limit "
            f"{c4.MAX_BUS_LOAD:.0%}); this bus carries it up to {top:.0f} Hz: choose rig.sample_rate <= "
            f"{top:.0f} Hz, a higher hardware.can_bitrate, or valves with INT32 dummy mapping")


def probe(can: CanRig, *, listen: float = 0.3) -> list[dict[str, Any]]:
    """Every node's identity, profile, NMT and device state, and the EDS checks -- nothing moves.

    Opens the bus (and, virtual, the devices), listens ``listen`` s for heartbeats and
    reads by SDO only: 0x1000, 0x1017, 0x1018:1-4, 0x6041, 0x6042, 0x6043, then the
    live object check of :meth:`_check_device`. No NMT command, control word or PDO is
    sent. The backend must be closed; it is closed again afterwards.
    """
    if can.state is not RigState.CLOSED:
        raise RigInterfaceError("probe a closed backend (it would reconfigure an open bus)")
    eds_problems = read_eds(can)
    out: list[dict[str, Any]] = []
    try:
        if can.virtual:
            can._start_virtual()
        can._connect()
        time.sleep(listen)
        for v, problems in zip(can.views, eds_problems, strict=True):
            out.append(probe_node(can, v, problems))
    finally:
        can._disconnect()
    return out


def probe_node(can: CanRig, v: NodeView, eds_problems: list[str]) -> dict[str, Any]:
    import canopen

    info: dict[str, Any] = {"node": v.id, "leg": v.name, "eds": str(can.eds_paths[v.leg]),
                            "eds_problems": eds_problems,
                            "heartbeat_state": NMT_STATE_NAMES.get(v.nmt_state) if v.heartbeat_time else None}
    sdo = can._remote[v.id].sdo

    def read(index: int, sub: int, fmt: str) -> int | None:
        try:
            return int(struct.unpack(fmt, bytes(sdo.upload(index, sub))[:struct.calcsize(fmt)])[0])
        except (canopen.SdoAbortedError, struct.error):
            return None

    try:
        dtype = read(c4.DEVICE_TYPE, 0, "<I")
    except canopen.SdoCommunicationError:
        info.update(responds=False, problem="no SDO response (node id, bitrate, termination, power?)")
        return info
    info["responds"] = True
    info["device_type"] = None if dtype is None else f"0x{dtype:08X}"
    info["device_profile"] = None if dtype is None else dtype & 0xFFFF
    info["identity"] = {name: read(c4.IDENTITY, sub, "<I")
                        for sub, name in ((1, "vendor_id"), (2, "product_code"), (3, "revision"), (4, "serial"))}
    info["heartbeat_ms"] = read(c4.HEARTBEAT_PRODUCER_TIME, 0, "<H")
    sw = read(c4.STATUS_WORD, 0, "<H")
    info["status_word"] = None if sw is None else f"0x{sw:04X}"
    try:
        info["device_state"] = None if sw is None else c4.decode_status_word(sw).value
    except ValueError as exc:
        info["device_state"] = str(exc)
    info["device_mode"] = read(c4.DEVICE_MODE, 0, "<b")
    info["control_mode"] = read(c4.CONTROL_MODE, 0, "<b")
    try:
        check_device(can, v)
        info["problem"] = eds_problems[0] if eds_problems else None
    except RigInterfaceError as exc:
        info["problem"] = str(exc).split(": ", 1)[-1]
    return info


def sdo_write(can: CanRig, v: NodeView, index: int, sub: int, fmt: str, value: int) -> None:
    import canopen

    try:
        can._remote[v.id].sdo.download(index, sub, struct.pack(fmt, value))
    except (canopen.SdoAbortedError, canopen.SdoCommunicationError) as exc:
        raise RigInterfaceError(f"{v.label()}: SDO write 0x{index:04X}:{sub} = {value}: {exc}") from None


def sdo_read(can: CanRig, v: NodeView, index: int, sub: int, fmt: str) -> int:
    import canopen

    try:
        data = can._remote[v.id].sdo.upload(index, sub)
    except (canopen.SdoAbortedError, canopen.SdoCommunicationError) as exc:
        raise RigInterfaceError(f"{v.label()}: SDO read 0x{index:04X}:{sub}: {exc}") from None
    return int(struct.unpack(fmt, data[:struct.calcsize(fmt)])[0])


def sdo_try(can: CanRig, v: NodeView, index: int, sub: int) -> bytes | str:
    """The raw bytes of ``index:sub`` on the device, or why it could not be read."""
    import canopen

    try:
        return bytes(can._remote[v.id].sdo.upload(index, sub))
    except canopen.SdoAbortedError as exc:
        return f"SDO abort 0x{exc.code:08X}"
    except canopen.SdoCommunicationError as exc:
        raise RigInterfaceError(f"{v.label()}: SDO read 0x{index:04X}:{sub}: {exc}") from None


def check_device(can: CanRig, v: NodeView) -> None:
    """The live device against its EDS and the profile: device type, identity, every needed
    object present with the EDS's size, and (standard profile) the position scaling."""
    dtype = sdo_read(can, v, c4.DEVICE_TYPE, 0, "<I")
    if dtype & 0xFFFF != c4.DEVICE_PROFILE_408:
        raise RigInterfaceError(f"{v.label()}: device type 0x{dtype:08X} (object 0x1000) is profile "
                                f"{dtype & 0xFFFF}, not a CiA 408 device")
    od = can.eds[v.leg]
    path = can.eds_paths[v.leg]
    for sub, what in ((1, "vendor-ID"), (2, "product code")):
        var = c4.eds_entry(od, c4.IDENTITY, sub)
        if var is None or var.default is None:
            continue
        got = sdo_try(can, v, c4.IDENTITY, sub)
        if isinstance(got, bytes) and len(got) >= 4:
            live = struct.unpack_from("<I", got)[0]
            if live != int(var.default):
                raise RigInterfaceError(f"{v.label()}: object 0x1018:{sub} ({what}) is 0x{live:08X} on the "
                                        f"device, 0x{int(var.default):08X} in its EDS {path}")
    for need in c4.required_objects(can.profile):
        var = c4.eds_entry(od, need.index, need.sub)
        if var is None or not var.readable:
            continue
        got = sdo_try(can, v, need.index, need.sub)
        size = c4.data_type_size(need.data_type)
        if isinstance(got, str):
            raise RigInterfaceError(f"{v.label()}: object {need.label} ({need.name}) is in the EDS but not "
                                    f"on the device ({got})")
        if len(got) != size:
            raise RigInterfaceError(f"{v.label()}: object {need.label} ({need.name}) has {len(got)} bytes on "
                                    f"the device, its EDS says {c4.DATA_TYPE_NAMES[need.data_type]} ({size})")
    if can.profile.scale == "device":
        codecs = []
        for index in (can.profile.setpoint[0], can.profile.actual[0]):
            unit = sdo_read(can, v, index, 2, "<B")
            prefix = sdo_read(can, v, index, 3, "<b")
            try:
                codecs.append(c4.PositionCodec.from_unit(unit, prefix, can.profile.bits))
            except ValueError as exc:
                raise RigInterfaceError(f"{v.label()}: object 0x{index:04X}:2/3 (unit, prefix): {exc}") from None
        if codecs[0] != codecs[1]:
            raise RigInterfaceError(f"{v.label()}: setpoint and actual value scales differ "
                                    f"({codecs[0].lsb:g} m, {codecs[1].lsb:g} m per count)")
        can.codecs[v.leg] = codecs[0]


def configure(can: CanRig, v: NodeView) -> None:
    check_device(can, v)
    env = can.rig.envelope
    lay = can.layout
    frame, _ = lay.slot(v.leg)
    cob = lay.cob_id(frame)
    ctrl = can.profile.control_cob_id
    w = functools.partial(sdo_write, can)
    w(v, c4.HEARTBEAT_PRODUCER_TIME, 0, "<H", int(round(can.heartbeat_period * 1000)))
    if c4.eds_entry(can.eds[v.leg], c4.SYNC_COUNTER_OVERFLOW, 0) is not None:
        w(v, c4.SYNC_COUNTER_OVERFLOW, 0, "<B", c4.SYNC_COUNTER_MAX)
    # RPDO1: the setpoint frame, this node's slot, synchronous, deadline monitored
    w(v, c4.RPDO_COMM, 1, "<I", 0x80000000 | cob)
    w(v, c4.RPDO_MAP, 0, "<B", 0)
    mapping = lay.rpdo_mapping(v.leg)
    for i, entry in enumerate(mapping, start=1):
        w(v, c4.RPDO_MAP, i, "<I", entry)
    w(v, c4.RPDO_MAP, 0, "<B", len(mapping))
    w(v, c4.RPDO_COMM, 2, "<B", 1)
    w(v, c4.RPDO_COMM, 5, "<H", int(round(can.rpdo_timeout * 1000)))
    w(v, c4.RPDO_COMM, 1, "<I", cob)
    # RPDO2: the broadcast control word, event-driven
    w(v, c4.RPDO_COMM + 1, 1, "<I", 0x80000000 | ctrl)
    w(v, c4.RPDO_MAP + 1, 0, "<B", 0)
    w(v, c4.RPDO_MAP + 1, 1, "<I", c4.CONTROL_MAPPING[0])
    w(v, c4.RPDO_MAP + 1, 0, "<B", 1)
    w(v, c4.RPDO_COMM + 1, 2, "<B", 255)
    w(v, c4.RPDO_COMM + 1, 1, "<I", ctrl)
    # TPDO1: status, actual (counter); every 2nd SYNC, staggered
    w(v, c4.TPDO_COMM, 1, "<I", 0x80000000 | (c4.TPDO1_BASE + v.id))
    w(v, c4.TPDO_MAP, 0, "<B", 0)
    tmap = can.profile.tpdo_mapping
    for i, entry in enumerate(tmap, start=1):
        w(v, c4.TPDO_MAP, i, "<I", entry)
    w(v, c4.TPDO_MAP, 0, "<B", len(tmap))
    w(v, c4.TPDO_COMM, 2, "<B", lay.every)
    w(v, c4.TPDO_COMM, 6, "<B", lay.tpdo_start(v.leg))
    w(v, c4.TPDO_COMM, 1, "<I", c4.TPDO1_BASE + v.id)
    # CiA 408 device configuration
    w(v, c4.DEVICE_MODE, 0, "<b", c4.DEVICE_MODE_BUS)
    w(v, c4.CONTROL_MODE, 0, "<b", c4.CONTROL_MODE_AXIS_POSITION)
    w(v, c4.AXIS_POSITION_HOLD_SETPOINT, 1, "<i", 0)
    if c4.eds_entry(can.eds[v.leg], c4.STOP_TRAJECTORY, 2) is not None:
        # manufacturer-specific (0x2100): only a device that documents it gets it
        w(v, c4.STOP_TRAJECTORY, 1, "<I", int(0.5 * float(np.min(env.max_velocity)) * 1e6))
        w(v, c4.STOP_TRAJECTORY, 2, "<I", int(0.5 * env.max_acceleration * 1e3))


def expect_state(can: CanRig, want: c4.DeviceState, when: str) -> None:
    bad = []
    for v in can.views:
        sw = sdo_read(can, v, c4.STATUS_WORD, 0, "<H")
        v.status = sw
        st = c4.decode_status_word(sw)
        if st is not want:
            bad.append(f"{v.label()} is {st.value} (status 0x{sw:04X})")
    if bad:
        raise RigFaultError(f"valves not {want.value} {when}: " + "; ".join(bad))
