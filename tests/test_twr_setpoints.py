"""Drives rounded onto the controllers' setpoint grid with the rounding error shaped out of
the band (:mod:`shakerlab.twr.setpoints`): the closed-form noise transfer function, the grid,
rest at home, and what it buys a replication behind rounding controllers."""

from __future__ import annotations

import numpy as np
import pytest

from shakerlab import rig as rigfile
from shakerlab.drivers.cia408 import PositionCodec
from shakerlab.drivers.supervisor import SupervisedRig
from shakerlab.kinematics import DOF_NAMES
from shakerlab.signals import Channel, TimeHistory
from shakerlab.simulator import SimulatorBackend
from shakerlab.simulator.linear import LinearPlant
from shakerlab.twr import Replication, StopCriteria
from shakerlab.twr.excitation import band_limited_noise
from shakerlab.twr.setpoints import on_grid

RIG = rigfile.load()
FS = RIG.sample_rate
BAND = (0.3, 40.0)


def _band_power(e: np.ndarray, fs: float, band: tuple[float, float]) -> np.ndarray:
    """Mean square of ``e`` (per column) inside ``band`` (Hz), by Parseval on the rfft."""
    n = e.shape[0]
    spec = np.fft.rfft(e, axis=0)
    f = np.fft.rfftfreq(n, 1.0 / fs)
    m = (f >= band[0]) & (f <= band[1])
    return np.asarray(2.0 * np.sum(np.abs(spec[m]) ** 2, axis=0) / n**2)


@pytest.mark.parametrize("order", [0, 1, 2])
def test_the_in_band_error_follows_the_closed_form_noise_transfer_function(order: int) -> None:
    """A busy signal's rounding error is white, step^2/12; shaped by (1 - z^-1)^order its
    power density is multiplied by (2 sin(pi f / fs))^(2 order). The in-band power then is
    (step^2 / 12) (2 / fs) integral over the band of that factor."""
    rng = np.random.default_rng(7)
    x = rng.normal(0.0, 50.0, (2**18, 3))           # counts, step 1
    y = on_grid(x, 1.0, order=order)
    assert np.array_equal(y, np.round(y))            # on the grid
    assert np.max(np.abs(y - x)) <= 2.0 ** max(order - 1, 0) * (1.0 if order else 0.5) + 1e-9
    f = np.linspace(*BAND, 20001)
    ntf = (2.0 * np.sin(np.pi * f / FS)) ** (2 * order)
    predicted = (1.0 / 12.0) * (2.0 / FS) * np.trapezoid(ntf, f)
    measured = _band_power(y - x, FS, BAND)
    np.testing.assert_allclose(measured, predicted, rtol=0.12)
    if order == 2:        # 40 Hz of 800 Hz: second order keeps ~1 % of plain rounding's in-band power
        assert predicted < 0.012 * (1.0 / 12.0) * (2.0 / FS) * (BAND[1] - BAND[0])


def test_rest_at_home_stays_exactly_at_rest_and_steps_may_differ_per_leg() -> None:
    t = np.arange(4000) / FS
    x = np.zeros((4000, 2))
    x[500:3500, 0] = 3e-4 * np.sin(2 * np.pi * 2.0 * t[500:3500]) ** 3
    x[500:3500, 1] = -x[500:3500, 0]
    steps = np.array([3.8e-6, 1e-6])
    y = on_grid(x, steps, order=2)
    assert np.all(y[:500] == 0.0) and np.all(y[3500:] == 0.0)
    k = y / steps
    assert np.allclose(k, np.round(k), atol=1e-9, rtol=0)
    # the controllers' own rounding (as PositionCodec encodes) leaves the values unchanged
    codec = PositionCodec(lsb=3.8e-6, bits=16)
    assert np.array_equal(codec.quantize(y[:, 0]), y[:, 0])
    with pytest.raises(ValueError, match="order"):
        on_grid(x, 1e-6, order=3)
    with pytest.raises(ValueError, match="step"):
        on_grid(x, 0.0)


