"""CiA 408 protocol tests as data: sent frame -> expected reply frames, and the state machine.

Expected bytes are written by hand from the standards, not from the code:
SDO framing from CiA 301 (upload request 0x40, expedited upload response 0x43 / 0x4B /
0x4F for 4 / 2 / 1 data bytes, expedited download 0x23 / 0x2B / 0x2F, download
response 0x60, abort 0x80 + abort code), EMCY framing (error code LE, error register,
5 vendor bytes), the CiA 408 status codes RMHD of the Moog ACV manual B99224-DV018-D-211
Fig. 19 (INIT 1000b, DISABLED 1001b, HOLD 1011b, ACTIVE 1111b, FAULT_HOLD 0011b,
FAULT_DISABLED 0001b, FAULT_INIT 0000b) and its control-word transition table.
``??`` marks bytes that depend on the simulated physics (actual positions).
"""

from __future__ import annotations

import itertools
import time

import can
import numpy as np
import pytest

from shakerlab.drivers import cia408 as c4
from shakerlab.drivers.virtual import VirtualPhysics
from shakerlab.drivers.virtual_valves import VirtualValveNetwork

DS = c4.DeviceState


# ----------------------------------------------------------------------------- helpers
_ids = itertools.count()


def frame(cob: int, hexdata: str) -> tuple[int, list[int | None]]:
    return cob, [None if b == "??" else int(b, 16) for b in hexdata.split()]


def sdo_read(index: int, sub: int = 0) -> tuple[int, list[int | None]]:
    return frame(0x601, f"40 {index & 0xFF:02X} {index >> 8:02X} {sub:02X} 00 00 00 00")


def sdo_write(index: int, sub: int, value: int, size: int) -> tuple[int, list[int | None]]:
    cmd = {1: 0x2F, 2: 0x2B, 4: 0x23}[size]
    data = value.to_bytes(size, "little", signed=value < 0) + bytes(4 - size)
    return frame(0x601, f"{cmd:02X} {index & 0xFF:02X} {index >> 8:02X} {sub:02X} " + " ".join(f"{b:02X}" for b in data))


def ok(index: int, sub: int = 0) -> tuple[int, list[int | None]]:
    return frame(0x581, f"60 {index & 0xFF:02X} {index >> 8:02X} {sub:02X} 00 00 00 00")


def status(code_lo: int, code_hi: int = 0) -> tuple[int, list[int | None]]:
    return frame(0x581, f"4B 41 60 00 {code_lo:02X} {code_hi:02X} 00 00")


# ----------------------------------------------------------------------------- the script
def configure_node1() -> list[tuple[str, tuple, list]]:
    """PDO configuration of node 1 by SDO (each write acknowledged with 0x60)."""
    steps = [
        ("RPDO1 off", (0x1400, 1, 0x80000210, 4)), ("RPDO1 map count 0", (0x1600, 0, 0, 1)),
        ("RPDO1 map setpoint", (0x1600, 1, 0x22000110, 4)), ("RPDO1 map count 1", (0x1600, 0, 1, 1)),
        ("RPDO1 synchronous", (0x1400, 2, 1, 1)), ("RPDO1 deadline 3 ms", (0x1400, 5, 3, 2)),
        ("RPDO1 on 0x210", (0x1400, 1, 0x210, 4)),
        ("RPDO2 off", (0x1401, 1, 0x80000212, 4)), ("RPDO2 map count 0", (0x1601, 0, 0, 1)),
        ("RPDO2 map control word", (0x1601, 1, 0x60400010, 4)), ("RPDO2 map count 1", (0x1601, 0, 1, 1)),
        ("RPDO2 event driven", (0x1401, 2, 255, 1)), ("RPDO2 on 0x212", (0x1401, 1, 0x212, 4)),
        ("TPDO1 off", (0x1800, 1, 0x80000181, 4)), ("TPDO1 map count 0", (0x1A00, 0, 0, 1)),
        ("TPDO1 map status", (0x1A00, 1, 0x60410010, 4)), ("TPDO1 map actual", (0x1A00, 2, 0x22010110, 4)),
        ("TPDO1 map counter", (0x1A00, 3, 0x22020108, 4)), ("TPDO1 map count 3", (0x1A00, 0, 3, 1)),
        ("TPDO1 every 2nd SYNC", (0x1800, 2, 2, 1)), ("TPDO1 start value 1", (0x1800, 6, 1, 1)),
        ("TPDO1 on 0x181", (0x1800, 1, 0x181, 4)),
    ]
    return [(label, sdo_write(i, s, v, n), [ok(i, s)]) for label, (i, s, v, n) in steps]


