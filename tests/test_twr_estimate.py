"""FRF estimators against scipy's Welch cross-spectra and against known linear systems."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from shakerlab.signals import TimeHistory
from shakerlab.twr.estimate import cross_spectra, h1, hv, multisine, ordinary_coherence
from shakerlab.twr.excitation import orthogonal_multisine

FS = 800.0


def _mimo_data(n: int = 2**14, seed: int = 0, noise: float = 0.1):
    """Three correlated inputs through known FIR filters to two outputs, plus output noise."""
    rng = np.random.default_rng(seed)
    white = rng.standard_normal((n, 3))
    x = white @ np.array([[1.0, 0.3, 0.0], [0.0, 1.0, 0.2], [0.1, 0.0, 1.0]])
    taps = rng.standard_normal((2, 3, 8)) * 0.5
    y = np.zeros((n, 2))
    for o in range(2):
        for i in range(3):
            y[:, o] += scipy.signal.lfilter(taps[o, i], [1.0], x[:, i])
    y += noise * rng.standard_normal(y.shape)
    return x, y, taps


def test_h1_matches_scipy_csd_to_1e10() -> None:
    x, y, _ = _mimo_data()
    nper = 1024
    frf = h1(x, y, FS, nperseg=nper)
    # independent estimate: scipy.signal.csd for every pair, then Gyx Gxx^-1
    n_f = nper // 2 + 1
    gxx = np.empty((n_f, 3, 3), complex)
    gyx = np.empty((n_f, 2, 3), complex)
    for i in range(3):
        for j in range(3):
            # Gxx[i, j] = E[X_i X_j*] = csd(x_j, x_i)
            _, gxx[:, i, j] = scipy.signal.csd(x[:, j], x[:, i], FS, nperseg=nper)
        for o in range(2):
            _, gyx[:, o, i] = scipy.signal.csd(x[:, i], y[:, o], FS, nperseg=nper)
    ref = np.linalg.solve(gxx.transpose(0, 2, 1), gyx.transpose(0, 2, 1)).transpose(0, 2, 1)
    k = slice(1, None)   # DC is removed by the per-segment detrending
    rel = np.abs(frf.data[k] - ref[k]) / np.abs(ref[k])
    assert rel.max() < 1e-10
    spec = cross_spectra(x, y, FS, nperseg=nper)
    _, pxx = scipy.signal.welch(x[:, 0], FS, nperseg=nper)
    np.testing.assert_allclose(spec.gxx[:, 0, 0].real, pxx, rtol=1e-10, atol=1e-300)


def test_ordinary_coherence_matches_scipy() -> None:
    x, y, _ = _mimo_data(seed=4)
    spec = cross_spectra(x, y, FS, nperseg=512, noverlap=128)
    coh = ordinary_coherence(spec)
    for o in range(2):
        for i in range(3):
            _, ref = scipy.signal.coherence(x[:, i], y[:, o], FS, nperseg=512, noverlap=128)
            np.testing.assert_allclose(coh[1:, o, i], ref[1:], rtol=1e-10)


def test_h1_and_hv_are_exact_for_noise_free_fir() -> None:
    x, y, taps = _mimo_data(noise=0.0, seed=2)
    nper = 256
    truth = np.empty((nper // 2 + 1, 2, 3), complex)
    for o in range(2):
        for i in range(3):
            _, truth[:, o, i] = scipy.signal.freqz(taps[o, i], [1.0], worN=nper // 2 + 1,
                                                   whole=False, include_nyquist=True)
    # FIR of 8 taps is much shorter than a segment: H1 is exact up to Hann leakage of the
    # circular mismatch, which is small for these short filters
    a = h1(x, y, FS, nperseg=nper)
    b = hv(x, y, FS, nperseg=nper)
    k = slice(1, -1)
    assert np.max(np.abs(a.data[k] - truth[k])) < 0.02 * np.max(np.abs(truth))
    assert np.max(np.abs(b.data[k] - truth[k])) < 0.02 * np.max(np.abs(truth))
    assert np.median(a.coherence[k]) > 0.99   # leakage of the 8-tap filters only


def test_hv_is_less_biased_than_h1_with_input_noise() -> None:
    """With noise on the measured input, H1 is biased low by Gnn/Gxx; Hv is not when input and
    output noise are equal (the total-least-squares assumption)."""
    rng = np.random.default_rng(7)
    n = 2**16
    u = rng.standard_normal(n)
    y = 2.0 * u + 0.25 * rng.standard_normal(n)
    x = u + 0.25 * rng.standard_normal(n)
    a = h1(x[:, None], y[:, None], FS, nperseg=256)
    b = hv(x[:, None], y[:, None], FS, nperseg=256)
    k = slice(1, -1)
    # H1 -> 2 / (1 + 0.25^2); Hv -> 2
    assert np.median(a.data[k].real) == pytest.approx(2.0 / 1.0625, rel=0.01)
    assert np.median(b.data[k].real) == pytest.approx(2.0, rel=0.01)


def test_multisine_estimator_exact_and_noise_variance() -> None:
    rng = np.random.default_rng(1)
    taps = rng.standard_normal((2, 3, 6)) * 0.4
    design = orthogonal_multisine(3, sample_rate=FS, period=512, band=(2.0, 300.0), n_periods=4,
                                  n_realisations=2, settle=0.1, fade=0.05, seed=3)

    def run(noise: float, seed: int):
        rng2 = np.random.default_rng(seed)
        ins, outs = [], []
        for u in design.signals():
            y = np.zeros((u.shape[0], 2))
            for o in range(2):
                for i in range(3):
                    y[:, o] += scipy.signal.lfilter(taps[o, i], [1.0], u[:, i])
            ins.append(u)
            outs.append(y + noise * rng2.standard_normal(y.shape))
        return multisine(ins, outs, sample_rate=FS, period=design.period, start=design.start,
                         n_periods=design.n_periods, lines=design.lines,
                         n_realisations=design.n_realisations)

    truth = np.empty((design.lines.size, 2, 3), complex)
    w = 2 * np.pi * design.lines / design.period
    for o in range(2):
        for i in range(3):
            _, truth[:, o, i] = scipy.signal.freqz(taps[o, i], [1.0], worN=w)
    exact = run(0.0, 0)
    # periodic steady state, synchronous sampling: eq. 3.6 is exact (no leakage)
    np.testing.assert_allclose(exact.data, truth, rtol=1e-10, atol=1e-12)
    assert np.max(exact.distortion_variance) < 1e-25
    noisy = run(0.05, 1)
    # the predicted noise variance of the estimate matches the actual squared error
    err = np.abs(noisy.data - truth) ** 2
    ratio = err.mean() / noisy.noise_variance.mean()
    assert 0.8 < ratio < 1.25


def test_multisine_separates_nonlinear_distortion() -> None:
    design = orthogonal_multisine(2, sample_rate=FS, period=256, band=(5.0, 200.0), n_periods=3,
                                  n_realisations=4, settle=0.05, fade=0.02, seed=11)
    rng = np.random.default_rng(5)
    ins, outs = [], []
    for u in design.signals():
        s = u / np.std(u)
        y = np.column_stack([s[:, 0] + 0.3 * s[:, 0] ** 3 + 0.2 * s[:, 1] ** 2, s[:, 1]])
        ins.append(s)
        outs.append(y + 1e-3 * rng.standard_normal(y.shape))
    est = multisine(ins, outs, sample_rate=FS, period=design.period, start=design.start,
                    n_periods=design.n_periods, lines=design.lines, n_realisations=4)
    # the cubic output shows distortions far above the noise; the linear one does not
    assert np.median(est.distortion_variance[:, 0, 0]) > 100 * np.median(est.noise_variance[:, 0, 0])
    assert np.median(est.distortion_variance[:, 1, 1]) < 10 * np.median(est.noise_variance[:, 1, 1])


def test_time_history_labels_are_used() -> None:
    x, y, _ = _mimo_data(n=4096)
    xin = TimeHistory(x, FS, ["leg1", "leg2", "leg3"])
    yout = TimeHistory(y, FS, ["z1", "z2"])
    frf = h1(xin, yout, nperseg=512)
    assert frf.input_names == ("leg1", "leg2", "leg3") and frf.output_names == ("z1", "z2")
    assert frf["z2", "leg3"].shape == (257,)
