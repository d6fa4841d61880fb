"""The operator workflow: replicate, identify, iterate (and resume), verify, report.

The steps are module functions that the CLI (:mod:`shakerlab.cli.workflow`) wraps; they
take a :class:`Session` (rig, backend, target, options) and a :class:`RunFile`, write
every completed step to the run file before going on, and report progress through a
:class:`Progress` sink (the CLI's is a rich progress bar with the live error per
channel; tests use a silent one).

Data flows one way: target file -> signals -> TWR engine -> rig interface -> backend ->
response -> indicators -> run file and report.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from shakerlab.compare import indicator_rows
from shakerlab.drivers.base import FloatArray, RigInterface, RigState, RigStatus, RigWrapper
from shakerlab.errors import ReplicationError
from shakerlab.progress import Progress
from shakerlab.runfile import RunFile, RunFileError

if TYPE_CHECKING:
    from shakerlab.rig import Rig
    from shakerlab.signals import TimeHistory
    from shakerlab.twr.indicators import Indicators
    from shakerlab.twr.iteration import (
        Identification,
        IterationResult,
        Replication,
        ReplicationOptions,
    )
    from shakerlab.twr.records import Verification
    from shakerlab.twr.replicate import Verdict

DEFAULT_OUT = Path("shakerlab-run")
DEFAULT_CONDITION = "IX"


class _ProgressBackend(RigWrapper):
    """The session's backend with a progress report around every play.

    A rig interface in its own right (the engine takes one), it holds no state of its
    own: every call goes to the backend, whose state it shows.
    """

    def __init__(self, backend: RigInterface, progress: Progress) -> None:
        super().__init__(backend)
        self._progress = progress
        self.plays = 0

    @property
    def state(self) -> RigState:
        return self.inner.state

    def open(self) -> RigInterface:
        self.inner.open()
        return self

    def close(self) -> None:
        self.inner.close()

    def arm(self) -> None:
        self.inner.arm()

    def disarm(self) -> None:
        self.inner.disarm()

    def abort(self) -> None:
        self.inner.abort()

    def estop(self) -> None:
        self.inner.estop()

    def status(self) -> RigStatus:
        return self.inner.status()

    def validate_drive(self, drive: TimeHistory) -> FloatArray:
        return self.inner.validate_drive(drive)

    def check_envelope(self, setpoints: FloatArray, what: str = "drive") -> None:
        self.inner.check_envelope(setpoints, what)

    def stream(self, blocks: Iterable[FloatArray]) -> Iterator[FloatArray]:
        return self.inner.stream(blocks)

    def play(self, drive: TimeHistory, *, block_size: int | None = None,
             progress: Callable[[int, int], None] | None = None) -> TimeHistory:
        self.plays += 1
        callback = self._progress.play(f"play {self.plays}", drive.n_samples)

        def report(done: int, total: int) -> None:
            callback(done, total)
            if progress is not None:
                progress(done, total)

        try:
            return self.inner.play(drive, block_size=block_size, progress=report)
        finally:
            self._progress.end_play()

    # the primitives are never reached: every public call above goes to the backend
    def _open(self) -> None:
        self.inner.open()

    def _close(self) -> None:
        self.inner.close()

    def _arm(self) -> None:
        self.inner.arm()

    def _disarm(self) -> None:
        self.inner.disarm()

    def _exchange(self, setpoints: FloatArray) -> FloatArray:
        raise NotImplementedError("a progress wrapper plays through its backend's play/stream")

    def _stop(self, emergency: bool) -> None:
        (self.inner.estop if emergency else self.inner.abort)()


@dataclass
class Session:
    """Everything a replication needs, resolved from the command line or a run file."""

    rig: Rig
    backend: RigInterface
    target: TimeHistory
    options: ReplicationOptions
    progress: Progress = field(default_factory=Progress)

    def replication(self) -> Replication:
        from shakerlab.twr.iteration import Replication

        return Replication(self.rig, _ProgressBackend(self.backend, self.progress),
                           self.target, options=self.options)


def default_target() -> TimeHistory:
    """The bundled harvesting target (condition IX) of the main job."""
    from shakerlab import io
    from shakerlab.synth import bundled_target

    return io.read(bundled_target(DEFAULT_CONDITION))


def make_options(*, tolerance: float = 0.05, max_iterations: int = 6, phase_seed: int = 0,
                 **overrides: Any) -> ReplicationOptions:
    """Replication options from the CLI's knobs (tolerance, iterations, the identification's
    ``phase_seed``: the CLI's ``--seed``) plus overrides."""
    from dataclasses import replace

    from shakerlab.twr.iteration import ReplicationOptions

    base = ReplicationOptions()
    stop = replace(base.stop, tolerance=tolerance, max_iterations=max_iterations)
    ident = replace(base.identification, phase_seed=phase_seed)
    try:
        return replace(base, stop=stop, identification=ident, **overrides)
    except TypeError as exc:
        raise ReplicationError(f"unknown replication option: {exc}") from None


