"""The report's view of a run file: the typed records it shows, in one channel space or another.

:func:`load_run` reads a run file through :class:`shakerlab.runfile.RunFile` (which returns
:class:`~shakerlab.twr.indicators.Indicators`, :class:`~shakerlab.twr.frf.FRF` and
:class:`~shakerlab.rig.Rig`) into a :class:`_Run`; :func:`_channel_spectra` and
:func:`_dof_spectra` give target and responses over the target's span, per channel and
per DOF.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from shakerlab.errors import ShakerlabError, one_line
from shakerlab.kinematics import DOF_NAMES
from shakerlab.runfile import IterationRecord, RunFile, RunFileError
from shakerlab.sensors import dof_from_sensors
from shakerlab.signals import TimeHistory
from shakerlab.twr.indicators import DEFAULT_BAND

if TYPE_CHECKING:
    from shakerlab.rig import Rig
    from shakerlab.twr.frf import FRF
    from shakerlab.twr.indicators import Indicators

FloatArray = NDArray[np.float64]

#: tolerance on the true RMS error ratio assumed when the settings name none
DEFAULT_TOLERANCE: float = 0.05

_DOF_LABELS: dict[str, str] = {
    "x": "x (longitudinal)", "y": "y (lateral)", "z": "z (vertical)",
    "roll": "roll", "pitch": "pitch", "yaw": "yaw",
}


def _band_text(band: tuple[float, float]) -> str:
    return f"{band[0]:g}–{band[1]:g} Hz"


@dataclass(frozen=True)
class _Played:
    """One play the report shows: an iteration, the verification, or a compared response."""

    index: int | None                 #: iteration number; None for the verification / compared play
    response: TimeHistory             #: as recorded (the whole record)
    channels: Indicators              #: per channel
    dofs: Indicators | None           #: per DOF (None when the channels give none)
    timestamp: str
    summary: Mapping[str, Any] = field(default_factory=dict)   #: scalars of the iteration table


@dataclass
class _Spectra:
    """The run's signals in one channel space (target channels or DOFs)."""

    label: str                       #: "channels" or "DOFs"
    target: TimeHistory
    final: TimeHistory | None        #: verification response, else last iteration's
    initial: TimeHistory | None      #: first iteration's response (None when it is the final)
    per_iteration: list[tuple[int, TimeHistory]] = field(default_factory=list)


@dataclass
class _Run:
    path: Path
    attrs: dict[str, Any]
    settings: dict[str, Any]
    rig: Rig | None
    target: TimeHistory
    identification: tuple[TimeHistory, TimeHistory, FRF, dict[str, Any]] | None
    iterations: list[_Played]
    verification: _Played | None
    band: tuple[float, float]
    band_source: str
    tolerance: float
    span: tuple[int, int] | None = None    #: the target's span in the played records, when stored
    converged: bool | None = None
    reason: str = ""
    notes: list[str] = field(default_factory=list)
    final_name: str = "verification"   #: what the final record is called in captions

    @property
    def final_record(self) -> _Played | None:
        if self.verification is not None:
            return self.verification
        return self.iterations[-1] if self.iterations else None

    @property
    def final_label(self) -> str:
        if self.verification is not None:
            return self.final_name
        return f"iteration {self.iterations[-1].index}" if self.iterations else ""


# =========================================================================== loading
def _played(rec: IterationRecord) -> _Played:
    return _Played(rec.index, rec.response, rec.channels, rec.dofs, rec.timestamp, rec.summary)


def _load(path: Path) -> _Run:
    """The run file at ``path`` as the report shows it (notes say what it lacks)."""
    rf = RunFile(path)
    attrs = rf.attrs()
    settings = rf.settings()
    notes: list[str] = []
    try:
        target = rf.target()
    except KeyError:
        raise RunFileError(f"{path}: holds no target") from None
    rig: Rig | None
    try:
        rig = rf.load_rig()
    except ShakerlabError as exc:  # a report must not fail on a rig file a newer version rejects
        rig = None
        notes.append(f"The stored rig definition could not be loaded ({one_line(exc)}); "
                     "DOF views are left out.")
    ident = None
    if rf.has_identification():
        try:
            ident = rf.identification()
        except ShakerlabError as exc:
            notes.append(f"The identification could not be read ({one_line(exc)}).")
    else:
        notes.append("The run file holds no identification: no FRF figures.")
    iterations = [_played(rf.iteration(k)) for k in rf.iteration_indices()]
    ver = rf.verification()
    verification = None
    converged: bool | None = None
    status = str(attrs.get("status", ""))
    if status in ("converged", "not converged"):
        converged = status == "converged"
    reason = str(attrs.get("reason", ""))
    if ver is not None:
        summary = {"best_iteration": ver.best_iteration,
                   "span": list(ver.span) if ver.span is not None else None}
        verification = _Played(None, ver.response, ver.channels, ver.dofs, ver.timestamp, summary)
        converged, reason = ver.converged, ver.reason or reason
    if not iterations and verification is None:
        notes.append("The run file holds no complete iteration and no verification play.")
    options = settings.get("options", {})
    final = verification if verification is not None else (iterations[-1] if iterations else None)
    if ver is not None and ver.band is not None:
        band, band_source = ver.band, "verification"
    elif final is not None:
        band, band_source = final.channels.band, f"iteration {final.index} indicators"
    elif options.get("band"):
        band, band_source = (float(options["band"][0]), float(options["band"][1])), "settings"
    else:
        band, band_source = DEFAULT_BAND, "default"
    tol = options.get("stop", {}).get("tolerance")
    tolerance = DEFAULT_TOLERANCE
    if isinstance(tol, (int, float)) and tol > 0:
        tolerance = float(tol)
    else:
        notes.append(f"The settings name no tolerance; {DEFAULT_TOLERANCE:g} is drawn.")
    return _Run(path, attrs, settings, rig, target, ident, iterations, verification, band,
                band_source, tolerance, ver.span if ver is not None else None, converged, reason, notes)


