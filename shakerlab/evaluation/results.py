"""Comfort at the input and the output of a suspension: the rows of thesis Table 7.2.

:func:`compare_comfort` weights both six-DOF records (ISO 2631-1: Wd for x and y, Wk
for z, We for the rotations, :data:`shakerlab.comfort.DEFAULT_DOF_WEIGHTINGS`), and
gives per DOF and for the combined translational value the weighted r.m.s. and the
5-minute-equivalent VDV at input and output, the attenuation ``1 - out/in`` of each and
the Directive 2002/44/EC daily exposure (8 h) of the output (the driver's exposure),
with the time to reach each action and limit value.

Units: m/s^2 (rad/s^2), VDV m/s^1.75 (rad/s^1.75), times s, attenuations as fractions.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from shakerlab.comfort import (
    DEFAULT_DOF_WEIGHTINGS,
    DIRECTIVE_ACTION_RMS,
    DIRECTIVE_ACTION_VDV,
    DIRECTIVE_LIMIT_RMS,
    DIRECTIVE_LIMIT_VDV,
    EIGHT_HOURS,
    DofComfort,
    Exposure,
    dof_comfort,
)
from shakerlab.errors import SignalError
from shakerlab.signals import TimeHistory

__all__ = ["ComfortComparison", "DofRow", "compare_comfort"]

#: row order of the thesis' comfort tables (Tables 3.2, 3.3, 5.2, 7.2) and of ours:
#: ``sum`` is the combined translational value (eq. 2.5 r.m.s., eq. 3.2 VDV)
ROWS: tuple[str, ...] = ("x", "y", "z", "sum", "roll", "pitch", "yaw")

#: the thesis' VDV reference duration (Tables 3.2, 3.3, 5.2, 7.2), s
VDV_REFERENCE: float = 300.0


def _finite(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


@dataclass(frozen=True)
class DofRow:
    """One row of an in/out comfort table (thesis Tables 5.2 and 7.2, and ours): weighted
    r.m.s. and 5-minute VDV of one DOF (or ``sum``) at the input and the output."""

    dof: str
    rms_in: float
    rms_out: float
    vdv_in: float
    vdv_out: float

    @property
    def rms_attenuation(self) -> float:
        """``1 - rms_out / rms_in`` (negative: the suspension amplifies); NaN for a zero input."""
        return 1.0 - self.rms_out / self.rms_in if self.rms_in > 0 else math.nan

    @property
    def vdv_attenuation(self) -> float:
        """``1 - vdv_out / vdv_in`` (negative: the suspension amplifies); NaN for a zero input."""
        return 1.0 - self.vdv_out / self.vdv_in if self.vdv_in > 0 else math.nan

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready mapping (the ``dofs`` entries of ``shakerlab evaluate --json``)."""
        return {
            "rms_in": self.rms_in, "rms_out": self.rms_out,
            "vdv_in": self.vdv_in, "vdv_out": self.vdv_out,
            "rms_attenuation": _finite(self.rms_attenuation),
            "vdv_attenuation": _finite(self.vdv_attenuation),
        }


