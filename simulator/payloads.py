"""Payloads the simulated rig can carry: the rig file's rigid mass, or a suspended body.

A *rigid* payload is bolted to the platform and simply adds its mass, centre of gravity
and inertia to the platform's rigid body (``payload=None`` takes it from the rig file).

A *suspended* payload is a rigid body on resilient mounts, modelled as the thesis'
linear six-DOF cab model (Deprez 2009, ch. 5.1, eq. 5.1-5.12): small displacements
``q = [x, y, z, alpha, beta, gamma]`` of the body's centre of gravity from its static
equilibrium, mounts as massless springs and dampers along their principal axes P, Q, R
(eq. 5.3) with torsional springs and dampers about the same axes (eq. 5.4-5.5). The
P-axis spring of an air spring with an auxiliary volume is the first-order model of
eq. 4.23 / 5.15,

    k_p(s) = k_SA (s D + 1) / (s D k_SA / k_S + 1),

realised as a Zener (standard linear solid) element: a spring ``k_SA`` in parallel with a
spring ``k_S - k_SA`` in series with a damper ``c = D k_SA (k_S - k_SA) / k_S``; its
damper deflection is one extra state per mount. The mount's platform side moves with the
simulated platform (full kinematics); the mount forces act back on the platform.

Mount properties are a small dataclass (:class:`Mount`) so that variants (rubber mounts,
a larger auxiliary volume, travel-limited air springs with progressive end zones) are a
few lines: build a :class:`SuspendedPayload` and :func:`register_payload` a factory for it.

Registered payloads (:data:`PAYLOADS`):

* ``"rigid"``: the rig file's ``[payload]`` (same as ``None``).
* ``"cab-air-springs"``: the thesis' harvester cab (706 kg with driver, I = 380 / 305 /
  350 kg m^2, centre of gravity 0.78 m above the cab floor) on four vertical Firestone
  1M1A-1 air springs with 0.6 l auxiliary volumes (k_S = 86 kN/m, k_SA = 27 kN/m, D =
  0.11 s, k_q = k_r = 29 kN/m, k_p^t = 230 N m/rad, k_q^t = k_r^t = 5 N m/rad, damping
  ratio 0.03; thesis ch. 5.3). Mount positions (assumed, the thesis gives none): the
  corners of a 1.10 m (x) by 0.90 m (y) rectangle centred under the cab's centre of
  gravity, i.e. at (+-0.55, +-0.45) m from the platform centre; the air springs' design
  height (75 mm, thesis ch. 4.3) puts the cab floor 0.075 m above the platform top, so
  the cab's centre of gravity is at z = 0.855 m in the platform frame and the mounts act
  in the cab-floor plane, at (+-0.55, +-0.45, 0.075) m, 0.78 m below it. Cab-floor accelerometers ``cab_x
  cab_y1 cab_y2 cab_z1 cab_z2 cab_z3`` form an L-shape like the platform's (thesis ch.
  3.2.1) with its corner on the cab floor under the centre of gravity and the arms L1,
  L2 of the rig file along +x and +y.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from shakerlab.errors import RigFileError
from shakerlab.units import STANDARD_GRAVITY

if TYPE_CHECKING:
    from shakerlab.rig import Rig

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Mount:
    """One resilient mount between the platform and a suspended body.

    Attributes:
        position: ``(3,)`` m, platform frame: the point where the mount acts (platform side
            and body side coincide at static equilibrium).
        axis: ``(3,)`` principal P axis (the air spring's axis of symmetry), platform frame;
            Q and R are completed perpendicular to it.
        k_p, k_q, k_r: N/m, static stiffness along P, Q, R (for an air spring with an
            auxiliary volume ``k_p`` is the low-frequency ``k_SA``).
        kt_p, kt_q, kt_r: N m/rad, torsional stiffness about P, Q, R (eq. 5.4-5.5).
        damping_ratio: fraction of critical damping of each spring with its share of the
            body's mass / inertia (``c = 2 zeta sqrt(k m / n_mounts)``).
        k_p_high: N/m, high-frequency P stiffness ``k_S`` of eq. 4.23 (None: no
            auxiliary-volume element).
        aux_D: s, the time constant ``D`` of eq. 4.23 (with ``k_p_high``).
        travel: m, free travel +- along P from the design height before the end zones
            (None: unlimited).
        end_stiffness: N/m, stiffness added in the end zones beyond ``travel``.
        end_zone: m, length over which the end-zone stiffness doubles (progressive
            ``k_end e (1 + (e / end_zone)^2)`` for an excursion ``e`` beyond ``travel``).
    """

    position: tuple[float, float, float]
    axis: tuple[float, float, float]
    k_p: float
    k_q: float
    k_r: float
    kt_p: float = 0.0
    kt_q: float = 0.0
    kt_r: float = 0.0
    damping_ratio: float = 0.0
    k_p_high: float | None = None
    aux_D: float | None = None
    travel: float | None = None
    end_stiffness: float = 0.0
    end_zone: float = 0.01

    def axes(self) -> FloatArray:
        """``(3, 3)`` rows P, Q, R: orthonormal, P along ``axis``."""
        p = np.asarray(self.axis, dtype=float)
        p = p / np.linalg.norm(p)
        ref = np.array([1.0, 0.0, 0.0]) if abs(p[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        q = ref - p * (ref @ p)
        q /= np.linalg.norm(q)
        r = np.cross(p, q)
        return np.vstack([p, q, r])


@dataclass(frozen=True)
class BodySensor:
    """An accelerometer on a suspended body: position ``(3,)`` m relative to the body's
    centre of gravity (platform-frame axes), unit sensing direction ``(3,)``."""

    name: str
    position: tuple[float, float, float]
    direction: tuple[float, float, float]
    description: str = ""


@dataclass(frozen=True)
class SuspendedPayload:
    """A rigid body on resilient mounts (thesis ch. 5 linear six-DOF model).

    Attributes:
        name: registry name.
        mass: kg.
        inertia: ``(3, 3)`` kg m^2 about the centre of gravity.
        cog: ``(3,)`` m, centre of gravity in the platform frame at static equilibrium.
        mounts: the resilient supports.
        sensors: accelerometers on the body (extra response channels, m/s^2).
        platform_mass: kg of fixtures bolted to the platform with it (0: none).
        description: free text.
    """

    name: str
    mass: float
    inertia: FloatArray
    cog: FloatArray
    mounts: tuple[Mount, ...]
    sensors: tuple[BodySensor, ...]
    description: str = ""
    platform_mass: float = 0.0
    extra: dict[str, float] = field(default_factory=dict)

    # --------------------------------------------------------------- linear model
    def mass_matrix(self) -> FloatArray:
        """``M_q`` of eq. 5.12, ``(6, 6)``."""
        m = np.zeros((6, 6))
        m[:3, :3] = np.eye(3) * self.mass
        m[3:, 3:] = self.inertia
        return m

    def mount_arms(self) -> FloatArray:
        """``(n, 3)`` m: each mount's point relative to the centre of gravity (a_x, a_y, a_z)."""
        return np.array([np.asarray(mt.position) - self.cog for mt in self.mounts])

    def _mount_map(self, i: int) -> FloatArray:
        """``T_i`` ``(6, 6)``: body DOF -> [translation at the mount; rotation] (small angles)."""
        a = self.mount_arms()[i]
        t = np.zeros((6, 6))
        t[:3, :3] = np.eye(3)
        # q_r x a = -[a]x q_r
        t[:3, 3:] = -np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
        t[3:, 3:] = np.eye(3)
        return t

    def mount_matrices(self, i: int, *, k_p: float | None = None) -> tuple[FloatArray, FloatArray]:
        """Stiffness and damping ``(6, 6)`` of mount ``i`` in mount-local [P Q R, tP tQ tR]
        coordinates (``k_p`` overrides the P stiffness, e.g. with ``k_S``)."""
        mt = self.mounts[i]
        n = len(self.mounts)
        kp = mt.k_p if k_p is None else k_p
        k = np.array([kp, mt.k_q, mt.k_r, mt.kt_p, mt.kt_q, mt.kt_r])
        return np.diag(k), np.diag(self.damping_coefficients(i, n))

    def damping_coefficients(self, i: int, n: int | None = None) -> FloatArray:
        """``(6,)`` N s/m and N m s/rad of mount ``i``: ``2 zeta sqrt(k m_share)`` along
        P, Q, R with ``m_share = mass / n`` and about P, Q, R with the inertia about that
        axis over ``n``."""
        mt = self.mounts[i]
        n = len(self.mounts) if n is None else n
        ax = mt.axes()
        z = mt.damping_ratio
        m_share = self.mass / n
        c = np.empty(6)
        for j, k in enumerate((mt.k_p, mt.k_q, mt.k_r)):
            c[j] = 2.0 * z * math.sqrt(max(k, 0.0) * m_share)
        for j, k in enumerate((mt.kt_p, mt.kt_q, mt.kt_r)):
            inertia = float(ax[j] @ self.inertia @ ax[j]) / n
            c[3 + j] = 2.0 * z * math.sqrt(max(k, 0.0) * inertia)
        return c

    def mount_transform(self, i: int) -> FloatArray:
        """``(6, 6)``: body DOF -> mount-local [P Q R displacement, tP tQ tR rotation]."""
        ax = self.mounts[i].axes()
        rot = np.zeros((6, 6))
        rot[:3, :3] = ax
        rot[3:, 3:] = ax
        return rot @ self._mount_map(i)

    def stiffness_matrix(self, *, high: bool = False) -> FloatArray:
        """``K_q`` of eq. 5.12 with the P stiffness at ``k_SA`` (static) or ``k_S`` (``high``)."""
        k = np.zeros((6, 6))
        for i, mt in enumerate(self.mounts):
            kp = mt.k_p_high if (high and mt.k_p_high is not None) else mt.k_p
            t = self.mount_transform(i)
            km, _ = self.mount_matrices(i, k_p=kp)
            k += t.T @ km @ t
        return k

    def damping_matrix(self) -> FloatArray:
        """``C_q`` of eq. 5.12 (viscous part; the auxiliary-volume damping is in the Zener element)."""
        c = np.zeros((6, 6))
        for i in range(len(self.mounts)):
            t = self.mount_transform(i)
            _, cm = self.mount_matrices(i)
            c += t.T @ cm @ t
        return c

    def zener(self, i: int) -> tuple[float, float]:
        """``(k1, c1)`` of mount ``i``'s series spring-damper branch (0, 0 without one)."""
        mt = self.mounts[i]
        if mt.k_p_high is None or mt.aux_D is None:
            return 0.0, 0.0
        k1 = mt.k_p_high - mt.k_p
        return k1, mt.aux_D * mt.k_p * k1 / mt.k_p_high

    def static_deflection(self) -> FloatArray:
        """``(6,)`` sag of the body under gravity on the static stiffness (m, rad)."""
        w = np.array([0.0, 0.0, -self.mass * STANDARD_GRAVITY, 0.0, 0.0, 0.0])
        return np.linalg.solve(self.stiffness_matrix(), w)

    def preloads(self) -> FloatArray:
        """``(n, 6)`` static mount loads on the body in the platform frame [force; torque]
        that carry its weight (elastic load sharing on the static stiffness)."""
        q = self.static_deflection()
        out = np.zeros((len(self.mounts), 6))
        for i in range(len(self.mounts)):
            t = self.mount_transform(i)
            km, _ = self.mount_matrices(i)
            local = -km @ (t @ q)
            ax = self.mounts[i].axes()
            out[i, :3] = ax.T @ local[:3]
            out[i, 3:] = ax.T @ local[3:]
        return out

    def validate(self) -> None:
        """Raise :class:`RigFileError` naming the payload and the bad property."""
        where = f"payload {self.name!r}"
        if not (self.mass > 0 and math.isfinite(self.mass)):
            raise RigFileError(f"{where}: mass must be > 0 kg")
        if np.any(np.linalg.eigvalsh(self.inertia) <= 0):
            raise RigFileError(f"{where}: inertia must be positive definite")
        if not self.mounts:
            raise RigFileError(f"{where}: needs at least one mount")
        for i, mt in enumerate(self.mounts):
            vals = [mt.k_p, mt.k_q, mt.k_r, mt.kt_p, mt.kt_q, mt.kt_r, mt.damping_ratio, mt.end_stiffness]
            if any((not math.isfinite(v)) or v < 0 for v in vals):
                raise RigFileError(f"{where}: mount {i + 1}: stiffness and damping must be finite and >= 0")
            if (mt.k_p_high is None) != (mt.aux_D is None):
                raise RigFileError(f"{where}: mount {i + 1}: k_p_high and aux_D go together")
            if mt.k_p_high is not None and (mt.k_p_high <= mt.k_p or mt.aux_D is None or mt.aux_D <= 0):
                raise RigFileError(f"{where}: mount {i + 1}: needs k_p_high > k_p and aux_D > 0")
            if mt.travel is not None and mt.travel <= 0:
                raise RigFileError(f"{where}: mount {i + 1}: travel must be > 0 m")
            if mt.end_zone <= 0:
                raise RigFileError(f"{where}: mount {i + 1}: end_zone must be > 0 m")
        if np.any(np.linalg.eigvalsh(self.stiffness_matrix()) <= 0):
            raise RigFileError(f"{where}: the mounts do not support all six degrees of freedom")


#: a factory builds a payload for a rig (so that it can use the rig's sensor arms etc.)
PayloadFactory = Callable[["Rig"], SuspendedPayload]

#: registered suspended payloads: name -> factory
PAYLOADS: dict[str, PayloadFactory] = {}


def register_payload(name: str, factory: PayloadFactory, *, replace: bool = False) -> None:
    """Register ``factory`` under ``name`` (``replace`` to overwrite an existing one)."""
    if not name or name in ("rigid",):
        raise ValueError(f"payload name {name!r} is reserved")
    if name in PAYLOADS and not replace:
        raise ValueError(f"payload {name!r} is already registered")
    PAYLOADS[name] = factory


def payload_names() -> tuple[str, ...]:
    """All names :func:`build_payload` accepts."""
    return ("rigid", *PAYLOADS)


def build_payload(rig: Rig, name: str | None) -> SuspendedPayload | None:
    """The suspended payload called ``name`` for ``rig`` (None for the rigid payload)."""
    if name is None or name == "rigid":
        return None
    try:
        factory = PAYLOADS[name]
    except KeyError:
        raise RigFileError(f"unknown payload {name!r} (known: {', '.join(payload_names())})") from None
    payload = factory(rig)
    payload.validate()
    return payload


def l_shape_sensors(prefix: str, corner: FloatArray, l1: float, l2: float, where: str) -> tuple[BodySensor, ...]:
    """The six-accelerometer L-shape of thesis ch. 3.2.1 (x, y1, z1 at the corner; y2, z2
    at ``l1`` along x; z3 at ``l2`` along y), positions relative to the body's cog."""
    c = np.asarray(corner, dtype=float)
    ex, ey = np.array([l1, 0.0, 0.0]), np.array([0.0, l2, 0.0])
    rows = [
        ("x", c, (1.0, 0.0, 0.0), "longitudinal, at the corner"),
        ("y1", c, (0.0, 1.0, 0.0), "lateral, at the corner"),
        ("y2", c + ex, (0.0, 1.0, 0.0), "lateral, at the end of the x arm (L1)"),
        ("z1", c, (0.0, 0.0, 1.0), "vertical, at the corner"),
        ("z2", c + ex, (0.0, 0.0, 1.0), "vertical, at the end of the x arm (L1)"),
        ("z3", c + ey, (0.0, 0.0, 1.0), "vertical, at the end of the y arm (L2)"),
    ]
    return tuple(BodySensor(f"{prefix}{n}", (float(p[0]), float(p[1]), float(p[2])), d, f"{where}, {desc}")
                 for n, p, d, desc in rows)


# --------------------------------------------------------------------------- the thesis cab
CAB_MASS = 706.0                                    # kg (thesis ch. 5) with the driver
CAB_INERTIA = (380.0, 305.0, 350.0)                 # kg m^2 about x, y, z (thesis ch. 5)
CAB_COG_ABOVE_FLOOR = 0.78                          # m (thesis ch. 5)
AIR_SPRING_HEIGHT = 0.075                           # m design height of the 1M1A-1 (thesis ch. 4.3)
CAB_MOUNT_HALF_SPAN = (0.55, 0.45)                  # m (assumed) mounts at (+-0.55, +-0.45)
AIR_SPRING_KS = 86e3                                # N/m k_S (thesis ch. 5.3)
AIR_SPRING_KSA = 27e3                               # N/m k_SA with the 0.6 l volume (thesis ch. 5.3)
AIR_SPRING_D = 0.11                                 # s, D of eq. 4.23 (thesis ch. 5.3)
AIR_SPRING_KQR = 29e3                               # N/m k_q = k_r (thesis ch. 5.3)
AIR_SPRING_KT = (230.0, 5.0, 5.0)                   # N m/rad k_p^t, k_q^t, k_r^t (thesis ch. 5.3)
AIR_SPRING_ZETA = 0.03                              # damping ratio (thesis ch. 5.3)


def cab_on_mounts(
    rig: Rig,
    name: str,
    mount: Callable[[tuple[float, float, float]], Mount],
    *,
    half_span: tuple[float, float] = CAB_MOUNT_HALF_SPAN,
    mount_height: float = AIR_SPRING_HEIGHT,
    description: str = "",
) -> SuspendedPayload:
    """The thesis cab on four mounts made by ``mount(position)`` at the corners of a
    ``2 half_span`` rectangle; the cab floor is ``mount_height`` above the platform top."""
    ax, ay = half_span
    positions = [(sx * ax, sy * ay, mount_height) for sx in (1.0, -1.0) for sy in (1.0, -1.0)]
    cog = np.array([0.0, 0.0, mount_height + CAB_COG_ABOVE_FLOOR])
    corner = np.array([0.0, 0.0, -CAB_COG_ABOVE_FLOOR])
    sensors = l_shape_sensors("cab_", corner, rig.sensors.L1, rig.sensors.L2, "cab floor")
    return SuspendedPayload(
        name=name, mass=CAB_MASS, inertia=np.diag(CAB_INERTIA), cog=cog,
        mounts=tuple(mount(p) for p in positions), sensors=sensors, description=description,
    )


def air_spring_1m1a(position: tuple[float, float, float]) -> Mount:
    """A vertical Firestone 1M1A-1 air spring with the 0.6 l auxiliary volume (thesis ch. 5.3)."""
    return Mount(
        position=position, axis=(0.0, 0.0, 1.0),
        k_p=AIR_SPRING_KSA, k_q=AIR_SPRING_KQR, k_r=AIR_SPRING_KQR,
        kt_p=AIR_SPRING_KT[0], kt_q=AIR_SPRING_KT[1], kt_r=AIR_SPRING_KT[2],
        damping_ratio=AIR_SPRING_ZETA, k_p_high=AIR_SPRING_KS, aux_D=AIR_SPRING_D,
    )


def _cab_air_springs(rig: Rig) -> SuspendedPayload:
    return cab_on_mounts(
        rig, "cab-air-springs", air_spring_1m1a,
        description="thesis ch. 5.3 cab (706 kg) on four vertical Firestone 1M1A-1 air springs, 0.6 l auxiliary volumes",
    )


register_payload("cab-air-springs", _cab_air_springs)


# --------------------------------------------------------------------------- evaluation variants
# For `shakerlab evaluate`: the thesis' other cab mounts, same cab and mount
# positions. The 2 l parameters come from shakerlab.evaluation.airspring.fit_mount (see there).
AIR_SPRING_KSA_2L = 15.30e3                         # N/m k_SA with a 2 l volume (fitted, see below)
AIR_SPRING_D_2L = 0.1964                            # s, D with a 2 l volume (fitted)
AIR_SPRING_TRAVEL = 0.012                           # m free travel +- before the end zones (assumed)
AIR_SPRING_END_ZONE = 0.008                         # m end zones 12-20 mm: 40 mm operating region (ch. 7.2)
AIR_SPRING_END_STIFFNESS = 20e3                     # N/m (assumed) end-zone stiffness scale, see below
RUBBER_K_AXIAL = 5.0e6                              # N/m (assumed) compression stiffness of one block
RUBBER_SHEAR_RATIO = 5.0                            # (assumed) compression / shear stiffness
RUBBER_ZETA = 0.10                                  # (assumed) filled rubber, loss factor ~0.2
RUBBER_FOCUS = (1.5, 2.0)                           # m above the floor: front, rear centreline crossings (ch. 3.3.2)


def air_spring_1m1a_2l(position: tuple[float, float, float]) -> Mount:
    """The 1M1A-1 with a 2 l auxiliary volume: thesis ch. 5.3 peak 1.93 Hz / 1.4.

    The thesis gives only the peak. ``k_SA`` and ``D`` solve ``peak(k_SA, D) = (1.93 Hz,
    1.4)`` for a quarter of the cab on eq. 4.24 with this mount's damper (damping ratio
    0.03 on ``k_SA``), by Newton's method
    (:func:`shakerlab.evaluation.airspring.fit_mount`; the same fit returns 26.6 kN/m and
    0.112 s for the printed 0.6 l peak, against the printed 27 kN/m and 0.11 s). A
    rubber-plus-air split of the stiffness, ``k_r + k_air V_s / (V_s + V_a)`` with the
    spring's own 0.2 l (ch. 4.3.2) calibrated on 86 and 27 kN/m, predicts 14.5 kN/m for
    2 l (and 1.71 Hz for 1 l, as ch. 4.3.3 prints), 5 % below the fit. ``D = R_F V_2 /
    (kappa R T_0)``: 0.196 s with 2 l means a throttle of about half the 0.6 l one's
    resistance.
    """
    return replace(air_spring_1m1a(position), k_p=AIR_SPRING_KSA_2L, aux_D=AIR_SPRING_D_2L)


def air_spring_1m1a_travel(position: tuple[float, float, float]) -> Mount:
    """The 0.6 l 1M1A-1 with its limited travel (thesis ch. 4.3.3, 7.2): a 40 mm operating
    region, +-12 mm free about the design height and progressive end zones from 12 to
    20 mm (at 20 mm the added tangent stiffness is 4 x 20 kN/m, three times k_S; it keeps
    growing beyond, as the bump stop and the fully stretched bellows do).

    The end-zone stiffness is an assumption, judged by the thesis' Table 7.2 against its
    Table 5.2: the prototype still attenuated every condition (77, 18 and 30 % vertical
    VDV for IX, XIV, XVIII), and fell far short of the linear model for the transport
    conditions only. With 20 kN/m the simulated cab (prescribed platform motion) gives
    45, 35 and 28 % against 52, 63 and 53 % linear; ten times stiffer end zones make
    the cab amplify in every condition, which the thesis did not see."""
    return replace(air_spring_1m1a(position), travel=AIR_SPRING_TRAVEL,
                   end_zone=AIR_SPRING_END_ZONE, end_stiffness=AIR_SPRING_END_STIFFNESS)


def rubber_mount(position: tuple[float, float, float]) -> Mount:
    """A conventional rubber cab mount (thesis ch. 3.3.2): a stiff, lightly damped block
    inclined so that the centrelines of the front pair meet 1.5 m and those of the rear
    pair 2 m above the cab floor, on the vertical through the centre of gravity.

    The thesis measured the mounts' FRF up to 20 Hz only: amplification everywhere below
    20 Hz, "the main amplification ... from 5 Hz onwards", and a magnitude that rises
    with frequency, which "explains why higher speeds lead to higher amplification"
    (Tables 3.3 / 3.2: x1.39, x1.45, x1.55 vertical VDV at 6, 11 and 28 km/h; at 28 km/h
    the lugs excite 29 and 39 Hz). So the vertical bounce sits above 20 Hz: with the
    assumed block (5 MN/m axial, a fifth of it in shear, damping ratio 0.1) the cab
    bounces at 25 Hz (|T| 1.04 at 5 Hz, 1.5 at 15 Hz, 2.5 at 20 Hz, 5 at resonance, 1
    again near 36 Hz) and rocks at 10-12 Hz."""
    x, y, z = position
    h = RUBBER_FOCUS[0] if x > 0 else RUBBER_FOCUS[1]
    axis = np.array([-x, -y, h])
    axis = axis / np.linalg.norm(axis)
    k_s = RUBBER_K_AXIAL / RUBBER_SHEAR_RATIO
    return Mount(position=position, axis=(float(axis[0]), float(axis[1]), float(axis[2])),
                 k_p=RUBBER_K_AXIAL, k_q=k_s, k_r=k_s, damping_ratio=RUBBER_ZETA)


def _cab_variant(name: str, mount: Callable[[tuple[float, float, float]], Mount], description: str) -> PayloadFactory:
    def factory(rig: Rig) -> SuspendedPayload:
        return cab_on_mounts(rig, name, mount, description=description)

    factory.__doc__ = description
    return factory


register_payload("cab-air-springs-2l", _cab_variant(
    "cab-air-springs-2l", air_spring_1m1a_2l,
    "thesis ch. 5.3 cab on four vertical 1M1A-1 air springs with 2 l auxiliary volumes (peak 1.93 Hz / 1.4)"))
register_payload("cab-air-springs-travel", _cab_variant(
    "cab-air-springs-travel", air_spring_1m1a_travel,
    "the 0.6 l air-spring cab with the springs' 40 mm operating region and stiffening end zones (ch. 7.2)"))
register_payload("cab-rubber-mounts", _cab_variant(
    "cab-rubber-mounts", rubber_mount,
    "the harvester's original cab on four inclined rubber mounts (ch. 3.3.2; amplify below 20 Hz)"))
