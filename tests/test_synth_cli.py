"""``shakerlab target synth`` and the bundled field targets."""

from __future__ import annotations

import json

import numpy as np
import pytest

from shakerlab import comfort, io, synth
from shakerlab.cli import main

# thesis Table 3.2 (XIV, XVIII) and Table 7.2 harvesting "in" (IX): weighted RMS per DOF
THESIS_RMS = {
    "IX": (0.0869, 0.0930, 0.9106, 0.5277, 0.2630, 0.2931),
    "XIV": (0.1661, 0.4583, 0.6759, 0.2172, 0.1893, 0.1224),
    "XVIII": (0.1335, 0.2800, 1.2081, 0.4270, 0.2787, 0.1126),
}
WEIGHTING = {"x": "Wd", "y": "Wd", "z": "Wk", "roll": "We", "pitch": "We", "yaw": "We"}


@pytest.mark.parametrize("cond", synth.BUNDLED_CONDITIONS)
def test_bundled_target_is_current_and_matches_thesis(cond):
    path = synth.bundled_target(cond)
    assert path.name == f"{cond}.rsp" and path.is_file()
    h = io.read(path, keep_header=True)
    assert h.names == ("x", "y", "z", "roll", "pitch", "yaw")
    assert h.units == ("m/s^2", "m/s^2", "m/s^2", "rad/s^2", "rad/s^2", "rad/s^2")
    assert h.sample_rate == 800.0 and h.n_samples == 65536
    with open(path, "rb") as fh:
        head = fh.read(65536)
    assert b"DATA_TYPE" in head and b"FLOATING_POINT" in head
    assert path.stat().st_size >= 4 * 6 * 65536  # float32 samples
    # float32 samples of the current generator (regenerate with
    # `python tools/calibrate_synth.py --write-bundled` after changing synth)
    np.testing.assert_allclose(h.data, synth.synthesize(cond).data, rtol=1e-6, atol=1e-7)
    for d, name in enumerate(h.names):
        rms = comfort.effective_rms(comfort.weight(h.column(name), 800.0, WEIGHTING[name]))
        assert abs(rms / THESIS_RMS[cond][d] - 1) < 0.10, name


def test_cli_synth_dof_channels_and_json(tmp_path, capsys):
    out = tmp_path / "xiv.csv"
    rc = main(["target", "synth", "--condition", "XIV", "--duration", "20", "--rate", "200",
               "--seed", "7", "--json", "-", str(out)])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["condition"] == "XIV" and summary["calibrated"] is True
    assert summary["n_samples"] == 4000 and summary["sample_rate"] == 200.0
    assert set(summary["comfort"]) == {"x", "y", "z", "roll", "pitch", "yaw"}
    h = io.read(out)
    assert h.names == ("x", "y", "z", "roll", "pitch", "yaw")
    np.testing.assert_allclose(
        h.data, synth.synthesize("XIV", duration=20.0, sample_rate=200.0, seed=7).data,
        rtol=1e-9, atol=1e-12,
    )


def test_cli_synth_rig_sensor_channels_follow_eq_3_1(tmp_path):
    from shakerlab import rig as rigmod

    out = tmp_path / "ix_sensors.rsp"
    assert main(["target", "synth", "--condition", "IX", "--duration", "12",
                 "--rig", "leuven-hexapod", str(out)]) == 0
    h = io.read(out)
    rig = rigmod.load("leuven-hexapod")
    assert h.names == rig.response_names
    dof = synth.synthesize("IX", duration=12.0).data
    pos = {c.name: c.position for c in rig.response_channels}
    if {"z1", "z2", "z3", "y1", "y2"} <= set(pos):
        # thesis eq. 3.1: roll = (z3 - z1)/L2, pitch = (z1 - z2)/L1, yaw = (y2 - y1)/L1
        l2 = pos["z3"][1] - pos["z1"][1]
        l1 = pos["z2"][0] - pos["z1"][0]
        l1y = pos["y2"][0] - pos["y1"][0]
        scale = np.abs(dof).max(axis=0)
        np.testing.assert_allclose((h.column("z3") - h.column("z1")) / l2, dof[:, 3],
                                   atol=1e-5 * scale[3])
        np.testing.assert_allclose((h.column("z1") - h.column("z2")) / l1, dof[:, 4],
                                   atol=1e-5 * scale[4])
        np.testing.assert_allclose((h.column("y2") - h.column("y1")) / l1y, dof[:, 5],
                                   atol=1e-5 * scale[5])


def test_cli_list_and_errors(tmp_path, capsys):
    assert main(["target", "list", "--json", "-"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["numeral"] for r in rows][:3] == ["I", "II", "III"] and len(rows) == 18
    assert {r["numeral"] for r in rows if r["calibrated"]} == {"V", "VII", "IX", "X", "XIV", "XVIII"}
    out = tmp_path / "bad.rsp"
    assert main(["target", "synth", "--condition", "XX", str(out)]) == 2
    assert "XX" in capsys.readouterr().err
    assert not out.exists()
    assert main(["target", "synth", "--condition", "IX", "--rate", "50", str(out)]) == 2
    assert "100 Hz" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("cond", synth.BUNDLED_CONDITIONS)
def test_bundled_target_fits_the_rig(cond):
    """The target is measurable by the rig's +-2 g accelerometers and within its rated
    single-DOF amplitudes (displacement from drift-free double integration above 0.3 Hz)."""
    from shakerlab import rig as rigmod
    from shakerlab.sensors import sensors_from_dof

    rig = rigmod.load("leuven-hexapod")
    h = io.read(synth.bundled_target(cond))
    sensors = sensors_from_dof(rig, h)
    assert np.abs(sensors.data).max() < 0.5 * rig.sensors.range
    n = h.n_samples
    f = np.fft.rfftfreq(n, 1.0 / h.sample_rate)
    spec = np.fft.rfft(h.data, axis=0)
    with np.errstate(divide="ignore"):
        gain = np.where(f > 0.3, -1.0 / (2 * np.pi * np.maximum(f, 1e-9)) ** 2, 0.0)
    disp = np.fft.irfft(spec * gain[:, None], n, axis=0)
    assert np.all(np.abs(disp).max(axis=0) < 0.5 * rig.envelope.dof_amplitude)