PAIRS: list[tuple[str, tuple, list]] = [
    ("NMT reset communication: every node boots up",
     frame(0x000, "82 00"), [frame(0x700 + n, "00") for n in range(1, 7)]),
    ("device type is CiA 408 (0x0198)", sdo_read(0x1000), [frame(0x581, "43 00 10 00 98 01 00 00")]),
    ("status after boot: INIT (TR1)", sdo_read(0x6041), [status(0x08)]),
    ("device mode 1: setpoint via bus", sdo_write(0x6042, 0, 1, 1), [ok(0x6042)]),
    ("device mode 2 refused: value range exceeded 0x06090030", sdo_write(0x6042, 0, 2, 1),
     [frame(0x581, "80 42 60 00 30 00 09 06")]),
    ("control mode 9: axis position control", sdo_write(0x6043, 0, 9, 1), [ok(0x6043)]),
    ("control mode 2 refused", sdo_write(0x6043, 0, 2, 1), [frame(0x581, "80 43 60 00 30 00 09 06")]),
    ("hold setpoint 0 nm (home)", sdo_write(0x6614, 1, 0, 4), [ok(0x6614, 1)]),
    ("control word D: DISABLED (TR2)", sdo_write(0x6040, 0, 0x0001, 2), [ok(0x6040)]),
    ("status DISABLED", sdo_read(0x6041), [status(0x09)]),
    ("control word DH: HOLD (TR3)", sdo_write(0x6040, 0, 0x0003, 2), [ok(0x6040)]),
    ("status HOLD", sdo_read(0x6041), [status(0x0B)]),
    ("control word DHM: ACTIVE (TR4)", sdo_write(0x6040, 0, 0x0007, 2), [ok(0x6040)]),
    ("status ACTIVE", sdo_read(0x6041), [status(0x0F)]),
    ("control word DH: back to HOLD (TR5)", sdo_write(0x6040, 0, 0x0003, 2), [ok(0x6040)]),
    ("status HOLD, no stop trajectory needed at home", sdo_read(0x6041), [status(0x0B)]),
    ("control word D: DISABLED (TR6)", sdo_write(0x6040, 0, 0x0001, 2), [ok(0x6040)]),
    ("control word 0: INIT (TR7)", sdo_write(0x6040, 0, 0x0000, 2), [ok(0x6040)]),
    ("status INIT", sdo_read(0x6041), [status(0x08)]),
    ("control word DHM from INIT: every rung at once (TR2, TR3, TR4)", sdo_write(0x6040, 0, 0x0007, 2),
     [ok(0x6040)]),
    ("status ACTIVE again", sdo_read(0x6041), [status(0x0F)]),
    ("control word DH: HOLD for configuration", sdo_write(0x6040, 0, 0x0003, 2), [ok(0x6040)]),
    *configure_node1(),
    ("NMT start node 1 (no reply: heartbeat off)", frame(0x000, "01 01"), []),
    ("PDO parameters are locked while OPERATIONAL: 0x08000022", sdo_write(0x1800, 2, 1, 1),
     [frame(0x581, "80 00 18 02 22 00 00 08")]),
    ("broadcast control word DHM over RPDO2: ACTIVE (TR4)", frame(0x212, "07 00"), []),
    ("setpoint frame A, leg 1 slot: 16 counts (no reply before SYNC)", frame(0x210, "10 00 00 00 00 00 00 00"),
     []),
    ("SYNC counter 1: TPDO1 of node 1 (status ACTIVE, actual, counter 1)", frame(0x080, "01"),
     [frame(0x181, "0F 00 ?? ?? 01")]),
    ("SYNC counter 2: node 1 not due (every 2nd SYNC)", frame(0x080, "02"), []),
    ("SYNC counter 3 without a new setpoint: 3.75 ms > deadline (3 ms) -> EMCY 0x8250, "
     "error register 0x10 (communication); TPDO1 reports FAULT_HOLD (TR8, TR9) with the ramp bit",
     frame(0x080, "03"), [frame(0x081, "50 82 10 00 00 00 00 00"), frame(0x181, "03 02 ?? ?? 03")]),
    ("status FAULT_HOLD, stop trajectory to the hold setpoint running", sdo_read(0x6041), [status(0x03, 0x02)]),
    ("control word DHM in a fault state: ignored", sdo_write(0x6040, 0, 0x0007, 2), [ok(0x6040)]),
    ("status still FAULT_HOLD", sdo_read(0x6041), [status(0x03, 0x02)]),
    ("control word RDH: reset on the rising edge -> HOLD (TR11), EMCY reset 0x0000",
     sdo_write(0x6040, 0, 0x000B, 2), [frame(0x081, "00 00 00 00 00 00 00 00"), ok(0x6040)]),
    ("status HOLD (the reset does not raise the state)", sdo_read(0x6041), [status(0x0B, 0x02)]),
]

