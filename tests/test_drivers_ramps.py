"""Ramps home: limits, end state, braking distance, lead-in continuity (closed forms)."""

from __future__ import annotations

import numpy as np
import pytest

from shakerlab.drivers.ramps import (
    QUINTIC_PEAK_ACCELERATION,
    QUINTIC_PEAK_VELOCITY,
    ramp_from_home,
    ramp_home,
    taper_window,
)

FS = 800.0
LIM = {"sample_rate": FS, "max_velocity": 0.76, "max_acceleration": 60.0}


def _vel_acc(x: np.ndarray, x0: np.ndarray, v0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    seq = np.vstack([x0 - v0 / FS, x0, x])
    v = np.diff(seq, axis=0) * FS
    return v[1:], np.diff(v, axis=0) * FS


def test_quintic_peaks_are_the_closed_forms() -> None:
    u = np.linspace(0, 1, 200001)
    s1 = 30 * u**2 - 60 * u**3 + 30 * u**4
    s2 = 60 * u - 180 * u**2 + 120 * u**3
    assert s1.max() == pytest.approx(QUINTIC_PEAK_VELOCITY, rel=1e-9)
    assert np.abs(s2).max() == pytest.approx(QUINTIC_PEAK_ACCELERATION, rel=1e-6)


@pytest.mark.parametrize("x0, v0", [
    ([0.1, -0.1, 0.0, 0.05, 0.148, -0.148], [0.0] * 6),
    ([0.14, -0.1, 0.0, 0.05, 0.148, -0.148], [0.7, -0.7, 0.3, 0.0, 0.76, 0.0]),
    ([1e-4] * 6, [0.0] * 6),
])
def test_ramp_home_respects_limits_and_ends_at_rest(x0: list[float], v0: list[float]) -> None:
    x0a, v0a = np.array(x0), np.array(v0)
    r = ramp_home(x0a, v0a, **LIM)
    v, a = _vel_acc(r, x0a, v0a)
    assert np.all(r[-1] == 0.0)
    assert np.abs(v).max() <= 0.76 + 1e-9
    assert np.abs(a).max() <= 60.0 + 1e-6
    # braking distance: at 0.9 of the acceleration limit the overshoot is v0^2 / (2 a) (+ one step)
    over = np.max(np.abs(r), axis=0) - np.abs(x0a)
    bound = v0a**2 / (2 * 0.9 * 60.0) + np.abs(v0a) / FS
    assert np.all(over <= bound + 1e-12)


def test_ramp_from_home_is_continuous_with_the_drive() -> None:
    t = np.arange(400) / FS
    drive = 0.02 * np.cos(2 * np.pi * 2 * t)[:, None] * np.array([1, -1, 0.5, 0.2, 1, -0.3]) + 0.01
    v0 = (drive[1] - drive[0]) * FS
    lead = ramp_from_home(drive[0], v0, **LIM)
    assert np.all(lead[0] == 0.0)
    full = np.vstack([np.zeros((1, 6)), lead, drive])
    v = np.diff(full, axis=0) * FS
    a = np.diff(v, axis=0) * FS
    assert np.abs(a).max() < 60.0


def test_at_rest_at_home_needs_no_ramp() -> None:
    assert ramp_home(np.zeros(6), np.zeros(6), **LIM).shape == (0, 6)


def test_taper_window_ends() -> None:
    w = taper_window(100, 10)
    assert w[0] == 0.0 and w[-1] == 0.0 and np.all(w[10:90] == 1.0)
    np.testing.assert_allclose(w[:10], w[-10:][::-1])
