"""Numeric parameters of the simulated rig, derived from a :class:`~shakerlab.rig.Rig`.

:func:`build` turns the rig file (and an optional suspended payload) into the flat arrays
the compiled model (:mod:`shakerlab.simulator.model`) and loop
(:mod:`shakerlab.simulator.integrate`) read. Every physical number comes from the rig
file; the few numerical choices of the model are the module constants below, each with
the reason for its value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from shakerlab.simulator import integrate as ig
from shakerlab.simulator import model as md
from shakerlab.simulator.payloads import SuspendedPayload
from shakerlab.simulator.sensors import SensorChain, sensor_chain
from shakerlab.units import STANDARD_GRAVITY

FloatArray = NDArray[np.float64]

#: m/s: the Stribeck friction's sign (eq. 4.5 has |v| dependence only) is regularised as
#: x / sqrt(1 + x^2), x = v / FRICTION_SIGN_VELOCITY; 1 mm/s keeps the friction's slope at rest
#: (F_s / 1 mm/s = 2.5e5 N s/m) within the explicit integrator's stability at 4 kHz for
#: the smallest effective leg mass, and is a third of the thesis' Stribeck velocity.
FRICTION_SIGN_VELOCITY = 1.0e-3
#: Pa: the orifice law Q ~ sqrt(dp) gets a laminar core below this drop (finite slope at
#: dp = 0, otherwise the pressure ODE is infinitely stiff when a port pressure reaches
#: supply or tank pressure); 0.3 MPa is 2 % of the supply pressure.
LAMINAR_TRANSITION = 0.3e6
#: Pa: chamber pressures do not fall below this (cavitation / air release).
CAVITATION_PRESSURE = 0.05e6
#: adiabatic exponent of the accumulator's nitrogen (thesis ch. 4.1, eq. 4.2).
NITROGEN_KAPPA = 1.4

if TYPE_CHECKING:
    from shakerlab.rig import Rig


@dataclass
class Arrays:
    """The compiled code's inputs (see :func:`shakerlab.simulator.integrate.run_block`).

    Every array is the instance's own writable, C-contiguous float64 copy: the kernels are
    specialised (compiled) per argument type, and dtype, layout and the readonly flag are
    part of it. The rig file's arrays are readonly, a copy of a simulator (the supervisor's
    digital twin is deep-copied block by block) has writable ones; taken as they came, the
    two would need two compilations, the second in the middle of a play.
    """

    P: FloatArray
    C: FloatArray
    base: FloatArray
    plat: FloatArray
    mounts: FloatArray
    cab_minv: FloatArray
    minv_body: FloatArray
    spos: FloatArray
    sdir: FloatArray
    sphi: FloatArray
    cpos: FloatArray
    cdir: FloatArray
    sensors: SensorChain
    n_state: int
    delay: int
    ticks_per_sample: int
    substeps: int

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray):
                setattr(self, f.name, np.array(value, dtype=np.float64, order="C"))

    @property
    def integration_rate(self) -> float:
        return 1.0 / float(self.C[ig.C_DT])


def mode_shape(rig: Rig, points: FloatArray) -> FloatArray:
    """First platform mode's shape at platform-frame ``points`` (n, 3): 1 at the centre, 0 at
    the mean platform-joint radius (the joints are the supports), quadratic in between and
    0 beyond (plate bending; the sensors near the centre see it most)."""
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    rj2 = float(np.mean(np.sum(rig.platform_joints[:, :2] ** 2, axis=1)))
    return np.maximum(0.0, 1.0 - np.sum(pts[:, :2] ** 2, axis=1) / rj2)


def hydraulic_stiffness(rig: Rig) -> float:
    """Oil-column stiffness of one cylinder at mid-stroke, N/m: beta (A_p^2/V_A + A_r^2/V_B)."""
    cyl, hyd = rig.cylinder, rig.hydraulics
    va = cyl.dead_volume + cyl.line_volume + cyl.piston_area * cyl.stroke / 2
    vb = cyl.dead_volume + cyl.line_volume + cyl.annulus_area * cyl.stroke / 2
    return hyd.bulk_modulus * (cyl.piston_area**2 / va + cyl.annulus_area**2 / vb)


def orifice_coefficient(rig: Rig) -> float:
    """Per-land orifice coefficient K (m^3/s/sqrt(Pa)): rated flow at half the rated drop per land."""
    return rig.valve.rated_flow / math.sqrt(rig.valve.rated_pressure_drop / 2.0)


def rigid_body(rig: Rig, payload: SuspendedPayload | None, *, without_mode: bool = True) -> tuple[float, FloatArray, FloatArray]:
    """Mass (kg), cog (3,) and inertia about the cog (3, 3) of the rigid body: platform plus
    rigid payload (platform only, plus the suspended payload's platform fixtures, when
    suspended), less the flexible mode's participating mass at the reference point
    (``without_mode``; with ``without_mode=False`` everything the legs carry)."""
    plat = rig.platform
    bodies = [(plat.mass, np.asarray(plat.cog), np.asarray(plat.inertia))]
    if payload is None:
        pay = rig.payload
        bodies.append((pay.mass, np.asarray(pay.cog), np.asarray(pay.inertia)))
    elif payload.platform_mass > 0:
        bodies.append((payload.platform_mass, np.zeros(3), np.zeros((3, 3))))
    # the flexible mode's participating mass rides separately at the reference point
    if without_mode:
        if plat.first_mode_mass >= sum(b[0] for b in bodies):
            from shakerlab.errors import RigFileError

            raise RigFileError(f"{rig.source}: platform.first_mode_mass: must be below the platform and payload mass")
        bodies.append((-plat.first_mode_mass, np.zeros(3), np.zeros((3, 3))))
    m = sum(b[0] for b in bodies)
    cog: FloatArray = np.sum([b[0] * b[1] for b in bodies], axis=0) / m
    inertia: FloatArray = np.zeros((3, 3))
    for mb, cb, ib in bodies:
        d = cb - cog
        inertia += ib + mb * (d @ d * np.eye(3) - np.outer(d, d))
    return float(m), cog, inertia


def build(rig: Rig, payload: SuspendedPayload | None, *, substeps: int = 1) -> Arrays:
    """All numeric inputs of the compiled model and loop for ``rig`` with ``payload``."""
    if substeps < 1:
        raise ValueError("substeps must be >= 1")
    cyl, valve, hyd, ctl, plat = rig.cylinder, rig.valve, rig.hydraulics, rig.controller, rig.platform
    P = np.zeros(md.N_PARAMS)
    m, cog, inertia = rigid_body(rig, payload)
    P[md.P_MASS] = m
    P[md.P_COG:md.P_COG + 3] = cog
    P[md.P_IB:md.P_IB + 9] = inertia.ravel()
    P[md.P_GRAV] = STANDARD_GRAVITY
    P[md.P_MP] = cyl.moving_mass
    P[md.P_LMID] = rig.mid_stroke_length
    P[md.P_HALF] = cyl.stroke / 2.0
    P[md.P_AP] = cyl.piston_area
    P[md.P_AR] = cyl.annulus_area
    P[md.P_V0A] = cyl.dead_volume + cyl.line_volume
    P[md.P_V0B] = cyl.dead_volume + cyl.line_volume
    P[md.P_BETA] = hyd.bulk_modulus
    P[md.P_KES] = cyl.end_stop_stiffness
    P[md.P_CES] = cyl.end_stop_damping
    P[md.P_FC] = cyl.coulomb_friction
    P[md.P_FS] = cyl.static_friction
    P[md.P_VS] = cyl.stribeck_velocity
    P[md.P_FV] = cyl.viscous_friction
    P[md.P_VT] = FRICTION_SIGN_VELOCITY
    P[md.P_JF] = rig.joint_friction
    P[md.P_KV] = orifice_coefficient(rig)
    P[md.P_DPT] = LAMINAR_TRANSITION
    P[md.P_CL] = valve.leakage_coefficient / 2.0
    P[md.P_WV] = 2.0 * math.pi * valve.bandwidth
    P[md.P_ZV] = valve.damping
    P[md.P_PNOM] = hyd.supply_pressure
    P[md.P_PT] = hyd.tank_pressure
    P[md.P_QP] = hyd.pump_flow
    P[md.P_PWR] = hyd.pump_power
    P[md.P_VACC] = hyd.accumulator_volume
    P[md.P_TAUC] = hyd.pump_response_time
    P[md.P_KAPPA] = NITROGEN_KAPPA
    P[md.P_PMIN] = CAVITATION_PRESSURE
    # flexible mode (fixed interface: the rig file's frequency with the joints as supports)
    e = np.asarray(plat.first_mode_shape, dtype=float)
    w = 2.0 * math.pi * plat.first_mode_frequency
    m_eta = plat.first_mode_mass
    P[md.P_META] = m_eta
    P[md.P_KETA] = m_eta * w * w
    P[md.P_CETA] = 2.0 * plat.first_mode_damping * m_eta * w
    P[md.P_E:md.P_E + 3] = e
    P[md.P_H] = rig.home_height

    mounts = np.zeros((0, md.N_MCOLS))
    cab_minv: FloatArray = np.zeros((6, 6))
    cpos = np.zeros((0, 3))
    cdir: FloatArray = np.zeros((0, 3))
    n_state = md.N_BASE
    if payload is not None:
        nm = len(payload.mounts)
        mounts = np.zeros((nm, md.N_MCOLS))
        pre = payload.preloads()
        arms = payload.mount_arms()
        for i, mt in enumerate(payload.mounts):
            row = mounts[i]
            row[md.M_POS:md.M_POS + 3] = mt.position
            row[md.M_ARM:md.M_ARM + 3] = arms[i]
            row[md.M_AX:md.M_AX + 9] = mt.axes().ravel()
            row[md.M_K:md.M_K + 3] = (mt.k_p, mt.k_q, mt.k_r)
            c = payload.damping_coefficients(i)
            row[md.M_C:md.M_C + 3] = c[:3]
            row[md.M_KT:md.M_KT + 3] = (mt.kt_p, mt.kt_q, mt.kt_r)
            row[md.M_CT:md.M_CT + 3] = c[3:]
            row[md.M_F0:md.M_F0 + 6] = pre[i]
            k1, c1 = payload.zener(i)
            row[md.M_K1] = k1
            row[md.M_C1] = c1 if c1 > 0 else 1.0
            row[md.M_TRAV] = mt.travel if mt.travel is not None else 0.0
            row[md.M_KEND] = mt.end_stiffness
            row[md.M_ZONE] = mt.end_zone
        P[md.P_NM] = nm
        P[md.P_CABM] = payload.mass
        cab_minv = np.asarray(np.linalg.inv(payload.mass_matrix()), dtype=np.float64)
        cpos = np.array([s.position for s in payload.sensors], dtype=float).reshape(-1, 3)
        cdir = np.array([s.direction for s in payload.sensors], dtype=float).reshape(-1, 3)
        cdir /= np.linalg.norm(cdir, axis=1, keepdims=True)
        n_state = md.N_BASE + 12 + nm

    spos = np.array([c.position for c in rig.response_channels], dtype=float)
    sdir = np.array([c.direction for c in rig.response_channels], dtype=float)
    sphi = mode_shape(rig, spos)

    ticks = int(round(ctl.rate / rig.sample_rate))
    if abs(ticks * rig.sample_rate - ctl.rate) > 1e-6 * ctl.rate:
        from shakerlab.errors import RigFileError

        raise RigFileError(f"{rig.source}: controller.rate: {ctl.rate:g} Hz is not a multiple of the "
                           f"{rig.sample_rate:g} Hz sample rate")
    f_int = ctl.rate * substeps
    units = [c.unit for c in rig.response_channels] + ["m/s^2"] * cpos.shape[0]
    chain = sensor_chain(rig, f_int, units)
    C = np.zeros(ig.N_CTRL)
    C[ig.C_NCTRL] = ticks
    C[ig.C_SUB] = substeps
    C[ig.C_DT] = 1.0 / f_int
    C[ig.C_KP] = ctl.position_gain
    C[ig.C_KV] = ctl.velocity_gain
    C[ig.C_KPL] = ctl.pressure_gain
    if ctl.pressure_feedback_corner > 0:
        tau = 1.0 / (2.0 * math.pi * ctl.pressure_feedback_corner)
        C[ig.C_HPA] = tau / (tau + 1.0 / ctl.rate)
    else:
        C[ig.C_HPA] = 1.0
    half = cyl.stroke / 2.0
    C[ig.C_SPLSB] = rig.setpoint_step
    C[ig.C_FBLSB] = rig.feedback_step
    C[ig.C_SPMAX] = half
    C[ig.C_FBMAX] = half
    C[ig.C_DELAY] = ctl.delay_samples
    C[ig.C_ACTIVE] = 1.0
    C[ig.C_ADCLSB] = chain.adc_lsb
    C[ig.C_ADCMAX] = chain.adc_max_count
    C[ig.C_NOISE] = chain.noise_sigma
    C[ig.C_AP] = cyl.piston_area
    C[ig.C_AR] = cyl.annulus_area
    C[ig.C_PNOM] = hyd.supply_pressure
    return Arrays(P=P, C=C, base=rig.base_joints, plat=rig.platform_joints,
                  mounts=mounts, cab_minv=cab_minv,
                  minv_body=np.linalg.inv(md.body_mass_matrix(P, rig.base_joints, rig.platform_joints)), spos=spos, sdir=sdir, sphi=sphi, cpos=cpos,
                  cdir=cdir, sensors=chain, n_state=n_state, delay=ctl.delay_samples,
                  ticks_per_sample=ticks, substeps=substeps)
