"""The console's runs folder (``--runs DIR``): targets, drives and finished runs, by name.

Everything the page names is a path relative to the runs folder (POSIX separators) or a
bundled target ``bundled:IX`` (``XIV``, ``XVIII``); :meth:`RunsFolder.resolve` refuses
any other name (absolute paths, ``..``, links out of the folder, characters outside
letters, digits, ``. _ - /`` and space), so a browser can neither read nor write outside
the folder.

Layout the console writes::

    DIR/targets/NAME          uploaded targets
    DIR/drives/NAME           uploaded drives
    DIR/STAMP-KIND-STEM/      one folder per job: run.h5, drive.drv, report/ (replicate,
                              identify, iterate), response.h5 (play), job.json
"""

from __future__ import annotations

import re
import time
from pathlib import Path
from typing import Any

from shakerlab.errors import ShakerlabError
from shakerlab.io import FORMATS

#: suffixes of the time-history formats :mod:`shakerlab.io` reads (its :data:`~shakerlab.io.FORMATS`)
HISTORY_SUFFIXES: tuple[str, ...] = tuple(s for _module, suffixes in FORMATS.values() for s in suffixes)
#: an uploaded file is refused above this size, bytes
MAX_UPLOAD_BYTES = 256 * 1024 * 1024
#: names the page may use: relative POSIX paths of these characters
_NAME_RE = re.compile(r"^[A-Za-z0-9_.\- ]+(/[A-Za-z0-9_.\- ]+)*$")
_FILE_RE = re.compile(r"^[A-Za-z0-9_.\-]+$")
BUNDLED = "bundled:"
#: files a job writes into its folder (not offered as targets)
_OUTPUTS = ("run.h5", "response.h5")


class RunsError(ShakerlabError):
    """A name that is not a file or run of the runs folder, or an upload that is refused."""


