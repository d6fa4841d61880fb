"""The suspended cab on the simulated rig, driven by a prescribed platform motion.

Not replications (those run in ``shakerlab evaluate`` and the bench): the platform plays
the target's motion open loop through the inverse kinematics, and the claims compare what
the platform's and the cab's accelerometers record, as the thesis' two L-shaped devices
did. Thesis numbers: ch. 5.3 (peaks), Tables 3.2 / 3.3 (rubber mounts), 5.2 / 7.2.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from shakerlab import rig as rig_mod
from shakerlab.evaluation.linear_cab import LinearCab
from shakerlab.evaluation.run import (
    evaluate_response,
    measure_vertical_transmissibility,
    platform_drive,
    target_poses,
)
from shakerlab.evaluation.thesis import AIR_SPRING_PEAKS, TABLE_5_2, TABLE_7_2
from shakerlab.simulator import SimulatorBackend, simulate
from shakerlab.simulator.payloads import build_payload


@functools.cache
def _rig():  # type: ignore[no-untyped-def]
    return rig_mod.load()


@functools.cache
def _transmissibility(name: str):  # type: ignore[no-untyped-def]
    rig = _rig()
    backend = SimulatorBackend(rig, payload=name, seed=1)
    backend.open()
    backend.arm()
    try:
        return measure_vertical_transmissibility(rig, backend, build_payload(rig, name),
                                                 duration=100.0, level=0.5, seed=2)
    finally:
        backend.close()


@functools.cache
def _prescribed(name: str, condition: str):  # type: ignore[no-untyped-def]
    from shakerlab.synth import synthesize

    rig = _rig()
    target = synthesize(condition)
    record = simulate(rig, platform_drive(rig, target_poses(target)), payload=name, seed=3)
    return evaluate_response(rig, build_payload(rig, name), record, label=condition,
                             condition=condition)


@pytest.mark.parametrize("name, key", [("cab-air-springs", "0.6 l"), ("cab-air-springs-2l", "2 l")])
def test_simulated_vertical_transmissibility_peak(name: str, key: str) -> None:
    _, pk = _transmissibility(name)
    f0, g0 = AIR_SPRING_PEAKS[key]
    assert pk.frequency == pytest.approx(f0, rel=0.05)
    assert pk.gain == pytest.approx(g0, rel=0.10)


def test_simulated_transmissibility_agrees_with_the_linear_model() -> None:
    # two implementations: the simulator's time-domain mounts (Zener element, numba RK4)
    # and the frequency-domain eq. 5.16 of LinearCab
    tr, _ = _transmissibility("cab-air-springs")
    model = LinearCab(build_payload(_rig(), "cab-air-springs"))
    sel = (tr.frequency > 1.0) & (tr.frequency < 6.0)
    sim = tr.magnitude("z")[sel]
    lin = abs(model.frf(tr.frequency[sel])[:, 2, 2])
    assert max(abs(sim / lin - 1.0)) < 0.10


@pytest.mark.parametrize("condition", ["X", "XIV", "XVIII"])
def test_rubber_mounts_amplify_the_vertical_vdv(condition: str) -> None:
    # Table 3.3 against Table 3.2 (x1.39, x1.45, x1.55): the cab model alone driven by the
    # cab-base target. The rubber cab is linear, so this is its whole model; the rig's
    # platform bends near 38.5 Hz under its centre sensors, which would overstate the
    # input where XVIII's lug lines lie (29, 39 Hz), see the next test.
    from shakerlab.evaluation.results import compare_comfort
    from shakerlab.synth import synthesize

    target = synthesize(condition)
    model = LinearCab(build_payload(_rig(), "cab-rubber-mounts"))
    z = compare_comfort(target, model.predict(target)).row("z")
    assert z.vdv_out > z.vdv_in
    assert z.rms_out > z.rms_in


def test_rubber_cab_on_the_rig_is_the_linear_model_below_15_hz() -> None:
    tr, pk = _transmissibility("cab-rubber-mounts")
    model = LinearCab(build_payload(_rig(), "cab-rubber-mounts"))
    sel = (tr.frequency > 1.0) & (tr.frequency < 15.0)
    ratio = tr.magnitude("z")[sel] / abs(model.frf(tr.frequency[sel])[:, 2, 2])
    assert max(abs(ratio - 1.0)) < 0.2
    assert np.all(tr.magnitude("z")[sel] > 1.0)          # amplifies below 15 Hz on the rig too
    assert pk.frequency == pytest.approx(model.vertical_peak()[0], rel=0.05)


def test_air_springs_halve_the_vertical_vdv_of_harvesting_ix() -> None:
    # Table 7.2: 4.62 -> 1.07 m/s^1.75, 77 %
    ev = _prescribed("cab-air-springs", "IX")
    assert TABLE_7_2["IX"]["z"].vdv_attenuation > 0.5
    assert ev.comparison.row("z").vdv_attenuation >= 0.5


@pytest.mark.parametrize("condition", ["XIV", "XVIII"])
def test_end_zones_cut_the_transport_attenuation_well_below_the_linear_model(condition: str) -> None:
    # Table 5.2 (linear model) 86 % / 74 % against Table 7.2 (prototype) 18 % / 30 %
    shortfall_thesis = TABLE_5_2[condition]["z"].vdv_attenuation - TABLE_7_2[condition]["z"].vdv_attenuation
    assert shortfall_thesis > 0.4
    ev = _prescribed("cab-air-springs-travel", condition)
    travel = ev.comparison.row("z").vdv_attenuation
    linear = ev.comparison_linear.row("z").vdv_attenuation
    assert linear - travel >= 0.2


def test_end_zones_cost_harvesting_less_than_transport_and_the_cab_still_attenuates() -> None:
    # Table 7.2 against Table 5.2: IX 77 % against 90 %, XIV 18 % against 86 %, XVIII 30 %
    # against 74 %: the prototype attenuated every condition, and lost least for IX
    shortfall = {}
    for condition in ("IX", "XIV", "XVIII"):
        assert TABLE_7_2[condition]["z"].vdv_attenuation > 0
        ev = _prescribed("cab-air-springs-travel", condition)
        travel = ev.comparison.row("z").vdv_attenuation
        assert travel > 0.1, (condition, travel)
        shortfall[condition] = ev.comparison_linear.row("z").vdv_attenuation - travel
    assert shortfall["IX"] < min(shortfall["XIV"], shortfall["XVIII"]), shortfall


def test_without_end_zones_the_recording_is_the_linear_prediction() -> None:
    ev = _prescribed("cab-air-springs", "IX")
    rec, lin = ev.comparison.row("z"), ev.comparison_linear.row("z")
    assert rec.vdv_out == pytest.approx(lin.vdv_out, rel=0.05)
    assert rec.rms_out == pytest.approx(lin.rms_out, rel=0.05)
