"""The simulator's interface: channels, determinism, block independence, refusing bad input, CLI."""

from __future__ import annotations

import numpy as np
import pytest

from shakerlab.drivers import DriveRejectedError, open_backend
from shakerlab.errors import SignalError
from shakerlab.signals import Channel, TimeHistory
from shakerlab.simulator import Simulator, SimulatorBackend, simulate

G0 = 9.80665


@pytest.fixture(scope="module")
def sim(rig):  # type: ignore[no-untyped-def]
    return Simulator(rig, seed=7)


def faded_sine(rig, amp: float, freq: float, seconds: float) -> np.ndarray:  # type: ignore[no-untyped-def]
    fs = rig.sample_rate
    t = np.arange(int(seconds * fs)) / fs
    env = np.minimum(1.0, np.minimum(t, t[-1] - t) / 0.25)
    x = amp * np.sin(2 * np.pi * freq * t) * env
    return np.column_stack([x * (1.0 + 0.1 * k) for k in range(6)])


def as_drive(rig, setpoints: np.ndarray, rate: float | None = None) -> TimeHistory:  # type: ignore[no-untyped-def]
    return TimeHistory(setpoints, rig.sample_rate if rate is None else rate,
                       [Channel(n, "m") for n in rig.drive_names])


def test_output_channels_follow_the_rig_file(rig, sim):  # type: ignore[no-untyped-def]
    assert sim.sample_rate == rig.sample_rate
    assert sim.n_response == len(rig.response_names)
    assert sim.output_names[: sim.n_response] == rig.response_names
    assert "leg1_position" in sim.output_names and "supply_pressure" in sim.output_names
    out = sim.step(np.zeros((10, 6)))
    assert out.shape == (10, len(sim.output_names))
    assert sim.leg_positions.shape == (6,) and sim.leg_velocities.shape == (6,)


def test_static_readings_are_the_gravity_component(rig, sim):  # type: ignore[no-untyped-def]
    """At rest the capacitive sensors read the specific force: +1 g on the vertical axes."""
    sim.reset()
    out = sim.step(np.zeros((400, 6)))
    mean = out[:, : sim.n_response].mean(axis=0)
    for ch, m in zip(rig.response_channels, mean, strict=True):
        expected = G0 * ch.direction[2]
        assert abs(m - expected) < 0.01, (ch.name, m)


def test_accelerometer_noise_and_adc(rig, sim):  # type: ignore[no-untyped-def]
    """Readings sit on the 16-bit +-2 g grid, with noise no quieter than 10 ug/sqrt(Hz)."""
    sim.reset()
    out = sim.step(np.zeros((1600, 6)))[:, : sim.n_response]
    lsb = 2 * rig.sensors.range / 2**rig.sensors.adc_bits
    assert np.allclose(out / lsb, np.round(out / lsb), atol=1e-6)
    from scipy import signal

    f, pxx = signal.welch(out[:, 1] - out[:, 1].mean(), fs=rig.sample_rate, nperseg=400)
    band = (f > 50) & (f < 200)   # above the controller's limit-cycle content
    density = np.sqrt(np.mean(pxx[band])) / G0
    assert density >= 10e-6
    assert abs(density - max(rig.sensors.noise_density, 10e-6)) < 0.3 * rig.sensors.noise_density


def test_same_seed_same_response_any_block_size(rig):  # type: ignore[no-untyped-def]
    sp = faded_sine(rig, 2e-3, 3.0, 1.5)
    a = Simulator(rig, seed=3)
    whole = a.step(sp)
    a.reset()
    parts = np.vstack([a.step(sp[i:i + 97]) for i in range(0, sp.shape[0], 97)])
    assert np.array_equal(whole, parts)
    b = Simulator(rig, seed=4)
    other = b.step(sp)
    assert not np.array_equal(whole[:, :6], other[:, :6])
    # the noise differs, the motion does not
    assert np.allclose(whole[:, 6:], other[:, 6:], atol=2e-2 * np.abs(whole[:, 6:]).max(axis=0) + 1e-5)


