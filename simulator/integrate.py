"""The hot loop: digital inner-loop controllers, fixed-step RK4 integration of the model,
sensor chain (anti-alias filter, ADC) and auxiliary channels, block by block.

Timing of one I/O period (``1 / sample_rate``) of ``n_ctrl`` controller ticks, each of
``substeps`` RK4 steps of the model right-hand side (:func:`shakerlab.simulator.model.rhs`):

* at each controller tick the controller samples the position feedback (quantised) and
  the setpoint of the current I/O sample (sample-and-hold, quantised), computes the spool
  command and puts it into a delay line; the command applied over the tick is the one
  computed ``delay`` ticks earlier (zero-order hold);
* after every integration step the accelerometers' specific force (from the step-averaged
  accelerations) plus white noise goes through the anti-alias filter (second-order
  sections run at the integration rate);
* at the end of the I/O period the filter outputs are sampled by the ADC (quantised,
  clipped to the range) together with the auxiliary channels: that is response sample
  ``k`` for setpoint ``k``.

Everything is deterministic: the noise samples are passed in.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from shakerlab.simulator.model import (
    S_PA,
    S_PB,
    S_PS,
    S_XV,
    leg_state,
    mass_inverse,
    rhs,
    rotation_of,
    sensor_readings,
)

# controller parameter vector
C_NCTRL = 0         # controller ticks per I/O sample
C_SUB = 1           # RK4 steps per controller tick
C_DT = 2            # s integration step
C_KP = 3            # 1/m
C_KV = 4            # s velocity feedback
C_KPL = 5           # pressure feedback gain (per supply pressure)
C_HPA = 6           # high-pass coefficient of the pressure feedback (1: static)
C_SPLSB = 7         # m setpoint quantum
C_FBLSB = 8         # m feedback quantum
C_SPMAX = 9         # m setpoint range (+-)
C_FBMAX = 10        # m feedback range (+-)
C_DELAY = 11        # ticks
C_ACTIVE = 12       # 1: valves follow the controller; 0: spools held closed
C_ADCLSB = 13       # m/s^2
C_ADCMAX = 14       # counts (positive full scale)
C_NOISE = 15        # m/s^2 per sample at the integration rate (standard deviation)
C_AP = 16
C_AR = 17
C_PNOM = 18
N_CTRL = 19

# controller state vector (float): prev_fb (6), pl_prev (6), hp (6), buffer pointer
K_PREVFB = 0
K_PLPREV = 6
K_HP = 12
K_PTR = 18
N_KSTATE = 19


@njit(cache=True, inline="always")
def _quantise(x: float, lsb: float, vmax: float) -> float:
    if x > vmax:
        x = vmax
    elif x < -vmax:
        x = -vmax
    return math.floor(x / lsb + 0.5) * lsb


@njit(cache=True, nogil=True)
def rk4_step(y: np.ndarray, u: np.ndarray, dt: float, P: np.ndarray, base: np.ndarray, plat: np.ndarray,
             mounts: np.ndarray, cab_minv: np.ndarray, k1: np.ndarray, k2: np.ndarray, k3: np.ndarray,
             k4: np.ndarray, ytmp: np.ndarray, dmean: np.ndarray, minv: np.ndarray, work: np.ndarray) -> None:
    """One classical RK4 step of ``y`` in place; ``dmean`` gets the step-averaged derivative.

    ``minv`` (6, 6) is the inverse mass matrix at the start of the step (held over it).
    ``k1``..``k4`` and ``ytmp`` are (n,) scratch.
    """
    n = y.shape[0]
    h = 0.5 * dt
    rhs(y, u, P, base, plat, mounts, cab_minv, minv, k1, work)
    for i in range(n):
        ytmp[i] = y[i] + h * k1[i]
    rhs(ytmp, u, P, base, plat, mounts, cab_minv, minv, k2, work)
    for i in range(n):
        ytmp[i] = y[i] + h * k2[i]
    rhs(ytmp, u, P, base, plat, mounts, cab_minv, minv, k3, work)
    for i in range(n):
        ytmp[i] = y[i] + dt * k3[i]
    rhs(ytmp, u, P, base, plat, mounts, cab_minv, minv, k4, work)
    for i in range(n):
        d = (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) / 6.0
        dmean[i] = d
        y[i] += dt * d


@njit(cache=True, nogil=True)
def run_block(setpoints: np.ndarray, noise: np.ndarray, out: np.ndarray, y: np.ndarray, ks: np.ndarray,
              cmd_buf: np.ndarray, C: np.ndarray, P: np.ndarray, base: np.ndarray, plat: np.ndarray,
              mounts: np.ndarray, cab_minv: np.ndarray, minv_body: np.ndarray, spos: np.ndarray,
              sdir: np.ndarray, sphi: np.ndarray, cpos: np.ndarray, cdir: np.ndarray,
              sos: np.ndarray, zf: np.ndarray, unit_scale: np.ndarray) -> None:
    """Advance the simulation by ``setpoints.shape[0]`` I/O samples.

    Args:
        setpoints: ``(n, 6)`` m leg-extension setpoints.
        noise: ``(n * n_ctrl * substeps, n_sensors)`` standard-normal samples.
        out: ``(n, n_sensors + 25)`` output: sensors, leg positions (6), pA (6), pB (6),
            spools (6), supply pressure.
        y: model state, updated in place.
        ks: controller state (layout ``K_*``), updated.
        cmd_buf: ``(delay + 1, 6)`` spool-command delay line, updated.
        C: controller parameters (layout ``C_*``).
        sos: ``(n_sections, 6)`` anti-alias filter; ``zf`` ``(n_sensors, n_sections, 2)`` its state.
        unit_scale: ``(n_sensors,)`` output unit per m/s^2.
        minv_body: ``(6, 6)`` inverse body-frame mass matrix (:func:`~shakerlab.simulator.model.body_mass_matrix`).
    """
    n = setpoints.shape[0]
    ny = y.shape[0]
    nsens = spos.shape[0] + cpos.shape[0]
    nsec = sos.shape[0]
    nctrl = int(C[C_NCTRL])
    nsub = int(C[C_SUB])
    dt = C[C_DT]
    dtc = dt * nsub
    delay = int(C[C_DELAY])
    nbuf = delay + 1
    kp = C[C_KP]
    kv = C[C_KV]
    kpl = C[C_KPL]
    hpa = C[C_HPA]
    active = C[C_ACTIVE] > 0.5
    ap = C[C_AP]
    ar = C[C_AR]
    pnom = C[C_PNOM]
    sigma = C[C_NOISE]
    adc_lsb = C[C_ADCLSB]
    adc_max = C[C_ADCMAX]
    k1 = np.empty(ny)
    k2 = np.empty(ny)
    k3 = np.empty(ny)
    k4 = np.empty(ny)
    ytmp = np.empty(ny)
    dmean = np.zeros(ny)
    work = np.zeros(200)
    minv = np.empty((6, 6))
    rr = np.empty(9)
    rotation_of(y, rr)
    ext = np.empty(6)
    vel = np.empty(6)
    u = np.empty(6)
    reading = np.empty(nsens)
    sp = np.empty(6)
    istep = 0
    for s in range(n):
        for j in range(6):
            sp[j] = _quantise(setpoints[s, j], C[C_SPLSB], C[C_SPMAX])
        for _tick in range(nctrl):
            # ---- controller tick
            leg_state(y, P, base, plat, ext, vel)
            ptr = int(ks[K_PTR])
            for j in range(6):
                fb = _quantise(ext[j], C[C_FBLSB], C[C_FBMAX])
                vest = (fb - ks[K_PREVFB + j]) / dtc
                ks[K_PREVFB + j] = fb
                pl = (y[S_PA + j] * ap - y[S_PB + j] * ar) / ap
                hp = hpa * (ks[K_HP + j] + pl - ks[K_PLPREV + j])
                ks[K_HP + j] = hp
                ks[K_PLPREV + j] = pl
                cmd = kp * ((sp[j] - fb) - kv * vest) - kpl * hp / pnom
                if cmd > 1.0:
                    cmd = 1.0
                elif cmd < -1.0:
                    cmd = -1.0
                if not active:
                    cmd = 0.0
                cmd_buf[ptr, j] = cmd
            # the command applied now is the one computed `delay` ticks ago
            src = (ptr - delay) % nbuf
            for j in range(6):
                u[j] = cmd_buf[src, j]
            ks[K_PTR] = (ptr + 1) % nbuf
            # ---- integrate over the tick
            for _ in range(nsub):
                mass_inverse(rr, minv_body, minv)
                rk4_step(y, u, dt, P, base, plat, mounts, cab_minv, k1, k2, k3, k4, ytmp, dmean, minv, work)
                rotation_of(y, rr)
                sensor_readings(y, rr, dmean, P, spos, sdir, sphi, cpos, cdir, reading)
                for i in range(nsens):
                    x = reading[i] + sigma * noise[istep, i]
                    for q in range(nsec):
                        # transposed direct form II
                        yv = sos[q, 0] * x + zf[i, q, 0]
                        zf[i, q, 0] = sos[q, 1] * x - sos[q, 4] * yv + zf[i, q, 1]
                        zf[i, q, 1] = sos[q, 2] * x - sos[q, 5] * yv
                        x = yv
                    reading[i] = x
                istep += 1
        # ---- sample
        for i in range(nsens):
            cnt = math.floor(reading[i] / adc_lsb + 0.5)
            if cnt > adc_max - 1.0:
                cnt = adc_max - 1.0
            elif cnt < -adc_max:
                cnt = -adc_max
            out[s, i] = cnt * adc_lsb * unit_scale[i]
        leg_state(y, P, base, plat, ext, vel)
        for j in range(6):
            out[s, nsens + j] = _quantise(ext[j], C[C_FBLSB], C[C_FBMAX])
            out[s, nsens + 6 + j] = y[S_PA + j]
            out[s, nsens + 12 + j] = y[S_PB + j]
            out[s, nsens + 18 + j] = y[S_XV + j]
        out[s, nsens + 24] = y[S_PS]
