"""The linear air-spring-with-auxiliary-volume mount (thesis ch. 4.3.1, eq. 4.23-4.26, 5.15).

Closed forms of the quarter-cab model used to design the cab-mount variants:

* :func:`mount_stiffness`: eq. 4.23 / 5.15, the complex axial stiffness
  ``k_p(s) = k_SA (sD + 1) / (sD k_SA/k_S + 1)`` (N/m), moving from ``k_SA`` at low
  frequency (the auxiliary volume takes part) to ``k_S`` at high frequency (the throttle
  cuts it off); ``D`` (s) sets the transition (``D = R_F V_20 / (kappa R T_0)``: flow
  resistance times auxiliary volume).
* :func:`quarter_cab_transmissibility`: eq. 4.24 with a parallel viscous damper ``c``
  (the rubber's damping; ch. 5.3 gives it a damping ratio of 0.03): ``y/x = (cs + k_p) /
  (m s^2 + cs + k_p)``.
* :func:`fixed_point`: eq. 4.26, the point B every undamped curve passes through,
  whatever ``D``: ``f_B = f_S sqrt(2 / (1 + Omega^2))``, ``A_B = (Omega^2 + 1) /
  (Omega^2 - 1)``, ``Omega^2 = k_S / k_SA``.
* :func:`auxiliary_stiffness`: ``k_SA`` of a 1M1A-1 with another auxiliary volume, from a
  rubber-plus-adiabatic-air split calibrated on the thesis' two printed stiffnesses.
* :func:`fit_mount`: the ``k_SA`` and ``D`` that put the transmissibility peak at a
  given frequency and gain (how the 2 l variant's parameters were found).

Units: N/m, N s/m, kg, s, Hz. Mass is the load of one mount (a quarter of the cab).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shakerlab.errors import EvaluationError

__all__ = [
    "CAB_MASS",
    "K_S",
    "K_SA_06",
    "D_06",
    "SPRING_VOLUME",
    "MountPeak",
    "auxiliary_stiffness",
    "fit_mount",
    "fixed_point",
    "mount_stiffness",
    "peak",
    "quarter_cab_transmissibility",
]

#: cab mass with the driver, kg (ch. 5)
CAB_MASS: float = 706.0
#: 1M1A-1 stiffness without auxiliary volume, loaded by a quarter of the cab, N/m (ch. 5.3)
K_S: float = 86e3
#: 1M1A-1 stiffness with the 0.6 l auxiliary volume, N/m (ch. 5.3)
K_SA_06: float = 27e3
#: the transition parameter of the 0.6 l mount, s (ch. 5.3)
D_06: float = 0.11
#: air volume of the 1M1A-1 itself at design height, m^3 (ch. 4.3.2: "approximately 0.2 liter")
SPRING_VOLUME: float = 0.2e-3
#: the 0.6 l auxiliary volume, m^3
AUX_VOLUME_06: float = 0.6e-3


def mount_stiffness(f_hz: ArrayLike, k_s: float, k_sa: float, d: float) -> NDArray[np.complex128]:
    """Eq. 5.15 at ``s = j 2 pi f``: complex axial stiffness ``(n_f,)``, N/m (positive restoring)."""
    s = 2j * np.pi * np.asarray(f_hz, dtype=np.float64)
    return np.asarray(k_sa * (s * d + 1.0) / (s * d * k_sa / k_s + 1.0), dtype=np.complex128)


def quarter_cab_transmissibility(
    f_hz: ArrayLike, mass: float, k_s: float, k_sa: float, d: float, c: float = 0.0
) -> NDArray[np.complex128]:
    """Base-motion transmissibility ``y/x`` of one mount under ``mass`` kg, eq. 4.24 plus a damper ``c``."""
    s = 2j * np.pi * np.asarray(f_hz, dtype=np.float64)
    kp = mount_stiffness(f_hz, k_s, k_sa, d)
    return (c * s + kp) / (mass * s * s + c * s + kp)


def fixed_point(mass: float, k_s: float, k_sa: float) -> tuple[float, float]:
    """Eq. 4.26: frequency (Hz) and amplification of point B (no parallel damper)."""
    if not k_s > k_sa > 0:
        raise EvaluationError(f"fixed point needs k_S > k_SA > 0, got {k_s} and {k_sa} N/m")
    omega2 = k_s / k_sa
    f_s = math.sqrt(k_s / mass) / (2.0 * math.pi)
    return f_s * math.sqrt(2.0 / (1.0 + omega2)), (omega2 + 1.0) / (omega2 - 1.0)


@dataclass(frozen=True)
class MountPeak:
    """Peak of a transmissibility magnitude: ``frequency`` Hz, ``gain`` (ratio)."""

    frequency: float
    gain: float


def peak(
    mass: float, k_s: float, k_sa: float, d: float, c: float = 0.0,
    band: tuple[float, float] = (0.3, 10.0),
) -> MountPeak:
    """The maximum of ``|quarter_cab_transmissibility|`` in ``band`` Hz (refined to 1e-9 Hz)."""
    from scipy.optimize import minimize_scalar

    f = np.geomspace(band[0], band[1], 4001)
    a = np.abs(quarter_cab_transmissibility(f, mass, k_s, k_sa, d, c))
    i = int(np.argmax(a))
    lo, hi = f[max(i - 1, 0)], f[min(i + 1, f.size - 1)]

    def neg(x: float) -> float:
        return -float(np.abs(quarter_cab_transmissibility(x, mass, k_s, k_sa, d, c)))

    r = minimize_scalar(neg, bounds=(lo, hi), method="bounded", options={"xatol": 1e-9})
    return MountPeak(float(r.x), -float(r.fun))


def auxiliary_stiffness(
    aux_volume: float,
    *,
    k_s: float = K_S,
    k_sa_ref: float = K_SA_06,
    aux_volume_ref: float = AUX_VOLUME_06,
    spring_volume: float = SPRING_VOLUME,
) -> float:
    """``k_SA`` (N/m) of the mount with an auxiliary volume of ``aux_volume`` m^3.

    The axial stiffness is the rubber's ``k_r`` plus the air column's, and the air
    column's scales with the inverse of the total air volume (eq. 4.11, ``k = p kappa
    A^2 / V``): ``k(V_a) = k_r + k_air V_s / (V_s + V_a)``. The two printed points
    (``k_S`` without and ``k_SA`` with 0.6 l) fix ``k_r`` and ``k_air``. The thesis'
    third number checks it: with 1 l it predicts 20.4 kN/m, i.e. 1.71 Hz for a quarter
    of the 706 kg cab, the value ch. 4.3.3 prints.
    """
    if aux_volume < 0:
        raise EvaluationError(f"auxiliary volume must be >= 0 m^3, got {aux_volume}")
    share_ref = spring_volume / (spring_volume + aux_volume_ref)
    k_air = (k_s - k_sa_ref) / (1.0 - share_ref)
    k_rubber = k_s - k_air
    return k_rubber + k_air * spring_volume / (spring_volume + aux_volume)


def fit_mount(
    peak_hz: float,
    peak_gain: float,
    *,
    mass: float = CAB_MASS / 4.0,
    k_s: float = K_S,
    damping_ratio: float = 0.03,
    damping_stiffness: str = "k_sa",
    initial: tuple[float, float] | None = None,
) -> tuple[float, float]:
    """``(k_SA N/m, D s)`` giving a quarter-cab transmissibility peak of ``peak_gain`` at ``peak_hz``.

    Solves the two equations ``peak(k_SA, D) = (peak_hz, peak_gain)`` with Newton's
    method (scipy ``fsolve``) on the closed form of :func:`quarter_cab_transmissibility`.
    The parallel damper is ``c = 2 damping_ratio sqrt(k m)``, with ``k = k_SA``
    (``damping_stiffness="k_sa"``) or ``k_S`` (``"k_s"``), as the cab model defines the
    mount's damping ratio.

    Raises:
        EvaluationError: no solution (the target is not reachable with this ``k_S``).
    """
    from scipy.optimize import fsolve

    if damping_stiffness not in ("k_sa", "k_s"):
        raise EvaluationError(f"damping_stiffness must be 'k_sa' or 'k_s', got {damping_stiffness!r}")

    def damper(k_sa: float) -> float:
        k = k_sa if damping_stiffness == "k_sa" else k_s
        return 2.0 * damping_ratio * math.sqrt(max(k, 1.0) * mass)

    # start from the fixed point: the k_SA whose point B sits at the target gain
    if initial is None:
        omega2 = (peak_gain + 1.0) / (peak_gain - 1.0) if peak_gain > 1.0 else 4.0
        initial = (k_s / omega2, 0.15)
    scale = np.array([1e3, 1.0])

    def residual(p: NDArray[np.float64]) -> list[float]:
        k_sa, d = p * scale
        if k_sa <= 0 or d <= 0 or k_sa >= k_s:
            return [1e3, 1e3]
        pk = peak(mass, k_s, k_sa, d, damper(k_sa))
        return [pk.frequency / peak_hz - 1.0, pk.gain / peak_gain - 1.0]

    sol, _, ok, msg = fsolve(residual, np.array(initial) / scale, full_output=True, xtol=1e-12)
    res = residual(sol)
    if ok != 1 or max(abs(r) for r in res) > 1e-6:
        raise EvaluationError(
            f"no mount reaches a peak of {peak_gain} at {peak_hz} Hz with k_S = {k_s} N/m: {msg}"
        )
    k_sa, d = (sol * scale).tolist()
    return float(k_sa), float(d)
