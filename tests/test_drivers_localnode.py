"""The CAN host against valves it shares no code with: canopen ``LocalNode`` devices built from the EDS.

:mod:`support.cia408_localnode` writes the CiA 408 state machine and the axis position
loop from the profile text and takes the object dictionary, SDO server, PDOs, EMCY and
heartbeat from canopen; the host and these valves agree only through the bus. Expected
states, status codes and EMCY codes are the profile's (Moog B99224-DV018-D-211 Fig. 19;
CiA 301 EMCY 0x8250 RPDO timeout), not the host's tables.

Lockstep throughout (rig time = SYNCs sent). The valves' heartbeats are the library's, on
the wall clock, while the host counts its heartbeat consumer time in rig time when
lockstep: the consumer time is set long here (heartbeat loss is tested against the
virtual valves, ``test_drivers_faults``).
"""

from __future__ import annotations

import functools
import re
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from support.cia408_localnode import DEFAULT_EDS, LocalNodeValves

from shakerlab import rig as rigmod
from shakerlab.drivers import EmergencyStopError, RigFaultError, RigInterfaceError, open_backend
from shakerlab.signals import Channel, TimeHistory

LOCALNODE = {"virtual": True, "valve_network": LocalNodeValves, "heartbeat_timeout": 30.0}


def sine(rig, seconds: float, amp: float = 0.01, f: float = 1.0) -> TimeHistory:  # type: ignore[no-untyped-def]
    fs = rig.sample_rate
    t = np.arange(int(seconds * fs)) / fs
    x = amp * np.sin(2 * np.pi * f * t) * np.sin(np.pi * t / t[-1]) ** 2
    sp = x[:, None] * np.array([1.0, -1.0, 0.5, 0.8, -0.6, 0.3])
    return TimeHistory(sp, fs, [Channel(n, "m") for n in rig.drive_names])


def legs_home(physics, tol: float = 1e-3) -> bool:  # type: ignore[no-untyped-def]
    return bool(np.all(np.abs(physics.leg_positions) < tol))


def test_arm_play_hold_through_the_standard_objects(rig) -> None:  # type: ignore[no-untyped-def]
    with open_backend("can", rig, supervised=False, **LOCALNODE) as r:
        valves = r.valves.nodes
        assert all(v.state == "DISABLED" for v in valves)        # after NMT start and control word D
        r.arm()
        for v in valves:
            assert v.state == "ACTIVE" and v.log[:4] == ["INIT", "DISABLED", "HOLD", "ACTIVE"]
            # the PDO maps the host wrote by SDO, as the library read them back from the device's
            # own dictionary: INT32 0x6600:1 in a shared frame after dummies, 0x6041 + 0x6601:1 back
            rx = valves[v.leg].local.rpdo[1]
            assert rx.cob_id in (0x211, 0x212, 0x213) and rx.trans_type == 1
            assert [(m.index, m.subindex, m.length) for m in rx.map][-1] == (0x6600, 1, 32)
            assert rx.map[-1].offset == 32 * (v.leg % 2)
            tx = v.local.tpdo[1]
            assert [(m.index, m.subindex) for m in tx.map] == [(0x6041, 0), (0x6601, 1)]
            assert tx.trans_type == 2
        d = sine(rig, 1.0)
        out = r.play(d)
        h = r.status().health
        assert out.data.shape == (d.n_samples, len(rig.response_names))
        assert h["daq"]["lost_samples"] == 0 and h["stream"]["interpolated_samples"] == 0
        # the actual values the valves sent (status ACTIVE 0x000F, positions in their nm) reached the host
        assert all(n["status"] == "0x000F" and n["tpdos"] > 0 for n in h["nodes"].values())
        r.disarm()
        assert all(v.state == "HOLD" for v in valves)
        assert legs_home(r.physics)


def test_setpoint_timeout_is_a_fault_and_arming_resets_it(rig) -> None:  # type: ignore[no-untyped-def]
    with open_backend("can", rig, supervised=False, **LOCALNODE) as r:
        r.arm()
        send = r.transmitter._send

        def setpoints_lost(cycle: int, row: np.ndarray) -> None:
            if cycle < 400:
                send(cycle, row)
            else:                                  # from here only the SYNC gets through
                r._send(0x080, bytes([cycle % 240 + 1]))

        r.transmitter._send = setpoints_lost
        with pytest.raises(RigFaultError, match=r"EMCY 0x8250"):
            r.play(sine(rig, 2.0))
        for v in r.valves.nodes:
            assert v.state == "FAULT_HOLD" and v.emcy_codes == [0x8250]
        # the deadline of 0x1400:5 (40 ms = 32 SYNCs) in rig time
        assert r.valves.syncs >= 400 + 32
        assert legs_home(r.physics)                # the valves' stop trajectories to 0x6614
        r.transmitter._send = send
        r.disarm()
        assert all(v.state == "FAULT_HOLD" for v in r.valves.nodes)     # disarming does not reset
        r.arm()                                    # arming is the acknowledgement: R edge, then up
        for v in r.valves.nodes:
            assert v.log[-4:] == ["FAULT_REACTION", "FAULT_HOLD", "HOLD", "ACTIVE"]
        r.play(sine(rig, 0.5, amp=0.002))
        r.disarm()
        assert legs_home(r.physics)


