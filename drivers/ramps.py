"""Safe trajectories to and from home: the ramps every stop path uses.

One job: given where the legs are and how fast they move, produce sampled leg
extensions that bring them to rest at home (0 m from mid-stroke) without leaving the
velocity and acceleration limits; or the time-reverse, from home to a drive's first
sample. The host's underrun handling, the safety supervisor's abort and lead-in/out,
the virtual valves' HOLD stop trajectory and the virtual DAQ's underrun ramp all use it,
so that every path to home has the same, tested shape.

Shape of :func:`ramp_home`, per leg:

1. *brake*: constant deceleration at ``brake_fraction * max_acceleration`` until the
   leg's velocity is zero (the unavoidable overshoot is ``v0**2 / (2 a)``);
2. *return*: once every leg is at rest, a minimum-jerk quintic
   ``x(t) = x1 (1 - (10 s^3 - 15 s^4 + 6 s^5))``, ``s = t / T``, common to all legs, whose
   duration ``T`` keeps peak velocity ``1.875 |x1| / T`` and peak acceleration
   ``5.7735 |x1| / T^2`` (closed forms of the quintic) within ``return_fraction`` of the
   limits.

Arrays: positions ``(m,)`` in, trajectories ``(n, m)`` out, m (leg extension), sampled at
``sample_rate`` Hz. The first output sample is one period after the given state; the
last is exactly 0.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shakerlab.windows import half_cosine_window

FloatArray = NDArray[np.float64]

#: peak |s'| and |s''| of the minimum-jerk polynomial s(u) = 10u^3 - 15u^4 + 6u^5 on [0, 1]
QUINTIC_PEAK_VELOCITY = 1.875
QUINTIC_PEAK_ACCELERATION = 10.0 / math.sqrt(3.0)   # 5.7735..., at u = (3 -+ sqrt 3) / 6


def _as_vector(value: ArrayLike, m: int, what: str) -> FloatArray:
    arr = np.broadcast_to(np.asarray(value, dtype=float), (m,)).astype(float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} must be finite")
    return arr


def ramp_home(
    position: ArrayLike,
    velocity: ArrayLike | None = None,
    *,
    sample_rate: float,
    max_velocity: ArrayLike,
    max_acceleration: ArrayLike,
    brake_fraction: float = 0.9,
    return_fraction: float = 0.5,
    min_duration: float = 0.05,
) -> FloatArray:
    """Sampled leg extensions from ``position``/``velocity`` to rest at home.

    Args:
        position: ``(m,)`` current extensions, m.
        velocity: ``(m,)`` current velocities, m/s (default at rest).
        sample_rate: Hz.
        max_velocity: m/s, scalar or ``(m,)``.
        max_acceleration: m/s^2, scalar or ``(m,)``.
        brake_fraction: share of ``max_acceleration`` used to brake.
        return_fraction: share of both limits the return quintic may use.
        min_duration: s, shortest return (a ramp from home at rest is empty).

    Returns:
        ``(n, m)`` extensions; ``n == 0`` when already at rest at home.
    """
    x0 = np.atleast_1d(np.asarray(position, dtype=float)).ravel()
    m = x0.size
    if not np.all(np.isfinite(x0)):
        raise ValueError("ramp start position must be finite")
    v0 = np.zeros(m) if velocity is None else _as_vector(velocity, m, "ramp start velocity")
    vmax = _as_vector(max_velocity, m, "max_velocity")
    amax = _as_vector(max_acceleration, m, "max_acceleration")
    if np.any(vmax <= 0) or np.any(amax <= 0) or sample_rate <= 0:
        raise ValueError("ramp limits and sample rate must be > 0")
    dt = 1.0 / sample_rate
    if np.all(x0 == 0.0) and np.all(v0 == 0.0):
        return np.zeros((0, m))

    # brake: v_k = v0 - sign(v0) a k dt until zero, integrated forward (semi-implicit Euler,
    # the same rule the finite-difference envelope check sees)
    a_brake = brake_fraction * amax
    n_brake = int(np.max(np.ceil(np.abs(v0) / (a_brake * dt)))) if np.any(v0) else 0
    brake = np.empty((n_brake, m))
    x = x0.copy()
    v = v0.copy()
    for k in range(n_brake):
        dv = np.minimum(np.abs(v), a_brake * dt)
        v = v - np.sign(v) * dv
        x = x + v * dt
        brake[k] = x
    x1 = x

    # return: common quintic from rest at x1 to rest at 0
    dist = np.abs(x1)
    t_vel = QUINTIC_PEAK_VELOCITY * dist / (return_fraction * vmax)
    t_acc = np.sqrt(QUINTIC_PEAK_ACCELERATION * dist / (return_fraction * amax))
    duration = max(float(np.max(np.maximum(t_vel, t_acc))), min_duration)
    n_ret = max(int(math.ceil(duration * sample_rate)), 1)
    u = np.arange(1, n_ret + 1, dtype=float) / n_ret
    s = u**3 * (10.0 - 15.0 * u + 6.0 * u**2)
    ret = x1[None, :] * (1.0 - s[:, None])
    ret[-1] = 0.0
    return np.vstack([brake, ret])


def ramp_from_home(
    position: ArrayLike,
    velocity: ArrayLike | None = None,
    **limits: float | ArrayLike,
) -> FloatArray:
    """Extensions from rest at home to ``position`` arriving with ``velocity``.

    The time-reverse of :func:`ramp_home` started from ``(position, -velocity)``: it
    starts at home and its last sample is one period before ``position`` is reached,
    so ``vstack([ramp_from_home(x0, v0), drive])`` is continuous. Same keyword limits.
    """
    x0 = np.atleast_1d(np.asarray(position, dtype=float)).ravel()
    v0 = None if velocity is None else -np.atleast_1d(np.asarray(velocity, dtype=float)).ravel()
    back = ramp_home(x0, v0, **limits)  # type: ignore[arg-type]
    # ramp_home's samples start one period after x0 and end at 0; reversed they start
    # at home and end one period before x0
    return np.ascontiguousarray(back[::-1])


def taper_window(n: int, n_fade: int) -> FloatArray:
    """``(n,)`` half-cosine fade-in over the first ``n_fade`` samples and fade-out over the last.

    Samples 0 and n-1 are exactly 0; the plateau is exactly 1 (:func:`shakerlab.windows.half_cosine_window`;
    a fade longer than half the drive is shortened to half of it).
    """
    k = max(0, min(int(n_fade), n // 2))
    return half_cosine_window(n, k)
