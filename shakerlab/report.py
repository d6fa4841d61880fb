"""Replication report: one self-contained HTML page plus PNG figures from a run file.

:func:`write_report` reads a run file (only through :class:`shakerlab.runfile.RunFile`)
and writes into ``out_dir``:

``index.html``
    inline CSS, no scripts, no external resources; it references the figures below by
    relative file name, so the folder can be moved or zipped as a whole.
``psd_channels.png`` (and ``psd_dofs.png``)
    Welch PSD (Hann, 50 % overlap, ~0.1 Hz resolution) of target against the final
    response per channel, log scale, 0-40 Hz (the band's upper edge if higher), with
    the initial iteration's response lighter (thesis Fig. 7.5). The DOF figure is drawn
    when the target holds the rig's sensor channels (converted through the sensor
    transform, :func:`shakerlab.sensors.dof_from_sensors`).
``time_overlay.png``
    a window of a few seconds of target against response per channel (thesis Fig. 7.4),
    placed where the target carries most energy.
``error_iterations.png``
    true RMS error ratio sqrt(sum e^2 / sum t^2) per channel and per DOF against the
    iteration, log scale, with the tolerance line; the verification play is the last
    point.
``frf_magnitude.png``, ``frf_phase.png``
    ``|H|`` of every drive -> response pair (outputs in rows, inputs in columns) and
    the phase of each response against its dominant drive.
``coherence_multiple.png``, ``coherence_matrix.png``
    multiple coherence of each output on all drives (as stored with the FRF, else
    estimated from the identification record), and the ordinary coherence of every
    pair (thesis Fig. 7.2); left out, with a note, when the stored record's drives are
    not independent (one experiment of an orthogonal multisine set).
``frf_uncertainty.png``
    noise and non-linear-distortion standard deviation relative to ``|H|`` when the
    FRF carries them (multisine estimator).
``singular_values.png``
    the FRF's singular values per frequency and its condition number.

The page leads with the verdict (status and reason), the final error indicators per DOF
and the figures (spectra, time domain, convergence with the per-iteration history); then
the indicators per channel (every key the TWR engine stored) and the comfort table; the
run's header (rig, band, tolerance, software version, timestamps), the settings, the
identification summary and the identification figures come last, collapsed. The comfort
table (weighted r.m.s. and VDV of target and response per DOF, with the
combined values of thesis eq. 2.5 and 3.2; from the indicators when they carry them,
otherwise computed with :func:`shakerlab.comfort.dof_comfort`).

Indicator values are taken from what the run file stores. Where an iteration's
indicators lack the true RMS error ratio of a channel, it is computed from the stored
target and response, both band-limited to the replication band by an FFT mask.
A played record longer than the target (lead-in and lead-out pads) is cut to the target's
span at the lag of best cross-correlation; time overlay and comfort values use target and
response band-limited alike to the replication band (which also removes gravity's DC).

Every file is written to a temporary file beside it and renamed; ``index.html`` is
written last, so an interrupted report never references a missing figure.

:func:`write_comparison_report` writes the same kind of page for one response against
its target (``shakerlab compare --report``): the indicator tables, the comfort table,
the PSD and time-overlay figures.
"""

from __future__ import annotations

import datetime as _dt
import html
import io
import math
import os
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeGuard

import numpy as np
from numpy.typing import NDArray

from shakerlab import __version__
from shakerlab.runfile import RunFile, RunFileError

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from shakerlab.runfile import IterationRecord
    from shakerlab.signals import TimeHistory

__all__ = ["DEFAULT_BAND", "DEFAULT_TOLERANCE", "write_comparison_report", "write_report"]

FloatArray = NDArray[np.float64]

#: replication band assumed when neither the indicators nor the settings name one, Hz
DEFAULT_BAND: tuple[float, float] = (0.3, 40.0)
#: tolerance on the true RMS error ratio assumed when the settings name none
DEFAULT_TOLERANCE: float = 0.05
#: highest frequency the spectra are drawn to, unless the band reaches further, Hz
PLOT_FMAX: float = 40.0

_DOF_NAMES: tuple[str, ...] = ("x", "y", "z", "roll", "pitch", "yaw")
_DOF_LABELS: dict[str, str] = {
    "x": "x (longitudinal)", "y": "y (lateral)", "z": "z (vertical)",
    "roll": "roll", "pitch": "pitch", "yaw": "yaw",
}
_TARGET_COLOR = "#1f4fbf"
_RESPONSE_COLOR = "#c81e1e"
_INITIAL_COLOR = "#f0a8a8"
_ERROR_COLOR = "#555555"

#: labels of the indicator keys the TWR engine is known to write (others are shown as named)
_METRIC_LABELS: dict[str, str] = {
    "rms_error_ratio": "true RMS error ratio √(Σe²/Σt²)",
    "energy_error_ratio": "energy error ratio Σe²/Σt² (eq. 7.3)",
    "rms_response_ratio": "RMS response ratio √(Σr²/Σt²)",
    "energy_response_ratio": "energy response ratio Σr²/Σt² (eq. 7.4)",
}
#: indicator key spellings (without explanatory suffix) -> the name used here
_KEY_ALIASES: dict[str, str] = {
    "rms_error_ratio": "rms_error_ratio", "true_rms_error_ratio": "rms_error_ratio",
    "rms_ratio": "rms_error_ratio", "rms_error": "rms_error_ratio",
    "energy_error_ratio": "energy_error_ratio", "energy_ratio": "energy_error_ratio",
    "rms_response_ratio": "rms_response_ratio", "response_rms_ratio": "rms_response_ratio",
    "energy_response_ratio": "energy_response_ratio",
    "response_energy_ratio": "energy_response_ratio",
}


# =========================================================================== data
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
    rig: Any | None
    target: TimeHistory
    identification: tuple[Any, Any, Any, dict[str, Any]] | None
    iterations: list[IterationRecord]
    verification: IterationRecord | None
    band: tuple[float, float]
    band_source: str
    tolerance: float
    notes: list[str] = field(default_factory=list)
    final_name: str = "verification"   #: what the final record is called in captions

    @property
    def final_record(self) -> IterationRecord | None:
        if self.verification is not None:
            return self.verification
        return self.iterations[-1] if self.iterations else None

    @property
    def final_label(self) -> str:
        if self.verification is not None:
            return self.final_name
        return f"iteration {self.iterations[-1].index}" if self.iterations else ""


@dataclass(frozen=True)
class _Figure:
    filename: str
    title: str
    caption: str


# =========================================================================== public
def write_report(run_path: str | os.PathLike[str], out_dir: str | os.PathLike[str] | None = None,
                 *, window: float = 4.0, dpi: int = 90) -> Path:
    """Write the HTML report of a run file; returns the path of ``index.html``.

    Args:
        run_path: a shakerlab run file (:mod:`shakerlab.runfile`).
        out_dir: folder for ``index.html`` and the PNG figures (created if needed);
            default ``report`` beside the run file.
        window: length of the time-domain overlay window, s.
        dpi: resolution of the PNG figures, dots per inch.

    Raises:
        RunFileError: the run file is missing, not a run file, or holds no target.
    """
    if not (window > 0 and math.isfinite(window)):
        raise ValueError(f"report window must be a positive number of seconds, got {window!r}")
    run_path = Path(run_path)
    out = Path(out_dir) if out_dir is not None else run_path.parent / "report"
    run = _load(run_path)
    out.mkdir(parents=True, exist_ok=True)

    channels = _channel_spectra(run)
    dofs = _dof_spectra(run, channels)
    figures: dict[str, _Figure | None] = {}
    figures["psd_channels"] = _save(out, "psd_channels.png", _fig_psd(run, channels, dpi), dpi,
                                    "Power spectral density per channel",
                                    _psd_caption(run, channels))
    if dofs is not None:
        figures["psd_dofs"] = _save(out, "psd_dofs.png", _fig_psd(run, dofs, dpi), dpi,
                                    "Power spectral density per DOF",
                                    _psd_caption(run, dofs) + " DOFs from the sensor transform.")
    figures["time"] = _save(out, "time_overlay.png", _fig_time(run, channels, window, dpi), dpi,
                            "Time-domain overlay", _time_caption(run, channels, window))
    err = _error_history(run, channels, dofs)
    figures["errors"] = _save(out, "error_iterations.png", _fig_errors(run, err, dpi), dpi,
                              "Error indicators per iteration",
                              "True RMS error ratio √(Σe²/Σt²) per channel and DOF against the "
                              f"iteration, band {_band_text(run.band)}; dashed line: tolerance "
                              f"{run.tolerance:g}; V: verification play of the final drive.")
    frf = _frf_view(run)
    if frf is not None:
        figures["frf_mag"] = _save(out, "frf_magnitude.png", _fig_frf_magnitude(run, frf, dpi), dpi,
                                   "FRF magnitude",
                                   f"|H| of every drive → response pair ({frf.estimator}); rows: "
                                   "responses, columns: drives; red: each response's dominant "
                                   "drive; shaded: outside the band.")
        figures["frf_phase"] = _save(out, "frf_phase.png", _fig_frf_phase(run, frf, dpi), dpi,
                                     "FRF phase", "Phase of each response against its dominant drive "
                                     "(largest mean |H| in the band; red in the magnitude grid).")
        figures["coh_mult"] = _save(out, "coherence_multiple.png", _fig_multiple_coherence(run, frf, dpi),
                                    dpi, "Multiple coherence",
                                    "Multiple coherence of each response on all drives "
                                    f"({frf.multiple_source}).")
        figures["coh_matrix"] = _save(out, "coherence_matrix.png", _fig_coherence_matrix(run, frf, dpi),
                                      dpi, "Ordinary coherence matrix",
                                      "Ordinary coherence of every drive → response pair "
                                      f"({frf.coherence_source}).")
        figures["uncertainty"] = _save(
            out, "frf_uncertainty.png", _fig_uncertainty(run, frf, dpi), dpi, "FRF uncertainty",
            "Standard deviation of the estimate relative to |H| for each response's dominant drive: "
            "noise (solid, from the period-to-period scatter) and stochastic non-linear distortion "
            "(dashed, from the realisation-to-realisation scatter), as the multisine estimator stores them.")
        figures["sv"] = _save(out, "singular_values.png", _fig_singular_values(run, frf, dpi), dpi,
                              "Singular values", "Singular values of H per frequency line and the "
                              "condition number σ_max/σ_min.")
    comfort = _comfort_table(run, dofs)
    page = _html_page(run, channels, dofs, err, frf, comfort, figures)
    index = out / "index.html"
    _atomic_write(index, page.encode("utf-8"))
    return index


