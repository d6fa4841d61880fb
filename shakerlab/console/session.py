"""The console's rig session: who owns the rig, the jobs that run on it, its live state.

:class:`ConsoleSession` is the part of ``shakerlab console`` that talks to the rig; the
web app (:mod:`shakerlab.console.app`) only calls its methods and publishes what
:meth:`ConsoleSession.telemetry` returns.

Local backends (``sim``, ``can``, ``serial``, ``model``)
    the session owns the backend behind the safety supervisor
    (:class:`~shakerlab.drivers.supervisor.SupervisedRig`), as ``shakerlab serve`` does:
    one **rig thread** opens it, runs every job (replicate, identify, iterate, play a
    drive) and closes it; a **monitor thread** reads its status at the telemetry rate
    whenever no play holds the rig. During a play the backend's block observer
    (:meth:`~shakerlab.drivers.base.RigInterface.add_observer`, in the rig thread,
    between blocks) refreshes the status, keeps the live response samples and acts on
    an abort or e-stop: an e-stop stops the valves at once (latched until reset), an
    abort raises inside the stream, which ramps the rig home (state ``fault`` until
    reset). When no play runs, an e-stop or abort goes to the backend at once.
``remote``
    the session is a client of a rig server, which keeps owning and supervising the rig:
    status and live samples come from the server's telemetry; a job opens the
    ``remote`` backend (taking the server's control lease) for its duration; e-stop is
    the server's ``estop`` (no lease needed), abort ends the job's play, which the
    remote backend aborts on the server (ramped home).

Every job writes into its own folder of the runs folder (:mod:`shakerlab.console.runs`)
through the workflow functions (:mod:`shakerlab.workflow`) with a :class:`Progress`
sink that records the stage, the play progress, the identification plays and one row
per iteration (the true RMS error ratio per target channel, and the PSDs of target and
response per DOF).
"""

from __future__ import annotations

import collections
import logging
import queue
import secrets
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from shakerlab.console.jobs import (
    ConsoleProgress,
    Job,
    _ConsoleRig,
    _health,
    _identification_plays,
    _PlayContext,
    _ProgressRig,
    _target_dofs,
)
from shakerlab.console.runs import RunsFolder
from shakerlab.errors import ShakerlabError
from shakerlab.kinematics import DOF_NAMES
from shakerlab.units import STANDARD_GRAVITY

if TYPE_CHECKING:
    from shakerlab.drivers.base import RigInterface
    from shakerlab.rig import Rig
    from shakerlab.signals import TimeHistory

log = logging.getLogger("shakerlab.console")

FloatArray = np.ndarray[Any, np.dtype[np.float64]]

#: job kinds the page can start
JOB_KINDS = ("replicate", "identify", "iterate", "play")
#: s of rig time the live trace buffer holds
TRACE_SECONDS = 10.0
#: live trace samples one telemetry message carries at most (the latest): a rig faster than
#: real time (the unpaced simulation) is shown in excerpts, and the page stays cheap to draw
MAX_TRACE_PER_MESSAGE = 100
#: s, longest an e-stop or abort request waits for the rig thread to take it
STOP_WAIT = 30.0


class ConsoleError(ShakerlabError):
    """A console request that is refused (busy rig, nothing to abort, unknown job ...)."""


class JobStopped(ShakerlabError):
    """Raised inside a job when the operator aborted or e-stopped it."""




