"""Rig-file loading: every error names the file and the key."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from shakerlab import rig as rigmod
from shakerlab.errors import RigFileError

BUNDLED = rigmod.bundled_rig_path()
TEXT = BUNDLED.read_text()


def test_bundled_rig_carries_the_thesis_numbers():
    rig = rigmod.load()
    assert rig.platform.size == (2.25, 2.25)
    assert rig.payload.mass == 500.0
    assert rig.cylinder.stroke == 0.3
    assert rig.cylinder.piston_diameter == pytest.approx(0.050)
    assert rig.cylinder.rod_diameter == pytest.approx(0.036)
    assert rig.valve.bandwidth == 120.0
    assert rig.valve.rated_flow == pytest.approx(1.5e-3)          # 90 l/min
    assert rig.hydraulics.supply_pressure == pytest.approx(16e6)
    assert rig.hydraulics.pump_flow == pytest.approx(4.75e-3)     # 285 l/min
    assert rig.platform.first_mode_frequency == pytest.approx(38.52)
    assert rig.sample_rate == 800.0
    assert [(p.frequency, p.amplitude) for p in rig.spec] == [(1.0, 0.1), (10.0, 0.001)]
    np.testing.assert_allclose(rig.envelope.dof_amplitude, [0.15, 0.15, 0.15, 0.2, 0.2, 0.2])
    assert rig.drive_names == ("leg1", "leg2", "leg3", "leg4", "leg5", "leg6")
    assert rig.response_names == ("x", "y1", "y2", "z1", "z2", "z3")
    # thesis ch. 7.1.1: 31 kN piston side and 15 kN rod side at 16 MPa
    assert rig.cylinder.piston_area * 16e6 == pytest.approx(31e3, rel=0.02)
    assert rig.cylinder.annulus_area * 16e6 == pytest.approx(15e3, rel=0.02)
    assert rig.base_joints.shape == (6, 3) and rig.platform_joints.shape == (6, 3)


def load_text(tmp_path: Path, text: str):
    path = tmp_path / "bad-rig.toml"
    path.write_text(text)
    return path, lambda: rigmod.load(path)


def sub(pattern: str, repl: str, count: int = 1) -> str:
    new, n = re.subn(pattern, repl, TEXT, count=count, flags=re.M)
    assert n == count, pattern
    return new


VERTICAL_LEGS_BASE = "base_joints = " + str(
    [[x, y, round(1.30 - 0.10 - 1.0486, 6)] for x, y, _ in rigmod.load().platform_joints.tolist()]
)

CASES = {
    "unknown key": (sub(r"^mass = \"350 kg\"", 'mass = "350 kg"\ncolour = "blue"'), "platform.colour", "unknown key"),
    "unknown section": (TEXT + "\n[pneumatics]\nx = 1\n", "[pneumatics]", "unknown section"),
    "missing key": (sub(r"^stroke = .*$", ""), "cylinder.stroke", "missing key"),
    "missing section": (sub(r"^\[valve\]$", "[valve_old]"), "valve", "unknown section"),
    "wrong type": (sub(r"^adc_bits = 16", 'adc_bits = "sixteen"'), "sensors.adc_bits", "expected an integer"),
    "wrong unit": (sub(r'^stroke = "0.3 m"', 'stroke = "0.3 kg"'), "cylinder.stroke", "not a length unit"),
    "unknown unit": (sub(r'^rated_flow = "90 l/min"', 'rated_flow = "90 gpm"'), "valve.rated_flow", "not a flow unit"),
    "non-physical": (sub(r'^supply_pressure = "16 MPa"', 'supply_pressure = "-16 MPa"'), "hydraulics.supply_pressure", "non-physical"),
    "rod wider than piston": (sub(r'^rod_diameter = "36 mm"', 'rod_diameter = "60 mm"'), "cylinder.rod_diameter", "smaller"),
    "coincident joints": (
        sub(r"^platform_joints = \[\[-0.745, 0.086, -0.1\], \[-0.745, -0.086, -0.1\]",
            "platform_joints = [[-0.745, 0.086, -0.1], [-0.745, 0.086, -0.1]"),
        "geometry.platform_joints", "coincide",
    ),
    "legs not at mid-stroke": (sub(r'^home_height = "1.30 m"', 'home_height = "1.40 m"'), "geometry.home_height", "mid-stroke"),
    "singular Jacobian": (sub(r"^base_joints = .*$", VERTICAL_LEGS_BASE), "geometry", "singular"),
    "drive unit": (sub(r'^unit = "m"$', 'unit = "V"'), "drive[0].unit", "position setpoints"),
    "duplicate sensor": (sub(r'^name = "y2"', 'name = "y1"'), "[[drive]]/[[sensor]]", "duplicate"),
    "invalid toml": (TEXT.replace("[rig]", "[rig"), "bad-rig.toml", "not valid TOML"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_rig_file_errors_name_file_and_key(tmp_path, case):
    text, key, problem = CASES[case]
    path, load = load_text(tmp_path, text)
    with pytest.raises(RigFileError) as info:
        load()
    message = str(info.value)
    assert str(path) in message
    assert key in message
    assert problem in message


def test_missing_file_is_a_rig_file_error(tmp_path):
    with pytest.raises(RigFileError, match="not found"):
        rigmod.load(tmp_path / "nope.toml")


def test_bundled_name_resolves():
    assert rigmod.load("leuven-hexapod").name == "leuven-hexapod"


def test_quantity_strings_and_bare_numbers_agree(tmp_path):
    text = sub(r'^rated_flow = "90 l/min"', "rated_flow = 0.0015")
    path, load = load_text(tmp_path, text)
    assert load().valve.rated_flow == pytest.approx(rigmod.load().valve.rated_flow)


def test_one_setpoint_and_feedback_step_for_the_simulator_and_the_valve_codec():
    """The controllers' count is the stroke over 2**bits (rig file: 0.3 m, 16 bits -> 4.578 um);
    the simulated controllers, the simulator backend and the CiA 408 codec all use that one number."""
    from shakerlab.drivers.cia408 import PositionCodec
    from shakerlab.simulator import SimulatorBackend
    from shakerlab.simulator import integrate as ig
    from shakerlab.simulator.params import build

    rig = rigmod.load(rigmod.bundled_rig_path())
    assert rig.setpoint_step == pytest.approx(0.3 / 65536, rel=1e-12)
    assert rig.feedback_step == pytest.approx(0.3 / 65536, rel=1e-12)
    consts = build(rig, None).C
    assert consts[ig.C_SPLSB] == rig.setpoint_step and consts[ig.C_FBLSB] == rig.feedback_step
    assert PositionCodec.for_rig(rig).lsb == rig.setpoint_step
    assert PositionCodec.for_rig(rig, bits=12).lsb == pytest.approx(0.3 / 4096, rel=1e-12)
    assert SimulatorBackend(rig).setpoint_step == rig.setpoint_step
