"""The measurement floor, the floor-aware tolerance, the reach check before anything moves,
and the supply-flow check (issue 13), against closed-form numbers."""

from __future__ import annotations

import numpy as np
import pytest

from shakerlab import io, synth
from shakerlab.drivecheck import ALLOWED_SUPPLY_SAG, supply_flow
from shakerlab.errors import ReplicationError
from shakerlab.simulator import SimulatorBackend
from shakerlab.simulator.linear import LinearPlant
from shakerlab.twr.estimate import period_noise
from shakerlab.twr.indicators import StopCriteria, stop_reason
from shakerlab.twr.iteration import Replication
from shakerlab.units import STANDARD_GRAVITY


def test_period_noise_of_white_noise_is_its_band_share() -> None:
    """White noise of RMS s per sample at fs has the one-sided density 2 s^2 / fs; in a band B
    its RMS is s sqrt(2 B / fs). A periodic signal under it does not count."""
    rng = np.random.default_rng(3)
    fs, period, n_periods, start = 800.0, 4096, 4, 100
    n = start + n_periods * period
    t = np.arange(n) / fs
    periodic = np.sin(2 * np.pi * (fs / period) * 37 * t)[:, None] * np.array([[1.0, 5.0]])
    sigma = np.array([0.01, 0.03])
    band = (0.3, 40.0)
    records = [periodic + sigma * rng.standard_normal((n, 2)) for _ in range(6)]
    got = period_noise(records, sample_rate=fs, period=period, start=start, n_periods=n_periods, band=band)
    expected = sigma * np.sqrt(2 * (band[1] - band[0]) / fs)
    np.testing.assert_allclose(got, expected, rtol=0.05)


def test_stop_criteria_judge_each_channel_against_its_floor() -> None:
    stop = StopCriteria(tolerance=0.05, floor_factor=1.5)
    tol = stop.tolerances(np.array([0.01, 0.033, 0.04, 0.2]), 4)
    np.testing.assert_allclose(tol, [0.05, 0.05, 0.06, 0.3])
    np.testing.assert_allclose(StopCriteria(floor_factor=0).tolerances(np.array([0.2]), 1), [0.05])

    class Ind:
        def __init__(self, r: list[float]) -> None:
            self.rms_ratio = np.array(r)
            self.overall_rms_ratio = float(np.max(r))

    hist = [Ind([0.04, 0.04, 0.055, 0.25])]
    assert stop_reason(hist, stop, 0) is None                      # plain tolerance: not within
    assert stop_reason(hist, stop, 0, tol) == "converged"          # floor-aware: within


def test_simulator_fresh_noise_floor_is_the_rig_files_noise_density(rig) -> None:  # type: ignore[no-untyped-def]
    """Two plays of one drive with fresh noise differ by the sensor noise: in a band B a
    sensor of density n (g/sqrt(Hz)) carries n g0 sqrt(B) RMS; the difference of two plays
    sqrt(2) times that. With ``noise="repeat"`` the two plays are identical."""
    from shakerlab.signals import Channel, TimeHistory
    from shakerlab.twr.indicators import band_limit

    n = 16000
    drive = TimeHistory(np.zeros((n, 6)), rig.sample_rate, [Channel(d, "m") for d in rig.drive_names])
    band = (1.0, 40.0)
    plays = {}
    for mode in ("fresh", "repeat"):
        with SimulatorBackend(rig, seed=4, noise=mode) as be:
            be.arm()
            a, b = (np.column_stack([r.column(c) for c in rig.response_names]) for r in (be.play(drive), be.play(drive)))
        plays[mode] = (a, b)
    a, b = plays["repeat"]
    assert np.array_equal(a, b)
    a, b = plays["fresh"]
    diff = band_limit(a - b, rig.sample_rate, band)[2000:-2000]
    expected = rig.sensors.noise_density * STANDARD_GRAVITY * np.sqrt(band[1] - band[0]) * np.sqrt(2)
    np.testing.assert_allclose(np.sqrt(np.mean(diff**2, axis=0)), expected, rtol=0.15)


