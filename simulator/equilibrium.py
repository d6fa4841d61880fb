"""The rig at rest at home: the static equilibrium under gravity with a zero drive.

With the setpoints at zero, the inner loops hold a spool offset ``u = -Kp x`` that keeps
the chamber flows at zero while the chamber pressures carry the weight; every velocity is
zero, so friction is zero. :func:`static_state` solves all of it at once by Newton's
method on the model right-hand side (positions, pressures, spools, supply pressure and
the suspended body's sag), in scaled variables.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from shakerlab.simulator import model as md
from shakerlab.simulator.params import Arrays

FloatArray = NDArray[np.float64]

if TYPE_CHECKING:
    from shakerlab.rig import Rig


def _unknowns(arr: Arrays) -> tuple[NDArray[np.int64], FloatArray]:
    """Indices of the state entries solved for, and their scales."""
    idx: list[int] = list(range(md.S_T, md.S_T + 6)) + [md.S_ETA]
    scale: list[float] = [1e-3] * 6 + [1e-4]
    idx += list(range(md.S_PA, md.S_PA + 12))
    scale += [1e6] * 12
    idx += list(range(md.S_XV, md.S_XV + 6))
    scale += [1e-3] * 6
    idx += [md.S_PS]
    scale += [1e6]
    if arr.n_state > md.N_BASE:
        nm = arr.mounts.shape[0]
        idx += list(range(md.S_CAB, md.S_CAB + 6))
        scale += [1e-3] * 6
        idx += list(range(md.S_CAB + 12, md.S_CAB + 12 + nm))
        scale += [1e-3] * nm
    return np.array(idx), np.array(scale)


def initial_guess(arr: Arrays, rig: Rig) -> FloatArray:
    """Home pose, supply pressure, rod-side pressures at mid supply, piston-side from the load."""
    from shakerlab.kinematics import jacobian

    y = np.zeros(arr.n_state)
    y[md.S_T + 2] = rig.home_height
    ps, pt = rig.hydraulics.supply_pressure, rig.hydraulics.tank_pressure
    y[md.S_PS] = ps
    m = arr.P[md.P_MASS] + (arr.P[md.P_CABM] if arr.n_state > md.N_BASE else 0.0)
    cog = arr.P[md.P_COG:md.P_COG + 3]
    w = np.array([0.0, 0.0, m * md_g(arr), 0.0, 0.0, 0.0])
    w[3:] = np.cross(cog, w[:3])
    jac = jacobian(rig, np.zeros(6))
    f = np.linalg.solve(jac.T, w)
    pb = 0.5 * (ps + pt)
    y[md.S_PB:md.S_PB + 6] = pb
    y[md.S_PA:md.S_PA + 6] = (f + pb * arr.P[md.P_AR]) / arr.P[md.P_AP]
    return y


def md_g(arr: Arrays) -> float:
    return float(arr.P[md.P_GRAV])


def residual(y: FloatArray, arr: Arrays, work: FloatArray) -> FloatArray:
    """Equilibrium conditions: accelerations, pressure rates, supply rate, spool = controller."""
    dy = np.zeros_like(y)
    u = controller_command(y, arr)
    minv = np.empty((6, 6))
    rr = np.empty(9)
    md.rotation_of(y, rr)
    md.mass_inverse(rr, arr.minv_body, minv)
    md.rhs(y, u, arr.P, arr.base, arr.plat, arr.mounts, arr.cab_minv, minv, dy, work)
    parts = [dy[md.S_V:md.S_V + 6], [dy[md.S_ETAD]],
             dy[md.S_PA:md.S_PA + 12] * 1e-12 * 1e3, (y[md.S_XV:md.S_XV + 6] - u) * 1e3,
             [dy[md.S_PS] * 1e-9]]
    if arr.n_state > md.N_BASE:
        nm = arr.mounts.shape[0]
        parts.append(dy[md.S_CAB + 6:md.S_CAB + 12])
        parts.append(dy[md.S_CAB + 12:md.S_CAB + 12 + nm] * 10.0)
    return np.concatenate([np.asarray(p, dtype=float) for p in parts])


def controller_command(y: FloatArray, arr: Arrays) -> FloatArray:
    """Steady spool command at zero setpoint (no quantisation): ``-Kp x - Kpl p_L/p_s`` (static part)."""
    from shakerlab.simulator import integrate as ig

    ext = np.empty(6)
    vel = np.empty(6)
    md.leg_state(y, arr.P, arr.base, arr.plat, ext, vel)
    c = arr.C
    u = -c[ig.C_KP] * ext
    if c[ig.C_HPA] >= 1.0 and c[ig.C_KPL] != 0.0:
        pl = (y[md.S_PA:md.S_PA + 6] * c[ig.C_AP] - y[md.S_PB:md.S_PB + 6] * c[ig.C_AR]) / c[ig.C_AP]
        u = u - c[ig.C_KPL] * pl / c[ig.C_PNOM]
    return np.clip(u, -1.0, 1.0)


def static_state(arr: Arrays, rig: Rig, *, tol: float = 1e-10, max_iter: int = 40) -> FloatArray:
    """The state vector of the rig at rest at home under a zero drive.

    Raises:
        RuntimeError: Newton's method did not converge (a non-physical rig).
    """
    idx, scale = _unknowns(arr)
    y = initial_guess(arr, rig)
    work = np.zeros(md.N_WORK)
    r = residual(y, arr, work)
    for _ in range(max_iter):
        if np.max(np.abs(r)) < tol:
            return y
        n = idx.size
        jac = np.empty((r.size, n))
        for j in range(n):
            h = 1e-6 * scale[j]
            yp = y.copy()
            yp[idx[j]] += h
            ym = y.copy()
            ym[idx[j]] -= h
            jac[:, j] = (residual(yp, arr, work) - residual(ym, arr, work)) / (2 * h / scale[j])
        step = np.linalg.lstsq(jac, -r, rcond=None)[0]
        # damped Newton: halve until the residual decreases
        lam = 1.0
        for _ in range(30):
            yn = y.copy()
            yn[idx] += lam * step * scale
            rn = residual(yn, arr, work)
            if np.max(np.abs(rn)) < np.max(np.abs(r)):
                break
            lam *= 0.5
        y, r = yn, rn
    if np.max(np.abs(r)) < 1e3 * tol:
        return y
    raise RuntimeError(f"static equilibrium did not converge (residual {np.max(np.abs(r)):.3g})")
