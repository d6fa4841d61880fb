"""``shakerlab compare``: indicators between two files against closed-form values, alignment, errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from shakerlab import io
from shakerlab.cli import main
from shakerlab.compare import compare
from shakerlab.errors import SignalError
from shakerlab.kinematics import DOF_NAMES
from shakerlab.sensors import sensors_from_dof
from shakerlab.signals import Channel, TimeHistory

FS = 800.0
UNITS = ["m/s^2"] * 3 + ["rad/s^2"] * 3


def sines(seconds: float = 20.0) -> TimeHistory:
    """Six DOFs, each a sum of sines with a whole number of periods in the record."""
    n = int(seconds * FS)
    t = np.arange(n) / FS
    freqs = [(1.0, 7.0), (2.0, 11.5), (3.5, 5.0), (0.8, 9.0), (4.0, 13.0), (6.0, 17.5)]
    data = np.column_stack([np.sin(2 * np.pi * a * t) + 0.5 * np.sin(2 * np.pi * b * t + 1.0) for a, b in freqs])
    return TimeHistory(data, FS, [Channel(d, u) for d, u in zip(DOF_NAMES, UNITS, strict=True)])


def test_a_scaled_response_gives_the_closed_form_ratios(rig) -> None:  # type: ignore[no-untyped-def]
    target = sines()
    eps = 0.03
    c = compare(target, target.with_data(target.data * (1 + eps)), rig=rig)
    assert c.kind == "dof" and c.dofs is not None
    # e = -eps t, r = (1 + eps) t, all linear: the ratios are eps and 1 + eps in every DOF and channel
    for ind in (c.dofs, c.channels):
        np.testing.assert_allclose(ind.rms_ratio, eps, rtol=1e-9)
        np.testing.assert_allclose(ind.energy_ratio, eps**2, rtol=1e-9)
        np.testing.assert_allclose(ind.response_rms_ratio, 1 + eps, rtol=1e-12)
        assert ind.weighted_rms is not None and ind.vdv is not None
        np.testing.assert_allclose(ind.weighted_rms[1] / ind.weighted_rms[0], 1 + eps, rtol=1e-9)
        np.testing.assert_allclose(ind.vdv[1] / ind.vdv[0], 1 + eps, rtol=1e-9)
    assert list(c.channels.names) == list(rig.response_names)     # a DOF target: sensors through the transform


def test_a_one_sample_delay_gives_2_sin_pi_f_over_fs(rig) -> None:  # type: ignore[no-untyped-def]
    n = int(16 * FS)
    t = np.arange(n) / FS
    f = np.array([1.0, 2.5, 5.0, 10.0, 20.0, 30.0])              # whole periods in 16 s
    target = TimeHistory(np.sin(2 * np.pi * f[None, :] * t[:, None]), FS, [f"c{i}" for i in range(6)])
    delayed = target.with_data(np.roll(target.data, 1, axis=0))
    c = compare(target, delayed, rig=rig)
    assert c.kind == "channels" and c.dofs is None
    np.testing.assert_allclose(c.channels.rms_ratio, 2 * np.sin(np.pi * f / FS), rtol=1e-9)


def test_sensor_channels_give_the_dofs_and_a_subset_gives_channels_only(rig) -> None:  # type: ignore[no-untyped-def]
    sens = sensors_from_dof(rig, sines())
    c = compare(sens, sens.with_data(sens.data * 0.9), rig=rig)
    assert c.kind == "sensor" and c.dofs is not None and list(c.dofs.names) == list(DOF_NAMES)
    np.testing.assert_allclose(c.dofs.rms_ratio, 0.1, rtol=1e-9)
    part = compare(sens, sens.with_data(sens.data * 0.9), rig=rig, channels=["z1", "z2"])
    assert part.kind == "channels" and part.dofs is None and part.channels.names == ("z1", "z2")
    with pytest.raises(SignalError, match=r"resp.rsp lacks the channels \['z3'\]"):
        compare(sens, sens.select(["x", "y1", "y2", "z1", "z2"]), rig=rig, names=("t.rsp", "resp.rsp"))


def test_a_longer_response_is_cut_at_the_span_of_its_header(rig) -> None:  # type: ignore[no-untyped-def]
    target = sines(10.0)
    n = target.n_samples
    rng = np.random.default_rng(1)
    pads = rng.normal(size=(1600, 6)), rng.normal(size=(2232, 6))
    whole = TimeHistory(np.vstack([pads[0], target.data * 1.02, pads[1]]), FS, target.channels,
                        metadata={"span_start": "1600", "span_samples": str(n)})
    c = compare(target, whole, rig=rig)
    assert c.span == (1600, n)
    assert c.dofs is not None
    np.testing.assert_allclose(c.dofs.rms_ratio, 0.02, rtol=1e-9)
    with pytest.raises(SignalError, match=f"r.h5 has {whole.n_samples} samples, t.h5 {n}"):
        compare(target, whole.with_metadata({}), rig=rig, names=("t.h5", "r.h5"))


def test_rates_that_differ_name_the_fix_in_the_interfaces_words(rig, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from shakerlab.signals import resample

    target = sines(10.0)
    slow = resample(target, 400.0)
    with pytest.raises(SignalError) as exc:
        compare(slow, target, rig=rig)
    assert "resample=True" in str(exc.value)                        # the API's words
    c = compare(slow, target, rig=rig, resample=True)
    assert c.dofs is not None and np.all(c.dofs.rms_ratio < 0.01)
    io.write(tmp_path / "t400.h5", slow)
    io.write(tmp_path / "r.h5", target)
    proc = subprocess.run([sys.executable, "-m", "shakerlab", "compare", str(tmp_path / "t400.h5"),
                           str(tmp_path / "r.h5")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert "--resample" in proc.stderr and "resample=True" not in proc.stderr   # the CLI's words


def test_cli_json_tolerance_report_and_bundled_target(tmp_path: Path) -> None:
    from shakerlab.synth import bundled_target

    target = io.read(bundled_target("IX"))
    resp = tmp_path / "resp.rsp"
    io.write(resp, target.with_data(target.data * 1.04), data_type="FLOATING_POINT")
    out = tmp_path / "c.json"
    code = main(["compare", "bundled:IX", str(resp), "--json", str(out), "--tolerance", "0.05",
                 "--report", str(tmp_path / "rep")])
    assert code == 0
    data = json.loads(out.read_text())
    assert data["within_tolerance"] is True and data["kind"] == "dof" and data["rig"] == "leuven-hexapod"
    assert [r["name"] for r in data["dofs"]] == list(DOF_NAMES)
    for row in data["dofs"] + data["channels"]:
        # the file holds float32 samples of 1.04 t: the ratio is 0.04 to float32 precision
        assert row["rms_error_ratio"] == pytest.approx(0.04, rel=1e-5)
        assert {"energy_error_ratio", "rms_response_ratio", "response_energy_ratio", "target_rms",
                "response_rms", "weighted_rms_target", "vdv_response"} <= row.keys()
    page = (tmp_path / "rep" / "index.html").read_text()
    assert "psd_channels.png" in page and "time_overlay.png" in page
    assert (tmp_path / "rep" / "psd_channels.png").stat().st_size > 1000
    assert main(["compare", "bundled:IX", str(resp), "--tolerance", "0.03"]) == 1
    assert main(["compare", "bundled:IX", str(resp), "--channels", "x,y", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["dofs"] is None and [r["name"] for r in data["channels"]] == ["x", "y"]
