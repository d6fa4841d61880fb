"""The simulator's compiled kernels are specialised once per process, by the constructor's
warm-up: nothing a play does afterwards compiles another specialisation (seconds with the
GIL held, in which a rig server's network thread cannot answer and a client's stall
watchdog aborts the play)."""

from __future__ import annotations

import copy

import numpy as np
from numba.core.registry import CPUDispatcher

from shakerlab.drivers import open_backend
from shakerlab.simulator import Simulator
from shakerlab.simulator import integrate as ig
from shakerlab.simulator import model as md


def _signature_counts() -> dict[str, int]:
    """Number of compiled signatures of every jitted function of the model and the loop."""
    return {f"{mod.__name__}.{name}": len(obj.signatures)
            for mod in (ig, md) for name, obj in vars(mod).items() if isinstance(obj, CPUDispatcher)}


def test_a_supervised_stream_compiles_no_new_kernel_signature(rig) -> None:  # type: ignore[no-untyped-def]
    # the supervisor predicts every block on a deep copy of its digital twin, the rig
    # server's streaming path; the backend's constructor has warmed the kernels up
    with open_backend("sim", rig, seed=0, supervised=True) as s:
        before = _signature_counts()
        s.arm()
        hold = np.full((40, 6), 1e-3)
        ramp = np.linspace(0.0, 1.0, 40)[:, None] * hold
        responses = list(s.stream([ramp, hold, hold, ramp[::-1]]))
        s.disarm()
    # and a suspended payload on a copied simulator: the same array types
    cab = copy.deepcopy(Simulator(rig, payload="cab-air-springs"))
    cab.step(hold)
    assert [r.shape[0] for r in responses] == [40, 40, 40, 40]
    assert _signature_counts() == before
    assert len(ig.run_block.signatures) == 1