# ------------------------------------------------------------------ channel spaces
def _as_target_space(target: TimeHistory, response: TimeHistory, rig: Rig | None,
                     notes: list[str] | None = None, span: tuple[int, int] | None = None) -> TimeHistory | None:
    """``response`` over the target's span, in the target's channels (same order), or None.

    A played record longer than the target (lead-in and lead-out pads) is cut at ``span``
    (first sample, samples) when the run file stores it, else at the lag where it
    correlates best with the target.
    """
    names = list(target.names)
    resp = response
    if not all(n in resp.names for n in names):
        if rig is not None and all(n in DOF_NAMES for n in names) and \
                all(n in resp.names for n in rig.response_names):
            resp = dof_from_sensors(rig, resp)
        else:
            return None
    resp = resp.select(names)
    n = target.n_samples
    start = 0
    if resp.n_samples > n and span is not None and span[1] == n and span[0] + n <= resp.n_samples:
        start = span[0]
    elif resp.n_samples > n:
        start = _span_offset(np.asarray(target.data), np.asarray(resp.data))
        if notes is not None:
            msg = (f"Played records are longer than the target ({resp.n_samples} against {n} samples); "
                   f"the target span starts at sample {start} ({start / resp.sample_rate:.4g} s), found "
                   "by cross-correlation.")
            if msg not in notes:
                notes.append(msg)
    n = min(n, resp.n_samples - start)
    return TimeHistory(resp.data[start:start + n], resp.sample_rate, resp.channels)


def _span_offset(t: FloatArray, r: FloatArray) -> int:
    """Lag ``k`` in ``0 .. len(r) - len(t)`` where ``r[k:k+len(t)]`` best matches ``t`` (all channels)."""
    from scipy.fft import irfft, next_fast_len, rfft

    nt, nr = t.shape[0], r.shape[0]
    nfft = next_fast_len(nt + nr, real=True)
    xc = irfft(np.conj(rfft(t, nfft, axis=0)) * rfft(r, nfft, axis=0), nfft, axis=0)[: nr - nt + 1]
    # normalise by the energy of each candidate window of r, per channel
    c = np.concatenate([np.zeros((1, r.shape[1])), np.cumsum(r * r, axis=0)])
    win = c[nt:] - c[: nr - nt + 1]
    tn = np.sqrt(np.sum(t * t, axis=0))
    with np.errstate(divide="ignore", invalid="ignore"):
        score = np.nansum(xc / (np.sqrt(np.maximum(win, 1e-300)) * np.where(tn > 0, tn, 1.0)), axis=1)
    return int(np.argmax(score))


def _channel_spectra(run: _Run) -> _Spectra:
    target = run.target
    views: list[tuple[int, TimeHistory]] = []
    for rec in run.iterations:
        v = _as_target_space(target, rec.response, run.rig, run.notes, run.span)
        if v is None:
            run.notes.append(f"Iteration {rec.index}: the response lacks target channels "
                             f"(target {list(target.names)}, response {list(rec.response.names)}).")
            continue
        views.append((rec.index or 0, v))
    final = None
    if run.verification is not None:
        final = _as_target_space(target, run.verification.response, run.rig, run.notes, run.span)
        if final is None:
            run.notes.append("The verification response lacks target channels.")
    elif views:
        final = views[-1][1]
    initial = views[0][1] if views and (run.verification is not None or len(views) > 1) else None
    return _Spectra("channels", target, final, initial, views)


def _dof_spectra(run: _Run, channels: _Spectra) -> _Spectra | None:
    """The DOF view when the target holds the rig's sensor channels; the target itself if DOFs."""
    rig = run.rig
    names = channels.target.names
    if all(n in names for n in DOF_NAMES):
        return _Spectra("DOFs", channels.target.select(list(DOF_NAMES)),
                        _maybe_select(channels.final), _maybe_select(channels.initial),
                        [(k, h.select(list(DOF_NAMES))) for k, h in channels.per_iteration])
    if rig is None or not all(n in names for n in rig.response_names):
        return None

    def conv(h: TimeHistory | None) -> TimeHistory | None:
        return None if h is None else dof_from_sensors(rig, h)

    target = dof_from_sensors(rig, channels.target)
    return _Spectra("DOFs", target, conv(channels.final), conv(channels.initial),
                    [(k, dof_from_sensors(rig, h)) for k, h in channels.per_iteration])


def _maybe_select(h: TimeHistory | None) -> TimeHistory | None:
    return None if h is None else h.select(list(DOF_NAMES))




