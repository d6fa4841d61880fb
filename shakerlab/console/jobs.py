"""What a console job is made of: the job record, the progress sink the workflow reports
to, the rig as a job sees it (every play through the session, with the session's lock), and
the numbers a job's messages carry (identification plays, target DOFs, PSDs, health).

The session (:mod:`shakerlab.console.session`) runs the jobs; this module holds their parts.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from shakerlab.errors import ShakerlabError
from shakerlab.twr.records import worst_model_error
from shakerlab.workflow import Progress

if TYPE_CHECKING:
    from shakerlab.console.session import ConsoleSession
    from shakerlab.drivers.base import RigInterface
    from shakerlab.rig import Rig
    from shakerlab.signals import TimeHistory

log = logging.getLogger("shakerlab.console")

FloatArray = np.ndarray[Any, np.dtype[np.float64]]


@dataclass
class Job:
    """One job and what the page shows of it."""

    id: str
    kind: str
    who: str
    label: str
    state: str = "queued"          #: queued | running | done | failed | aborted | estopped
    stage: str = ""
    message: str = ""
    started: float = field(default_factory=time.time)
    finished: float | None = None
    folder: str | None = None
    converged: bool | None = None
    play: dict[str, Any] | None = None
    ident_plays: int = 0
    ident_expected: int | None = None
    names: list[str] = field(default_factory=list)
    tolerance: float | None = None
    rows: list[dict[str, Any]] = field(default_factory=list)
    psd: dict[str, Any] | None = None
    stop: str | None = None        #: "abort" / "estop" once the operator stopped it
    timings: dict[str, float] = field(default_factory=dict)   #: the workflow's, s

    def summary(self) -> dict[str, Any]:
        return {"id": self.id, "kind": self.kind, "who": self.who, "label": self.label,
                "state": self.state, "stage": self.stage, "message": self.message,
                "started": self.started, "finished": self.finished, "folder": self.folder,
                "converged": self.converged, "play": self.play, "ident_plays": self.ident_plays,
                "ident_expected": self.ident_expected, "names": self.names,
                "tolerance": self.tolerance, "iterations": len(self.rows), "timings": self.timings}


@dataclass
class _PlayContext:
    """The play in progress: where its samples lie in the drive and what to show beside them."""

    n_in: int                                  #: lead-in samples the supervisor adds
    n_samples: int
    reference: tuple[int, FloatArray] | None   #: (drive index of target sample 0, target DOFs)
    streamed: int = 0
    static: FloatArray | None = None           #: DOF reading at rest (gravity), subtracted
    t0: float = field(default_factory=time.monotonic)


class ConsoleProgress(Progress):
    """The workflow's progress sink for one console job."""

    def __init__(self, session: ConsoleSession, job: Job) -> None:
        self.session = session
        self.job = job
        self.rep: Any = None

    def stage(self, text: str) -> None:
        self.job.stage = text
        self.session._job_changed(self.job)

    def play(self, label: str, total: int) -> Callable[[int, int], None]:
        job = self.job
        if job.stage == "identification":
            job.ident_plays += 1
        job.play = {"label": label, "done": 0, "total": int(total)}
        if self.rep is not None:
            self.session._set_reference(self.rep, job.stage, int(total))

        def callback(done: int, n: int) -> None:
            if job.play is not None:
                job.play["done"] = int(done)

        self.session._job_changed(job)
        return callback

    def end_play(self) -> None:
        if self.job.play is not None:
            self.job.play["done"] = self.job.play["total"]

    def iteration(self, result: Any) -> None:
        job = self.job
        ind = result.indicators
        values = [float(v) for v in ind.rms_ratio]
        job.names = [str(n) for n in ind.names]
        worst = int(np.argmax(values))
        row: dict[str, Any] = {"iteration": int(result.iteration), "values": values, "worst": job.names[worst],
                               "worst_value": values[worst], "status": result.status, "best": bool(result.best)}
        # how well the model knew the rig on the way here, and where the worst channel's error lies
        missed = worst_model_error(getattr(result, "model_error", None))
        row["model_error"] = None if missed is None else {"name": missed[0], "value": missed[1]}
        located = ind.error_location(job.names[worst]) if ind.error_share is not None else None
        if located is not None:
            _name, band, e_share, t_share = located
            row["error_location"] = {"band": band, "error_share": e_share, "target_share": t_share}
        job.rows.append(row)
        psd = None
        if self.rep is not None:
            try:
                psd = _psds(self.session.rig, self.rep, result.response)
            except (ShakerlabError, ValueError) as exc:  # a display detail: never stops the job
                log.debug("PSD for the page failed: %s", exc)
        job.psd = psd
        self.session._post({"type": "iteration", "job": job.id, "row": row, "names": job.names,
                            "tolerance": job.tolerance, "psd": psd})