def write_comparison_report(comparison: Any, out_dir: str | os.PathLike[str], *, rig: Any | None = None,
                            target_name: str = "target", response_name: str = "response",
                            tolerance: float | None = None, window: float = 4.0, dpi: int = 90) -> Path:
    """Write the HTML page of a :class:`shakerlab.compare.Comparison`; returns ``index.html``.

    Args:
        comparison: the compared target and response and their indicators.
        out_dir: folder for ``index.html``, ``psd_channels.png`` (``psd_dofs.png``) and
            ``time_overlay.png`` (created if needed).
        rig: the rig that gave the DOFs, if any.
        target_name, response_name: the files compared, as named on the page.
        tolerance: colours the true RMS error ratio (default :data:`DEFAULT_TOLERANCE`).
    """
    from shakerlab.runfile import IterationRecord

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = comparison.to_dict()
    record = IterationRecord(0, None, comparison.response, {"channels": data["channels"], "dofs": data["dofs"]}, "")
    run = _Run(Path(response_name), {}, {}, rig, comparison.target, None, [], record, comparison.band,
               "compare", tolerance if tolerance is not None else DEFAULT_TOLERANCE, final_name="compared")
    channels = _channel_spectra(run)
    dofs = _dof_spectra(run, channels) if comparison.kind != "dof" else None
    figures = {
        "psd_channels": _save(out, "psd_channels.png", _fig_psd(run, channels, dpi), dpi,
                              "Power spectral density per channel", _psd_caption(run, channels)),
        "psd_dofs": None if dofs is None else _save(
            out, "psd_dofs.png", _fig_psd(run, dofs, dpi), dpi, "Power spectral density per DOF",
            _psd_caption(run, dofs) + " DOFs from the sensor transform."),
        "time": _save(out, "time_overlay.png", _fig_time(run, channels, window, dpi), dpi,
                      "Time-domain overlay", _time_caption(run, channels, window)),
    }
    start, n = comparison.span
    header = [("target", target_name), ("response", response_name),
              ("rig", rig.name if rig is not None else "–"),
              ("band", _band_text(comparison.band)),
              ("compared", f"{n} samples at {comparison.target.sample_rate:g} Hz "
                           f"({n / comparison.target.sample_rate:.4g} s) from sample {start} of the response"),
              ("software version", __version__)]
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             f"<title>shakerlab comparison – {html.escape(response_name)}</title>",
             f"<style>{_CSS}</style></head><body>",
             f"<h1>Comparison: {html.escape(response_name)} against {html.escape(target_name)}</h1>",
             _kv_table(header), "<h2>Error indicators</h2>",
             f'<p class="note">Band {html.escape(_band_text(run.band))}; green: true RMS error ratio within '
             f"{run.tolerance:g}, red: above it.</p>"]
    for title, group, labels in (("Per channel", "channels", None), ("Per DOF", "dofs", _DOF_LABELS)):
        rows = data[group]
        if rows:
            entries = {r["name"]: {k: v for k, v in r.items() if k != "name"} for r in rows}
            parts += [f"<h3>{title}</h3>", _metrics_table(entries, run.tolerance, labels)]
    parts += ["<h2>Comfort values (target against response)</h2>", _comfort_html(_comfort_table(run, dofs)),
              "<h2>Spectra</h2>", _figure_html(figures["psd_channels"]), _figure_html(figures["psd_dofs"]),
              "<h2>Time domain</h2>", _figure_html(figures["time"]),
              f'<p class="note">Generated by shakerlab {html.escape(__version__)}.</p></body></html>']
    index = out / "index.html"
    _atomic_write(index, "\n".join(p for p in parts if p).encode("utf-8"))
    return index


# =========================================================================== loading
def _load(path: Path) -> _Run:
    rf = RunFile(path)
    attrs = rf.attrs()
    settings = rf.settings()
    notes: list[str] = []
    try:
        target = rf.target()
    except KeyError:
        raise RunFileError(f"{path}: holds no target") from None
    try:
        rig = rf.load_rig()
    except Exception as exc:  # a report must not fail on a rig file a newer version rejects
        rig = None
        notes.append(f"The stored rig definition could not be loaded ({_one_line(exc)}); "
                     "DOF views are left out.")
    ident = None
    if rf.has_identification():
        try:
            ident = rf.identification()
        except Exception as exc:
            notes.append(f"The identification could not be read ({_one_line(exc)}).")
    else:
        notes.append("The run file holds no identification: no FRF figures.")
    iterations = [rf.iteration(k) for k in rf.iteration_indices()]
    verification = rf.verification()
    if not iterations and verification is None:
        notes.append("The run file holds no complete iteration and no verification play.")
    band, band_source = _find_band(settings, ident, iterations, verification)
    tolerance = DEFAULT_TOLERANCE
    tol = next((t for m in _mappings(settings)
                if (t := _first_number(m, ("tolerance", "rms_tolerance", "tol"))) is not None), None)
    if tol is not None and tol > 0:
        tolerance = tol
    else:
        notes.append(f"The settings name no tolerance; {DEFAULT_TOLERANCE:g} is drawn.")
    return _Run(path, attrs, settings, rig, target, ident, iterations, verification, band,
                band_source, tolerance, notes)


def _find_band(settings: Mapping[str, Any], ident: tuple[Any, ...] | None,
               iterations: Sequence[IterationRecord],
               verification: IterationRecord | None) -> tuple[tuple[float, float], str]:
    sources: list[tuple[str, Mapping[str, Any]]] = []
    if verification is not None:
        sources.append(("verification indicators", verification.indicators))
    sources += [(f"iteration {r.index} indicators", r.indicators) for r in reversed(iterations)]
    sources.append(("settings", settings))
    if ident is not None:
        sources.append(("identification summary", ident[3]))
    for name, src in sources:
        for obj in _mappings(src):
            for key in ("band", "band_hz", "replication_band", "frequency_band"):
                band = _parse_band(obj.get(key))
                if band is not None:
                    return band, name
            lo = _first_number(obj, ("band_low", "f_low", "fmin"))
            hi = _first_number(obj, ("band_high", "f_high", "fmax"))
            if lo is not None and hi is not None and 0 <= lo < hi:
                return (lo, hi), name
    return DEFAULT_BAND, "default"


def _mappings(obj: Any, depth: int = 3) -> list[Mapping[str, Any]]:
    """``obj`` and the mappings nested in it (breadth first, ``depth`` levels)."""
    out: list[Mapping[str, Any]] = []
    level = [obj] if isinstance(obj, Mapping) else []
    for _ in range(depth + 1):
        out += level
        level = [v for m in level for v in m.values() if isinstance(v, Mapping)]
    return out


def _parse_band(value: Any) -> tuple[float, float] | None:
    if value is None:
        return None
    lo = hi = None
    if isinstance(value, Mapping):
        lo = _first_number(value, ("low", "lo", "min", "f_low", "fmin", "start"))
        hi = _first_number(value, ("high", "hi", "max", "f_high", "fmax", "stop"))
    elif isinstance(value, str):
        nums = re.findall(r"[-+]?\d*\.?\d+(?:[eE][-+]?\d+)?", value)
        if len(nums) >= 2:
            lo, hi = float(nums[0]), float(nums[1])
    elif isinstance(value, Sequence) and len(value) == 2:
        try:
            lo, hi = float(value[0]), float(value[1])
        except (TypeError, ValueError):
            return None
    if lo is None or hi is None or not (math.isfinite(lo) and math.isfinite(hi)) or not 0 <= lo < hi:
        return None
    return float(lo), float(hi)


def _first_number(src: Mapping[str, Any], keys: Iterable[str]) -> float | None:
    for key in keys:
        v = src.get(key)
        if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(float(v)):
            return float(v)
    return None


# ------------------------------------------------------------------ channel spaces
def _as_target_space(target: TimeHistory, response: TimeHistory, rig: Any | None,
                     notes: list[str] | None = None) -> TimeHistory | None:
    """``response`` over the target's span, in the target's channels (same order), or None.

    A played record longer than the target (lead-in and lead-out pads) is cut at the
    lag where it correlates best with the target.
    """
    from shakerlab.signals import TimeHistory

    names = list(target.names)
    resp = response
    if not all(n in resp.names for n in names):
        if rig is not None and all(n in _DOF_NAMES for n in names) and \
                all(n in resp.names for n in rig.response_names):
            from shakerlab.sensors import dof_from_sensors

            resp = dof_from_sensors(rig, resp)
        else:
            return None
    resp = resp.select(names)
    n = target.n_samples
    start = 0
    if resp.n_samples > n:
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
        v = _as_target_space(target, rec.response, run.rig, run.notes)
        if v is None:
            run.notes.append(f"Iteration {rec.index}: the response lacks target channels "
                             f"(target {list(target.names)}, response {list(rec.response.names)}).")
            continue
        views.append((rec.index, v))
    final = None
    if run.verification is not None:
        final = _as_target_space(target, run.verification.response, run.rig, run.notes)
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
    if all(n in names for n in _DOF_NAMES):
        return _Spectra("DOFs", channels.target.select(list(_DOF_NAMES)),
                        _maybe_select(channels.final), _maybe_select(channels.initial),
                        [(k, h.select(list(_DOF_NAMES))) for k, h in channels.per_iteration])
    if rig is None or not all(n in names for n in rig.response_names):
        return None
    from shakerlab.sensors import dof_from_sensors

    def conv(h: TimeHistory | None) -> TimeHistory | None:
        return None if h is None else dof_from_sensors(rig, h)

    target = dof_from_sensors(rig, channels.target)
    return _Spectra("DOFs", target, conv(channels.final), conv(channels.initial),
                    [(k, dof_from_sensors(rig, h)) for k, h in channels.per_iteration])


