"""The model right-hand side: state derivatives of the simulated hexapod (numba, no integrator).

Kept apart from the integrator (pydy style): :func:`rhs` maps a state vector, the held
spool commands and the parameters to the state derivatives. Everything here is compiled
with ``numba.njit(cache=True)`` and allocation-free in the hot path (work arrays are passed in).

State vector ``y`` (SI units; layout constants ``S_*``):

* ``t`` (3) position of the platform reference point (centre of the top surface), base frame;
* ``ang`` (3) roll, pitch, yaw, ``R = Rz Ry Rx`` (shakerlab.kinematics convention);
* ``v`` (3) velocity of the reference point, ``w`` (3) angular velocity, base frame;
* ``eta``, ``eta_dot``: first flexible platform mode, m of deflection at the platform centre
  relative to the rigid motion;
* ``pA`` (6), ``pB`` (6): piston-side and rod-side chamber pressures, Pa;
* ``xv`` (6), ``xv_dot`` (6): valve spool positions, fraction of full opening;
* ``ps``: supply pressure at the valves (accumulator), Pa;
* suspended payload (when present): ``q`` (6), ``q_dot`` (6) body displacement from its
  static equilibrium [m, rad], then one Zener (auxiliary-volume) state per mount, m.

Platform and rigid payload form one rigid body (Newton-Euler about the moving reference
point, full rotation, gyroscopic terms). Each leg's piston-and-rod mass moves with its
platform joint along the leg (its ``m_p J^T J`` at home enters the body-frame mass
matrix, :func:`body_mass_matrix`, rotated with the platform once per integration step by
:func:`mass_inverse`; the velocity-product term of this small mass is neglected).

The first flexible platform mode is a fixed-interface (Craig-Bampton) mode: the platform
bending with the joints as supports, as a finite-element model of the loaded platform on
its joints would give it. Its participating mass ``m_e`` rides on the rigid platform at the
reference point along the mode direction ``e``, on the modal stiffness ``m_e w^2`` and
damping; the rigid body carries the rest of the mass. The rigid platform's motion excites
it (base excitation), its spring and damper force acts back on the platform, and the
accelerometers see it through the mode shape at their positions.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from shakerlab.kinematics_jit import rot9

# ----------------------------------------------------------------- state layout
S_T = 0
S_ANG = 3
S_V = 6
S_W = 9
S_ETA = 12
S_ETAD = 13
S_PA = 14
S_PB = 20
S_XV = 26
S_XVD = 32
S_PS = 38
S_CAB = 39          # q (6), q_dot (6), zener (n_mounts)
N_BASE = 39

# ----------------------------------------------------------------- parameter vector
P_MASS = 0          # kg, platform + rigid payload
P_COG = 1           # 3: cog in the platform frame
P_IB = 4            # 9: inertia about the cog, platform frame (row major)
P_GRAV = 13         # m/s^2
P_MP = 14           # kg piston+rod per leg
P_LMID = 15         # m leg length at mid-stroke
P_HALF = 16         # m half stroke
P_AP = 17
P_AR = 18
P_V0A = 19          # m^3 dead + line volume, piston side
P_V0B = 20
P_BETA = 21
P_KES = 22
P_CES = 23
P_FC = 24
P_FS = 25
P_VS = 26
P_FV = 27
P_VT = 28           # m/s friction sign regularisation
P_JF = 29           # N m s/rad joint friction
P_KV = 30           # m^3/s/sqrt(Pa) orifice coefficient per land at full opening
P_DPT = 31          # Pa laminar transition of the orifice law
P_CL = 32           # m^3/(s Pa) leakage per land
P_WV = 33           # rad/s spool natural frequency
P_ZV = 34
P_PNOM = 35
P_PT = 36
P_QP = 37           # m^3/s pump flow
P_PWR = 38          # W pump power
P_VACC = 39         # m^3 accumulator gas volume at nominal pressure
P_TAUC = 40         # s pump compensator time constant
P_KAPPA = 41
P_PMIN = 42         # Pa lowest chamber pressure (cavitation)
P_META = 43         # kg participating (effective) mass of the flexible mode
P_KETA = 44         # N/m modal stiffness
P_CETA = 45         # N s/m modal damping
P_E = 46            # 3: mode direction, platform frame
P_H = 49            # m home height
P_NM = 50           # number of mounts (0: rigid payload)
P_CABM = 51         # kg suspended mass
N_PARAMS = 52

# mount table columns (one row per mount)
M_POS = 0           # 3 platform-frame point
M_ARM = 3           # 3 point relative to the body's cog
M_AX = 6            # 9 rows P, Q, R
M_K = 15            # 3 k_p k_q k_r
M_C = 18            # 3
M_KT = 21           # 3
M_CT = 24           # 3
M_F0 = 27           # 6 static preload on the body [force, torque]
M_K1 = 33           # Zener series spring (0: none)
M_C1 = 34           # Zener damper
M_TRAV = 35         # free travel (<= 0: unlimited)
M_KEND = 36
M_ZONE = 37
M_PHI = 38          # (unused) reserved
N_MCOLS = 39
N_WORK = 200

#: LLVM fast-math flags: contraction and reassociation, but NaN/inf semantics kept
FASTMATH = {"contract", "reassoc", "nsz", "arcp"}


@njit(cache=True, inline="always")
def _sqrt_reg(dp: float, dpt: float) -> float:
    """Signed square root with a smooth laminar core for |dp| < dpt (finite slope at 0)."""
    a = abs(dp)
    if a >= dpt:
        r = math.sqrt(a)
    else:
        x = a / dpt
        r = math.sqrt(dpt) * x * (1.25 - 0.25 * x * x)
    return r if dp >= 0.0 else -r


@njit(cache=True, inline="always")
def trig3(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float, float, float]:
    """``(cos, sin)`` of roll, pitch, yaw."""
    return math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)


@njit(cache=True, inline="always")
def rot_from_trig(cr: float, sr: float, cp: float, sp: float, cy: float,
                  sy: float) -> tuple[float, float, float, float, float, float, float, float, float]:
    """``Rz Ry Rx`` from the angles' cosines and sines (row-major 9-tuple)."""
    return (cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
            sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
            -sp, cp * sr, cp * cr)


