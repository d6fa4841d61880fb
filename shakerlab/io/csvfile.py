"""Comma-separated text time histories.

Layout written (and preferred on reading)::

    # sample_rate: 800.0         <- metadata lines (``#`` first): the rate, then one per
    # key: value                    metadata key, then ``description.NAME: text`` per
    # description.ax: left front    channel with a description
    time,ax,ay,az                <- row 1: column names
    s,m/s^2,m/s^2,g              <- row 2: units ("" allowed for an unknown unit)
    0.0,0.013,-0.2,0.98          <- one row per sample, comma-separated
    0.00125,0.011,-0.19,0.99

* The first column is the sample time in seconds, named ``time`` (or ``t``) with unit
  ``s``; the writer always writes it (``repr`` precision, so reading it back gives the
  same rate). On reading, the rate is derived from it as
  ``(n - 1) / (t_last - t_first)`` (snapped to the nearest integer when within 1e-6
  relative, because text rounding of the times leaves noise) and every time is checked
  to lie within 1e-3 sample intervals of ``t_first + k / rate``. A non-zero first time
  is kept in ``metadata["time_offset"]``.
* The writer also writes the rate as a ``# sample_rate:`` line (so even a one-sample
  record keeps it); the reader checks the time column against it. Without a time column
  the rate must come from ``read(..., sample_rate=HZ)`` or such a line.
* The units row is optional on reading: when every cell of row 2 is a number, row 2 is
  taken as data and the units are empty.
* Values are written with ``repr`` (shortest exact round trip), so a write/read cycle
  is bit-exact. Metadata values are stripped of surrounding blanks.

Errors name the file and the 1-based line (and column name): ragged rows, non-numeric
or NaN/inf cells, non-uniform time stamps.
"""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path

import numpy as np

from shakerlab.errors import Fix, SignalError, SignalFileError
from shakerlab.io import atomic_path
from shakerlab.signals.history import Channel, TimeHistory

__all__ = ["read", "write"]

