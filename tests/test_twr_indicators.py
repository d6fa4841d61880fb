"""Error indicators (thesis eq. 7.3, 7.4 and the rest) against closed forms, and stop criteria."""

from __future__ import annotations

import numpy as np
import pytest
import rainflow

from shakerlab import comfort
from shakerlab.errors import SignalError
from shakerlab.signals import TimeHistory
from shakerlab.twr.indicators import (
    StopCriteria,
    band_limit,
    compute_indicators,
    damage,
    indicators,
    stop_reason,
)

FS = 800.0
N = 2**14
T = np.arange(N) / FS


def _target() -> np.ndarray:
    # whole numbers of periods over the record: exact lines, no leakage
    f1, f2 = 50 * FS / N, 400 * FS / N            # 2.44 Hz and 19.5 Hz
    return np.column_stack([np.sin(2 * np.pi * f1 * T) + 0.3 * np.sin(2 * np.pi * f2 * T),
                            0.5 * np.cos(2 * np.pi * f2 * T)])


def test_energy_and_rms_ratios_closed_form() -> None:
    t = _target()
    ind = compute_indicators(t, 0.9 * t, FS, names=["z", "x"], psd_bands=(0.3, 5.0, 40.0),
                             fatigue=False, comfort=False)
    # e = 0.1 t: sum e^2 / sum t^2 = 0.01 (eq. 7.3 as printed), true RMS ratio 0.1
    np.testing.assert_allclose(ind.energy_ratio, 0.01, rtol=1e-9)
    np.testing.assert_allclose(ind.rms_ratio, 0.1, rtol=1e-9)
    np.testing.assert_allclose(ind.response_energy_ratio, 0.81, rtol=1e-9)   # eq. 7.4 as printed
    np.testing.assert_allclose(ind.response_rms_ratio, 0.9, rtol=1e-9)
    np.testing.assert_allclose(ind.peak_ratio, 0.9, rtol=1e-9)
    np.testing.assert_allclose(ind.peak_error, 0.1, rtol=1e-9)
    np.testing.assert_allclose(ind.psd_error_db[:, 0], 20 * np.log10(0.9), rtol=1e-9)
    np.testing.assert_allclose(ind.psd_error_db[1, 1], 20 * np.log10(0.9), rtol=1e-9)
    assert ind.worst_rms_ratio == pytest.approx(0.1)
    assert not ind.within(0.05) and ind.within(0.1 + 1e-9)


def test_out_of_band_content_is_ignored_alike() -> None:
    t = _target()
    hum = 0.7 * np.sin(2 * np.pi * (2000 * FS / N) * T)      # 97.7 Hz, above 40 Hz
    drift = 0.5 * np.sin(2 * np.pi * (2 * FS / N) * T)        # 0.1 Hz, below 0.3 Hz
    r = t + (hum + drift)[:, None]
    ind = compute_indicators(t, r, FS, names=["z", "x"], fatigue=False, comfort=False)
    assert np.max(ind.rms_ratio) < 1e-12
    assert ind.band == (0.3, 40.0)
    assert "0.3-40 Hz" in ind.table()
    wide = compute_indicators(t, r, FS, names=["z", "x"], band=(0.05, 120.0), fatigue=False,
                              comfort=False)
    assert np.min(wide.rms_ratio) > 0.5
    assert "0.05-120 Hz" in wide.table()


def test_band_limit_removes_exact_lines() -> None:
    x = np.sin(2 * np.pi * (4 * FS / N) * T) + np.sin(2 * np.pi * (100 * FS / N) * T)
    y = band_limit(x, FS, (1.0, 40.0))
    np.testing.assert_allclose(y, np.sin(2 * np.pi * (100 * FS / N) * T), atol=1e-12)


def test_psd_error_per_band_in_db() -> None:
    t = _target()
    r = t.copy()
    r[:, 0] *= 2.0
    ind = compute_indicators(t, r, FS, names=["z", "x"], psd_bands=(0.3, 5.0, 40.0),
                             fatigue=False, comfort=False)
    assert ind.psd_bands == (0.3, 5.0, 40.0)
    np.testing.assert_allclose(ind.psd_error_db[:, 0], 20 * np.log10(2.0), rtol=1e-9)
    np.testing.assert_allclose(ind.psd_error_db[1, 1], 0.0, atol=1e-9)