# the fault-state ladder, driven from FAULT_HOLD once more
PAIRS += [
    ("control word DHM: ACTIVE (TR4)", sdo_write(0x6040, 0, 0x0007, 2), [ok(0x6040)]),
    ("SYNC counter 5: entering ACTIVE restarted the deadline, TPDO1 ACTIVE", frame(0x080, "05"),
     [frame(0x181, "0F 00 ?? ?? 05")]),
    ("SYNC counter 6: 2.5 ms without a setpoint, within the deadline", frame(0x080, "06"), []),
    ("SYNC counter 7: 3.75 ms without a setpoint: fault again (TR8, TR9)", frame(0x080, "07"),
     [frame(0x081, "50 82 10 00 00 00 00 00"), frame(0x181, "03 ?? ?? ?? 07")]),
    ("control word D in FAULT_HOLD: FAULT_DISABLED (TR15)", sdo_write(0x6040, 0, 0x0001, 2), [ok(0x6040)]),
    ("status FAULT_DISABLED", sdo_read(0x6041), [status(0x01)]),
    ("control word RD: reset -> DISABLED (TR10), EMCY reset", sdo_write(0x6040, 0, 0x0009, 2),
     [frame(0x081, "00 00 00 00 00 00 00 00"), ok(0x6040)]),
    ("status DISABLED", sdo_read(0x6041), [status(0x09)]),
]


def _matches(got: tuple[int, bytes], want: tuple[int, list[int | None]]) -> bool:
    cob, data = got
    wcob, wdata = want
    return cob == wcob and len(data) == len(wdata) and all(w is None or w == b for w, b in zip(wdata, data, strict=True))


@pytest.fixture(scope="module")
def network(rig):  # type: ignore[no-untyped-def]
    channel = f"cia408-test-{next(_ids)}-{time.monotonic_ns()}"
    physics = VirtualPhysics(rig, seed=0)
    physics.reset()
    net = VirtualValveNetwork(rig, physics, channel=channel, clock="lockstep").start()
    tester = can.Bus(interface="virtual", channel=channel)
    yield net, tester
    tester.shutdown()
    net.stop()


def _exchange(tester: can.BusABC, sent: tuple[int, list[int | None]], n_expected: int) -> list[tuple[int, bytes]]:
    cob, data = sent
    tester.send(can.Message(arbitration_id=cob, data=bytes(b or 0 for b in data), is_extended_id=False))
    got: list[tuple[int, bytes]] = []
    end = time.monotonic() + 2.0
    while len(got) < n_expected and time.monotonic() < end:
        msg = tester.recv(0.05)
        if msg is not None:
            got.append((msg.arbitration_id, bytes(msg.data)))
    # anything else that follows promptly is an unexpected reply
    while (msg := tester.recv(0.02)) is not None:
        got.append((msg.arbitration_id, bytes(msg.data)))
    return got


