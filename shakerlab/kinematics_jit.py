"""Compiled inverse kinematics for long records (numba): leg lengths of many poses.

:func:`shakerlab.kinematics.inverse` hands records of more than
:data:`~shakerlab.kinematics.COMPILED_FROM` poses to :func:`leg_lengths`; the engine maps
every drive record (tens of thousands of poses) to leg setpoints between two plays, where
the vectorised numpy form spends most of its time allocating ``(N, 3, 6)`` temporaries.
Kept in its own module so that importing the kinematics does not import numba. The
simulated hexapod's model (:mod:`shakerlab.simulator.model`) takes its rotation,
:func:`rot9`, from here.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray


@njit(cache=True, inline="always")
def rot9(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float, float, float, float, float, float]:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` as a row-major 9-tuple (kept in registers), the
    convention of :func:`shakerlab.kinematics.rotation_matrix`."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return (cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
            sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
            -sp, cp * sr, cp * cr)


@njit(cache=True)
def leg_lengths(poses: NDArray[np.float64], platform: NDArray[np.float64], base: NDArray[np.float64],
                home: NDArray[np.float64]) -> NDArray[np.float64]:
    """Leg lengths ``(N, 6)`` m of poses ``(N, 6)`` [x y z roll pitch yaw] (m, rad).

    ``platform`` ``(6, 3)`` joints in the platform frame, ``base`` ``(6, 3)`` joints in the
    base frame, ``home`` ``(3,)`` the platform frame's origin at home; ``R = Rz Ry Rx``.
    """
    n = poses.shape[0]
    out = np.empty((n, 6))
    for i in range(n):
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = rot9(poses[i, 3], poses[i, 4], poses[i, 5])
        tx = poses[i, 0] + home[0]
        ty = poses[i, 1] + home[1]
        tz = poses[i, 2] + home[2]
        for k in range(6):
            px, py, pz = platform[k, 0], platform[k, 1], platform[k, 2]
            ax = r00 * px + r01 * py + r02 * pz + tx - base[k, 0]
            ay = r10 * px + r11 * py + r12 * pz + ty - base[k, 1]
            az = r20 * px + r21 * py + r22 * pz + tz - base[k, 2]
            out[i, k] = math.sqrt(ax * ax + ay * ay + az * az)
    return out