def test_backend_play_matches_simulate(rig):  # type: ignore[no-untyped-def]
    drive = as_drive(rig, faded_sine(rig, 1e-3, 5.0, 1.0))
    with open_backend("sim", rig, seed=11) as r:
        assert isinstance(r, SimulatorBackend)
        r.arm()
        resp = r.play(drive, block_size=128)
        status = r.status()
    assert resp.names == rig.response_names and resp.sample_rate == rig.sample_rate
    assert status.leg_positions.shape == (6,)
    offline = simulate(rig, drive, seed=11)
    assert np.array_equal(offline.data, resp.data)
    aux = simulate(rig, drive, seed=11, auxiliary=True)
    assert aux.names[:6] == rig.response_names and "leg6_spool" in aux.names


@pytest.mark.parametrize("problem", ["nan", "inf", "channels", "names", "rate", "empty"])
def test_bad_drives_are_refused_before_integration(rig, problem):  # type: ignore[no-untyped-def]
    sp = faded_sine(rig, 1e-3, 2.0, 0.5)
    names = list(rig.drive_names)
    rate = rig.sample_rate
    if problem == "nan":
        sp[100, 2] = np.nan
    elif problem == "inf":
        sp[5, 0] = np.inf
    elif problem == "channels":
        sp = sp[:, :5]
        names = names[:5]
    elif problem == "names":
        names[3] = "leg4x"
    elif problem == "rate":
        rate = rig.sample_rate / 2
    elif problem == "empty":
        sp = sp[:0]
    backend = SimulatorBackend(rig, seed=0)
    sim = backend.simulator
    before = sim.state
    if problem in ("nan", "inf"):
        # a TimeHistory cannot even hold them; the array path is refused by both layers
        with pytest.raises(DriveRejectedError):
            backend.check_envelope(sp)
        with pytest.raises(SignalError, match="setpoint for leg"):
            sim.step(sp)
    else:
        drive = TimeHistory(sp, rate, [Channel(n, "m") for n in names])
        with pytest.raises(DriveRejectedError):
            simulate(rig, drive)
        backend.open()
        backend.arm()
        with pytest.raises(DriveRejectedError):
            backend.play(drive)
        if problem == "channels":
            with pytest.raises(SignalError, match="shape"):
                sim.step(sp)
    assert np.array_equal(sim.state, before), "nothing may be integrated for a refused drive"


def test_step_refuses_wrong_shapes(sim):  # type: ignore[no-untyped-def]
    for bad in (np.zeros(6), np.zeros((3, 7)), [["a"] * 6]):
        with pytest.raises(SignalError):
            sim.step(bad)
    assert sim.step(np.zeros((0, 6))).shape == (0, len(sim.output_names))


def test_cli_play_removes_static_part_and_writes_dof(rig, tmp_path):  # type: ignore[no-untyped-def]
    from shakerlab import io
    from shakerlab.cli import main

    drive_path = tmp_path / "drive.csv"
    io.write(drive_path, as_drive(rig, faded_sine(rig, 1e-3, 4.0, 1.0)))
    out = tmp_path / "resp.csv"
    assert main(["play", "--drive", str(drive_path), "--out", str(out), "--seed", "2"]) == 0
    resp = io.read(out)
    assert resp.names == rig.response_names
    assert abs(resp.column("z1").mean()) < 0.05          # gravity removed
    assert main(["play", "--drive", str(drive_path), "--out", str(out), "--keep-dc"]) == 0
    assert abs(io.read(out).column("z1").mean() - G0) < 0.05
    assert main(["play", "--drive", str(drive_path), "--out", str(out), "--dof"]) == 0
    assert io.read(out).names == ("x", "y", "z", "roll", "pitch", "yaw")
    bad = tmp_path / "bad.csv"
    io.write(bad, TimeHistory(np.zeros((10, 6)), rig.sample_rate / 2, [Channel(n, "m") for n in rig.drive_names]))
    assert main(["play", "--drive", str(bad), "--out", str(tmp_path / "x.csv")]) == 2
    assert not (tmp_path / "x.csv").exists()
