"""The synthesised targets hold the thesis' comfort values at any record length.

The thesis measured every condition "during several minutes" (Deprez 2009, ch. 3.2.2)
and gives the VDV over 5 minutes; its VDVs of records of other lengths are "adjusted to
give the equivalent value for a five minutes drive" (ch. 7.2), i.e. by the fourth-root
time rule ``VDV_5min = VDV_T (300 s / T)^(1/4)`` (ISO 2631-1; thesis ch. 2.1.3: VDV
grows as t^(1/4)). A synthesised record of 60 s, 300 s or 600 s, for seeds 1, 2 and 3
(which the calibration did not use), must hold Table 3.2 (weighted RMS, 5-minute VDV
and crest factor of every DOF) within 10 %: the crest factor must not grow with the
length, as a Gaussian record's or a Poisson train's of unbounded shocks does.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate

# the thesis' numbers, as transcribed once (thesis Tables 3.2 and 7.2)
from test_synth_targets import DOFS, TABLE_3_2

from shakerlab import comfort, synth, synth_sources

# one worker runs the whole module (pytest-xdist --dist loadgroup, see pyproject.toml): every
# test reads the one module fixture of 90 synthesised records
pytestmark = pytest.mark.xdist_group("synth-lengths")

LENGTHS = (60.0, 300.0, 600.0)
SEEDS = (1, 2, 3)
# Table 3.2's conditions (IX, with Table 7.2's RMS and VDV, is checked at these lengths by
# `python tools/calibrate_synth.py --check --durations 60 300 600`: the CI budget)
CONDITIONS = tuple(TABLE_3_2)
METRICS = (("rms", "RMS"), ("vdv", "VDV 5 min"), ("crest", "crest"))
# the records are made at the generator's own grid (200 Hz, the thesis' recording rate):
# the CLI's 800 Hz record is its exact interpolation (checked below), 4x the work
RATE = synth_sources.GENERATION_RATE


def _values(data: np.ndarray, fs: float) -> np.ndarray:
    """Weighted RMS, 5-minute VDV and crest factor per DOF, ``(3, 6)``."""
    duration = data.shape[0] / fs
    out = np.zeros((3, 6))
    for d, name in enumerate(DOFS):
        aw = comfort.weight(data[:, d], fs, synth.DOF_WEIGHTINGS[name])
        out[0, d] = comfort.effective_rms(aw)
        out[1, d] = comfort.vdv_equivalent(comfort.vdv(aw, fs), duration, 300.0)
        out[2, d] = comfort.crest_factor(aw)
    return out


@pytest.fixture(scope="module")
def values() -> dict[tuple[str, float, int], np.ndarray]:
    """Comfort values of every condition, length and seed (each record made once)."""
    return {
        (c, t, s): _values(synth.synthesize(c, duration=t, seed=s, sample_rate=RATE).data, RATE)
        for c in CONDITIONS for t in LENGTHS for s in SEEDS
    }


def _deviations(achieved: np.ndarray, expected: tuple[float, ...], what: str) -> list[str]:
    rel = achieved / np.asarray(expected) - 1.0
    return [f"{what} {d}: {a:.4f} vs {e:.4f} ({100 * r:+.1f} %)"
            for d, a, e, r in zip(DOFS, achieved, expected, rel, strict=True) if abs(r) > 0.10]


@pytest.mark.parametrize("cond", CONDITIONS)
@pytest.mark.parametrize("length", LENGTHS)
def test_table_3_2_holds_at_any_length_and_seed(values, cond, length):
    bad = []
    for seed in SEEDS:
        v = values[(cond, length, seed)]
        for k, (metric, what) in enumerate(METRICS):
            bad += [f"seed {seed} " + b
                    for b in _deviations(v[k], TABLE_3_2[cond][metric], what)]
    assert not bad, f"condition {cond}, {length:g} s: " + "; ".join(bad)


@pytest.mark.parametrize("cond", CONDITIONS)
def test_crest_factor_does_not_grow_with_the_length(values, cond):
    # the peak saturates: ten times the record, the same crest factor within 5 % (a
    # Gaussian record's grows by sqrt(ln(10 f T) / ln(f T)), 15-22 % for f T of 100-1000)
    for seed in SEEDS:
        short, long = values[(cond, 60.0, seed)][2], values[(cond, 600.0, seed)][2]
        assert np.all(np.abs(long / short - 1.0) < 0.05), (seed, short, long)


def test_the_rig_rate_record_has_the_same_comfort_values(values):
    # 800 Hz (the default) is the 200 Hz record interpolated: the same comfort values up
    # to the digital weighting filters' accuracy at 200 Hz
    for cond in ("V", "XIV"):
        fast = _values(synth.synthesize(cond, duration=60.0, seed=1).data, synth.DEFAULT_RATE)
        np.testing.assert_allclose(fast, values[(cond, 60.0, 1)], rtol=0.02)


def test_shock_severities_are_a_bounded_rayleigh_population():
    # Rayleigh (unit scale) saturating at the cap c where the tyre bottoms out on a
    # share p of the bumps: P(R > c) = exp(-c^2/2) = p; second moment of min(R, c) by
    # quadrature of the Rayleigh density, against the unit mean square of the severities
    p = synth_sources.SHOCK_SATURATION
    cap = np.sqrt(-2.0 * np.log(p))
    below, _ = integrate.quad(lambda r: r * r * r * np.exp(-r * r / 2.0), 0.0, cap)
    second = below + cap * cap * p
    u = (np.arange(200_000) + 0.5) / 200_000
    sev = synth_sources.shock_severities(u)
    assert sev.max() == pytest.approx(cap / np.sqrt(second), rel=1e-9)
    assert np.mean(sev**2) == pytest.approx(1.0, rel=1e-3)
    assert np.mean(sev == sev.max()) == pytest.approx(p, abs=1e-4)
    # the quantile function: P(severity <= s) = 1 - exp(-(s sqrt(second))^2 / 2) below the cap
    s = synth_sources.shock_severities(np.array([0.5]))[0] * np.sqrt(second)
    assert 1.0 - np.exp(-s * s / 2.0) == pytest.approx(0.5, rel=1e-9)


def test_bounded_multisine_has_the_exact_spectrum_and_a_bounded_envelope():
    from scipy.signal import hilbert

    n, fs = 120_000, 200.0  # 10 minutes
    f = np.fft.rfftfreq(n, 1.0 / fs)
    # the bounce mode's spectrum: the unevenness band through a 1 Hz mode, damping 0.12
    amplitude = synth_sources._band(f, 0.5, 2.5) * synth_sources._mode_response(f, 1.0, 0.12) * f
    x = synth_sources._bounded_multisine(np.random.default_rng(3), amplitude, n)
    spectrum = np.abs(np.fft.rfft(x))
    # exactly the prescribed amplitude spectrum (up to the unit-RMS scale)
    k = np.median(spectrum[1:] / amplitude[1:])
    np.testing.assert_allclose(spectrum[1:], k * amplitude[1:], rtol=1e-7,
                               atol=1e-9 * spectrum.max())
    assert np.sqrt(np.mean(x * x)) == pytest.approx(1.0)
    # a Gaussian record of some 600 cycles reaches about 3.7 x RMS (sqrt(2 ln 600) + 0.2);
    # this one's envelope stays near the limit
    assert np.abs(hilbert(x)).max() < 1.1 * synth_sources.RANDOM_PEAK


def test_peak_limit_keeps_the_amplitude_spectrum_and_sets_the_weighted_peak():
    from shakerlab.comfort import weight

    n, fs = 24_000, 200.0
    rng = np.random.default_rng(5)
    f = np.fft.rfftfreq(n, 1.0 / fs)
    spectrum = np.fft.rfft(rng.standard_normal(n)) * synth_sources._band_gain(f)
    weighting = synth_sources._weighting_response("z", f)
    aw = np.fft.irfft(spectrum * weighting, n)
    rms = np.sqrt(np.mean(aw * aw))
    limited = synth._peak_limited(spectrum, weighting, n, 3.0 * rms, fs=fs)
    # every bin keeps its modulus: the PSD, the RMS and the weighted RMS are the record's
    np.testing.assert_allclose(np.abs(limited), np.abs(spectrum), rtol=1e-9, atol=1e-9)
    x = np.fft.irfft(limited, n)
    # a Gaussian record of 2 minutes reaches about 4.5 x RMS; through the digital Wk
    # filter (not the analog response the limit used) the peak stays near 3 x RMS
    y = weight(x, fs, "Wk")
    assert 3.0 * 0.97 < np.max(np.abs(y)) / np.sqrt(np.mean(y * y)) < 3.0 * 1.05
    assert np.max(np.abs(aw)) / rms > 3.5
    # a record short of the limit has its largest excursion raised to it, spectrum kept
    raised = synth._peak_limited(spectrum, weighting, n, 6.0 * rms, fs=fs)
    np.testing.assert_allclose(np.abs(raised), np.abs(spectrum), rtol=1e-9, atol=1e-9)
    z = np.fft.irfft(raised * weighting, n)
    assert np.max(np.abs(z)) / rms == pytest.approx(6.0, rel=synth.PEAK_TOLERANCE)
