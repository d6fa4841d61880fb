"""MTS RPC III time-history files (``.rsp``, ``.drv``, ``.tim``).

Layout (as written by MTS and nCode tools and read here):

* A header of ``NUM_HEADER_BLOCKS`` blocks of 512 bytes, each holding four 128-byte
  records: a 32-byte key and a 96-byte value, ASCII (latin-1), NUL-padded. The first
  three records are always ``FORMAT``, ``NUM_HEADER_BLOCKS`` and ``NUM_PARAMS`` (the
  number of records in use); unused records are all NUL.
* ``FORMAT`` is ``BINARY`` (little-endian, the PC default), ``BINARY_IEEE_LITTLE_END``
  or ``BINARY_IEEE_BIG_END``.
* ``DATA_TYPE`` is ``SHORT_INTEGER`` (int16; the default when the key is absent) or
  ``FLOATING_POINT`` (float32). Integers are scaled to engineering units by
  ``SCALE.CHAN_n`` (value = integer x SCALE); floats are stored in engineering units
  (SCALE is written as 1.0 and not applied, as the public readers do).
  ``INT_FULL_SCALE`` (32752 when absent) is the largest integer magnitude a writer uses.
* The data follow the header as groups: each group holds ``PTS_PER_GROUP`` points of
  channel 1, then of channel 2, ... . The record holds ``FRAMES x PTS_PER_FRAME``
  points per channel; the last group is zero-padded when that is not a whole number of
  groups. ``HALF_FRAMES`` is kept as information only (the points it refers to are part
  of the ``FRAMES`` count in every file we know of).
* Per channel ``n`` (1-based): ``DESC.CHAN_n`` (the channel name), ``UNITS.CHAN_n``,
  ``SCALE.CHAN_n``, ``UPPER_LIMIT.CHAN_n`` / ``LOWER_LIMIT.CHAN_n``, ``MAP.CHAN_n``.

Header of a drive: ``TIME_TYPE`` and the ``SHAKERLAB_*`` parameters of
:mod:`shakerlab.io.header` (rig, rig-file fingerprint, target, span, band, version) are
interpreted on reading (into ``metadata`` under their :mod:`~shakerlab.io.header` keys,
with or without ``keep_header``) and written from ``metadata`` always. A drive
(``time_type`` ``DRIVE``, or a ``.drv`` file) is written ``FLOATING_POINT`` unless
``data_type`` says otherwise: the float drive that was verified, not a 16-bit copy.

Sample count: RPC III only knows whole frames. The writer zero-pads the last frame
(and group) and adds the key ``SAMPLES`` with the true count (the convention of the
PyPI ``rpc3-file`` package, whose reader otherwise guesses the padding from repeated
trailing values); the reader honours ``SAMPLES`` when present, otherwise it reads
``FRAMES x PTS_PER_FRAME`` points. Channel descriptions are not stored (RPC III has no
such key besides DESC, which holds the name).

The writer produces the key set and order of the nCode fixtures (FORMAT,
NUM_HEADER_BLOCKS, NUM_PARAMS, FILE_TYPE, TIME_TYPE, DELTA_T, PTS_PER_FRAME, CHANNELS,
PTS_PER_GROUP, DATE, PARTITIONS, PART.CHAN_1, PART.NCHAN_1, FRAMES, OPERATION,
BYPASS_FILTER, REPEATS, HALF_FRAMES, then DESC/UNITS/SCALE/UPPER_LIMIT/LOWER_LIMIT/MAP
per channel) plus DATA_TYPE, INT_FULL_SCALE and SAMPLES after HALF_FRAMES, so that
nothing depends on a reader's defaults.
"""

from __future__ import annotations

import datetime
import math
import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import BinaryIO

import numpy as np

from shakerlab.errors import SignalError, SignalFileError
from shakerlab.io import atomic_path
from shakerlab.io.header import DRIVE, RESPONSE, RPC3_KEYS, TIME_TYPE, is_drive
from shakerlab.signals.history import Channel, TimeHistory