def options_from_dict(data: dict[str, Any]) -> ReplicationOptions:
    """Rebuild :class:`ReplicationOptions` from the run file's ``settings['options']``."""
    from dataclasses import fields

    from shakerlab.twr.indicators import StopCriteria
    from shakerlab.twr.iteration import IdentificationOptions, ReplicationOptions

    known = {f.name for f in fields(ReplicationOptions)}
    kw: dict[str, Any] = {}
    for key, value in data.items():
        if key not in known or (isinstance(value, str) and value.startswith("callable ")):
            continue
        if key == "stop":
            value = StopCriteria(**value)
        elif key == "identification":
            value = dict(value)
            if "seed" in value:          # run files before the phase seed had its own name
                value["phase_seed"] = value.pop("seed")
            value = IdentificationOptions(**value)
        elif isinstance(value, list):
            value = tuple(value)
        kw[key] = value
    return ReplicationOptions(**kw)


# --------------------------------------------------------------------------- validation
def check_reach(rep: Replication) -> None:
    """Refuse, before anything is identified or played, a target clearly beyond the rig's reach
    (:meth:`~shakerlab.twr.iteration.Replication.reachability`: the rig file's nominal model).

    Raises:
        ReplicationError: naming the leg or the supply, the limit, the excess and the time in
            the target.
    """
    reason = rep.reachability()
    if reason is not None:
        raise ReplicationError(reason)


def validate(session: Session) -> Replication:
    """The replication of the session's target, after every check that needs no rig time.

    The engine checks the target (rate, channels, units, content in the band, options);
    :func:`check_reach` refuses a target clearly beyond the rig's reach. Nothing is
    written or played: a refused target leaves nothing behind.

    Raises:
        ReplicationError: what is wrong with the target (with the option that fixes it,
            where one does).
    """
    rep = session.replication()
    check_reach(rep)
    return rep


# --------------------------------------------------------------------------- steps
def start_run(path: Path, session: Session, extra_settings: dict[str, Any]) -> RunFile:
    settings = {"options": session.options.to_dict(), **extra_settings}
    return RunFile.create(path, rig=session.rig, target=session.target, settings=settings)


def record_identification(run: RunFile, ident: Identification) -> None:
    """Write an identification to the run file: every experiment of its last step, one
    after the other (the report's coherence needs them all), and its FRF."""
    from shakerlab.signals import concatenate

    excitation = concatenate(list(ident.drives))
    response = concatenate(list(ident.responses))
    run.write_identification(excitation, response, ident.frf,
                             {**ident.to_dict(), "experiment_samples": [d.n_samples for d in ident.drives]})


def identify(session: Session, run: RunFile, rep: Replication | None = None) -> Replication:
    """``shakerlab identify``: identify the rig and write the identification to the run file."""
    rep = rep or session.replication()
    session.progress.stage("identification")
    with rep:
        record_identification(run, rep.identify())
    return rep


def load_identification(session: Session, run: RunFile) -> Replication:
    """A replication that uses the FRF stored in the run file, and the noise of one play
    that identification measured (the floors the stop and the verdict allow for), as the
    identification's own replication had them."""
    from shakerlab.twr.records import NoiseFloor

    rep = session.replication()
    frf, summary = run.identification_model()
    rep.use_model(frf)
    if summary.get("noise"):
        rep.noise = NoiseFloor.from_dict(summary["noise"])
    return rep


def calibrate_twin(run: RunFile, rep: Replication) -> None:
    """Give ``rep`` the twin its options ask for (``first_drive="twin"``), fitted to the run
    file's identification records (the identification's own replication fitted it to the
    same records as they were played)."""
    from shakerlab.twr.twin import calibrate

    drives, responses = run.identification_records()
    rep.use_twin(calibrate(rep.rig, drives, responses, records=rep.options.twin_records))


def resume_from(run: RunFile, rep: Replication) -> None:
    """Continue ``rep`` after the last complete iteration in the run file (its drive and
    response are taken from the file, not played again)."""
    done = run.iteration_indices()
    if not done:
        return
    last = run.iteration(done[-1])
    if last.status is not None:
        raise ReplicationError(
            f"{run.path}: iteration {last.index} already ended the run ({last.status}); nothing to resume"
        )
    drive = last.drive_space if last.drive_space is not None else last.drive
    rep.resume(drive, iteration=last.index, response=last.response)


