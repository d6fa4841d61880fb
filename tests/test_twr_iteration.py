"""The TWR engine on the linear test plant (backend "model"): convergence, edges, resume,
divergence guard, model update, DOF space and bad input."""

from __future__ import annotations

import numpy as np
import pytest

from shakerlab import rig as rigfile
from shakerlab.drivers import open_backend
from shakerlab.errors import ReplicationError
from shakerlab.kinematics import DOF_NAMES, jacobian
from shakerlab.sensors import dof_matrix
from shakerlab.signals import Channel, TimeHistory, resample
from shakerlab.simulator.linear import LinearPlant
from shakerlab.twr import FRF, IdentificationOptions, Replication, StopCriteria
from shakerlab.twr.excitation import band_limited_noise

RIG = rigfile.load()
FS = RIG.sample_rate
LEVELS = np.array([0.25, 0.3, 0.6, 0.4, 0.3, 0.2])   # m/s^2, rad/s^2 RMS


def _target(n: int = 65536, scale: float = 0.2, seed: int = 5, band=(0.5, 30.0)) -> TimeHistory:
    """A non-periodic DOF target that starts and ends at rest (1 s fades), like shakerlab.synth."""
    x = band_limited_noise(n, 6, sample_rate=FS, band=band, fade=1.0, seed=seed)
    x = x / x.std(axis=0) * LEVELS * scale
    units = ["m/s^2"] * 3 + ["rad/s^2"] * 3
    return TimeHistory(x, FS, [Channel(d, u) for d, u in zip(DOF_NAMES, units, strict=True)])


class CountingPlant(LinearPlant):
    plays = 0

    def play(self, drive, **kw):  # type: ignore[no-untyped-def]
        type(self).plays += 1
        return super().play(drive, **kw)


def _quiet(**kw):
    kw.setdefault("fatigue", False)
    kw.setdefault("comfort", False)
    return kw


def test_backend_is_registered_as_model() -> None:
    plant = open_backend("model", RIG)
    assert isinstance(plant, LinearPlant) and plant.name == "model"


def test_linear_plant_frf_is_exact() -> None:
    plant = LinearPlant(RIG).open()
    plant.arm()
    n = 8192
    legs = band_limited_noise(n, 6, sample_rate=FS, band=(0.5, 30.0), fade=1.0, seed=1)
    legs = np.vstack([legs * 1e-4 / legs.std(axis=0), np.zeros((1600, 6))])   # then 2 s at rest
    resp = plant.play(TimeHistory(legs, FS, [Channel(c, "m") for c in RIG.drive_names])).data
    resp = resp - resp[0]                                   # the static gravity reading
    f = np.fft.rfftfreq(legs.shape[0], 1 / FS)
    pred = np.einsum("foi,fi->fo", plant.frf(f).data, np.fft.rfft(legs, axis=0))
    # the plant has settled at the end: linear and circular convolution agree
    np.testing.assert_allclose(np.fft.rfft(resp, axis=0), pred, atol=1e-7 * np.abs(pred).max())


def test_acceptance_linear_plant_reaches_1e6_in_three_iterations() -> None:
    """Acceptance 1: known linear plant, identified by orthogonal multisines, long (65 536
    samples) non-periodic target: relative error <= 1e-6 within 3 iterations."""
    plant = LinearPlant(RIG).open()
    rep = Replication(RIG, plant, _target(), **_quiet(
        gain=1.0, stop=StopCriteria(tolerance=1e-6, max_iterations=3)))
    ident = rep.identify()
    assert ident.frf.n_freq > 100
    results = list(rep.iterate())
    worst = [r.indicators.worst_rms_ratio for r in results]
    assert worst[-1] <= 1e-6, worst
    assert len(results) <= 3
    for r in results:            # every drive starts and ends at home
        assert np.all(r.drive.data[0] == 0) and np.all(r.drive.data[-1] == 0)


def test_known_frf_converges_and_edges_are_clean() -> None:
    plant = LinearPlant(RIG).open()
    target = _target(seed=9)
    rep = Replication(RIG, plant, target, **_quiet(
        gain=1.0, model_update=None, stop=StopCriteria(tolerance=1e-9, max_iterations=3)))
    rep.use_model(plant.frf(np.fft.rfftfreq(4096, 1 / FS)[1:]))
    last = list(rep.iterate())[-1]
    assert last.indicators.worst_rms_ratio < 1e-6
    # no edge artefacts: the first and last second are as accurate as the middle
    resp = rep.response_in_target_channels(last.response).data
    from shakerlab.twr.indicators import band_limit

    err = band_limit(target.data - resp, FS, (0.3, 40.0))
    ref = np.sqrt(np.mean(band_limit(target.data, FS, (0.3, 40.0)) ** 2))
    edges = np.sqrt(np.mean(np.r_[err[:800], err[-800:]] ** 2))
    assert edges < 1e-5 * ref