__all__ = [
    "DEFAULT_INT_FULL_SCALE",
    "read",
    "read_header",
    "write",
]

BLOCK_BYTES = 512
RECORD_BYTES = 128
KEY_BYTES = 32
VALUE_BYTES = 96
#: INT_FULL_SCALE assumed when a file has no such key (MTS convention)
DEFAULT_INT_FULL_SCALE = 32752

_FORMATS: dict[str, str] = {
    "BINARY": "<",
    "BINARY_IEEE_LITTLE_END": "<",
    "BINARY_IEEE_BIG_END": ">",
}
_DATA_TYPES: dict[str, str] = {"SHORT_INTEGER": "i2", "FLOATING_POINT": "f4"}

# keys the writer always computes itself (never taken from kept metadata)
_STRUCTURAL = {
    "FORMAT",
    "NUM_HEADER_BLOCKS",
    "NUM_PARAMS",
    "FILE_TYPE",
    "DELTA_T",
    "PTS_PER_FRAME",
    "CHANNELS",
    "PTS_PER_GROUP",
    "PARTITIONS",
    "FRAMES",
    "HALF_FRAMES",
    "DATA_TYPE",
    "INT_FULL_SCALE",
    "SAMPLES",
}
_STRUCTURAL_CHAN = re.compile(r"^(DESC|UNITS|SCALE|MAP)\.CHAN_\d+$|^PART\.(N?CHAN)_\d+$")
_LIMIT_KEY = re.compile(r"^(UPPER|LOWER)_LIMIT\.CHAN_(\d+)$")
#: RPC III parameter -> metadata key, for the parameters of shakerlab.io.header
_INTERPRETED = {rpc: key for key, rpc in RPC3_KEYS.items()}


# ---------------------------------------------------------------------- header
def read_header(path: str | os.PathLike[str]) -> dict[str, str]:
    """The header records of an RPC III file, in file order, as raw strings.

    Raises:
        SignalFileError: the file is not an RPC III file or its header is truncated
            (the message names the file, the record/key and the byte offset).
    """
    with open(path, "rb") as fh:
        header, _size = _read_header(fh, os.fspath(path))
    return header


def _read_header(fh: BinaryIO, name: str) -> tuple[dict[str, str], int]:
    fh.seek(0, os.SEEK_END)
    size = fh.tell()
    fh.seek(0)
    first = fh.read(3 * RECORD_BYTES)
    if len(first) < 3 * RECORD_BYTES:
        raise SignalFileError(
            f"{name}: truncated RPC III header: {size} bytes, the first three records "
            f"(FORMAT, NUM_HEADER_BLOCKS, NUM_PARAMS) need {3 * RECORD_BYTES}"
        )
    recs = [_decode_record(first[i * RECORD_BYTES : (i + 1) * RECORD_BYTES], name, i)
            for i in range(3)]
    for i, expected in enumerate(("FORMAT", "NUM_HEADER_BLOCKS", "NUM_PARAMS")):
        if recs[i][0] != expected:
            raise SignalFileError(
                f"{name}: not an RPC III file: record {i + 1} at offset {i * RECORD_BYTES} "
                f"is {recs[i][0]!r}, expected {expected!r}"
            )
    n_blocks = _int_value(name, "NUM_HEADER_BLOCKS", recs[1][1], RECORD_BYTES + KEY_BYTES)
    n_params = _int_value(name, "NUM_PARAMS", recs[2][1], 2 * RECORD_BYTES + KEY_BYTES)
    if n_blocks < 1:
        raise SignalFileError(f"{name}: NUM_HEADER_BLOCKS={n_blocks} must be >= 1")
    if not 3 <= n_params <= 4 * n_blocks:
        raise SignalFileError(
            f"{name}: NUM_PARAMS={n_params} must be between 3 and "
            f"4 x NUM_HEADER_BLOCKS = {4 * n_blocks}"
        )
    header_bytes = n_blocks * BLOCK_BYTES
    if size < header_bytes:
        raise SignalFileError(
            f"{name}: truncated RPC III header: NUM_HEADER_BLOCKS={n_blocks} promises "
            f"{header_bytes} bytes, the file has {size}"
        )
    fh.seek(0)
    raw = fh.read(n_params * RECORD_BYTES)
    header: dict[str, str] = {}
    for i in range(n_params):
        key, value = _decode_record(raw[i * RECORD_BYTES : (i + 1) * RECORD_BYTES], name, i)
        if not key:
            continue
        if key in header:
            raise SignalFileError(
                f"{name}: header key {key!r} repeated (record {i + 1}, offset {i * RECORD_BYTES})"
            )
        header[key] = value
    return header, size


