"""Bringing up a CAN bus: bus settings to python-can, the bus load a rig file asks for, the probe.

Expected numbers are worked by hand from CAN 2.0A frame sizes (47 + 8 n bits, worst-case
stuffing floor((34 + 8 n - 1) / 4), Davis et al. 2007) and the PDO layout documented in
:mod:`shakerlab.drivers.cia408`, not taken from the code's output.
"""

from __future__ import annotations

import json
from pathlib import Path

import can
import pytest

from shakerlab import rig as rigmod
from shakerlab.cli import main
from shakerlab.drivers import RigInterfaceError
from shakerlab.drivers import cia408 as c4
from shakerlab.drivers.canbus import CanRig


class _NoHardware:
    """Stands in for ``can.Bus``: records its keyword arguments, then fails as a missing adapter does."""

    seen: list[dict] = []

    def __init__(self, **kwargs: object) -> None:
        type(self).seen.append(kwargs)
        raise can.CanInitializationError("no such adapter here")


@pytest.fixture
def no_hardware(monkeypatch):  # type: ignore[no-untyped-def]
    _NoHardware.seen = []
    monkeypatch.setattr(can, "Bus", _NoHardware)
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr("can.util.CONFIG_FILES", [])
    return _NoHardware.seen


@pytest.mark.parametrize(("interface", "channel", "bitrate"), [
    ("socketcan", "can0", 1_000_000), ("pcan", "PCAN_USBBUS1", 1_000_000), ("kvaser", 0, 1_000_000),
])
def test_bus_settings_reach_python_can_unchanged(rig, no_hardware, interface, channel, bitrate) -> None:  # type: ignore[no-untyped-def]
    r = CanRig(rig, interface=interface, channel=channel, bitrate=bitrate)
    with pytest.raises(RigInterfaceError, match="cannot open: no such adapter here"):
        r.open()
    assert no_hardware == [{"interface": interface, "channel": channel, "bitrate": bitrate}]


def test_cli_bus_options_reach_python_can(rig, no_hardware, capsys) -> None:  # type: ignore[no-untyped-def]
    rc = main(["rig", "probe", "leuven-hexapod", "--backend", "can", "--interface", "pcan",
               "--channel", "PCAN_USBBUS1", "--bitrate", "1000000"])
    assert rc == 2
    assert no_hardware == [{"interface": "pcan", "channel": "PCAN_USBBUS1", "bitrate": 1_000_000}]
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot open: no such adapter here" in err
    assert main(["rig", "probe", "leuven-hexapod", "--virtual", "--channel", "can0"]) == 2
    assert "--virtual runs on its own virtual bus" in capsys.readouterr().err


