"""The report's numbers beyond what the run file stores: PSDs, the overlay window, the
error history, the FRF view with its coherences, and the comfort table."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from shakerlab import comfort as cm
from shakerlab.errors import ShakerlabError, SignalError, one_line
from shakerlab.kinematics import DOF_NAMES, forward, home_lengths
from shakerlab.report.model import _DOF_LABELS, _band_text, _Played, _Run, _Spectra
from shakerlab.sensors import dof_from_sensors
from shakerlab.signals import Channel, TimeHistory
from shakerlab.twr.indicators import band_limit

if TYPE_CHECKING:
    from shakerlab.rig import Rig
    from shakerlab.twr.indicators import Indicators

FloatArray = NDArray[np.float64]


def _band_limited(h: TimeHistory | None, band: tuple[float, float]) -> TimeHistory | None:
    """``h`` band-limited to ``band`` (:func:`shakerlab.twr.indicators.band_limit`: an FFT mask
    over the whole record, as the indicators compare; removes gravity's DC)."""
    if h is None:
        return None
    return h.with_data(band_limit(np.asarray(h.data), h.sample_rate, band))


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


@dataclass
class _ErrorHistory:
    """True RMS error ratio per play: ``values[group][name] = [(x, ratio), ...]`` with
    ``group`` ``"channels"`` or ``"dofs"``; the verification play at ``x = verification_x``."""

    iterations: list[int]
    values: dict[str, dict[str, list[tuple[int, float]]]]
    verification_x: int | None


def _error_history(run: _Run) -> _ErrorHistory:
    """The stored true RMS error ratios of every iteration and of the verification play."""
    records: list[tuple[int, _Played]] = [(r.index or 0, r) for r in run.iterations]
    vx = None
    if run.verification is not None:
        vx = (run.iterations[-1].index or 0 if run.iterations else 0) + 1
        records.append((vx, run.verification))
    values: dict[str, dict[str, list[tuple[int, float]]]] = {"channels": {}, "dofs": {}}
    for x, rec in records:
        for group, ind in (("channels", rec.channels), ("dofs", rec.dofs)):
            if ind is None:
                continue
            for name, v in zip(ind.names, ind.rms_ratio, strict=True):
                if math.isfinite(float(v)):
                    values[group].setdefault(name, []).append((x, float(v)))
    return _ErrorHistory([r.index or 0 for r in run.iterations], values, vx)


# ------------------------------------------------------------------ FRF
@dataclass
class _FrfView:
    """The identified FRF with the coherences and singular values the figures draw."""

    frequencies: FloatArray              #: (n_f,) Hz
    H: NDArray[np.complex128]            #: (n_f, n_out, n_in), FRF.data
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


def _frf_view(run: _Run) -> _FrfView | None:
    """The run's FRF; the ordinary coherence (and the multiple one when the FRF carries
    none) is estimated from the identification record."""
    if run.identification is None:
        return None
    excitation, response, frf, summary = run.identification
    f = frf.frequencies
    H = frf.data
    inputs, outputs = list(frf.input_names), list(frf.output_names)

    def units(stored: tuple[str, ...], hist: TimeHistory, names: list[str]) -> list[str]:
        if any(stored):
            return list(stored)
        return [hist.channel(n).unit if n in hist.names else "" for n in names]

    in_units = units(frf.input_units, excitation, inputs)
    out_units = units(frf.output_units, response, outputs)
    mult_arr, mult_f, mult_src = frf.coherence, f, "stored with the FRF"
    if mult_arr is None:
        mult_src = ""
    coh_arr: FloatArray | None = None
    coh_f, coh_src = f, ""
    try:
        x_id = _in_frf_space(excitation, inputs, run.rig)
        y_id = _in_frf_space(response, outputs, run.rig)
        fc, c_ord_, c_mult_, cond = _coherences(x_id, y_id, f, run.band)
        c_ord: FloatArray | None = c_ord_
        c_mult: FloatArray | None = c_mult_
    except ShakerlabError as exc:
        run.notes.append(f"Coherence could not be estimated from the identification data "
                         f"({one_line(exc)}).")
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
        if c_ord is not None:
            coh_arr, coh_f, coh_src = c_ord, fc, src
        if mult_arr is None and c_mult is not None:
            mult_arr, mult_f, mult_src = c_mult, fc, src
    estimator = str(frf.metadata.get("estimator") or summary.get("estimator", "identified"))
    return _FrfView(f, H, inputs, outputs, in_units, out_units, coh_arr, coh_f, coh_src,
                    mult_arr, mult_f, mult_src, frf.singular_values(), estimator,
                    frf.noise_variance, frf.distortion_variance)


def _in_frf_space(h: TimeHistory, names: Sequence[str], rig: Rig | None) -> TimeHistory:
    """``h`` in the FRF's channels: selected by name, or mapped to DOFs.

    Drive channels (leg extensions, m) map to platform poses through the forward
    kinematics, sensor channels to rigid-body accelerations through the sensor transform.
    """
    if all(n in h.names for n in names):
        return h.select(list(names))
    if rig is not None and set(names) <= set(DOF_NAMES):
        if all(n in h.names for n in rig.response_names):
            return dof_from_sensors(rig, h).select(list(names))
        if all(n in h.names for n in rig.drive_names):
            legs = np.column_stack([h.column(n) for n in rig.drive_names])
            poses = forward(rig, legs + home_lengths(rig)[None, :])
            units = ["m", "m", "m", "rad", "rad", "rad"]
            dof = TimeHistory(poses, h.sample_rate, [Channel(n, u) for n, u in zip(DOF_NAMES, units, strict=True)])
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


# ------------------------------------------------------------------ comfort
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


def _comfort_from_indicators(dofs: Indicators | None) -> dict[str, dict[str, float]] | None:
    """Per DOF ``{rms_t, rms_r, vdv_t, vdv_r}`` of the DOF indicators, when they carry the comfort values."""
    if dofs is None or dofs.weighted_rms is None or dofs.vdv is None:
        return None
    (aw_t, aw_r), (v_t, v_r) = dofs.weighted_rms, dofs.vdv
    return {n: {"rms_t": float(aw_t[j]), "rms_r": float(aw_r[j]), "vdv_t": float(v_t[j]),
                "vdv_r": float(v_r[j])} for j, n in enumerate(dofs.names)}


def _comfort_table(run: _Run, dofs: _Spectra | None) -> _Comfort | None:
    record = run.final_record
    rms_unit = {"x": "m/s²", "y": "m/s²", "z": "m/s²"}
    vdv_unit = {"x": "m/s^1.75", "y": "m/s^1.75", "z": "m/s^1.75"}

    def units(d: str) -> tuple[str, str]:
        return rms_unit.get(d, "rad/s²"), vdv_unit.get(d, "rad/s^1.75")

    if record is not None:
        stored = _comfort_from_indicators(record.dofs)
        if stored is not None:
            rows: list[_ComfortRow] = []
            for d in [n for n in DOF_NAMES if n in stored] + [n for n in stored if n not in DOF_NAMES]:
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
    except ShakerlabError as exc:
        run.notes.append(f"Comfort values could not be computed ({one_line(exc)}).")
        return None
    rows = []
    for d in DOF_NAMES:
        try:
            vt, vr = ct.row(d), cr.row(d)
        except ShakerlabError:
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