class ConsoleSession:
    """The rig (owned, or a rig server's) and the jobs of one console.

    Args:
        rig: the rig definition.
        backend: backend name (``remote``: a client of a rig server).
        config: backend keyword arguments (:func:`shakerlab.cli._common.backend_config`).
        runs: the runs folder.
        realtime: pace in-process simulated plays to the wall clock (a hardware backend
            paces itself), so that the live view shows them as the rig would play them.
        telemetry_rate: live updates per second, Hz.
        live_rate: sample rate of the live traces, Hz.
    """

    def __init__(self, rig: Rig, *, backend: str = "sim", config: dict[str, Any] | None = None,
                 runs: str | Path = "shakerlab-runs", realtime: bool = False,
                 telemetry_rate: float = 25.0, live_rate: float = 50.0) -> None:
        if not 1.0 <= telemetry_rate <= 100.0:
            raise ConsoleError(f"telemetry rate {telemetry_rate:g} Hz: must be within 1..100")
        self.rig = rig
        self.backend_name = backend
        self.config = dict(config or {})
        self.remote = backend == "remote"
        self.runs = RunsFolder(runs)
        self.realtime = bool(realtime)
        self.telemetry_rate = float(telemetry_rate)
        self.decimation = max(1, int(round(rig.sample_rate / float(live_rate))))
        self.live_rate = rig.sample_rate / self.decimation
        from shakerlab.sensors import dof_matrix

        factors = np.array([STANDARD_GRAVITY if c.unit == "g" else 1.0 for c in rig.response_channels])
        self._to_dof = dof_matrix(rig) * factors[None, :]
        self.n_sensors = len(rig.response_names)
        self.backend: RigInterface | None = None
        self._rig_lock = threading.Lock()
        self._urgent_lock = threading.Lock()
        self._urgent: str | None = None
        self._urgent_wake = threading.Event()
        self._cmds: queue.Queue[tuple[Any, ...] | None] = queue.Queue()
        self._stop = threading.Event()
        self._opened = threading.Event()
        self._open_error: BaseException | None = None
        self._threads: list[threading.Thread] = []
        self._snapshot: dict[str, Any] = {"state": "closed", "legs": [None] * 6, "alarms": [],
                                          "health": {}, "time": time.time()}
        self._trace: collections.deque[tuple[int, FloatArray, float]] = collections.deque(
            maxlen=int(TRACE_SECONDS * self.live_rate))
        self._trace_lock = threading.Lock()
        self._ctx: _PlayContext | None = None
        self._reference: tuple[int, FloatArray] | None = None
        self._outbox: queue.SimpleQueue[dict[str, Any]] = queue.SimpleQueue()
        self._events: collections.deque[dict[str, Any]] = collections.deque(maxlen=50)
        self.job: Job | None = None
        self.jobs: collections.deque[Job] = collections.deque(maxlen=20)
        self._client: Any = None           # remote: RigClient for hello / estop
        self._client_lock = threading.Lock()
        self._job_backend_remote: Any = None
        self.server_info: dict[str, Any] = {}
        self._block_size: int | None = None
        self._reports: queue.SimpleQueue[Path] = queue.SimpleQueue()
        self._reporter: threading.Thread | None = None

    # ================================================================== lifecycle
    def start(self) -> ConsoleSession:
        """Open the rig (local) or connect to the rig server (remote) and start the threads."""
        if self._threads:
            return self
        if self.remote:
            self._connect()
        else:
            t = threading.Thread(target=self._rig_main, name="shakerlab-console-rig", daemon=True)
            self._threads.append(t)
            t.start()
            self._opened.wait()
            if self._open_error is not None:
                self._threads.clear()
                raise ConsoleError(f"backend {self.backend_name!r} failed to open: "
                                   f"{' '.join(str(self._open_error).split())}") from self._open_error
            m = threading.Thread(target=self._monitor_main, name="shakerlab-console-monitor", daemon=True)
            self._threads.append(m)
            m.start()
        return self

    def stop(self, timeout: float = 15.0) -> None:
        """Stop the running job (abort: ramped home), disarm and close the rig, stop the threads."""
        if self.job is not None and self.job.state in ("queued", "running"):
            try:
                self.abort("console shutdown", quiet=True)
            except ShakerlabError:
                pass
        self._stop.set()
        self._cmds.put(None)
        for t in self._threads:
            t.join(timeout)
        self._threads.clear()
        if self._client is not None:
            self._client.close()
            self._client = None

    def __enter__(self) -> ConsoleSession:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ local rig thread
    def _rig_main(self) -> None:
        from shakerlab.drivers import open_backend
        from shakerlab.drivers.base import RigInterface, RigState

        try:
            try:
                backend = open_backend(self.backend_name, self.rig, supervised=True, **self.config)
                backend.open()
                self.backend = backend
                inner: RigInterface = backend
                nxt = getattr(inner, "inner", None)
                while isinstance(nxt, RigInterface):      # the supervisor's backend, and so on
                    inner, nxt = nxt, getattr(nxt, "inner", None)
                inner.add_observer(self._on_block)
                paced = self.realtime or backend.watchdog_timeout is not None
                # a paced rig (the wall clock, or hardware) streams short blocks, so that a
                # stop takes effect within one; an unpaced simulation plays 1 s blocks
                self._block_size = max(1, int(round(self.rig.sample_rate / self.telemetry_rate))) if paced else None
                self._warm_up()
                self._refresh()
            except BaseException as exc:
                self._open_error = exc
                return
            finally:
                self._opened.set()
            while not self._stop.is_set():
                cmd = self._cmds.get()
                if cmd is None:
                    continue
                self._run_command(cmd)
        finally:
            opened = self.backend
            if opened is not None:
                with self._rig_lock:
                    try:
                        if opened.state in (RigState.ARMED, RigState.PLAYING):
                            opened.abort()
                    except Exception as exc:  # noqa: BLE001 - closing must go on
                        log.error("abort at shutdown failed: %s", exc)
                    opened.close()
                    self._refresh()

    def _warm_up(self) -> None:
        """Compile the supervisor's rig model now rather than in the first play."""
        predict = getattr(self.backend, "predict_legs", None)
        if predict is not None and getattr(self.backend, "predict", False):
            predict(np.zeros((2, 6)))

    def _monitor_main(self) -> None:
        period = 1.0 / self.telemetry_rate
        while not self._stop.wait(period):
            if self._rig_lock.acquire(blocking=False):
                try:
                    self._refresh()
                finally:
                    self._rig_lock.release()

    def _refresh(self, now: float | None = None) -> None:
        """Snapshot the backend's status (rig thread during a play, monitor thread otherwise)."""
        backend = self.backend
        if backend is None:
            return
        try:
            st = backend.status()
        except Exception as exc:  # noqa: BLE001 - a status read must never stop anything
            log.debug("status failed: %s", exc)
            return
        legs = [float(v) if np.isfinite(v) else None for v in st.leg_positions]
        self._snapshot = {"state": st.state.value, "legs": legs, "alarms": list(st.alarms),
                          "health": _health(st.health), "time": time.time() if now is None else now}

    # ------------------------------------------------------------------ remote
    def _connect(self) -> None:
        from shakerlab.drivers.remote import (
            DEFAULT_CONNECT,
            RemoteBackend,
            RigClient,
            TelemetrySubscriber,
        )

        curve: dict[str, Any] = {k: self.config.get(k) for k in ("curve_server_key", "curve_secret")}
        endpoint = self.config.get("connect") or DEFAULT_CONNECT
        probe = RemoteBackend(self.rig, connect=endpoint, read_only=True, **curve)
        probe.open()            # refuses a server whose rig is not this rig
        self.server_info = dict(probe.server_info)
        probe.close()
        self._client = RigClient(endpoint, timeout=5.0, **curve)
        self._remote_kw: dict[str, Any] = {"connect": endpoint, **curve}
        sub = TelemetrySubscriber(self._client.telemetry_endpoint(self.server_info), **curve)
        t = threading.Thread(target=self._telemetry_main, args=(sub,), name="shakerlab-console-telemetry",
                             daemon=True)
        w = threading.Thread(target=self._job_main, name="shakerlab-console-jobs", daemon=True)
        self._threads += [t, w]
        t.start()
        w.start()

    def _telemetry_main(self, sub: Any) -> None:
        from shakerlab.drivers.protocol import ProtocolError

        try:
            while not self._stop.is_set():
                try:
                    msg = sub.receive(0.2)
                except ProtocolError:
                    continue
                if msg is None:
                    continue
                h = msg.header
                play = h.get("play") or {}
                self._snapshot = {"state": str(h.get("state")), "legs": list(h.get("leg_positions") or []),
                                  "alarms": list(h.get("alarms") or []),
                                  "health": _health({"lease": h.get("lease"), "play": play,
                                                     "server events": h.get("events")}),
                                  "time": float(h.get("time", time.time()))}
                samples = np.asarray(msg.samples, dtype=float)
                if samples.size and play.get("state") == "playing":
                    done = int(play.get("done") or 0)
                    dec = max(1, int(round(self.rig.sample_rate / float(h.get("live_rate") or self.live_rate))))
                    idx = done - 1 - dec * np.arange(samples.shape[0])[::-1]
                    self._keep_trace(idx, samples[:, :self.n_sensors], time.time())
        finally:
            sub.close()

    def _job_main(self) -> None:
        while not self._stop.is_set():
            cmd = self._cmds.get()
            if cmd is not None:
                self._run_command(cmd)

    @contextmanager
    def _remote_backend(self) -> Iterator[Any]:
        """The rig server's rig for one job, holding its control lease."""
        from shakerlab.drivers.remote import RemoteBackend

        remote = RemoteBackend(self.rig, client_name="shakerlab console", **self._remote_kw)
        remote.open()
        self._job_backend_remote = remote
        try:
            yield remote
        finally:
            self._job_backend_remote = None
            remote.close()

    # ================================================================== requests (any thread)
    def start_job(self, kind: str, args: dict[str, Any], who: str) -> Job:
        """Queue a job (:data:`JOB_KINDS`); refused while another one runs."""
        if kind not in JOB_KINDS:
            raise ConsoleError(f"unknown job {kind!r} (known: {', '.join(JOB_KINDS)})")
        job = self.job
        if job is not None and job.state in ("queued", "running"):
            raise ConsoleError(f"a {job.kind} is running ({job.label}); abort it first")
        state = self._snapshot.get("state")
        if state in ("estop", "fault", "playing"):
            raise ConsoleError(f"the rig is {state}: reset it first" if state != "playing"
                               else "the rig is playing (another client?)")
        self._check_names(kind, args)      # a bad name is refused here, before anything is queued
        label = str(args.get("target") or args.get("run") or args.get("drive") or kind)
        job = Job(secrets.token_hex(8), kind, who, label)
        self.job = job
        self.jobs.appendleft(job)
        self._job_changed(job)
        self._cmds.put(("job", job, dict(args)))
        return job

    def _check_names(self, kind: str, args: dict[str, Any]) -> None:
        from shakerlab.console.runs import BUNDLED, RunsError

        if "target" in args:
            name = args["target"]
            if name.lower().startswith(BUNDLED):
                from shakerlab.synth import BUNDLED_CONDITIONS

                if name[len(BUNDLED):].upper() not in BUNDLED_CONDITIONS:
                    raise RunsError(f"target {name!r}: bundled targets are "
                                    + ", ".join(BUNDLED + c for c in BUNDLED_CONDITIONS))
            else:
                self.runs.resolve(name, kind="target")
        if "run" in args:
            self.runs.resolve(args["run"], kind="run")
        if "drive" in args:
            self.runs.resolve(args["drive"], kind="drive")

    def estop(self, who: str) -> None:
        """Emergency stop: valves stopped at once, latched until :meth:`reset`. Anyone may."""
        self._event(f"EMERGENCY STOP by {who}")
        job = self.job
        if job is not None and job.state in ("queued", "running"):
            job.stop = "estop"
        if self.remote:
            with self._client_lock:
                self._client.call("estop")
            return
        self._stop_rig("estop")

    def abort(self, who: str, *, quiet: bool = False) -> None:
        """Stop the job and ramp the rig home (state ``fault`` until reset)."""
        job = self.job
        running = job is not None and job.state in ("queued", "running")
        if not quiet:
            self._event(f"abort by {who}")
        if running and job is not None and job.stop is None:
            job.stop = "abort"
        if self.remote:
            if not running:
                raise ConsoleError("nothing to abort: no console job is running")
            return       # the job's play ends at its next progress report; the server ramps home
        self._stop_rig("abort")

    def _stop_rig(self, kind: str) -> None:
        """Hand an abort / e-stop to the play in progress, or do it at once when none runs."""
        with self._urgent_lock:
            if self._urgent != "estop":
                self._urgent = kind
        self._urgent_wake.set()
        deadline = time.monotonic() + STOP_WAIT
        while time.monotonic() < deadline:
            with self._urgent_lock:
                if self._urgent is None:
                    return                 # the play took it
            if self._rig_lock.acquire(timeout=0.01):
                try:
                    with self._urgent_lock:
                        pending, self._urgent = self._urgent, None
                    backend = self.backend
                    if pending == "estop" and backend is not None:
                        backend.estop()
                    elif pending == "abort" and backend is not None:
                        from shakerlab.drivers.base import RigState

                        if backend.state in (RigState.ARMED, RigState.PLAYING):
                            backend.abort()
                    self._refresh()
                finally:
                    self._rig_lock.release()
                return
        raise ConsoleError(f"{kind} requested, but the rig thread did not take it within {STOP_WAIT:g} s")

    def reset(self, who: str) -> None:
        """Disarm the rig (valves HOLD): clears a fault or a latched e-stop. Not while a job runs."""
        job = self.job
        if job is not None and job.state in ("queued", "running"):
            raise ConsoleError(f"a {job.kind} is running; abort it first")
        self._event(f"reset (disarm) by {who}")
        if self.remote:
            with self._remote_backend() as remote:
                remote.disarm()
            return
        with self._rig_lock:
            assert self.backend is not None
            self.backend.disarm()
            with self._urgent_lock:
                self._urgent = None
            self._refresh()

    # ================================================================== page data
    def telemetry(self) -> dict[str, Any]:
        """The live state for the page (drains the live trace): see :mod:`shakerlab.console.app`."""
        snap = self._snapshot
        job = self.job
        msg: dict[str, Any] = {"type": "telemetry", "time": snap["time"], "state": snap["state"],
                               "legs": snap["legs"], "alarms": snap["alarms"], "health": snap["health"],
                               "job": job.summary() if job is not None else None}
        items = self.clear_trace()[-MAX_TRACE_PER_MESSAGE:]
        if items:
            idx = np.array([i for i, _, _ in items])
            dofs = np.array([d for _, d, _ in items])
            msg["trace"] = {"rate": self.live_rate, "index": idx.tolist(),
                            "response": np.round(dofs, 5).T.tolist(),
                            "target": self._reference_at(idx), "time": items[-1][2]}
        return msg

    def clear_trace(self) -> list[tuple[int, FloatArray, float]]:
        """The live trace samples since the last call (and forget them)."""
        with self._trace_lock:
            items = list(self._trace)
            self._trace.clear()
        return items

    def _reference_at(self, idx: FloatArray) -> list[list[float | None]] | None:
        ref = self._reference
        if ref is None:
            return None
        start, target = ref
        k = np.asarray(idx, dtype=int) - start
        ok = (k >= 0) & (k < target.shape[0])
        out = np.full((6, len(k)), None, dtype=object)
        out[:, ok] = np.round(target[k[ok]], 5).T
        return list(out.tolist())

    def drain(self) -> list[dict[str, Any]]:
        """Messages for every page since the last call (job changes, iteration rows, events)."""
        out = []
        while True:
            try:
                out.append(self._outbox.get_nowait())
            except queue.Empty:
                return out

    def state_for_new_page(self) -> dict[str, Any]:
        """What a page that connects now needs: the rig, the job with its rows, events, runs."""
        env = self.rig.envelope
        job = self.job
        return {"rig": {"name": self.rig.name, "backend": self.backend_name, "sample_rate": self.rig.sample_rate,
                        "half_stroke": env.half_stroke, "legs": list(self.rig.drive_names),
                        "dofs": list(DOF_NAMES), "realtime": self.realtime},
                "telemetry_rate": self.telemetry_rate,
                "job": job.summary() if job is not None else None,
                "rows": list(job.rows) if job is not None else [],
                "psd": job.psd if job is not None else None,
                "events": list(self._events), "runs": self.listing()}

    def listing(self) -> dict[str, Any]:
        return self.runs.listing()

    # ================================================================== internals
    def _post(self, message: dict[str, Any]) -> None:
        self._outbox.put(message)

    def _event(self, text: str) -> None:
        ev = {"time": time.time(), "message": text}
        self._events.append(ev)
        log.warning("%s", text)
        self._post({"type": "event", **ev})

    def _job_changed(self, job: Job) -> None:
        self._post({"type": "job", "job": job.summary()})

    def _keep_trace(self, idx: np.ndarray[Any, Any], sensors: FloatArray, now: float) -> None:
        dofs = sensors @ self._to_dof.T
        ctx = self._ctx
        if ctx is not None:
            if ctx.static is None:
                ctx.static = dofs[0].copy()
            dofs = dofs - ctx.static
        with self._trace_lock:
            self._trace.extend((int(i), d, now) for i, d in zip(np.asarray(idx), dofs, strict=True))

    def _on_block(self, setpoints: FloatArray, response: FloatArray) -> None:
        """The backend's block observer (rig thread, between blocks of a play)."""
        from shakerlab.drivers.errors import EmergencyStopError, RigFaultError

        now = time.time()
        ctx = self._ctx
        n = response.shape[0]
        if ctx is not None:
            first = (-ctx.streamed) % self.decimation
            pick = np.arange(first, n, self.decimation)
            if pick.size:
                self._keep_trace(ctx.streamed + pick - ctx.n_in, response[pick, :self.n_sensors], now)
            ctx.streamed += n
            if self.realtime:
                delay = ctx.t0 + ctx.streamed / self.rig.sample_rate - time.monotonic()
                if delay > 0:
                    self._urgent_wake.wait(delay)
        self._refresh(now)
        with self._urgent_lock:
            urgent, self._urgent = self._urgent, None
        self._urgent_wake.clear()
        if urgent == "estop":
            assert self.backend is not None
            self.backend.estop()
            self._refresh()
            raise EmergencyStopError("emergency stop from the console")
        if urgent == "abort":
            raise RigFaultError("aborted from the console: rig ramped home")

    def _set_reference(self, rep: Any, stage: str, n_samples: int) -> None:
        """What the live trace shows beside the response: the target where the drive plays it."""
        self._reference = None
        if rep is None or stage not in ("iteration", "verification"):
            return
        span = rep.span
        if n_samples < span.stop:
            return
        self._reference = (int(span.start), _target_dofs(self.rig, rep.target))

    def _play(self, backend: RigInterface, drive: TimeHistory, *, block_size: int | None,
              progress: Callable[[int, int], None] | None) -> TimeHistory:
        """Every play of a job: the stop requests first, then the play with its live context."""
        job = self.job
        if job is not None and job.stop is not None:
            raise JobStopped(f"{'emergency stop' if job.stop == 'estop' else 'aborted'} by the operator")
        if self.remote:
            def relay(done: int, total: int) -> None:
                if job is not None and job.stop == "abort":
                    raise JobStopped("aborted by the operator")
                if progress is not None:
                    progress(done, total)

            self._ctx = _PlayContext(0, drive.n_samples, self._reference)
            try:
                return backend.play(drive, block_size=block_size, progress=relay)
            finally:
                self._ctx = None
        with self._rig_lock:
            n_in = 0
            if hasattr(backend, "with_fades"):
                from shakerlab.drivecheck import drive_setpoints

                try:
                    n_in = backend.with_fades(drive_setpoints(self.rig, drive))[1]
                except ShakerlabError:
                    n_in = 0      # the play refuses it with the reason
            self._ctx = _PlayContext(n_in, drive.n_samples, self._reference)
            with self._trace_lock:
                self._trace.clear()
            try:
                return backend.play(drive, block_size=block_size or self._block_size, progress=progress)
            finally:
                self._ctx = None
                self._refresh()

    # ------------------------------------------------------------------ jobs
    def _run_command(self, cmd: tuple[Any, ...]) -> None:
        kind, job, args = cmd
        if kind != "job":
            return
        from shakerlab.drivers.errors import EmergencyStopError, RigFaultError

        job.state = "running"
        self._job_changed(job)
        try:
            getattr(self, f"_job_{job.kind}")(job, args)
            job.state = "done"
        except (JobStopped, EmergencyStopError, RigFaultError) as exc:
            job.state = {"estop": "estopped", "abort": "aborted"}.get(job.stop or "", "failed")
            job.message = " ".join(str(exc).split())
        except Exception as exc:  # noqa: BLE001 - a failed job is reported, the console goes on
            if not isinstance(exc, (ShakerlabError, OSError, ValueError)):
                log.exception("console job %s failed", job.kind)
            job.state = {"estop": "estopped", "abort": "aborted"}.get(job.stop or "", "failed")
            job.message = " ".join(str(exc).split()) or type(exc).__name__
        finally:
            job.finished = time.time()
            job.play = None
            self._reference = None
            self._after_job()
            self._event(f"{job.kind} {job.label}: {job.state}" + (f" ({job.message})" if job.message else ""))
            self._job_changed(job)
            self._post({"type": "runs", "runs": self.listing()})

    def _after_job(self) -> None:
        """Valves to HOLD after a job that ended normally (a fault or e-stop stays latched)."""
        from shakerlab.drivers.base import RigState

        if self.remote or self.backend is None:
            return
        with self._rig_lock:
            try:
                if self.backend.state is RigState.ARMED:
                    self.backend.disarm()
            except ShakerlabError as exc:
                self._event(f"disarm after the job failed: {exc}")
            self._refresh()

    @contextmanager
    def _job_rig(self) -> Iterator[_ConsoleRig]:
        if self.remote:
            with self._remote_backend() as remote:
                yield _ConsoleRig(remote, self)
        else:
            assert self.backend is not None
            yield _ConsoleRig(self.backend, self)

    def _options(self, args: dict[str, Any]) -> Any:
        from shakerlab.workflow import make_options

        extra: dict[str, Any] = {}
        if "band" in args:
            extra["band"] = tuple(args["band"])
        options = make_options(tolerance=args.get("tolerance", 0.05),
                               max_iterations=args.get("max_iterations", 6), phase_seed=args.get("seed", 0), **extra)
        ident = {k: args[a] for k, a in (("period", "period"), ("n_realisations", "realisations"),
                                         ("steps", "steps")) if a in args}
        if ident:
            options = replace(options, identification=replace(options.identification, **ident))
        return options

    def _settings(self, label: str, args: dict[str, Any]) -> dict[str, Any]:
        return {"rig": str(self.rig.source), "target": label, "backend": self.backend_name,
                "console": True, **{k: self.config.get(k) for k in ("seed", "payload", "virtual") if k in self.config}}

    def _job_replicate(self, job: Job, args: dict[str, Any]) -> None:
        from shakerlab.runfile import RunFile
        from shakerlab.workflow import Session, replicate, validate, write_drive

        target, label = self.runs.read_history(args["target"])
        options = self._options(args)
        job.tolerance = options.stop.tolerance
        job.ident_expected = _identification_plays(options)
        progress = ConsoleProgress(self, job)
        with self._job_rig() as rig_io:
            session = Session(rig=self.rig, backend=cast("RigInterface", rig_io), target=target, options=options, progress=progress)
            rep = validate(session)           # a refused target leaves no folder behind
            progress.rep = rep
            folder = self.runs.new_job_folder("replicate", Path(label).stem.replace("bundled:", ""))
            job.folder = self.runs.name_of(folder)
            outcome = replicate(session, folder / "run.h5", settings=self._settings(label, args), rep=rep)
        write_drive(RunFile(folder / "run.h5"), folder / "drive.drv")
        self._report(folder)
        job.timings = dict(outcome.timings)
        job.converged = outcome.converged
        job.message = outcome.reason

    def _job_identify(self, job: Job, args: dict[str, Any]) -> None:
        from shakerlab.workflow import Session, identify, start_run, validate

        target, label = self.runs.read_history(args["target"])
        options = self._options(args)
        job.ident_expected = _identification_plays(options)
        progress = ConsoleProgress(self, job)
        with self._job_rig() as rig_io:
            session = Session(rig=self.rig, backend=cast("RigInterface", rig_io), target=target, options=options, progress=progress)
            rep = validate(session)
            progress.rep = rep
            folder = self.runs.new_job_folder("identify", Path(label).stem.replace("bundled:", ""))
            job.folder = self.runs.name_of(folder)
            run = start_run(folder / "run.h5", session, self._settings(label, args))
            identify(session, run, rep)
        job.message = f"identification written to {job.folder}/run.h5"

    def _job_iterate(self, job: Job, args: dict[str, Any]) -> None:
        from shakerlab.runfile import RunFile
        from shakerlab.workflow import Session, continue_run, options_from_dict, write_drive

        folder = self.runs.resolve(args["run"], kind="run")
        run = RunFile(folder / "run.h5")
        options = options_from_dict(run.settings().get("options", {}))
        stop = options.stop
        if "tolerance" in args:
            stop = replace(stop, tolerance=args["tolerance"])
        if "max_iterations" in args:
            stop = replace(stop, max_iterations=args["max_iterations"])
        options = replace(options, stop=stop)
        job.tolerance = stop.tolerance
        job.folder = self.runs.name_of(folder)
        progress = ConsoleProgress(self, job)
        with self._job_rig() as rig_io:
            session = Session(rig=self.rig, backend=cast("RigInterface", rig_io), target=run.target(), options=options, progress=progress)
            progress.rep = session.replication()
            outcome = continue_run(session, run, resume=bool(run.iteration_indices()))
        write_drive(run, folder / "drive.drv")
        self._report(folder)
        job.timings = dict(outcome.timings)
        job.converged = outcome.converged
        job.message = outcome.reason

    def _job_play(self, job: Job, args: dict[str, Any]) -> None:
        from shakerlab import io
        from shakerlab.cli.play import play_drive_on
        from shakerlab.io.header import span_of

        drive, label = self.runs.read_history(args["drive"], kind="drive")
        span = span_of(drive, label)
        target_file = self.runs.root / Path(label).parent / "run.h5"
        if span is not None and target_file.is_file():
            from shakerlab.runfile import RunFile

            self._reference = (span.start, _target_dofs(self.rig, RunFile(target_file).target()))
        folder = self.runs.new_job_folder("play", Path(label).parent.name or Path(label).stem)
        job.folder = self.runs.name_of(folder)
        progress = ConsoleProgress(self, job)
        with self._job_rig() as rig_io:
            session_rig = _ProgressRig(rig_io, progress, drive.n_samples)
            response = play_drive_on(session_rig, self.rig, drive, name=label, backend=self.backend_name)
        io.write(folder / "response.h5", response)
        job.message = f"response written to {job.folder}/response.h5"

    def _report(self, folder: Path) -> None:
        """Write the run's report in the report thread: the rig is free for the next job meanwhile."""
        if self._reporter is None or not self._reporter.is_alive():
            self._reporter = threading.Thread(target=self._report_main, name="shakerlab-console-report",
                                              daemon=True)
            self._reporter.start()
        self._reports.put(folder)

    def _report_main(self) -> None:
        from shakerlab.report import write_report

        while True:
            folder = self._reports.get()
            try:
                write_report(folder / "run.h5", folder / "report")
            except (ShakerlabError, OSError, ValueError) as exc:
                self._event(f"report for {self.runs.name_of(folder)} failed: {exc}")
            self._post({"type": "runs", "runs": self.listing()})
