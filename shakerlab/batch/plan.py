"""A batch's plan: one job per target x rig x payload, its folder, its identification group.

Everything here is plain, picklable data that the client sends to the workers: paths are
absolute (a worker on another host sees the batch folder and the targets at the same
paths, on a shared file system), a bundled rig travels by name (each worker resolves it
in its own installation, and checks the fingerprint).

Folder layout of ``DIR`` (``--out``)::

    DIR/catalogue.json          every job's row (:mod:`shakerlab.batch.catalogue`)
    DIR/index.html              the sortable table of the jobs, linking their reports
    DIR/<job>/run.h5            the job's run file (:mod:`shakerlab.runfile`)
    DIR/<job>/drive.drv         the verified drive with its header
    DIR/<job>/report/index.html the job's report
    DIR/<job>/job.json          the job's row once it is complete (a re-run skips it)
    DIR/_identification/<group>/run.h5
                                a group's shared identification (its target is the
                                group's envelope, :mod:`shakerlab.batch.envelope`)
    DIR/.batch/                 book-keeping: the lock of the running batch, the manifest
                                the workers check they see, each job's attempts

``<job>`` is ``<target>__<rig>__<payload>`` (the target file's stem, the rig's name, the
payload or ``rigid``), with a short hash of the full path (or rig fingerprint) added where
two targets (rigs) would otherwise share a name; ``<group>`` is ``<rig>__<payload>``.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from shakerlab.errors import ShakerlabError

if TYPE_CHECKING:
    from shakerlab.twr.iteration import ReplicationOptions

#: prefix of a bundled target (``bundled:IX``)
BUNDLED = "bundled:"
#: folder of the shared identifications under DIR
IDENTIFICATION_DIR = "_identification"
#: folder of the book-keeping under DIR
STATE_DIR = ".batch"
#: backends a batch may use: offline drive generation, never hardware
BACKENDS = ("sim", "model")


class BatchError(ShakerlabError, ValueError):
    """A batch cannot be planned or run (options, folder, cluster)."""


@dataclass(frozen=True)
class RigSpec:
    """A rig of the batch.

    Attributes:
        label: as given on the command line (the catalogue's ``rig``).
        source: what a worker loads: a bundled rig's name or a rig file's absolute path.
        name: the rig's name (its file's ``name``).
        sha256: :func:`shakerlab.io.header.rig_fingerprint` of its content.
    """

    label: str
    source: str
    name: str
    sha256: str


@dataclass(frozen=True)
class Settings:
    """The options every job of one batch shares (and what the workers check)."""

    out: str
    backend: str = "sim"
    tolerance: float = 0.05
    max_iterations: int = 6
    seed: int = 0
    resample: bool = False
    identify_each: bool = False
    report: bool = True
    version: str = ""
    invocation: str = ""

    def options(self) -> ReplicationOptions:
        from shakerlab.workflow import make_options

        return make_options(tolerance=self.tolerance, max_iterations=self.max_iterations,
                            phase_seed=self.seed, resample=self.resample)

    def backend_config(self, payload: str | None) -> dict[str, Any]:
        """Keyword arguments of :func:`shakerlab.drivers.open_backend` for ``payload``."""
        return {"seed": self.seed, "payload": payload} if self.backend == "sim" else {}

    @property
    def out_path(self) -> Path:
        return Path(self.out)


@dataclass(frozen=True)
class Group:
    """Jobs on one rig with one payload: they share one identification."""

    name: str
    rig: RigSpec
    payload: str | None

    def run_file(self, out: Path) -> Path:
        return out / IDENTIFICATION_DIR / self.name / "run.h5"


@dataclass(frozen=True)
class JobSpec:
    """One target on one rig with one payload."""

    name: str
    target: str
    rig: RigSpec
    payload: str | None
    group: str

    def folder(self, out: Path) -> Path:
        return out / self.name

    def run_file(self, out: Path) -> Path:
        return self.folder(out) / "run.h5"


@dataclass(frozen=True)
class Plan:
    jobs: tuple[JobSpec, ...]
    groups: tuple[Group, ...]
    surveys: tuple[tuple[str, RigSpec], ...] = field(default=())   #: distinct (target, rig)


def target_spec(target: str) -> str:
    """A target as a worker reads it: ``bundled:IX`` (upper case) or an absolute path."""
    if target.lower().startswith(BUNDLED):
        return BUNDLED + target[len(BUNDLED):].strip().upper()
    return str(Path(target).expanduser().absolute())


def target_path(spec: str) -> Path:
    """The file of a target spec (a bundled target's file in this installation)."""
    if spec.lower().startswith(BUNDLED):
        from shakerlab.synth import bundled_target

        return bundled_target(spec[len(BUNDLED):])
    return Path(spec)


def _stem(spec: str) -> str:
    return spec[len(BUNDLED):] if spec.startswith(BUNDLED) else Path(spec).stem


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("._") or "job"


def _short(text: str) -> str:
    return hashlib.sha1(text.encode("utf-8")).hexdigest()[:6]


def _unique_names(keys: Sequence[str], names: Sequence[str]) -> dict[str, str]:
    """``key -> name``, with ``-<hash of key>`` added to the names two keys share."""
    count: dict[str, int] = {}
    for n in names:
        count[n] = count.get(n, 0) + 1
    return {k: (n if count[n] == 1 else f"{n}-{_short(k)}") for k, n in zip(keys, names, strict=True)}


def _no_repeats(what: str, keys: Sequence[Any], given: Sequence[str]) -> None:
    seen: set[Any] = set()
    for key, label in zip(keys, given, strict=True):
        if key in seen:
            raise BatchError(f"{what} {label} is given twice")
        seen.add(key)


def make_plan(targets: Sequence[str], rigs: Sequence[RigSpec], payloads: Sequence[str | None]) -> Plan:
    """The jobs of ``targets x rigs x payloads`` (in that order) and their groups.

    Raises:
        BatchError: no target, or a target, rig or payload given twice.
    """
    if not targets:
        raise BatchError("give at least one target")
    specs = [target_spec(t) for t in targets]
    _no_repeats("target", specs, list(targets))
    _no_repeats("rig", [r.sha256 for r in rigs], [r.label for r in rigs])
    _no_repeats("payload", list(payloads), [p or "rigid" for p in payloads])
    target_names = _unique_names(specs, [_safe(_stem(s)) for s in specs])
    rig_names = _unique_names([r.sha256 for r in rigs], [_safe(r.name) for r in rigs])
    jobs: list[JobSpec] = []
    groups: dict[str, Group] = {}
    for spec in specs:
        for rig in rigs:
            for payload in payloads:
                group = f"{rig_names[rig.sha256]}__{_safe(payload or 'rigid')}"
                groups.setdefault(group, Group(group, rig, payload))
                jobs.append(JobSpec(f"{target_names[spec]}__{group}", spec, rig, payload, group))
    surveys = tuple((spec, rig) for spec in specs for rig in rigs)
    return Plan(tuple(jobs), tuple(groups.values()), surveys)


def rig_spec(rig: str | None) -> RigSpec:
    """A rig as given on the command line (a file or a bundled rig's name; None: the default),
    loaded and checked here.

    Raises:
        RigFileError: the rig file is missing or invalid.
    """
    from shakerlab import rig as rigmod
    from shakerlab.io.header import rig_fingerprint

    path = rigmod.resolve(rig)
    loaded = rigmod.load(path)
    bundled = rig is None or path != Path(rig)
    source = path.stem if bundled else str(path.expanduser().absolute())
    return RigSpec(label=rig or path.stem, source=source, name=loaded.name, sha256=rig_fingerprint(loaded))