class _ConsoleRig:
    """The rig as the workflow sees it in a console job: every play goes through the session."""

    def __init__(self, backend: RigInterface, session: ConsoleSession) -> None:
        self._backend = backend
        self._session = session

    def __getattr__(self, name: str) -> Any:
        return getattr(self._backend, name)

    def arm(self) -> None:
        with self._session._rig_lock:
            self._backend.arm()

    def disarm(self) -> None:
        with self._session._rig_lock:
            self._backend.disarm()

    def play(self, drive: TimeHistory, *, block_size: int | None = None,
             progress: Callable[[int, int], None] | None = None) -> TimeHistory:
        return self._session._play(self._backend, drive, block_size=block_size, progress=progress)


class _ProgressRig:
    """A play job's rig: the drive's play (not the pre-roll) reports its progress."""

    def __init__(self, rig_io: _ConsoleRig, progress: ConsoleProgress, n_drive: int) -> None:
        self._rig = rig_io
        self._progress = progress
        self._n = n_drive

    def __getattr__(self, name: str) -> Any:
        return getattr(self._rig, name)

    def play(self, drive: TimeHistory, **kwargs: Any) -> TimeHistory:
        label = "drive" if drive.n_samples == self._n else "pre-roll at home"
        self._progress.job.stage = "play"
        callback = self._progress.play(label, drive.n_samples)
        try:
            return self._rig.play(drive, progress=callback, **kwargs)
        finally:
            self._progress.end_play()


# --------------------------------------------------------------------------- helpers
def _identification_plays(options: Any) -> int | None:
    """Plays of an identification with these options (multisine: steps x realisations x 6 drives)."""
    io = options.identification
    if io.kind == "multisine":
        return int(io.steps * io.n_realisations * 6)
    return int(io.steps)


def _target_dofs(rig: Rig, target: TimeHistory) -> FloatArray:
    """The target as DOF accelerations, ``(n, 6)`` (sensor targets through the sensor transform)."""
    from shakerlab.kinematics import DOF_NAMES
    from shakerlab.sensors import dof_from_sensors

    if all(n in target.names for n in DOF_NAMES):
        return np.column_stack([target.column(n) for n in DOF_NAMES])
    return np.asarray(dof_from_sensors(rig, target).data, dtype=float)


def _psds(rig: Rig, rep: Any, response: TimeHistory) -> dict[str, Any]:
    """Welch PSDs (Hann, 50 % overlap) of target and response per DOF over the target's span."""
    from scipy.signal import welch

    resp = rep.response_in_target_channels(response)
    t = _target_dofs(rig, rep.target)
    r = _target_dofs(rig, resp)
    n = min(t.shape[0], r.shape[0])
    fs = rig.sample_rate
    nperseg = int(min(n, 2 ** int(np.floor(np.log2(max(fs * 4, 256))))))
    f, pt = welch(t[:n], fs=fs, nperseg=nperseg, axis=0)
    _, pr = welch(r[:n], fs=fs, nperseg=nperseg, axis=0)
    keep = (f > 0) & (f <= min(1.25 * rep.options.band[1], fs / 2))
    sig = lambda a: [[float(f"{v:.4g}") for v in col] for col in a[keep].T]  # noqa: E731
    return {"f": [round(float(v), 4) for v in f[keep]], "target": sig(pt), "response": sig(pr),
            "band": list(rep.options.band)}


def _health(health: dict[str, Any]) -> dict[str, Any]:
    """The backend's health counters for the page: scalars, short lists, one level of nesting."""
    out: dict[str, Any] = {}

    def put(key: str, value: Any) -> None:
        if isinstance(value, bool) or value is None or isinstance(value, str):
            out[key] = value if not isinstance(value, str) else value[:200]
        elif isinstance(value, (int, float, np.integer, np.floating)):
            v = float(value)
            out[key] = round(v, 6) if np.isfinite(v) else None
        elif isinstance(value, (list, tuple)) and len(value) <= 12:
            out[key] = ", ".join(str(round(float(v), 6)) if isinstance(v, (int, float)) else str(v)[:80]
                                 for v in value)

    for key, value in health.items():
        if isinstance(value, dict):
            for k2, v2 in value.items():
                put(f"{key}.{k2}", v2)
        else:
            put(str(key), value)
    return out
