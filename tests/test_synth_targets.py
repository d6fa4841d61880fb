"""Synthesised field targets against the thesis' comfort values (Deprez 2009).

The reference numbers below are transcribed from the thesis, Table 3.2 (accelerations
at the base of the cab of the CX820 combine, conditions V, VII, X, XIV, XVIII) and
Table 7.2 (harvesting condition replicated on the shaker, "in" column: condition IX).
Weightings: ISO 2631-1 Wd for x and y, Wk for z, We for the rotations; VDV scaled to
5 minutes; the combined rows follow eq. 2.5 (1.4 x, 1.4 y, 1 z) and eq. 3.2.
"""

from __future__ import annotations

import numpy as np
import pytest

from shakerlab import comfort, synth
from shakerlab.errors import SignalError

DOFS = ("x", "y", "z", "roll", "pitch", "yaw")
WEIGHTING = {"x": "Wd", "y": "Wd", "z": "Wk", "roll": "We", "pitch": "We", "yaw": "We"}

# Table 3.2: RMS, VDV (5 min), crest; rows x y z roll pitch yaw, plus the sum rows
TABLE_3_2 = {
    "V": {
        "rms": (0.0662, 0.0486, 0.2722, 0.2797, 0.1105, 0.0780), "rms_sum": 0.2955,
        "vdv": (0.3285, 0.2606, 1.4321, 1.6133, 0.6243, 0.4414), "vdv_sum": 1.4335,
        "crest": (2.5559, 3.6847, 3.5370, 2.5993, 4.1516, 4.2903),
    },
    "VII": {
        "rms": (0.0737, 0.1135, 0.3501, 0.3558, 0.5411, 0.5551), "rms_sum": 0.3981,
        "vdv": (0.3789, 0.5985, 1.9135, 1.9317, 3.0438, 3.0626), "vdv_sum": 1.9187,
        "crest": (2.7340, 3.0266, 4.0949, 3.5316, 3.3601, 3.6834),
    },
    "X": {
        "rms": (0.1007, 0.1025, 1.0078, 0.9810, 0.3955, 0.1150), "rms_sum": 1.0277,
        "vdv": (0.5421, 0.5670, 5.1673, 5.3093, 2.1405, 0.6273), "vdv_sum": 5.1677,
        "crest": (3.0520, 4.2816, 3.1287, 2.7268, 3.8001, 3.6703),
    },
    "XIV": {
        "rms": (0.1661, 0.4583, 0.6759, 0.2172, 0.1893, 0.1224), "rms_sum": 0.9605,
        "vdv": (1.0899, 3.2427, 3.7664, 1.6786, 1.1674, 0.8092), "vdv_sum": 4.2069,
        "crest": (4.5792, 6.3061, 5.1655, 7.5571, 6.2235, 4.2448),
    },
    "XVIII": {
        "rms": (0.1335, 0.2800, 1.2081, 0.4270, 0.2787, 0.1126), "rms_sum": 1.2838,
        "vdv": (0.6952, 1.5729, 6.9687, 2.3826, 1.5695, 0.6331), "vdv_sum": 6.9734,
        "crest": (3.1751, 3.5731, 5.6754, 4.1719, 4.5096, 3.6475),
    },
}
# Table 7.2, harvesting, "in": no crest factors printed
TABLE_7_2_IX = {
    "rms": (0.0869, 0.0930, 0.9106, 0.5277, 0.2630, 0.2931), "rms_sum": 0.9279,
    "vdv": (0.4228, 0.4490, 4.6173, 2.6314, 1.3457, 1.4170), "vdv_sum": 4.6175,
}


def _values(history) -> dict[str, np.ndarray]:
    fs = history.sample_rate
    rms, vdv5, crest = [], [], []
    for name in DOFS:
        aw = comfort.weight(history.column(name), fs, WEIGHTING[name])
        rms.append(comfort.effective_rms(aw))
        vdv5.append(comfort.vdv_equivalent(comfort.vdv(aw, fs), history.duration, 300.0))
        crest.append(comfort.crest_factor(aw))
    return {"rms": np.array(rms), "vdv": np.array(vdv5), "crest": np.array(crest)}


