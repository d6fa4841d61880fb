"""Checks of a drive against a rig, before anything is played.

One place for the rules every backend, the TWR engine and ``shakerlab check-drive``
apply: the drive's channels are the rig's drive channels, its rate is the rig's, its
unit is m (leg extension from mid-stroke), it is non-empty and finite, and every leg
stays within the envelope (stroke, velocity, acceleration).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from shakerlab.errors import EnvelopeError, SignalError
from shakerlab.kinematics import WorkspaceReport, check_extensions

if TYPE_CHECKING:
    from shakerlab.rig import Rig
    from shakerlab.signals import TimeHistory


class DriveMismatchError(SignalError):
    """A drive's channels, rate or units do not fit the rig."""


def drive_setpoints(rig: Rig, drive: TimeHistory) -> NDArray[np.float64]:
    """The drive's ``(n, 6)`` setpoints in the rig's drive-channel order, after the header checks.

    Raises:
        DriveMismatchError: channels, rate, units or an empty drive.
    """
    names = rig.drive_names
    missing = [n for n in names if n not in drive.names]
    extra = [n for n in drive.names if n not in names]
    if missing or extra:
        raise DriveMismatchError(
            f"drive channels {list(drive.names)} do not match the rig's {list(names)}"
            + (f" (missing {missing})" if missing else "") + (f" (unknown {extra})" if extra else "")
        )
    if abs(drive.sample_rate - rig.sample_rate) > 1e-9 * rig.sample_rate:
        raise DriveMismatchError(f"drive sample rate {drive.sample_rate:g} Hz is not the rig's {rig.sample_rate:g} Hz")
    for n, u in zip(drive.names, drive.units, strict=True):
        if u not in ("m", ""):
            raise DriveMismatchError(f"drive channel {n!r} is in {u!r}; drives are leg extensions in 'm'")
    if drive.n_samples == 0:
        raise DriveMismatchError("drive is empty")
    return np.column_stack([drive.column(n) for n in names]).astype(float)


def envelope_report(rig: Rig, setpoints: NDArray[np.float64], *, margin: float = 1.0) -> WorkspaceReport:
    """Stroke, velocity and acceleration excess of ``(n, 6)`` setpoints (m from mid-stroke).

    ``margin`` (0, 1] scales the velocity and acceleration limits (the supervisor's
    ``envelope_margin``); the stroke limit is the rig file's.
    """
    if setpoints.ndim != 2 or setpoints.shape[1] != 6:
        raise EnvelopeError(f"setpoints must have shape (n, 6), got {setpoints.shape}")
    if not np.all(np.isfinite(setpoints)):
        k = int(np.argwhere(~np.isfinite(setpoints))[0][0])
        raise EnvelopeError(f"setpoints contain NaN or inf (first at sample {k})")
    env = rig.envelope
    return check_extensions(setpoints, rig.sample_rate, half_stroke=env.half_stroke,
                            max_velocity=margin * np.asarray(env.max_velocity),
                            max_acceleration=margin * env.max_acceleration)


def check_envelope(rig: Rig, setpoints: NDArray[np.float64], *, what: str = "drive",
                   margin: float = 1.0) -> None:
    """Refuse ``(n, 6)`` setpoints that leave the envelope, in one message naming ``what``.

    Raises:
        EnvelopeError: ``"<what> leaves the rig envelope: leg 3 stroke limit exceeded by ..."``
            (each violated limit: which leg, when, by how much), or ``"<what>: ..."`` for a
            wrong shape, NaN or inf.
    """
    try:
        report = envelope_report(rig, np.asarray(setpoints, dtype=float), margin=margin)
    except EnvelopeError as exc:
        raise EnvelopeError(f"{what}: {exc}") from None
    report.raise_if_violated(what)


def playable_setpoints(rig: Rig, drive: TimeHistory, *, margin: float = 1.0) -> NDArray[np.float64]:
    """The drive's ``(n, 6)`` setpoints once it fits the rig and stays in the envelope from
    rest at home (as a stream plays it): what every rig interface checks before it moves
    (``margin`` as in :func:`check_envelope`).

    Raises:
        DriveMismatchError: channels, rate, units or an empty drive.
        EnvelopeError: NaN or inf, or a leg leaves the envelope.
    """
    setpoints = drive_setpoints(rig, drive)
    check_envelope(rig, np.vstack([np.zeros((1, 6)), setpoints]), what="drive (from rest at home)",
                   margin=margin)
    return setpoints


