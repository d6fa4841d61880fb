"""The linear six-DOF cab model driven by the platform (thesis ch. 5, eq. 5.12-5.18)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shakerlab.evaluation import airspring
from shakerlab.evaluation.linear_cab import DOF_NAMES, DOF_UNITS, LinearCab
from shakerlab.evaluation.thesis import AIR_SPRING_PEAKS
from shakerlab.signals import Channel, TimeHistory
from shakerlab.simulator.payloads import build_payload


@pytest.fixture(scope="module")
def cab(rig):  # type: ignore[no-untyped-def]
    return LinearCab(build_payload(rig, "cab-air-springs"))


def test_vertical_dof_is_the_quarter_cab_of_eq_4_24(cab) -> None:  # type: ignore[no-untyped-def]
    # four vertical mounts symmetric about the centre of gravity: z decouples, and each
    # mount carries a quarter of the cab (eq. 4.24 plus the mounts' parallel damper)
    f = np.geomspace(0.3, 20.0, 50)
    q = airspring.CAB_MASS / 4
    c = 2 * 0.03 * math.sqrt(airspring.K_SA_06 * q)
    ref = airspring.quarter_cab_transmissibility(f, q, airspring.K_S, airspring.K_SA_06, airspring.D_06, c)
    np.testing.assert_allclose(cab.frf(f)[:, 2, 2], ref, rtol=1e-9)


@pytest.mark.parametrize("name, key", [("cab-air-springs", "0.6 l"), ("cab-air-springs-2l", "2 l")])
def test_vertical_peaks_of_the_air_spring_variants(rig, name: str, key: str) -> None:  # type: ignore[no-untyped-def]
    f, g = LinearCab(build_payload(rig, name)).vertical_peak()
    f0, g0 = AIR_SPRING_PEAKS[key]
    assert f == pytest.approx(f0, rel=0.05)
    assert g == pytest.approx(g0, rel=0.10)


def test_cab_follows_a_slow_platform_rigidly(cab) -> None:  # type: ignore[no-untyped-def]
    h = cab.frf([1e-4])[0]
    # the floor corner is 0.075 m above the platform reference point: x += 0.075 pitch,
    # y -= 0.075 roll (rigid-body kinematics of the mount height)
    expect = np.eye(6)
    expect[0, 4] = 0.075
    expect[1, 3] = -0.075
    np.testing.assert_allclose(h.real, expect, atol=1e-6)


def test_rubber_mounts_amplify_below_20_hz_rising_with_frequency(rig) -> None:  # type: ignore[no-untyped-def]
    # ch. 3.3.2: "below 20 Hz this suspension system will only amplify", rising with
    # frequency (higher speeds, higher amplification); isolation only far above
    model = LinearCab(build_payload(rig, "cab-rubber-mounts"))
    f = np.linspace(1.0, 20.0, 100)
    gain = np.abs(model.frf(f)[:, 2, 2])
    assert np.all(gain > 1.0)
    assert np.all(np.diff(gain) > 0)
    assert gain[f >= 5.0][0] < 1.1                       # the main amplification starts from 5 Hz
    assert np.abs(model.frf([45.0])[0, 2, 2]) < 1.0


def test_predict_scales_a_sine_by_the_measured_frf(cab) -> None:  # type: ignore[no-untyped-def]
    fs, n = 200.0, 24000
    t = np.arange(n) / fs
    f0 = 2.5
    ramp = np.clip(t / 10.0, 0.0, 1.0)            # a slow start: small free transients
    x = np.zeros((n, 6))
    x[:, 2] = ramp * np.sin(2 * np.pi * f0 * t)
    x[:, 3] = 0.3 * ramp * np.cos(2 * np.pi * f0 * t)
    inp = TimeHistory(x, fs, [Channel(d, u) for d, u in zip(DOF_NAMES, DOF_UNITS, strict=True)])
    keep = slice(12000, 20000)                     # 60-100 s: the transients have decayed
    out = cab.predict(inp).data[keep]
    h = cab.measured_frf([f0])[0]
    ref = np.imag(np.exp(2j * np.pi * f0 * t[keep])[:, None] * (h[:, 2] + 0.3j * h[:, 3]))
    np.testing.assert_allclose(out, ref, atol=5e-3 * np.abs(ref).max())


def test_without_tilt_the_readings_are_the_motion(rig) -> None:  # type: ignore[no-untyped-def]
    model = LinearCab(build_payload(rig, "cab-air-springs"), gravity_tilt=False)
    f = np.array([0.5, 2.0, 8.0])
    np.testing.assert_array_equal(model.measured_frf(f), model.frf(f))
    tilted = LinearCab(build_payload(rig, "cab-air-springs"))
    # the readings add g times the tilt to x and y, on the platform and on the cab alike:
    # measured = T H T^-1 with T = I - G / w^2, so only x and y rows and roll and pitch
    # columns change; z, yaw and the rotations read the motion
    hm, h = tilted.measured_frf(f), model.frf(f)
    assert not np.allclose(hm[:, 1, 3], h[:, 1, 3])
    np.testing.assert_allclose(hm[:, 2:, :][:, :, [2, 5]], h[:, 2:, :][:, :, [2, 5]], rtol=1e-9, atol=1e-12)
