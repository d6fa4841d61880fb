"""The linear six-DOF cab model driven by the platform's motion (thesis ch. 5, eq. 5.12-5.18).

The thesis predicted the comfort inside the cab (Table 5.2) by driving its linear cab
model with the accelerations measured at the cab base. :class:`LinearCab` does the same
for any suspended payload of the simulator (:mod:`shakerlab.simulator.payloads`), in the
frequency domain, so that it applies to a measured platform record on the simulator or
on hardware alike:

* body DOF ``q`` (translation of the cab's centre of gravity, small rotations), platform
  DOF ``w`` (translation of the platform reference point, the corner of its L-shaped
  sensor device, and small rotations);
* mount ``i`` deflects by ``U_i w - T_i q`` in its principal axes P Q R (and rotations
  about them), ``T_i`` = the payload's ``mount_transform(i)``, ``U_i`` the same map for
  the mount's platform-side point; its dynamic stiffness is ``Z_i = K_i(w) + j w C_i``
  with the P stiffness of eq. 5.15 for an air spring with an auxiliary volume (the Zener
  element of the simulator has exactly this stiffness);
* ``(-w^2 M + sum T_i' Z_i T_i) q = (sum T_i' Z_i U_i) w`` (eq. 5.16 with ``C_w``,
  ``K_w`` for a platform that also rotates), and the cab floor reference point (the
  corner of the cab's L-shaped device) moves by ``q_t + q_r x r_f``.

Accelerometers read gravity: a platform or cab tilted by roll ``a`` and pitch ``b``
reads ``x = a_x - g b`` and ``y = a_y + g a`` (linearised). With ``gravity_tilt=True``
(default) :meth:`LinearCab.predict` removes this from the measured input before the
model and adds the cab's own tilt to its prediction, so that input and prediction are
what the two L-shaped devices read, like the thesis' and the simulator's records.

What the model leaves out, by construction: the mounts' end zones (travel limits), the
platform's flexibility, large-angle kinematics. Units: m/s^2, rad/s^2, Hz.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shakerlab.errors import SignalError
from shakerlab.kinematics import DOF_NAMES
from shakerlab.signals import Channel, TimeHistory
from shakerlab.units import STANDARD_GRAVITY

if TYPE_CHECKING:
    from shakerlab.simulator.payloads import SuspendedPayload

__all__ = ["DOF_NAMES", "LinearCab"]

DOF_UNITS: tuple[str, ...] = ("m/s^2", "m/s^2", "m/s^2", "rad/s^2", "rad/s^2", "rad/s^2")

ComplexArray = NDArray[np.complex128]
FloatArray = NDArray[np.float64]


def _skew(a: ArrayLike) -> FloatArray:
    x, y, z = (float(v) for v in np.asarray(a, dtype=np.float64))
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def _point_map(r: ArrayLike) -> FloatArray:
    """``(6, 6)``: rigid-body DOF at a reference point -> [translation at r; rotation]."""
    m = np.eye(6)
    m[:3, 3:] = -_skew(r)
    return m


def _tilt_matrix(g: float) -> FloatArray:
    """``G`` ``(6, 6)``: reading = true + ``G @ angles`` (x gets ``-g pitch``, y ``+g roll``)."""
    t = np.zeros((6, 6))
    t[0, 4] = -g
    t[1, 3] = g
    return t


class LinearCab:
    """Linear base-excited model of a suspended payload (module docstring).

    Args:
        payload: the simulator's suspended payload (mass, inertia, mounts, sensors).
        platform_reference: ``(3,)`` m, platform frame: where the input DOF are given
            (default: the origin, the corner of the rig's L-shaped device).
        floor_reference: ``(3,)`` m relative to the payload's centre of gravity: where
            the output DOF are given (default: the corner of the payload's L-shaped
            device, i.e. the position of its first sensor).
        gravity_tilt: model the accelerometers' reading of gravity on a tilted body.
    """

    def __init__(
        self,
        payload: SuspendedPayload,
        *,
        platform_reference: ArrayLike = (0.0, 0.0, 0.0),
        floor_reference: ArrayLike | None = None,
        gravity_tilt: bool = True,
    ) -> None:
        self.payload = payload
        self.platform_reference = np.asarray(platform_reference, dtype=np.float64).reshape(3)
        if floor_reference is None:
            if not payload.sensors:
                raise SignalError(f"payload {payload.name!r} has no sensors; give floor_reference")
            floor_reference = payload.sensors[0].position
        self.floor_reference = np.asarray(floor_reference, dtype=np.float64).reshape(3)
        self.gravity_tilt = bool(gravity_tilt)
        n = len(payload.mounts)
        self._t = np.array([payload.mount_transform(i) for i in range(n)])        # (n, 6, 6)
        self._u = np.empty_like(self._t)
        for i, mt in enumerate(payload.mounts):
            ax = mt.axes()
            rot = np.zeros((6, 6))
            rot[:3, :3] = ax
            rot[3:, 3:] = ax
            self._u[i] = rot @ _point_map(np.asarray(mt.position) - self.platform_reference)
        self._k = np.array([[mt.k_p, mt.k_q, mt.k_r, mt.kt_p, mt.kt_q, mt.kt_r]
                            for mt in payload.mounts], dtype=np.float64)           # (n, 6)
        self._c = np.array([payload.damping_coefficients(i) for i in range(n)])    # (n, 6)
        self._aux = [(mt.k_p, mt.k_p_high, mt.aux_D) for mt in payload.mounts]
        self._m = payload.mass_matrix()
        self._out = _point_map(self.floor_reference)

    # ----------------------------------------------------------------- frequency response
    def _dynamic_stiffness(self, f: FloatArray) -> ComplexArray:
        """``(n_f, n_mounts, 6)`` diagonal dynamic stiffness ``K_i(w) + j w C_i``."""
        s = 2j * np.pi * f[:, None, None]
        z = self._k[None].astype(np.complex128) + s * self._c[None]
        for i, (k_sa, k_s, d) in enumerate(self._aux):
            if k_s is not None and d is not None:
                sp = s[:, 0, 0]
                z[:, i, 0] += k_sa * (sp * d + 1.0) / (sp * d * k_sa / k_s + 1.0) - k_sa
        return z

    def frf(self, frequencies: ArrayLike) -> ComplexArray:
        """``(n_f, 6, 6)``: cab-floor DOF acceleration per platform DOF acceleration (true motion).

        ``H[k, o, i]`` is output DOF ``o`` per input DOF ``i`` at ``frequencies[k]`` Hz;
        at 0 Hz the cab follows the platform rigidly (static stiffness).
        """
        f = np.abs(np.asarray(frequencies, dtype=np.float64).reshape(-1))
        z = self._dynamic_stiffness(f)                                 # (n_f, n, 6)
        tz = np.einsum("npq,fnp->fnqp", self._t, z)                    # T_i^T diag(z)
        a = np.einsum("fnqp,npr->fqr", tz, self._t)
        b = np.einsum("fnqp,npr->fqr", tz, self._u)
        w2 = (2.0 * np.pi * f) ** 2
        a = a - w2[:, None, None] * self._m[None]
        hq = np.linalg.solve(a, b)
        return np.einsum("oq,fqi->foi", self._out, hq)

    def measured_frf(self, frequencies: ArrayLike) -> ComplexArray:
        """As :meth:`frf`, between the readings of the two L-shaped devices (gravity tilt
        included when ``gravity_tilt``); undefined (NaN) at 0 Hz when tilt is modelled."""
        f = np.abs(np.asarray(frequencies, dtype=np.float64).reshape(-1))
        h = self.frf(f)
        if not self.gravity_tilt:
            return h
        hm = np.full_like(h, np.nan)
        pos = f > 0
        # reading = (I - G / w^2) @ true acceleration, on the platform and on the cab alike
        w2 = (2.0 * np.pi * f[pos]) ** 2
        tilt = np.eye(6)[None] - _tilt_matrix(STANDARD_GRAVITY)[None] / w2[:, None, None]
        hm[pos] = tilt @ h[pos] @ np.linalg.inv(tilt)
        return hm

    def vertical_peak(self, band: tuple[float, float] = (0.5, 30.0)) -> tuple[float, float]:
        """``(Hz, gain)`` of the largest ``|H_zz|`` in ``band`` (refined to 1e-6 Hz)."""
        from scipy.optimize import minimize_scalar

        f = np.geomspace(band[0], band[1], 2001)
        a = np.abs(self.frf(f)[:, 2, 2])
        i = int(np.argmax(a))
        lo, hi = f[max(i - 1, 0)], f[min(i + 1, f.size - 1)]
        r = minimize_scalar(lambda x: -abs(self.frf([x])[0, 2, 2]), bounds=(lo, hi),
                            method="bounded", options={"xatol": 1e-6})
        return float(r.x), -float(r.fun)

    def mode_frequencies(self) -> FloatArray:
        """``(6,)`` Hz: undamped natural frequencies on the static (low-frequency) stiffness."""
        ev = np.linalg.eigvals(np.linalg.solve(self._m, self.payload.stiffness_matrix()))
        return np.sort(np.sqrt(np.abs(ev.real))) / (2.0 * np.pi)

    # ----------------------------------------------------------------- time domain
    def predict(self, inp: TimeHistory, *, band: tuple[float, float] = (0.2, 100.0)) -> TimeHistory:
        """Cab-floor DOF accelerations the linear model predicts for platform record ``inp``.

        ``inp`` holds ``x y z roll pitch yaw`` (m/s^2, rad/s^2) as the platform's
        accelerometers read them. The record is zero-padded to twice its length (no
        circular wrap), transformed, multiplied by the FRF line by line and transformed
        back; lines outside ``band`` Hz are set to zero (the mean and the drift the
        gravity-tilt correction cannot resolve at 0 Hz).

        Returns:
            A history with the same rate, length and DOF channel names.
        """
        missing = [d for d in DOF_NAMES if d not in inp.names]
        if missing:
            raise SignalError(f"platform record lacks DOF channels {missing} (has {list(inp.names)})")
        x = np.column_stack([inp.to_unit(u, [d]).column(d) for d, u in zip(DOF_NAMES, DOF_UNITS, strict=True)])
        n = x.shape[0]
        nfft = 1 << int(np.ceil(np.log2(2 * n)))
        spec = np.fft.rfft(x - x.mean(axis=0), nfft, axis=0)
        f = np.fft.rfftfreq(nfft, 1.0 / inp.sample_rate)
        keep = (f >= band[0]) & (f <= band[1])
        h = np.zeros((f.size, 6, 6), dtype=np.complex128)
        h[keep] = self.measured_frf(f[keep])
        y = np.fft.irfft(np.einsum("foi,fi->fo", h, spec), nfft, axis=0)[:n]
        chans = [Channel(d, u, "cab floor, linear model prediction") for d, u in zip(DOF_NAMES, DOF_UNITS, strict=True)]
        md = dict(inp.metadata)
        md["prediction"] = f"linear cab model of payload {self.payload.name}"
        return TimeHistory(y, inp.sample_rate, chans, metadata=md)
