"""Fault handling through the real protocol stacks against the virtual devices.

* a valve node stops its heartbeat mid-play -> ramp home and a clear error;
* corrupt serial frames -> counted and detected (lost samples interpolated, flagged);
  above the limit the play is aborted and the rig ramped home;
* e-stop mid-play -> the rig ends at rest at home, no stroke or velocity limit exceeded;
* the host stops sending -> the valves are in HOLD within 50 ms (deadline monitoring on
  the devices' own clock) and the rig settles at home; the same for the serial DAQ's
  host watchdog;
* the host does not keep the buffer filled -> underrun: controlled ramp home, reported.

Limits are the rig's: the cylinder's half stroke (end stops) and the velocity of rated
valve flow over the piston area (``rig.envelope.max_velocity``).
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from shakerlab.drivers import (
    DriveRejectedError,
    EmergencyStopError,
    RigFaultError,
    RigState,
    RigTimeoutError,
    open_backend,
)
from shakerlab.drivers import cia408 as c4
from shakerlab.signals import Channel, TimeHistory


def sine_blocks(rig, seconds: float, amp: float = 0.02, f: float = 1.0, block: int = 80):  # type: ignore[no-untyped-def]
    fs = rig.sample_rate
    t = np.arange(int(seconds * fs)) / fs
    x = amp * np.sin(2 * np.pi * f * t) * np.sin(0.5 * np.pi * np.minimum(1.0, t / 0.5)) ** 2
    sp = x[:, None] * np.array([1.0, -1.0, 0.5, 0.8, -0.6, 0.3])
    return [sp[i:i + block] for i in range(0, sp.shape[0], block)]


def as_drive(rig, blocks):  # type: ignore[no-untyped-def]
    return TimeHistory(np.vstack(blocks), rig.sample_rate, [Channel(n, "m") for n in rig.drive_names])


def assert_home_within_limits(rig, physics, tol: float = 1e-3) -> None:  # type: ignore[no-untyped-def]
    pos = physics.leg_positions
    assert np.all(np.abs(pos) < tol), f"legs not home: {pos}"
    assert np.all(np.abs(physics.sim.leg_velocities) < 1e-2)
    assert np.all(physics.peak_position <= rig.cylinder.stroke / 2), physics.peak_position
    assert np.all(physics.peak_velocity <= rig.envelope.max_velocity), physics.peak_velocity


def test_heartbeat_loss_mid_play(rig) -> None:  # type: ignore[no-untyped-def]
    blocks = sine_blocks(rig, 3.0)
    with open_backend("can", rig, virtual=True, seed=0) as r:
        r.arm()
        node3 = r.inner.valves.node(3)

        def feed():  # type: ignore[no-untyped-def]
            for i, b in enumerate(blocks):
                if i == 8:                       # 0.8 s in, mid-motion
                    node3.heartbeat_enabled = False
                yield b

        with pytest.raises(RigTimeoutError, match=r"valve node 3 \(leg3\): heartbeat lost"):
            for _ in r.stream(feed()):
                pass
        assert r.state is RigState.FAULT
        assert r.inner.state is RigState.DISARMED          # supervisor: ramped home, then HOLD
        assert all(n.sm.state is c4.DeviceState.HOLD for n in r.inner.valves.nodes)
        assert_home_within_limits(rig, r.inner.physics)
        # detected within the consumer time (0.35 s of rig time) plus one lockstep window
        played = r.inner.physics.samples
        assert played < (0.8 + 0.35) * rig.sample_rate + 2 * r.inner.window + 2000


def test_corrupt_serial_frames_counted_and_interpolated(rig) -> None:  # type: ignore[no-untyped-def]
    blocks = sine_blocks(rig, 1.5, amp=0.005)
    d = as_drive(rig, blocks)
    with open_backend("sim", rig, seed=3) as s:
        s.arm()
        ref = s.play(d)
    with open_backend("serial", rig, virtual=True, seed=3) as r:
        r.arm()
        vdaq = r.inner.virtual_daq
        vdaq.corrupt = {100, 400, 401, 900}
        got = r.play(d)
        h = r.status().health
    assert h["daq"]["corrupt_frames"] >= 4 and h["daq"]["lost_samples"] == 4
    assert h["stream"]["interpolated_samples"] == 4
    bad = np.array([100, 400, 401, 900])
    keep = np.setdiff1d(np.arange(d.n_samples), bad)
    np.testing.assert_array_equal(got.data[keep], ref.data[keep])      # untouched elsewhere
    assert np.all(np.abs(got.data[bad] - ref.data[bad]) < 0.05)           # interpolated, near


def test_corrupt_serial_frames_above_limit_abort(rig) -> None:  # type: ignore[no-untyped-def]
    d = as_drive(rig, sine_blocks(rig, 2.0, amp=0.02))
    with open_backend("serial", rig, virtual=True, seed=3, daq_error_limit=10) as r:
        r.arm()
        r.inner.virtual_daq.corrupt = set(range(600, 700, 3))           # 34 bad frames
        with pytest.raises(RigFaultError, match=r"bad frames this stream .* > limit 10"):
            r.play(d)
        assert r.state is RigState.FAULT
        assert_home_within_limits(rig, r.inner.physics)


def test_corrupt_daq_frames_in_can_configuration(rig) -> None:  # type: ignore[no-untyped-def]
    d = as_drive(rig, sine_blocks(rig, 1.0, amp=0.005))
    with open_backend("can", rig, virtual=True, seed=3) as r:
        r.arm()
        r.inner.virtual_daq.corrupt = {50, 51, 300}
        r.inner.virtual_daq.duplicate = {500}
        got = r.play(d)
        h = r.status().health
    assert got.data.shape[0] == d.n_samples
    assert h["daq"]["lost_samples"] == 3 and h["daq"]["duplicate_frames"] == 1
    assert h["stream"]["interpolated_samples"] == 3


@pytest.mark.parametrize("backend", ["can", "serial"])
def test_estop_mid_play_ends_home_within_limits(rig, backend: str) -> None:  # type: ignore[no-untyped-def]
    d = as_drive(rig, sine_blocks(rig, 4.0, amp=0.04, f=1.5))
    with open_backend(backend, rig, virtual=True, seed=0) as r:
        r.arm()
        phys = r.inner.physics
        started = threading.Event()

        def stopper() -> None:
            # e-stop from another thread (as the server does) once the rig is moving fast
            while phys.samples < 0.8 * rig.sample_rate:
                time.sleep(0.001)
            started.set()
            r.estop()

        th = threading.Thread(target=stopper)
        th.start()
        with pytest.raises(EmergencyStopError):
            r.play(d)
        th.join()
        assert started.is_set()
        assert r.state is RigState.ESTOP
        assert phys.samples < d.n_samples                          # it did stop mid-play
        assert_home_within_limits(rig, phys)
        r.disarm()
        r.arm()                                                    # and it can run again
        r.play(as_drive(rig, sine_blocks(rig, 0.5, amp=0.002)))


def _stream_for_a_second(r, blocks):  # type: ignore[no-untyped-def]
    """Stream ``blocks`` on ``r`` in a thread until one second of rig time has passed (or
    the stream ended); returns the thread and the list its exception lands in."""
    errors: list[BaseException] = []

    def run() -> None:
        try:
            for _ in r.stream(iter(blocks)):
                pass
        except BaseException as exc:  # noqa: BLE001 - the stream must fail once the host hangs
            errors.append(exc)

    th = threading.Thread(target=run, daemon=True)
    th.start()
    while r.physics.samples < 1.0 * r.rig.sample_rate and th.is_alive():
        time.sleep(0.005)
    return th, errors


def test_can_host_stops_sending_hold_within_50ms(rig) -> None:  # type: ignore[no-untyped-def]
    blocks = sine_blocks(rig, 3.0, amp=0.03, f=1.0)
    with open_backend("can", rig, virtual=True, clock="paced", seed=0, supervised=False) as r:
        r.arm()
        tx = r.transmitter
        nodes = r.valves.nodes
        r.physics.reset_peaks()
        th, errors = _stream_for_a_second(r, blocks)
        assert th.is_alive(), f"the stream ended before the host hung: {errors}"
        tx.freeze()                               # the host process hangs: nothing more is sent
        deadline = time.monotonic() + 3.0
        while not all(n.sm.state is c4.DeviceState.FAULT_HOLD for n in nodes) and time.monotonic() < deadline:
            time.sleep(0.005)
        reaction = []
        for n in nodes:
            assert n.sm.state is c4.DeviceState.FAULT_HOLD
            assert any(c == c4.EMCY_RPDO_TIMEOUT for _, c in n.emcy_log)
            reaction.append(n.fault_silence)
        assert max(reaction) <= 0.050, reaction
        # and the stop trajectories bring the rig home
        deadline = time.monotonic() + 5.0
        while np.any(np.abs(r.physics.leg_positions) > 5e-4) and time.monotonic() < deadline:
            time.sleep(0.02)
        time.sleep(0.3)
        assert_home_within_limits(rig, r.physics)
        tx.unfreeze()                             # the host comes back: its own abort completes
        th.join(timeout=10)
        assert errors and isinstance(errors[0], (RigFaultError, RigTimeoutError))
        print(f"\nhost silent -> FAULT_HOLD after {max(reaction) * 1e3:.1f} ms (deadline 40 ms)")


def test_serial_host_stops_sending_watchdog_within_50ms(rig) -> None:  # type: ignore[no-untyped-def]
    blocks = sine_blocks(rig, 3.0, amp=0.03, f=1.0)
    with open_backend("serial", rig, virtual=True, clock="paced", seed=0, supervised=False) as r:
        r.arm()
        vdaq = r.virtual_daq
        r.physics.reset_peaks()
        th, errors = _stream_for_a_second(r, blocks)
        r.freeze_host()
        deadline = time.monotonic() + 3.0
        while vdaq.watchdog_time is None and time.monotonic() < deadline:
            time.sleep(0.005)
        assert vdaq.watchdog_time is not None
        reaction = vdaq.watchdog_silence
        assert reaction <= 0.050, reaction
        deadline = time.monotonic() + 5.0
        while np.any(np.abs(r.physics.leg_positions) > 5e-4) and time.monotonic() < deadline:
            time.sleep(0.02)
        time.sleep(0.2)
        assert_home_within_limits(rig, r.physics)
        th.join(timeout=10)
        assert errors and "watchdog" in str(errors[0])
        print(f"\nhost silent -> DAQ ramps home after {reaction * 1e3:.1f} ms (watchdog 40 ms)")


def test_underrun_ramps_home_and_is_reported(rig) -> None:  # type: ignore[no-untyped-def]
    blocks = sine_blocks(rig, 2.0, amp=0.02, f=1.0)
    # bare backend with the longest deadline: a loaded test machine must not turn the
    # underrun this test provokes into a deadline fault first
    with open_backend("can", rig, virtual=True, clock="paced", seed=0, buffer_ahead=0.1, supervised=False,
                      rpdo_timeout=0.065) as r:
        r.arm()

        def slow():  # type: ignore[no-untyped-def]
            for i, b in enumerate(blocks):
                if i == 8:
                    time.sleep(0.4)               # the application stalls longer than the buffer
                yield b

        with pytest.raises(RigFaultError, match="underrun at stream sample"):
            for _ in r.stream(slow()):
                pass
        assert r.transmitter.underruns == 1
        time.sleep(0.3)
        assert_home_within_limits(rig, r.physics)


def test_bad_drive_is_refused_before_anything_moves(rig) -> None:  # type: ignore[no-untyped-def]
    fs = rig.sample_rate
    with open_backend("can", rig, virtual=True, seed=0) as r:
        r.arm()
        before = r.inner.physics.samples
        wrong_rate = TimeHistory(np.zeros((100, 6)), fs / 2, [Channel(n, "m") for n in rig.drive_names])
        with pytest.raises(DriveRejectedError, match="sample rate"):
            r.play(wrong_rate)
        wrong_units = TimeHistory(np.zeros((100, 6)), fs, [Channel(n, "mm") for n in rig.drive_names])
        with pytest.raises(DriveRejectedError, match="'mm'"):
            r.play(wrong_units)
        other_rig = TimeHistory(np.zeros((100, 6)), fs, [Channel(n, "m") for n in rig.drive_names],
                                metadata={"rig": "another-hexapod"})
        with pytest.raises(DriveRejectedError, match="another-hexapod"):
            r.play(other_rig)
        too_far = TimeHistory(np.full((100, 6), 0.2), fs, [Channel(n, "m") for n in rig.drive_names])
        with pytest.raises(DriveRejectedError, match="stroke"):
            r.play(too_far)
        assert r.inner.physics.samples == before and r.state is RigState.ARMED