def test_frame_pairs_all_used_and_matched(network) -> None:  # type: ignore[no-untyped-def]
    net, tester = network
    pairs = iter(enumerate(PAIRS))
    used: set[int] = set()
    for i, (label, sent, expected) in pairs:
        got = _exchange(tester, sent, len(expected))
        unmatched = list(got)
        for want in expected:
            hit = next((g for g in unmatched if _matches(g, want)), None)
            assert hit is not None, (f"pair {i} '{label}': expected 0x{want[0]:03X} {want[1]}, got "
                                     + ", ".join(f"0x{c:03X} {d.hex(' ')}" for c, d in got))
            unmatched.remove(hit)
        assert not unmatched, f"pair {i} '{label}': unexpected replies " + ", ".join(
            f"0x{c:03X} {d.hex(' ')}" for c, d in unmatched)
        used.add(i)
    assert next(pairs, None) is None
    assert used == set(range(len(PAIRS))), f"pairs never used: {sorted(set(range(len(PAIRS))) - used)}"
    # the script walked every transition a control word or a fault on the bus can cause
    log = set(net.node(1).sm.log)
    assert {"TR1", "TR2", "TR3", "TR4", "TR5", "TR6", "TR7", "TR8", "TR9", "TR10", "TR11", "TR15"} <= log


# ----------------------------------------------------------------------------- the state machine as data
#: (start, control words applied in order, expected end state, expected transitions)
SM_CASES = [
    (DS.INIT, [0x0001], DS.DISABLED, ["TR2"]),
    (DS.INIT, [0x0007], DS.ACTIVE, ["TR2", "TR3", "TR4"]),
    (DS.ACTIVE, [0x0001], DS.DISABLED, ["TR5", "TR6"]),
    (DS.ACTIVE, [0x0000], DS.INIT, ["TR5", "TR6", "TR7"]),
    (DS.HOLD, [0x0005], DS.DISABLED, ["TR6"]),          # M without H is not HOLD: D only
    (DS.FAULT_HOLD, [0x0007], DS.FAULT_HOLD, []),
    (DS.FAULT_HOLD, [0x000F], DS.HOLD, ["TR11"]),       # reset edge, state not raised
    (DS.FAULT_HOLD, [0x000F, 0x000F], DS.ACTIVE, ["TR11", "TR4"]),   # the next word raises it
    (DS.FAULT_HOLD, [0x0000], DS.FAULT_INIT, ["TR15", "TR16"]),      # lowering in the fault states
    (DS.FAULT_HOLD, [0x0008], DS.INIT, ["TR15", "TR16", "TR14"]),    # lowered, then the edge clears
    (DS.FAULT_DISABLED, [0x0009], DS.DISABLED, ["TR10"]),
    (DS.FAULT_DISABLED, [0x0000], DS.FAULT_INIT, ["TR16"]),
    (DS.FAULT_INIT, [0x0008], DS.INIT, ["TR14"]),
    (DS.FAULT_INIT, [0x0008, 0x0008], DS.INIT, ["TR14"]),   # one edge, one reset
]


@pytest.mark.parametrize(("start", "words", "end", "transitions"), SM_CASES)
def test_state_machine_table(start: DS, words: list[int], end: DS, transitions: list[str]) -> None:
    sm = c4.StateMachine(state=start)
    for cw in words:
        sm.command(cw)
    assert sm.state is end
    assert sm.log == transitions


@pytest.mark.parametrize(("start", "end", "transitions"), [
    (DS.ACTIVE, DS.FAULT_HOLD, ["TR8", "TR9"]),
    (DS.HOLD, DS.FAULT_HOLD, ["TR8", "TR9"]),
    (DS.DISABLED, DS.FAULT_DISABLED, ["TR8", "TR12"]),
    (DS.INIT, DS.FAULT_INIT, ["TR8", "TR13"]),
])
def test_fault_reaction(start: DS, end: DS, transitions: list[str]) -> None:
    sm = c4.StateMachine(state=start)
    sm.fault()
    assert sm.state is end and sm.log == transitions


def test_every_transition_is_exercised_by_the_tables() -> None:
    seen = {t for *_, tr in SM_CASES for t in tr} | {"TR1", "TR8", "TR9", "TR12", "TR13"}
    assert seen == set(c4.TRANSITIONS)