def _maybe_select(h: TimeHistory | None) -> TimeHistory | None:
    return None if h is None else h.select(list(_DOF_NAMES))


# =========================================================================== numerics
def _band_limit(x: FloatArray, fs: float, band: tuple[float, float]) -> FloatArray:
    """Zero-phase brick-wall band limit along axis 0 (FFT mask), mean removed."""
    n = x.shape[0]
    spec = np.fft.rfft(x, axis=0)
    f = np.fft.rfftfreq(n, 1.0 / fs)
    mask = (f >= band[0]) & (f <= band[1])
    spec[~mask] = 0.0
    return np.fft.irfft(spec, n=n, axis=0)


def _error_ratios(target: TimeHistory, response: TimeHistory,
                  band: tuple[float, float]) -> FloatArray:
    """True RMS error ratio sqrt(sum e^2 / sum t^2) per channel, band-limited alike."""
    n = min(target.n_samples, response.n_samples)
    t = _band_limit(np.asarray(target.data[:n]), target.sample_rate, band)
    r = _band_limit(np.asarray(response.data[:n]), target.sample_rate, band)
    et = np.sum((r - t) ** 2, axis=0)
    tt = np.sum(t**2, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(tt > 0, np.sqrt(et / np.where(tt > 0, tt, 1.0)), np.nan)


def _welch_nperseg(n: int, fs: float) -> int:
    """Segment length for ~0.1 Hz resolution, at most the record, a power of two."""
    want = 2 ** round(math.log2(max(fs * 10.0, 16.0)))
    have = 2 ** int(math.floor(math.log2(max(n, 16))))
    return int(min(want, have))


def _psd(h: TimeHistory) -> tuple[FloatArray, FloatArray]:
    """``(f (n_f,), Pxx (n_f, n_ch))``, one-sided Welch PSD, unit^2/Hz."""
    from scipy.signal import welch

    nper = _welch_nperseg(h.n_samples, h.sample_rate)
    f, p = welch(np.asarray(h.data), fs=h.sample_rate, window="hann", nperseg=nper,
                 noverlap=nper // 2, detrend="constant", axis=0)
    return f, p


def _energy_window(target: TimeHistory, seconds: float) -> tuple[int, int]:
    """Sample range of length ``seconds`` where the RMS-normalised target energy is largest."""
    n = target.n_samples
    w = min(n, max(2, round(seconds * target.sample_rate)))
    x = np.asarray(target.data)
    rms = np.sqrt(np.mean(x**2, axis=0))
    e = np.sum((x / np.where(rms > 0, rms, 1.0)) ** 2, axis=1)
    c = np.concatenate([[0.0], np.cumsum(e)])
    sums = c[w:] - c[:-w]
    start = int(np.argmax(sums))
    return start, start + w


# =========================================================================== figures
def _new_figure(width: float, height: float, dpi: int) -> Figure:
    from matplotlib.figure import Figure

    # fixed margins (see _axes) rather than a layout engine: the 6x6 grids would take
    # seconds to lay out
    return Figure(figsize=(width, height), dpi=dpi)


def _axes(fig: Figure, rows: int, cols: int, *, left: float = 0.9, right: float = 0.2,
          top: float = 0.45, bottom: float = 0.6, wspace: float = 0.25, hspace: float = 0.35,
          **kw: Any) -> Any:
    """``fig.subplots`` with margins in inches (``wspace``/``hspace`` as fractions of an axes)."""
    w, h = fig.get_size_inches()
    return fig.subplots(rows, cols, squeeze=False, gridspec_kw={
        "left": left / w, "right": 1 - right / w, "top": 1 - top / h, "bottom": bottom / h,
        "wspace": wspace, "hspace": hspace, **kw.pop("gridspec_kw", {})}, **kw)


def _top_legend(fig: Figure, ax: Axes) -> None:
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 1.0), ncols=len(labels),
               frameon=False)


def _sparse_ticks(ax: Axes, *, log_y: bool) -> None:
    """Few ticks on a grid cell (shared axes share the locators): ticks cost time to make."""
    from matplotlib.ticker import LogLocator, MaxNLocator, NullLocator

    ax.xaxis.set_major_locator(MaxNLocator(nbins=4, steps=[1, 2, 5, 10]))
    ax.xaxis.set_minor_locator(NullLocator())
    ax.yaxis.set_major_locator(LogLocator(numticks=4) if log_y else MaxNLocator(nbins=5))
    ax.yaxis.set_minor_locator(NullLocator())


def _save(out: Path, filename: str, fig: Figure | None, dpi: int, title: str,
          caption: str) -> _Figure | None:
    if fig is None:
        return None
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    _atomic_write(out / filename, buf.getvalue())
    return _Figure(filename, title, caption)


def _grid(n: int, max_cols: int = 3) -> tuple[int, int]:
    cols = min(n, max_cols)
    return math.ceil(n / cols), cols


def _unit_label(unit: str) -> str:
    u = unit.strip()
    if not u:
        return "unit"
    return u.replace("^2", "²").replace("^1.75", "^1.75").replace("^3", "³")


def _psd_unit(unit: str) -> str:
    u = _unit_label(unit)
    return f"({u})²/Hz" if "/" in u or " " in u else f"{u}²/Hz"


def _fmax(run: _Run, nyquist: float) -> float:
    return min(max(PLOT_FMAX, run.band[1]), nyquist)


def _shade_outside_band(ax: Axes, band: tuple[float, float], fmax: float) -> None:
    if band[0] > 0:
        ax.axvspan(0.0, band[0], color="0.9", zorder=0, lw=0)
    if band[1] < fmax:
        ax.axvspan(band[1], fmax, color="0.9", zorder=0, lw=0)