@njit(cache=True, inline="always")
def inertia_times(r: tuple[float, float, float, float, float, float, float, float, float], P: np.ndarray,
                  rc0: float, rc1: float, rc2: float, x0: float, x1: float, x2: float) -> tuple[float, float, float]:
    """``I_O x`` with ``I_O = R Ib R^T + m (|rc|^2 I - rc rc^T)`` (inertia about the reference point)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = r
    b0 = r00 * x0 + r10 * x1 + r20 * x2
    b1 = r01 * x0 + r11 * x1 + r21 * x2
    b2 = r02 * x0 + r12 * x1 + r22 * x2
    c0 = P[P_IB] * b0 + P[P_IB + 1] * b1 + P[P_IB + 2] * b2
    c1 = P[P_IB + 3] * b0 + P[P_IB + 4] * b1 + P[P_IB + 5] * b2
    c2 = P[P_IB + 6] * b0 + P[P_IB + 7] * b1 + P[P_IB + 8] * b2
    m = P[P_MASS]
    rr = rc0 * rc0 + rc1 * rc1 + rc2 * rc2
    rx = rc0 * x0 + rc1 * x1 + rc2 * x2
    return (r00 * c0 + r01 * c1 + r02 * c2 + m * (rr * x0 - rc0 * rx),
            r10 * c0 + r11 * c1 + r12 * c2 + m * (rr * x1 - rc1 * rx),
            r20 * c0 + r21 * c1 + r22 * c2 + m * (rr * x2 - rc2 * rx))


@njit(cache=True)
def leg_state(y: np.ndarray, P: np.ndarray, base: np.ndarray, plat: np.ndarray,
              ext: np.ndarray, vel: np.ndarray) -> None:
    """Leg extensions from mid-stroke ``ext`` (6,) m and rates ``vel`` (6,) m/s of state ``y``."""
    r = rot9(y[S_ANG], y[S_ANG + 1], y[S_ANG + 2])
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = r
    for k in range(6):
        a0 = r00 * plat[k, 0] + r01 * plat[k, 1] + r02 * plat[k, 2]
        a1 = r10 * plat[k, 0] + r11 * plat[k, 1] + r12 * plat[k, 2]
        a2 = r20 * plat[k, 0] + r21 * plat[k, 1] + r22 * plat[k, 2]
        l0 = y[0] + a0 - base[k, 0]
        l1 = y[1] + a1 - base[k, 1]
        l2 = y[2] + a2 - base[k, 2]
        ln = math.sqrt(l0 * l0 + l1 * l1 + l2 * l2)
        u0, u1, u2 = l0 / ln, l1 / ln, l2 / ln
        w0, w1, w2 = y[S_W], y[S_W + 1], y[S_W + 2]
        j0 = y[S_V] + w1 * a2 - w2 * a1
        j1 = y[S_V + 1] + w2 * a0 - w0 * a2
        j2 = y[S_V + 2] + w0 * a1 - w1 * a0
        ext[k] = ln - P[P_LMID]
        vel[k] = u0 * j0 + u1 * j1 + u2 * j2


def body_mass_matrix(P: np.ndarray, base: np.ndarray, plat: np.ndarray) -> np.ndarray:
    """``(6, 6)`` mass matrix about the reference point in platform (body) coordinates.

    Platform plus rigid payload, ``[[m I, -m [c]x], [m [c]x, I_O]]`` (constant in body
    coordinates), plus the legs' piston-and-rod masses as they move with their joints at
    home, ``m_p J0^T J0``. Rotating the whole matrix with the platform treats the
    pistons' small contribution (48 kg against 850 kg) as if they kept their home
    directions relative to the platform (error < 1 % of it over the workspace).
    """
    from shakerlab.kinematics import jacobian  # noqa: F401  (documentation of J's convention)

    m = P[P_MASS]
    c = P[P_COG:P_COG + 3]
    ib = P[P_IB:P_IB + 9].reshape(3, 3)
    cx = np.array([[0.0, -c[2], c[1]], [c[2], 0.0, -c[0]], [-c[1], c[0], 0.0]])
    mb = np.zeros((6, 6))
    mb[:3, :3] = m * np.eye(3)
    mb[:3, 3:] = -m * cx
    mb[3:, :3] = m * cx
    mb[3:, 3:] = ib + m * (c @ c * np.eye(3) - np.outer(c, c))
    vec = plat + np.array([0.0, 0.0, P[P_H]]) - base
    u = vec / np.linalg.norm(vec, axis=1, keepdims=True)
    jac = np.hstack([u, np.cross(plat, u)])
    mb += P[P_MP] * jac.T @ jac
    return mb


@njit(cache=True, fastmath=FASTMATH)
def mass_inverse(r: np.ndarray, minv_body: np.ndarray, minv: np.ndarray) -> None:
    """``minv = T minv_body T^T`` with ``T = diag(R, R)``: the inverse mass matrix in base
    coordinates for the platform rotation ``r`` (9,) row-major (the integrator evaluates it
    once per step)."""
    for bi in range(2):
        for bj in range(2):
            for i in range(3):
                for j in range(3):
                    s = 0.0
                    for k in range(3):
                        rik = r[3 * i + k]
                        for m in range(3):
                            s += rik * minv_body[3 * bi + k, 3 * bj + m] * r[3 * j + m]
                    minv[3 * bi + i, 3 * bj + j] = s


@njit(cache=True)
def rotation_of(y: np.ndarray, r: np.ndarray) -> None:
    """Fill ``r`` (9,) with the platform rotation of state ``y``, row-major."""
    t = rot9(y[S_ANG], y[S_ANG + 1], y[S_ANG + 2])
    for i in range(9):
        r[i] = t[i]


@njit(cache=True, fastmath=FASTMATH)
def rhs(y: np.ndarray, ucmd: np.ndarray, P: np.ndarray, base: np.ndarray, plat: np.ndarray,
        mounts: np.ndarray, cab_minv: np.ndarray, minv: np.ndarray, dy: np.ndarray,
        work: np.ndarray) -> None:
    """State derivatives ``dy`` of state ``y`` under held spool commands ``ucmd`` (6,).

    Args:
        y: state vector (layout ``S_*``).
        ucmd: spool commands, fraction of full opening, held over the step.
        P: parameter vector (layout ``P_*``).
        base, plat: ``(6, 3)`` base joints (base frame), platform joints (platform frame).
        mounts: ``(n_mounts, N_MCOLS)`` suspended-payload mount table (0 rows: none).
        cab_minv: ``(6, 6)`` inverse mass matrix of the suspended body.
        minv: ``(6, 6)`` inverse rigid-body mass matrix (:func:`mass_inverse`).
        dy: output, same length as ``y``.
        work: scratch, length >= N_WORK. On return ``work[0:6]`` hold the leg forces (N,
            along the leg, on the platform) and ``work[6]`` the total supply flow (m^3/s).
    """
    tcr, tsr, tcp, tsp, tcy, tsy = trig3(y[S_ANG], y[S_ANG + 1], y[S_ANG + 2])
    r = rot_from_trig(tcr, tsr, tcp, tsp, tcy, tsy)
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = r
    m = P[P_MASS]
    g = P[P_GRAV]
    mp = P[P_MP]
    ap = P[P_AP]
    ar = P[P_AR]
    half = P[P_HALF]
    beta = P[P_BETA]
    kv = P[P_KV]
    dpt = P[P_DPT]
    cl = P[P_CL]
    pt = P[P_PT]
    pmin = P[P_PMIN]
    lmid = P[P_LMID]
    v0a = P[P_V0A]
    v0b = P[P_V0B]
    fc = P[P_FC]
    fsc = P[P_FS] - P[P_FC]
    ivs = 1.0 / P[P_VS]
    ivt = 1.0 / P[P_VT]
    fv = P[P_FV]
    kes = P[P_KES]
    ces = P[P_CES]
    jf = P[P_JF]
    wv = P[P_WV]
    zv2 = 2.0 * P[P_ZV] * wv
    wv2 = wv * wv
    ps = y[S_PS]
    if ps < pmin:
        ps = pmin
    # mode direction in the base frame
    e0, e1, e2 = P[P_E], P[P_E + 1], P[P_E + 2]
    re0 = r00 * e0 + r01 * e1 + r02 * e2
    re1 = r10 * e0 + r11 * e1 + r12 * e2
    re2 = r20 * e0 + r21 * e1 + r22 * e2
    v0, v1, v2 = y[S_V], y[S_V + 1], y[S_V + 2]
    w0, w1, w2 = y[S_W], y[S_W + 1], y[S_W + 2]
    eta = y[S_ETA]
    etad = y[S_ETAD]

    q0 = q1 = q2 = q3 = q4 = q5 = 0.0
    q_supply = 0.0
    for k in range(6):
        a0 = r00 * plat[k, 0] + r01 * plat[k, 1] + r02 * plat[k, 2]
        a1 = r10 * plat[k, 0] + r11 * plat[k, 1] + r12 * plat[k, 2]
        a2 = r20 * plat[k, 0] + r21 * plat[k, 1] + r22 * plat[k, 2]
        l0 = y[0] + a0 - base[k, 0]
        l1 = y[1] + a1 - base[k, 1]
        l2 = y[2] + a2 - base[k, 2]
        ln = math.sqrt(l0 * l0 + l1 * l1 + l2 * l2)
        iln = 1.0 / ln
        u0, u1, u2 = l0 * iln, l1 * iln, l2 * iln
        # joint velocity (rigid part) and leg rate
        j0 = v0 + w1 * a2 - w2 * a1
        j1 = v1 + w2 * a0 - w0 * a2
        j2 = v2 + w0 * a1 - w1 * a0
        ldot = u0 * j0 + u1 * j1 + u2 * j2
        ext = ln - lmid

        # ---- cylinder chambers and valve
        pa = y[S_PA + k]
        pb = y[S_PB + k]
        if pa < pmin:
            pa = pmin
        if pb < pmin:
            pb = pmin
        xv = y[S_XV + k]
        if xv > 1.0:
            xv = 1.0
        elif xv < -1.0:
            xv = -1.0
        kx = kv * xv
        if xv >= 0.0:
            qa = kx * _sqrt_reg(ps - pa, dpt)
            qs = qa
            qb = -kx * _sqrt_reg(pb - pt, dpt)
        else:
            qb = -kx * _sqrt_reg(ps - pb, dpt)
            qs = qb
            qa = kx * _sqrt_reg(pa - pt, dpt)
        qa += cl * (ps + pt - 2.0 * pa)
        qb += cl * (ps + pt - 2.0 * pb)
        q_supply += qs + cl * (2.0 * ps - pa - pb)
        va = v0a + ap * (half + ext)
        vb = v0b + ar * (half - ext)
        if va < 0.5 * v0a:
            va = 0.5 * v0a
        if vb < 0.5 * v0b:
            vb = 0.5 * v0b
        bv = beta / (va * vb)
        dpa = bv * vb * (qa - ap * ldot)
        dpb = bv * va * (qb + ar * ldot)
        if y[S_PA + k] <= pmin and dpa < 0.0:
            dpa = 0.0
        if y[S_PB + k] <= pmin and dpb < 0.0:
            dpb = 0.0
        dy[S_PA + k] = dpa
        dy[S_PB + k] = dpb

        # ---- leg force on the platform along +u (Stribeck friction, eq. 4.5)
        z2 = (ldot * ivs) ** 2
        xs = ldot * ivt
        # smooth sign xs / sqrt(1 + xs^2) (cheaper than tanh, same role); exp(-z2) < 1e-17 beyond 40
        fw = (fc + (fsc * math.exp(-z2) if z2 < 40.0 else 0.0)) * xs / math.sqrt(1.0 + xs * xs) + fv * ldot
        fes = 0.0
        pen = ext - half
        if pen > 0.0:
            fes = -(kes * pen + ces * ldot)
            if fes > 0.0:
                fes = 0.0
        pen = -half - ext
        if pen > 0.0:
            fes = kes * pen - ces * ldot
            if fes < 0.0:
                fes = 0.0
        fleg = pa * ap - pb * ar - fw + fes - mp * g * u2
        work[k] = fleg
        q0 += fleg * u0
        q1 += fleg * u1
        q2 += fleg * u2
        q3 += fleg * (a1 * u2 - a2 * u1)
        q4 += fleg * (a2 * u0 - a0 * u2)
        q5 += fleg * (a0 * u1 - a1 * u0)

        # ---- spherical-joint friction: platform rotation relative to the leg
        lw0 = (u1 * j2 - u2 * j1) * iln
        lw1 = (u2 * j0 - u0 * j2) * iln
        lw2 = (u0 * j1 - u1 * j0) * iln
        q3 -= jf * (w0 - lw0)
        q4 -= jf * (w1 - lw1)
        q5 -= jf * (w2 - lw2)

        # ---- valve spool (second order)
        dy[S_XV + k] = y[S_XVD + k]
        dy[S_XVD + k] = wv2 * (ucmd[k] - y[S_XV + k]) - zv2 * y[S_XVD + k]
    work[6] = q_supply

    # ---- supply: accumulator charged by a pressure-compensated pump
    kap = P[P_KAPPA]
    x = P[P_PNOM] / ps
    # near the nominal pressure the first-order expansion is exact to 1e-7 (and pow is slow)
    vg = P[P_VACC] * ((1.0 + (x - 1.0) / kap) if abs(x - 1.0) < 1e-3 else x ** (1.0 / kap))
    cap = vg / (kap * ps)
    qmax = P[P_QP]
    qpow = P[P_PWR] / ps
    if qpow < qmax:
        qmax = qpow
    qpump = q_supply + (P[P_PNOM] - ps) * cap / P[P_TAUC]
    if qpump > qmax:
        qpump = qmax
    if qpump < 0.0:
        qpump = 0.0
    dy[S_PS] = (qpump - q_supply) / cap

    # ---- rigid body: gravity and velocity-product terms about the reference point
    rc0 = r00 * P[P_COG] + r01 * P[P_COG + 1] + r02 * P[P_COG + 2]
    rc1 = r10 * P[P_COG] + r11 * P[P_COG + 1] + r12 * P[P_COG + 2]
    rc2 = r20 * P[P_COG] + r21 * P[P_COG + 1] + r22 * P[P_COG + 2]
    wx0 = w1 * rc2 - w2 * rc1
    wx1 = w2 * rc0 - w0 * rc2
    wx2 = w0 * rc1 - w1 * rc0
    q0 -= m * (w1 * wx2 - w2 * wx1)
    q1 -= m * (w2 * wx0 - w0 * wx2)
    q2 -= m * (w0 * wx1 - w1 * wx0) + m * g
    # moment of gravity about O: rc x (0, 0, -m g)
    q3 -= rc1 * m * g
    q4 += rc0 * m * g
    if w0 != 0.0 or w1 != 0.0 or w2 != 0.0:
        h0, h1, h2 = inertia_times(r, P, rc0, rc1, rc2, w0, w1, w2)
        q3 -= w1 * h2 - w2 * h1
        q4 -= w2 * h0 - w0 * h2
        q5 -= w0 * h1 - w1 * h0
    # flexible mode: its spring and damper act on the platform at the reference point
    fm = P[P_KETA] * eta + P[P_CETA] * etad
    q0 += fm * re0
    q1 += fm * re1
    q2 += fm * re2

    # ---- suspended payload on mounts
    nm = int(P[P_NM])
    if nm > 0:
        c0 = c1 = c2 = c3 = c4 = c5 = 0.0
        cab = S_CAB
        qt0, qt1, qt2 = y[cab], y[cab + 1], y[cab + 2]
        qr0, qr1, qr2 = y[cab + 3], y[cab + 4], y[cab + 5]
        qd0, qd1, qd2 = y[cab + 6], y[cab + 7], y[cab + 8]
        qw0, qw1, qw2 = y[cab + 9], y[cab + 10], y[cab + 11]
        h = P[P_H]
        for i in range(nm):
            row = mounts[i]
            p0, p1, p2 = row[M_POS], row[M_POS + 1], row[M_POS + 2]
            a0 = r00 * p0 + r01 * p1 + r02 * p2
            a1 = r10 * p0 + r11 * p1 + r12 * p2
            a2 = r20 * p0 + r21 * p1 + r22 * p2
            # platform-side displacement from home and velocity
            du0 = y[0] + a0 - p0
            du1 = y[1] + a1 - p1
            du2 = y[2] + a2 - (p2 + h)
            dv0 = v0 + w1 * a2 - w2 * a1
            dv1 = v1 + w2 * a0 - w0 * a2
            dv2 = v2 + w0 * a1 - w1 * a0
            b0, b1, b2 = row[M_ARM], row[M_ARM + 1], row[M_ARM + 2]
            # body side: q_t + q_r x b
            d0 = du0 - (qt0 + qr1 * b2 - qr2 * b1)
            d1 = du1 - (qt1 + qr2 * b0 - qr0 * b2)
            d2 = du2 - (qt2 + qr0 * b1 - qr1 * b0)
            dd0 = dv0 - (qd0 + qw1 * b2 - qw2 * b1)
            dd1 = dv1 - (qd1 + qw2 * b0 - qw0 * b2)
            dd2 = dv2 - (qd2 + qw0 * b1 - qw1 * b0)
            # relative rotation (small angles) and rate
            t0, t1, t2 = y[S_ANG] - qr0, y[S_ANG + 1] - qr1, y[S_ANG + 2] - qr2
            tw0, tw1, tw2 = w0 - qw0, w1 - qw1, w2 - qw2
            fx = row[M_F0]
            fy = row[M_F0 + 1]
            fz = row[M_F0 + 2]
            tx = row[M_F0 + 3]
            ty = row[M_F0 + 4]
            tz = row[M_F0 + 5]
            dy[S_CAB + 12 + i] = 0.0
            for ax in range(3):
                n0 = row[M_AX + 3 * ax]
                n1 = row[M_AX + 3 * ax + 1]
                n2 = row[M_AX + 3 * ax + 2]
                dl = n0 * d0 + n1 * d1 + n2 * d2
                dld = n0 * dd0 + n1 * dd1 + n2 * dd2
                fl = row[M_K + ax] * dl + row[M_C + ax] * dld
                if ax == 0:
                    k1 = row[M_K1]
                    if k1 > 0.0:
                        sz = y[S_CAB + 12 + i]
                        fz1 = k1 * (dl - sz)
                        fl += fz1
                        dy[S_CAB + 12 + i] = fz1 / row[M_C1]
                    trav = row[M_TRAV]
                    if trav > 0.0:
                        ex = abs(dl) - trav
                        if ex > 0.0:
                            zz = ex / row[M_ZONE]
                            fe = row[M_KEND] * ex * (1.0 + zz * zz)
                            fl += fe if dl > 0.0 else -fe
                tl = row[M_KT + ax] * (n0 * t0 + n1 * t1 + n2 * t2) + row[M_CT + ax] * (n0 * tw0 + n1 * tw1 + n2 * tw2)
                fx += fl * n0
                fy += fl * n1
                fz += fl * n2
                tx += tl * n0
                ty += tl * n1
                tz += tl * n2
            # on the body at arm b
            c0 += fx
            c1 += fy
            c2 += fz
            c3 += b1 * fz - b2 * fy + tx
            c4 += b2 * fx - b0 * fz + ty
            c5 += b0 * fy - b1 * fx + tz
            # reaction on the platform at its mount point
            q0 -= fx
            q1 -= fy
            q2 -= fz
            q3 -= a1 * fz - a2 * fy + tx
            q4 -= a2 * fx - a0 * fz + ty
            q5 -= a0 * fy - a1 * fx + tz
        c2 -= P[P_CABM] * g
        for i in range(6):
            dy[cab + i] = y[cab + 6 + i]
            dy[cab + 6 + i] = (cab_minv[i, 0] * c0 + cab_minv[i, 1] * c1 + cab_minv[i, 2] * c2
                               + cab_minv[i, 3] * c3 + cab_minv[i, 4] * c4 + cab_minv[i, 5] * c5)

    # ---- accelerations
    for i in range(6):
        dy[S_V + i] = (minv[i, 0] * q0 + minv[i, 1] * q1 + minv[i, 2] * q2
                       + minv[i, 3] * q3 + minv[i, 4] * q4 + minv[i, 5] * q5)
    # base-excited modal mass: m_e (Re . a_O + eta_dd) = -fm - m_e g (Re)_z
    dy[S_ETAD] = -fm / P[P_META] - g * re2 - (re0 * dy[S_V] + re1 * dy[S_V + 1] + re2 * dy[S_V + 2])
    dy[S_ETA] = etad

    # ---- kinematics
    dy[0] = v0
    dy[1] = v1
    dy[2] = v2
    rd = (tcy * w0 + tsy * w1) / tcp
    dy[S_ANG] = rd
    dy[S_ANG + 1] = -tsy * w0 + tcy * w1
    dy[S_ANG + 2] = w2 + tsp * rd


@njit(cache=True)
def sensor_readings(y: np.ndarray, rr: np.ndarray, dmean: np.ndarray, P: np.ndarray, spos: np.ndarray,
                    sdir: np.ndarray, sphi: np.ndarray, cpos: np.ndarray, cdir: np.ndarray, out: np.ndarray) -> None:
    """Specific force (m/s^2, gravity included) along each accelerometer's axis.

    ``rr`` (9,) is the platform rotation of ``y`` (:func:`rotation_of`). ``dmean`` holds the state derivative averaged over the last integration step (the
    accelerations the sensors integrate over it); the sensor axes follow the body
    orientation of state ``y``. Platform sensors ``spos``/``sdir`` (n, 3) in the platform
    frame with mode shape ``sphi`` (n,); suspended-body sensors ``cpos``/``cdir`` (m, 3)
    relative to the body's cog. ``out`` gets n + m readings.
    """
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rr[0], rr[1], rr[2], rr[3], rr[4], rr[5], rr[6], rr[7], rr[8]
    g = P[P_GRAV]
    w0, w1, w2 = y[S_W], y[S_W + 1], y[S_W + 2]
    al0, al1, al2 = dmean[S_W], dmean[S_W + 1], dmean[S_W + 2]
    e0, e1, e2 = P[P_E], P[P_E + 1], P[P_E + 2]
    re0 = r00 * e0 + r01 * e1 + r02 * e2
    re1 = r10 * e0 + r11 * e1 + r12 * e2
    re2 = r20 * e0 + r21 * e1 + r22 * e2
    etadd = dmean[S_ETAD]
    n = spos.shape[0]
    for s in range(n):
        p0, p1, p2 = spos[s, 0], spos[s, 1], spos[s, 2]
        a0 = r00 * p0 + r01 * p1 + r02 * p2
        a1 = r10 * p0 + r11 * p1 + r12 * p2
        a2 = r20 * p0 + r21 * p1 + r22 * p2
        x0 = w1 * a2 - w2 * a1
        x1 = w2 * a0 - w0 * a2
        x2 = w0 * a1 - w1 * a0
        acc0 = dmean[S_V] + al1 * a2 - al2 * a1 + w1 * x2 - w2 * x1 + sphi[s] * etadd * re0
        acc1 = dmean[S_V + 1] + al2 * a0 - al0 * a2 + w2 * x0 - w0 * x2 + sphi[s] * etadd * re1
        acc2 = dmean[S_V + 2] + al0 * a1 - al1 * a0 + w0 * x1 - w1 * x0 + sphi[s] * etadd * re2 + g
        d0 = r00 * sdir[s, 0] + r01 * sdir[s, 1] + r02 * sdir[s, 2]
        d1 = r10 * sdir[s, 0] + r11 * sdir[s, 1] + r12 * sdir[s, 2]
        d2 = r20 * sdir[s, 0] + r21 * sdir[s, 1] + r22 * sdir[s, 2]
        out[s] = d0 * acc0 + d1 * acc1 + d2 * acc2
    m = cpos.shape[0]
    if m > 0:
        c = S_CAB
        qr0, qr1, qr2 = y[c + 3], y[c + 4], y[c + 5]
        at0, at1, at2 = dmean[c + 6], dmean[c + 7], dmean[c + 8]
        ar0, ar1, ar2 = dmean[c + 9], dmean[c + 10], dmean[c + 11]
        for s in range(m):
            b0, b1, b2 = cpos[s, 0], cpos[s, 1], cpos[s, 2]
            acc0 = at0 + ar1 * b2 - ar2 * b1
            acc1 = at1 + ar2 * b0 - ar0 * b2
            acc2 = at2 + ar0 * b1 - ar1 * b0 + g
            u0, u1, u2 = cdir[s, 0], cdir[s, 1], cdir[s, 2]
            d0 = u0 + qr1 * u2 - qr2 * u1
            d1 = u1 + qr2 * u0 - qr0 * u2
            d2 = u2 + qr0 * u1 - qr1 * u0
            out[n + s] = d0 * acc0 + d1 * acc1 + d2 * acc2
