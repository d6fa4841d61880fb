"""What the workers run: a target's survey, a group's shared identification, a job.

Each task takes the plain data of :mod:`shakerlab.batch.plan`, works in the batch folder
(which every worker must see at the same path) through the workflow's public steps
(:mod:`shakerlab.workflow`: validate, start_run, identify, continue_run, write_drive;
:func:`shakerlab.report.write_report`) and returns plain data. Every task is idempotent:
run again (a worker died before its result reached the client, or the same batch is run
a second time) it finds its work on disk and does only what is missing:

* a job whose ``job.json`` holds its key and whose run file is verified is skipped;
* a job whose run file holds its key and an identification continues after its last
  complete iteration (``shakerlab iterate --resume``), or is verified when its last
  iteration had ended the run (:func:`shakerlab.workflow.verify_stopped`), or only gets
  its drive file and report when the verification is there;
* a shared identification whose run file holds its key is reused.

A job's *key* is the SHA-256 of what determines its result: the target file's content,
the rig's fingerprint, the payload, the backend, every replication option and the
identification it uses; a run file of another key (the target file changed, another
tolerance, a new shared identification) is started over. A group's identification key
holds the targets' contents, so adding a target to a group identifies the group again
(the level must cover it).

A bad target (unreadable, corrupt, wrong rate, beyond reach) fails its jobs with a
one-line reason and nothing else; errors of the TWR engine (a :class:`ShakerlabError`)
fail the job they happen in. Anything else (a file system that fails, a bug) is raised,
so that Dask runs the task once more (``retries=1``), where it resumes. A job whose
worker died is run again by the scheduler; its attempts are counted in
``DIR/.batch/attempts/<job>.json`` and a third start in the same batch is refused, so
that a job that kills its worker is retried exactly once whatever the scheduler's
``allowed-failures``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from shakerlab import errors
from shakerlab.batch.catalogue import make_row
from shakerlab.batch.envelope import TargetSurvey, envelope_target, survey
from shakerlab.batch.plan import (
    STATE_DIR,
    BatchError,
    Group,
    JobSpec,
    RigSpec,
    Settings,
    target_path,
)
from shakerlab.errors import ShakerlabError

if TYPE_CHECKING:
    from shakerlab.rig import Rig
    from shakerlab.signals import TimeHistory
    from shakerlab.workflow import Session

MANIFEST = "manifest.json"


# --------------------------------------------------------------------------- results
@dataclass(frozen=True)
class Survey:
    """A target checked on a rig: ``ok`` with its survey and content hash, or the reason not."""

    target: str
    rig_sha256: str
    ok: bool
    reason: str = ""
    sha256: str | None = None
    data: TargetSurvey | None = None


@dataclass(frozen=True)
class SharedIdentification:
    """A group's identification: its run file (absolute) and key, or the reason it failed."""

    group: str
    ok: bool
    reason: str = ""
    run_file: str = ""
    key: str = ""
    reused: bool = False
    targets: int = 0
    wall_s: float = 0.0
    #: target -> why it was refused, for the group's targets whose survey failed
    refused: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class JobResult:
    """A job's catalogue row and how it got there (``note``: skipped, resumed, retried)."""

    name: str
    row: dict[str, Any]
    skipped: bool = False
    retried: bool = False
    note: str = ""
    #: s: ``work`` (replication or its resumption, drive file, report), ``cpu`` (the worker
    #: process's CPU time for the task); bytes the task read and wrote (``read_bytes``,
    #: ``written_bytes``: the batch folder's traffic, on a shared file system the network's)
    timings: dict[str, float] = field(default_factory=dict)


# --------------------------------------------------------------------------- helpers
def one_line(exc: BaseException) -> str:
    """An exception as one line, options in the command line's words (``--resample``)."""
    from shakerlab.cli import cli_spelling

    return errors.one_line(exc, cli_spelling)


def digest(data: Any) -> str:
    """SHA-256 of ``data`` as canonical JSON."""
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def write_manifest(settings: Settings) -> None:
    """``DIR/.batch/manifest.json``: what a worker checks to know it sees the batch folder."""
    from shakerlab.atomic import atomic_write_text

    atomic_write_text(settings.out_path / STATE_DIR / MANIFEST,
                      json.dumps({"invocation": settings.invocation, "version": settings.version}),
                      make_parents=True)