def test_rig_file_bus_settings_reach_python_can(rig, no_hardware, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    text = Path(rig.source).read_text()
    text = text.replace('can_interface = "virtual"', 'can_interface = "socketcan"')
    text = text.replace('can_channel = "shakerlab"', 'can_channel = "can1"')
    (tmp_path / "valves").mkdir()
    (tmp_path / "valves" / "shakerlab-valve.eds").write_bytes((Path(rig.source).parent / "valves" /
                                                               "shakerlab-valve.eds").read_bytes())
    (tmp_path / "rig.toml").write_text(text)
    r = CanRig(rigmod.load(tmp_path / "rig.toml"))
    with pytest.raises(RigInterfaceError):
        r.open()
    assert no_hardware == [{"interface": "socketcan", "channel": "can1", "bitrate": 1_000_000}]


def test_standard_profile_bus_load_at_800_hz() -> None:
    lay = c4.PdoLayout(c4.CIA408)
    # SYNC 1 byte: 55 + 10 = 65; three 8-byte setpoint frames (two INT32 each): 111 + 24 = 135;
    # six 6-byte TPDOs (status + INT32 actual) every 2nd SYNC: 3 x (95 + 20) = 345 -> 815 bits
    load = c4.bus_load(lay, rate=800.0, bitrate=1e6)
    assert load["bits_per_cycle"] == 65 + 3 * 135 + 3 * 115
    assert load["load"] == pytest.approx((815 * 800 + 6 * 65 * 10) / 1e6)          # 65.6 %
    assert load["load"] <= c4.MAX_BUS_LOAD
    # every actual value every cycle would not fit: 65 + 405 + 6 x 115 = 1160 bits, 93.2 %
    every = c4.bus_load(c4.PdoLayout(c4.CIA408, every=1), rate=800.0, bitrate=1e6)
    assert every["bits_per_cycle"] == 1160 and every["load"] > c4.MAX_BUS_LOAD
    # without dummy mapping, one 4-byte frame per node: 65 + 6 x (79 + 16) + 345 = 980 bits
    per_node = c4.PdoLayout(c4.CIA408, shared=False)
    assert c4.bus_load(per_node, rate=800.0, bitrate=1e6)["bits_per_cycle"] == 980
    assert c4.max_rate(per_node, bitrate=1e6) == pytest.approx((700_000 - 3900) / 980)    # 710 Hz
    print(f"\nCiA 408 profile at 800 Hz, 1 Mbit/s: {load['load']:.1%} worst case "
          f"({c4.bus_load(lay, rate=800.0, bitrate=1e6, worst_case=False)['load']:.1%} nominal); "
          f"per-node frames carry up to {c4.max_rate(per_node, bitrate=1e6):.0f} Hz")


def test_standard_profile_frames() -> None:
    lay = c4.PdoLayout(c4.CIA408)
    frames = lay.pack_setpoints([1, -2, 3, -4, 5, -6])
    assert frames == [(0x211, bytes.fromhex("01000000 feffffff")), (0x212, bytes.fromhex("03000000 fcffffff")),
                      (0x213, bytes.fromhex("05000000 faffffff"))]
    assert lay.rpdo_mapping(1) == [0x00040020, 0x66000120]         # INT32 dummy, then 0x6600:1, 32 bits
    assert lay.rpdo_mapping(4) == [0x66000120]
    assert c4.CIA408.tpdo_mapping == (0x60410010, 0x66010120)
    assert lay.unpack_tpdo(bytes.fromhex("0f00 d2029600")) == (0x000F, 0x009602D2)


def test_infeasible_bus_is_refused_with_the_rate_it_carries(rig, no_hardware) -> None:  # type: ignore[no-untyped-def]
    # 500 kbit/s: (815 x 800 + 3900) / 500 000 = 131.2 %; 0.7 x 500 000 - 3900 = 346 100 bit/s for 815-bit cycles -> 424.7 Hz
    r = CanRig(rig, interface="socketcan", channel="can0", bitrate=500_000)
    with pytest.raises(RigInterfaceError) as info:
        r.open()
    msg = str(info.value)
    assert "\n" not in msg and "131.2% of 0.5 Mbit/s at 800 Hz" in msg and "up to 425 Hz" in msg
    assert no_hardware == []                                        # refused before the bus was opened


def test_eds_without_int32_dummies_is_refused_at_800_hz(rig, no_hardware, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    eds = (Path(rig.source).parent / "valves" / "shakerlab-valve.eds").read_text().replace("Dummy0004=1",
                                                                                           "Dummy0004=0")
    (tmp_path / "valve.eds").write_text(eds)
    r = CanRig(rig, interface="socketcan", channel="can0", valve_eds=tmp_path / "valve.eds")
    with pytest.raises(RigInterfaceError, match=r"setpoint frames per node .* 78\.8% of 1 Mbit/s .* up to 710 Hz"):
        r.open()
    assert no_hardware == []


def test_probe_virtual_reads_identity_profile_and_state(capsys) -> None:  # type: ignore[no-untyped-def]
    assert main(["rig", "probe", "leuven-hexapod", "--backend", "can", "--virtual", "--json", "-"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["valve_profile"] == "cia408" and len(report["nodes"]) == 6
    for i, node in enumerate(report["nodes"], start=1):
        assert node["node"] == i and node["responds"] and node["problem"] is None
        # the EDS's [DeviceInfo] / 0x1018: product 0x408, revision 1.0; CiA 408; just booted: INIT
        assert node["device_profile"] == 408 and node["identity"]["product_code"] == 0x408
        assert node["device_state"] == "INIT" and node["status_word"] == "0x0008"
        assert node["device_mode"] == 2                        # nothing configured it: local (the EDS default)


@pytest.mark.parametrize(("old", "new", "message"), [
    ('valve_profile = "cia408"', 'valve_profile = "cia402"',
     r"hardware\.valve_profile: 'cia402' is not one of cia408, shakerlab16"),
    ('valve_eds = "valves/shakerlab-valve.eds"', 'valve_eds = ["a.eds", "b.eds"]',
     r"hardware\.valve_eds: expected an EDS path \(for every node\) or six"),
])
def test_bad_valve_keys_name_the_rig_file_and_key(rig, tmp_path: Path, old: str, new: str, message: str) -> None:  # type: ignore[no-untyped-def]
    text = Path(rig.source).read_text()
    assert old in text
    (tmp_path / "rig.toml").write_text(text.replace(old, new))
    with pytest.raises(rigmod.RigFileError, match=rf"rig\.toml: {message}"):
        rigmod.load(tmp_path / "rig.toml")


def test_missing_eds_is_refused_at_open_naming_node_and_file(rig, no_hardware, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    text = Path(rig.source).read_text().replace('valve_eds = "valves/shakerlab-valve.eds"', 'valve_eds = "nope.eds"')
    (tmp_path / "rig.toml").write_text(text)
    other = rigmod.load(tmp_path / "rig.toml")          # a rig file without its EDS still loads (the simulator)
    r = CanRig(other, interface="socketcan", channel="can0")
    with pytest.raises(RigInterfaceError) as info:
        r.open()
    assert str(info.value) == f"valve node 1 (leg1): {tmp_path / 'nope.eds'}: no such EDS file"
    assert no_hardware == []
