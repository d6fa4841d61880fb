"""Property: no drive, random or adversarial, makes the simulated legs leave their limits.

Through every backend behind the supervisor (``sim`` in process, ``can --virtual`` and
``serial --virtual`` lockstep), a drive is either refused before anything moves or
played; in both cases the simulated legs stay within the cylinder's half stroke (the
end stops, ``cylinder.stroke / 2``) and the velocity of rated valve flow
(``envelope.max_velocity``), sampled at every I/O sample. The adversarial cases include
drives inside the *setpoint* envelope that excite the rig's closed-loop rotation
resonance (anti-phase legs near 4 Hz), which only the supervisor's predictive check
catches.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, event, example, given, settings
from hypothesis import strategies as st

from shakerlab.drivers import (
    DriveRejectedError,
    RigFaultError,
    RigInterfaceError,
    RigState,
    open_backend,
)
from shakerlab.signals import Channel, TimeHistory

FS = 800.0
N = 320                       # 0.4 s drives
ANTI = np.array([1.0, -1.0, 1.0, 1.0, -1.0, 1.0])


class Observed:
    """A supervised, armed backend and a way to read the simulated legs' peaks."""

    def __init__(self, name: str, rig) -> None:  # type: ignore[no-untyped-def]
        self.name = name
        self.rig = rig
        cfg = {} if name == "sim" else {"virtual": True}
        self.r = open_backend(name, rig, supervised=True, seed=0, **cfg)
        self.r.open()
        self.r.arm()
        self.peak_x = np.zeros(6)
        self.peak_v = np.zeros(6)

    def reset(self) -> None:
        if self.r.state is not RigState.ARMED:
            self.r.disarm()
            self.r.arm()
        self.peak_x[:] = 0.0
        self.peak_v[:] = 0.0
        if self.name != "sim":
            self.r.inner.physics.reset_peaks()

    def play(self, drive: TimeHistory) -> None:
        if self.name == "sim":
            sim = self.r.inner.simulator

            def watch(done: int, total: int) -> None:
                np.maximum(self.peak_x, np.abs(sim.leg_positions), out=self.peak_x)
                np.maximum(self.peak_v, np.abs(sim.leg_velocities), out=self.peak_v)

            self.r.play(drive, block_size=1, progress=watch)
        else:
            self.r.play(drive)

    def peaks(self) -> tuple[np.ndarray, np.ndarray]:
        if self.name == "sim":
            return self.peak_x, self.peak_v
        ph = self.r.inner.physics
        return ph.peak_position, ph.peak_velocity

    def close(self) -> None:
        self.r.close()


@pytest.fixture(scope="module", params=["sim", "can", "serial"])
def backend(request, rig):  # type: ignore[no-untyped-def]
    b = Observed(request.param, rig)
    yield b
    b.close()


def _drive(rig, data: np.ndarray) -> TimeHistory:  # type: ignore[no-untyped-def]
    return TimeHistory(data, FS, [Channel(n, "m") for n in rig.drive_names])