class RunsFolder:
    """Targets, drives and runs under one folder (created if missing)."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root).resolve()
        self.root.mkdir(parents=True, exist_ok=True)

    # ------------------------------------------------------------------ names
    def resolve(self, name: str, *, kind: str = "file") -> Path:
        """The path of ``name`` inside the folder; ``kind`` ``"file"`` or ``"run"`` (a folder with run.h5).

        Raises:
            RunsError: a name outside the folder, of other characters, or not there.
        """
        if not isinstance(name, str) or not name or len(name) > 240 or not _NAME_RE.match(name):
            raise RunsError(f"{kind} {str(name)[:60]!r}: not a name in the runs folder "
                            "(letters, digits, . _ - space, folders separated by /)")
        if any(part in (".", "..") for part in name.split("/")):
            raise RunsError(f"{kind} {name!r}: '.' and '..' are not allowed")
        path = (self.root / name).resolve()
        if self.root not in path.parents:
            raise RunsError(f"{kind} {name!r}: outside the runs folder")
        if kind == "run":
            if not (path / "run.h5").is_file():
                raise RunsError(f"run {name!r}: no run.h5 in {path}")
        elif not path.is_file():
            raise RunsError(f"{kind} {name!r}: no such file in the runs folder {self.root}")
        return path

    def read_history(self, name: str, *, kind: str = "target") -> tuple[Any, str]:
        """``(TimeHistory, label)`` of a target or drive name (``bundled:IX`` for a bundled target)."""
        from shakerlab import io

        if kind == "target" and name.lower().startswith(BUNDLED):
            from shakerlab.synth import BUNDLED_CONDITIONS, bundled_target

            cond = name[len(BUNDLED):]
            if cond.upper() not in BUNDLED_CONDITIONS:
                raise RunsError(f"target {name!r}: bundled targets are {', '.join(BUNDLED_CONDITIONS)}")
            return io.read(bundled_target(cond)), f"bundled:{cond.upper()}"
        return io.read(self.resolve(name, kind=kind)), name

    def new_job_folder(self, kind: str, stem: str) -> Path:
        """A fresh folder ``STAMP-KIND-STEM`` for a job's output."""
        clean = re.sub(r"[^A-Za-z0-9_\-]+", "_", stem)[:40].strip("_") or "run"
        base = f"{time.strftime('%Y%m%d-%H%M%S')}-{kind}-{clean}"
        for k in range(1000):
            folder = self.root / (base if k == 0 else f"{base}-{k}")
            try:
                folder.mkdir(parents=True)
            except FileExistsError:
                continue
            return folder
        raise RunsError(f"cannot make a folder for {base} in {self.root}")

    def name_of(self, path: Path) -> str:
        return path.resolve().relative_to(self.root).as_posix()

    # ------------------------------------------------------------------ uploads
    def save_upload(self, kind: str, filename: str, data: bytes) -> str:
        """Write an uploaded target or drive (checked by reading it) and return its name."""
        from shakerlab import io

        if kind not in ("target", "drive"):
            raise RunsError(f"upload kind {kind!r}: must be target or drive")
        if not isinstance(filename, str) or not _FILE_RE.match(filename) or filename.startswith("."):
            raise RunsError(f"upload file name {str(filename)[:60]!r}: letters, digits and . _ - only")
        if Path(filename).suffix.lower() not in HISTORY_SUFFIXES:
            raise RunsError(f"upload {filename!r}: not a time-history file ({' '.join(HISTORY_SUFFIXES)})")
        if len(data) > MAX_UPLOAD_BYTES:
            raise RunsError(f"upload {filename!r}: {len(data)} bytes exceed {MAX_UPLOAD_BYTES}")
        folder = self.root / f"{kind}s"
        folder.mkdir(exist_ok=True)
        dest = folder / filename
        # a hidden file of the same suffix (the reader goes by it), renamed once it reads
        tmp = folder / f".upload-{time.monotonic_ns()}{dest.suffix}"
        try:
            tmp.write_bytes(data)
            try:
                io.read(tmp)
            except ShakerlabError as exc:
                raise RunsError(f"upload {filename!r}: {' '.join(str(exc).split())}".replace(str(tmp), filename)) from None
            tmp.replace(dest)
        finally:
            tmp.unlink(missing_ok=True)
        return self.name_of(dest)

    # ------------------------------------------------------------------ listing
    def listing(self) -> dict[str, Any]:
        """``{"targets": [name], "drives": [name], "runs": [{...}]}`` (runs newest first)."""
        from shakerlab.synth import BUNDLED_CONDITIONS

        targets = [f"{BUNDLED}{c}" for c in BUNDLED_CONDITIONS]
        drives: list[str] = []
        runs: list[dict[str, Any]] = []
        for path in sorted(self.root.rglob("*")):
            if any(p.startswith(".") for p in path.relative_to(self.root).parts):
                continue
            if path.is_dir():
                if (path / "run.h5").is_file():
                    runs.append(self._run_info(path))
                continue
            if "report" in path.relative_to(self.root).parts[:-1]:
                continue
            suffix = path.suffix.lower()
            if suffix not in HISTORY_SUFFIXES or path.name in _OUTPUTS:
                continue
            (drives if suffix == ".drv" or path.parent.name == "drives" else targets).append(self.name_of(path))
        runs.sort(key=lambda r: r["name"], reverse=True)
        return {"targets": targets, "drives": drives, "runs": runs}

    def _run_info(self, folder: Path) -> dict[str, Any]:
        from shakerlab.runfile import RunFile

        name = self.name_of(folder)
        info: dict[str, Any] = {"name": name, "status": "unreadable", "iterations": 0,
                                "identified": False, "report": None, "drive": None}
        try:
            run = RunFile(folder / "run.h5")
            attrs = run.attrs()
            info.update(status=str(attrs.get("status", "")), reason=str(attrs.get("reason", "")),
                        created=str(attrs.get("created", "")), iterations=len(run.iteration_indices()),
                        identified=run.has_identification(),
                        target=str(run.settings().get("target", "")))
        except (ShakerlabError, OSError) as exc:
            info["reason"] = " ".join(str(exc).split())
        if (folder / "report" / "index.html").is_file():
            info["report"] = f"/runs/{name}/report/index.html"
        if (folder / "drive.drv").is_file():
            info["drive"] = f"{name}/drive.drv"
        return info