def _decode_record(rec: bytes, name: str, index: int) -> tuple[str, str]:
    key = rec[:KEY_BYTES].split(b"\0", 1)[0].strip()
    value = rec[KEY_BYTES:].split(b"\0", 1)[0].strip()
    try:
        return key.decode("latin-1"), value.decode("latin-1")
    except UnicodeDecodeError:  # pragma: no cover - latin-1 decodes every byte
        raise SignalFileError(
            f"{name}: header record {index + 1} at offset {index * RECORD_BYTES} is not text"
        ) from None


def _int_value(name: str, key: str, value: str, offset: int | None = None) -> int:
    where = f" (offset {offset})" if offset is not None else ""
    try:
        f = float(value)
    except ValueError:
        raise SignalFileError(
            f"{name}: header key {key}{where} = {value!r} is not a number"
        ) from None
    if not math.isfinite(f) or f != int(f):
        raise SignalFileError(f"{name}: header key {key}{where} = {value!r} is not an integer")
    return int(f)


def _float_value(name: str, key: str, value: str) -> float:
    try:
        f = float(value)
    except ValueError:
        raise SignalFileError(f"{name}: header key {key} = {value!r} is not a number") from None
    if not math.isfinite(f):
        raise SignalFileError(f"{name}: header key {key} = {value!r} is not finite")
    return f


def _require(header: Mapping[str, str], name: str, key: str) -> str:
    try:
        return header[key]
    except KeyError:
        raise SignalFileError(f"{name}: RPC III header has no {key} key") from None


def _rate_from_dt(dt: float) -> float:
    rate = 1.0 / dt
    nearest = round(rate)
    # DELTA_T is printed with ~7 digits; snap float noise of an integer rate only
    if nearest > 0 and abs(rate - nearest) <= 1e-9 * rate:
        return float(nearest)
    return rate