def check_worker(settings: Settings) -> None:
    """Refuse to work on a worker that runs another shakerlab or does not see the batch folder."""
    from shakerlab import __version__

    host = socket.gethostname()
    if settings.version and settings.version != __version__:
        raise BatchError(f"worker {host} runs shakerlab {__version__}, the batch {settings.version}")
    try:
        manifest = json.loads((settings.out_path / STATE_DIR / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        manifest = {}
    if manifest.get("invocation") != settings.invocation:
        raise BatchError(f"worker {host} does not see the batch folder {settings.out} (--out must be "
                         "on a file system every worker shares, at the same path)")


def load_rig(spec: RigSpec) -> Rig:
    from shakerlab import rig as rigmod
    from shakerlab.io.header import rig_fingerprint

    rig = rigmod.load(spec.source)
    if rig_fingerprint(rig) != spec.sha256:
        raise BatchError(f"rig {spec.label} on worker {socket.gethostname()} is not the rig file the "
                         "batch was started with (another content)")
    return rig


def read_target(spec: str) -> tuple[TimeHistory, str]:
    """A target and the SHA-256 of its file; errors name the file."""
    from shakerlab import io

    path = target_path(spec)
    try:
        raw = path.read_bytes()
        return io.read(path), hashlib.sha256(raw).hexdigest()
    except (ShakerlabError, OSError) as exc:
        text = one_line(exc)
        raise BatchError(text if str(path) in text else f"{path}: {text}") from None


def _session(settings: Settings, rig: Rig, target: TimeHistory, payload: str | None) -> Session:
    from shakerlab.drivers import open_backend
    from shakerlab.workflow import Session

    backend = open_backend(settings.backend, rig, **settings.backend_config(payload))
    return Session(rig=rig, backend=backend, target=target, options=settings.options())


def _run_settings(settings: Settings, rig: Rig, target: str, payload: str | None,
                  batch: dict[str, Any]) -> dict[str, Any]:
    """The run file's settings, as ``shakerlab replicate`` writes them, plus the batch's."""
    return {"rig": str(rig.source), "target": target, "backend": settings.backend, "seed": settings.seed,
            "payload": payload, "virtual": False, "batch": batch}


def _run_key(path: Path) -> str | None:
    from shakerlab.runfile import RunFile, RunFileError

    if not path.exists():
        return None
    try:
        return RunFile(path).settings().get("batch", {}).get("key")
    except (RunFileError, OSError, KeyError, ValueError):
        return None


def _relative(path: Path, out: Path) -> str:
    try:
        return path.relative_to(out).as_posix()
    except ValueError:
        return str(path)


# --------------------------------------------------------------------------- survey
def survey_task(target: str, rig_spec: RigSpec, settings: Settings) -> Survey:
    """Read and check ``target`` on the rig (:func:`shakerlab.workflow.validate`) and survey it.

    Never raises: any fault of the target is its jobs' reason.
    """
    from shakerlab.workflow import validate

    try:
        check_worker(settings)
        rig = load_rig(rig_spec)
        history, sha = read_target(target)
        rep = validate(_session(settings, rig, history, None))
        return Survey(target, rig_spec.sha256, True, sha256=sha, data=survey(rep))
    except Exception as exc:        # noqa: BLE001 -- a target's fault fails its jobs, not the batch
        reason = one_line(exc)
        name = Path(target_path(target) if not target.startswith("bundled:") else target).name
        return Survey(target, rig_spec.sha256, False, reason=reason if name in reason else f"{name}: {reason}")


# --------------------------------------------------------------------------- identification
def identification_key(group: Group, settings: Settings, surveys: list[Survey]) -> str:
    options = settings.options().to_dict()
    options.pop("stop", None)
    return digest({"rig": group.rig.sha256, "payload": group.payload, "backend": settings.backend,
                   "seed": settings.seed, "options": options,
                   "targets": sorted(s.sha256 or "" for s in surveys)})


def identification_task(group: Group, settings: Settings, surveys: list[Survey]) -> SharedIdentification:
    """Identify the group's rig and payload once, at the level of the group's envelope target.

    The identification is a run file of its own under ``DIR/_identification/<group>/``
    (its target the envelope, its settings the key, the targets and their envelope); a run
    file of the same key is reused.
    """
    from shakerlab.workflow import identify, start_run

    t0 = time.perf_counter()
    out = settings.out_path
    path = group.run_file(out)
    good = [s for s in surveys if s.ok and s.data is not None]
    refused = {s.target: s.reason for s in surveys if not s.ok}
    if not good:
        return SharedIdentification(group.name, False, "no target of the group could be read and checked",
                                    refused=refused)
    key = identification_key(group, settings, good)
    try:
        check_worker(settings)
        if _run_key(path) == key and _has_identification(path):
            return SharedIdentification(group.name, True, run_file=str(path), key=key, reused=True,
                                        targets=len(good), wall_s=time.perf_counter() - t0, refused=refused)
        rig = load_rig(group.rig)
        options = settings.options()
        envelope = envelope_target([s.data for s in good if s.data is not None], band=options.band,
                                   seed=settings.seed)
        session = _session(settings, rig, envelope, group.payload)
        rms = {name: float(max(s.data.rms[j] for s in good if s.data is not None))
               for j, name in enumerate(envelope.names)}
        batch = {"key": key, "group": group.name, "role": "shared identification",
                 "targets": [s.target for s in good], "envelope_rms": rms}
        with session.backend:
            run = start_run(path, session, _run_settings(settings, rig, f"envelope of {len(good)} targets",
                                                         group.payload, batch))
            identify(session, run, session.replication())
    except ShakerlabError as exc:
        return SharedIdentification(group.name, False, one_line(exc), run_file=str(path), key=key,
                                    refused=refused)
    return SharedIdentification(group.name, True, run_file=str(path), key=key, targets=len(good),
                                wall_s=time.perf_counter() - t0, refused=refused)


def _has_identification(path: Path) -> bool:
    from shakerlab.runfile import RunFile, RunFileError

    try:
        return RunFile(path).has_identification()
    except (RunFileError, OSError):
        return False


def adopt_identification(run: Any, shared: SharedIdentification, out: Path) -> None:
    """Copy a shared identification (records, FRF, summary) into a job's run file, its
    summary naming where it came from, so that the run file is whole on its own
    (``iterate --resume``, ``report``)."""
    from shakerlab.runfile import RunFile

    source = RunFile(shared.run_file)
    excitation, response, frf, summary = source.identification()
    summary = {**summary, "shared": {"run_file": _relative(Path(shared.run_file), out), "key": shared.key,
                                     "group": shared.group, "targets": shared.targets,
                                     "created": source.attrs().get("created")}}
    run.write_identification(excitation, response, frf, summary)


# --------------------------------------------------------------------------- job
def io_counters() -> tuple[float, float]:
    """Bytes this process has read and written so far (Linux: ``rchar``, ``wchar``)."""
    try:
        import psutil

        io = psutil.Process().io_counters()
        return float(io.read_chars), float(io.write_chars)
    except (AttributeError, OSError):     # a platform without per-process I/O counters
        return 0.0, 0.0


def _attempts_path(out: Path, name: str) -> Path:
    return out / STATE_DIR / "attempts" / f"{name}.json"


def _attempts(path: Path) -> list[dict[str, Any]]:
    try:
        return list(json.loads(path.read_text(encoding="utf-8")))
    except (OSError, ValueError):
        return []


def begin_attempt(out: Path, name: str, invocation: str) -> int:
    """Record the start of an attempt; returns how many earlier attempts of this batch died.

    Raises:
        BatchError: two attempts of this batch died already (the job was retried once).
    """
    from shakerlab.atomic import atomic_write_text

    path = _attempts_path(out, name)
    history = _attempts(path)
    died = sum(1 for a in history if a.get("invocation") == invocation and not a.get("finished"))
    if died >= 2:
        raise BatchError(f"the worker running this job died twice ({history[-1].get('host')}, pid "
                         f"{history[-1].get('pid')}: killed, or out of memory); not tried again")
    history.append({"invocation": invocation, "host": socket.gethostname(), "pid": os.getpid(),
                    "started": time.time(), "finished": False})
    atomic_write_text(path, json.dumps(history, indent=1), make_parents=True)
    return died


def end_attempt(out: Path, name: str) -> None:
    from shakerlab.atomic import atomic_write_text

    path = _attempts_path(out, name)
    history = _attempts(path)
    for a in reversed(history):
        if a.get("pid") == os.getpid() and not a.get("finished"):
            a["finished"] = True
            break
    atomic_write_text(path, json.dumps(history, indent=1), make_parents=True)


def job_key(job: JobSpec, settings: Settings, target_sha256: str, shared: SharedIdentification | None) -> str:
    return digest({"target": target_sha256, "rig": job.rig.sha256, "payload": job.payload,
                   "backend": settings.backend, "seed": settings.seed,
                   "options": settings.options().to_dict(), "identification": shared.key if shared else "own"})


def _run_state(path: Path, key: str) -> tuple[str, int]:
    """``(state, last complete iteration)``: ``new``, ``iterating``, ``stopped`` or ``verified``."""
    from shakerlab.runfile import RunFile

    if _run_key(path) != key or not _has_identification(path):
        return "new", 0
    run = RunFile(path)
    done = run.iteration_indices()
    if run.attrs().get("status") in ("converged", "not converged"):
        return "verified", done[-1] if done else 0
    if done and run.iteration(done[-1]).status is not None:
        return "stopped", done[-1]
    return "iterating", done[-1] if done else 0


def _completed(folder: Path, key: str, report: bool) -> dict[str, Any] | None:
    """The stored row of a complete job of this key (with its report when one is asked for), else None."""
    if report and not (folder / "report" / "index.html").is_file():
        return None
    try:
        record = json.loads((folder / "job.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if record.get("key") != key or record.get("row", {}).get("status") == "failed":
        return None
    if not (folder / "run.h5").is_file() or _run_state(folder / "run.h5", key)[0] != "verified":
        return None
    return dict(record["row"])


def _verdict(path: Path) -> tuple[str, str, int, float | None]:
    """``(status, reason, iterations, worst true RMS error ratio)`` of a verified run file."""
    from shakerlab.runfile import RunFile

    run = RunFile(path)
    ver = run.verification()
    done = run.iteration_indices()
    if ver is None:
        raise BatchError(f"{path}: holds no verification")
    ratios = [float(r) for ind in (ver.dofs, ver.channels) for r in ind.rms_ratio]
    status = "converged" if ver.converged else "not converged"
    return status, ver.reason, done[-1] if done else 0, max(ratios) if ratios else None


def _advance(job: JobSpec, settings: Settings, session: Session, key: str,
             shared: SharedIdentification | None, batch: dict[str, Any]) -> str:
    """Bring the job's run file to a verification (new, resumed or verified); returns what was done."""
    from shakerlab.runfile import RunFile
    from shakerlab.workflow import continue_run, replicate, start_run, validate, verify_stopped

    out = settings.out_path
    path = job.run_file(out)
    state, last = _run_state(path, key)
    with session.backend:
        if state == "new":
            for stale in (job.folder(out) / "job.json", job.folder(out) / "drive.drv"):
                stale.unlink(missing_ok=True)
            extra = _run_settings(settings, session.rig, job.target, job.payload, batch)
            if shared is None:
                replicate(session, path, settings=extra, rep=validate(session))
            else:
                run = start_run(path, session, extra)
                adopt_identification(run, shared, out)
                continue_run(session, run, resume=False)
            return ""
        if state == "iterating":
            continue_run(session, RunFile(path), resume=True)
            return f"resumed after iteration {last}" if last else "resumed after the identification"
        if state == "stopped":
            verify_stopped(session, RunFile(path))
            return f"resumed at the verification (iteration {last} had ended the run)"
    return "resumed after the verification"


def job_row(job: JobSpec, settings: Settings, *, status: str, reason: str, iterations: int = 0,
            worst: float | None = None, drive: str | None = None, wall_s: float = 0.0) -> dict[str, Any]:
    """The catalogue row of ``job`` (:func:`shakerlab.batch.catalogue.make_row`)."""
    out = settings.out_path
    return make_row(target=job.target, rig=job.rig.label, payload=job.payload, status=status, reason=reason,
                    iterations=iterations, worst_rms_error_ratio=worst, run_file=_relative(job.run_file(out), out),
                    drive_file=drive, identification=identification_label(job, settings), wall_s=wall_s)


def identification_label(job: JobSpec, settings: Settings) -> str:
    """The run file (relative to DIR) whose identification ``job`` uses: its group's, or its own."""
    out = settings.out_path
    path = job.run_file(out) if settings.identify_each else Group(job.group, job.rig, job.payload).run_file(out)
    return _relative(path, out)


def job_task(job: JobSpec, settings: Settings, shared: SharedIdentification | None) -> JobResult:
    """Run one job to its catalogue row: replicate (or resume), drive file, report, ``job.json``.

    ``shared`` is the group's identification (with its refused targets), None with
    ``--identify-each``.
    """
    from shakerlab.atomic import atomic_write_text
    from shakerlab.report import write_report
    from shakerlab.runfile import RunFile
    from shakerlab.workflow import write_drive

    t0 = time.perf_counter()
    cpu0 = time.process_time()
    out = settings.out_path
    folder = job.folder(out)
    path = job.run_file(out)

    def row(status: str, reason: str, iterations: int = 0, worst: float | None = None,
            drive: str | None = None) -> dict[str, Any]:
        return job_row(job, settings, status=status, reason=reason, iterations=iterations,
                       worst=worst, drive=drive, wall_s=time.perf_counter() - t0)

    def failed(reason: str) -> JobResult:
        done = 0
        with contextlib.suppress(Exception):
            done = (RunFile(path).iteration_indices() or [0])[-1] if path.exists() else 0
        return JobResult(job.name, row("failed", reason, done))

    try:
        check_worker(settings)
    except BatchError as exc:
        return failed(one_line(exc))
    if shared is not None and job.target in shared.refused:
        return failed(shared.refused[job.target])
    if shared is not None and not shared.ok:
        return failed(f"shared identification {shared.group} failed: {shared.reason}")
    try:
        rig = load_rig(job.rig)
        target, sha = read_target(job.target)
    except ShakerlabError as exc:
        return failed(one_line(exc))
    key = job_key(job, settings, sha, shared)
    done_row = _completed(folder, key, settings.report)
    if done_row is not None:
        return JobResult(job.name, done_row, skipped=True)
    try:
        died = begin_attempt(out, job.name, settings.invocation)
    except BatchError as exc:
        return failed(one_line(exc))
    batch = {"key": key, "job": job.name,
             "identification": {"run_file": identification_label(job, settings),
                                "key": shared.key if shared else None, "shared": shared is not None}}
    io0 = io_counters()
    t_work = time.perf_counter()
    try:
        note = _advance(job, settings, _session(settings, rig, target, job.payload), key, shared, batch)
        drive = folder / "drive.drv"
        write_drive(RunFile(path), drive)
        page = folder / "report" / "index.html"
        if settings.report and not (page.is_file() and page.stat().st_mtime >= path.stat().st_mtime):
            write_report(path, page.parent)
        work = time.perf_counter() - t_work
        status, reason, iterations, worst = _verdict(path)
    except ShakerlabError as exc:
        end_attempt(out, job.name)
        return failed(one_line(exc))
    if died:
        note = f"retried after its worker died; {note or 'started over'}"
    if note:
        reason = f"{reason} ({note})"
    io1 = io_counters()
    timings = {"work": work, "cpu": time.process_time() - cpu0,
               "read_bytes": io1[0] - io0[0], "written_bytes": io1[1] - io0[1]}
    result = JobResult(job.name, row(status, reason, iterations, worst, _relative(drive, out)),
                       retried=bool(died), note=note, timings=timings)
    atomic_write_text(folder / "job.json", json.dumps({"key": key, "row": result.row}, indent=2) + "\n")
    end_attempt(out, job.name)
    return result