def iteration_recorder(run: RunFile, rep: Replication) -> Callable[[IterationResult], None]:
    """What writes each completed iteration to the run file, before the next is computed."""
    from shakerlab.twr.replicate import channel_and_dof_indicators, floors_and_tolerances

    def record(result: IterationResult) -> None:
        sens, dof = channel_and_dof_indicators(rep, result.response)
        summary = {k: v for k, v in result.to_dict().items() if k != "indicators"}
        summary.update(floors_and_tolerances(rep, sens, dof))
        if rep.twin is not None and result.iteration == 1:
            summary["twin"] = rep.twin_record()
        if (solved := rep.twin_correction_record(result.iteration)) is not None:
            summary["twin_correction"] = solved
        run.append_iteration(result.iteration, result.drive, result.response, channels=sens, dofs=dof,
                             summary=summary, drive_space=result.drive_space)

    return record


@dataclass
class Outcome:
    converged: bool
    reason: str
    iterations: int
    best_iteration: int
    channels: list[dict[str, Any]]
    dofs: list[dict[str, Any]]
    band: tuple[float, float]
    tolerance: float
    run_path: Path
    drive_path: Path | None = None
    drive_header: dict[str, str] | None = None
    report_path: Path | None = None
    timings: dict[str, float] = field(default_factory=dict)
    history: list[dict[str, Any]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {
            "converged": self.converged, "reason": self.reason, "iterations": self.iterations,
            "best_iteration": self.best_iteration, "band_hz": list(self.band), "tolerance": self.tolerance,
            "channels": self.channels, "dofs": self.dofs, "run_file": str(self.run_path),
            "drive_file": str(self.drive_path) if self.drive_path else None,
            "drive_header": self.drive_header,
            "report": str(self.report_path) if self.report_path else None, "timings_s": self.timings,
            "history": self.history,
        }


def history_rows(run: RunFile) -> list[dict[str, Any]]:
    """One object per play in the run file: the worst DOF or channel of the target's kind,
    relative to its tolerance too, the gain the engine used (the shape of convergence), and
    the largest model error of the play's change (:attr:`Replication.model_error`, None for
    the first play) with its channel: what limits the convergence when it stalls."""
    from shakerlab.twr.records import worst_model_error

    rows = []
    for k in run.iteration_indices():
        channels, dofs, summary = run.iteration_indicators(k)
        kind = "dofs" if len(dofs.names) else "channels"
        ind = dofs if kind == "dofs" else channels
        if not len(ind.names):
            continue
        j = int(np.argmax(ind.rms_ratio))
        tol = summary.get("tolerance", {}).get(kind)
        missed = worst_model_error(summary.get("model_error"))
        rows.append({"iteration": int(k), "worst_rms_error_ratio": float(ind.rms_ratio[j]),
                     "worst_name": str(ind.names[j]), "gain": float(summary.get("gain_scale", 1.0)),
                     "worst_over_tolerance": ind.over_tolerance(tol) if tol is not None else None,
                     "model_error": missed[1] if missed else None,
                     "model_error_name": missed[0] if missed else None,
                     "twin_predicted": summary.get("twin_correction", {}).get("predicted_worst_over_tolerance")})
    return rows


def _run(session: Session, run: RunFile, rep: Replication, *, identify: bool) -> Outcome:
    """The one loop (:func:`shakerlab.twr.replicate.replicate`) with every step in the run file.

    The drive verified is the one the drive file will hold (:func:`drive_file`): rounded
    to float32, the sample type of a FLOATING_POINT RPC III file, so that playing the
    drive file later with the same seed gives this response exactly. The verification
    record also keeps the target's span in the drive and the band, which the drive
    file's header carries.
    """
    from shakerlab.twr.replicate import replicate as loop

    done = loop(rep, identify=identify, progress=session.progress,
                identified=lambda ident: record_identification(run, ident),
                iterated=iteration_recorder(run, rep))
    return _verified(run, rep, done.verification, done.channels, done.dofs, done.verdict,
                     iterations=done.last.iteration, timings=done.timings)


def _verified(run: RunFile, rep: Replication, ver: Verification, channels: Indicators, dofs: Indicators,
              verdict: Verdict, *, iterations: int, timings: dict[str, float]) -> Outcome:
    """Write the verification play and its verdict to the run file; the outcome of the run."""
    from shakerlab.twr.replicate import floors

    run.write_verification(ver.drive, ver.response, channels=channels, dofs=dofs,
                           converged=verdict.converged, reason=verdict.reason,
                           span=(rep.span.start, rep.span.stop - rep.span.start), band=rep.options.band,
                           best_iteration=ver.best_iteration)
    fl_s, fl_d = floors(rep)
    return Outcome(verdict.converged, verdict.reason, iterations, ver.best_iteration,
                   indicator_rows(channels, fl_s, verdict.channel_tolerances),
                   indicator_rows(dofs, fl_d, verdict.dof_tolerances), rep.options.band,
                   rep.options.stop.tolerance, run.path, timings=timings, history=history_rows(run))


def replicate(session: Session, run_path: Path, *, settings: dict[str, Any] | None = None,
              rep: Replication | None = None) -> Outcome:
    """The whole job: identification, iteration to tolerance, verification, all in the run file.

    The target is validated (:func:`validate`, or ``rep`` as it returned) before the run
    file is created, so a refused target leaves no run file.
    """
    t0 = time.perf_counter()
    rep = rep or validate(session)
    run = start_run(run_path, session, settings or {})
    outcome = _run(session, run, rep, identify=True)
    outcome.timings["total"] = time.perf_counter() - t0      # with the validation
    return outcome


def continue_run(session: Session, run: RunFile, *, resume: bool) -> Outcome:
    """``shakerlab iterate``: iterate (or resume) on a run file that holds an identification."""
    if not run.has_identification():
        raise RunFileError(f"{run.path}: holds no identification (run `shakerlab identify` first)")
    rep = load_identification(session, run)
    resumed = resume and bool(run.iteration_indices())
    if rep.options.first_drive == "twin" and (not resumed or rep.options.twin_corrections):
        calibrate_twin(run, rep)      # a first drive, or the corrections, are made on it
    if resume:
        resume_from(run, rep)
    return _run(session, run, rep, identify=False)


def verify_stopped(session: Session, run: RunFile) -> Outcome:
    """Verify a run whose iterations ended but that holds no verification play.

    A process stopped during the verification play leaves a run file whose last iteration
    carries the engine's stop status, so :func:`continue_run` has nothing to iterate. The
    best iteration (the last one flagged best) is taken up from the file and its drive
    verified and judged as the one loop does it
    (:func:`shakerlab.twr.replicate.verify_best`).

    Raises:
        RunFileError: no identification or no complete iteration in the run file, or its
            last iteration did not end the run (``shakerlab iterate --resume`` it).
    """
    from shakerlab.twr.replicate import verify_best

    if not run.has_identification():
        raise RunFileError(f"{run.path}: holds no identification (run `shakerlab identify` first)")
    done = run.iteration_indices()
    if not done:
        raise RunFileError(f"{run.path}: holds no complete iteration to verify")
    records = [run.iteration(k) for k in done]
    last = records[-1]
    if last.status is None:
        raise RunFileError(f"{run.path}: iteration {last.index} did not end the run; resume it "
                           "(`shakerlab iterate --resume`)")
    best = next((r for r in reversed(records) if r.summary.get("best")), records[0])
    rep = load_identification(session, run)
    t0 = time.perf_counter()
    try:
        rep.resume(best.drive_space if best.drive_space is not None else best.drive,
                   iteration=best.index, response=best.response)
    except ReplicationError:
        # the next drive, computed once the best play is taken up, may be refused (a run that
        # diverged): it is not needed. An error before that leaves no best play: raised.
        if best.index != rep.best_iteration:
            raise
    session.progress.stage("verification")
    with rep:
        ver, channels, dofs, verdict = verify_best(rep, status=last.status)
    return _verified(run, rep, ver, channels, dofs, verdict, iterations=last.index,
                     timings={"verification": time.perf_counter() - t0})


# --------------------------------------------------------------------------- drive files
def drive_file(run: RunFile) -> TimeHistory:
    """The verified drive of a run file with its header (:mod:`shakerlab.io.header`): the
    rig's name and fingerprint, the target's file name, the target's span in the drive,
    the band and the software version; TIME_TYPE DRIVE.

    Raises:
        RunFileError: the run file holds no verification play.
    """
    from shakerlab.io.header import drive_header

    ver = run.verification()
    if ver is None:
        raise RunFileError(f"{run.path}: holds no verification play, so no verified drive")
    settings = run.settings()
    header = drive_header(run.load_rig(), target=str(settings.get("target", "")) or None,
                          span=ver.span, band=ver.band)
    return ver.drive.with_metadata(header)


def write_drive(run: RunFile, path: str | Path) -> TimeHistory:
    """Write the verified drive of ``run`` (:func:`drive_file`) to ``path`` (any format:
    FLOATING_POINT in RPC III, float64 elsewhere, so exactly the drive verified); returns it."""
    from shakerlab import io

    drive = drive_file(run)
    io.write(path, drive)
    return drive
