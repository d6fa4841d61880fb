"""Virtual CAN + virtual serial DAQ against the in-process ``sim`` backend.

Lockstep, the virtual devices step the same simulator one sample per SYNC (CAN) or per
played setpoint (serial), with setpoints on the same 16-bit grid the simulator's
controllers quantise to and accelerations on a finer grid than its 16-bit ADC: the
responses must be identical. Paced, the devices run on the wall clock and idle before
the stream, so the sensor noise differs: the responses must agree within the noise,
whose standard deviation follows from the rig file (noise density x sqrt of the
equivalent noise bandwidth of the 4th-order Butterworth anti-alias filter).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from shakerlab.drivers import open_backend
from shakerlab.signals import Channel, TimeHistory


def drive(rig, seconds: float = 2.0, amp: float = 0.01, f: float = 2.0):  # type: ignore[no-untyped-def]
    fs = rig.sample_rate
    t = np.arange(int(seconds * fs)) / fs
    x = amp * np.sin(2 * np.pi * f * t) * np.sin(np.pi * t / t[-1]) ** 2
    y = 0.4 * amp * np.sin(2 * np.pi * 3.1 * f * t + 0.3) * np.sin(np.pi * t / t[-1]) ** 2
    sp = np.column_stack([x, -x + y, 0.5 * x, x - y, 0.2 * x + y, -0.3 * x])
    return TimeHistory(sp, fs, [Channel(n, "m") for n in rig.drive_names])


def play(name: str, rig, d, **cfg):  # type: ignore[no-untyped-def]
    with open_backend(name, rig, **cfg) as r:
        r.arm()
        out = r.play(d)
        health = r.status().health
        r.disarm()
    return out, health


def on_setpoint_grid(rig, d):  # type: ignore[no-untyped-def]
    """``d`` rounded to the simulated controllers' setpoint grid (stroke / 2**setpoint_bits)."""
    lsb = rig.cylinder.stroke / 2.0 ** rig.controller.setpoint_bits
    return TimeHistory(np.round(d.data / lsb) * lsb, d.sample_rate, d.channels)


@pytest.mark.parametrize(("backend", "profile"), [("can", "cia408"), ("can", "shakerlab16"), ("serial", None)])
def test_lockstep_is_identical_to_sim(rig, backend: str, profile: str | None) -> None:  # type: ignore[no-untyped-def]
    """The 16-bit interfaces carry the simulator's own setpoint grid; the CiA 408 INT32 nm
    setpoints carry any value on that grid to within 0.5 nm, which the controllers'
    quantisation (4.6 um) rounds back to the same count: identical responses on the grid."""
    d = drive(rig) if profile != "cia408" else on_setpoint_grid(rig, drive(rig))
    opts = {"valve_profile": profile} if profile else {}
    ref, _ = play("sim", rig, d, seed=7)
    got, health = play(backend, rig, d, seed=7, virtual=True, supervised=False, **opts)
    assert got.names == ref.names and got.data.shape == ref.data.shape
    np.testing.assert_array_equal(got.data, ref.data)
    assert health["daq"]["lost_samples"] == 0 and health["daq"]["corrupt_frames"] == 0
    # through the supervisor on both sides as well (fades, prediction do not change a drive
    # that starts and ends at rest at home)
    ref2, _ = play("sim", rig, d, seed=7, supervised=True)
    got2, _ = play(backend, rig, d, seed=7, virtual=True, **opts)
    np.testing.assert_array_equal(got2.data, ref2.data)
    np.testing.assert_array_equal(ref2.data, ref.data)


def noise_sigma(rig) -> float:  # type: ignore[no-untyped-def]
    from shakerlab.simulator import Simulator

    n = 4                                      # anti-alias Butterworth order
    enbw = rig.sensors.anti_alias_frequency * (math.pi / (2 * n)) / math.sin(math.pi / (2 * n))
    return Simulator(rig).noise_density * 9.80665 * math.sqrt(enbw)


def test_serial_paced_agrees_within_noise(rig) -> None:  # type: ignore[no-untyped-def]
    """The DAQ plays its FIFO on its own clock: host jitter cannot reach the rig."""
    d = drive(rig, seconds=1.25)
    ref, _ = play("sim", rig, d, seed=1)
    got, health = play("serial", rig, d, seed=2, virtual=True, clock="paced")
    diff = got.data - ref.data
    rms = np.sqrt(np.mean(diff**2, axis=0))
    sigma = noise_sigma(rig)
    # two independent noise records differ by sqrt(2) sigma; allow twice that
    assert np.all(rms < 2 * math.sqrt(2) * sigma), (rms, sigma)
    assert np.all(rms > 0.5 * sigma)           # and they are independent records, not copies
    assert health["daq"]["lost_samples"] == 0 and health["stream"]["interpolated_samples"] == 0
    print(f"\nserial paced vs sim: RMS difference {rms.max():.2e} m/s^2, noise sigma {sigma:.2e}, "
          f"device clock jitter p99 {health['device_clock_jitter']['p99_us']:.0f} us")


def test_can_paced_streams_without_loss(rig) -> None:  # type: ignore[no-untyped-def]
    """Host-clocked SYNC: every cycle is sampled; the transmitter's lateness is measured and reported."""
    d = drive(rig, seconds=1.0)
    # the longest setpoint deadline the valves take (65 ms): this test is about loss, not the
    # watchdog, and the machine that runs the tests may be loaded
    got, health = play("can", rig, d, seed=2, virtual=True, clock="paced", supervised=False, rpdo_timeout=0.065)
    assert got.data.shape == (d.n_samples, len(rig.response_names))
    assert health["daq"]["lost_samples"] == 0 and health["daq"]["corrupt_frames"] == 0
    assert health["stream"]["interpolated_samples"] == 0
    assert health["underruns"] == 0
    jit = health["jitter"]
    assert jit["cycles"] >= d.n_samples
    print(f"\ncan paced: transmitter lateness p50 {jit['p50_us']:.0f} us, p99 {jit['p99_us']:.0f} us, "
          f"max {jit['max_us']:.0f} us, {jit['late_cycles']} cycles > 1 period late")


def test_twr_replication_through_virtual_can(rig) -> None:  # type: ignore[no-untyped-def]
    """TWR iterations through the CAN stack track the in-process ones (same identified model)."""
    from support.replication import on_sim_and, reachable_target

    target = reachable_target(rig, seed=1)
    assert rig.hardware.valve_profile == "cia408"             # the standard objects, by default
    with open_backend("can", rig, virtual=True, seed=4) as can_:
        assert can_.inner.layout.profile.setpoint == (0x6600, 1)
        expected, got, health = on_sim_and(rig, target, can_)
    assert health["daq"]["lost_samples"] == 0 and health["stream"]["interpolated_samples"] == 0
    assert len(got) == len(expected) == 2
    for e, g in zip(expected, got, strict=True):
        # the virtual rig runs on between plays (the sim backend restarts at rest each play):
        # the responses differ by the noise, so do the drives computed from them
        assert abs(g.indicators.worst_rms_ratio - e.indicators.worst_rms_ratio) < 0.01
        assert np.abs(g.drive.data - e.drive.data).max() < 1e-4
    assert got[-1].indicators.worst_rms_ratio < got[0].indicators.worst_rms_ratio
    print("\nreplication worst RMS ratio per iteration, sim:", [round(r.indicators.worst_rms_ratio, 4) for r in expected],
          "virtual CAN:", [round(r.indicators.worst_rms_ratio, 4) for r in got])