@pytest.mark.parametrize(("state", "code"), [
    (DS.INIT, 0x0008), (DS.DISABLED, 0x0009), (DS.HOLD, 0x000B), (DS.ACTIVE, 0x000F),
    (DS.FAULT_HOLD, 0x0003), (DS.FAULT_DISABLED, 0x0001), (DS.FAULT_REACTION, 0x0007),
])
def test_status_codes_round_trip(state: DS, code: int) -> None:
    assert c4.status_word(state) == code
    assert c4.decode_status_word(code | c4.SW_RAMP_RUNNING) is state
    if state in (DS.INIT, DS.DISABLED, DS.HOLD, DS.ACTIVE):
        assert c4.requested_state(c4.control_word(state)) is state


def test_bad_status_word_is_named() -> None:
    with pytest.raises(ValueError, match="0x0002"):
        c4.decode_status_word(0x0002)


# ----------------------------------------------------------------------------- PDO layout and bus load
def test_setpoint_frames_pack_legs_into_dummy_mapped_slots() -> None:
    lay = c4.PdoLayout()
    frames = lay.pack_setpoints([1, -2, 3, -4, 5, -6])
    assert frames == [(0x210, bytes.fromhex("0100 feff 0300 fcff")), (0x211, bytes.fromhex("0500 faff"))]
    for leg in range(6):
        f, off = lay.slot(leg)
        assert lay.unpack_setpoint(leg, frames[f][1]) == [1, -2, 3, -4, 5, -6][leg]
        assert lay.rpdo_mapping(leg)[:-1] == [c4.DUMMY_INT16] * off


def test_tpdo_phases_split_the_legs_over_two_cycles() -> None:
    lay = c4.PdoLayout()
    for counter in range(1, 241):
        due = [lay.tpdo_due(leg, counter) for leg in range(6)]
        assert sum(due) == 3


def test_frame_bits_against_the_worst_case_bound() -> None:
    rng = np.random.default_rng(0)
    for n in range(9):
        assert c4.frame_bits_nominal(n) == 47 + 8 * n
        for _ in range(20):
            data = bytes(rng.integers(0, 256, n, dtype=np.uint8))
            bits = c4.frame_bits(int(rng.integers(0, 0x800)), data)
            assert c4.frame_bits_nominal(n) <= bits <= c4.frame_bits_worst(n)
    # Davis et al. (2007): 8 data bytes at most 135 bits, no data at most 55
    assert c4.frame_bits_worst(8) == 135 and c4.frame_bits_worst(0) == 55


def test_design_bus_load_at_800_hz_is_below_70_percent() -> None:
    load = c4.bus_load(c4.PdoLayout(), rate=800.0, bitrate=1_000_000)
    # by hand from the documented table, worst-case frames: SYNC 1 byte 65, SETP-A 8 bytes 135,
    # SETP-B 4 bytes 95, three 5-byte TPDOs per cycle 3 x 105 -> 610 bits per cycle
    assert load["bits_per_cycle"] == 65 + 135 + 95 + 3 * 105
    assert load["cyclic_load"] == pytest.approx(610 * 800 / 1e6)
    assert load["load"] <= 0.70
    print(f"\nCAN bus load at 800 Hz, 1 Mbit/s: {load['load']:.1%} worst case "
          f"({c4.bus_load(c4.PdoLayout(), rate=800.0, bitrate=1e6, worst_case=False)['load']:.1%} nominal)")


def test_position_codec_is_the_simulators_setpoint_grid(rig) -> None:  # type: ignore[no-untyped-def]
    codec = c4.PositionCodec.for_rig(rig)
    assert codec.lsb == rig.cylinder.stroke / 2 ** rig.controller.setpoint_bits
    x = np.array([0.0, 1e-3, -0.1, 0.148, codec.lsb * 0.49, codec.lsb * 0.51])
    q = codec.quantize(x)
    assert np.all(np.abs(q - x) <= codec.lsb / 2 + 1e-15)
    assert codec.encode(1.0) == 32767 and codec.encode(-1.0) == -32768
