"""Stewart-platform kinematics of a six-leg hexapod.

Conventions (used everywhere in shakerlab):

* Base frame: origin at the centre of the base joint layout, **x** longitudinal,
  **y** lateral, **z** up. Units m and rad.
* Platform frame: origin at the platform reference point (centre of the top surface),
  axes parallel to the base frame at home. Platform joints are given in this frame.
* Pose ``[x, y, z, roll, pitch, yaw]`` is the platform frame's displacement from the
  **home pose** (every leg at mid-stroke) in m and rad; the rotation is
  ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``.
* Leg length: distance between a leg's base joint and platform joint, m. Leg
  *extension* is the length minus the mid-stroke length (the drive-channel quantity).
* Twist ``[vx, vy, vz, wx, wy, wz]``: velocity of the platform reference point and the
  angular velocity, both in base-frame components. The Jacobian ``J`` maps a twist to
  the six leg-length rates, ``ldot = J @ twist``; its transpose maps leg forces to the
  wrench on the platform (force and moment about the reference point).

Every function is vectorised over a leading sample axis: poses ``(N, 6)`` give leg
lengths ``(N, 6)`` and Jacobians ``(N, 6, 6)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shakerlab.errors import EnvelopeError, KinematicsError

if TYPE_CHECKING:
    from shakerlab.rig import Rig

DOF_NAMES: tuple[str, ...] = ("x", "y", "z", "roll", "pitch", "yaw")
DOF_UNITS: tuple[str, ...] = ("m", "m", "m", "rad", "rad", "rad")

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Geometry:
    """The joint geometry a kinematic computation needs.

    Attributes:
        base_joints: ``(6, 3)`` base joint centres in the base frame, m.
        platform_joints: ``(6, 3)`` platform joint centres in the platform frame, m.
        home_height: z of the platform reference point above the base origin at home, m.
    """

    base_joints: FloatArray
    platform_joints: FloatArray
    home_height: float

    @property
    def home_translation(self) -> FloatArray:
        return np.array([0.0, 0.0, self.home_height])


def _geometry(rig_or_geometry: Rig | Geometry) -> Geometry:
    if isinstance(rig_or_geometry, Geometry):
        return rig_or_geometry
    return rig_or_geometry.geometry


def rotation_matrix(angles: ArrayLike) -> FloatArray:
    """``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` for angles ``(..., 3)`` [roll, pitch, yaw] in rad.

    Returns an array of shape ``(..., 3, 3)``.
    """
    a = np.asarray(angles, dtype=float)
    cr, sr = np.cos(a[..., 0]), np.sin(a[..., 0])
    cp, sp = np.cos(a[..., 1]), np.sin(a[..., 1])
    cy, sy = np.cos(a[..., 2]), np.sin(a[..., 2])
    r = np.empty(a.shape[:-1] + (3, 3))
    r[..., 0, 0] = cy * cp
    r[..., 0, 1] = cy * sp * sr - sy * cr
    r[..., 0, 2] = cy * sp * cr + sy * sr
    r[..., 1, 0] = sy * cp
    r[..., 1, 1] = sy * sp * sr + cy * cr
    r[..., 1, 2] = sy * sp * cr - cy * sr
    r[..., 2, 0] = -sp
    r[..., 2, 1] = cp * sr
    r[..., 2, 2] = cp * cr
    return r


def euler_rate_matrix(angles: ArrayLike) -> FloatArray:
    """Matrix ``E`` with ``omega = E @ [roll_dot, pitch_dot, yaw_dot]`` (base frame), ``(..., 3, 3)``."""
    a = np.asarray(angles, dtype=float)
    cp, sp = np.cos(a[..., 1]), np.sin(a[..., 1])
    cy, sy = np.cos(a[..., 2]), np.sin(a[..., 2])
    e = np.zeros(a.shape[:-1] + (3, 3))
    e[..., 0, 0] = cy * cp
    e[..., 0, 1] = -sy
    e[..., 1, 0] = sy * cp
    e[..., 1, 1] = cy
    e[..., 2, 0] = -sp
    e[..., 2, 2] = 1.0
    return e


def _as_poses(poses: ArrayLike) -> tuple[FloatArray, bool]:
    p = np.asarray(poses, dtype=float)
    single = p.ndim == 1
    p = np.atleast_2d(p)
    if p.shape[-1] != 6 or p.ndim != 2:
        raise KinematicsError(f"poses must have shape (N, 6) [x y z roll pitch yaw], got {np.shape(poses)}")
    return p, single


def _leg_vectors_by_axis(g: Geometry, p: FloatArray) -> FloatArray:
    """Leg vectors ``(N, 3, 6)`` (axis, leg), m, of poses ``(N, 6)``."""
    n = p.shape[0]
    rot = rotation_matrix(p[:, 3:])
    # R p_k for all poses as one (3N, 3) @ (3, 6) product: a batched (3, 3) @ (3, 6) matmul
    # runs as N tiny products and takes ~2.5x as long
    a = (rot.reshape(n * 3, 3) @ g.platform_joints.T).reshape(n, 3, 6)
    a += (p[:, :3] + g.home_translation)[:, :, None]
    a -= g.base_joints.T[None, :, :]
    return a


def leg_vectors(rig: Rig | Geometry, poses: ArrayLike) -> FloatArray:
    """Leg vectors (platform joint minus base joint) in the base frame, ``(N, 6, 3)`` m."""
    p, _ = _as_poses(poses)
    return _leg_vectors_by_axis(_geometry(rig), p).transpose(0, 2, 1)


#: records of more poses than this go through the compiled kernel
#: (:func:`shakerlab.kinematics_jit.leg_lengths`, ~7x faster on a drive record)
COMPILED_FROM = 4096


def inverse(rig: Rig | Geometry, poses: ArrayLike) -> FloatArray:
    """Inverse kinematics: poses ``(N, 6)`` (or ``(6,)``) to leg lengths ``(N, 6)`` (or ``(6,)``), m."""
    p, single = _as_poses(poses)
    g = _geometry(rig)
    if p.shape[0] > COMPILED_FROM:
        from shakerlab.kinematics_jit import leg_lengths

        return np.asarray(leg_lengths(np.ascontiguousarray(p), np.ascontiguousarray(g.platform_joints),
                                      np.ascontiguousarray(g.base_joints),
                                      np.ascontiguousarray(g.home_translation, dtype=np.float64)))
    a = _leg_vectors_by_axis(g, p)
    lengths = np.sqrt(np.einsum("nik,nik->nk", a, a))
    return lengths[0] if single else lengths


def home_lengths(rig: Rig | Geometry) -> FloatArray:
    """Leg lengths at the home pose, ``(6,)`` m."""
    return inverse(rig, np.zeros(6))


def jacobian(rig: Rig | Geometry, poses: ArrayLike) -> FloatArray:
    """Jacobian ``J`` with ``ldot = J @ twist``; ``(N, 6, 6)`` for ``(N, 6)`` poses, ``(6, 6)`` for one.

    Row k is ``[u_k, (R p_k) x u_k]`` with ``u_k`` the unit vector of leg k.
    """
    g = _geometry(rig)
    p, single = _as_poses(poses)
    vec = leg_vectors(g, p)
    u = vec / np.linalg.norm(vec, axis=-1, keepdims=True)
    arm = np.matmul(rotation_matrix(p[:, 3:]), g.platform_joints.T).transpose(0, 2, 1)
    jac = np.concatenate([u, np.cross(arm, u)], axis=-1)
    return jac[0] if single else jac


def condition_number(rig: Rig | Geometry, poses: ArrayLike | None = None) -> float | FloatArray:
    """2-norm condition number of ``J`` (at home when ``poses`` is None).

    The angular columns are scaled by the platform joint radius so that the number does
    not depend on the choice of length unit.
    """
    g = _geometry(rig)
    jac = jacobian(g, np.zeros(6) if poses is None else poses)
    radius = float(np.mean(np.linalg.norm(g.platform_joints[:, :2], axis=1)))
    scaled = jac.copy()
    scaled[..., 3:] /= radius
    s = np.linalg.svd(scaled, compute_uv=False)
    with np.errstate(divide="ignore"):
        return s[..., 0] / s[..., -1]


def forward(
    rig: Rig | Geometry,
    lengths: ArrayLike,
    *,
    initial: ArrayLike | None = None,
    tol: float = 1e-9,
    max_iter: int = 10,
) -> FloatArray:
    """Forward kinematics by Newton's method: leg lengths ``(N, 6)`` to poses ``(N, 6)``.

    Args:
        lengths: leg lengths, m, ``(N, 6)`` or ``(6,)``.
        initial: starting poses (default: home, which converges everywhere inside the
            workspace of a well-conditioned rig).
        tol: convergence tolerance on the leg-length residual, m.
        max_iter: iteration limit.

    Raises:
        KinematicsError: naming the first sample that did not converge.
    """
    g = _geometry(rig)
    target = np.asarray(lengths, dtype=float)
    single = target.ndim == 1
    target = np.atleast_2d(target)
    if target.shape[-1] != 6 or target.ndim != 2:
        raise KinematicsError(f"leg lengths must have shape (N, 6), got {np.shape(lengths)}")
    if not np.all(np.isfinite(target)):
        raise KinematicsError("leg lengths contain NaN or inf")
    pose = np.zeros((target.shape[0], 6)) if initial is None else np.array(np.atleast_2d(initial), dtype=float)
    pose = np.broadcast_to(pose, target.shape).copy()
    residual = inverse(g, pose) - target
    for _ in range(max_iter):
        if np.max(np.abs(residual)) < tol:
            break
        jac = jacobian(g, pose)
        # d lengths / d pose params: angular columns go through the Euler-rate map
        jp = jac.copy()
        jp[:, :, 3:] = np.einsum("nij,njk->nik", jac[:, :, 3:], euler_rate_matrix(pose[:, 3:]))
        try:
            step = np.linalg.solve(jp, residual[..., None])[..., 0]
        except np.linalg.LinAlgError as exc:
            raise KinematicsError("forward kinematics met a singular Jacobian") from exc
        pose -= step
        residual = inverse(g, pose) - target
    bad = np.flatnonzero(np.max(np.abs(residual), axis=1) >= tol)
    if bad.size:
        k = int(bad[0])
        raise KinematicsError(
            f"forward kinematics did not converge to {tol:g} m in {max_iter} iterations at sample {k} "
            f"(residual {np.max(np.abs(residual[k])):.3g} m); lengths outside the workspace?"
        )
    return pose[0] if single else pose


@dataclass(frozen=True)
class WorkspaceReport:
    """Outcome of :func:`check_trajectory`.

    Each ``*_excess`` array is ``(N, 6)``: by how much each leg exceeds its limit (0 where
    within). ``ok`` is True when nothing is exceeded.
    """

    stroke_excess: FloatArray
    velocity_excess: FloatArray
    acceleration_excess: FloatArray
    sample_rate: float

    @property
    def ok(self) -> bool:
        return not (
            np.any(self.stroke_excess > 0)
            or np.any(self.velocity_excess > 0)
            or np.any(self.acceleration_excess > 0)
        )

    def violations(self) -> list[str]:
        """One sentence per violated limit: which leg, when, and by how much (first and worst)."""
        out: list[str] = []
        for what, unit, arr in (
            ("stroke", "m", self.stroke_excess),
            ("velocity", "m/s", self.velocity_excess),
            ("acceleration", "m/s^2", self.acceleration_excess),
        ):
            if not np.any(arr > 0):
                continue
            n, leg = np.unravel_index(int(np.argmax(arr)), arr.shape)
            first = int(np.flatnonzero(np.any(arr > 0, axis=1))[0])
            count = int(np.count_nonzero(np.any(arr > 0, axis=1)))
            out.append(
                f"leg {leg + 1} {what} limit exceeded by {arr[n, leg]:.4g} {unit} at t={n / self.sample_rate:.4f} s "
                f"(first at t={first / self.sample_rate:.4f} s, {count} samples)"
            )
        return out

    def raise_if_violated(self, what: str = "trajectory") -> None:
        if not self.ok:
            raise EnvelopeError(f"{what} leaves the rig envelope: " + "; ".join(self.violations()))


def check_extensions(
    extensions: ArrayLike,
    sample_rate: float,
    *,
    half_stroke: float | ArrayLike,
    max_velocity: float | ArrayLike,
    max_acceleration: float | ArrayLike,
) -> WorkspaceReport:
    """Check leg extensions ``(N, 6)`` (m from mid-stroke) against stroke, velocity, acceleration.

    Velocities and accelerations are finite differences at ``sample_rate`` Hz; the
    velocity limit may differ per leg and direction is ignored (|v|).
    """
    ext = np.asarray(extensions, dtype=float)
    if ext.ndim != 2 or ext.shape[1] != 6:
        raise EnvelopeError(f"leg extensions must have shape (N, 6), got {ext.shape}")
    if not np.all(np.isfinite(ext)):
        raise EnvelopeError("leg extensions contain NaN or inf")
    dt = 1.0 / sample_rate
    vel = np.zeros_like(ext)
    acc = np.zeros_like(ext)
    if ext.shape[0] > 1:
        vel = np.gradient(ext, dt, axis=0)
    if ext.shape[0] > 2:
        acc = np.gradient(vel, dt, axis=0)
    zero = np.zeros_like(ext)
    return WorkspaceReport(
        stroke_excess=np.maximum(np.abs(ext) - np.asarray(half_stroke), zero),
        velocity_excess=np.maximum(np.abs(vel) - np.asarray(max_velocity), zero),
        acceleration_excess=np.maximum(np.abs(acc) - np.asarray(max_acceleration), zero),
        sample_rate=float(sample_rate),
    )


def check_trajectory(rig: Rig, poses: ArrayLike, sample_rate: float | None = None) -> WorkspaceReport:
    """Workspace check of a whole pose trajectory ``(N, 6)`` against the rig's leg limits.

    Stroke (mid-stroke +- half stroke), leg velocity (valve flow over piston area) and
    leg acceleration, all from the rig definition. ``sample_rate`` defaults to the rig's.
    """
    ext = inverse(rig, poses) - home_lengths(rig)
    env = rig.envelope
    return check_extensions(
        np.atleast_2d(ext),
        rig.sample_rate if sample_rate is None else sample_rate,
        half_stroke=env.half_stroke,
        max_velocity=env.max_velocity,
        max_acceleration=env.max_acceleration,
    )


def dof_reach(rig: Rig | Geometry, half_stroke: float, dof: int, *, upper: float = 1.0) -> float:
    """Largest amplitude ``a`` such that both poses ``+a e_dof`` and ``-a e_dof`` keep every leg
    within +-``half_stroke`` of its home length (bisection to 1e-7), m or rad."""
    g = _geometry(rig)
    home = home_lengths(g)

    def inside(a: float) -> bool:
        poses = np.zeros((2, 6))
        poses[0, dof] = a
        poses[1, dof] = -a
        return bool(np.all(np.abs(inverse(g, poses) - home) <= half_stroke))

    lo, hi = 0.0, upper
    if inside(hi):
        return hi
    while hi - lo > 1e-7:
        mid = 0.5 * (lo + hi)
        if inside(mid):
            lo = mid
        else:
            hi = mid
    return lo


def dof_authority(rig: Rig | Geometry) -> dict[str, FloatArray]:
    """Per-DOF authority of the leg configuration at home, each ``(6,)`` in DOF order.

    * ``velocity``: largest pure DOF rate with every leg rate <= 1 (``1/||J e_i||_inf``).
    * ``force``: largest pure DOF wrench with every leg force <= 1 (``1/||J^-T e_i||_inf``).
    * ``power``: their product, the power the cylinders can put into that DOF alone per
      unit leg force x unit leg rate. The thesis' "available power in every direction due
      to the configuration of the cylinders (vertical 10, lateral 5, longitudinal 4)",
      ch. 7.1.4, compares this quantity.
    """
    jac = jacobian(rig, np.zeros(6))
    velocity = 1.0 / np.max(np.abs(jac), axis=0)
    force = 1.0 / np.max(np.abs(np.linalg.inv(jac.T)), axis=0)
    return {"velocity": velocity, "force": force, "power": velocity * force}
