"""The operator workflow on the simulated rig: run file, crash safety, resume, play, bad input."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from contextlib import redirect_stderr, redirect_stdout
from io import StringIO
from pathlib import Path

import h5py
import numpy as np
import pytest
from scipy import signal as sps

from shakerlab import io
from shakerlab.cli import main
from shakerlab.runfile import RunFile
from shakerlab.signals import Channel, TimeHistory

FS = 800.0
DOF_RMS = [0.17, 0.46, 0.68, 0.22, 0.19, 0.12]   # thesis Table 3.2, condition XIV, m/s^2 and rad/s^2


def short_target(path: Path, seconds: float = 12.0) -> Path:
    """Band-limited random DOF accelerations at condition XIV's RMS, tapered at both ends."""
    n = int(seconds * FS)
    rng = np.random.default_rng(0)
    sos = sps.butter(4, [0.7, 15.0], "bandpass", fs=FS, output="sos")
    x = sps.sosfiltfilt(sos, rng.normal(size=(n, 6)), axis=0)
    x *= np.array(DOF_RMS) / x.std(axis=0)
    k = int(FS)
    w = np.ones(n)
    w[:k] = 0.5 - 0.5 * np.cos(np.pi * np.arange(k) / k)
    w[-k:] = w[:k][::-1]
    names = ["x", "y", "z", "roll", "pitch", "yaw"]
    units = ["m/s^2"] * 3 + ["rad/s^2"] * 3
    io.write(path, TimeHistory(x * w[:, None], FS, [Channel(a, u) for a, u in zip(names, units, strict=True)]))
    return path


def digest(history: TimeHistory) -> str:
    return hashlib.sha256(np.ascontiguousarray(history.data).tobytes()).hexdigest()


