"""The report's HTML: tables of the typed indicators, the comfort table, the page."""

from __future__ import annotations

import datetime as _dt
import html
import math
from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING, Any, TypeGuard

from shakerlab import __version__
from shakerlab.report.figures import _Figure
from shakerlab.report.model import _DOF_LABELS, _band_text, _Played, _Run, _Spectra
from shakerlab.report.numerics import (
    _band_limited,
    _Comfort,
    _energy_window,
    _ErrorHistory,
    _FrfView,
    _welch_nperseg,
)

if TYPE_CHECKING:
    from shakerlab.twr.indicators import Indicators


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


def _is_number(v: Any) -> TypeGuard[int | float]:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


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


#: the per-channel indicators of the tables, in order: attribute or to_dict key -> label
_INDICATOR_COLUMNS: tuple[tuple[str, str], ...] = (
    ("rms_ratio", "true RMS error ratio √(Σe²/Σt²)"),
    ("energy_ratio", "energy error ratio Σe²/Σt² (eq. 7.3)"),
    ("response_rms_ratio", "RMS response ratio √(Σr²/Σt²)"),
    ("response_energy_ratio", "energy response ratio Σr²/Σt² (eq. 7.4)"),
    ("target_rms", "target RMS"),
    ("response_rms", "response RMS"),
    ("peak_ratio", "peak ratio max|r|/max|t|"),
    ("peak_error", "peak error max|e|/max|t|"),
    ("damage_ratio", "damage ratio D_r/D_t (rainflow)"),
    ("weightings", "weighting"),
    ("weighted_rms_target", "weighted RMS, target"),
    ("weighted_rms_response", "weighted RMS, response"),
    ("vdv_target", "VDV, target"),
    ("vdv_response", "VDV, response"),
)


_Entries = dict[str, dict[str, Any]]


def _indicator_entries(ind: Indicators) -> tuple[_Entries, _Entries, _Entries]:
    """``({name: {key: value}}, {name: {band: dB}}, {name: {band: "error % (target %)"}})``:
    the table rows, the PSD-error rows and the error-share rows (empty when the
    indicators carry no shares)."""
    d = ind.to_dict()
    rows: dict[str, dict[str, Any]] = {n: {} for n in ind.names}
    for key, _label in _INDICATOR_COLUMNS:
        per = d.get(key)
        if isinstance(per, Mapping):
            for n in ind.names:
                rows[n][key] = per[n]
    edges = ind.psd_bands
    bands = [f"{lo:g}–{hi:g} Hz" for lo, hi in zip(edges[:-1], edges[1:], strict=True)]
    psd = {n: dict(zip(bands, (float(v) for v in ind.psd_error_db[:, j]), strict=True))
           for j, n in enumerate(ind.names)}
    share: _Entries = {}
    if ind.error_share is not None and ind.target_share is not None:
        share = {n: {b: f"{100 * e:.1f} % ({100 * t:.1f} %)"
                     for b, e, t in zip(bands, ind.error_share[:, j], ind.target_share[:, j], strict=True)}
                 for j, n in enumerate(ind.names)}
    return rows, psd, share


def _indicator_sections(rec: _Played, tolerance: float) -> tuple[list[str], list[str]]:
    """A play's indicator tables: ``(the per-DOF table, the rest)``; the rest is the
    per-channel table and the PSD-error tables (the per-DOF table leads the page)."""
    lead: list[str] = []
    rest: list[str] = []
    for title, ind, labels in (("Per DOF", rec.dofs, _DOF_LABELS), ("Per channel", rec.channels, None)):
        if ind is None:
            continue
        rows, psd, share = _indicator_entries(ind)
        (lead if ind is rec.dofs else rest).extend([f"<h3>{title}</h3>", _metrics_table(rows, tolerance, labels)])
        if any(psd.values()):
            rest += [f"<h3>{title}: PSD error per band, 10 log10(P_response/P_target) [dB]</h3>",
                     _metrics_table(psd, tolerance, labels)]
        if any(share.values()):
            rest += [f"<h3>{title}: where the error lies, share of the error energy per band "
                     "(the target's share)</h3>", _metrics_table(share, tolerance, labels)]
    if not lead:          # no DOFs in the run: the channels lead
        lead, rest = rest[:2], rest[2:]
    return lead, rest


