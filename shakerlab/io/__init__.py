"""Reading and writing time-history files.

:func:`read` and :func:`write` pick the format from the file suffix (or ``format=``):

=========  ==========================  ====================================
format     suffixes                    module
=========  ==========================  ====================================
``rpc3``   ``.rsp .drv .tim .rpc``     :mod:`shakerlab.io.rpc3` (MTS RPC III)
           ``.rpc3``
``csv``    ``.csv``                    :mod:`shakerlab.io.csvfile`
``hdf5``   ``.h5 .hdf5``               :mod:`shakerlab.io.hdf5`
``mat``    ``.mat``                    :mod:`shakerlab.io.matfile`
=========  ==========================  ====================================

Each format module defines ``read(path, **options) -> TimeHistory`` and
``write(path, history, **options) -> None``; modules are imported on first use (so
h5py is not imported to read a CSV file). Every writer is atomic: it writes a temporary
file in the destination's folder and renames it over the destination with
:func:`os.replace`, so a failed write leaves no file (and no half-written file) there.
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from shakerlab import atomic as _atomic
from shakerlab.errors import Fix, SignalFileError
from shakerlab.signals.history import TimeHistory
from shakerlab.units import is_known_unit, known_units

__all__ = ["FORMATS", "atomic_path", "format_for", "read", "write"]


#: format name -> (module path, file suffixes)
FORMATS: dict[str, tuple[str, tuple[str, ...]]] = {
    "rpc3": ("shakerlab.io.rpc3", (".rsp", ".drv", ".tim", ".rpc", ".rpc3")),
    "csv": ("shakerlab.io.csvfile", (".csv",)),
    "hdf5": ("shakerlab.io.hdf5", (".h5", ".hdf5")),
    "mat": ("shakerlab.io.matfile", (".mat",)),
}


def format_for(path: str | os.PathLike[str], format: str | None = None) -> str:
    """Name of the format for ``path``: ``format`` if given, else from the suffix.

    Raises:
        SignalFileError: unknown format name or suffix (naming the file).
    """
    if format is not None:
        name = format.lower()
        if name not in FORMATS:
            raise SignalFileError(
                f"{os.fspath(path)}: unknown format {format!r}; known: {', '.join(FORMATS)}"
            )
        return name
    suffix = Path(path).suffix.lower()
    for name, (_module, suffixes) in FORMATS.items():
        if suffix in suffixes:
            return name
    known = ", ".join(s for _m, sufs in FORMATS.values() for s in sufs)
    raise SignalFileError(
        f"{os.fspath(path)}: cannot tell the format from suffix {suffix!r} (known: {known})",
        fix=Fix("format", "rpc3", "name the file with a known suffix"))


def _module(name: str) -> Any:
    return importlib.import_module(FORMATS[name][0])


def read(
    path: str | os.PathLike[str],
    *,
    format: str | None = None,
    keep_header: bool = False,
    strict_units: bool = False,
    **options: Any,
) -> TimeHistory:
    """Read a time history from ``path``.

    Args:
        path: the file.
        format: ``"rpc3"``, ``"csv"``, ``"hdf5"`` or ``"mat"``; default from the suffix.
        keep_header: keep the file's header keys that shakerlab does not interpret in
            ``history.metadata`` (RPC III); other formats always keep their metadata.
        strict_units: refuse a channel whose unit shakerlab cannot convert (see
            :mod:`shakerlab.units`); by default any unit string is accepted
            and kept as written (known aliases such as ``m/s2`` are not rewritten).
        options: format-specific read options (see each module).

    Raises:
        SignalFileError: the file is missing, truncated or corrupt; the message names the
            file and the key, offset or line.
    """
    name = format_for(path, format)
    if not Path(path).is_file():
        raise SignalFileError(f"{os.fspath(path)}: no such file")
    reader: Callable[..., TimeHistory] = _module(name).read
    history = reader(path, keep_header=keep_header, **options)
    if strict_units:
        for ch in history.channels:
            if ch.unit and not is_known_unit(ch.unit):
                raise SignalFileError(
                    f"{os.fspath(path)}: channel {ch.name!r}: unknown unit {ch.unit!r} "
                    f"(known: {', '.join(known_units())})"
                )
    return history


def write(
    path: str | os.PathLike[str],
    history: TimeHistory,
    *,
    format: str | None = None,
    **options: Any,
) -> None:
    """Write ``history`` to ``path`` atomically (temporary file + :func:`os.replace`).

    Args:
        path: destination.
        history: the record.
        format: as for :func:`read`.
        options: format-specific, e.g. for RPC III ``data_type="SHORT_INTEGER"`` or
            ``"FLOATING_POINT"``, ``pts_per_frame``, ``pts_per_group``, ``keep_header``.

    Raises:
        SignalFileError: the history cannot be represented in the format, or the
            write failed; nothing is left at ``path`` in either case.
    """
    name = format_for(path, format)
    if not isinstance(history, TimeHistory):
        raise SignalFileError(
            f"{os.fspath(path)}: can only write a TimeHistory, not {type(history).__name__}"
        )
    _module(name).write(path, history, **options)


@contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """:func:`shakerlab.atomic.atomic_path`, with a missing folder as a :class:`SignalFileError`."""
    folder = Path(path).parent
    if not folder.is_dir():
        raise SignalFileError(f"{os.fspath(path)}: folder {os.fspath(folder)} does not exist")
    with _atomic.atomic_path(path) as tmp:
        yield tmp