def test_the_simulator_tells_its_controllers_grid_through_the_supervisor() -> None:
    sim = SimulatorBackend(RIG)
    assert sim.setpoint_step == pytest.approx(RIG.cylinder.stroke / 2.0**RIG.controller.setpoint_bits)
    assert SupervisedRig(sim).setpoint_step == sim.setpoint_step
    assert LinearPlant(RIG).setpoint_step is None


STEP = 2e-5      # m: a coarse grid, so that rounding is what limits the linear plant


class RoundingPlant(LinearPlant):
    """The linear plant behind controllers that round every setpoint to :data:`STEP`."""

    received: list[np.ndarray]

    @property
    def setpoint_step(self) -> float:
        return STEP

    def _exchange(self, setpoints: np.ndarray) -> np.ndarray:
        self.received.append(np.array(setpoints))
        return super()._exchange(np.round(np.asarray(setpoints) / STEP) * STEP)


def _target(n: int) -> TimeHistory:
    """A DOF target that starts and ends at rest: band-limited noise, 0.1-0.3 m/s^2 (rad/s^2)."""
    x = band_limited_noise(n, 6, sample_rate=FS, band=(0.5, 30.0), fade=1.0, seed=5)
    x = x / x.std(axis=0) * np.array([0.12, 0.15, 0.3, 0.2, 0.15, 0.1])
    units = ["m/s^2"] * 3 + ["rad/s^2"] * 3
    return TimeHistory(x, FS, [Channel(d, u) for d, u in zip(DOF_NAMES, units, strict=True)])


def _replicate(shaping: int) -> tuple[list[float], list[np.ndarray]]:
    plant = RoundingPlant(RIG).open()
    plant.received = []
    rep = Replication(RIG, plant, _target(16384), gain=1.0, setpoint_shaping=shaping, fatigue=False,
                      comfort=False, stop=StopCriteria(tolerance=1e-9, max_iterations=4))
    rep.identify()
    plant.received = []
    worst = [r.indicators.worst_rms_ratio for r in rep.iterate()]
    return worst, plant.received


def test_shaped_rounding_lets_a_replication_go_below_plain_rounding() -> None:
    """Behind rounding controllers a drive corrected by the engine plays a new rounding error
    each time; shaped out of the band, that error no longer sets the floor."""
    plain, _ = _replicate(0)
    shaped, received = _replicate(2)
    print("worst DOF per play, plain rounding", np.round(plain, 5), "shaped", np.round(shaped, 5))
    assert min(shaped) < 0.3 * min(plain), (plain, shaped)
    played = np.vstack(received)
    k = played / STEP
    assert np.allclose(k, np.round(k), atol=1e-9, rtol=0)        # every setpoint sent is on the grid
    assert np.all(received[0][0] == 0.0) and np.all(received[-1][-1] == 0.0)


def test_a_remote_rig_tells_the_grid_of_the_server_s_backend_and_garbage_is_ignored() -> None:
    from shakerlab.drivers import open_backend
    from shakerlab.drivers.remote import RemoteBackend
    from shakerlab.drivers.server import RigServer, supervised

    with RigServer(supervised(open_backend("sim", RIG, seed=0)), bind="tcp://127.0.0.1:*") as server, \
            RemoteBackend(RIG, connect=server.endpoint, read_only=True) as remote:
        step = remote.setpoint_step
        assert step is not None and step.shape == (6,)
        np.testing.assert_allclose(step, SimulatorBackend(RIG).setpoint_step, rtol=0)
        for bad in ("3.8e-6", [1e-6] * 5, [0.0] * 6, [float("nan")] * 6, {"a": 1}, None):
            remote.server_info = {**remote.server_info, "rig": {**remote.server_info["rig"], "setpoint_step": bad}}
            assert remote.setpoint_step is None, bad