def _fig_psd(run: _Run, sp: _Spectra, dpi: int) -> Figure | None:
    target = sp.target
    rows, cols = _grid(target.n_channels)
    fig = _new_figure(4.6 * cols, 3.1 * rows + 0.5, dpi)
    axes = _axes(fig, rows, cols, sharex=True, left=0.95, top=0.55, wspace=0.32, hspace=0.32)
    f, pt = _psd(target)
    fmax = _fmax(run, target.sample_rate / 2.0)
    sel = (f > 0) & (f <= fmax)
    curves: list[tuple[str, str, float, FloatArray]] = []
    if sp.initial is not None:
        curves.append(("response, iteration 1", _INITIAL_COLOR, 1.0, _psd(sp.initial)[1]))
    curves.append(("target", _TARGET_COLOR, 1.4, pt))
    if sp.final is not None:
        curves.append((f"response, {run.final_label}", _RESPONSE_COLOR, 0.9, _psd(sp.final)[1]))
        error = sp.final.with_data(np.asarray(sp.final.data) - np.asarray(target.data)[:sp.final.n_samples])
        curves.append(("error (response − target)", _ERROR_COLOR, 0.8, _psd(error)[1]))
    for i, (name, unit) in enumerate(zip(target.names, target.units, strict=True)):
        ax = axes[i // cols][i % cols]
        _shade_outside_band(ax, run.band, fmax)
        for label, color, lw, p in curves:
            ax.semilogy(f[sel], p[sel, i], color=color, lw=lw, label=label)
        top = float(np.max(pt[sel, i])) if np.any(sel) else 1.0
        if top > 0:
            # 70 dB below the target's peak is plenty; deeper notches would squash the plot
            ax.set_ylim(top * 1e-7, top * 3.0)
        ax.minorticks_off()    # eight minor ticks a decade over seven decades: slow, no help
        ax.set_xlim(0.0, fmax)
        ax.set_title(_DOF_LABELS.get(name, name) if sp.label == "DOFs" else name, fontsize=11)
        ax.set_ylabel(f"PSD [{_psd_unit(unit)}]")
        ax.grid(True, which="major", alpha=0.35)
        if i // cols == rows - 1 or i + cols >= target.n_channels:
            ax.set_xlabel("frequency [Hz]")
    for j in range(target.n_channels, rows * cols):
        axes[j // cols][j % cols].set_visible(False)
    _top_legend(fig, axes[0][0])
    return fig


def _band_limited(h: TimeHistory | None, band: tuple[float, float]) -> TimeHistory | None:
    """``h`` band-limited to ``band`` (FFT mask over the whole record; removes gravity's DC)."""
    if h is None:
        return None
    return h.with_data(_band_limit(np.asarray(h.data), h.sample_rate, band))


def _fig_time(run: _Run, sp: _Spectra, window: float, dpi: int) -> Figure | None:
    # compared as the indicators compare them: band-limited alike
    sp = _Spectra(sp.label, _band_limited(sp.target, run.band) or sp.target,
                  _band_limited(sp.final, run.band), _band_limited(sp.initial, run.band))
    target = sp.target
    i0, i1 = _energy_window(target, window)
    t = np.arange(i0, i1) / target.sample_rate
    n = target.n_channels
    fig = _new_figure(13.0, 1.55 * n + 1.0, dpi)
    axes = _axes(fig, n, 1, sharex=True, left=1.0, top=0.5, hspace=0.12)[:, 0]
    for i, (name, unit) in enumerate(zip(target.names, target.units, strict=True)):
        ax = axes[i]
        if sp.initial is not None and sp.initial.n_samples >= i1:
            ax.plot(t, sp.initial.data[i0:i1, i], color=_INITIAL_COLOR, lw=0.9,
                    label="response, iteration 1")
        ax.plot(t, target.data[i0:i1, i], color=_TARGET_COLOR, lw=1.2, label="target")
        if sp.final is not None and sp.final.n_samples >= i1:
            ax.plot(t, sp.final.data[i0:i1, i], color=_RESPONSE_COLOR, lw=0.9, ls="--",
                    label=f"response, {run.final_label}")
        ax.set_ylabel(f"{name}\n[{_unit_label(unit)}]")
        ax.grid(True, alpha=0.35)
    axes[-1].set_xlabel("time [s]")
    axes[-1].set_xlim(t[0], t[-1])
    _top_legend(fig, axes[0])
    return fig


@dataclass
class _ErrorHistory:
    """True RMS error ratio per iteration: ``values[label][name] = [(x, ratio), ...]``."""

    iterations: list[int]
    values: dict[str, dict[str, list[tuple[int, float]]]]
    verification_x: int | None
    computed: set[str]


def _error_history(run: _Run, channels: _Spectra, dofs: _Spectra | None) -> _ErrorHistory:
    records: list[tuple[int, IterationRecord]] = [(r.index, r) for r in run.iterations]
    vx = None
    if run.verification is not None:
        vx = (run.iterations[-1].index if run.iterations else 0) + 1
        records.append((vx, run.verification))
    spaces: list[tuple[str, _Spectra | None]] = [("channels", channels), ("dofs", dofs)]
    values: dict[str, dict[str, list[tuple[int, float]]]] = {"channels": {}, "dofs": {}}
    computed: set[str] = set()
    for x, rec in records:
        for group, sp in spaces:
            hint = list(sp.target.names) if sp is not None else []
            stored = _indicator_group(rec.indicators, group, hint)
            names = list(sp.target.names) if sp is not None else list(stored)
            missing = [n for n in names if _rms_error(stored.get(n, {})) is None]
            fallback: dict[str, float] = {}
            if missing and sp is not None:
                resp = sp.final if rec is run.verification else dict(sp.per_iteration).get(rec.index)
                if resp is not None:
                    ratios = _error_ratios(sp.target, resp, run.band)
                    fallback = {n: float(v) for n, v in zip(sp.target.names, ratios, strict=True)}
                    computed.add(group)
            for n in names:
                v = _rms_error(stored.get(n, {}))
                if v is None:
                    v = fallback.get(n)
                if v is not None and math.isfinite(v):
                    values[group].setdefault(n, []).append((x, v))
    return _ErrorHistory([r.index for r in run.iterations], values, vx, computed)


def _fig_errors(run: _Run, err: _ErrorHistory, dpi: int) -> Figure | None:
    groups = [g for g in ("channels", "dofs") if err.values[g]]
    if not groups:
        return None
    import matplotlib as mpl

    fig = _new_figure(6.3 * len(groups), 4.4, dpi)
    axes = _axes(fig, 1, len(groups), left=0.9, top=0.35, wspace=0.28)[0]
    cmap = mpl.colormaps["tab10"]
    for ax, g in zip(axes, groups, strict=True):
        for j, (name, pts) in enumerate(err.values[g].items()):
            xs = [p[0] for p in pts if p[0] != err.verification_x]
            ys = [p[1] for p in pts if p[0] != err.verification_x]
            color = cmap(j % 10)
            label = _DOF_LABELS.get(name, name) if g == "dofs" else name
            ax.semilogy(xs, ys, "o-", color=color, lw=1.3, ms=4, label=label)
            vs = [p[1] for p in pts if p[0] == err.verification_x]
            if vs:
                ax.semilogy([err.verification_x], vs, marker="*", ms=11, color=color, ls="none")
        ax.axhline(run.tolerance, color="k", ls="--", lw=1.0, label=f"tolerance {run.tolerance:g}")
        ticks = list(err.iterations)
        labels = [str(k) for k in ticks]
        if err.verification_x is not None:
            ticks.append(err.verification_x)
            labels.append("V")
        ax.set_xticks(ticks, labels)
        ax.set_xlabel("iteration")
        ax.set_ylabel("true RMS error ratio √(Σe²/Σt²) [-]")
        ax.set_title("per channel" if g == "channels" else "per DOF", fontsize=11)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8, ncols=2, loc="best")
    return fig


# ------------------------------------------------------------------ FRF
@dataclass
class _FrfView:
    """Plain arrays of the identified FRF, whatever the FRF class calls them."""

    frequencies: FloatArray              #: (n_f,) Hz
    H: NDArray[np.complex128]            #: (n_f, n_out, n_in)
    inputs: list[str]
    outputs: list[str]
    input_units: list[str]
    output_units: list[str]
    coherence: FloatArray | None         #: ordinary, (n_fc, n_out, n_in)
    coherence_frequencies: FloatArray    #: (n_fc,) Hz
    coherence_source: str
    multiple: FloatArray | None          #: (n_fm, n_out)
    multiple_frequencies: FloatArray     #: (n_fm,) Hz
    multiple_source: str
    singular: FloatArray                 #: (n_f, min(n_out, n_in)), descending
    estimator: str
    noise_variance: FloatArray | None = None        #: (n_f, n_out, n_in), |unit of H|^2
    distortion_variance: FloatArray | None = None   #: (n_f, n_out, n_in)


def _attr(obj: Any, names: Sequence[str]) -> Any:
    for name in names:
        if hasattr(obj, name):
            v = getattr(obj, name)
            try:
                v = v() if callable(v) else v
            except TypeError:
                continue
            if v is not None:
                return v
    return None


def _frf_view(run: _Run) -> _FrfView | None:
    if run.identification is None:
        return None
    excitation, response, frf, summary = run.identification
    f = _attr(frf, ("frequencies", "freqs", "f"))
    H = _attr(frf, ("data", "H", "values", "matrix"))
    if f is None or H is None:
        run.notes.append(f"The stored FRF ({type(frf).__name__}) exposes no frequencies/data.")
        return None
    f = np.asarray(f, dtype=np.float64)
    H = np.asarray(H, dtype=np.complex128)
    if H.ndim != 3 or H.shape[0] != f.size:
        run.notes.append(f"The stored FRF has shape {H.shape} for {f.size} frequencies; "
                         "expected (n_freq, n_out, n_in).")
        return None
    n_f, n_out, n_in = H.shape
    inputs = [str(s) for s in (_attr(frf, ("input_names", "inputs")) or [f"in{j + 1}" for j in range(n_in)])]
    outputs = [str(s) for s in (_attr(frf, ("output_names", "outputs")) or [f"out{i + 1}" for i in range(n_out)])]

    def units(stored: Any, hist: TimeHistory, names: list[str]) -> list[str]:
        if stored is not None and len(stored) == len(names) and any(stored):
            return [str(u) for u in stored]
        return [hist.channel(n).unit if n in hist.names else "" for n in names]

    in_units = units(_attr(frf, ("input_units",)), excitation, inputs)
    out_units = units(_attr(frf, ("output_units",)), response, outputs)
    meta = _attr(frf, ("metadata",))
    meta = dict(meta) if isinstance(meta, Mapping) else {}

    mult = _attr(frf, ("multiple_coherence", "coherence"))
    mult_arr = np.asarray(mult, dtype=np.float64) if mult is not None else None
    mult_f, mult_src = f, "stored with the FRF"
    if mult_arr is None or mult_arr.shape != (n_f, n_out):
        mult_arr, mult_src = None, ""
    coh_arr, coh_f, coh_src = None, f, ""
    ordinary = _attr(frf, ("ordinary_coherence",))
    if ordinary is not None and np.shape(ordinary) == (n_f, n_out, n_in):
        coh_arr, coh_src = np.asarray(ordinary, dtype=np.float64), "stored with the FRF"
    if coh_arr is None or mult_arr is None:
        try:
            x_id = _in_frf_space(excitation, inputs, run.rig)
            y_id = _in_frf_space(response, outputs, run.rig)
            fc, c_ord_, c_mult_, cond = _coherences(x_id, y_id, f, run.band)
            c_ord: FloatArray | None = c_ord_
            c_mult: FloatArray | None = c_mult_
        except Exception as exc:
            run.notes.append(f"Coherence could not be estimated from the identification data "
                             f"({_one_line(exc)}).")
        else:
            src = "Welch estimate (shakerlab.twr.estimate) from the identification excitation and response"
            if x_id is not excitation or y_id is not response:
                src += " mapped to the FRF's channels (forward kinematics, sensor transform)"
            if cond > 1e6:
                # e.g. one experiment of an orthogonal multisine set: the drives are fully
                # coherent with each other within the record, coherences say nothing
                run.notes.append(
                    "The stored identification record's drives are not independent within it "
                    f"(median condition number of the input cross-spectral matrix {cond:.3g}); "
                    "no coherence is estimated from it.")
                c_ord = c_mult = None
            if coh_arr is None and c_ord is not None:
                coh_arr, coh_f, coh_src = c_ord, fc, src
            if mult_arr is None and c_mult is not None:
                mult_arr, mult_f, mult_src = c_mult, fc, src
    sv = _attr(frf, ("singular_values",))
    sv_arr = np.asarray(sv, dtype=np.float64) if sv is not None else None
    if sv_arr is None or sv_arr.shape != (n_f, min(n_out, n_in)):
        sv_arr = np.linalg.svd(H, compute_uv=False)
    estimator = str(meta.get("estimator") or _attr(frf, ("estimator", "method"))
                    or summary.get("estimator", "identified"))
    def variance(name: str) -> FloatArray | None:
        v = _attr(frf, (name,))
        return np.asarray(v, dtype=np.float64) if v is not None and np.shape(v) == H.shape else None

    return _FrfView(f, H, inputs, outputs, in_units, out_units, coh_arr, coh_f, coh_src,
                    mult_arr, mult_f, mult_src, sv_arr, estimator,
                    variance("noise_variance"), variance("distortion_variance"))


def _in_frf_space(h: TimeHistory, names: Sequence[str], rig: Any | None) -> TimeHistory:
    """``h`` in the FRF's channels: selected by name, or mapped to DOFs.

    Drive channels (leg extensions, m) map to platform poses through the forward
    kinematics, sensor channels to rigid-body accelerations through the sensor transform.
    """
    from shakerlab.errors import SignalError
    from shakerlab.signals import Channel, TimeHistory

    if all(n in h.names for n in names):
        return h.select(list(names))
    if rig is not None and set(names) <= set(_DOF_NAMES):
        if all(n in h.names for n in rig.response_names):
            from shakerlab.sensors import dof_from_sensors

            return dof_from_sensors(rig, h).select(list(names))
        if all(n in h.names for n in rig.drive_names):
            from shakerlab.kinematics import forward, home_lengths

            legs = np.column_stack([h.column(n) for n in rig.drive_names])
            poses = forward(rig, legs + home_lengths(rig)[None, :])
            units = ["m", "m", "m", "rad", "rad", "rad"]
            dof = TimeHistory(poses, h.sample_rate, [Channel(n, u) for n, u in zip(_DOF_NAMES, units, strict=True)])
            return dof.select(list(names))
    raise SignalError(f"channels {list(names)} are neither in the record ({list(h.names)}) nor DOFs of its rig")


def _coherences(x: TimeHistory, y: TimeHistory, f_frf: FloatArray,
                band: tuple[float, float]) -> tuple[FloatArray, FloatArray, FloatArray, float]:
    """Welch ordinary ``(n_f, n_out, n_in)`` and multiple ``(n_f, n_out)`` coherence.

    The segment length gives the FRF's line spacing when the record holds at least two
    such segments, else the longest power of two that gives eight. The last value is
    the median over the band of the input cross-spectral matrix's condition number.
    """
    from shakerlab.twr.estimate import cross_spectra, multiple_coherence, ordinary_coherence

    fs = x.sample_rate
    n = min(x.n_samples, y.n_samples)
    df = float(np.min(np.diff(f_frf))) if f_frf.size > 1 else 0.0
    nper = round(fs / df) if df > 0 else 0
    if not 16 <= nper <= n // 2:
        nper = 2 ** int(math.floor(math.log2(max(16, n // 8))))
    spec = cross_spectra(x[:n], y[:n], nperseg=nper)
    fc = np.asarray(spec.frequencies)
    sel = (fc >= band[0]) & (fc <= band[1])
    cond = float(np.median(np.linalg.cond(spec.gxx[sel]))) if np.any(sel) else math.inf
    return fc, ordinary_coherence(spec), multiple_coherence(spec), cond


def _frf_unit(out_unit: str, in_unit: str) -> str:
    o, i = _unit_label(out_unit), _unit_label(in_unit)
    if out_unit and in_unit:
        return f"({o})/{i}" if "/" in o else f"{o}/{i}"
    return "-"


def _fig_frf_magnitude(run: _Run, frf: _FrfView, dpi: int) -> Figure:
    n_f, n_out, n_in = frf.H.shape
    fmax = _fmax(run, float(frf.frequencies[-1]))
    sel = (frf.frequencies > 0) & (frf.frequencies <= fmax)
    mag = np.abs(frf.H[sel])
    fig = _new_figure(2.25 * n_in + 1.2, 1.75 * n_out + 1.1, dpi)
    axes = _axes(fig, n_out, n_in, sharex=True, sharey=True, left=1.15, top=0.7, bottom=0.55,
                 wspace=0.08, hspace=0.1)
    positive = mag[mag > 0]
    lo = float(np.percentile(positive, 1)) if positive.size else 1e-6
    hi = float(positive.max()) if positive.size else 1.0
    dominant = set(_dominant_pairs(run, frf))
    for i in range(n_out):
        for j in range(n_in):
            ax = axes[i][j]
            _shade_outside_band(ax, run.band, fmax)
            ax.semilogy(frf.frequencies[sel], mag[:, i, j],
                        color=_RESPONSE_COLOR if (i, j) in dominant else _TARGET_COLOR, lw=0.9)
            ax.set_xlim(0.0, fmax)
            ax.set_ylim(lo / 2, hi * 2)
            ax.grid(True, alpha=0.3)
            ax.tick_params(labelsize=7)
            if i == 0:
                ax.set_title(f"drive {frf.inputs[j]}", fontsize=9)
            if j == 0:
                ax.set_ylabel(f"{frf.outputs[i]}\n|H| [{_frf_unit(frf.output_units[i], frf.input_units[j])}]",
                              fontsize=8)
            if i == n_out - 1:
                ax.set_xlabel("frequency [Hz]", fontsize=8)
    _sparse_ticks(axes[0][0], log_y=True)     # after semilogy, which resets the locators
    fig.suptitle("FRF magnitude |H(f)|: response (rows) / drive (columns)", fontsize=11)
    return fig


def _dominant_pairs(run: _Run, frf: _FrfView) -> list[tuple[int, int]]:
    """Per output ``i``, ``(i, j)`` with ``j`` the drive of largest mean ``|H_ij|`` in the band."""
    sel = (frf.frequencies >= run.band[0]) & (frf.frequencies <= run.band[1])
    if not np.any(sel):
        sel = np.ones(frf.frequencies.size, dtype=bool)
    mean = np.mean(np.abs(frf.H[sel]), axis=0)          # (n_out, n_in)
    return [(i, int(np.argmax(mean[i]))) for i in range(mean.shape[0])]


def _fig_frf_phase(run: _Run, frf: _FrfView, dpi: int) -> Figure:
    n_f, n_out, n_in = frf.H.shape
    pairs = _dominant_pairs(run, frf)
    fmax = _fmax(run, float(frf.frequencies[-1]))
    sel = (frf.frequencies > 0) & (frf.frequencies <= fmax)
    rows, cols = _grid(len(pairs))
    fig = _new_figure(4.6 * cols, 2.9 * rows + 0.3, dpi)
    axes = _axes(fig, rows, cols, sharex=True, sharey=True, left=0.8, top=0.35, hspace=0.3)
    for k, (i, j) in enumerate(pairs):
        ax = axes[k // cols][k % cols]
        _shade_outside_band(ax, run.band, fmax)
        ax.plot(frf.frequencies[sel], np.degrees(np.angle(frf.H[sel, i, j])), ".", ms=2,
                color=_RESPONSE_COLOR)
        ax.set_xlim(0.0, fmax)
        ax.set_ylim(-185, 185)
        ax.set_yticks([-180, -90, 0, 90, 180])
        ax.set_title(f"{frf.inputs[j]} → {frf.outputs[i]}", fontsize=10)
        ax.set_ylabel("phase [deg]")
        ax.grid(True, alpha=0.3)
        if k // cols == rows - 1:
            ax.set_xlabel("frequency [Hz]")
    for k in range(len(pairs), rows * cols):
        axes[k // cols][k % cols].set_visible(False)
    return fig


def _fig_multiple_coherence(run: _Run, frf: _FrfView, dpi: int) -> Figure | None:
    if frf.multiple is None:
        return None
    import matplotlib as mpl

    f = frf.multiple_frequencies
    fmax = _fmax(run, float(f[-1]))
    sel = (f > 0) & (f <= fmax)
    fig = _new_figure(11.0, 4.0, dpi)
    ax = _axes(fig, 1, 1, top=0.2)[0][0]
    _shade_outside_band(ax, run.band, fmax)
    cmap = mpl.colormaps["tab10"]
    for i, name in enumerate(frf.outputs):
        ax.plot(f[sel], frf.multiple[sel, i], lw=1.0, color=cmap(i % 10), label=name)
    ax.set_xlim(0.0, fmax)
    ax.set_ylim(0.0, 1.05)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("multiple coherence γ² [-]")
    ax.grid(True, alpha=0.35)
    ax.legend(title="response", ncols=min(6, len(frf.outputs)), fontsize=8, loc="lower left")
    return fig


def _fig_coherence_matrix(run: _Run, frf: _FrfView, dpi: int) -> Figure | None:
    if frf.coherence is None:
        return None
    f = frf.coherence_frequencies
    n_out, n_in = frf.coherence.shape[1:]
    fmax = _fmax(run, float(f[-1]))
    sel = (f > 0) & (f <= fmax)
    fig = _new_figure(2.25 * n_in + 1.0, 1.6 * n_out + 1.1, dpi)
    axes = _axes(fig, n_out, n_in, sharex=True, sharey=True, left=0.95, top=0.7, bottom=0.55,
                 wspace=0.08, hspace=0.1)
    dominant = set(_dominant_pairs(run, frf))
    for i in range(n_out):
        for j in range(n_in):
            ax = axes[i][j]
            _shade_outside_band(ax, run.band, fmax)
            ax.plot(f[sel], frf.coherence[sel, i, j], lw=0.8,
                    color=_RESPONSE_COLOR if (i, j) in dominant else _TARGET_COLOR)
            ax.set_xlim(0.0, fmax)
            ax.set_ylim(0.0, 1.05)
            ax.grid(True, alpha=0.3)
            ax.tick_params(labelsize=7)
            if i == 0:
                ax.set_title(f"drive {frf.inputs[j]}", fontsize=9)
            if j == 0:
                ax.set_ylabel(f"{frf.outputs[i]}\nγ² [-]", fontsize=8)
            if i == n_out - 1:
                ax.set_xlabel("frequency [Hz]", fontsize=8)
    _sparse_ticks(axes[0][0], log_y=False)
    fig.suptitle("Ordinary coherence γ²(f): response (rows) / drive (columns)", fontsize=11)
    return fig


def _fig_uncertainty(run: _Run, frf: _FrfView, dpi: int) -> Figure | None:
    if frf.noise_variance is None and frf.distortion_variance is None:
        return None
    import matplotlib as mpl

    f = frf.frequencies
    fmax = _fmax(run, float(f[-1]))
    sel = (f > 0) & (f <= fmax)
    pairs = _dominant_pairs(run, frf)
    fig = _new_figure(11.0, 4.2, dpi)
    ax = _axes(fig, 1, 1, top=0.2)[0][0]
    _shade_outside_band(ax, run.band, fmax)
    cmap = mpl.colormaps["tab10"]
    mag = np.abs(frf.H[sel])
    with np.errstate(divide="ignore", invalid="ignore"):
        for k, (i, j) in enumerate(pairs):
            for var, ls, what in ((frf.noise_variance, "-", "noise"),
                                  (frf.distortion_variance, "--", "non-linear distortion")):
                if var is not None:
                    ax.semilogy(f[sel], np.sqrt(var[sel, i, j]) / mag[:, i, j], ls=ls, lw=0.9,
                                color=cmap(k % 10), label=f"{frf.inputs[j]} → {frf.outputs[i]}, {what}")
    ax.set_xlim(0.0, fmax)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("standard deviation / |H| [-]")
    ax.grid(True, which="major", alpha=0.35)
    ax.legend(fontsize=7, ncols=3, loc="upper left")
    return fig


def _fig_singular_values(run: _Run, frf: _FrfView, dpi: int) -> Figure:
    import matplotlib as mpl

    f = frf.frequencies
    fmax = _fmax(run, float(f[-1]))
    sel = (f > 0) & (f <= fmax)
    sv = frf.singular[sel]
    fig = _new_figure(11.0, 6.4, dpi)
    ax1, ax2 = _axes(fig, 2, 1, sharex=True, top=0.2, hspace=0.08,
                     gridspec_kw={"height_ratios": [3, 2]})[:, 0]
    cmap = mpl.colormaps["viridis"]
    k = sv.shape[1]
    unit = _frf_unit(frf.output_units[0], frf.input_units[0]) if frf.output_units else "-"
    same_units = len(set(frf.output_units)) <= 1 and len(set(frf.input_units)) <= 1
    for m in range(k):
        ax1.semilogy(f[sel], sv[:, m], lw=1.0, color=cmap(m / max(1, k - 1)), label=f"σ{m + 1}")
    with np.errstate(divide="ignore", invalid="ignore"):
        cond = sv[:, 0] / sv[:, -1]
    ax2.semilogy(f[sel], cond, color="k", lw=1.0)
    for ax in (ax1, ax2):
        _shade_outside_band(ax, run.band, fmax)
        ax.grid(True, which="both", alpha=0.3)
        ax.set_xlim(0.0, fmax)
    ax1.set_ylabel(f"singular value [{unit if same_units else 'mixed units'}]")
    ax1.legend(ncols=k, fontsize=8, loc="lower left")
    ax2.set_ylabel("condition number [-]")
    ax2.set_xlabel("frequency [Hz]")
    return fig


# =========================================================================== tables
def _flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    if isinstance(obj, Mapping):
        for k, v in obj.items():
            key = f"{prefix}.{k}" if prefix else str(k)
            if isinstance(v, Mapping):
                out.update(_flatten(v, key))
            else:
                out[key] = v
    return out


_GROUP_ALIASES: dict[str, tuple[str, ...]] = {
    "channels": ("channels", "per_channel", "channel"),
    "dofs": ("dofs", "per_dof", "dof", "DOFs"),
}


def _canonical(key: str) -> str:
    """Known indicator spellings (explanatory suffix dropped) -> the name used here."""
    return _KEY_ALIASES.get(key.split(" (")[0].strip(), key)


def _is_number(v: Any) -> TypeGuard[int | float]:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _pivot(metric_major: Mapping[str, Any], names: Sequence[str]) -> dict[str, dict[str, Any]]:
    """``{metric: {name: value}}`` (one nesting level more allowed) to ``{name: {metric: value}}``."""
    known = set(names)
    entries: dict[str, dict[str, Any]] = {n: {} for n in names}
    for key, v in metric_major.items():
        if not isinstance(v, Mapping) or not v:
            continue
        if set(v) <= known:
            for n, x in v.items():
                entries[n][_canonical(str(key))] = x
        elif all(isinstance(sub, Mapping) and set(sub) <= known for sub in v.values()):
            for sub_key, sub in v.items():
                for n, x in sub.items():
                    entries[n][f"{_canonical(str(key))} {sub_key}"] = x
    return {n: m for n, m in entries.items() if m}


def _indicator_group(ind: Mapping[str, Any], group: str,
                     names: Sequence[str] = ()) -> dict[str, dict[str, Any]]:
    """``{name: {metric: value}}`` of the channel or DOF entries of an indicators object.

    Accepted layouts, under ``channels``/``per_channel`` (``dofs``/``per_dof``):

    * a list of objects with ``name`` and metrics (the ``replicate --json`` schema);
    * a mapping ``name -> {metric: value}``;
    * a metric-major object ``{metric: {name: value}, "channels": [names], ...}``
      (:meth:`shakerlab.twr.indicators.Indicators.to_dict`), also at the top level, where
      ``channels`` is then the list of names (taken as the DOF group when they are DOFs).

    Metric keys lose their explanatory suffix (``"rms_ratio (sqrt(...))"``) and known
    aliases map to ``rms_error_ratio``, ``energy_error_ratio``, ``rms_response_ratio``,
    ``energy_response_ratio``.
    """
    entries = _primary_group(ind, group, names)
    # metric-major objects nested elsewhere (e.g. the engine's full indicators beside the
    # rows of the replicate JSON) add the metrics the rows lack, for the same channels
    want = set(entries) or set(names)
    all_aliases = {a for al in _GROUP_ALIASES.values() for a in al}
    for key, v in ind.items():
        if key in all_aliases or not isinstance(v, Mapping):
            continue
        nm = next((v[x] for x in ("channels", "names") if _is_name_list(v.get(x))), None)
        if nm is None or not want or set(nm) != want:
            continue
        for name, metrics in _pivot(v, nm).items():
            row = entries.setdefault(name, {})
            for k, x in metrics.items():
                row.setdefault(k, x)
    return entries


def _primary_group(ind: Mapping[str, Any], group: str, names: Sequence[str]) -> dict[str, dict[str, Any]]:
    raw = next((ind[a] for a in _GROUP_ALIASES[group] if a in ind), None)
    if raw is None and group == "dofs":
        top = ind.get("channels")
        if _is_name_list(top) and set(top) <= set(_DOF_NAMES):
            raw = top
    if _is_name_list(raw):       # the indicators object itself is metric-major
        return _pivot(ind, raw)
    entries: dict[str, dict[str, Any]] = {}
    if isinstance(raw, Mapping):
        inner = next((raw[k] for k in ("channels", "names", "dofs") if _is_name_list(raw.get(k))), None)
        if inner is not None:
            return _pivot(raw, inner)
        values = [v for v in raw.values() if isinstance(v, Mapping)]
        hint = set(names)
        if hint and values and all(set(v) <= hint for v in values) and not set(raw) <= hint:
            return _pivot(raw, list(names))
        for name, v in raw.items():
            if isinstance(v, Mapping):
                entries[str(name)] = {_canonical(k): x for k, x in _flatten(v).items()}
    elif isinstance(raw, Sequence) and not isinstance(raw, str):
        for item in raw:
            if isinstance(item, Mapping) and "name" in item:
                flat = _flatten({k: v for k, v in item.items() if k != "name"})
                entries[str(item["name"])] = {_canonical(k): x for k, x in flat.items()}
    return entries


def _group_scalars(ind: Mapping[str, Any], group: str) -> dict[str, Any]:
    """Scalar indicators of a metric-major group object (``worst_rms_ratio`` etc.)."""
    raw = next((ind[a] for a in _GROUP_ALIASES[group] if a in ind), None)
    if not isinstance(raw, Mapping):
        return {}
    return {str(k): v for k, v in raw.items() if _is_number(v) or isinstance(v, str)}


def _is_name_list(v: Any) -> TypeGuard[Sequence[str]]:
    return isinstance(v, (list, tuple)) and bool(v) and all(isinstance(x, str) for x in v)


def _rms_error(metrics: Mapping[str, Any]) -> float | None:
    v = metrics.get("rms_error_ratio")
    if _is_number(v):
        return float(v)
    e = metrics.get("energy_error_ratio")
    return math.sqrt(float(e)) if _is_number(e) and e >= 0 else None


def _fmt(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return str(v)
        a = abs(v)
        if a == 0:
            return "0"
        if a >= 1e5 or a < 1e-3:
            return f"{v:.3e}"
        return f"{v:.4g}"
    if isinstance(v, (list, tuple)):
        if len(v) <= 8 and all(isinstance(x, (int, float, str, bool)) or x is None for x in v):
            return "[" + ", ".join(_fmt(x) for x in v) + "]"
        return f"({len(v)} values)"
    return str(v)


def _esc(v: Any) -> str:
    return html.escape(_fmt(v) if not isinstance(v, str) else v)


def _kv_table(items: Iterable[tuple[str, Any]], cls: str = "kv") -> str:
    rows = "".join(f"<tr><th>{html.escape(k)}</th><td>{_esc(v)}</td></tr>" for k, v in items)
    return f'<table class="{cls}">{rows}</table>'


def _metric_label(key: str) -> str:
    return _METRIC_LABELS.get(key, key.replace("_", " "))


def _metrics_table(entries: Mapping[str, Mapping[str, Any]], tolerance: float,
                   labels: Mapping[str, str] | None = None, strip: str = "") -> str:
    entries = {n: m for n, m in entries.items() if m}
    if not entries:
        return ""
    keys: list[str] = []
    for m in entries.values():
        for k in m:
            if k not in keys:
                keys.append(k)
    if "weighting" in keys and "weightings" in keys:
        keys.remove("weightings")
    known = [k for k in _METRIC_LABELS if k in keys]
    keys = known + [k for k in keys if k not in known]
    head = "<tr><th>name</th>" + "".join(
        f"<th>{html.escape(_metric_label(k.removeprefix(strip)))}</th>" for k in keys) + "</tr>"
    body = []
    for name, m in entries.items():
        cells = []
        for k in keys:
            v = m.get(k)
            cls = ""
            if k == "rms_error_ratio" and _is_number(v):
                cls = ' class="ok"' if v <= tolerance else ' class="bad"'
            cells.append(f"<td{cls}>{_esc(v)}</td>")
        label = (labels or {}).get(name, name)
        body.append(f"<tr><th>{html.escape(label)}</th>{''.join(cells)}</tr>")
    return f'<div class="scroll"><table class="grid">{head}{"".join(body)}</table></div>'


@dataclass
class _ComfortRow:
    label: str
    unit_rms: str
    unit_vdv: str
    values: dict[str, float | None]     #: keys rms_t, rms_r, vdv_t, vdv_r, vdv5_t, vdv5_r


@dataclass
class _Comfort:
    rows: list[_ComfortRow]
    source: str
    columns: list[tuple[str, str]]      #: (key, header)


def _comfort_from_indicators(ind: Mapping[str, Any]) -> dict[str, dict[str, float]] | None:
    """Per DOF ``{rms_t, rms_r, vdv_t, vdv_r}`` found in the DOF entries of the indicators."""
    found: dict[str, dict[str, float]] = {}
    for name, metrics in _indicator_group(ind, "dofs", _DOF_NAMES).items():
        vals: dict[str, float] = {}
        for key, v in metrics.items():
            if not isinstance(v, (int, float)) or isinstance(v, bool):
                continue
            tokens = set(re.split(r"[._\s]+", key.lower()))
            if tokens & {"ratio", "error", "err", "crest", "mtvv", "reference", "ref"}:
                continue
            side = "t" if "target" in tokens else "r" if "response" in tokens else None
            if side is None:
                continue
            if "vdv" in tokens:
                vals[f"vdv_{side}"] = float(v)
            elif ("rms" in tokens and ("weighted" in tokens or "w" in tokens)) or \
                    tokens & {"wrms", "effrms", "aw", "effective"}:
                vals[f"rms_{side}"] = float(v)
        if {"rms_t", "rms_r"} <= vals.keys() or {"vdv_t", "vdv_r"} <= vals.keys():
            found[name] = vals
    return found or None


def _comfort_table(run: _Run, dofs: _Spectra | None) -> _Comfort | None:
    from shakerlab import comfort as cm

    record = run.final_record
    rms_unit = {"x": "m/s²", "y": "m/s²", "z": "m/s²"}
    vdv_unit = {"x": "m/s^1.75", "y": "m/s^1.75", "z": "m/s^1.75"}

    def units(d: str) -> tuple[str, str]:
        return rms_unit.get(d, "rad/s²"), vdv_unit.get(d, "rad/s^1.75")

    if record is not None:
        stored = _comfort_from_indicators(record.indicators)
        if stored is not None:
            rows: list[_ComfortRow] = []
            for d in [n for n in _DOF_NAMES if n in stored] + [n for n in stored if n not in _DOF_NAMES]:
                ur, uv = units(d)
                rows.append(_ComfortRow(_DOF_LABELS.get(d, d), ur, uv, dict(stored[d])))
                if d == "z" and all(a in stored for a in ("x", "y", "z")):
                    s: dict[str, float | None] = {}
                    for side in ("t", "r"):
                        wr = [stored[a][f"rms_{side}"] for a in "xyz" if f"rms_{side}" in stored[a]]
                        wv = [stored[a][f"vdv_{side}"] for a in "xyz" if f"vdv_{side}" in stored[a]]
                        s[f"rms_{side}"] = float(cm.combined_rms(wr[0], wr[1], wr[2])) if len(wr) == 3 else None
                        s[f"vdv_{side}"] = float(cm.combined_vdv(wv[0], wv[1], wv[2])) if len(wv) == 3 else None
                    rows.append(_ComfortRow("∑ (eq. 2.5 / 3.2)", "m/s²", "m/s^1.75", s))
            return _Comfort(rows, f"{run.final_label} indicators; ∑ by eq. 2.5 (RMS) and eq. 3.2 (VDV)",
                            [("rms", "weighted RMS"), ("vdv", "VDV")])
    if dofs is None or dofs.final is None:
        return None
    try:
        # band-limited alike, as the engine's indicators: gravity's DC in a measured
        # response would otherwise start the weighting filters with a step
        ct = cm.dof_comfort(_band_limited(dofs.target, run.band) or dofs.target)
        cr = cm.dof_comfort(_band_limited(dofs.final, run.band) or dofs.final)
    except Exception as exc:
        run.notes.append(f"Comfort values could not be computed ({_one_line(exc)}).")
        return None
    rows = []
    for d in _DOF_NAMES:
        try:
            vt, vr = ct.row(d), cr.row(d)
        except Exception:
            continue
        ur, uv = units(d)
        rows.append(_ComfortRow(f"{_DOF_LABELS[d]} ({vt.weighting})", ur, uv, {
            "rms_t": vt.rms, "rms_r": vr.rms, "vdv_t": vt.vdv, "vdv_r": vr.vdv,
            "vdv5_t": vt.vdv_reference, "vdv5_r": vr.vdv_reference}))
        if d == "z" and ct.combined_rms is not None and cr.combined_rms is not None:
            rows.append(_ComfortRow("∑ (eq. 2.5 / 3.2)", "m/s²", "m/s^1.75", {
                "rms_t": ct.combined_rms, "rms_r": cr.combined_rms,
                "vdv_t": ct.combined_vdv, "vdv_r": cr.combined_vdv,
                "vdv5_t": ct.combined_vdv_reference, "vdv5_r": cr.combined_vdv_reference}))
    ref_min = ct.reference_duration / 60.0
    return _Comfort(rows, f"computed with shakerlab.comfort.dof_comfort from the target and the "
                    f"{run.final_label} response, both band-limited to {_band_text(run.band)} "
                    f"(ISO 2631-1 weightings; record {ct.duration:.4g} s)",
                    [("rms", "weighted RMS"), ("vdv", "VDV over the record"),
                     ("vdv5", f"VDV scaled to {ref_min:g} min")])


def _comfort_html(c: _Comfort | None) -> str:
    if c is None:
        return "<p>No comfort values: the run holds no DOF view of target and response.</p>"
    head1 = "<tr><th rowspan=2>DOF</th>" + "".join(
        f"<th colspan=3>{html.escape(h)}</th>" for _, h in c.columns) + "</tr>"
    head2 = "<tr>" + "<th>target</th><th>response</th><th>ratio</th>" * len(c.columns) + "</tr>"
    body = []
    for row in c.rows:
        cells = []
        for key, _ in c.columns:
            t, r = row.values.get(f"{key}_t"), row.values.get(f"{key}_r")
            ratio = r / t if (t and r is not None) else None
            cells.append(f"<td>{_esc(t)}</td><td>{_esc(r)}</td><td>{_esc(ratio)}</td>")
        cls = ' class="sum"' if row.label.startswith("∑") else ""
        units = f"{row.unit_rms}, {row.unit_vdv}"
        body.append(f"<tr{cls}><th>{html.escape(row.label)}<br><small>{html.escape(units)}</small></th>"
                    f"{''.join(cells)}</tr>")
    return (f'<table class="grid comfort">{head1}{head2}{"".join(body)}</table>'
            f'<p class="note">Source: {html.escape(c.source)}.</p>')


# =========================================================================== page
_CSS = """
body{font-family:-apple-system,"Segoe UI",Helvetica,Arial,sans-serif;margin:0 auto;max-width:1320px;
padding:16px 28px;color:#1b1b1b;background:#fff;font-size:14px;line-height:1.4}
h1{font-size:24px;margin:8px 0 4px}h2{font-size:18px;margin:28px 0 8px;border-bottom:2px solid #d8dde6;
padding-bottom:3px}h3{font-size:15px;margin:16px 0 6px}
.status{display:inline-block;padding:3px 10px;border-radius:4px;font-weight:600;color:#fff}
.status.good{background:#237a3b}.status.bad{background:#b42318}.status.neutral{background:#5f6b7a}
table{border-collapse:collapse;margin:6px 0 10px}th,td{border:1px solid #cfd5de;padding:3px 8px;
text-align:left;vertical-align:top}table.grid td{text-align:right;font-variant-numeric:tabular-nums}
table.grid th{background:#f1f4f8}table.kv th{background:#f1f4f8;font-weight:600;white-space:nowrap}
td.ok{background:#e3f4e6}td.bad{background:#fbe3e1}tr.sum th,tr.sum td{font-weight:700;background:#f7f7f2}
.cols{display:flex;flex-wrap:wrap;gap:28px}.cols>div{flex:1 1 420px}
.scroll{overflow-x:auto}figure{margin:10px 0 22px}figure img{max-width:100%;height:auto;border:1px solid #e2e6ec}
figcaption{color:#444;font-size:13px;margin-top:4px}.note{color:#555;font-size:13px}
small{color:#666;font-weight:400}code{background:#f3f3f3;padding:0 3px}
details{margin:24px 0 8px;border:1px solid #d8dde6;border-radius:4px;padding:4px 12px}
details>summary{cursor:pointer;font-size:17px;font-weight:600;padding:4px 0}
"""


def _html_page(run: _Run, channels: _Spectra, dofs: _Spectra | None, err: _ErrorHistory,
               frf: _FrfView | None, comfort: _Comfort | None,
               figures: Mapping[str, _Figure | None]) -> str:
    a = run.attrs
    rig_name = run.rig.name if run.rig is not None else "(rig not loadable)"
    status = str(a.get("status", ""))
    converged = None
    if run.verification is not None:
        converged = bool(run.verification.indicators.get("converged"))
    elif status in ("converged", "not converged"):
        converged = status == "converged"
    badge_cls = "neutral" if converged is None else ("good" if converged else "bad")
    badge_txt = status or "unknown"
    reason = (run.verification.indicators.get("reason") if run.verification is not None else None) \
        or a.get("reason") or ""
    generated = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    header = [
        ("rig", rig_name),
        ("run file", str(run.path)),
        ("status", status),
        ("converged", "–" if converged is None else ("yes" if converged else "no")),
        ("reason", reason or "–"),
        ("iterations (complete)", len(run.iterations)),
        ("tolerance (true RMS error ratio)", run.tolerance),
        ("replication band", f"{_band_text(run.band)} (from {run.band_source})"),
        ("target", f"{channels.target.n_channels} channels ({', '.join(channels.target.names)}), "
                   f"{channels.target.sample_rate:g} Hz, {channels.target.duration:.4g} s"),
        ("software version (run)", a.get("software_version", "–")),
        ("software version (report)", __version__),
        ("created", a.get("created", "–")),
        ("updated", a.get("updated", "–")),
        ("verification", run.verification.timestamp if run.verification is not None else "–"),
        ("report generated", generated),
    ]
    parts: list[str] = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>shakerlab replication report – {html.escape(rig_name)}</title>",
        f"<style>{_CSS}</style></head><body>",
        f"<h1>Replication report: {html.escape(rig_name)}</h1>",
        f'<p><span class="status {badge_cls}">{html.escape(badge_txt)}</span> '
        f"{html.escape(reason)}</p>",
    ]
    # the verdict, the per-DOF table, the figures; the rest below, the details collapsed
    dof_part: list[str] = []
    other_part: list[str] = []
    final = run.final_record
    if final is not None:
        note = (f'<p class="note">From the {html.escape(run.final_label)} indicators, band '
                f"{html.escape(_band_text(run.band))}; green: true RMS error ratio within "
                f"the tolerance {run.tolerance:g}, red: above it.</p>")
        hints = {"channels": tuple(channels.target.names), "dofs": _DOF_NAMES}
        scalars: dict[str, Any] = {
            k: v for k, v in final.indicators.items()
            if (_is_number(v) or isinstance(v, (str, bool))) and k not in ("converged", "reason")}
        any_entries = False
        for title, group, labels in (("Per DOF", "dofs", _DOF_LABELS), ("Per channel", "channels", None)):
            entries = _indicator_group(final.indicators, group, hints[group])
            scalars.update({f"{group}: {k}": v for k, v in _group_scalars(final.indicators, group).items()})
            if not entries:
                continue
            any_entries = True
            main = {n: {k: v for k, v in m.items() if not k.startswith("psd_error_db")}
                    for n, m in entries.items()}
            psd = {n: {k: v for k, v in m.items() if k.startswith("psd_error_db")} for n, m in entries.items()}
            (dof_part if group == "dofs" else other_part).extend([f"<h3>{title}</h3>", _metrics_table(main, run.tolerance, labels)])
            if any(psd.values()):
                other_part += [f"<h3>{title}: PSD error per band, 10 log10(P_response/P_target) [dB]</h3>",
                               _metrics_table(psd, run.tolerance, labels, strip="psd_error_db ")]
        if scalars:
            other_part += ["<h3>Other indicators</h3>", _kv_table(scalars.items())]
        if not any_entries:
            computed = {n: {"rms_error_ratio": pts[-1][1]} for n, pts in err.values["channels"].items()}
            dof_part += ["<p>The stored indicators hold no per-channel entries; true RMS error ratio "
                         "computed from target and response:</p>", _metrics_table(computed, run.tolerance)]
        parts += ["<h2>Final error indicators</h2>", note, *dof_part]
    else:
        parts += ["<h2>Final error indicators</h2>", "<p>No iteration in the run file.</p>"]

    parts.append("<h2>Spectra</h2>")
    parts += [_figure_html(figures.get("psd_channels")), _figure_html(figures.get("psd_dofs"))]
    parts.append("<h2>Time domain</h2>")
    parts.append(_figure_html(figures.get("time")))
    parts.append("<h2>Convergence</h2>")
    parts.append(_figure_html(figures.get("errors")))
    if err.computed:
        parts.append('<p class="note">Where the stored indicators lacked the true RMS error ratio '
                     f"({', '.join(sorted(err.computed))}), it was computed from the stored target "
                     "and response, band-limited alike.</p>")
    parts.append(_iteration_table(run, err))
    if other_part:
        parts += ["<h2>Further indicators</h2>", *other_part]

    parts.append("<h2>Comfort values (target against response)</h2>")
    parts.append(_comfort_html(comfort))

    parts += ["<details><summary>Run, settings and identification details</summary>",
              '<div class="cols"><div><h3>Run</h3>', _kv_table(header), "</div>",
              "<div><h3>Settings</h3>", _kv_table(_flatten(run.settings).items()) if run.settings else "<p>–</p>"]
    if run.identification is not None:
        parts += ["<h3>Identification</h3>", _kv_table(_flatten(run.identification[3]).items())]
    parts.append("</div></div></details>")
    parts.append("<details><summary>Identification: FRF, coherence, singular values</summary>")
    if frf is None:
        parts.append("<p>No FRF in the run file.</p>")
    else:
        n_f, n_out, n_in = frf.H.shape
        df = float(frf.frequencies[1] - frf.frequencies[0]) if n_f > 1 else float("nan")
        parts.append(f'<p class="note">{n_out} responses × {n_in} drives, {n_f} lines, '
                     f"Δf = {df:.4g} Hz.</p>")
        for key in ("frf_mag", "frf_phase", "coh_mult", "coh_matrix", "uncertainty", "sv"):
            parts.append(_figure_html(figures.get(key)))
    parts.append("</details>")
    if run.notes:
        parts.append("<h2>Notes</h2><ul>" + "".join(f"<li>{html.escape(n)}</li>" for n in run.notes)
                     + "</ul>")
    parts.append(f'<p class="note">Generated by shakerlab {html.escape(__version__)} at '
                 f"{html.escape(generated)}.</p></body></html>")
    return "\n".join(p for p in parts if p)


def _iteration_table(run: _Run, err: _ErrorHistory) -> str:
    records = list(run.iterations) + ([run.verification] if run.verification is not None else [])
    if not records:
        return ""
    extra: list[str] = []
    for rec in records:
        for k, v in rec.indicators.items():
            if (_is_number(v) or isinstance(v, (str, bool))) and k not in ("converged", "reason", "iteration") \
                    and k not in extra:
                extra.append(k)
    head = ("<tr><th>iteration</th><th>timestamp</th><th>worst channel</th>"
            "<th>max true RMS error ratio (channels)</th><th>worst DOF</th>"
            "<th>max true RMS error ratio (DOFs)</th>"
            + "".join(f"<th>{html.escape(k.replace('_', ' '))}</th>" for k in extra) + "</tr>")
    rows = []
    for rec in records:
        x = err.verification_x if rec is run.verification else rec.index
        label = "verification" if rec is run.verification else str(rec.index)
        cells = [f"<th>{label}</th><td>{html.escape(rec.timestamp)}</td>"]
        for group in ("channels", "dofs"):
            vals = {n: v for n, pts in err.values[group].items() for (px, v) in pts if px == x}
            if vals:
                worst = max(vals, key=lambda n: vals[n])
                cls = "ok" if vals[worst] <= run.tolerance else "bad"
                cells.append(f"<td>{html.escape(_DOF_LABELS.get(worst, worst) if group == 'dofs' else worst)}"
                             f'</td><td class="{cls}">{_esc(vals[worst])}</td>')
            else:
                cells.append("<td>–</td><td>–</td>")
        cells += [f"<td>{_esc(rec.indicators.get(k))}</td>" for k in extra]
        rows.append(f"<tr>{''.join(cells)}</tr>")
    return f'<h3>Iterations</h3><div class="scroll"><table class="grid">{head}{"".join(rows)}</table></div>'


def _figure_html(fig: _Figure | None) -> str:
    if fig is None:
        return ""
    return (f'<figure><img src="{html.escape(fig.filename)}" alt="{html.escape(fig.title)}">'
            f"<figcaption><b>{html.escape(fig.title)}.</b> {html.escape(fig.caption)}</figcaption></figure>")


def _band_text(band: tuple[float, float]) -> str:
    return f"{band[0]:g}–{band[1]:g} Hz"


def _psd_caption(run: _Run, sp: _Spectra) -> str:
    f_res = sp.target.sample_rate / _welch_nperseg(sp.target.n_samples, sp.target.sample_rate)
    lines = "target (blue)"
    if sp.final is not None:
        lines += f", {run.final_label} response (red), its error (grey)"
    if sp.initial is not None:
        lines += ", iteration 1 response (light red)"
    return (f"Welch PSD, Hann window, 50 % overlap, resolution {f_res:.3g} Hz: {lines}; "
            f"shaded: outside the replication band {_band_text(run.band)}.")


def _time_caption(run: _Run, sp: _Spectra, window: float) -> str:
    i0, i1 = _energy_window(_band_limited(sp.target, run.band) or sp.target, window)
    fs = sp.target.sample_rate
    return (f"{(i1 - i0) / fs:.3g} s window from t = {i0 / fs:.3g} s of the target (where it carries most "
            f"energy), target and response band-limited alike to {_band_text(run.band)}: target (blue), "
            f"{run.final_label} response (red, dashed)"
            + (", iteration 1 response (light red)." if sp.initial is not None else "."))


# =========================================================================== helpers
def _atomic_write(dest: Path, data: bytes) -> None:
    from shakerlab.atomic import atomic_write_bytes

    atomic_write_bytes(dest, data)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__