def test_estop_stop_trajectories_bring_the_rig_home(rig) -> None:  # type: ignore[no-untyped-def]
    d = sine(rig, 4.0, amp=0.03, f=1.5)
    with open_backend("can", rig, **LOCALNODE) as r:
        r.arm()
        phys = r.inner.physics

        def stopper() -> None:
            while phys.samples < 0.8 * rig.sample_rate:
                time.sleep(0.001)
            r.estop()

        th = threading.Thread(target=stopper)
        th.start()
        with pytest.raises(EmergencyStopError):
            r.play(d)
        th.join()
        assert phys.samples < d.n_samples + 2000
        for v in r.inner.valves.nodes:
            assert v.state == "HOLD" and not v.ramping           # the valve's own stop trajectory ran
        assert legs_home(phys)
        assert np.all(phys.peak_velocity <= rig.envelope.max_velocity)
        r.disarm()


def _without(eds: Path, index: int, dest: Path) -> Path:
    """A copy of ``eds`` without object ``index`` (its sections and its list entries)."""
    text = eds.read_text()
    text = re.sub(rf"\[{index:04X}(sub[0-9A-Fa-f]+)?\]\n(?:[^\[]*\n)*?(?=\[|\Z)", "", text)
    text = re.sub(rf"^\d+=0x{index:04X}\n", "", text, flags=re.M)
    dest.write_text(text)
    return dest


def test_eds_without_0x6600_is_refused_before_arming(rig, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    # a rig file naming its valves' EDS relative to itself
    eds = _without(DEFAULT_EDS, 0x6600, tmp_path / "valve-no-6600.eds")
    src = Path(rig.source).read_text().replace('valve_eds = "valves/shakerlab-valve.eds"',
                                              'valve_eds = "valve-no-6600.eds"')
    (tmp_path / "rig.toml").write_text(src)
    other = rigmod.load(tmp_path / "rig.toml")
    assert other.hardware.valve_eds == (eds.resolve(),) * 6
    r = open_backend("can", other, supervised=False, **LOCALNODE)
    with pytest.raises(RigInterfaceError) as info:
        r.open()
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith("valve node 1 (leg1): EDS ") and "valve-no-6600.eds" in msg
    assert "object 0x6600:1 (axis position setpoint) missing" in msg
    assert r.valves is None                                   # refused before the bus was used


def test_device_type_not_408_is_refused_before_arming(rig) -> None:  # type: ignore[no-untyped-def]
    drive = functools.partial(LocalNodeValves, device_type=0x00020192)     # a CiA 402 drive
    r = open_backend("can", rig, supervised=False, **{**LOCALNODE, "valve_network": drive})
    with pytest.raises(RigInterfaceError) as info:
        r.open()
    msg = str(info.value)
    assert "\n" not in msg
    assert msg == "valve node 1 (leg1): device type 0x00020192 (object 0x1000) is profile 402, not a CiA 408 device"


def test_live_dictionary_disagreeing_with_the_eds_is_refused(rig, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    # the device's own EDS says its 0x6600:1 is INTEGER16; the rig file's (the host's) INTEGER32
    text = DEFAULT_EDS.read_text()
    i = text.index("[6600sub1]")
    j = text.index("DataType=0x0004", i)
    dev_eds = tmp_path / "device.eds"
    dev_eds.write_text(text[:j] + "DataType=0x0003" + text[j + len("DataType=0x0004"):])
    net = functools.partial(LocalNodeValves, eds=dev_eds)
    r = open_backend("can", rig, supervised=False, **{**LOCALNODE, "valve_network": net})
    with pytest.raises(RigInterfaceError) as info:
        r.open()
    assert str(info.value) == ("valve node 1 (leg1): object 0x6600:1 (axis position setpoint) has 2 bytes on the "
                               "device, its EDS says INTEGER32 (4)")


def test_replication_through_localnode_valves_matches_the_simulator(rig) -> None:  # type: ignore[no-untyped-def]
    """Two TWR iterations through the independent valves track the in-process ones (same identified model)."""
    from support.replication import on_sim_and, reachable_target

    target = reachable_target(rig, seed=5)
    with open_backend("can", rig, seed=4, **LOCALNODE) as dev:
        expected, got, health = on_sim_and(rig, target, dev)
    assert health["daq"]["lost_samples"] == 0 and health["stream"]["interpolated_samples"] == 0
    ratios = [(e.indicators.worst_rms_ratio, g.indicators.worst_rms_ratio) for e, g in zip(expected, got, strict=True)]
    for e, g in ratios:
        assert abs(g - e) < 0.02
    assert got[-1].indicators.worst_rms_ratio < got[0].indicators.worst_rms_ratio
    print("\nworst true RMS error ratio per iteration, sim vs LocalNode valves:",
          [(round(e, 4), round(g, 4)) for e, g in ratios])
