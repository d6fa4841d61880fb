"""The batch's catalogue (``DIR/catalogue.json``) and its table (``DIR/index.html``).

``catalogue.json``::

    {"jobs": [{"target": str, "rig": str, "payload": str|null,
               "status": "converged"|"not converged"|"failed", "reason": str,
               "iterations": int, "worst_rms_error_ratio": float|null,
               "run_file": str, "drive_file": str|null, "identification": str,
               "wall_s": float}]}

one row per job, in the order of the jobs (targets x rigs x payloads):

``target``
    the target as the workers read it: an absolute path, or ``bundled:IX``;
``rig``
    the rig as given (``--rig``; the bundled rig's name by default);
``payload``
    the simulated payload, null for the rig file's rigid payload;
``status``, ``reason``
    the verification's verdict and its one-line reason (the run file's), or ``failed``
    and why (the target, the shared identification, the worker); a job taken up again
    says after what (``resumed after iteration 3``);
``iterations``
    complete iterations in the run file;
``worst_rms_error_ratio``
    the largest true RMS error ratio of the verification play over every DOF and every
    sensor channel (the one the tolerance judges), null without a verification;
``run_file``, ``drive_file``
    relative to ``DIR`` (the folder can be moved as a whole); the run file of a job that
    failed before its identification does not exist, and the drive file is null unless
    the job was verified;
``identification``
    the run file (relative to ``DIR``) whose identification the job used: the group's
    ``_identification/<rig>__<payload>/run.h5``, or the job's own run file
    (``--identify-each``);
``wall_s``
    wall time of the job on its worker, s (of the run that completed it, for a job a
    re-run skipped).

Both files are written atomically (:mod:`shakerlab.atomic`): a reader never sees half a
catalogue. The page has no script or style from outside: a plain table and a few lines
of inline JavaScript that sort it by the column clicked.
"""

from __future__ import annotations

import html
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from shakerlab.atomic import atomic_write_text

#: the row keys, in the schema's order
ROW_KEYS = ("target", "rig", "payload", "status", "reason", "iterations", "worst_rms_error_ratio",
            "run_file", "drive_file", "identification", "wall_s")
STATUSES = ("converged", "not converged", "failed")


def make_row(*, target: str, rig: str, payload: str | None, status: str, reason: str, iterations: int,
             worst_rms_error_ratio: float | None, run_file: str, drive_file: str | None,
             identification: str, wall_s: float) -> dict[str, Any]:
    """One catalogue row (module docstring)."""
    if status not in STATUSES:
        raise ValueError(f"status {status!r} is not one of {STATUSES}")
    return {"target": target, "rig": rig, "payload": payload, "status": status,
            "reason": " ".join(reason.split()), "iterations": int(iterations),
            "worst_rms_error_ratio": None if worst_rms_error_ratio is None else float(worst_rms_error_ratio),
            "run_file": run_file, "drive_file": drive_file, "identification": identification,
            "wall_s": float(wall_s)}


def write_catalogue(out: Path, rows: Sequence[dict[str, Any]]) -> Path:
    """Write ``out/catalogue.json`` atomically; returns its path."""
    path = out / "catalogue.json"
    atomic_write_text(path, json.dumps({"jobs": list(rows)}, indent=2) + "\n")
    return path


_SCRIPT = """
for (const th of document.querySelectorAll("th")) th.addEventListener("click", () => {
  const body = th.closest("table").tBodies[0], col = th.cellIndex;
  const dir = th.dataset.dir === "up" ? -1 : 1;
  for (const h of th.parentNode.cells) delete h.dataset.dir;
  th.dataset.dir = dir > 0 ? "up" : "down";
  const key = r => { const v = r.cells[col].dataset.v ?? r.cells[col].textContent;
                     const n = Number(v); return v !== "" && !Number.isNaN(n) ? n : v.toLowerCase(); };
  const rows = Array.from(body.rows).sort((a, b) => {
    const x = key(a), y = key(b);
    if (typeof x !== typeof y) return (typeof x === "number" ? -1 : 1) * dir;
    return (x < y ? -1 : x > y ? 1 : 0) * dir; });
  for (const r of rows) body.appendChild(r);
});
"""

_CSS = """
body { font-family: sans-serif; margin: 1.5em; }
table { border-collapse: collapse; font-size: 90%; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.5em; text-align: left; vertical-align: top; }
th { background: #eee; cursor: pointer; user-select: none; }
th[data-dir="up"]::after { content: " \\25B2"; }
th[data-dir="down"]::after { content: " \\25BC"; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
tr.converged td.status { color: #1a7f37; }
tr.not-converged td.status { color: #b35900; }
tr.failed td.status { color: #c00; font-weight: bold; }
"""


def _cell(text: Any, *, sort: Any = None, num: bool = False, link: str | None = None) -> str:
    attrs = (' class="num"' if num else "") + ("" if sort is None else f' data-v="{html.escape(str(sort))}"')
    body = html.escape("" if text is None else str(text))
    if link is not None:
        body = f'<a href="{html.escape(link)}">{body}</a>'
    return f"<td{attrs}>{body}</td>"


def write_index(out: Path, rows: Sequence[dict[str, Any]], *, title: str = "shakerlab batch") -> Path:
    """Write ``out/index.html``, the sortable table of ``rows``, atomically; returns its path.

    Every job links its report (``<job>/report/index.html``) and drive file where they
    exist, and its run file."""
    counts = {s: sum(1 for r in rows if r["status"] == s) for s in STATUSES}
    head = ["job", "target", "rig", "payload", "status", "iterations", "worst RMS error ratio",
            "wall s", "identification", "files", "reason"]
    lines = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             f"<title>{html.escape(title)}</title>", f"<style>{_CSS}</style></head><body>",
             f"<h1>{html.escape(title)}</h1>",
             "<p>" + html.escape(f"{len(rows)} jobs: " + ", ".join(f"{n} {s}" for s, n in counts.items()))
             + ". Click a column heading to sort.</p>",
             "<table><thead><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr></thead><tbody>"]
    for r in rows:
        job = Path(r["run_file"]).parent.as_posix()
        report = f"{job}/report/index.html"
        has_report = (out / report).is_file()
        worst = r["worst_rms_error_ratio"]
        files = [f'<a href="{html.escape(r["run_file"])}">run</a>'] if (out / r["run_file"]).is_file() else []
        if r["drive_file"]:
            files.append(f'<a href="{html.escape(r["drive_file"])}">drive</a>')
        cells = [
            _cell(job, link=report if has_report else None),
            _cell(r["target"]),
            _cell(r["rig"]),
            _cell(r["payload"] or "rigid"),
            _cell(r["status"]).replace("<td", '<td class="status"', 1),
            _cell(r["iterations"], num=True),
            _cell("–" if worst is None else f"{worst:.4f}", sort="" if worst is None else worst, num=True),
            _cell(f"{r['wall_s']:.1f}", sort=r["wall_s"], num=True),
            _cell(r["identification"]),
            "<td>" + " ".join(files) + "</td>",
            _cell(r["reason"]),
        ]
        lines.append(f'<tr class="{r["status"].replace(" ", "-")}">' + "".join(cells) + "</tr>")
    lines += ["</tbody></table>", f"<script>{_SCRIPT}</script>", "</body></html>"]
    path = out / "index.html"
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path
