"""Running a batch on Dask distributed: a local cluster, or an existing one.

:func:`run_batch` submits the plan's tasks (:mod:`shakerlab.batch.tasks`) as one task
graph and collects the jobs as they finish:

* one *survey* per target and rig (read, check, level and spectrum per DOF: ~100 kB),
  then one *shared identification* per rig and payload that waits for its group's
  surveys (and carries the reasons of the targets they refused), then one *job* per
  target, rig and payload that waits for its group's identification (with
  ``identify_each`` only the jobs, each identifying for itself);
* every task with ``retries=1`` (an exception runs it once more, where it resumes);
* the catalogue is rewritten (atomically) as jobs finish (at most every
  :data:`CATALOGUE_INTERVAL`), so it holds the jobs done so far; at the end it holds
  every job, and ``index.html`` is written.

The cluster (:func:`connect`) is a :class:`distributed.LocalCluster` of ``workers``
single-threaded worker processes, each behind a nanny that starts a new worker when one
dies, configured by :func:`local_cluster_config`; or, with ``scheduler``, a
cluster started with ``dask scheduler`` and ``dask worker`` (start the workers with
``--nthreads 1``: the replication is single-threaded Python; their count is then the
parallelism). The Dask dashboard's address is given where the scheduler serves one
(it needs bokeh).

A worker that dies costs only its running job: the scheduler runs it again on another
worker, where it continues from its run file. Results that lived only in the dead
worker's memory (a finished survey or identification) are computed again, and find
their work on disk.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import time
import uuid
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from shakerlab.batch.catalogue import write_catalogue, write_index
from shakerlab.batch.plan import STATE_DIR, BatchError, Plan, Settings
from shakerlab.batch.tasks import (
    JobResult,
    SharedIdentification,
    identification_task,
    job_row,
    job_task,
    one_line,
    survey_task,
    write_manifest,
)

if TYPE_CHECKING:
    from distributed import Client

DEFAULT_OUT = Path("shakerlab-batch")
#: s to wait for an existing scheduler's first worker (the connection itself waits Dask's
#: ``distributed.comm.timeouts.connect``, 30 s by default)
WORKER_TIMEOUT = 60.0
#: s between two writes of the catalogue while jobs finish (each write is the whole file)
CATALOGUE_INTERVAL = 2.0
#: port of the local cluster's dashboard (Dask's default; another is taken when it is busy)
DASHBOARD_ADDRESS = ":8787"


@dataclass(frozen=True)
class ClusterInfo:
    """The cluster a batch runs on."""

    scheduler: str
    workers: int
    dashboard: str | None
    local: bool

    def describe(self) -> str:
        kind = (f"local cluster of {self.workers} single-threaded worker processes" if self.local
                else f"{self.workers} workers")
        dash = self.dashboard or "none (the Dask dashboard needs bokeh on the scheduler)"
        return f"{kind}, scheduler {self.scheduler}; dashboard {dash}"


@dataclass
class BatchResult:
    """What :func:`run_batch` did: the rows in plan order, the identifications, each job's result."""

    out: Path
    cluster: ClusterInfo
    rows: list[dict[str, Any]]
    jobs: list[JobResult]
    identifications: list[SharedIdentification] = field(default_factory=list)
    wall_s: float = 0.0
    #: s the cluster took to start (a local cluster: its worker processes up; else the
    #: connection) and to shut down: once per batch, whatever its number of jobs
    cluster_start_s: float = 0.0
    cluster_stop_s: float = 0.0

    @property
    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for r in self.rows:
            out[r["status"]] = out.get(r["status"], 0) + 1
        return out

    def to_dict(self) -> dict[str, Any]:
        """``--json``: the catalogue's rows, and the batch's own record."""
        return {"jobs": self.rows, "batch": {
            "out": str(self.out), "scheduler": self.cluster.scheduler, "workers": self.cluster.workers,
            "local_cluster": self.cluster.local, "dashboard": self.cluster.dashboard,
            "wall_s": self.wall_s, "cluster_start_s": self.cluster_start_s,
            "cluster_stop_s": self.cluster_stop_s, "counts": self.counts,
            "catalogue": str(self.out / "catalogue.json"), "index": str(self.out / "index.html"),
            "skipped": [j.name for j in self.jobs if j.skipped],
            "retried": [j.name for j in self.jobs if j.retried],
            "resumed": {j.name: j.note for j in self.jobs if j.note and not j.skipped},
            "timings": {j.name: j.timings for j in self.jobs if j.timings},
            "identifications": [{"group": i.group, "ok": i.ok, "reason": i.reason, "run_file": i.run_file,
                                 "reused": i.reused, "targets": i.targets, "wall_s": i.wall_s}
                                for i in self.identifications]}}