@dataclass(frozen=True)
class DriveCheck:
    setpoints: NDArray[np.float64]      #: (n, 6) m
    report: WorkspaceReport

    @property
    def ok(self) -> bool:
        return self.report.ok

    def peaks(self) -> dict[str, list[float]]:
        """Per-leg peak |extension| (m), |velocity| (m/s), |acceleration| (m/s^2)."""
        fs = self.report.sample_rate
        sp = self.setpoints
        vel = np.gradient(sp, 1 / fs, axis=0) if len(sp) > 1 else np.zeros_like(sp)
        acc = np.gradient(vel, 1 / fs, axis=0) if len(sp) > 2 else np.zeros_like(sp)
        return {"extension": np.abs(sp).max(axis=0).tolist(), "velocity": np.abs(vel).max(axis=0).tolist(),
                "acceleration": np.abs(acc).max(axis=0).tolist()}


def check_drive(rig: Rig, drive: TimeHistory) -> DriveCheck:
    """Header checks (raising :class:`DriveMismatchError`) and the envelope report."""
    sp = drive_setpoints(rig, drive)
    return DriveCheck(sp, envelope_report(rig, sp))


#: The share of the supply pressure the accumulator may lose while the legs draw more
#: than the pump delivers (assumed: below 90 % of supply pressure the valves no longer
#: pass the flow the drive was computed with, and the inner loops lose their gain).
ALLOWED_SUPPLY_SAG = 0.10
#: Adiabatic exponent of the accumulator's nitrogen (thesis ch. 4.1, eq. 4.2).
_NITROGEN_KAPPA = 1.4


@dataclass(frozen=True)
class FlowReport:
    """Supply flow of a drive: what the legs draw against what the pump and accumulator give.

    Attributes:
        flow: ``(n,)`` m^3/s drawn from the supply (piston area x velocity when a leg
            extends, annulus area x speed when it retracts, summed over the legs).
        deficit: ``(n,)`` m^3 the accumulator has given up (flow above the pump's,
            integrated, refilled at the pump's surplus).
        usable: m^3 the accumulator can give above ``1 - ALLOWED_SUPPLY_SAG`` of supply pressure.
        sample_rate: Hz.
    """

    flow: NDArray[np.float64]
    deficit: NDArray[np.float64]
    usable: float
    sample_rate: float

    @property
    def ok(self) -> bool:
        return bool(np.max(self.deficit, initial=0.0) <= self.usable)

    def violations(self) -> list[str]:
        if self.ok:
            return []
        k = int(np.argmax(self.deficit))
        first = int(np.flatnonzero(self.deficit > self.usable)[0])
        return [f"supply flow: the legs draw up to {np.max(self.flow) * 6e4:.0f} l/min and would empty the "
                f"accumulator's usable {self.usable * 1e3:.2f} l by {(self.deficit[k] - self.usable) * 1e3:.2f} l "
                f"at t={k / self.sample_rate:.4f} s (first at t={first / self.sample_rate:.4f} s)"]


def supply_flow(rig: Rig, setpoints: NDArray[np.float64]) -> FlowReport:
    """The :class:`FlowReport` of ``(n, 6)`` leg setpoints (m from mid-stroke)."""
    fs = rig.sample_rate
    vel = np.gradient(setpoints, 1.0 / fs, axis=0) if len(setpoints) > 1 else np.zeros_like(setpoints)
    cyl, hyd = rig.cylinder, rig.hydraulics
    flow = np.sum(np.where(vel > 0, cyl.piston_area * vel, -cyl.annulus_area * vel), axis=1)
    # Lindley's recursion d_k = max(0, d_{k-1} + (Q_k - Q_pump) dt): the accumulator refills
    # at the pump's surplus but never beyond full, d_k = S_k - min(0, min_{j<=k} S_j)
    cum = np.cumsum((flow - hyd.pump_flow) / fs)
    deficit = cum - np.minimum(np.minimum.accumulate(cum), 0.0)
    usable = hyd.accumulator_volume * ((1.0 / (1.0 - ALLOWED_SUPPLY_SAG)) ** (1.0 / _NITROGEN_KAPPA) - 1.0)
    return FlowReport(flow=flow, deficit=deficit, usable=float(usable), sample_rate=float(fs))