@pytest.fixture(scope="module")
def default_values() -> dict[str, dict[str, np.ndarray]]:
    return {c: _values(synth.synthesize(c)) for c in [*TABLE_3_2, "IX"]}


def _assert_within(achieved, expected, tol: float, what: str) -> None:
    achieved = np.asarray(achieved, dtype=float)
    expected = np.asarray(expected, dtype=float)
    rel = achieved / expected - 1.0
    bad = [f"{d}: {a:.4f} vs {e:.4f} ({100 * r:+.1f} %)"
           for d, a, e, r in zip(DOFS, np.atleast_1d(achieved), np.atleast_1d(expected),
                                 np.atleast_1d(rel), strict=False) if abs(r) > tol]
    assert not bad, f"{what}: " + "; ".join(bad)


@pytest.mark.parametrize("cond", list(TABLE_3_2))
@pytest.mark.parametrize("metric", ["rms", "vdv", "crest"])
def test_table_3_2_every_dof_within_10_percent(default_values, cond, metric):
    _assert_within(default_values[cond][metric], TABLE_3_2[cond][metric], 0.10,
                   f"condition {cond} {metric}")


@pytest.mark.parametrize("cond", list(TABLE_3_2))
def test_table_3_2_combined_rows(default_values, cond):
    v = default_values[cond]
    rms_sum = comfort.combined_rms(*v["rms"][:3])
    vdv_sum = comfort.combined_vdv(*v["vdv"][:3])
    assert abs(rms_sum / TABLE_3_2[cond]["rms_sum"] - 1) < 0.10
    assert abs(vdv_sum / TABLE_3_2[cond]["vdv_sum"] - 1) < 0.10


def test_condition_ix_matches_table_7_2(default_values):
    v = default_values["IX"]
    _assert_within(v["rms"], TABLE_7_2_IX["rms"], 0.10, "IX rms")
    _assert_within(v["vdv"], TABLE_7_2_IX["vdv"], 0.10, "IX vdv")
    assert abs(comfort.combined_rms(*v["rms"][:3]) / TABLE_7_2_IX["rms_sum"] - 1) < 0.10
    assert abs(comfort.combined_vdv(*v["vdv"][:3]) / TABLE_7_2_IX["vdv_sum"] - 1) < 0.10
    # no crest printed for IX; thesis ch. 2.1.3: vehicles on good roads 3-6, more with shocks
    assert np.all((v["crest"] > 2.5) & (v["crest"] < 6.0))


def test_crest_above_6_where_the_thesis_saw_shocks(default_values):
    # Table 3.2: crest factors above 6 only in XIV (y, roll, pitch)
    crest = default_values["XIV"]["crest"]
    assert crest[1] > 6.0 and crest[3] > 6.0 and crest[4] > 5.6


@pytest.mark.parametrize("cond", ["V", "X", "XIV", "XVIII"])
def test_other_seeds_similar_but_not_identical(cond):
    base = synth.synthesize(cond, seed=synth.DEFAULT_SEED).data
    expected = np.array(TABLE_3_2[cond]["rms"])
    for seed in (1, 2, 3):
        h = synth.synthesize(cond, seed=seed)
        assert not np.allclose(h.data, base)
        rms = _values(h)["rms"]
        _assert_within(rms, expected, 0.15, f"condition {cond} seed {seed} rms")