class BatchProgress:
    """Progress sink of a batch; the default says nothing (tests, JSON-only runs)."""

    def started(self, cluster: ClusterInfo, jobs: int) -> None:
        """The cluster is up and ``jobs`` jobs are submitted."""

    def identification(self, result: SharedIdentification) -> None:
        """A group's shared identification finished (or failed, or was reused)."""

    def job(self, result: JobResult, done: int, total: int) -> None:
        """A job finished (``done`` of ``total``)."""

    def finished(self, result: BatchResult) -> None:
        """Every job finished; the catalogue and index are written."""


def default_workers() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:     # not on Linux
        return os.cpu_count() or 1


def _has_bokeh() -> bool:
    return importlib.util.find_spec("bokeh") is not None


def _dashboard(client: Client) -> str | None:
    """The dashboard's address when the scheduler serves one (with bokeh), else None."""
    if "dashboard" not in client.scheduler_info().get("services", {}):
        return None
    try:
        served = bool(client.run_on_scheduler(lambda: importlib.util.find_spec("bokeh") is not None))
    except Exception:      # noqa: BLE001 -- a scheduler that runs no client code: say what it announces
        served = True
    return str(client.dashboard_link) if served else None


@contextlib.contextmanager
def connect(workers: int | None = None, scheduler: str | None = None) -> Iterator[tuple[Client, ClusterInfo]]:
    """A client of a new local cluster (``workers`` processes) or of the scheduler at ``scheduler``.

    Raises:
        BatchError: the scheduler cannot be reached, or no worker joins it in time.
    """
    import logging

    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        timeout = dask.config.get("distributed.comm.timeouts.connect")
        try:
            client = Client(scheduler, timeout=timeout)
        except (OSError, TimeoutError, ValueError) as exc:
            raise BatchError(f"--scheduler {scheduler}: cannot connect ({one_line(exc)})") from None
        try:
            try:
                client.wait_for_workers(1, timeout=WORKER_TIMEOUT)
            except TimeoutError:
                raise BatchError(f"--scheduler {scheduler}: no worker joined within {WORKER_TIMEOUT:g} s "
                                 f"(start them with `dask worker {scheduler} --nthreads 1`)") from None
            yield client, ClusterInfo(scheduler, len(client.nthreads()), _dashboard(client), local=False)
        finally:
            client.close()
        return
    n = default_workers() if workers is None else int(workers)
    if n < 1:
        raise BatchError(f"--workers must be >= 1, got {n}")
    with dask.config.set(local_cluster_config()):
        with warnings.catch_warnings():
            # the dashboard's port taken (another cluster runs): Dask takes another, printed below
            warnings.filterwarnings("ignore", message="Port .* is already in use", category=UserWarning)
            bokeh = _has_bokeh()
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   dashboard_address=DASHBOARD_ADDRESS if bokeh else None,
                                   silence_logs=logging.ERROR)
        try:
            client = Client(cluster)
            try:
                dashboard = str(cluster.dashboard_link) if bokeh and cluster.dashboard_link else None
                yield client, ClusterInfo(str(cluster.scheduler_address), n, dashboard, local=True)
            finally:
                client.close()
        finally:
            cluster.close()


def local_cluster_config() -> dict[str, Any]:
    """Dask settings of the local cluster, for its whole life (a nanny's new worker too).

    * ``allowed-failures = 1``: the scheduler gives up on a task after the second death
      of the worker running it (one retry);
    * the workers' environment without Dask's ``MALLOC_TRIM_THRESHOLD_`` (it keeps glibc
      from raising its mmap threshold, so that every array of a replication is mapped and
      zeroed afresh: ~20 % more CPU time in a job measured on this machine), with its
      single-threaded BLAS (one job per core).
    """
    import dask

    environ = {k: v for k, v in dict(dask.config.get("distributed.nanny.pre-spawn-environ")).items()
               if k != "MALLOC_TRIM_THRESHOLD_"}
    return {"distributed.scheduler.allowed-failures": 1, "distributed.nanny.pre-spawn-environ": environ}


