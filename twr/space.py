"""The coordinates the TWR engine iterates in: rig channels or rigid-body DOFs.

* ``"sensor"`` space (classic TWR): drives are the leg extensions ``leg1..leg6`` (m),
  responses the rig's accelerometers (``x y1 y2 z1 z2 z3``, m/s^2).
* ``"dof"`` space: drives are platform poses ``x y z roll pitch yaw`` (m, rad) that
  the inverse kinematics turn into leg extensions before anything is played;
  responses are the rigid-body accelerations at the platform reference point
  (m/s^2, rad/s^2) through the sensor transform (:mod:`shakerlab.sensors`). The FRF
  in these coordinates is close to ``-(2 pi f)^2`` times the identity times the servo
  response, i.e. nearly diagonal.

Targets may be given in either set of channels; :func:`target_kind` decides by the
*full* set of names (``x`` is both a sensor and a DOF name).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from shakerlab.errors import ReplicationError
from shakerlab.kinematics import DOF_NAMES, DOF_UNITS, forward, home_lengths, inverse, jacobian
from shakerlab.sensors import DOF_ACCEL_UNITS, dof_matrix, sensor_matrix
from shakerlab.twr.frf import FRF
from shakerlab.units import STANDARD_GRAVITY

if TYPE_CHECKING:
    from shakerlab.rig import Rig

__all__ = ["SPACES", "Space", "target_kind"]

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]

SPACES: tuple[str, ...] = ("sensor", "dof")


def target_kind(rig: Rig, names: Sequence[str]) -> str:
    """``"sensor"`` when ``names`` are exactly the rig's response channels, ``"dof"`` when
    they are exactly ``x y z roll pitch yaw`` (any order).

    Raises:
        ReplicationError: naming what is missing or unknown against both sets.
    """
    got = set(names)
    sensors, dofs = set(rig.response_names), set(DOF_NAMES)
    if got == sensors:
        return "sensor"
    if got == dofs:
        return "dof"
    parts = []
    for label, ref in (("the rig's sensor channels", rig.response_names), ("the DOF channels", DOF_NAMES)):
        missing = [n for n in ref if n not in got]
        unknown = [n for n in names if n not in set(ref)]
        parts.append(f"{label} {list(ref)}: missing {missing}, unknown {unknown}")
    raise ReplicationError(
        f"target channels {list(names)} match neither " + "; nor ".join(parts)
    )


def _servo_bandwidth(rig: Rig) -> float:
    """Nominal servo-loop bandwidth, Hz: position gain x rated flow / piston area."""
    return rig.controller.position_gain * rig.valve.rated_flow / rig.cylinder.piston_area / (2 * np.pi)


@dataclass(frozen=True)
class Space:
    """Conversions between the rig's channels and the iteration coordinates."""

    rig: Rig
    kind: str

    def __post_init__(self) -> None:
        if self.kind not in SPACES:
            raise ReplicationError(f"space must be one of {SPACES}, not {self.kind!r}")

    # names -----------------------------------------------------------------
    @property
    def drive_names(self) -> tuple[str, ...]:
        return self.rig.drive_names if self.kind == "sensor" else DOF_NAMES

    @property
    def drive_units(self) -> tuple[str, ...]:
        return ("m",) * 6 if self.kind == "sensor" else DOF_UNITS

    @property
    def response_names(self) -> tuple[str, ...]:
        return self.rig.response_names if self.kind == "sensor" else DOF_NAMES

    @property
    def response_units(self) -> tuple[str, ...]:
        if self.kind == "sensor":
            return tuple(c.unit for c in self.rig.response_channels)
        return DOF_ACCEL_UNITS

    # conversions -----------------------------------------------------------
    def legs(self, drive: FloatArray) -> FloatArray:
        """Leg extensions ``(n, 6)`` m of a drive ``(n, 6)`` in this space."""
        d = np.asarray(drive, dtype=float)
        if self.kind == "sensor":
            return d
        return inverse(self.rig, d) - home_lengths(self.rig)

    def drive_from_legs(self, legs: FloatArray) -> FloatArray:
        """The drive in this space that gives leg extensions ``legs`` (forward kinematics)."""
        x = np.asarray(legs, dtype=float)
        if self.kind == "sensor":
            return x
        return forward(self.rig, x + home_lengths(self.rig))

    def responses(self, sensors: FloatArray) -> FloatArray:
        """Responses in this space from the rig's sensor readings ``(n, n_sensors)``."""
        s = np.asarray(sensors, dtype=float)
        if self.kind == "sensor":
            return s
        return s @ dof_matrix(self.rig).T

    def convert(self, data: FloatArray, source: str, destination: str) -> FloatArray:
        """Accelerations ``(n, k)`` from ``source`` to ``destination`` channels (sensor/dof)."""
        if source == destination:
            return np.asarray(data, dtype=float)
        if source == "sensor":
            return np.asarray(data, dtype=float) @ dof_matrix(self.rig).T
        return np.asarray(data, dtype=float) @ sensor_matrix(self.rig).T

    def from_legs(self, frf: FRF) -> FRF:
        """An FRF of the leg space (``leg1..leg6`` m -> the rig's sensors) in this space's coordinates.

        For the DOF space ``H_dof(f) = D H(f) J``: ``J`` the kinematic Jacobian at home
        (leg extension per unit pose), ``D`` the sensor-to-DOF transform. It is the
        small-signal map of the DOF drives around home, which is where the rig is
        identified. Coherences and variances are dropped (they do not map).

        Raises:
            ReplicationError: ``frf`` is not legs -> the rig's sensors.
        """
        if frf.input_names != self.rig.drive_names or frf.output_names != self.rig.response_names:
            raise ReplicationError(
                f"FRF inputs {list(frf.input_names)} / outputs {list(frf.output_names)} are not the "
                f"rig's legs {list(self.rig.drive_names)} / sensors {list(self.rig.response_names)}")
        if self.kind == "sensor":
            return frf
        h = np.einsum("ds,fsl,lp->fdp", dof_matrix(self.rig), frf.data, jacobian(self.rig, np.zeros(6)))
        return FRF(h, frf.frequencies, DOF_NAMES, DOF_NAMES, input_units=DOF_UNITS,
                   output_units=DOF_ACCEL_UNITS, metadata={**frf.metadata, "mapped_from": "leg space"})

    # prior model -------------------------------------------------------------
    def prior(self, frequencies: FloatArray) -> ComplexArray:
        """Nominal FRF from the rig file alone, ``(n_f, n_resp, n_drive)``.

        Legs follow their setpoints through a first-order servo lag at the nominal
        bandwidth; the platform moves rigidly (``J^-1`` at home); accelerometers see
        the pose's second derivative plus the tilted gravity. Used to shape the first
        identification excitation, never to replicate.
        """
        f = np.asarray(frequencies, dtype=float)
        w = 2 * np.pi * f
        servo = 1.0 / (1.0 + 1j * f / _servo_bandwidth(self.rig))
        s_mat = sensor_matrix(self.rig)
        dirs = np.array([c.direction for c in self.rig.response_channels])
        tilt = np.zeros((len(dirs), 6))
        tilt[:, 3] = STANDARD_GRAVITY * dirs[:, 1]
        tilt[:, 4] = -STANDARD_GRAVITY * dirs[:, 0]
        # sensors per unit pose: -w^2 S + tilt
        per_pose = -(w**2)[:, None, None] * s_mat[None] + tilt[None]
        if self.kind == "sensor":
            h = per_pose @ np.linalg.inv(jacobian(self.rig, np.zeros(6)))
        else:
            h = dof_matrix(self.rig)[None] @ per_pose
        return h * servo[:, None, None]
