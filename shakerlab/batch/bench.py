"""Benchmark of batch drive generation (``shakerlab bench --only batch``).

The same targets (synthesised conditions IX, XIV, XVIII of thesis Table 3.1, 10 s each,
other seeds per job) are run

* as plain replications one after the other in this process (what
  ``shakerlab replicate`` does per target: validate, replicate, drive file, report);
* as a batch on a local Dask cluster of 1 worker with ``identify_each`` (the same work
  per job): the *cluster's start* (its worker process up and connected) and shutdown,
  once per batch, are measured on their own (:attr:`BatchResult.cluster_start_s
  <shakerlab.batch.engine.BatchResult.cluster_start_s>`), and the *per-job overhead
  over a plain replicate* is ``(batch wall - cluster start - shutdown) / jobs - the
  plain replicate's wall per job``: what each further job of a long programme costs
  beyond the replication itself (scheduling, the job's checks and book-keeping, the
  catalogue and index, a worker's first imports spread over its jobs);
* as a batch of 2 workers with ``identify_each``: jobs per hour and the speed-up of
  independent jobs (the engine's own scaling);
* as a batch of 1 and of 2 workers with the shared identification (the default): its
  speed-up is bounded by the one identification every job of the group waits for
  (Amdahl); what the shared identification saves is the 1-worker batch's wall time with
  ``identify_each`` less without;
* beside them, the machine's *ceiling*: a fixed CPU-bound load in one process, then in
  two at once (:func:`_ceiling`), before and after the identify-each pair.

The jobs write no report (the same matplotlib work in the plain run and the batch, ~16 s
of CPU per job; the 81.92 s run below writes one and times it).

The machine is shared: ``/proc/loadavg`` is read before and after every measurement and
reported beside it, with the *CPU share* each run got (the CPU time of the batch's
processes -- this one and its worker processes, ``getrusage`` -- over wall time x
workers), so that a speed-up below the goal can be told from a machine that had no
second core to give. The full run also times the parts of one replication of an 81.92 s
target (65 536 samples, the bundled targets' length, with its report) and measures what
a job reads and writes in the batch folder, the numbers the README's cluster plan is
derived from. ``quick``: the linear plant model (``model``) instead of the simulator.
"""

from __future__ import annotations

import pickle
import resource
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

CONDITIONS = ("IX", "XIV", "XVIII")


def _load() -> list[float]:
    try:
        with open("/proc/loadavg", encoding="utf-8") as fh:
            return [float(v) for v in fh.read().split()[:3]]
    except OSError:
        return []


