"""``shakerlab batch`` on real Dask clusters: a LocalCluster of 2 workers, a ``dask scheduler`` and
``dask worker`` pair on loopback (its batch, run as a command of its own while the LocalCluster's
runs, has a worker killed mid-job; the re-run that skips what is done runs on it too).

The jobs run on the ``model`` backend (the linear plant: a second or so per play) with
10 s targets (the shortest the synthesiser makes), one to three iterations and ``--no-report``
(a job's report is ~16 s of CPU in matplotlib: test_report.py tests it, the index's links
to reports are tested in test_batch_units.py, ``shakerlab bench --only batch`` writes them),
so that the cluster, not the TWR, is what is tested.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from contextlib import redirect_stderr, redirect_stdout
from datetime import datetime
from html.parser import HTMLParser
from io import StringIO
from pathlib import Path

import numpy as np
import pytest

from shakerlab import io, synth
from shakerlab.batch.catalogue import ROW_KEYS
from shakerlab.cli import main
from shakerlab.runfile import RunFile

# one worker runs the whole module (pytest-xdist --dist loadgroup, see pyproject.toml): the
# clusters and batches are module fixtures the tests share
pytestmark = pytest.mark.xdist_group("batch")

GROUP = "_identification/leuven-hexapod__rigid/run.h5"


def _cli(argv: list[str]) -> tuple[int, str]:
    log = StringIO()
    with redirect_stderr(log), redirect_stdout(log):
        code = main(argv)
    return code, log.getvalue()


def _band_rms(path: Path, band: tuple[float, float]) -> np.ndarray:
    """In-band RMS per DOF of a DOF-channel target file, by an ideal DFT mask."""
    h = io.read(path)
    x = np.column_stack([h.column(n) for n in ("x", "y", "z", "roll", "pitch", "yaw")])
    spec = np.fft.rfft(x, axis=0)
    f = np.fft.rfftfreq(x.shape[0], 1.0 / h.sample_rate)
    spec[(f < band[0]) | (f > band[1])] = 0.0
    return np.sqrt(np.mean(np.fft.irfft(spec, x.shape[0], axis=0) ** 2, axis=0))


@pytest.fixture(scope="module")
def targets(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("targets")
    paths = {}
    for cond, seed in (("IX", 11), ("XIV", 12), ("XVIII", 13)):
        paths[cond] = folder / f"{cond}.rsp"
        io.write(paths[cond], synth.synthesize(cond, duration=10.0, seed=seed))
    paths["corrupt"] = folder / "corrupt.rsp"
    paths["corrupt"].write_bytes(paths["IX"].read_bytes()[:3000])          # cut short
    paths["rate"] = folder / "rate.rsp"
    io.write(paths["rate"], synth.synthesize("IX", duration=10.0, sample_rate=1000.0, seed=14))
    paths["missing"] = folder / "missing.rsp"
    return paths


# --------------------------------------------------------------------------- LocalCluster
@pytest.fixture(scope="module")
def local_batch(targets, tmp_path_factory, pair_started):
    """Two good targets, a corrupt file, a 1000 Hz target and a missing one on a LocalCluster of 2
    (while the pair's batch runs)."""
    out = tmp_path_factory.mktemp("batch")
    argv = ["batch", str(targets["IX"]), str(targets["XIV"]), str(targets["corrupt"]), str(targets["rate"]),
            str(targets["missing"]), "--backend", "model", "--workers", "2", "--max-iterations", "1",
            "--no-report", "--out", str(out), "--json", str(out / "result.json")]
    code, log = _cli(argv)
    return out, argv, code, log


def test_local_cluster_one_row_per_job_bad_targets_failed_with_one_line_reasons(local_batch, targets):
    out, _argv, code, log = local_batch
    cat = json.loads((out / "catalogue.json").read_text())
    assert list(cat) == ["jobs"]
    rows = {Path(r["target"]).stem: r for r in cat["jobs"]}
    assert list(rows) == ["IX", "XIV", "corrupt", "rate", "missing"]        # the order of the targets
    for r in cat["jobs"]:
        assert tuple(r) == ROW_KEYS
        assert isinstance(r["iterations"], int) and isinstance(r["wall_s"], float)
        assert r["payload"] is None and r["rig"] == "leuven-hexapod"
        assert "\n" not in r["reason"] and r["reason"]
    assert code == 1        # not every job converged
    for bad, needle in (("corrupt", "corrupt.rsp"), ("rate", "--resample"), ("missing", "No such file")):
        r = rows[bad]
        assert r["status"] == "failed" and needle in r["reason"], r
        assert r["drive_file"] is None and r["worst_rms_error_ratio"] is None
        assert not (out / r["run_file"]).exists()          # refused before identification: nothing written
    assert "1000" in rows["rate"]["reason"] and "800" in rows["rate"]["reason"]
    for good in ("IX", "XIV"):
        r = rows[good]
        assert r["status"] in ("converged", "not converged")
        assert r["iterations"] == 1 and r["identification"] == GROUP
        for key in ("run_file", "drive_file"):
            assert (out / r[key]).is_file()
        assert not (out / Path(r["run_file"]).parent / "report").exists()       # --no-report
    result = json.loads((out / "result.json").read_text())
    assert result["jobs"] == cat["jobs"]
    assert result["batch"]["workers"] == 2 and result["batch"]["local_cluster"] is True
    assert "batch: 5 jobs on a local cluster of 2 single-threaded worker processes" in log
    assert "[5/5]" in log         # one plain line per job off a terminal


def test_worst_ratio_is_what_playing_the_drive_file_and_comparing_gives(local_batch, tmp_path):
    """The catalogue's number, reproduced by play + compare of the drive file (other code paths)."""
    out, *_ = local_batch
    for r in json.loads((out / "catalogue.json").read_text())["jobs"][:1]:
        resp = tmp_path / (Path(r["target"]).stem + "-resp.h5")
        assert _cli(["play", "--drive", str(out / r["drive_file"]), "--out", str(resp), "--backend", "model",
                     "--dof"])[0] == 0
        cmp_json = tmp_path / "cmp.json"
        _cli(["compare", r["target"], str(resp), "--json", str(cmp_json)])
        dofs = json.loads(cmp_json.read_text())["dofs"]
        assert max(d["rms_error_ratio"] for d in dofs) <= r["worst_rms_error_ratio"] * (1 + 1e-6)
        # the worst over the DOFs and the sensor channels: the DOFs' worst is the catalogue's or below it
        ver = RunFile(out / r["run_file"]).verification()
        assert ver is not None
        worst_dof = float(np.max(ver.dofs.rms_ratio))
        assert max(d["rms_error_ratio"] for d in dofs) == pytest.approx(worst_dof, rel=1e-6)


def test_shared_identification_covers_the_groups_envelope_and_every_run_file_names_it(local_batch, targets):
    out, *_ = local_batch
    shared = RunFile(out / GROUP)
    settings = shared.settings()
    band = tuple(settings["options"]["band"])
    # its target's in-band RMS per DOF is the largest of the good targets' (the failed ones do not count)
    env = np.column_stack([shared.target().column(n) for n in ("x", "y", "z", "roll", "pitch", "yaw")])
    spec = np.fft.rfft(env, axis=0)
    f = np.fft.rfftfreq(env.shape[0], 1.0 / 800.0)
    spec[(f < band[0]) | (f > band[1])] = 0.0
    env_rms = np.sqrt(np.mean(np.fft.irfft(spec, env.shape[0], axis=0) ** 2, axis=0))
    expected = np.maximum(_band_rms(targets["IX"], band), _band_rms(targets["XIV"], band))
    np.testing.assert_allclose(env_rms, expected, rtol=1e-6)
    assert sorted(settings["batch"]["targets"]) == sorted([str(targets["IX"]), str(targets["XIV"])])
    h_shared = shared.identification()[2].data
    for stem in ("IX", "XIV"):
        run = RunFile(out / f"{stem}__leuven-hexapod__rigid" / "run.h5")
        assert run.settings()["batch"]["identification"] == {
            "run_file": GROUP, "key": settings["batch"]["key"], "shared": True}
        summary = run.identification()[3]
        assert summary["shared"]["run_file"] == GROUP and summary["shared"]["targets"] == 2
        np.testing.assert_array_equal(run.identification()[2].data, h_shared)


# --------------------------------------------------------------------------- dask scheduler + dask worker
class _Links(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.links: list[str] = []
        self.srcs: list[str] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "href" in a:
            self.links.append(a["href"] or "")
        if "src" in a:
            self.srcs.append(a["src"] or "")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _stop(proc: subprocess.Popen) -> None:
    """End a process group this test started: SIGTERM, then SIGKILL."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=20)


@pytest.fixture(scope="module")
def dask_cluster(tmp_path_factory):
    """``dask scheduler`` and ``dask worker`` (2 single-threaded workers, each behind its nanny) as
    subprocesses on loopback, for the tests of this module that need a second cluster."""
    folder = tmp_path_factory.mktemp("dask")
    # the scheduler binds a port of the kernel's choosing and says which in its scheduler file
    # (a port probed free and bound later could be taken in between by a test in another worker)
    scheduler_file = folder / "scheduler.json"
    logs = [open(folder / name, "w") for name in ("scheduler.log", "worker.log")]
    procs: list[subprocess.Popen] = []
    try:
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", "0",
             "--scheduler-file", str(scheduler_file), "--no-dashboard"],
            stdout=logs[0], stderr=subprocess.STDOUT, start_new_session=True))
        deadline = time.monotonic() + 60.0
        address = ""
        while not address:
            if procs[0].poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"dask scheduler did not start: {(folder / 'scheduler.log').read_text()}")
            try:
                address = json.loads(scheduler_file.read_text())["address"]
            except (FileNotFoundError, ValueError, KeyError):
                time.sleep(0.1)
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "dask", "worker", address, "--nthreads", "1", "--nworkers", "2",
             "--host", "127.0.0.1", "--no-dashboard", "--death-timeout", "60"],
            stdout=logs[1], stderr=subprocess.STDOUT, start_new_session=True))
        yield address         # the pair batch waits for its two workers (while the LocalCluster runs)
    finally:
        for proc in reversed(procs):
            _stop(proc)
        for fh in logs:
            fh.close()


VICTIM = "XIV__leuven-hexapod__rigid"


class _PairBatch(threading.Thread):
    """The pair's batch, in the background while the LocalCluster's runs (two clusters, two
    cores: each fills the other's waits): once the pair has its two workers, ``shakerlab batch
    --scheduler`` as a process of its own (XVIII, XIV, a corrupt file; each target its own
    identification; a tolerance of 1e-6 that 3 iterations do not reach); the worker process
    running XIV is SIGKILLed once XIV's first iteration is in its run file."""

    def __init__(self, address: str, targets: dict[str, Path], out: Path) -> None:
        super().__init__(daemon=True)
        self.address, self.out = address, out
        self.argv = ["batch", str(targets["XVIII"]), str(targets["XIV"]), str(targets["corrupt"]),
                     "--scheduler", address, "--backend", "model", "--identify-each", "--tolerance", "1e-6",
                     "--max-iterations", "3", "--no-report", "--out", str(out),
                     "--json", str(out / "result.json")]
        self.error: BaseException | None = None
        self.code: int | None = None
        self.log = ""
        self.pid = 0
        self.killed_at = 0.0
        self.proc: subprocess.Popen | None = None

    def run(self) -> None:
        try:
            self._run()
        except BaseException as exc:       # noqa: BLE001 -- reported by the tests
            self.error = exc

    def _run(self) -> None:
        from distributed import Client

        with Client(self.address, timeout=60) as client:
            client.wait_for_workers(2, timeout=120)
        run_path = self.out / VICTIM / "run.h5"
        attempts_path = self.out / ".batch" / "attempts" / f"{VICTIM}.json"
        with open(self.out / "cli.log", "w") as log:
            self.proc = proc = subprocess.Popen([sys.executable, "-m", "shakerlab", *self.argv], stdout=log,
                                                stderr=subprocess.STDOUT, start_new_session=True)
            try:
                deadline = time.monotonic() + 300
                while True:
                    if proc.poll() is not None:
                        raise AssertionError(f"the batch ended (exit {proc.returncode}) before the job "
                                             "could be killed")
                    if time.monotonic() > deadline:
                        raise AssertionError("the job never wrote an iteration")
                    try:
                        done = RunFile(run_path).iteration_indices() if run_path.exists() else []
                    except Exception:
                        done = []
                    if done:
                        break
                    time.sleep(0.05)
                self.pid = json.loads(attempts_path.read_text())[0]["pid"]
                self.killed_at = time.time()
                os.kill(self.pid, signal.SIGKILL)           # the worker process running the job
                self.code = proc.wait(timeout=300)
            finally:
                _stop(proc)
        self.log = (self.out / "cli.log").read_text()


@pytest.fixture(scope="module")
def pair_started(dask_cluster, targets, tmp_path_factory):
    runner = _PairBatch(dask_cluster, targets, tmp_path_factory.mktemp("pair"))
    runner.start()
    yield runner
    runner.join(timeout=400)          # the batch ends before the pair it runs on is stopped
    if runner.proc is not None:
        _stop(runner.proc)


@pytest.fixture(scope="module")
def pair_batch(pair_started):
    pair_started.join(timeout=400)
    assert not pair_started.is_alive() and pair_started.error is None, pair_started.error
    return pair_started.out, pair_started.code, pair_started.log, pair_started.pid, pair_started.killed_at


def test_dask_scheduler_and_worker_pair_on_loopback(pair_batch, dask_cluster):
    out, code, log, _pid, _t = pair_batch
    result = json.loads((out / "result.json").read_text())
    batch = result["batch"]
    assert batch["scheduler"] == dask_cluster and batch["local_cluster"] is False and batch["workers"] == 2
    assert batch["dashboard"] is None and "dashboard none" in log       # started with --no-dashboard
    assert result["jobs"] == json.loads((out / "catalogue.json").read_text())["jobs"]
    xviii, xiv, bad = result["jobs"]
    assert bad["status"] == "failed" and "corrupt.rsp" in bad["reason"] and bad["drive_file"] is None
    # a tolerance of 1e-6 is not reached: not converged after 3 iterations, exit 1
    assert [(r["status"], r["iterations"]) for r in (xviii, xiv)] == [("not converged", 3)] * 2
    assert code == 1
    for good in (xviii, xiv):
        # --identify-each: each job used its own identification, and its run file says so
        assert good["identification"] == good["run_file"]
        run = RunFile(out / good["run_file"])
        assert run.settings()["batch"]["identification"] == {"run_file": good["run_file"], "key": None,
                                                             "shared": False}
        assert "shared" not in run.identification()[3]
        # the workers that ran them are the cluster's processes, not this one
        name = good["run_file"].split("/")[0]
        attempts = json.loads((out / ".batch" / "attempts" / f"{name}.json").read_text())
        assert attempts[-1]["pid"] != os.getpid() and attempts[-1]["finished"]
    assert not (out / "_identification").exists()
    # the index: a sortable table linking what the workers wrote, nothing from outside
    page = _Links()
    text = (out / "index.html").read_text()
    page.feed(text)
    assert page.srcs == [] and "http" not in text.lower().replace("http-equiv", "")
    assert sorted(page.links) == sorted(f"{r[k]}" for r in (xviii, xiv) for k in ("drive_file", "run_file"))
    assert all((out / link).is_file() for link in page.links)
    assert not any(link.startswith("corrupt__") for link in page.links)       # nothing of it exists
    assert "addEventListener" in text and "<th>" in text


def test_a_worker_killed_mid_job_costs_only_that_job_which_resumes(pair_batch):
    """The pair's worker running a job is SIGKILLed after the job's first iteration: its nanny starts a
    new worker, the scheduler runs the job again, the job continues from its run file."""
    out, _code, _log, pid, killed_at = pair_batch
    result = json.loads((out / "result.json").read_text())
    rows = {r["run_file"].split("/")[0]: r for r in result["jobs"]}
    assert result["batch"]["retried"] == [VICTIM]
    assert "retried after its worker died" in rows[VICTIM]["reason"]
    assert rows[VICTIM]["iterations"] == 3 and rows[VICTIM]["drive_file"] is not None
    attempts = json.loads((out / ".batch" / "attempts" / f"{VICTIM}.json").read_text())
    assert [a["finished"] for a in attempts] == [False, True] and attempts[0]["pid"] == pid
    assert attempts[1]["pid"] != pid
    # resumed, not started over: the iteration written before the kill is still the first one
    run = RunFile(out / VICTIM / "run.h5")
    assert run.iteration_indices() == [1, 2, 3]
    assert datetime.fromisoformat(run.iteration(1).timestamp).timestamp() <= killed_at + 1
    other = "XVIII__leuven-hexapod__rigid"
    assert len(json.loads((out / ".batch" / "attempts" / f"{other}.json").read_text())) == 1
    assert "retried" not in rows[other]["reason"]


def test_scheduler_that_is_not_there_is_one_clear_error(tmp_path, targets):
    import dask

    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        code, log = _cli(["batch", str(targets["IX"]), "--scheduler", f"tcp://127.0.0.1:{_free_port()}",
                          "--out", str(tmp_path / "b")])
    assert code == 2 and "Traceback" not in log
    lines = [ln for ln in log.splitlines() if ln.startswith("shakerlab: error:")]
    assert len(lines) == 1 and "--scheduler tcp://127.0.0.1:" in lines[0] and "cannot connect" in lines[0]


def test_the_same_batch_again_skips_the_complete_jobs(local_batch, dask_cluster):
    """Run again, here on the other cluster (what is complete is read from the folder, not the cluster)."""
    out, argv, *_ = local_batch
    argv = [*argv[:argv.index("--workers")], "--scheduler", dask_cluster, *argv[argv.index("--workers") + 2:]]
    before = json.loads((out / "catalogue.json").read_text())["jobs"]
    ix = out / "IX__leuven-hexapod__rigid"
    mtimes = {p: p.stat().st_mtime_ns for p in (ix / "run.h5", ix / "drive.drv", out / GROUP)}
    # one job loses its drive file and its record: only those are made again, from the verified run file
    xiv = out / "XIV__leuven-hexapod__rigid"
    (xiv / "drive.drv").unlink()
    (xiv / "job.json").unlink()
    xiv_run = (xiv / "run.h5").stat().st_mtime_ns
    code, log = _cli(argv)
    assert code == 1
    result = json.loads((out / "result.json").read_text())
    assert result["batch"]["skipped"] == ["IX__leuven-hexapod__rigid"]
    assert result["batch"]["resumed"] == {"XIV__leuven-hexapod__rigid": "resumed after the verification"}
    assert [i["reused"] for i in result["batch"]["identifications"]] == [True]
    assert {p: p.stat().st_mtime_ns for p in mtimes} == mtimes
    assert (xiv / "run.h5").stat().st_mtime_ns == xiv_run and (xiv / "drive.drv").is_file()
    after = json.loads((out / "catalogue.json").read_text())["jobs"]
    assert after[0] == before[0]
    for a, b in zip(after, before, strict=True):
        assert (a["status"], a["iterations"], a["worst_rms_error_ratio"]) == \
               (b["status"], b["iterations"], b["worst_rms_error_ratio"])
    assert "skipped (complete)" in log