def _psd(x: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
    from scipy.signal import welch

    return welch(x, fs, nperseg=8192)


def _peak_near(f, p, f0, half_width=0.3) -> float:
    """Peak PSD within +-half_width of f0 divided by the median PSD of 2-20 Hz."""
    band = (f > f0 - half_width) & (f < f0 + half_width)
    ref = np.median(p[(f > 2) & (f < 20)])
    return float(p[band].max() / ref)


def test_spectral_sources_where_the_thesis_saw_them():
    fs = synth.DEFAULT_RATE
    ix = synth.synthesize("IX")
    f, py = _psd(ix.column("y"), fs)
    assert f[np.argmax(py[f > 3.0]) + np.count_nonzero(f <= 3.0)] == pytest.approx(9.5, abs=0.2)
    f, pz = _psd(ix.column("z"), fs)
    assert _peak_near(f, pz, 5.1) > 100.0  # cleaning shoe, first order
    assert _peak_near(f, pz, 10.2) > 10.0  # and second order
    assert _peak_near(f, pz, 850 / 60) > 10.0  # threshing drum
    # lugs at speed / spacing on the unpaved road at 11 km/h: 11.3 Hz front, 15.3 Hz rear
    xiv = synth.synthesize("XIV")
    f, pz = _psd(xiv.column("z"), fs)
    assert _peak_near(f, pz, 11.0 / 3.6 / 0.27, 0.6) > 10.0
    assert _peak_near(f, pz, 11.0 / 3.6 / 0.20, 0.8) > 10.0
    # the drum line follows its speed in the stationary regimes I-VI (650 rpm: 10.8 Hz)
    f, pz = _psd(synth.synthesize("I").column("z"), fs)
    assert _peak_near(f, pz, 650 / 60) > 10.0
    # the transport conditions have no machine lines (drum at 14.2 Hz)
    f, pz = _psd(xiv.column("z"), fs)
    assert _peak_near(f, pz, 850 / 60, 0.2) < 5.0


def test_band_limited_no_dc_and_faded():
    h = synth.synthesize("XVIII")
    x = h.data
    fs = h.sample_rate
    spec = np.abs(np.fft.rfft(x, axis=0)) ** 2
    f = np.fft.rfftfreq(x.shape[0], 1 / fs)
    assert spec[f > 42.0].sum() < 1e-8 * spec.sum()
    assert np.all(np.abs(x.mean(axis=0)) < 1e-12 * x.std(axis=0))
    assert np.all(x[0] == 0.0) and np.all(np.abs(x[-1]) < 1e-6 * x.std(axis=0))
    # the unevenness band 0.5-2.5 Hz carries most of the roll at 28 km/h
    f, p = _psd(h.column("roll"), fs)
    assert p[(f > 0.5) & (f < 2.5)].sum() > p[(f > 2.5) & (f < 40)].sum()


def test_history_layout_and_uncalibrated_conditions():
    h = synth.synthesize("XVIII", duration=20.0, sample_rate=200.0, seed=5)
    assert h.names == DOFS
    assert h.units == ("m/s^2", "m/s^2", "m/s^2", "rad/s^2", "rad/s^2", "rad/s^2")
    assert h.n_samples == 4000 and h.sample_rate == 200.0
    assert h.metadata["condition"] == "XVIII" and h.metadata["calibrated"] == "yes"
    assert synth.synthesize("xii", duration=20.0).metadata["calibrated"].startswith("no")
    # physically interpolated: levels grow with speed on one surface
    z = []
    for c in ("XV", "XVI", "XVII", "XVIII"):
        aw = comfort.weight(synth.synthesize(c, duration=30.0).data[:, 2], 800.0, "Wk")
        z.append(comfort.effective_rms(aw))
    assert np.all(np.diff(z) > 0)


def test_bad_arguments():
    with pytest.raises(SignalError, match="XIX"):
        synth.synthesize("XIX")
    with pytest.raises(SignalError, match="100 Hz"):
        synth.synthesize("IX", sample_rate=50.0)
    with pytest.raises(SignalError, match="duration"):
        synth.synthesize("IX", duration=1.0)
    with pytest.raises(SignalError, match="bundled"):
        synth.bundled_target("V")
