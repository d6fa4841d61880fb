"""Run files: one HDF5 file holding a whole replication, written crash-safe.

Layout (``format = "shakerlab.run"``, ``format_version = 2``), readable with plain h5py::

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
        /frf                  FRF group (:mod:`shakerlab.twr.frf` layout: frequency, data,
                              coherence, variances, channel names)
    /iterations
        /0001, /0002, ...     one group per iteration (1 = the initial drive);
                              attrs: complete (True once the group is whole), timestamp,
                              indicators (JSON, below)
            /drive            history group: the drive played (legs)
            /drive_space      history group: the same drive in the iteration coordinates
                              (poses in the DOF space; optional), so that a resumed run
                              continues from it exactly, not through the forward kinematics
            /response         history group: the rig's response
    /verification             attrs: indicators (JSON, below), converged, reason, timestamp
        /drive, /response     the final drive and its verification play

A *history group* has attribute ``sample_rate`` (Hz) and dataset ``data``
``(n_samples, n_channels)`` float64 with string attributes ``names``, ``units``,
``descriptions`` (:mod:`shakerlab.io.h5group`).

The ``indicators`` JSON of an iteration is ``{"iteration", "gain_scale", "best",
"status", "correction_time_s", "play_time_s", "indicator_time_s", "update_time_s", "model_error",
"channels", "dofs"}``;
of the verification ``{"best_iteration", "span": [first sample, samples], "band_hz",
"channels", "dofs"}``. ``channels`` (per sensor channel) and ``dofs`` (per DOF) are
:meth:`shakerlab.twr.indicators.Indicators.to_dict` objects: ``{"band_hz", "names",
"units", "rms_ratio": {channel: value}, "energy_ratio": {...}, ...}``, one key per
indicator, named as the attributes of :class:`~shakerlab.twr.indicators.Indicators`.
:class:`RunFile` returns them as :class:`~shakerlab.twr.indicators.Indicators`, the rig as
a :class:`~shakerlab.rig.Rig` and the FRF as a :class:`~shakerlab.twr.frf.FRF`.

Files of format version 1 (indicators as per-channel rows with other key names, the FRF
matrix as ``H``) are read too; their rows lack the peak and PSD indicators, which read
as NaN.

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
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from shakerlab import __version__
from shakerlab.errors import ShakerlabError
from shakerlab.io.h5group import read_history, write_history
from shakerlab.jsonio import json_default

if TYPE_CHECKING:
    import h5py

    from shakerlab.rig import Rig
    from shakerlab.signals import TimeHistory
    from shakerlab.twr.frf import FRF
    from shakerlab.twr.indicators import Indicators

FORMAT_NAME = "shakerlab.run"
FORMAT_VERSION = 2
#: format versions this module reads
READABLE_VERSIONS = (1, 2)


class RunFileError(ShakerlabError, ValueError):
    """A run file is missing, not a shakerlab run file, or lacks what is asked of it."""


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


@dataclass(frozen=True)
class IterationRecord:
    """One iteration as stored: the drive played, the response, the indicators.

    Attributes:
        index: 1-based iteration number.
        drive: leg extensions as played (the whole record), m.
        response: the rig's sensors as measured (the whole record).
        channels: indicators per sensor channel, on the target's span.
        dofs: indicators per DOF.
        timestamp: when the iteration was written (ISO 8601 UTC).
        drive_space: the drive in the iteration coordinates, when written.
        summary: the engine's scalars of the iteration (``gain_scale``, ``best``,
            ``status``, times in s).
    """

    index: int
    drive: TimeHistory
    response: TimeHistory
    channels: Indicators
    dofs: Indicators
    timestamp: str
    drive_space: TimeHistory | None = None
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def status(self) -> str | None:
        """The engine's stop reason when this iteration ended the run, else None."""
        value = self.summary.get("status")
        return None if value in (None, "", "None") else str(value)


@dataclass(frozen=True)
class VerificationRecord:
    """The verification play: the final drive, its response and the verdict.

    Attributes:
        drive, response: the whole records (the drive as the drive file holds it).
        channels, dofs: indicators per sensor channel and per DOF.
        converged: every channel and DOF within the tolerance.
        reason: the verdict in words.
        span: ``(first sample, samples)`` of the target's span in the drive.
        band: the replication band, Hz.
        best_iteration: the iteration whose drive was verified.
        timestamp: ISO 8601 UTC.
    """

    drive: TimeHistory
    response: TimeHistory
    channels: Indicators
    dofs: Indicators
    converged: bool
    reason: str
    span: tuple[int, int] | None
    band: tuple[float, float] | None
    best_iteration: int | None
    timestamp: str


