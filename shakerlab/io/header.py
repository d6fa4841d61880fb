"""What a drive or response file written by shakerlab says about itself.

A drive is only meaningful for the rig it was computed on and the target it replicates,
and the record it holds is longer than the target (a lead-in pad, the target's span,
an end pad). Every drive file shakerlab writes therefore carries, in the
:attr:`TimeHistory.metadata <shakerlab.signals.TimeHistory.metadata>` that every format
stores (HDF5 attributes of ``/metadata``, CSV ``# key: value`` header lines, the MAT
``metadata`` cell array, RPC III header parameters):

====================  ==========================  ===========================================
metadata key          RPC III parameter           meaning
====================  ==========================  ===========================================
``time_type``         ``TIME_TYPE``               ``DRIVE`` (a drive) or ``RESPONSE``
``rig``               ``SHAKERLAB_RIG``           the rig's name (``[rig] name`` of its file)
``rig_sha256``        ``SHAKERLAB_RIG_SHA256``    :func:`rig_fingerprint` of the rig file
``target``            ``SHAKERLAB_TARGET``        the target's file name
``span_start``        ``SHAKERLAB_SPAN_START``    first sample of the target's span in the record
``span_samples``      ``SHAKERLAB_SPAN_SAMPLES``  length of the span (the target's), samples
``band_hz``           ``SHAKERLAB_BAND_HZ``       replication band, ``"LOW HIGH"`` in Hz
``software_version``  ``SHAKERLAB_VERSION``       the shakerlab version that wrote the file
``drive``             ``SHAKERLAB_DRIVE``         (a response) the drive file played
``backend``           ``SHAKERLAB_BACKEND``       (a response) the backend it was played on
``static_removed``    ``SHAKERLAB_STATIC_REMOVED``  (a response) ``true``: static part at home removed
====================  ==========================  ===========================================

``TIME_TYPE`` takes the RPC III values (``DRIVE``, ``RESPONSE``; the RPC III readers
also know ``MULT_DRIVE`` and ``MULT_RESP``). The other parameters follow the RPC III
naming of vendor keys (upper case, underscores, a vendor prefix, as nCode's
``NCODE_STAT1_CHAN_1``), so an RPC III tool keeps them as unknown parameters.

The span tells :mod:`shakerlab.cli.play` where to cut the response so that it lines up
with the target sample for sample; the rig name and fingerprint let the supervisor refuse
a drive made for another rig file (:func:`shakerlab.drivers.supervisor.check_drive_header`).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from shakerlab.errors import SignalFileError

if TYPE_CHECKING:
    from shakerlab.rig import Rig
    from shakerlab.signals import TimeHistory

__all__ = ["DRIVE", "RESPONSE", "RPC3_KEYS", "TIME_TYPE", "band_of", "drive_header", "is_drive",
           "rig_fingerprint", "span_of"]

#: the metadata key of the RPC III TIME_TYPE
TIME_TYPE = "time_type"
DRIVE = "DRIVE"
RESPONSE = "RESPONSE"

#: metadata key -> RPC III parameter (see the module docstring)
RPC3_KEYS: dict[str, str] = {
    TIME_TYPE: "TIME_TYPE",
    "rig": "SHAKERLAB_RIG",
    "rig_sha256": "SHAKERLAB_RIG_SHA256",
    "target": "SHAKERLAB_TARGET",
    "span_start": "SHAKERLAB_SPAN_START",
    "span_samples": "SHAKERLAB_SPAN_SAMPLES",
    "band_hz": "SHAKERLAB_BAND_HZ",
    "software_version": "SHAKERLAB_VERSION",
    "drive": "SHAKERLAB_DRIVE",
    "backend": "SHAKERLAB_BACKEND",
    "static_removed": "SHAKERLAB_STATIC_REMOVED",
}


def rig_fingerprint(rig: Rig) -> str:
    """SHA-256 (hex) of the rig file's content: its TOML values as canonical JSON.

    Every value of the file counts (geometry, envelope, sensors, payload, ...); comments,
    layout and key order do not, so a drive stays valid for a rig file whose comments were
    edited, and a copy of the rig file kept in a run file gives the same fingerprint.
    """
    text = json.dumps(rig.raw, sort_keys=True, separators=(",", ":"), ensure_ascii=False, default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def drive_header(rig: Rig, *, target: str | None = None, span: tuple[int, int] | None = None,
                 band: tuple[float, float] | None = None) -> dict[str, str]:
    """The metadata of a drive file (keys in the module docstring).

    Args:
        rig: the rig the drive was computed and verified on.
        target: the target file (its name is kept, not the folder), or a name such as
            ``bundled:IX``; None: not named.
        span: ``(first sample, number of samples)`` of the target's span in the drive;
            None: not named.
        band: replication band, Hz; None: not named.
    """
    from shakerlab import __version__

    header = {TIME_TYPE: DRIVE, "rig": rig.name, "rig_sha256": rig_fingerprint(rig)}
    if target:
        header["target"] = target if target.startswith("bundled:") else Path(target).name
    if span is not None:
        header["span_start"], header["span_samples"] = (str(int(v)) for v in span)
    header["software_version"] = __version__
    if band is not None:
        header["band_hz"] = f"{float(band[0])!r} {float(band[1])!r}"
    return header


def _int(metadata: Mapping[str, str], key: str, name: str) -> int:
    text = metadata[key]
    try:
        return int(text)
    except ValueError:
        raise SignalFileError(f"{name}: header key {key} = {text!r} is not a whole number") from None


def span_of(history: TimeHistory, name: str = "record") -> slice | None:
    """The target's span in ``history`` from its header, or None when it names none.

    Raises:
        SignalFileError: a span key that is not a whole number, one key without the
            other, or a span that does not lie within the record (naming ``name``).
    """
    md = history.metadata
    have = [k for k in ("span_start", "span_samples") if k in md]
    if not have:
        return None
    if len(have) == 1:
        missing = "span_samples" if have[0] == "span_start" else "span_start"
        raise SignalFileError(f"{name}: header has {have[0]} but no {missing}")
    start, n = _int(md, "span_start", name), _int(md, "span_samples", name)
    if start < 0 or n < 1 or start + n > history.n_samples:
        raise SignalFileError(
            f"{name}: header span (span_start {start}, span_samples {n}) does not lie within "
            f"the record of {history.n_samples} samples")
    return slice(start, start + n)


def band_of(metadata: Mapping[str, str], name: str = "record") -> tuple[float, float] | None:
    """The replication band ``(low, high)`` Hz from a header, or None when it names none.

    Raises:
        SignalFileError: a ``band_hz`` that is not two numbers ``0 <= low < high``.
    """
    text = metadata.get("band_hz")
    if text is None:
        return None
    try:
        lo, hi = (float(v) for v in text.split())
    except ValueError:
        raise SignalFileError(f"{name}: header key band_hz = {text!r} is not 'LOW HIGH' in Hz") from None
    if not 0 <= lo < hi:
        raise SignalFileError(f"{name}: header key band_hz = {text!r}: need 0 <= LOW < HIGH")
    return lo, hi


def is_drive(metadata: Mapping[str, Any]) -> bool:
    """True when the header says the record is a drive (``time_type`` DRIVE)."""
    return str(metadata.get(TIME_TYPE, "")).upper() == DRIVE