def _metrics_table(entries: Mapping[str, Mapping[str, Any]], tolerance: float,
                   labels: Mapping[str, str] | None = None) -> str:
    entries = {n: m for n, m in entries.items() if m}
    if not entries:
        return ""
    keys: list[str] = []
    for m in entries.values():
        for k in m:
            if k not in keys:
                keys.append(k)
    names = dict(_INDICATOR_COLUMNS)
    head = "<tr><th>name</th>" + "".join(f"<th>{html.escape(names.get(k, k))}</th>" for k in keys) + "</tr>"
    body = []
    for name, m in entries.items():
        cells = []
        for k in keys:
            v = m.get(k)
            cls = ""
            if k == "rms_ratio" and _is_number(v):
                cls = ' class="ok"' if v <= tolerance else ' class="bad"'
            cells.append(f"<td{cls}>{_esc(v)}</td>")
        label = (labels or {}).get(name, name)
        body.append(f"<tr><th>{html.escape(label)}</th>{''.join(cells)}</tr>")
    return f'<div class="scroll"><table class="grid">{head}{"".join(body)}</table></div>'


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


def _html_page(run: _Run, channels: _Spectra, err: _ErrorHistory,
               frf: _FrfView | None, comfort: _Comfort | None,
               figures: Mapping[str, _Figure | None]) -> str:
    a = run.attrs
    rig_name = run.rig.name if run.rig is not None else "(rig not loadable)"
    status = str(a.get("status", ""))
    converged = run.converged
    badge_cls = "neutral" if converged is None else ("good" if converged else "bad")
    badge_txt = status or "unknown"
    reason = run.reason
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
    # the verdict, the per-DOF table and the figures first; the rest below, the details collapsed
    final = run.final_record
    parts.append("<h2>Final error indicators</h2>")
    further: list[str] = []
    if final is not None:
        parts.append(f'<p class="note">From the {html.escape(run.final_label)} indicators, band '
                     f"{html.escape(_band_text(run.band))}; green: true RMS error ratio within "
                     f"the tolerance {run.tolerance:g}, red: above it.</p>")
        lead, further = _indicator_sections(final, run.tolerance)
        parts += lead
        scalars: dict[str, Any] = {k: v for k, v in final.summary.items() if v is not None}
        for group, ind in (("channels", final.channels), ("dofs", final.dofs)):
            if ind is not None:
                scalars[f"{group}: worst_rms_ratio"] = ind.worst_rms_ratio
                scalars[f"{group}: overall_rms_ratio"] = ind.overall_rms_ratio
        further += ["<h3>Other indicators</h3>", _kv_table(scalars.items())]
    else:
        parts.append("<p>No iteration in the run file.</p>")

    parts.append("<h2>Spectra</h2>")
    parts += [_figure_html(figures.get("psd_channels")), _figure_html(figures.get("psd_dofs"))]
    parts.append("<h2>Time domain</h2>")
    parts.append(_figure_html(figures.get("time")))
    parts.append("<h2>Convergence</h2>")
    parts.append(_figure_html(figures.get("errors")))
    parts.append(_iteration_table(run, err))
    if further:
        parts += ["<h2>Further indicators</h2>", *further]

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
        for k, v in rec.summary.items():
            if (_is_number(v) or isinstance(v, (str, bool))) and k != "iteration" and k not in extra:
                extra.append(k)
    head = ("<tr><th>iteration</th><th>timestamp</th><th>worst channel</th>"
            "<th>max true RMS error ratio (channels)</th><th>worst DOF</th>"
            "<th>max true RMS error ratio (DOFs)</th>"
            + "".join(f"<th>{html.escape(k.replace('_', ' '))}</th>" for k in extra) + "</tr>")
    rows = []
    for rec in records:
        x = err.verification_x if rec is run.verification else (rec.index or 0)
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
        cells += [f"<td>{_esc(rec.summary.get(k))}</td>" for k in extra]
        rows.append(f"<tr>{''.join(cells)}</tr>")
    return f'<h3>Iterations</h3><div class="scroll"><table class="grid">{head}{"".join(rows)}</table></div>'


def _figure_html(fig: _Figure | None) -> str:
    if fig is None:
        return ""
    return (f'<figure><img src="{html.escape(fig.filename)}" alt="{html.escape(fig.title)}">'
            f"<figcaption><b>{html.escape(fig.title)}.</b> {html.escape(fig.caption)}</figcaption></figure>")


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