@st.composite
def drives(draw: st.DrawFn) -> np.ndarray:
    t = np.arange(N) / FS
    kind = draw(st.sampled_from(["sines", "near-limit", "near-limit", "steps", "ramp", "resonant"]))
    weights = np.array(draw(st.lists(st.floats(-1, 1), min_size=6, max_size=6)))
    if kind == "sines":
        x = np.zeros(N)
        for _ in range(draw(st.integers(1, 3))):
            f = draw(st.floats(0.3, 40.0))
            a = draw(st.floats(0.0, 0.2))
            x += a * np.sin(2 * np.pi * f * t + draw(st.floats(0, 6.3)))
        if draw(st.booleans()):
            x *= np.sin(np.pi * t / t[-1]) ** 2
        x += draw(st.floats(-0.16, 0.16))
        return x[:, None] * weights
    if kind == "near-limit":
        # a windowed multi-sine scaled to a fraction of the most binding envelope limit
        x = np.zeros((N, 6))
        for _ in range(draw(st.integers(1, 3))):
            f = draw(st.floats(0.5, 30.0))
            x += np.sin(2 * np.pi * f * t + draw(st.floats(0, 6.3)))[:, None] * weights
        x *= (np.sin(np.pi * t / t[-1]) ** 2)[:, None]
        v = np.gradient(x, 1 / FS, axis=0)
        a = np.gradient(v, 1 / FS, axis=0)
        scale = min(0.148 / max(np.abs(x).max(), 1e-12), 0.764 / max(np.abs(v).max(), 1e-12),
                    60.0 / max(np.abs(a).max(), 1e-12))
        return x * scale * draw(st.floats(0.3, 1.05))
    if kind == "steps":
        levels = draw(st.lists(st.floats(-0.2, 0.2), min_size=1, max_size=5))
        x = np.repeat(levels, -(-N // len(levels)))[:N]
        return x[:, None] * weights
    if kind == "ramp":
        v = draw(st.floats(0.01, 1.2))
        x = np.clip(v * t, 0.0, draw(st.floats(0.05, 0.17)))
        return x[:, None] * np.sign(weights + 1e-9)
    a = draw(st.floats(0.002, 0.04))
    f = draw(st.floats(3.0, 6.0))
    x = a * np.sin(2 * np.pi * f * t) * np.sin(np.pi * t / t[-1]) ** 2
    return x[:, None] * ANTI


def check(backend: Observed, data: np.ndarray) -> str:
    rig = backend.rig
    backend.reset()
    try:
        backend.play(_drive(rig, data))
        outcome = "played"
    except DriveRejectedError:
        outcome = "refused"
    except (RigFaultError, RigInterfaceError):
        outcome = "aborted"
    px, pv = backend.peaks()
    assert np.all(px <= rig.cylinder.stroke / 2), (outcome, px)
    assert np.all(pv <= rig.envelope.max_velocity), (outcome, pv)
    return outcome


t_ = np.arange(N) / FS
HANN = np.sin(np.pi * t_ / t_[-1]) ** 2


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture],
          database=None)
@given(data=drives())
@example(data=(0.03 * np.sin(2 * np.pi * 4.0 * t_) * HANN)[:, None] * ANTI)        # resonance, in envelope
@example(data=(0.146 * HANN)[:, None] * np.ones(6))                                 # to the stroke limit
@example(data=np.full((N, 6), 0.1))                                                # starts away from home
@example(data=(0.02 * np.sin(2 * np.pi * 6.0 * t_))[:, None] * np.ones(6))        # starts moving at 0.75 m/s
def test_legs_never_leave_their_limits(backend: Observed, data: np.ndarray) -> None:
    event(check(backend, data))


@pytest.mark.parametrize(("freq", "amp", "legs"), [(1.0, 0.02, np.ones(6)), (3.0, 0.01, ANTI),
                                                   (8.0, 0.002, np.ones(6)), (15.0, 0.0005, ANTI)])
def test_drives_well_inside_the_envelope_are_played(backend: Observed, freq: float, amp: float,
                                                    legs: np.ndarray) -> None:
    # the property above would also hold if every drive were refused: a windowed sine at a
    # fraction of every limit (velocity 2 pi f a <= 0.19 m/s of 0.76, no rotation
    # resonance excited) must be played, its legs within the limits
    data = (amp * np.sin(2 * np.pi * freq * t_) * HANN)[:, None] * legs
    assert check(backend, data) == "played"
    px, _ = backend.peaks()
    assert np.max(px) > 0.2 * amp      # it moved


def test_nan_and_inf_blocks_are_refused_before_sending(backend: Observed) -> None:
    backend.reset()
    block = np.zeros((40, 6))
    block[7, 2] = np.nan
    with pytest.raises(DriveRejectedError, match="NaN or inf"):
        list(backend.r.stream([np.zeros((40, 6)), block]))
    backend.reset()
    with pytest.raises(DriveRejectedError, match="shape"):
        list(backend.r.stream([np.zeros((40, 5))]))
    px, pv = backend.peaks()
    assert np.all(px <= backend.rig.cylinder.stroke / 2) and np.all(pv <= backend.rig.envelope.max_velocity)