def _cpu() -> float:
    """CPU time (user + system, s) of this process and of its children that have ended."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _targets(folder: Path, n: int, seconds: float) -> list[Path]:
    from shakerlab import io, synth

    paths = []
    for k in range(n):
        cond = CONDITIONS[k % len(CONDITIONS)]
        path = folder / f"{cond}-{k}.rsp"
        io.write(path, synth.synthesize(cond, duration=seconds, seed=100 + k))
        paths.append(path)
    return paths


def _batch(targets: Sequence[Path], out: Path, *, workers: int, identify_each: bool,
           backend: str, report: bool, max_iterations: int) -> dict[str, Any]:
    from shakerlab.batch import make_plan, new_settings, rig_spec, run_batch

    plan = make_plan([str(t) for t in targets], [rig_spec(None)], [None])
    settings = new_settings(out, backend=backend, max_iterations=max_iterations,
                            identify_each=identify_each, report=report)
    load0 = _load()
    cpu0 = _cpu()
    t0 = time.perf_counter()
    result = run_batch(plan, settings, workers=workers)
    wall = time.perf_counter() - t0
    cpu = _cpu() - cpu0         # the local cluster's worker processes have ended: counted
    load1 = _load()
    jobs = [j for j in result.jobs if j.timings]
    return {
        "workers": workers, "identify_each": identify_each, "jobs": len(result.rows), "wall_s": wall,
        "cluster_start_s": result.cluster_start_s, "cluster_stop_s": result.cluster_stop_s,
        "jobs_per_hour": 3600.0 * len(result.rows) / wall, "counts": result.counts,
        "process_cpu_s": cpu, "cpu_share": cpu / (wall * workers),
        "work_s": sum(j.timings["work"] for j in jobs), "cpu_s": sum(j.timings["cpu"] for j in jobs),
        "job_wall_s": [r["wall_s"] for r in result.rows],
        "read_bytes": [j.timings["read_bytes"] for j in jobs],
        "written_bytes": [j.timings["written_bytes"] for j in jobs],
        "identification_s": [i.wall_s for i in result.identifications],
        "load_before": load0, "load_after": load1,
    }


def _plain(targets: Sequence[Path], out: Path, *, backend: str, report: bool,
           max_iterations: int) -> dict[str, Any]:
    """Each target as ``shakerlab replicate`` does it, one after the other, in this process."""
    from shakerlab import io
    from shakerlab import rig as rigmod
    from shakerlab.batch.plan import Settings
    from shakerlab.batch.tasks import io_counters
    from shakerlab.drivers import open_backend
    from shakerlab.report import write_report
    from shakerlab.runfile import RunFile
    from shakerlab.workflow import Session, make_options, replicate, validate, write_drive

    load0 = _load()
    cpu0 = _cpu()
    t_all = time.perf_counter()
    times, parts = [], []
    for k, path in enumerate(targets):
        io0 = io_counters()
        t0 = time.perf_counter()
        rig = rigmod.load()
        config = Settings("", backend=backend).backend_config(None)     # the batch's backend, seed 0
        session = Session(rig=rig, backend=open_backend(backend, rig, **config),
                          target=io.read(path), options=make_options(max_iterations=max_iterations))
        run_path = out / f"plain-{k}" / "run.h5"
        rep = validate(session)
        with session.backend:
            outcome = replicate(session, run_path, settings={"target": str(path)}, rep=rep)
        t1 = time.perf_counter()
        write_drive(RunFile(run_path), run_path.parent / "drive.drv")
        t2 = time.perf_counter()
        if report:
            write_report(run_path, run_path.parent / "report")
        t3 = time.perf_counter()
        io1 = io_counters()
        times.append(t3 - t0)
        parts.append({**outcome.timings, "drive": t2 - t1, "report": t3 - t2, "iterations_done": outcome.iterations,
                      "run_file_bytes": run_path.stat().st_size, "read_bytes": io1[0] - io0[0],
                      "written_bytes": io1[1] - io0[1]})
    cpu = _cpu() - cpu0
    return {"per_job_s": times, "parts": parts, "process_cpu_s": cpu,
            "cpu_share": cpu / (time.perf_counter() - t_all), "load_before": load0, "load_after": _load()}


def _message_bytes(out: Path, n_targets: int) -> dict[str, int]:
    """Pickled sizes of what the scheduler and the workers carry per job, per target and per group."""
    import numpy as np

    from shakerlab.batch.engine import new_settings
    from shakerlab.batch.envelope import SURVEY_SEGMENT, TargetSurvey
    from shakerlab.batch.plan import make_plan, rig_spec
    from shakerlab.batch.tasks import JobResult, SharedIdentification, Survey, job_row

    plan = make_plan([str(out / f"road-event-{k:04d}.rsp") for k in range(n_targets)], [rig_spec(None)], [None])
    settings = new_settings(out)
    job = plan.jobs[0]
    n_f = SURVEY_SEGMENT // 2 + 1
    survey = Survey(job.target, job.rig.sha256, True, sha256="0" * 64,
                    data=TargetSurvey(800.0, np.zeros(n_f), np.zeros((n_f, 6)), np.zeros(6)))
    shared = SharedIdentification(job.group, True, run_file=str(out / "_identification" / job.group / "run.h5"),
                                  key="0" * 64, targets=n_targets)
    row = job_row(job, settings, status="converged", iterations=5, worst=0.03, drive=f"{job.name}/drive.drv",
                  reason="converged: every channel and DOF within 0.05 (true RMS error ratio)", wall_s=60.0)
    result = JobResult(job.name, row, timings={"work": 1.0, "cpu": 1.0, "read_bytes": 1.0, "written_bytes": 1.0})
    return {"job_task": len(pickle.dumps((job, settings))), "shared_identification": len(pickle.dumps(shared)),
            "job_result": len(pickle.dumps(result)), "survey_task": len(pickle.dumps((job.target, job.rig, settings))),
            "survey_result": len(pickle.dumps(survey))}


def _spin(rounds: int) -> float:
    """A fixed CPU-bound load (FFTs of a 65 536 x 6 record and a Python loop, as in a
    replication); returns its wall time, s."""
    import numpy as np

    t0 = time.perf_counter()
    x = np.random.default_rng(0).normal(size=(65536, 6))
    acc = 0.0
    for _ in range(rounds):
        acc += float(np.fft.irfft(np.fft.rfft(x, axis=0), x.shape[0], axis=0)[0, 0])
        acc += sum(i * 0.5 for i in range(50_000))
    return time.perf_counter() - t0


def _ceiling(rounds: int) -> dict[str, Any]:
    """What this machine gives a second process now: the same load in one process, then in two
    at once; the ceiling of any 2-worker speed-up is ``2 t1 / t2``."""
    from concurrent.futures import ProcessPoolExecutor

    load0 = _load()
    with ProcessPoolExecutor(max_workers=2) as pool:
        list(pool.map(_spin, [1, 1]))                 # both processes started and warm
        t1 = pool.submit(_spin, rounds).result()
        t2 = max(pool.map(_spin, [rounds, rounds]))
    return {"one_s": t1, "two_s": t2, "speedup": 2.0 * t1 / t2, "load_before": load0, "load_after": _load()}


def _startup_s() -> float:
    """Wall time of a fresh Python process that imports what a replication needs (what a plain
    ``shakerlab replicate`` pays per target before it starts, and a batch once per worker)."""
    import subprocess
    import sys

    code = ("import shakerlab.cli, shakerlab.workflow, shakerlab.report, shakerlab.simulator, "
            "shakerlab.twr.iteration, h5py, matplotlib.pyplot")
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True)
    return time.perf_counter() - t0


def bench_batch(quick: bool = False) -> dict[str, Any]:
    """Jobs per hour on 1 and 2 workers, per-job overhead, what the shared identification saves."""
    import numpy as np

    backend, seconds, iterations, report = ("model", 10.0, 3, False) if quick else ("sim", 10.0, 3, False)
    n = 4 if quick else 8     # a programme has tens of jobs: fixed costs weigh less over 8
    rows: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="shakerlab-bench-batch-") as tmp:
        folder = Path(tmp)
        targets = _targets(folder, n, seconds)
        kw: dict[str, Any] = {"backend": backend, "report": report, "max_iterations": iterations}
        plain = _plain(targets, folder / "plain", **kw)
        ceiling = [_ceiling(20 if quick else 60)]
        each1 = _batch(targets, folder / "each-1", workers=1, identify_each=True, **kw)
        each2 = _batch(targets, folder / "each-2", workers=2, identify_each=True, **kw)
        ceiling.append(_ceiling(20 if quick else 60))
        shared1 = _batch(targets, folder / "shared-1", workers=1, identify_each=False, **kw)
        shared2 = _batch(targets, folder / "shared-2", workers=2, identify_each=False, **kw)
        messages = _message_bytes(folder, 500)
        startup = _startup_s()
        long_job = None
        if not quick:
            (folder / "long").mkdir()
            long_job = _plain(_targets(folder / "long", 1, 81.92), folder / "long-run",
                              **{**kw, "report": True, "max_iterations": 6})
    speedup = each1["wall_s"] / each2["wall_s"]
    speedup_shared = shared1["wall_s"] / shared2["wall_s"]
    plain_job = float(np.mean(plain["per_job_s"]))
    once = each1["cluster_start_s"] + each1["cluster_stop_s"]
    overhead = (each1["wall_s"] - once) / n - plain_job
    saved = each1["wall_s"] - shared1["wall_s"]
    what = f"{n} jobs, {backend}, {seconds:g} s targets, <= {iterations} iterations" + (", reports" if report else "")
    rows["jobs"] = {"value": what}
    for label, m in (("1 worker, identify each", each1), ("2 workers, identify each", each2),
                     ("1 worker, shared identification", shared1), ("2 workers, shared identification", shared2)):
        rows[f"jobs per hour, {label}"] = {"value": m["jobs_per_hour"], "unit": "1/h", "goal": _fmt(m)}
    rows["speed-up 2 workers / 1, identify each"] = {"value": speedup, "unit": "x", "goal": ">= 1.7",
                                                    "ok": speedup >= 1.7}
    rows["the machine's ceiling now: 2 processes / 1, a fixed CPU load (before / after)"] = {
        "value": " / ".join(f"{c['speedup']:.2f}" for c in ceiling), "unit": "x",
        "goal": "; ".join(f"load {c['load_before'][0]:.1f}" if c["load_before"] else "" for c in ceiling)}
    rows["speed-up 2 workers / 1, shared identification"] = {
        "value": speedup_shared, "unit": "x",
        "goal": f"Amdahl bound {_amdahl(shared1):.2f} (the group's identification is serial)"}
    rows["cluster start / shutdown, 1 worker (once per batch)"] = {
        "value": f"{each1['cluster_start_s']:.1f} / {each1['cluster_stop_s']:.1f}", "unit": "s",
        "goal": "2 workers: " + f"{each2['cluster_start_s']:.1f} / {each2['cluster_stop_s']:.1f} s"}
    rows["per-job overhead over a plain replicate, 1 worker: (batch wall - cluster start - shutdown) / jobs "
         "- plain wall / job"] = {
        "value": overhead, "unit": "s", "ok": overhead <= 2.0,
        "goal": f"<= 2 (batch {each1['wall_s']:.1f} s for {n} jobs, plain {plain_job:.1f} s/job, {_fmt(plain)})"}
    rows["jobs' own work in the batch (replication, drive file, timed in the tasks) / plain wall, per job"] = {
        "value": f"{each1['work_s'] / n:.1f} / {plain_job:.1f}", "unit": "s"}
    rows["process start and imports (a plain replicate per target; a batch per worker)"] = {
        "value": startup, "unit": "s"}
    rows["shared identification saves (1 worker)"] = {
        "value": saved, "unit": "s", "goal": f"{100 * saved / each1['wall_s']:.0f} % of {each1['wall_s']:.1f} s"}
    rows["CPU time per job: identify each / shared (+ the group's identification)"] = {
        "value": f"{each1['cpu_s'] / n:.1f} / {shared1['cpu_s'] / n:.1f} "
                 f"(+ {sum(shared1['identification_s']):.1f} s wall)", "unit": "s"}
    rows["bytes read / written in DIR per job (shared)"] = {
        "value": f"{np.mean(shared1['read_bytes']) / 1e6:.0f} / {np.mean(shared1['written_bytes']) / 1e6:.0f}",
        "unit": "MB"}
    rows["scheduler messages per job: task / result"] = {
        "value": f"{messages['job_task']} / {messages['job_result']}", "unit": "bytes"}
    rows["_details"] = {"startup_s": startup, "plain": plain, "identify_each_1_worker": each1,
                        "identify_each_2_workers": each2, "shared_1_worker": shared1,
                        "shared_2_workers": shared2, "ceiling": ceiling, "message_bytes": messages, "long_job": long_job}
    if long_job is not None:
        part = long_job["parts"][0]
        rows["81.92 s target: identification / iterations / verification / drive / report"] = {
            "value": " / ".join(f"{part[k]:.1f}" for k in ("identification", "iterations", "verification", "drive",
                                                          "report")),
            "unit": "s", "goal": f"{part['iterations_done']} iterations, run file "
                                 f"{part['run_file_bytes'] / 1e6:.0f} MB, read / written "
                                 f"{part['read_bytes'] / 1e6:.0f} / {part['written_bytes'] / 1e6:.0f} MB, "
                                 f"{_fmt(long_job)}"}
    return rows


def _amdahl(shared1: dict[str, Any]) -> float:
    """The 2-worker speed-up a 1-worker shared batch allows when only its identification is serial."""
    ident = sum(shared1["identification_s"])
    rest = max(shared1["wall_s"] - ident, 0.0)
    return shared1["wall_s"] / (ident + rest / 2.0)


def _fmt(m: dict[str, Any]) -> str:
    """``/proc/loadavg`` (1 min) before -> after a measurement, and the CPU share it got."""
    before, after = m.get("load_before") or [float("nan")], m.get("load_after") or [float("nan")]
    return f"load {before[0]:.1f} -> {after[0]:.1f}, CPU share {m['cpu_share']:.2f}"
