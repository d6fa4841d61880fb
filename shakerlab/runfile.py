"""Run files: one HDF5 file holding a whole replication, written crash-safe.

Layout (``format = "shakerlab.run"``, ``format_version = 1``)::

    /                         attrs: format, format_version, software_version,
                                     created, updated (ISO 8601 UTC), status
                                     ("identified", "iterating", "converged",
                                     "not converged"), reason
    /rig                      attrs: name, source; dataset "toml" (the rig file's text)
    /settings                 attrs: json (the settings as a JSON object)
    /target                   history group (see below)
    /identification           attrs: json (identification summary: band, levels, timing)
        /excitation           history group: the drives played in the last identification
                              step, its experiments one after the other (their lengths in
                              the summary's "experiment_samples")
        /response             history group: the rig's response to them, likewise
        /frf                  FRF group (shakerlab.twr layout: frequencies, H, coherence,
                              singular values, channel names)
    /iterations
        /0001, /0002, ...     one group per iteration (1 = the initial drive);
                              attrs: complete (True once the group is whole), timestamp,
                              indicators (JSON: per-channel and per-DOF error indicators)
            /drive            history group: the drive played (legs)
            /drive_space      history group: the same drive in the iteration coordinates
                              (poses in the DOF space; optional), so that a resumed run
                              continues from it exactly, not through the forward kinematics
            /response         history group: the rig's response
    /verification             attrs: indicators (JSON: per-channel and per-DOF rows, the
                              target's span in the drive "span": [first sample, samples],
                              "band_hz"), converged, reason, timestamp
        /drive, /response     the final drive and its verification play

A *history group* has attribute ``sample_rate`` (Hz) and dataset ``data``
``(n_samples, n_channels)`` float64 with string attributes ``names``, ``units``,
``descriptions`` (:mod:`shakerlab.io.h5group`).

Crash safety: every update copies the file to a temporary file beside it, writes the new
groups there, flushes and fsyncs it, then renames it over the run file. A process killed
at any moment leaves either the previous or the new complete file; an iteration is in
the file only once it is whole.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from shakerlab import __version__
from shakerlab.errors import ShakerlabError
from shakerlab.io.h5group import read_history, write_history
from shakerlab.jsonio import json_default

FORMAT_NAME = "shakerlab.run"
FORMAT_VERSION = 1


class RunFileError(ShakerlabError, ValueError):
    """A run file is missing, not a shakerlab run file, or lacks what is asked of it."""


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


@dataclass
class IterationRecord:
    index: int
    drive: Any          #: TimeHistory
    response: Any       #: TimeHistory
    indicators: dict[str, Any]
    timestamp: str
    drive_space: Any = None   #: TimeHistory in the iteration coordinates, when written


class RunFile:
    """A run file on disk. Writers go through :meth:`update`; readers open it read-only."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)

    # ------------------------------------------------------------ writing
    @classmethod
    def create(cls, path: str | os.PathLike[str], *, rig: Any, target: Any, settings: dict[str, Any]) -> RunFile:
        """Start a new run file (replacing any file at ``path`` only once it is complete)."""
        import h5py
        import numpy as np

        from shakerlab.atomic import atomic_path

        run = cls(path)
        with atomic_path(run.path, make_parents=True) as tmp:
            with h5py.File(tmp, "w") as fh:
                fh.attrs["format"] = FORMAT_NAME
                fh.attrs["format_version"] = np.int64(FORMAT_VERSION)
                fh.attrs["software_version"] = __version__
                fh.attrs["created"] = fh.attrs["updated"] = _now()
                fh.attrs["status"] = "created"
                fh.attrs["reason"] = ""
                g = fh.create_group("rig")
                g.attrs["name"] = rig.name
                g.attrs["source"] = str(rig.source)
                g.create_dataset("toml", data=rig.to_toml_text())
                fh.create_group("settings").attrs["json"] = json.dumps(settings, default=json_default)
                write_history(fh, "target", target)
                fh.create_group("iterations")
            _fsync(tmp)
        return run

    @contextlib.contextmanager
    def update(self) -> Iterator[Any]:
        """Yield the writable h5py file of a copy; the copy replaces the run file on success."""
        import h5py

        self._check()
        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        try:
            shutil.copyfile(self.path, tmp)
            with h5py.File(tmp, "r+") as fh:
                yield fh
                fh.attrs["updated"] = _now()
            _fsync(tmp)
            os.replace(tmp, self.path)
        finally:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()

    def write_identification(self, excitation: Any, response: Any, frf: Any, summary: dict[str, Any]) -> None:
        with self.update() as fh:
            if "identification" in fh:
                del fh["identification"]
            g = fh.create_group("identification")
            g.attrs["json"] = json.dumps(summary, default=json_default)
            write_history(g, "excitation", excitation)
            write_history(g, "response", response)
            frf.to_hdf5_group(g.create_group("frf"))
            fh.attrs["status"] = "identified"

    def append_iteration(self, index: int, drive: Any, response: Any, indicators: dict[str, Any],
                         *, drive_space: Any = None) -> None:
        """Write iteration ``index`` (1-based); later iterations (from an abandoned run) are dropped."""
        with self.update() as fh:
            its = fh["iterations"]
            for key in list(its):
                if int(key) >= index:
                    del its[key]
            g = its.create_group(f"{index:04d}")
            write_history(g, "drive", drive)
            if drive_space is not None:
                write_history(g, "drive_space", drive_space)
            write_history(g, "response", response)
            g.attrs["indicators"] = json.dumps(indicators, default=json_default)
            g.attrs["timestamp"] = _now()
            g.attrs["complete"] = True
            fh.attrs["status"] = "iterating"

    def write_verification(self, drive: Any, response: Any, indicators: dict[str, Any], *,
                           converged: bool, reason: str) -> None:
        with self.update() as fh:
            if "verification" in fh:
                del fh["verification"]
            g = fh.create_group("verification")
            write_history(g, "drive", drive)
            write_history(g, "response", response)
            g.attrs["indicators"] = json.dumps(indicators, default=json_default)
            g.attrs["converged"] = bool(converged)
            g.attrs["reason"] = reason
            g.attrs["timestamp"] = _now()
            fh.attrs["status"] = "converged" if converged else "not converged"
            fh.attrs["reason"] = reason

    # ------------------------------------------------------------ reading
    def _check(self) -> None:
        import h5py

        if not self.path.exists():
            raise RunFileError(f"{self.path}: run file not found")
        try:
            with h5py.File(self.path, "r") as fh:
                fmt = fh.attrs.get("format")
        except OSError as exc:
            raise RunFileError(f"{self.path}: not a readable HDF5 file ({exc})") from None
        if fmt != FORMAT_NAME:
            raise RunFileError(f"{self.path}: not a shakerlab run file (format {fmt!r})")

    @contextlib.contextmanager
    def _read(self) -> Iterator[Any]:
        import h5py

        self._check()
        with h5py.File(self.path, "r") as fh:
            yield fh

    def attrs(self) -> dict[str, Any]:
        with self._read() as fh:
            return {k: (v.item() if hasattr(v, "item") else v) for k, v in fh.attrs.items()}

    def settings(self) -> dict[str, Any]:
        with self._read() as fh:
            return dict(json.loads(fh["settings"].attrs["json"]))

    def rig_text(self) -> str:
        with self._read() as fh:
            raw = fh["rig/toml"][()]
            return raw.decode("utf-8") if isinstance(raw, bytes) else str(raw)

    def load_rig(self) -> Any:
        """The rig as stored in the run file (its own copy of the rig file)."""
        import tempfile

        from shakerlab import rig as rigmod

        with self._read() as fh:
            name = str(fh["rig"].attrs["name"])
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / f"{name}.toml"
            path.write_text(self.rig_text(), encoding="utf-8")
            return rigmod.load(path)

    def target(self) -> Any:
        with self._read() as fh:
            return read_history(fh["target"])

    def has_identification(self) -> bool:
        with self._read() as fh:
            return "identification" in fh and "frf" in fh["identification"]

    def identification(self) -> tuple[Any, Any, Any, dict[str, Any]]:
        """``(excitation, response, frf, summary)``."""
        from shakerlab.twr.frf import FRF

        with self._read() as fh:
            if "identification" not in fh:
                raise RunFileError(f"{self.path}: holds no identification")
            g = fh["identification"]
            return (read_history(g["excitation"]), read_history(g["response"]),
                    FRF.from_hdf5_group(g["frf"]), json.loads(g.attrs["json"]))

    def iteration_indices(self) -> list[int]:
        """Indices of the complete iterations, ascending."""
        with self._read() as fh:
            return sorted(int(k) for k, g in fh["iterations"].items() if bool(g.attrs.get("complete", False)))

    def iteration(self, index: int) -> IterationRecord:
        with self._read() as fh:
            key = f"iterations/{index:04d}"
            if key not in fh or not bool(fh[key].attrs.get("complete", False)):
                raise RunFileError(f"{self.path}: holds no complete iteration {index}")
            g = fh[key]
            return IterationRecord(index, read_history(g["drive"]), read_history(g["response"]),
                                   json.loads(g.attrs["indicators"]), str(g.attrs["timestamp"]),
                                   read_history(g["drive_space"]) if "drive_space" in g else None)

    def iteration_indicators(self, index: int) -> dict[str, Any]:
        """The indicator record of complete iteration ``index`` alone (no drive or response read)."""
        with self._read() as fh:
            key = f"iterations/{index:04d}"
            if key not in fh or not bool(fh[key].attrs.get("complete", False)):
                raise RunFileError(f"{self.path}: holds no complete iteration {index}")
            return dict(json.loads(fh[key].attrs["indicators"]))

    def verification(self) -> IterationRecord | None:
        with self._read() as fh:
            if "verification" not in fh:
                return None
            g = fh["verification"]
            ind = json.loads(g.attrs["indicators"])
            ind["converged"] = bool(g.attrs["converged"])
            ind["reason"] = str(g.attrs["reason"])
            return IterationRecord(0, read_history(g["drive"]), read_history(g["response"]), ind,
                                   str(g.attrs["timestamp"]))


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