def test_periodic_target_is_exact_after_one_play() -> None:
    n = 16384
    k = np.arange(1, 400)
    rng = np.random.default_rng(2)
    spec = np.zeros((n // 2 + 1, 6), complex)
    spec[k] = np.exp(2j * np.pi * rng.random((k.size, 6)))
    x = np.fft.irfft(spec, n, axis=0)
    x = x / x.std(axis=0) * LEVELS * 0.2
    target = TimeHistory(x, FS, list(DOF_NAMES))
    plant = LinearPlant(RIG).open()
    rep = Replication(RIG, plant, target, **_quiet(space="sensor",
        periodic=True, pad=4.0, gain=1.0, stop=StopCriteria(tolerance=1e-9, max_iterations=1)))
    f = np.fft.rfftfreq(n, 1 / FS)
    rep.use_model(plant.frf(f[1:]))        # the exact FRF on the target's own lines
    first = next(rep.iterate())
    assert first.indicators.worst_rms_ratio < 1e-8
    assert first.drive.n_samples == n + 2 * int(rep.options.pad * FS)


def test_a_trial_play_leaves_the_iteration_alone() -> None:
    """``trial`` and ``corrected``, the offline plays the twin's search is made of: on a linear
    plant with its exact FRF, the zero drive's error corrected at gain 1 is the target
    exactly (eq. 7.1 with the true inverse); neither touches the iteration's history, whose
    first play of the same drive then shows the same error; a drive beyond the envelope
    is refused, not played."""
    n = 16384
    rng = np.random.default_rng(3)
    spec = np.zeros((n // 2 + 1, 6), complex)
    spec[1:400] = np.exp(2j * np.pi * rng.random((399, 6)))
    x = np.fft.irfft(spec, n, axis=0)
    target = TimeHistory(x / x.std(axis=0) * LEVELS * 0.2, FS, list(DOF_NAMES))
    plant = LinearPlant(RIG).open()
    rep = Replication(RIG, plant, target, **_quiet(space="sensor", periodic=True, pad=4.0, gain=1.0,
                                                 stop=StopCriteria(tolerance=1e-9, max_iterations=1)))
    rep.use_model(plant.frf(np.fft.rfftfreq(n, 1 / FS)[1:]))
    zero = np.zeros((rep.n_record, 6))
    played = rep.trial(zero)
    assert played is not None
    ind0, error = played
    assert ind0.worst_rms_ratio == pytest.approx(1.0, rel=1e-9)      # no drive: the whole target
    drive = rep.corrected(zero, error, gain=1.0)
    again = rep.trial(drive)
    assert again is not None and again[0].worst_rms_ratio < 1e-8
    assert rep.last_indicators is None
    assert rep.trial(50.0 * drive) is None                # beyond the stroke: refused
    first = next(rep.iterate())
    assert first.indicators.worst_rms_ratio == pytest.approx(again[0].worst_rms_ratio, rel=1e-6, abs=1e-12)
    assert rep.last_indicators is first.indicators


def test_dof_space_converges_through_the_inverse_kinematics() -> None:
    plant = LinearPlant(RIG).open()
    rep = Replication(RIG, plant, _target(32768), **_quiet(
        space="dof", gain=1.0, stop=StopCriteria(tolerance=1e-12, max_iterations=4, patience=4)))
    rep.identify()
    worst = [r.indicators.worst_rms_ratio for r in rep.iterate()]
    # the plant is linear in leg space; the exact inverse kinematics make the DOF-space map
    # mildly non-linear, which the iteration removes
    assert worst[-1] < 1e-3 * worst[0] and worst[-1] < 1e-4, worst
    assert rep.fine_model.input_names == DOF_NAMES


def test_dof_space_is_identified_leg_by_leg_and_mapped_through_the_kinematics() -> None:
    plant = CountingPlant(RIG).open()
    CountingPlant.plays = 0
    rep = Replication(RIG, plant, _target(32768), **_quiet(space="dof"))
    ident = rep.identify()
    # the excitation drove the legs (the identification's own records are leg records)
    assert all(d.names == RIG.drive_names for d in ident.drives)
    assert CountingPlant.plays == len(ident.drives) * len(ident.steps)
    assert ident.frf.input_names == RIG.drive_names and ident.frf.output_names == RIG.response_names
    frf = rep.model
    assert frf is not None and frf.input_names == DOF_NAMES and frf.output_names == DOF_NAMES
    # H_dof = D H_legs J: the sensor-to-DOF transform (eq. 3.1) after the plant's exact
    # leg FRF after the kinematic Jacobian at home
    f = frf.frequencies
    band = (f >= 0.5) & (f <= 30.0)
    want = np.einsum("ds,fsl,lp->fdp", dof_matrix(RIG), plant.frf(f).data, jacobian(RIG, np.zeros(6)))
    rel = np.linalg.norm(frf.data - want, axis=(1, 2)) / np.linalg.norm(want, axis=(1, 2))
    assert np.max(rel[band]) < 1e-3, np.max(rel[band])
    # and that is the rigid-body physics: a pose's acceleration is -(2 pi f)^2 times the
    # pose (times the servo response) on the diagonal, the translations at 1-3 Hz
    low = (f >= 1.0) & (f <= 3.0)
    diag = np.abs(np.einsum("fii->fi", want[low]))
    assert np.allclose(diag[:, :3] / (2 * np.pi * f[low, None]) ** 2, 1.0, atol=0.15)


def test_resume_continues_where_it_stopped() -> None:
    plant = LinearPlant(RIG, noise=1e-4, seed=3).open()
    opts = _quiet(gain=0.6, model_update=None, stop=StopCriteria(tolerance=1e-9, max_iterations=3))
    rep = Replication(RIG, plant, _target(16384), **opts)
    ident = rep.identify()
    first = list(rep.iterate())
    assert [r.iteration for r in first] == [1, 2, 3]
    again = Replication(RIG, plant, _target(16384), **opts)
    again.use_model(ident)
    again.resume(first[1].drive_space, iteration=2, response=first[1].response)
    third = next(again.iterate())
    assert third.iteration == 3
    np.testing.assert_allclose(third.drive.data, first[2].drive.data, atol=1e-12)
    # resume without a response plays the given drive as that iteration
    again.resume(first[2].drive, iteration=3)
    assert next(again.iterate()).iteration == 3


def test_divergence_guard_halves_the_gain_and_restarts_from_the_best() -> None:
    plant = LinearPlant(RIG).open()
    rep = Replication(RIG, plant, _target(16384), **_quiet(
        gain=1.0, model_update=None,
        stop=StopCriteria(tolerance=1e-9, max_iterations=5, patience=5, divergence=1.2)))
    exact = plant.frf(np.fft.rfftfreq(4096, 1 / FS)[1:])
    rep.use_model(exact.replace(data=exact.data * 0.4))     # the inverse over-corrects 2.5 x
    res = list(rep.iterate())
    worst = [r.indicators.worst_rms_ratio for r in res]
    assert worst[0] == pytest.approx(1.5, rel=1e-2)            # response 2.5 x the target
    assert worst[1] > 1.2 * worst[0]                           # diverging
    assert res[2].gain_scale == 0.5 and worst[2] == pytest.approx(0.375, rel=1e-2)
    assert worst[-1] < 0.05 and res[-1].best


def test_divergence_guard_acts_only_in_the_band_that_diverged() -> None:
    """Model 0.4 x the plant in 10-14 Hz (the correction overshoots 2.5 x: the error there
    grows 1.5 x per step) and 0.8 x elsewhere (overshoot 1.25 x: converging). Closed form
    per line, from the best (first) iteration's error e0 = -1.5 T in the band: the guard
    returns there to the best drive at half gain, e2 = (1 - 0.5 * 2.5) e0 = 0.375 T;
    elsewhere it keeps the last drive at full gain, e2 = (1 - 1.25)^3 T = -0.0156 T."""
    from shakerlab.twr.indicators import band_limit

    plant = LinearPlant(RIG).open()
    target = _target(16384)
    rep = Replication(RIG, plant, target, **_quiet(
        gain=1.0, model_update=None,
        stop=StopCriteria(tolerance=1e-9, max_iterations=3, patience=5, divergence=1.2)))
    exact = plant.frf(np.fft.rfftfreq(4096, 1 / FS)[1:])
    f = exact.frequencies
    factor = np.where((f > 10.0) & (f < 14.0), 0.4, 0.8)
    rep.use_model(exact.replace(data=exact.data * factor[:, None, None]))
    res = list(rep.iterate())
    assert res[1].indicators.overall_rms_ratio > 1.2 * res[0].indicators.overall_rms_ratio

    def ratio(r, band):  # type: ignore[no-untyped-def]
        resp = rep.response_in_target_channels(r.response).data
        e = band_limit(target.data - resp, FS, band)
        return float(np.sqrt(np.sum(e**2) / np.sum(band_limit(target.data, FS, band) ** 2)))

    assert res[2].gain_scale == 1.0                            # not lowered everywhere
    assert ratio(res[0], (11.0, 13.0)) == pytest.approx(1.5, rel=0.02)
    assert ratio(res[2], (11.0, 13.0)) == pytest.approx(0.375, rel=0.05)
    for band in ((1.0, 8.0), (16.0, 28.0)):
        assert ratio(res[0], band) == pytest.approx(0.25, rel=0.02)
        assert ratio(res[2], band) == pytest.approx(0.25**3, rel=0.05)


def test_secant_update_cuts_iterations() -> None:
    plant = LinearPlant(RIG).open()
    exact = plant.frf(np.fft.rfftfreq(4096, 1 / FS)[1:])

    def iterations(update):
        rep = Replication(RIG, plant, _target(16384), **_quiet(
            gain=1.0, model_update=update, stop=StopCriteria(tolerance=1e-4, max_iterations=12,
                                                             patience=12)))
        rep.use_model(exact.replace(data=exact.data * 1.6))     # model 60 % too stiff
        res = list(rep.iterate())
        assert res[-1].status == "converged"
        return len(res)

    # the model error is uniform (60 %): the secant update removes most of it after the first
    # change of drive (on the non-linear simulator the difference is far larger, see
    # test_twr_sim.py)
    assert iterations("secant") < iterations(None)


def test_secant_update_is_broydens_and_its_trust_region_bounds_it() -> None:
    from shakerlab.twr.update import secant_update

    rng = np.random.default_rng(4)
    h = rng.normal(size=(3, 2, 2)) + 1j * rng.normal(size=(3, 2, 2))
    dd = rng.normal(size=(3, 2)) + 1j * rng.normal(size=(3, 2))
    dr = rng.normal(size=(3, 2)) + 1j * rng.normal(size=(3, 2))

    def apply(m, d):  # type: ignore[no-untyped-def]
        return np.einsum("frd,fd->fr", m, d)

    # one line, (almost) no regularisation (1e-7 of |dD|^2): the rank-one Broyden update, H_new dD = dR
    broyden = h + (dr - apply(h, dd))[:, :, None] * dd.conj()[:, None, :] / np.sum(
        np.abs(dd) ** 2, axis=1)[:, None, None]
    new = secant_update(h, dd, dr, half_width=0, regularisation=1e-7)
    np.testing.assert_allclose(new, broyden, rtol=1e-6)
    np.testing.assert_allclose(apply(new, dd), dr, rtol=1e-6)
    # a change the model mispredicts by 20 % needs dH of at most 0.2 |H|: the bound leaves it alone
    dr20 = 1.2 * apply(h, dd)
    np.testing.assert_allclose(secant_update(h, dd, dr20, half_width=0, regularisation=1e-7, limit=0.5),
                               secant_update(h, dd, dr20, half_width=0, regularisation=1e-7), rtol=1e-12)
    # where the drive barely moved, dR (noise) over dD blows the model up; the bound holds it at 0.5 |H|
    tiny = 1e-9 * dd
    free = secant_update(h, tiny, dr, half_width=0, regularisation=1e-7)
    assert np.all(np.linalg.norm(free - h, axis=(1, 2)) > 1e3 * np.linalg.norm(h, axis=(1, 2)))
    bounded = secant_update(h, tiny, dr, half_width=0, regularisation=1e-7, limit=0.5)
    np.testing.assert_allclose(np.linalg.norm(bounded - h, axis=(1, 2)), 0.5 * np.linalg.norm(h, axis=(1, 2)),
                               rtol=1e-12)


def test_prediction_error_is_the_part_of_the_change_the_model_missed() -> None:
    from shakerlab.twr.update import prediction_error

    rng = np.random.default_rng(3)
    h = rng.normal(size=(50, 6, 6)) + 1j * rng.normal(size=(50, 6, 6))
    dd = rng.normal(size=(50, 6)) + 1j * rng.normal(size=(50, 6))
    dr = np.einsum("frd,fd->fr", h, dd)
    np.testing.assert_allclose(prediction_error(h, dd, dr), 0.0, atol=1e-12)
    np.testing.assert_allclose(prediction_error(1.6 * h, dd, dr), 0.6, rtol=1e-12)    # predicts 1.6 x
    np.testing.assert_allclose(prediction_error(0 * h, dd, dr), 1.0, rtol=1e-12)      # predicts nothing
    w = np.zeros(50)
    w[:10] = 1.0                                     # only the weighted lines count
    h_bad = h.copy()
    h_bad[10:] *= 3.0
    np.testing.assert_allclose(prediction_error(h_bad, dd, dr, w), 0.0, atol=1e-12)


def test_model_error_of_every_play_on_the_linear_plant() -> None:
    """A model 1.6 x the plant predicts 1.6 x every change of response: each play after the
    first reports that 0.6 of the change was not predicted, in every DOF; the exact model
    misses only what the inverse kinematics make non-linear (< 1 %)."""
    plant = LinearPlant(RIG).open()
    exact = plant.frf(np.fft.rfftfreq(4096, 1 / FS)[1:])
    for scale, expected, tol in ((1.6, 0.6, 2e-3), (1.0, 0.0, 1e-2)):
        rep = Replication(RIG, plant, _target(16384), **_quiet(
            gain=0.5, model_update=None, stop=StopCriteria(tolerance=1e-9, max_iterations=3, patience=12)))
        rep.use_model(exact.replace(data=exact.data * scale))
        res = list(rep.iterate())
        assert len(res) == 3 and res[0].model_error is None
        for r in res[1:]:
            assert r.model_error is not None and list(r.model_error) == list(DOF_NAMES)
            np.testing.assert_allclose(list(r.model_error.values()), expected, atol=tol)
            assert r.to_dict()["model_error"] == r.model_error


# ----------------------------------------------------------------------------- bad input
def test_rate_mismatch_is_refused_or_resampled() -> None:
    target = _target(8192)
    slow = resample(target, 400.0)
    plant = LinearPlant(RIG).open()
    with pytest.raises(ReplicationError, match="400 Hz is not the rig's 800 Hz"):
        Replication(RIG, plant, slow)
    rep = Replication(RIG, plant, slow, resample=True)
    assert rep.target.sample_rate == FS and rep.n_span == 8192


def test_channel_names_matching_neither_set() -> None:
    target = _target(8192)
    bad = target.rename({"yaw": "z3"})
    with pytest.raises(ReplicationError, match=r"match neither.*missing \['yaw'\].*unknown \['z3'\]"):
        Replication(RIG, LinearPlant(RIG), bad)
    # 'x' alone does not decide: the sensor set is recognised as a whole
    sensors = TimeHistory(target.data, FS, list(RIG.response_names))
    assert Replication(RIG, LinearPlant(RIG), sensors).target_kind == "sensor"
    assert Replication(RIG, LinearPlant(RIG), target).target_kind == "dof"


def test_unreachable_target_names_leg_time_and_excess_and_plays_nothing() -> None:
    plant = CountingPlant(RIG).open()
    rep = Replication(RIG, plant, _target(16384, scale=60.0, band=(0.5, 3.0)), **_quiet())
    rep.use_model(plant.frf(np.fft.rfftfreq(4096, 1 / FS)[1:]))
    before = CountingPlant.plays
    with pytest.raises(ReplicationError, match=r"leg\d (stroke|velocity) would exceed its limit .* by .* at t = "):
        next(rep.iterate())
    assert CountingPlant.plays == before


def test_invalid_options_are_refused() -> None:
    plant = LinearPlant(RIG)
    target = _target(8192)
    for bad in ({"space": "joint"}, {"band": (40.0, 0.3)}, {"gain": -1.0}, {"weighting": "max"},
                {"model_update": "newton"}, {"pad": 0.3}, {"nonsense": 1}, {"update_limit": 0.0}):
        with pytest.raises(ReplicationError):
            Replication(RIG, plant, target, **bad)
    with pytest.raises(ReplicationError, match="update_limit must be > 0"):
        Replication(RIG, plant, target, update_limit=-1.0)
    with pytest.raises(ReplicationError, match="no model yet"):
        next(Replication(RIG, plant, target).iterate())
    with pytest.raises(ReplicationError, match="channels"):
        Replication(RIG, plant, target).use_model(
            FRF(np.zeros((3, 6, 6)), [1, 2, 3], list(DOF_NAMES), list(RIG.response_names)))


def test_too_short_pad_names_the_pad_that_works() -> None:
    plant = LinearPlant(RIG).open()
    target = _target(8192)
    with pytest.raises(ReplicationError, match=r"pad of at least 1.75 s"):
        Replication(RIG, plant, target, pad=1.5, fade=0.5)
    Replication(RIG, plant, target, pad=1.75, fade=0.5)      # the pad it names is enough


def test_identification_estimates_the_plant_frf() -> None:
    plant = LinearPlant(RIG).open()
    # the response rule: the excitation's predicted response RMS is the targets' (thesis, ch. 7.1)
    rep = Replication(RIG, plant, _target(16384), identification=IdentificationOptions(level_rule="response"),
                      **_quiet(space="sensor"))
    ident = rep.identify()
    frf = ident.frf
    assert frf.input_names == RIG.drive_names and frf.output_names == RIG.response_names
    truth = plant.frf(frf.frequencies).data
    inband = (frf.frequencies > 0.5) & (frf.frequencies < 40.0)
    rel = np.linalg.norm(frf.data[inband] - truth[inband], axis=(1, 2)) / np.linalg.norm(
        truth[inband], axis=(1, 2))
    # periodic steady state after the settle time; the lightly damped 38.5 Hz mode has
    # decayed to ~1e-3 of its start transient
    assert np.median(rel) < 1e-3 and rel.max() < 1e-2
    assert frf.distortion_variance is not None and frf.noise_variance is not None
    # excitation at the operating level: the predicted response RMS matches the targets'
    assert ident.level == (1.0,) * rep.options.identification.steps


def test_noise_identification_and_h1() -> None:
    """Band-limited noise and H1 (Welch, Hann, 50 % overlap) instead of multisines."""
    from shakerlab.twr import IdentificationOptions

    plant = LinearPlant(RIG, noise=1e-3, seed=1).open()
    rep = Replication(RIG, plant, _target(16384), **_quiet(space="sensor",
        gain=1.0, identification=IdentificationOptions(kind="noise", duration=120.0, nperseg=8192),
        stop=StopCriteria(tolerance=1e-9, max_iterations=3)))
    ident = rep.identify()
    frf = ident.frf
    assert frf.metadata["estimator"] == "H1" and frf.coherence is not None
    truth = plant.frf(frf.frequencies).data
    mid = (frf.frequencies > 2.0) & (frf.frequencies < 30.0)
    rel = np.linalg.norm(frf.data[mid] - truth[mid], axis=(1, 2)) / np.linalg.norm(truth[mid], axis=(1, 2))
    assert np.median(rel) < 0.02
    worst = [r.indicators.worst_rms_ratio for r in rep.iterate()]
    # down to the sensor-noise floor (about 0.02 of the smallest target channel here)
    assert worst[-1] < 0.04 and worst[-1] < worst[0]


def test_secant_update_keeps_the_model_where_the_drive_did_not_move():
    """Lines where the drive did not change keep their model exactly, without a floating-point
    warning from the trust region (an update of size 0 is not shortened); where it moved,
    the update is bounded by the trust region (``limit`` times the model's norm)."""
    import warnings

    from shakerlab.twr.update import secant_update

    rng = np.random.default_rng(1)
    # a model of norm ~100 (the rig's, m/s^2 per m of leg, are ~(2 pi f)^2: 4000 at 10 Hz);
    # bound / tiny overflowed there
    h = 100.0 * (rng.standard_normal((40, 3, 2)) + 1j * rng.standard_normal((40, 3, 2)))
    d = np.zeros((40, 2), complex)
    d[:20] = rng.standard_normal((20, 2))
    r = np.einsum("frd,fd->fr", h, d) + 0.1 * rng.standard_normal((40, 3))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = secant_update(h, d, r, half_width=0, limit=0.5)
    assert np.array_equal(out[20:], h[20:])
    moved = np.linalg.norm(out[:20] - h[:20], axis=(1, 2))
    assert np.all(moved <= 0.5 * np.linalg.norm(h[:20], axis=(1, 2)) * (1 + 1e-12)) and moved.max() > 0