# ---------------------------------------------------------------------- read
def read(
    path: str | os.PathLike[str],
    *,
    keep_header: bool = False,
) -> TimeHistory:
    """Read an RPC III time history.

    Args:
        path: the file.
        keep_header: put every header key the reader does not turn into the history's
            structure (FILE_TYPE, TIME_TYPE, DATE, OPERATION, limits, nCode statistics,
            ...) into ``metadata``, verbatim; :func:`write` with ``keep_header=True``
            writes them back.

    Returns:
        the history, in engineering units, ``n_samples`` from ``SAMPLES`` if present,
        else ``FRAMES x PTS_PER_FRAME`` (padding of the last group dropped). Channel
        names are ``DESC.CHAN_n`` (``CHAN_n`` when empty; ``DESC#n`` when repeated).

    Raises:
        SignalFileError: naming the file and the key or byte offset, for a truncated
            header, data shorter than the header promises, an unknown FORMAT or
            DATA_TYPE, a missing or non-numeric key, or a file that is not a time history.
    """
    name = os.fspath(path)
    with open(path, "rb") as fh:
        header, size = _read_header(fh, name)
        fmt = header["FORMAT"].upper()
        if fmt not in _FORMATS:
            raise SignalFileError(
                f"{name}: header key FORMAT = {header['FORMAT']!r} is not supported "
                f"(supported: {', '.join(_FORMATS)})"
            )
        file_type = header.get("FILE_TYPE", "TIME_HISTORY").upper()
        if file_type != "TIME_HISTORY":
            raise SignalFileError(
                f"{name}: header key FILE_TYPE = {header['FILE_TYPE']!r}; only TIME_HISTORY "
                "files can be read"
            )
        data_type = header.get("DATA_TYPE", "SHORT_INTEGER").upper()
        if data_type not in _DATA_TYPES:
            raise SignalFileError(
                f"{name}: header key DATA_TYPE = {header['DATA_TYPE']!r} is not supported "
                f"(supported: {', '.join(_DATA_TYPES)})"
            )
        dtype = np.dtype(_FORMATS[fmt] + _DATA_TYPES[data_type])
        n_chan = _int_value(name, "CHANNELS", _require(header, name, "CHANNELS"))
        ppf = _int_value(name, "PTS_PER_FRAME", _require(header, name, "PTS_PER_FRAME"))
        ppg = _int_value(name, "PTS_PER_GROUP", _require(header, name, "PTS_PER_GROUP"))
        frames = _int_value(name, "FRAMES", _require(header, name, "FRAMES"))
        dt = _float_value(name, "DELTA_T", _require(header, name, "DELTA_T"))
        for key, val, low in (
            ("CHANNELS", n_chan, 1),
            ("PTS_PER_FRAME", ppf, 1),
            ("PTS_PER_GROUP", ppg, 1),
            ("FRAMES", frames, 0),
        ):
            if val < low:
                raise SignalFileError(f"{name}: header key {key} = {val} must be >= {low}")
        if dt <= 0.0:
            raise SignalFileError(f"{name}: header key DELTA_T = {header['DELTA_T']!r} must be > 0")
        n_points = frames * ppf
        n_samples = n_points
        if "SAMPLES" in header:
            n_samples = _int_value(name, "SAMPLES", header["SAMPLES"])
            if not 0 <= n_samples <= n_points:
                raise SignalFileError(
                    f"{name}: header key SAMPLES = {n_samples} outside 0..FRAMES x "
                    f"PTS_PER_FRAME = {n_points}"
                )
        n_groups = -(-n_points // ppg)
        header_bytes = _int_value(name, "NUM_HEADER_BLOCKS", header["NUM_HEADER_BLOCKS"]) * BLOCK_BYTES
        data_bytes = n_groups * ppg * n_chan * dtype.itemsize
        if size < header_bytes + data_bytes:
            raise SignalFileError(
                f"{name}: data shorter than the header promises: {n_groups} groups x "
                f"{ppg} points x {n_chan} channels x {dtype.itemsize} bytes = {data_bytes} "
                f"bytes from offset {header_bytes}, but the file ends at offset {size} "
                f"({header_bytes + data_bytes - size} bytes missing)"
            )
        fh.seek(header_bytes)
        raw = np.fromfile(fh, dtype=dtype, count=n_groups * ppg * n_chan)
    if raw.size != n_groups * ppg * n_chan:  # pragma: no cover - size checked above
        raise SignalFileError(f"{name}: data ends early at offset {header_bytes + raw.nbytes}")
    # (group, channel, point) -> (channel, group*point) -> (sample, channel)
    samples = raw.reshape(n_groups, n_chan, ppg).transpose(1, 0, 2).reshape(n_chan, -1)
    samples = samples[:, :n_samples].T.astype(np.float64)
    if data_type == "SHORT_INTEGER":
        scales = np.array(
            [
                _float_value(name, f"SCALE.CHAN_{i}", _require(header, name, f"SCALE.CHAN_{i}"))
                for i in range(1, n_chan + 1)
            ]
        )
        samples = samples * scales
    else:
        bad = ~np.isfinite(samples)
        if bad.any():
            col = int(np.flatnonzero(bad.any(axis=0))[0])
            row = int(np.flatnonzero(bad[:, col])[0])
            offset = header_bytes + dtype.itemsize * (
                (row // ppg) * ppg * n_chan + col * ppg + row % ppg
            )
            raise SignalFileError(
                f"{name}: channel {col + 1} sample {row} at offset {offset} is "
                f"{float(samples[row, col])!r} (NaN/inf samples are not allowed)"
            )
    channels = _channels_from_header(header, n_chan)
    metadata: dict[str, str] = {}
    if keep_header:
        metadata = {
            k: v
            for k, v in header.items()
            if k not in _STRUCTURAL and k not in _INTERPRETED and not _STRUCTURAL_CHAN.match(k)
        }
    metadata.update({_INTERPRETED[k]: v for k, v in header.items() if k in _INTERPRETED})
    try:
        return TimeHistory(samples, _rate_from_dt(dt), channels, metadata=metadata)
    except SignalError as exc:
        raise SignalFileError(f"{name}: {exc}") from None


def _channels_from_header(header: Mapping[str, str], n_chan: int) -> list[Channel]:
    names: list[str] = []
    chans: list[Channel] = []
    for i in range(1, n_chan + 1):
        desc = header.get(f"DESC.CHAN_{i}", "").strip()
        label = desc or f"CHAN_{i}"
        if label in names:
            label = f"{label}#{i}"
        names.append(label)
        chans.append(Channel(label, header.get(f"UNITS.CHAN_{i}", "").strip()))
    return chans


# ---------------------------------------------------------------------- write
def _fmt_e(x: float) -> str:
    """nCode's number style, ``4.000000E-03``."""
    return f"{x:.6E}"


def _dt_string(rate: float) -> str:
    dt = 1.0 / rate
    short = _fmt_e(dt)
    if _rate_from_dt(float(short)) == rate:
        return short
    return repr(dt)


def choose_scale(x: np.ndarray, int_full_scale: int = DEFAULT_INT_FULL_SCALE) -> tuple[str, float]:
    """SCALE for int16 storage of ``x`` (n_samples,): as written (text) and as read back.

    The value is the smallest number with seven significant digits that is at least
    ``max|x| / int_full_scale``, so the largest sample maps to at most
    ``int_full_scale`` counts and rounding to integers loses at most half an LSB.
    An all-zero channel gets SCALE 1.0.
    """
    peak = float(np.max(np.abs(x))) if x.size else 0.0
    if peak == 0.0:
        return "1.0", 1.0
    needed = peak / int_full_scale
    exponent = math.floor(math.log10(needed))
    mantissa = needed / 10.0**exponent
    step = 1e-6
    digits = math.ceil(mantissa / step - 1e-9) * step
    for _ in range(10):
        text = f"{digits:.6f}E{exponent:+03d}"
        value = float(text)
        if np.max(np.abs(np.round(x / value))) <= int_full_scale:
            return text, value
        digits += step
    raise SignalFileError(f"cannot find an int16 scale for a channel peaking at {peak!r}")


def write(
    path: str | os.PathLike[str],
    history: TimeHistory,
    *,
    data_type: str | None = None,
    pts_per_frame: int = 1024,
    pts_per_group: int | None = None,
    byte_order: str = "little",
    keep_header: bool = False,
    int_full_scale: int = DEFAULT_INT_FULL_SCALE,
    time_type: str | None = None,
) -> None:
    """Write ``history`` as an RPC III file, atomically.

    Args:
        path: destination (``.rsp``, ``.drv``, ``.tim``).
        history: the record; channel names become DESC, units UNITS; the metadata
            keys of :mod:`shakerlab.io.header` become TIME_TYPE and the ``SHAKERLAB_*``
            parameters.
        data_type: ``"SHORT_INTEGER"`` (int16, per-channel SCALE chosen by
            :func:`choose_scale`, at most half an LSB lost) or ``"FLOATING_POINT"``
            (float32, exact for float32-representable data); default
            ``FLOATING_POINT`` for a drive (TIME_TYPE ``DRIVE``), else ``SHORT_INTEGER``.
        pts_per_frame: points per frame (> 0).
        pts_per_group: points per group, a multiple of ``pts_per_frame``; default
            ``2 x pts_per_frame`` as in the nCode fixtures.
        byte_order: ``"little"`` (FORMAT ``BINARY``, as nCode writes) or ``"big"``
            (FORMAT ``BINARY_IEEE_BIG_END``).
        keep_header: also write ``history.metadata`` keys (kept by
            ``read(..., keep_header=True)``): TIME_TYPE, DATE, OPERATION, BYPASS_FILTER,
            REPEATS and the limits take the kept values in their usual place, every
            other kept key is appended; keys the layout computes (FRAMES, SCALE, ...)
            are always recomputed.
        int_full_scale: largest integer magnitude used for SHORT_INTEGER data.
        time_type: TIME_TYPE (``DRIVE``, ``RESPONSE``, ...); default the metadata's
            ``time_type``, else the kept ``TIME_TYPE``, else ``DRIVE`` for a ``.drv``
            file and ``RESPONSE`` otherwise.

    Raises:
        SignalFileError: bad options, a key or value that does not fit a record, or
            a value beyond float32 range; nothing is written then.
    """
    name = os.fspath(path)
    md = history.metadata
    if time_type is None:
        time_type = md.get(TIME_TYPE) or (md.get("TIME_TYPE") if keep_header else None) or (
            DRIVE if Path(path).suffix.lower() == ".drv" else RESPONSE)
    time_type = time_type.upper()
    if data_type is None:
        data_type = "FLOATING_POINT" if is_drive({TIME_TYPE: time_type}) else "SHORT_INTEGER"
    data_type = data_type.upper()
    if data_type not in _DATA_TYPES:
        raise SignalFileError(
            f"{name}: data_type {data_type!r} not supported (use {', '.join(_DATA_TYPES)})"
        )
    if byte_order not in ("little", "big"):
        raise SignalFileError(f"{name}: byte_order must be 'little' or 'big', not {byte_order!r}")
    ppf = int(pts_per_frame)
    ppg = 2 * ppf if pts_per_group is None else int(pts_per_group)
    if ppf < 1 or ppg < ppf or ppg % ppf:
        raise SignalFileError(
            f"{name}: pts_per_group ({ppg}) must be a positive multiple of "
            f"pts_per_frame ({ppf})"
        )
    if not 1 <= int_full_scale <= 32767:
        raise SignalFileError(f"{name}: int_full_scale {int_full_scale} outside 1..32767")
    if history.n_channels == 0:
        raise SignalFileError(f"{name}: cannot write a history without channels")

    n = history.n_samples
    n_chan = history.n_channels
    frames = -(-n // ppf)
    n_groups = -(-(frames * ppf) // ppg)
    fmt = "BINARY" if byte_order == "little" else "BINARY_IEEE_BIG_END"
    dtype = np.dtype(("<" if byte_order == "little" else ">") + _DATA_TYPES[data_type])
    x = np.asarray(history.data)

    scale_text: list[str] = []
    if data_type == "SHORT_INTEGER":
        scales = np.empty(n_chan)
        for i in range(n_chan):
            scale_text_i, scales[i] = choose_scale(x[:, i], int_full_scale)
            scale_text.append(scale_text_i)
        stored = np.round(x / scales).astype(dtype)
    else:
        limit = float(np.finfo(np.float32).max)
        over = np.abs(x) > limit
        if over.any():
            col = int(np.flatnonzero(over.any(axis=0))[0])
            row = int(np.flatnonzero(over[:, col])[0])
            raise SignalFileError(
                f"{name}: channel {history.names[col]!r} sample {row} = {x[row, col]!r} "
                "is beyond float32 range"
            )
        scale_text = ["1.0"] * n_chan
        stored = x.astype(dtype)

    kept = history.metadata if keep_header else {}

    def kept_or(key: str, default: str) -> str:
        return kept.get(key, default)

    now = datetime.datetime.now().strftime("%H:%M:%S %d-%b-%y").upper()
    params: dict[str, str] = {
        "FORMAT": fmt,
        "NUM_HEADER_BLOCKS": "",
        "NUM_PARAMS": "",
        "FILE_TYPE": "TIME_HISTORY",
        "TIME_TYPE": time_type,
        "DELTA_T": _dt_string(history.sample_rate),
        "PTS_PER_FRAME": str(ppf),
        "CHANNELS": str(n_chan),
        "PTS_PER_GROUP": str(ppg),
        "DATE": kept_or("DATE", now),
        "PARTITIONS": "1",
        "PART.CHAN_1": "1",
        "PART.NCHAN_1": str(n_chan),
        "FRAMES": str(frames),
        "OPERATION": kept_or("OPERATION", "shakerlab"),
        "BYPASS_FILTER": kept_or("BYPASS_FILTER", "0"),
        "REPEATS": kept_or("REPEATS", "0"),
        "HALF_FRAMES": "0",
        "DATA_TYPE": data_type,
        "INT_FULL_SCALE": str(int_full_scale),
    }
    params["SAMPLES"] = str(n)
    for i, ch in enumerate(history.channels, 1):
        params[f"DESC.CHAN_{i}"] = ch.name
        params[f"UNITS.CHAN_{i}"] = ch.unit
        params[f"SCALE.CHAN_{i}"] = scale_text[i - 1]
        params[f"UPPER_LIMIT.CHAN_{i}"] = kept_or(f"UPPER_LIMIT.CHAN_{i}", "1.0")
        params[f"LOWER_LIMIT.CHAN_{i}"] = kept_or(f"LOWER_LIMIT.CHAN_{i}", "-1.0")
        params[f"MAP.CHAN_{i}"] = str(i)
    for key, rpc_key in RPC3_KEYS.items():
        if key != TIME_TYPE and key in md:
            # descriptive values (a target's file name) must never stop a drive from being
            # written: non-latin-1 characters become '?', a long name keeps its last 96 bytes
            params[rpc_key] = md[key].encode("latin-1", "replace")[-VALUE_BYTES:].decode("latin-1")
    for key, value in kept.items():
        if key in params or key in _STRUCTURAL or key in RPC3_KEYS or _STRUCTURAL_CHAN.match(key):
            continue
        m = _LIMIT_KEY.match(key)
        if m and int(m.group(2)) > n_chan:
            continue
        params[key] = value

    n_params = len(params)
    n_blocks = -(-n_params // 4)
    params["NUM_HEADER_BLOCKS"] = str(n_blocks)
    params["NUM_PARAMS"] = str(n_params)
    header = bytearray(n_blocks * BLOCK_BYTES)
    for i, (key, value) in enumerate(params.items()):
        try:
            kb = key.encode("latin-1")
            vb = str(value).encode("latin-1")
        except UnicodeEncodeError:
            raise SignalFileError(
                f"{name}: header key {key!r} = {value!r} is not latin-1 text"
            ) from None
        if len(kb) > KEY_BYTES or len(vb) > VALUE_BYTES:
            raise SignalFileError(
                f"{name}: header key {key!r} = {value!r} does not fit a record "
                f"({KEY_BYTES}-byte key, {VALUE_BYTES}-byte value)"
            )
        header[i * RECORD_BYTES : i * RECORD_BYTES + len(kb)] = kb
        start = i * RECORD_BYTES + KEY_BYTES
        header[start : start + len(vb)] = vb

    padded = np.zeros((n_groups * ppg, n_chan), dtype=dtype)
    padded[:n] = stored
    # (sample, channel) -> (group, channel, point)
    body = padded.reshape(n_groups, ppg, n_chan).transpose(0, 2, 1)
    with atomic_path(Path(path)) as tmp, open(tmp, "wb") as fh:
        fh.write(bytes(header))
        fh.write(np.ascontiguousarray(body).tobytes())