@contextlib.contextmanager
def _locked(out: Path) -> Iterator[None]:
    """Hold ``DIR/.batch/lock`` for the batch: two batches never write one folder."""
    import fcntl

    state = out / STATE_DIR
    state.mkdir(parents=True, exist_ok=True)
    with open(state / "lock", "a+", encoding="utf-8") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise BatchError(f"--out {out}: another batch is running in this folder") from None
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _why(exc: BaseException | None) -> str:
    """A task's failure as one line."""
    from distributed import KilledWorker

    if isinstance(exc, KilledWorker):
        return "the worker running it died twice (killed, or out of memory); not tried a third time"
    return one_line(exc) if exc is not None else "unknown error"


def run_batch(plan: Plan, settings: Settings, *, workers: int | None = None, scheduler: str | None = None,
              progress: BatchProgress | None = None) -> BatchResult:
    """Run every job of ``plan``; returns the rows (also in ``DIR/catalogue.json``).

    ``settings.invocation`` is filled in (a new id per call) when empty; ``settings.out``
    must be absolute.

    Raises:
        BatchError: the folder is in use by another batch, or the cluster cannot be had.
    """
    from dataclasses import replace

    from distributed import as_completed

    from shakerlab import __version__

    progress = progress or BatchProgress()
    t0 = time.perf_counter()
    settings = replace(settings, invocation=settings.invocation or uuid.uuid4().hex,
                       version=settings.version or __version__)
    out = settings.out_path
    if not out.is_absolute():
        raise BatchError(f"the batch folder must be an absolute path, got {out}")
    with _locked(out):
        write_manifest(settings)
        t_start = time.perf_counter()
        with connect(workers, scheduler) as (client, info):
            start_s = time.perf_counter() - t_start
            tag = settings.invocation[:8]
            surveys: dict[tuple[str, str], Any] = {}
            idents: dict[str, Any] = {}
            if not settings.identify_each:
                for i, (target, rig) in enumerate(plan.surveys):
                    surveys[(target, rig.sha256)] = client.submit(
                        survey_task, target, rig, settings, key=f"shakerlab-survey-{tag}-{i}",
                        retries=1, priority=20)
                for group in plan.groups:
                    deps = [f for (t, sha), f in surveys.items() if sha == group.rig.sha256]
                    idents[group.name] = client.submit(
                        identification_task, group, settings, deps,
                        key=f"shakerlab-identification-{tag}-{group.name}", retries=1, priority=10)
            futures = {client.submit(job_task, job, settings, idents.get(job.group),
                                     key=f"shakerlab-job-{tag}-{job.name}", retries=1, priority=0): job
                       for job in plan.jobs}
            progress.started(info, len(plan.jobs))
            results: dict[str, JobResult] = {}
            identifications: list[SharedIdentification] = []
            ident_group = {f: name for name, f in idents.items()}
            written = float("-inf")
            try:
                for fut in as_completed([*idents.values(), *futures]):
                    if fut in ident_group:
                        ident = fut.result() if fut.status == "finished" else SharedIdentification(
                            ident_group[fut], False, _why(fut.exception()))
                        identifications.append(ident)
                        progress.identification(ident)
                        continue
                    job = futures[fut]
                    if fut.status == "finished":
                        result = fut.result()
                    else:
                        ident_fut = idents.get(job.group)
                        ident_exc = (ident_fut.exception() if ident_fut is not None and ident_fut.status == "error"
                                     else None)
                        reason = (f"shared identification {job.group} failed: {_why(ident_exc)}"
                                  if ident_exc is not None else _why(fut.exception()))
                        result = JobResult(job.name, job_row(job, settings, status="failed", reason=reason))
                    results[job.name] = result
                    if time.perf_counter() - written >= CATALOGUE_INTERVAL:
                        write_catalogue(out, [results[j.name].row for j in plan.jobs if j.name in results])
                        written = time.perf_counter()
                    progress.job(result, len(results), len(plan.jobs))
            except BaseException:
                client.cancel([*futures, *idents.values(), *surveys.values()])
                raise
            t_stop = time.perf_counter()
        stop_s = time.perf_counter() - t_stop
    rows = [results[j.name].row for j in plan.jobs]
    write_catalogue(out, rows)
    write_index(out, rows)
    result = BatchResult(out, info, rows, [results[j.name] for j in plan.jobs], identifications,
                         time.perf_counter() - t0, start_s, stop_s)
    progress.finished(result)
    return result


def new_settings(out: str | os.PathLike[str], **kw: Any) -> Settings:
    """:class:`Settings` for ``out`` (made absolute) and the given options."""
    return Settings(out=str(Path(out).expanduser().absolute()), **kw)
