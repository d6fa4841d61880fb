"""One way through (shakerlab.twr.replicate): the one definition of converged, the loop the
workflow, the evaluation and the benchmark share, and an engine that leaves the backend as
it found it (whoever opens a device closes it)."""

from __future__ import annotations

import numpy as np
import pytest

from shakerlab import rig as rigfile
from shakerlab.drivers.base import RigState
from shakerlab.kinematics import DOF_NAMES
from shakerlab.signals import Channel, TimeHistory
from shakerlab.simulator.linear import LinearPlant
from shakerlab.twr import FRF, Replication, StopCriteria
from shakerlab.twr.excitation import band_limited_noise
from shakerlab.twr.indicators import compute_indicators
from shakerlab.twr.replicate import judge, replicate

RIG = rigfile.load()
FS = RIG.sample_rate


def _target(n: int = 8192) -> TimeHistory:
    x = band_limited_noise(n, 6, sample_rate=FS, band=(0.5, 30.0), fade=1.0, seed=5)
    x = x / x.std(axis=0) * np.array([0.05, 0.06, 0.12, 0.08, 0.06, 0.04])
    units = ["m/s^2"] * 3 + ["rad/s^2"] * 3
    return TimeHistory(x, FS, [Channel(d, u) for d, u in zip(DOF_NAMES, units, strict=True)])


def _indicators(names: list[str], ratios: list[float]):  # type: ignore[no-untyped-def]
    """Indicators whose true RMS error ratios are ``ratios`` exactly: target a unit sine,
    response the sine scaled by ``1 - ratio`` (error RMS / target RMS = ratio)."""
    n = 4096
    t = np.sin(2 * np.pi * 10 * np.arange(n) / FS)[:, None] * np.ones(len(names))
    r = t * (1 - np.asarray(ratios))
    return compute_indicators(t, r, FS, names=names, band=(1.0, 40.0), fatigue=False, comfort=False)


def test_converged_means_every_dof_and_every_sensor_channel() -> None:
    rep = Replication(RIG, LinearPlant(RIG), _target(), fatigue=False, comfort=False)   # no floor measured
    n = len(RIG.response_names)
    dofs = _indicators(list(DOF_NAMES), [0.01, 0.02, 0.03, 0.01, 0.02, 0.049])
    ok = _indicators(list(RIG.response_names), [0.01] * (n - 1) + [0.04])
    bad = _indicators(list(RIG.response_names), [0.01] * (n - 1) + [0.07])
    assert judge(rep, ok, dofs).converged
    v = judge(rep, bad, dofs, status="stalled")
    assert not v.converged and v.worst_name == RIG.response_names[-1]
    assert v.worst_value == pytest.approx(0.07, rel=1e-3) and v.worst_limit == 0.05
    assert RIG.response_names[-1] in v.reason and "stalled" in v.reason
    worse_dof = _indicators(list(DOF_NAMES), [0.01, 0.02, 0.03, 0.01, 0.02, 0.051])
    assert not judge(rep, ok, worse_dof).converged


@pytest.mark.parametrize("start", [RigState.CLOSED, RigState.DISARMED, RigState.ARMED])
def test_the_loop_leaves_the_backend_as_it_found_it(start: RigState) -> None:
    plant = LinearPlant(RIG)
    if start is not RigState.CLOSED:
        plant.open()
    if start is RigState.ARMED:
        plant.arm()
    rep = Replication(RIG, plant, _target(), fatigue=False, comfort=False, gain=1.0,
                      stop=StopCriteria(tolerance=1e-3, max_iterations=3))
    f = rep.line_frequencies
    rep.use_model(FRF(plant.frf(f).data, f, RIG.drive_names, RIG.response_names))
    done = replicate(rep, identify=False, judge_each=True)
    assert plant.state is start
    # the linear plant with its exact FRF: within 1e-3 everywhere, and the verdict says so
    assert done.verdict.converged, done.verdict.reason
    assert done.first_converged is not None and done.first_converged <= len(done.iterations) <= 3
    assert np.all(done.dofs.rms_ratio <= 1e-3) and np.all(done.channels.rms_ratio <= 1e-3)
    # the verification played the drive as a drive file holds it (float32)
    d = done.verification.drive.data
    np.testing.assert_array_equal(d, d.astype(np.float32).astype(np.float64))


def test_the_loop_releases_what_the_dof_space_identification_armed() -> None:
    """The DOF-space engine identifies through a leg-space engine of its own: what that one
    armed is released too."""
    from shakerlab.twr import IdentificationOptions

    plant = LinearPlant(RIG).open()
    rep = Replication(RIG, plant, _target(), fatigue=False, comfort=False, space="dof",
                      identification=IdentificationOptions(n_realisations=1, steps=1),
                      stop=StopCriteria(max_iterations=1))
    done = replicate(rep)
    assert done.identification is not None and len(done.iterations) == 1
    assert plant.state is RigState.DISARMED