# the tests that read finished_run run in one worker (pytest-xdist --dist loadgroup, see
# pyproject.toml), so that the replication is made once
SHARES_THE_RUN = pytest.mark.xdist_group("workflow-finished-run")


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A replication of a 12 s target (3 iterations); its log (stdout and stderr, not a terminal) in log.txt."""
    folder = tmp_path_factory.mktemp("run")
    target = short_target(folder / "target.h5")
    log = StringIO()
    with redirect_stderr(log), redirect_stdout(log):
        code = main(["replicate", "--target", str(target), "--out", str(folder / "run.h5"), "--no-report",
                     "--max-iterations", "3", "--json", str(folder / "out.json")])
    (folder / "log.txt").write_text(log.getvalue())
    return folder, code


def out_names(out: dict) -> list[str]:
    return [r["name"] for r in out["dofs"]]


@SHARES_THE_RUN
def test_run_file_opens_with_plain_h5py_and_holds_the_documented_layout(finished_run):
    folder, code = finished_run
    out = json.loads((folder / "out.json").read_text())
    # three iterations on the simulated hexapod leave the small axes above 5 % (thesis
    # ch. 7.1.4: the dominant vertical axis makes them hard): exit 1, the worst one named
    assert code == 1 and out["converged"] is False and out["iterations"] == 3
    worst = max(out["dofs"] + out["channels"], key=lambda r: r["rms_error_ratio"])
    assert worst["rms_error_ratio"] > out["tolerance"] == 0.05
    assert f"worst {worst['name']} at {worst['rms_error_ratio']:.4f} > 0.05" in out["reason"]
    assert isinstance(out["iterations"], int) and out["iterations"] >= 1
    for key in ("channels", "dofs"):
        for row in out[key]:
            assert row["rms_error_ratio"] == pytest.approx(np.sqrt(row["energy_error_ratio"]))
    assert [r["name"] for r in out["dofs"]] == ["x", "y", "z", "roll", "pitch", "yaw"]
    # the history: one row per play; the model error from the second play on, with its DOF
    hist = out["history"]
    assert [r["iteration"] for r in hist] == [1, 2, 3]
    assert hist[0]["model_error"] is None and hist[0]["model_error_name"] is None
    for r in hist[1:]:
        assert r["model_error"] > 0 and r["model_error_name"] in out_names(out)
    with h5py.File(folder / "run.h5", "r") as fh:
        assert fh.attrs["format"] == "shakerlab.run"
        assert "software_version" in fh.attrs and "created" in fh.attrs
        assert "leuven-hexapod" in fh["rig/toml"][()].decode()
        json.loads(fh["settings"].attrs["json"])
        assert fh["target/data"].shape[1] == 6
        for key in ("excitation", "response"):
            assert fh[f"identification/{key}/data"].shape[1] == 6
        assert fh["identification/frf/data"].ndim == 3
        its = sorted(fh["iterations"])
        assert len(its) == out["iterations"]
        for k in its:
            g = fh["iterations"][k]
            assert g.attrs["complete"]
            assert list(g["drive/data"].attrs["names"]) == [b"leg1", b"leg2", b"leg3", b"leg4", b"leg5", b"leg6"] \
                or list(g["drive/data"].attrs["names"]) == ["leg1", "leg2", "leg3", "leg4", "leg5", "leg6"]
            json.loads(g.attrs["indicators"])
        assert "verification" in fh


@SHARES_THE_RUN
def test_play_of_the_drive_file_reproduces_the_final_response(finished_run, tmp_path):
    folder, _ = finished_run
    run = RunFile(folder / "run.h5")
    ver = run.verification()
    assert ver is not None
    out = tmp_path / "response.h5"
    assert main(["play", "--drive", str(folder / "drive.drv"), "--out", str(out), "--seed", "0", "--keep-dc",
                 "--whole"]) == 0
    played = io.read(out)
    expected = ver.response.select(played.names)
    np.testing.assert_array_equal(played.data, expected.data)


def test_sigkill_during_iteration_3_then_resume_keeps_earlier_iterations(tmp_path):
    target = short_target(tmp_path / "target.h5", seconds=20.0)
    run_path = tmp_path / "run.h5"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "shakerlab", "replicate", "--target", str(target), "--out", str(run_path),
         "--no-report", "--tolerance", "1e-6", "--max-iterations", "6"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    deadline = time.monotonic() + 300
    try:
        while time.monotonic() < deadline:
            if proc.poll() is not None:
                pytest.fail(f"replicate ended (status {proc.returncode}) before iteration 3")
            if run_path.exists():
                try:
                    if RunFile(run_path).iteration_indices() == [1, 2]:
                        break
                except Exception:
                    pass
            time.sleep(0.005)
        else:
            pytest.fail("iteration 2 never appeared")
        os.kill(proc.pid, signal.SIGKILL)   # iteration 3 is being computed or played now
    finally:
        proc.kill()
        proc.wait()
    run = RunFile(run_path)
    assert run.iteration_indices() == [1, 2]
    before = {k: (digest(run.iteration(k).drive), digest(run.iteration(k).response)) for k in (1, 2)}
    # the iteration-space drive is kept too, so the resume does not go through the forward kinematics
    assert run.iteration(2).drive_space.names == ("x", "y", "z", "roll", "pitch", "yaw")
    assert run.verification() is None
    code = main(["iterate", "--resume", str(run_path), "--tolerance", "1e-6", "--max-iterations", "4"])
    assert code == 1   # a tolerance of 1e-6 is not reached: not converged, with the reason
    after = run.iteration_indices()
    assert after[:2] == [1, 2] and len(after) >= 3
    for k in (1, 2):
        assert (digest(run.iteration(k).drive), digest(run.iteration(k).response)) == before[k]
    assert run.verification() is not None


@pytest.mark.parametrize("argv,needle", [
    (["replicate", "--target", "/nonexistent/target.rsp"], "/nonexistent/target.rsp"),
    (["replicate", "--backend", "warp-drive"], "warp-drive"),
    (["check-drive", "/nonexistent.drv"], "/nonexistent.drv"),
    (["replicate", "--drive-out", "/nonexistent/drive.drv"], "folder /nonexistent does not exist"),
])
def test_cli_bad_input_is_one_line_without_traceback(argv, needle):
    proc = subprocess.run([sys.executable, "-m", "shakerlab", *argv], capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0
    assert "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0], proc.stderr


def test_cli_unknown_rig_key_and_target_channel_mismatch(tmp_path):
    rig_text = (Path(__file__).parents[1] / "rigs" / "leuven-hexapod.toml").read_text()
    bad_rig = tmp_path / "bad.toml"
    bad_rig.write_text(rig_text.replace("[valve]\n", "[valve]\nturbo = true\n"))
    proc = subprocess.run([sys.executable, "-m", "shakerlab", "replicate", "--rig", str(bad_rig)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "valve.turbo" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    target = tmp_path / "t.csv"
    io.write(target, TimeHistory(np.zeros((800, 2)), FS, ["a", "b"]))
    proc = subprocess.run([sys.executable, "-m", "shakerlab", "replicate", "--target", str(target)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "'a'" in proc.stderr


# --------------------------------------------------------------------------- drive files (issue 17)
@SHARES_THE_RUN
def test_the_drive_file_is_the_verified_float_drive_with_its_header(finished_run):
    from shakerlab import __version__
    from shakerlab import rig as rigmod
    from shakerlab.io.header import rig_fingerprint
    from shakerlab.io.rpc3 import read_header

    folder, _ = finished_run
    hdr = read_header(folder / "drive.drv")
    n_target = io.read(folder / "target.h5").n_samples
    assert hdr["DATA_TYPE"] == "FLOATING_POINT" and hdr["TIME_TYPE"] == "DRIVE"
    assert hdr["SHAKERLAB_RIG"] == "leuven-hexapod"
    assert hdr["SHAKERLAB_RIG_SHA256"] == rig_fingerprint(rigmod.load())
    assert hdr["SHAKERLAB_TARGET"] == "target.h5" and hdr["SHAKERLAB_VERSION"] == __version__
    # the engine's default pad is 2 s before the span: 1600 samples at 800 Hz; the span is the target
    assert (int(hdr["SHAKERLAB_SPAN_START"]), int(hdr["SHAKERLAB_SPAN_SAMPLES"])) == (1600, n_target)
    drive = io.read(folder / "drive.drv")
    ver = RunFile(folder / "run.h5").verification()
    np.testing.assert_array_equal(drive.data, ver.drive.data)       # exactly the drive verified
    out = json.loads((folder / "out.json").read_text())
    assert out["drive_header"] == drive.metadata


def _rows(path: Path) -> dict[str, dict[str, float]]:
    data = json.loads(path.read_text())
    return {f"{g}:{r['name']}": {k: v for k, v in r.items() if isinstance(v, float)}
            for g in ("channels", "dofs") for r in data[g]}


@SHARES_THE_RUN
def test_replicate_play_compare_reproduces_the_verification_numbers(finished_run, tmp_path):
    from shakerlab import rig as rigmod
    from shakerlab.sensors import dof_from_sensors

    folder, _ = finished_run
    target = io.read(folder / "target.h5")
    expected = _rows(folder / "out.json")
    for extra in ([], ["--whole"], ["--dof"]):
        resp = tmp_path / f"resp{''.join(extra)}.rsp"
        assert main(["play", "--drive", str(folder / "drive.drv"), "--out", str(resp), *extra]) == 0
        played = io.read(resp)
        assert played.metadata["time_type"] == "RESPONSE" and played.metadata["target"] == "target.h5"
        if "--whole" in extra:
            assert played.n_samples == io.read(folder / "drive.drv").n_samples
            assert played.metadata["span_start"] == "1600"
        else:
            assert played.n_samples == target.n_samples         # same length, same start
            # aligned sample for sample: the response correlates best with the target at lag 0
            dofs = played if "--dof" in extra else dof_from_sensors(rigmod.load(), played)
            t = np.asarray(target.data)
            r = np.column_stack([dofs.column(n) for n in target.names])
            r = r - r.mean(axis=0)
            n = len(t)
            score = {k: float(np.sum(t[max(0, -k):n - max(0, k)] * r[max(0, k):n - max(0, -k)]
                                     / np.sum(t * t, axis=0)))
                     for k in range(-40, 41)}
            assert max(score, key=score.__getitem__) == 0
        cmp_json = tmp_path / f"cmp{''.join(extra)}.json"
        assert main(["compare", str(folder / "target.h5"), str(resp), "--json", str(cmp_json)]) == 0
        got = _rows(cmp_json)
        assert got.keys() == expected.keys()
        # the indicators (the floor and tolerance are the replication's, not the two files')
        worst = max(abs(got[k][m] - v) / max(1.0, abs(v)) for k, row in expected.items() for m, v in row.items()
                    if m not in ("floor", "tolerance"))
        print(f"\nplay {extra}: compare against replicate's verification rows, worst difference {worst:.2e}")
        assert worst <= 1e-6


@SHARES_THE_RUN
def test_iterate_drive_out_writes_the_verified_drive_with_its_header(finished_run, tmp_path):
    import shutil

    from shakerlab.io.rpc3 import read_header

    folder, _ = finished_run
    run_path = tmp_path / "run.h5"
    shutil.copyfile(folder / "run.h5", run_path)
    out = tmp_path / "again.drv"
    main(["iterate", str(run_path), "--max-iterations", "1", "--drive-out", str(out), "--json", str(tmp_path / "o.json")])
    hdr = read_header(out)
    assert hdr["DATA_TYPE"] == "FLOATING_POINT" and hdr["TIME_TYPE"] == "DRIVE"
    assert hdr["SHAKERLAB_TARGET"] == "target.h5" and hdr["SHAKERLAB_SPAN_START"] == "1600"
    np.testing.assert_array_equal(io.read(out).data, RunFile(run_path).verification().drive.data)


@SHARES_THE_RUN
def test_the_log_off_a_terminal_is_plain_lines_with_every_number_whole(finished_run):
    folder, _ = finished_run
    log = (folder / "log.txt").read_text()
    lines = log.splitlines()
    assert all(line.strip() for line in lines), "no empty lines"
    assert "…" not in log
    plays = [ln for ln in lines if ln.startswith("  play ")]
    n_plays = int(plays[-1].split()[1].rstrip(":"))
    assert len(plays) == n_plays                                  # one line per play
    for stage in ("identification", "iteration", "verification"):
        assert stage in lines
    out = json.loads((folder / "out.json").read_text())
    for row in out["dofs"] + out["channels"]:
        for key, fmt in (("rms_error_ratio", ".4f"), ("energy_error_ratio", ".4g"), ("vdv_response", ".4g")):
            assert format(row[key], fmt) in log


@pytest.mark.parametrize("case", ["rate", "channels", "reach"])
def test_a_refused_target_leaves_nothing_behind_and_speaks_cli(case, tmp_path):
    base = short_target(tmp_path / "base.h5")
    t = io.read(base)
    base.unlink()
    if case == "rate":
        from shakerlab.signals import resample

        t, needle = resample(t, 500.0), "pass --resample"
    elif case == "channels":
        t, needle = t.rename({"x": "ax"}), "unknown ['ax']"
    else:
        t, needle = t.with_data(t.data * 20), "beyond the rig's reach"
    io.write(tmp_path / "t.rsp", t)
    for command in ("replicate", "identify") if case == "rate" else ("replicate",):
        proc = subprocess.run([sys.executable, "-m", "shakerlab", command, "--target", "t.rsp", "--json", "o.json"],
                              capture_output=True, text=True, timeout=300, cwd=tmp_path)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0] and lines[0].startswith("shakerlab: error: t.rsp: ")
        assert "resample=True" not in lines[0]
        assert sorted(p.name for p in tmp_path.iterdir()) == ["t.rsp"]    # no run file, no folder, no JSON


def test_the_engine_keeps_its_api_words(rig, tmp_path):
    from shakerlab.drivers import open_backend
    from shakerlab.errors import ReplicationError
    from shakerlab.signals import resample
    from shakerlab.twr.iteration import Replication

    t = resample(io.read(short_target(tmp_path / "t.h5")), 500.0)
    with pytest.raises(ReplicationError) as exc:
        Replication(rig, open_backend("sim", rig), t)
    assert "pass resample=True" in str(exc.value) and exc.value.fix is not None
    assert exc.value.fix.option == "resample"


def test_file_errors_name_what_the_cli_user_can_do(tmp_path):
    (tmp_path / "t.csv").write_text("x,y,z,roll,pitch,yaw\n" + "0,0,0,0,0,0\n" * 10)
    (tmp_path / "t.dat").write_text("1 2 3\n")
    for argv, needle in ((["replicate", "--target", "t.csv"], "add a '# sample_rate: HZ' line to the file"),
                         (["info", "t.dat"], "name the file with a known suffix")):
        proc = subprocess.run([sys.executable, "-m", "shakerlab", *argv], capture_output=True, text=True,
                              timeout=120, cwd=tmp_path)
        assert proc.returncode == 2 and needle in proc.stderr, proc.stderr
        assert "sample_rate=" not in proc.stderr and "format=" not in proc.stderr
        assert sorted(p.name for p in tmp_path.iterdir()) == ["t.csv", "t.dat"]
    with pytest.raises(Exception, match=r"pass sample_rate=HZ"):      # the API's words
        io.read(tmp_path / "t.csv")