def test_error_share_locates_the_error_in_its_band() -> None:
    """Target 2.44 Hz (amplitude 1) + 19.5 Hz (0.3); response 0.9 of the 2.44 Hz line and the
    19.5 Hz line exact, plus 0.3 of a line at 29.3 Hz the target lacks: the error is
    0.1 sin(2.44 Hz) - 0.3 sin(29.3 Hz), energies 0.01 : 0.09."""
    t = _target()
    f3 = 600 * FS / N                                       # 29.3 Hz
    r = t.copy()
    r[:, 0] = 0.9 * np.sin(2 * np.pi * 50 * FS / N * T) + 0.3 * np.sin(2 * np.pi * 400 * FS / N * T) \
        + 0.3 * np.sin(2 * np.pi * f3 * T)
    ind = compute_indicators(t, r, FS, names=["z", "x"], psd_bands=(0.3, 5.0, 40.0),
                             fatigue=False, comfort=False)
    assert ind.error_share is not None and ind.target_share is not None
    np.testing.assert_allclose(ind.error_share[:, 0], [0.1, 0.9], rtol=1e-9)
    np.testing.assert_allclose(ind.target_share[:, 0], [1 / 1.09, 0.09 / 1.09], rtol=1e-9)
    # channel x matches its target exactly: no error to locate, shares 0; the target all at 19.5 Hz
    np.testing.assert_array_equal(ind.error_share[:, 1], [0.0, 0.0])
    np.testing.assert_allclose(ind.target_share[:, 1], [0.0, 1.0], atol=1e-12)
    assert ind.error_location() == ("z", "5-40 Hz", pytest.approx(0.9), pytest.approx(0.09 / 1.09))
    # off the target's bands: z's 5-40 Hz band holds 8.3 % of its target, so at a 5 % threshold
    # nothing of z is off target, at 10 % its 5-40 Hz error is: 0.3 / sqrt(1.09) of the target's RMS
    np.testing.assert_allclose(ind.off_target_error(0.05), [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(ind.off_target_error(0.10)[0], 0.3 / np.sqrt(1.09), rtol=1e-9)
    assert "error share per band" in ind.table() and " 90.0 ( 8.3)" in ind.table()
    # the tables' rows: z says where its error lies; x, matched exactly, has nothing to locate
    from shakerlab.compare import indicator_rows

    rows = {r["name"]: r for r in indicator_rows(ind)}
    assert rows["z"]["error_band"] == "5-40 Hz" and rows["z"]["error_band_share"] == pytest.approx(0.9)
    assert "error_band" not in rows["x"]
    back = type(ind).from_dict(ind.to_dict())
    np.testing.assert_array_equal(back.error_share, ind.error_share)
    np.testing.assert_array_equal(back.target_share, ind.target_share)
    # indicators from a run file written before the shares: absent, and said so
    old = ind.to_dict()
    del old["error_share"], old["target_share"]
    legacy = type(ind).from_dict(old)
    assert legacy.error_share is None and "error share" not in legacy.table()
    with pytest.raises(SignalError, match="no error shares"):
        legacy.error_location()
    with pytest.raises(SignalError, match="no error shares"):
        legacy.off_target_error()
    with pytest.raises(SignalError, match="no channel 'yaw'"):
        ind.error_location("yaw")


def test_fatigue_damage_ratio_from_rainflow() -> None:
    rng = np.random.default_rng(0)
    t = band_limit(rng.standard_normal((N, 2)), FS, (0.5, 30.0))
    ind = compute_indicators(t, 1.5 * t, FS, names=["z", "x"], comfort=False, wohler_exponent=4.0)
    # every rainflow range scales by 1.5: D_r / D_t = 1.5^m
    np.testing.assert_allclose(ind.damage_ratio, 1.5**4, rtol=1e-9)
    # and the damage itself is the rainflow package's count, summed
    ref = sum(c * r**4 for r, _m, c, _a, _b in rainflow.extract_cycles(t[:, 0]))
    assert damage(t[:, :1], 4.0)[0] == pytest.approx(ref, rel=1e-12)


def test_comfort_values_use_the_iso_weightings() -> None:
    rng = np.random.default_rng(1)
    t = band_limit(rng.standard_normal((N, 4)), FS, (0.5, 30.0))
    ind = compute_indicators(t, t, FS, names=["x", "z", "roll", "y1"], fatigue=False)
    assert ind.weightings == ("Wd", "Wk", "We", "Wd")
    np.testing.assert_allclose(ind.weighted_rms[1] / ind.weighted_rms[0], 1.0)
    aw = comfort.weight(t[:, 1], FS, "Wk")
    assert ind.weighted_rms[0][1] == pytest.approx(float(comfort.effective_rms(aw)), rel=1e-12)
    assert ind.vdv[0][1] == pytest.approx(float(comfort.vdv(aw, FS)), rel=1e-12)


def test_time_history_front_end_matches_channels_by_name() -> None:
    t = _target()
    th = TimeHistory(t, FS, ["x", "z"])
    rh = TimeHistory(np.column_stack([0.5 * t[:, 1], t[:, 0]]), FS, ["z", "x"])
    ind = indicators(th, rh, fatigue=False, comfort=False)
    np.testing.assert_allclose(ind.rms_ratio, [0.0, 0.5], atol=1e-12)
    with pytest.raises(SignalError, match="lacks the target channels"):
        indicators(th, TimeHistory(t, FS, ["x", "y"]), fatigue=False, comfort=False)
    with pytest.raises(SignalError, match="no content"):
        compute_indicators(np.zeros((N, 1)), np.zeros((N, 1)), FS, names=["x"], fatigue=False,
                           comfort=False)


def _ind(overall: float):
    t = _target()[:, :1]
    return compute_indicators(t, (1.0 - overall) * t, FS, names=["z"], fatigue=False, comfort=False)


def test_stop_reasons() -> None:
    crit = StopCriteria(tolerance=0.05, max_iterations=6, patience=2, min_improvement=0.02)
    assert stop_reason([], crit) is None
    assert stop_reason([_ind(0.5), _ind(0.04)], crit) == "converged"
    assert stop_reason([_ind(0.5), _ind(0.3)], crit) is None
    # no improvement over `patience` iterations
    assert stop_reason([_ind(0.3), _ind(0.31), _ind(0.299)], crit) == "stalled"
    # the stall rule watches what it is given (the twin's corrections: the worst DOF over
    # its tolerance, which can fall while the overall ratio stands)
    assert stop_reason([_ind(0.3), _ind(0.31), _ind(0.299)], crit, progress=[3.0, 2.5, 2.0]) is None
    assert stop_reason([_ind(0.3), _ind(0.2), _ind(0.1)], crit, progress=[3.0, 3.0, 2.99]) == "stalled"
    assert stop_reason([_ind(0.5)] * 6, crit) == "max_iterations"
    assert stop_reason([_ind(0.5), _ind(0.9)], crit, consecutive_divergences=2) == "diverged"
    with pytest.raises(SignalError):
        StopCriteria(tolerance=0.0)
