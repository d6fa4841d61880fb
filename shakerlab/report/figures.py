"""The report's figures: matplotlib figures (no pyplot, no display) saved as PNG files."""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from shakerlab.atomic import atomic_write_bytes
from shakerlab.report.model import _DOF_LABELS, _Run, _Spectra
from shakerlab.report.numerics import _band_limited, _energy_window, _ErrorHistory, _FrfView, _psd

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

FloatArray = NDArray[np.float64]

#: highest frequency the spectra are drawn to, unless the band reaches further, Hz
PLOT_FMAX: float = 40.0

_TARGET_COLOR = "#1f4fbf"
_RESPONSE_COLOR = "#c81e1e"
_INITIAL_COLOR = "#f0a8a8"
_ERROR_COLOR = "#555555"


@dataclass(frozen=True)
class _Figure:
    """A figure written into the report folder, with its title and caption."""

    filename: str
    title: str
    caption: str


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
    atomic_write_bytes(out / filename, buf.getvalue())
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
