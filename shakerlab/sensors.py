"""The sensor transform: accelerometer channels <-> rigid-body accelerations.

An accelerometer at position ``r`` (m, platform frame) with unit sensing direction ``d``
on a rigid platform reads ``d . (a + alpha x r)``, with ``a`` the linear acceleration of
the platform reference point and ``alpha`` the angular acceleration (the centripetal
term ``omega x (omega x r)`` is second order in the small rotation rates of a shaker and
is neglected, as in thesis eq. 3.1). Stacking the sensors gives the ``(n_sensors, 6)``
matrix ``S`` with rows ``[d, r x d]``; the DOF accelerations follow by least squares,
``[a, alpha] = pinv(S) @ readings``.

For the L-shaped device of thesis ch. 3.2.1 (x, y1, z1 at the corner, y2 and z2 at L1
along x, z3 at L2 along y, all in the reference plane) the least-squares inverse is
exactly eq. 3.1: roll = (z3 - z1)/L2, pitch = (z1 - z2)/L1, yaw = (y2 - y1)/L1.

DOF channels are named ``x y z roll pitch yaw`` in m/s^2 and rad/s^2.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from shakerlab.errors import SignalError
from shakerlab.kinematics import DOF_NAMES
from shakerlab.units import STANDARD_GRAVITY

if TYPE_CHECKING:
    from shakerlab.rig import Rig
    from shakerlab.signals import TimeHistory

DOF_ACCEL_UNITS: tuple[str, ...] = ("m/s^2", "m/s^2", "m/s^2", "rad/s^2", "rad/s^2", "rad/s^2")


def sensor_matrix(rig: Rig) -> NDArray[np.float64]:
    """``S``, ``(n_sensors, 6)``: sensor readings (m/s^2) from DOF accelerations at the reference point."""
    rows = [np.concatenate([c.direction, np.cross(c.position, c.direction)]) for c in rig.response_channels]
    return np.array(rows)


def dof_matrix(rig: Rig) -> NDArray[np.float64]:
    """``pinv(S)``, ``(6, n_sensors)``: DOF accelerations from sensor readings (least squares)."""
    return np.asarray(np.linalg.pinv(sensor_matrix(rig)), dtype=np.float64)


def _unit_factor(unit: str) -> float:
    if unit == "m/s^2":
        return 1.0
    if unit == "g":
        return STANDARD_GRAVITY
    raise SignalError(f"accelerometer unit {unit!r} is not 'm/s^2' or 'g'")


def dof_from_sensors(rig: Rig, history: TimeHistory) -> TimeHistory:
    """Rigid-body accelerations ``x y z roll pitch yaw`` from the rig's sensor channels.

    The history must hold every response channel of the rig (by name, any order, in
    m/s^2 or g); other channels are ignored.
    """
    from shakerlab.signals import Channel, TimeHistory

    missing = [n for n in rig.response_names if n not in history.names]
    if missing:
        raise SignalError(
            f"history lacks the rig's sensor channels {missing} (has {list(history.names)})"
        )
    cols = []
    for name in rig.response_names:
        unit = history.units[history.names.index(name)]
        cols.append(history.column(name) * _unit_factor(unit))
    data = np.column_stack(cols) @ dof_matrix(rig).T
    channels = [Channel(n, u, "rigid-body acceleration at the platform reference point")
                for n, u in zip(DOF_NAMES, DOF_ACCEL_UNITS, strict=True)]
    return TimeHistory(data, history.sample_rate, channels, metadata=dict(history.metadata))


def sensors_from_dof(rig: Rig, history: TimeHistory) -> TimeHistory:
    """The rig's accelerometer channels (m/s^2) from DOF accelerations ``x y z roll pitch yaw``."""
    from shakerlab.signals import Channel, TimeHistory

    missing = [n for n in DOF_NAMES if n not in history.names]
    if missing:
        raise SignalError(f"history lacks DOF channels {missing} (has {list(history.names)})")
    data = np.column_stack([history.column(n) for n in DOF_NAMES]) @ sensor_matrix(rig).T
    channels = [Channel(c.name, "m/s^2", c.description) for c in rig.response_channels]
    return TimeHistory(data, history.sample_rate, channels, metadata=dict(history.metadata))
