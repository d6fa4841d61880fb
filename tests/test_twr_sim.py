"""The headline on the simulated Leuven hexapod (500 kg rigid payload): conditions IX and XVIII.

The full three-condition result is in ``shakerlab bench`` (:func:`shakerlab.twr.bench.bench_twr`).
"""

from __future__ import annotations

import numpy as np
import pytest

from shakerlab import rig as rigfile
from shakerlab import synth
from shakerlab.simulator import SimulatorBackend
from shakerlab.twr import Replication, StopCriteria

# one worker runs the module's three replications (pytest-xdist --dist loadgroup, see
# pyproject.toml): a group is handed out before the single tests, so the suite's longest
# tests start early instead of ending it
pytestmark = pytest.mark.xdist_group("twr-sim")

RIG = rigfile.load()


@pytest.fixture(scope="module")
def target_ix():
    return synth.synthesize("IX")


def _run(target, **options):
    with SimulatorBackend(RIG) as backend:
        rep = Replication(RIG, backend, target, **options)
        ident = rep.identify()
        results = list(rep.iterate())
        return rep, ident, results


def test_ix_every_dof_within_5_percent_rms_in_6_iterations(target_ix) -> None:
    rep, ident, results = _run(target_ix, comfort=False)
    # two steps x four realisations x six orthogonal experiments of 1 s settle + 2 periods
    # of 5.12 s + fades: under ten minutes of rig time
    assert ident.played_duration < 600.0
    assert len(results) <= 6
    last = results[-1]
    assert last.status == "converged"
    ind = last.indicators
    assert ind.names == ("x", "y", "z", "roll", "pitch", "yaw") and ind.band == (0.3, 40.0)
    # true RMS ratio sqrt(sum e^2 / sum t^2) of every DOF
    assert np.all(ind.rms_ratio <= 0.05), ind.table("IX")
    # the thesis' own measure for comparison with Table 7.1 (0.16 / 0.50 / 0.86 there)
    assert np.all(ind.energy_ratio <= 0.0025)
    assert ind.damage_ratio is not None and np.all(np.abs(np.log(ind.damage_ratio)) < 0.5)


def test_model_update_cuts_iterations_on_the_nonlinear_rig(target_ix) -> None:
    def to_tolerance(**options):
        crit = StopCriteria(tolerance=0.05, max_iterations=9, patience=9)
        _, _, res = _run(target_ix, fatigue=False, comfort=False, stop=crit, **options)
        hits = [r.iteration for r in res if r.indicators.within(0.05)]
        return hits[0] if hits else 10

    with_update = to_tolerance()
    without = to_tolerance(model_update=None)
    assert with_update <= 6
    # the secant update saves plays (5 against 6 when this was written)
    assert without > with_update, (with_update, without)


def test_xviii_small_yaw_reached_in_dof_space_within_6_iterations() -> None:
    # the paved-road record: yaw, pitch and x are small beside z (thesis Table 3.2), the
    # directions the thesis lost (Table 7.1: energy ratio 1.79 lateral, 5.17 longitudinal)
    target = synth.synthesize("XVIII")
    rep, _, results = _run(target, fatigue=False, comfort=False)
    assert rep.options.space == "dof"
    assert len(results) <= 6
    ind = results[-1].indicators
    assert np.all(ind.rms_ratio <= 0.05), ind.table("XVIII")