_TIME_NAMES = ("time", "t")
_DESC_PREFIX = "description."


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def read(
    path: str | os.PathLike[str],
    *,
    keep_header: bool = False,
    sample_rate: float | None = None,
) -> TimeHistory:
    """Read a CSV time history (layout in the module docstring).

    Args:
        path: the file.
        keep_header: accepted for symmetry with the other formats; ``#`` metadata lines
            are always kept.
        sample_rate: Hz; required when the file has neither a time column nor a
            ``# sample_rate:`` line; with a time column it must agree with it.

    Raises:
        SignalFileError: naming the file and line for ragged rows, non-numeric, NaN or
            infinite cells, non-uniform time, a missing rate, or no data.
    """
    del keep_header
    name = os.fspath(path)
    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise SignalFileError(f"{name}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    lines = text.splitlines()
    metadata: dict[str, str] = {}
    first = 0
    while first < len(lines) and (lines[first].startswith("#") or not lines[first].strip()):
        body = lines[first][1:].strip()
        if ":" in body:
            key, value = body.split(":", 1)
            metadata[key.strip()] = value.strip()
        first += 1
    if first >= len(lines):
        raise SignalFileError(f"{name}: no header row of column names")
    rows = list(csv.reader(io.StringIO("\n".join(lines[first:]))))
    # csv.reader yields one row per physical line here (no quoted newlines written)
    header = [c.strip() for c in rows[0]]
    n_cols = len(header)
    if n_cols == 0 or any(not c for c in header):
        raise SignalFileError(f"{name}: line {first + 1}: empty column name in the header row")
    data_start = 1
    units = [""] * n_cols
    if len(rows) > 1 and not all(_is_number(c) for c in rows[1]):
        units = [c.strip() for c in rows[1]]
        if len(units) != n_cols:
            raise SignalFileError(
                f"{name}: line {first + 2}: units row has {len(units)} cells, the header "
                f"has {n_cols}"
            )
        data_start = 2
    body_rows = rows[data_start:]
    # drop trailing blank lines only
    while body_rows and not any(c.strip() for c in body_rows[-1]):
        body_rows.pop()
    for k, row in enumerate(body_rows):
        if len(row) != n_cols:
            raise SignalFileError(
                f"{name}: line {first + data_start + k + 1}: {len(row)} values, "
                f"expected {n_cols} (ragged row)"
            )
    try:
        values = np.array(body_rows, dtype=np.float64).reshape(len(body_rows), n_cols)
    except ValueError:
        for k, row in enumerate(body_rows):
            for j, cell in enumerate(row):
                if not _is_number(cell):
                    raise SignalFileError(
                        f"{name}: line {first + data_start + k + 1}, column {header[j]!r}: "
                        f"{cell!r} is not a number"
                    ) from None
        raise  # pragma: no cover - every failure is found above
    bad = ~np.isfinite(values)
    if bad.any():
        j = int(np.flatnonzero(bad.any(axis=0))[0])
        k = int(np.flatnonzero(bad[:, j])[0])
        raise SignalFileError(
            f"{name}: line {first + data_start + k + 1}, column {header[j]!r}: "
            f"{body_rows[k][j]!r} is not a finite number"
        )

    hint = sample_rate
    rate_text = metadata.pop("sample_rate", None)
    if hint is None and rate_text is not None:
        try:
            hint = float(rate_text)
        except ValueError:
            raise SignalFileError(
                f"{name}: metadata line 'sample_rate: {rate_text}' is not a number"
            ) from None
    has_time = header[0].lower() in _TIME_NAMES and units[0] in ("s", "")
    if has_time:
        t = values[:, 0]
        values = values[:, 1:]
        header, units = header[1:], units[1:]
        rate = _rate_from_time(t, name, first + data_start + 1, hint)
        if t.size and t[0] != 0.0:
            metadata["time_offset"] = repr(float(t[0]))
    elif hint is not None:
        rate = float(hint)
    else:
        raise SignalFileError(
            f"{name}: no time column (first column {header[0]!r}) and no sample rate",
            fix=Fix("sample_rate", "HZ", "add a '# sample_rate: HZ' line to the file"))
    descriptions = {
        key[len(_DESC_PREFIX):]: metadata.pop(key)
        for key in list(metadata)
        if key.startswith(_DESC_PREFIX)
    }
    if not header:
        raise SignalFileError(f"{name}: no data columns besides time")
    try:
        return TimeHistory(
            values,
            rate,
            [Channel(n, u, descriptions.get(n, "")) for n, u in zip(header, units, strict=True)],
            metadata=metadata,
        )
    except SignalError as exc:
        raise SignalFileError(f"{name}: {exc}") from None


def _rate_from_time(t: np.ndarray, name: str, first_line: int, given: float | None) -> float:
    if t.size < 2:
        if given is None:
            raise SignalFileError(
                f"{name}: a time column with fewer than two samples gives no rate",
                fix=Fix("sample_rate", "HZ", "add a '# sample_rate: HZ' line to the file"))
        return float(given)
    span = t[-1] - t[0]
    if not span > 0:
        raise SignalFileError(f"{name}: time column does not increase (line {first_line})")
    rate = (t.size - 1) / span
    nearest = round(rate)
    if nearest > 0 and abs(rate - nearest) <= 1e-6 * rate:
        rate = float(nearest)
    if given is not None:
        if abs(given - rate) > 1e-6 * given:
            raise SignalFileError(
                f"{name}: time column gives {rate!r} Hz but sample_rate={given!r} was passed"
            )
        rate = float(given)
    deviation = np.abs(t - (t[0] + np.arange(t.size) / rate)) * rate
    worst = int(np.argmax(deviation))
    if deviation[worst] > 1e-3:
        raise SignalFileError(
            f"{name}: line {first_line + worst}: time {t[worst]!r} s is off the uniform "
            f"{rate:g} Hz grid by {deviation[worst]:.3g} sample intervals"
        )
    return rate


def write(path: str | os.PathLike[str], history: TimeHistory) -> None:
    """Write ``history`` as CSV (layout in the module docstring), atomically."""
    name = os.fspath(path)
    for ch in history.channels:
        for text, what in ((ch.name, "name"), (ch.unit, "unit")):
            if any(c in text for c in ",\"\r\n"):
                raise SignalFileError(
                    f"{name}: channel {ch.name!r}: {what} {text!r} contains a comma, quote "
                    "or line break, which this CSV layout does not allow"
                )
    if any(n.lower() in _TIME_NAMES for n in history.names):
        raise SignalFileError(f"{name}: a channel may not be called 'time' or 't' in CSV")
    out = io.StringIO()
    metadata = history.metadata
    offset_text = metadata.pop("time_offset", "0.0")
    try:
        offset = float(offset_text)
    except ValueError:
        raise SignalFileError(f"{name}: metadata time_offset {offset_text!r} is not a number") from None
    lines = {"sample_rate": repr(history.sample_rate)}
    lines.update(metadata)
    for ch in history.channels:
        if ch.description:
            lines[_DESC_PREFIX + ch.name] = ch.description
    for key, value in lines.items():
        if any(c in key + value for c in "\r\n") or ":" in key or key != key.strip():
            raise SignalFileError(f"{name}: metadata key {key!r} cannot be written as a line")
        out.write(f"# {key}: {value}\n")
    out.write(",".join(("time", *history.names)) + "\n")
    out.write(",".join(("s", *history.units)) + "\n")
    t = offset + np.arange(history.n_samples) / history.sample_rate
    table = np.column_stack([t, history.data]).tolist()
    out.writelines(",".join(map(repr, row)) + "\n" for row in table)
    with atomic_path(path) as tmp:
        tmp.write_text(out.getvalue(), encoding="utf-8")
