"""Inner-loop design of the simulated rig: flow gains, hydraulic modes, loop bandwidth.

Two views of the same loop, so that a test can compare the simulated rig with the design:

* :func:`loop_design` is the *design* in closed form from the rig file: the servo valve's
  small-signal velocity gain ``K_v = dv/du`` (valve flow gain over piston area at the
  static operating point, averaged over extension and retraction, since a critically
  lapped spool switches lands at null), the hydraulic natural frequencies of the loaded
  platform on its oil columns (``eig(M^-1 J^T K_h J)``), and the position loop

      L(s) = Kp K_v / s * w_v^2 / (s^2 + 2 z_v w_v s + w_v^2) * exp(-s tau),

  with ``tau`` the controller's transport delay plus half a controller period (zero-order
  hold). Its closed loop ``T = L / (1 + L)`` gives the small-signal setpoint-to-position
  bandwidth (-3 dB) :attr:`LoopDesign.bandwidth`. The pressure feedback is there to damp
  the oil-column modes and is left out of this first-order design.
* :func:`linear_model` linearises the full simulator numerically around its static
  equilibrium (friction left out: at rest its regularised slope is not the small-signal
  behaviour), for loop studies and for the hydraulic mode frequencies.

The bundled rig (``rigs/leuven-hexapod.toml``): K_v = 1.31 m/s per unit spool (1.49 extending,
1.13 retracting; 2.9 / 2.2 l/s per unit spool), oil column 14.6 kN/mm per cylinder at
mid-stroke, loaded-platform oil-column modes 11.8 (x-pitch), 13.6 (y-yaw), 32.1, 36.2,
47.8 and 62.2 Hz. With Kp = 40 /m the crossover is 8.3 Hz and the design bandwidth
9.5 Hz (phase margin 83 deg); the two soft modes of the geometry just above it are what
limits Kp. The simulated rig (friction, flow law, coupling through the platform) gives a
mean leg bandwidth of 9.8 Hz at 1 mm rms (``tests/test_sim_physics.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from shakerlab.simulator import model as md
from shakerlab.simulator.params import hydraulic_stiffness, orifice_coefficient, rigid_body
from shakerlab.units import STANDARD_GRAVITY

if TYPE_CHECKING:
    from shakerlab.rig import Rig
    from shakerlab.simulator.core import Simulator

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class LoopDesign:
    """The inner-loop design numbers (SI units, frequencies in Hz).

    Attributes:
        flow_gain_extend, flow_gain_retract: m^3/s per unit spool at the static point.
        velocity_gain: m/s per unit spool (mean of extension and retraction).
        hydraulic_stiffness: N/m of one cylinder at mid-stroke.
        hydraulic_modes: Hz, the six modes of the loaded platform on locked oil columns.
        crossover: Hz, ``Kp K_v / 2 pi`` (the integrator loop's crossover).
        bandwidth: Hz, -3 dB of the closed loop of the design model.
        phase_margin: deg of the design model.
        delay: s, ``tau``.
    """

    flow_gain_extend: float
    flow_gain_retract: float
    velocity_gain: float
    hydraulic_stiffness: float
    hydraulic_modes: FloatArray
    crossover: float
    bandwidth: float
    phase_margin: float
    delay: float

    def closed_loop(self, freqs: FloatArray, rig: Rig) -> NDArray[np.complex128]:
        """``T(j 2 pi f)`` of the design model at ``freqs`` (Hz)."""
        return _closed_loop(np.asarray(freqs, dtype=float), rig.controller.position_gain * self.velocity_gain,
                            rig.valve.bandwidth, rig.valve.damping, self.delay)


def _open_loop(f: FloatArray, kvel: float, fv: float, zv: float, tau: float) -> NDArray[np.complex128]:
    s = 2j * np.pi * f
    wv = 2 * np.pi * fv
    return kvel / s * wv**2 / (s**2 + 2 * zv * wv * s + wv**2) * np.exp(-s * tau)


def _closed_loop(f: FloatArray, kvel: float, fv: float, zv: float, tau: float) -> NDArray[np.complex128]:
    loop = _open_loop(f, kvel, fv, zv, tau)
    return loop / (1 + loop)


def static_leg_forces(rig: Rig, payload_mass: float | None = None) -> FloatArray:
    """``(6,)`` N: leg forces carrying the platform, the rigid payload and the pistons at home,
    from ``J^-T`` and the weights (independent of any simulation)."""
    from shakerlab.kinematics import jacobian

    g = STANDARD_GRAVITY
    m, cog, _ = rigid_body(rig, None, without_mode=False)
    if payload_mass is not None:
        m = m - rig.payload.mass + payload_mass
    jac = jacobian(rig, np.zeros(6))
    w = np.zeros(6)
    w[2] = m * g
    w[3:] = np.cross(cog, w[:3])
    # each piston's weight along its own leg adds m_p g u_z to that leg's force
    return np.linalg.solve(jac.T, w) + rig.cylinder.moving_mass * g * jac[:, 2]


def loop_design(rig: Rig) -> LoopDesign:
    """The design numbers of ``rig``'s inner loops (see the module docstring)."""
    from shakerlab.kinematics import jacobian

    cyl, hyd, ctl = rig.cylinder, rig.hydraulics, rig.controller
    kv = orifice_coefficient(rig)
    ap, ar = cyl.piston_area, cyl.annulus_area
    ps, pt = hyd.supply_pressure, hyd.tank_pressure
    force = float(np.mean(static_leg_forces(rig)))
    # steady motion with small opening u: both lands pass the same flow ratio (A_p : A_r)
    # with the load F = pA Ap - pB Ar; w^2 = (v / (K u))^2 from the two orifice equations
    w2_ext = (ps * ap - pt * ar - force) / (ap**3 + ar**3)
    w2_ret = (force - pt * ap + ps * ar) / (ap**3 + ar**3)
    v_ext = kv * math.sqrt(w2_ext)
    v_ret = kv * math.sqrt(w2_ret)
    kvel = 0.5 * (v_ext + v_ret)
    # oil-column modes of the loaded platform
    k_h = hydraulic_stiffness(rig)
    m, cog, inertia = rigid_body(rig, None, without_mode=False)
    mass = np.zeros((6, 6))
    cx = np.array([[0.0, -cog[2], cog[1]], [cog[2], 0.0, -cog[0]], [-cog[1], cog[0], 0.0]])
    mass[:3, :3] = m * np.eye(3)
    mass[:3, 3:] = -m * cx
    mass[3:, :3] = m * cx
    mass[3:, 3:] = inertia + m * (cog @ cog * np.eye(3) - np.outer(cog, cog))
    jac = jacobian(rig, np.zeros(6))
    mass += cyl.moving_mass * jac.T @ jac
    stiff = k_h * jac.T @ jac
    modes = np.sqrt(np.sort(np.linalg.eigvals(np.linalg.solve(mass, stiff)).real)) / (2 * np.pi)
    tau = (ctl.delay_samples + 0.5) / ctl.rate
    k = ctl.position_gain * kvel
    f = np.logspace(-1, 3, 4000)
    t = np.abs(_closed_loop(f, k, rig.valve.bandwidth, rig.valve.damping, tau))
    below = np.flatnonzero(t < 1 / math.sqrt(2))
    if below.size == 0:
        bw = float("inf")
    else:
        i = int(below[0])
        # interpolate in log frequency
        x0, x1 = math.log(f[i - 1]), math.log(f[i])
        y0, y1 = t[i - 1], t[i]
        bw = math.exp(x0 + (1 / math.sqrt(2) - y0) * (x1 - x0) / (y1 - y0))
    loop = np.abs(_open_loop(f, k, rig.valve.bandwidth, rig.valve.damping, tau))
    ic = int(np.argmin(np.abs(loop - 1.0)))
    pm = 180.0 + float(np.degrees(np.angle(_open_loop(f[ic:ic + 1], k, rig.valve.bandwidth,
                                                          rig.valve.damping, tau))[0]))
    return LoopDesign(
        flow_gain_extend=v_ext * ap, flow_gain_retract=v_ret * ap, velocity_gain=kvel,
        hydraulic_stiffness=k_h, hydraulic_modes=modes, crossover=k / (2 * np.pi), bandwidth=bw,
        phase_margin=pm, delay=tau,
    )


def linear_model(sim: Simulator, *, friction: bool = False, eps: float = 1e-7) -> tuple[FloatArray, FloatArray]:
    """Numerical linearisation ``dy/dt = A dy + B du`` of ``sim``'s model at its static state.

    ``du`` are the six spool commands. Friction (Coulomb / Stribeck part) is removed unless
    ``friction``. Returns ``(A, B)``; the state layout is :mod:`shakerlab.simulator.model`'s.
    """
    arr = sim._arr
    p = arr.P.copy()
    if not friction:
        p[md.P_FC] = 0.0
        p[md.P_FS] = 0.0
    y0 = sim.home_state
    from shakerlab.simulator.equilibrium import controller_command

    u0 = controller_command(y0, arr)
    n = y0.size
    work = np.zeros(md.N_WORK)
    minv = np.empty((6, 6))

    def f(y: FloatArray, u: FloatArray) -> FloatArray:
        rr = np.empty(9)
        md.rotation_of(y, rr)
        md.mass_inverse(rr, arr.minv_body, minv)
        dy = np.zeros(n)
        md.rhs(y, u, p, arr.base, arr.plat, arr.mounts, arr.cab_minv, minv, dy, work)
        return dy

    scale = np.ones(n)
    scale[md.S_PA:md.S_PA + 12] = 1e6
    scale[md.S_PS] = 1e6
    a = np.empty((n, n))
    for j in range(n):
        h = eps * scale[j]
        yp, ym = y0.copy(), y0.copy()
        yp[j] += h
        ym[j] -= h
        a[:, j] = (f(yp, u0) - f(ym, u0)) / (2 * h)
    b = np.empty((n, 6))
    for j in range(6):
        up, um = u0.copy(), u0.copy()
        up[j] += 1e-5
        um[j] -= 1e-5
        b[:, j] = (f(y0, up) - f(y0, um)) / 2e-5
    return a, b