def test_engine_floor_from_the_identification_matches_the_plant_noise(rig) -> None:  # type: ignore[no-untyped-def]
    """On a linear plant with white sensor noise s per sample the identification's period
    scatter gives each sensor's noise s sqrt(2 B / fs) in the band, and the DOF noise through
    the sensor transform; the floor is that over the target's band RMS."""
    from shakerlab.sensors import dof_matrix
    from shakerlab.twr.iteration import IdentificationOptions

    sigma = 0.02
    full = io.read(synth.bundled_target("IX"))
    target = full.with_data(full.data[:16384])
    plant = LinearPlant(rig, noise=sigma, seed=1)
    rep = Replication(rig, plant, target, identification=IdentificationOptions(n_realisations=1, steps=1))
    ident = rep.identify()
    assert ident.noise is not None
    band = rep.options.band
    per_sensor = sigma * np.sqrt(2 * (band[1] - band[0]) / rig.sample_rate)
    np.testing.assert_allclose(ident.noise.sensor, per_sensor, rtol=0.1)
    per_dof = per_sensor * np.sqrt(np.sum(dof_matrix(rig) ** 2, axis=1))
    np.testing.assert_allclose(ident.noise.dof, per_dof, rtol=0.1)
    assert rep.floor is not None and rep.floor.shape == (6,)
    np.testing.assert_allclose(rep.tolerances, np.maximum(0.05, 1.5 * rep.floor))


def test_unreachable_target_refused_before_anything_moves(rig) -> None:  # type: ignore[no-untyped-def]
    target = io.read(synth.bundled_target("XVIII"))
    far = target.with_data(target.data * 3.0)
    plant = LinearPlant(rig)
    plays = []
    original = plant.play

    def counting(drive, **kw):  # type: ignore[no-untyped-def]
        plays.append(drive.n_samples)
        return original(drive, **kw)

    plant.play = counting  # type: ignore[method-assign]
    rep = Replication(rig, plant, far)
    with pytest.raises(ReplicationError) as err:
        rep.identify()
    msg = str(err.value)
    assert "before identification" in msg and "leg" in msg and "at t = " in msg and "%" in msg
    assert plays == []
    assert Replication(rig, LinearPlant(rig), target).reachability() is None


def test_supply_flow_deficit_is_the_integral_of_the_excess(rig) -> None:  # type: ignore[no-untyped-def]
    """All legs extending at v draw 6 A_p v; above the pump's flow the accumulator gives the
    excess, (6 A_p v - Q_p) t after t seconds; its usable volume is V0 ((1/(1-sag))^(1/1.4) - 1)."""
    fs = rig.sample_rate
    a_p = rig.cylinder.piston_area
    q_p = rig.hydraulics.pump_flow
    v = 1.5 * q_p / (6 * a_p)                # 50 % above the pump
    n = int(2 * fs)
    legs = np.outer(np.arange(n) / fs, np.full(6, v))
    rep = supply_flow(rig, legs)
    np.testing.assert_allclose(rep.flow[1:-1], 6 * a_p * v, rtol=1e-9)
    np.testing.assert_allclose(rep.deficit[-2], (6 * a_p * v - q_p) * (n - 1) / fs, rtol=1e-3)
    usable = rig.hydraulics.accumulator_volume * ((1 / (1 - ALLOWED_SUPPLY_SAG)) ** (1 / 1.4) - 1)
    assert rep.usable == pytest.approx(usable)
    assert rep.ok == (rep.deficit.max() <= usable)
    # retracting draws the annulus area's flow
    back = supply_flow(rig, -legs)
    np.testing.assert_allclose(back.flow[1:-1], 6 * rig.cylinder.annulus_area * v, rtol=1e-9)
