"""The simulated hexapod rig: platform and payload dynamics, hydraulics, valves, inner loops, sensors.

* :class:`Simulator`: the stateful model plus integrator (``step(setpoints) -> outputs``);
* :func:`simulate`: play a drive :class:`~shakerlab.signals.TimeHistory` on a fresh rig;
* :class:`SimulatorBackend`: the simulator behind the common rig interface (backend ``"sim"``);
* :mod:`~shakerlab.simulator.payloads`: rigid and suspended payloads (``"cab-air-springs"``),
  registry :data:`PAYLOADS` / :func:`register_payload`.

The model is documented in :mod:`shakerlab.simulator.model` (right-hand side),
:mod:`~shakerlab.simulator.integrate` (controllers, RK4, sensor chain),
:mod:`~shakerlab.simulator.sensors` and :mod:`~shakerlab.simulator.design` (inner-loop design).

Key numbers for the bundled rig: RK4 at the 4 kHz controller rate (``substeps`` for more;
its speed is measured by :func:`shakerlab.simulator.bench.bench_simulator`, the README
gives it); inner loops Kp = 40 /m with dynamic pressure feedback, design bandwidth 9.5 Hz;
accelerometer noise 20 ug/sqrt(Hz) (rig file, assumed; see
:mod:`~shakerlab.simulator.sensors`); cab mounts at (+-0.55, +-0.45, 0.075) m on the
platform (:mod:`~shakerlab.simulator.payloads`).
"""

from shakerlab.simulator.backend import SimulatorBackend
from shakerlab.simulator.core import Simulator, simulate
from shakerlab.simulator.payloads import (
    PAYLOADS,
    Mount,
    SuspendedPayload,
    build_payload,
    payload_names,
    register_payload,
)

__all__ = [
    "PAYLOADS", "Mount", "Simulator", "SimulatorBackend", "SuspendedPayload", "build_payload",
    "payload_names", "register_payload", "simulate",
]
