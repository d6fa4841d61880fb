"""Replication report: one self-contained HTML page plus PNG figures from a run file.

The package's modules: :mod:`~shakerlab.report.model` (the run file as the report shows
it), :mod:`~shakerlab.report.numerics` (PSDs, error history, FRF view, comfort table),
:mod:`~shakerlab.report.figures` (the PNG figures) and :mod:`~shakerlab.report.page`
(the HTML).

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
the indicators per channel (every indicator the run file stores) and the comfort table; the
run's header (rig, band, tolerance, software version, timestamps), the settings, the
identification summary and the identification figures come last, collapsed. The comfort
table (weighted r.m.s. and VDV of target and response per DOF, with the
combined values of thesis eq. 2.5 and 3.2; from the indicators when they carry them,
otherwise computed with :func:`shakerlab.comfort.dof_comfort`).

Indicator values are the run file's (typed :class:`~shakerlab.twr.indicators.Indicators`
per channel and per DOF of every iteration and of the verification play). A played record longer than the target (lead-in and lead-out pads) is cut to the target's
span the run file stores (else at the lag of best cross-correlation); time overlay and comfort values use target and
response band-limited alike to the replication band (which also removes gravity's DC).

Every file is written to a temporary file beside it and renamed; ``index.html`` is
written last, so an interrupted report never references a missing figure.

:func:`write_comparison_report` writes the same kind of page for one response against
its target (``shakerlab compare --report``): the indicator tables, the comfort table,
the PSD and time-overlay figures.
"""


from __future__ import annotations

import html
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING

from shakerlab import __version__
from shakerlab.atomic import atomic_write_bytes
from shakerlab.report.figures import (
    _fig_coherence_matrix,
    _fig_errors,
    _fig_frf_magnitude,
    _fig_frf_phase,
    _fig_multiple_coherence,
    _fig_psd,
    _fig_singular_values,
    _fig_time,
    _fig_uncertainty,
    _Figure,
    _save,
)
from shakerlab.report.model import (
    DEFAULT_TOLERANCE,
    _band_text,
    _channel_spectra,
    _dof_spectra,
    _load,
    _Played,
    _Run,
)
from shakerlab.report.numerics import _comfort_table, _error_history, _frf_view
from shakerlab.report.page import (
    _CSS,
    _comfort_html,
    _figure_html,
    _html_page,
    _indicator_sections,
    _kv_table,
    _psd_caption,
    _time_caption,
)
from shakerlab.twr.indicators import DEFAULT_BAND

if TYPE_CHECKING:
    from shakerlab.compare import Comparison
    from shakerlab.rig import Rig

__all__ = ["DEFAULT_BAND", "DEFAULT_TOLERANCE", "write_comparison_report", "write_report"]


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
    err = _error_history(run)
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
    page = _html_page(run, channels, err, frf, comfort, figures)
    index = out / "index.html"
    atomic_write_bytes(index, page.encode("utf-8"))
    return index


def write_comparison_report(comparison: Comparison, out_dir: str | os.PathLike[str], *, rig: Rig | None = None,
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
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    record = _Played(None, comparison.response, comparison.channels, comparison.dofs, "")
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
    lead, rest = _indicator_sections(record, run.tolerance)
    parts += [*lead, *rest]
    parts += ["<h2>Comfort values (target against response)</h2>", _comfort_html(_comfort_table(run, dofs)),
              "<h2>Spectra</h2>", _figure_html(figures["psd_channels"]), _figure_html(figures["psd_dofs"]),
              "<h2>Time domain</h2>", _figure_html(figures["time"]),
              f'<p class="note">Generated by shakerlab {html.escape(__version__)}.</p></body></html>']
    index = out / "index.html"
    atomic_write_bytes(index, "\n".join(p for p in parts if p).encode("utf-8"))
    return index