@dataclass(frozen=True)
class ComfortComparison:
    """Table 7.2 for one record pair.

    Attributes:
        rows: the rows ``x y z sum roll pitch yaw`` (``sum``: eq. 2.5 r.m.s. with the
            1.4 axis factors, eq. 3.2 VDV).
        comfort_in, comfort_out: the full comfort values of input and output.
        duration: record length, s.
        exposure_duration: the daily exposure time of the Directive values, s.
    """

    rows: tuple[DofRow, ...]
    comfort_in: DofComfort
    comfort_out: DofComfort
    duration: float
    exposure_duration: float

    def row(self, dof: str) -> DofRow:
        """The row of ``dof`` (``x y z sum roll pitch yaw``)."""
        for r in self.rows:
            if r.dof == dof:
                return r
        raise SignalError(f"no comfort row {dof!r} (rows: {[r.dof for r in self.rows]})")

    @property
    def exposure_in(self) -> Mapping[str, Exposure]:
        """Directive exposure per translational axis at the input (the cab base)."""
        return self.comfort_in.exposures

    @property
    def exposure_out(self) -> Mapping[str, Exposure]:
        """Directive exposure per translational axis at the output (the driver's floor)."""
        return self.comfort_out.exposures

    def directive(self, side: str = "out") -> dict[str, Any]:
        """The Directive verdict over ``exposure_duration`` at ``side`` (``"in"``/``"out"``).

        Returns a mapping with, for each of ``action_rms limit_rms action_vdv limit_vdv``,
        ``value`` (the Directive value), ``met`` (no axis exceeds it over the exposure
        duration), ``axis`` (the axis reaching it first) and ``time`` (s of exposure to
        reach it on that axis; None: never).
        """
        exp = self.exposure_in if side == "in" else self.exposure_out
        checks = {
            "action_rms": (DIRECTIVE_ACTION_RMS, "a8", "time_to_action_rms"),
            "limit_rms": (DIRECTIVE_LIMIT_RMS, "a8", "time_to_limit_rms"),
            "action_vdv": (DIRECTIVE_ACTION_VDV, "vdv_daily", "time_to_action_vdv"),
            "limit_vdv": (DIRECTIVE_LIMIT_VDV, "vdv_daily", "time_to_limit_vdv"),
        }
        out: dict[str, Any] = {}
        for key, (value, daily, when) in checks.items():
            axis, e = min(exp.items(), key=lambda kv: getattr(kv[1], when))
            out[key] = {
                "value": value,
                "met": all(getattr(x, daily) <= value for x in exp.values()),
                "axis": axis,
                "daily": float(getattr(e, daily)),
                "time": _finite(float(getattr(e, when))),
            }
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``dofs`` (row -> values), ``directive_in``/``directive_out``."""
        return {
            "duration": self.duration,
            "vdv_reference_duration": VDV_REFERENCE,
            "exposure_duration": self.exposure_duration,
            "dofs": {r.dof: r.to_dict() for r in self.rows},
            "directive_in": self.directive("in"),
            "directive_out": self.directive("out"),
        }


def compare_comfort(
    inp: TimeHistory,
    out: TimeHistory,
    *,
    weightings: Mapping[str, str] = DEFAULT_DOF_WEIGHTINGS,
    exposure_duration: float = EIGHT_HOURS,
) -> ComfortComparison:
    """Weighted r.m.s. and 5-minute VDV of input and output per DOF (thesis Table 7.2).

    Args:
        inp: six-DOF accelerations at the suspension input (``x y z roll pitch yaw``,
            m/s^2 and rad/s^2).
        out: the same at the output (the cab floor), same rate and length.
        weightings: DOF -> weighting name.
        exposure_duration: daily exposure time for the Directive values, s.

    Raises:
        SignalError: a missing DOF channel, rates or lengths that differ.
    """
    if inp.sample_rate != out.sample_rate:
        raise SignalError(
            f"input and output sample rates differ: {inp.sample_rate} Hz and {out.sample_rate} Hz"
        )
    if inp.n_samples != out.n_samples:
        raise SignalError(f"input has {inp.n_samples} samples but output has {out.n_samples}")
    ci = dof_comfort(inp, weightings, VDV_REFERENCE, exposure_duration=exposure_duration)
    co = dof_comfort(out, weightings, VDV_REFERENCE, exposure_duration=exposure_duration)
    rows: list[DofRow] = []
    for dof in ROWS:
        if dof == "sum":
            if ci.combined_rms is None or co.combined_rms is None:
                continue
            rows.append(DofRow("sum", ci.combined_rms, co.combined_rms,
                               float(ci.combined_vdv_reference or 0.0),
                               float(co.combined_vdv_reference or 0.0)))
            continue
        if dof not in weightings:
            continue
        a, b = ci.row(dof), co.row(dof)
        rows.append(DofRow(dof, a.rms, b.rms, a.vdv_reference, b.vdv_reference))
    return ComfortComparison(tuple(rows), ci, co, ci.duration, float(exposure_duration))