class RunFile:
    """A run file on disk. Writers go through :meth:`update`; readers open it read-only."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)

    # ------------------------------------------------------------ writing
    @classmethod
    def create(cls, path: str | os.PathLike[str], *, rig: Rig, target: TimeHistory,
               settings: dict[str, Any]) -> RunFile:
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

    def write_identification(self, excitation: TimeHistory, response: TimeHistory, frf: FRF,
                             summary: dict[str, Any]) -> None:
        with self.update() as fh:
            if "identification" in fh:
                del fh["identification"]
            g = fh.create_group("identification")
            g.attrs["json"] = json.dumps(summary, default=json_default)
            write_history(g, "excitation", excitation)
            write_history(g, "response", response)
            frf.to_hdf5_group(g.create_group("frf"))
            fh.attrs["status"] = "identified"

    def append_iteration(self, index: int, drive: TimeHistory, response: TimeHistory, *,
                         channels: Indicators, dofs: Indicators, summary: Mapping[str, Any] | None = None,
                         drive_space: TimeHistory | None = None) -> None:
        """Write iteration ``index`` (1-based); later iterations (from an abandoned run) are dropped."""
        record = {**(summary or {}), "channels": channels.to_dict(), "dofs": dofs.to_dict()}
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
            g.attrs["indicators"] = json.dumps(record, default=json_default)
            g.attrs["timestamp"] = _now()
            g.attrs["complete"] = True
            fh.attrs["status"] = "iterating"

    def write_verification(self, drive: TimeHistory, response: TimeHistory, *, channels: Indicators,
                           dofs: Indicators, converged: bool, reason: str, span: tuple[int, int],
                           band: tuple[float, float], best_iteration: int) -> None:
        record = {"best_iteration": int(best_iteration), "span": [int(span[0]), int(span[1])],
                  "band_hz": [float(band[0]), float(band[1])],
                  "channels": channels.to_dict(), "dofs": dofs.to_dict()}
        with self.update() as fh:
            if "verification" in fh:
                del fh["verification"]
            g = fh.create_group("verification")
            write_history(g, "drive", drive)
            write_history(g, "response", response)
            g.attrs["indicators"] = json.dumps(record, default=json_default)
            g.attrs["converged"] = bool(converged)
            g.attrs["reason"] = reason
            g.attrs["timestamp"] = _now()
            fh.attrs["status"] = "converged" if converged else "not converged"
            fh.attrs["reason"] = reason

    # ------------------------------------------------------------ reading
    def _check(self) -> None:
        """Raise :class:`RunFileError` unless the path is a run file this version reads."""
        with self._read():
            pass

    def format_version(self) -> int:
        import h5py

        with h5py.File(self.path, "r") as fh:
            return int(fh.attrs.get("format_version", 0))

    @contextlib.contextmanager
    def _read(self) -> Iterator[Any]:
        """The run file open read-only, its format and version checked in the same open."""
        import h5py

        if not self.path.exists():
            raise RunFileError(f"{self.path}: run file not found")
        try:
            fh = h5py.File(self.path, "r")
        except OSError as exc:
            raise RunFileError(f"{self.path}: not a readable HDF5 file ({exc})") from None
        with fh:
            fmt = fh.attrs.get("format")
            if fmt != FORMAT_NAME:
                raise RunFileError(f"{self.path}: not a shakerlab run file (format {fmt!r})")
            version = int(fh.attrs.get("format_version", 0))
            if version not in READABLE_VERSIONS:
                raise RunFileError(f"{self.path}: run file format version {version} is not "
                                   f"one this shakerlab reads ({', '.join(map(str, READABLE_VERSIONS))})")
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

    def load_rig(self) -> Rig:
        """The rig as stored in the run file (its own copy of the rig file's text)."""
        from shakerlab import rig as rigmod

        with self._read() as fh:
            source = str(fh["rig"].attrs.get("source", "")) or f"{self.path}:/rig/toml"
        return rigmod.loads(self.rig_text(), source=source)

    def target(self) -> TimeHistory:
        with self._read() as fh:
            return read_history(fh["target"])

    def has_identification(self) -> bool:
        with self._read() as fh:
            return "identification" in fh and "frf" in fh["identification"]

    def identification(self) -> tuple[TimeHistory, TimeHistory, FRF, dict[str, Any]]:
        """``(excitation, response, frf, summary)``."""
        from shakerlab.twr.frf import FRF

        with self._read() as fh:
            g = self._identification_group(fh)
            return (read_history(g["excitation"]), read_history(g["response"]),
                    FRF.from_hdf5_group(g["frf"]), json.loads(g.attrs["json"]))

    def identification_model(self) -> tuple[FRF, dict[str, Any]]:
        """``(frf, summary)`` of the identification, without its excitation and response
        records (most of a run file's bytes)."""
        from shakerlab.twr.frf import FRF

        with self._read() as fh:
            g = self._identification_group(fh)
            return FRF.from_hdf5_group(g["frf"]), json.loads(g.attrs["json"])

    def identification_records(self) -> tuple[list[TimeHistory], list[TimeHistory]]:
        """The identification's played records, each experiment's drive and response
        (the stored excitation and response cut at the summary's ``experiment_samples``).

        Raises:
            RunFileError: no identification, or one stored without the record lengths.
        """
        excitation, response, _, summary = self.identification()
        lengths = summary.get("experiment_samples")
        if not lengths or sum(lengths) != excitation.n_samples or response.n_samples != excitation.n_samples:
            raise RunFileError(f"{self.path}: the identification's records cannot be split into "
                               f"experiments (experiment_samples {lengths!r}, {excitation.n_samples} samples)")
        import numpy as np

        edges = np.cumsum([0, *lengths])
        return ([excitation[int(a):int(b)] for a, b in zip(edges[:-1], edges[1:], strict=True)],
                [response[int(a):int(b)] for a, b in zip(edges[:-1], edges[1:], strict=True)])

    def _identification_group(self, fh: h5py.File) -> h5py.Group:
        if "identification" not in fh:
            raise RunFileError(f"{self.path}: holds no identification")
        return fh["identification"]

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
            version = int(fh.attrs["format_version"])
            record = json.loads(g.attrs["indicators"])
            channels, dofs = self._indicators(record, version, f"{key}: indicators")
            summary = {k: v for k, v in record.items() if k not in ("channels", "dofs", "indicators")}
            return IterationRecord(index, read_history(g["drive"]), read_history(g["response"]), channels, dofs,
                                   str(g.attrs["timestamp"]),
                                   read_history(g["drive_space"]) if "drive_space" in g else None, summary)

    def iteration_indicators(self, index: int) -> tuple[Indicators, Indicators, dict[str, Any]]:
        """The indicators per sensor channel and per DOF of complete iteration ``index`` and its
        summary (``gain_scale``, ``status``, times; ``floor`` and ``tolerance`` per channel and
        DOF where the engine measured a floor), without reading its drive or response."""
        with self._read() as fh:
            key = f"iterations/{index:04d}"
            if key not in fh or not bool(fh[key].attrs.get("complete", False)):
                raise RunFileError(f"{self.path}: holds no complete iteration {index}")
            version = int(fh.attrs["format_version"])
            record = json.loads(fh[key].attrs["indicators"])
        channels, dofs = self._indicators(record, version, f"{key}: indicators")
        summary = {k: v for k, v in record.items() if k not in ("channels", "dofs", "indicators")}
        return channels, dofs, summary

    def verification(self) -> VerificationRecord | None:
        with self._read() as fh:
            if "verification" not in fh:
                return None
            g = fh["verification"]
            version = int(fh.attrs["format_version"])
            record = json.loads(g.attrs["indicators"])
            channels, dofs = self._indicators(record, version, "verification: indicators")
            if version == 1:
                band = record.get("band_hz") or record.get("indicators", {}).get("band_hz")
            else:
                band = record.get("band_hz")
            span = record.get("span")
            best = record.get("best_iteration")
            return VerificationRecord(
                read_history(g["drive"]), read_history(g["response"]), channels, dofs,
                bool(g.attrs["converged"]), str(g.attrs["reason"]),
                (int(span[0]), int(span[1])) if span else None,
                (float(band[0]), float(band[1])) if band else None,
                int(best) if best is not None else None, str(g.attrs["timestamp"]))

    def _indicators(self, record: Mapping[str, Any], version: int, where: str) -> tuple[Indicators, Indicators]:
        from shakerlab.twr.indicators import Indicators

        try:
            if version == 1:
                band = record.get("band_hz") or record.get("indicators", {}).get("band_hz") or (0.0, 0.0)
                return _v1_rows(record["channels"], band), _v1_rows(record["dofs"], band)
            return Indicators.from_dict(record["channels"]), Indicators.from_dict(record["dofs"])
        except (KeyError, ShakerlabError) as exc:
            raise RunFileError(f"{self.path}: {where}: {exc}") from None


def _v1_rows(rows: list[dict[str, Any]], band: Any) -> Indicators:
    """Indicators from the per-channel rows of a format-version-1 run file (no peak or PSD values)."""
    import numpy as np

    from shakerlab.twr.indicators import Indicators

    def col(key: str) -> Any:
        return np.array([float(r.get(key, np.nan)) for r in rows], dtype=np.float64)

    comfort = all("weighted_rms_target" in r for r in rows) and bool(rows)
    nan = np.full(len(rows), np.nan)
    return Indicators(
        band=(float(band[0]), float(band[1])), names=tuple(str(r["name"]) for r in rows),
        units=tuple(str(r.get("unit", "")) for r in rows), target_rms=col("target_rms"),
        response_rms=col("response_rms"), energy_ratio=col("energy_error_ratio"),
        rms_ratio=col("rms_error_ratio"), response_energy_ratio=col("response_energy_ratio"),
        response_rms_ratio=col("rms_response_ratio"), peak_ratio=nan, peak_error=nan,
        psd_bands=(), psd_error_db=np.zeros((0, len(rows))),
        weightings=tuple(str(r["weighting"]) for r in rows) if comfort else None,
        weighted_rms=(col("weighted_rms_target"), col("weighted_rms_response")) if comfort else None,
        vdv=(col("vdv_target"), col("vdv_response")) if comfort else None,
    )


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
