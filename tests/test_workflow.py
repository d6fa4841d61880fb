"""The operator workflow on the simulated rig: run file, crash safety, resume, play, bad input."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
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


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("run")
    target = short_target(folder / "target.h5")
    code = main(["replicate", "--target", str(target), "--out", str(folder / "run.h5"), "--no-report",
                 "--max-iterations", "3", "--json", str(folder / "out.json")])
    return folder, code


def test_run_file_opens_with_plain_h5py_and_holds_the_documented_layout(finished_run):
    folder, code = finished_run
    out = json.loads((folder / "out.json").read_text())
    assert code == (0 if out["converged"] else 1)
    assert isinstance(out["iterations"], int) and out["iterations"] >= 1
    for key in ("channels", "dofs"):
        for row in out[key]:
            assert row["rms_error_ratio"] == pytest.approx(np.sqrt(row["energy_error_ratio"]))
    assert [r["name"] for r in out["dofs"]] == ["x", "y", "z", "roll", "pitch", "yaw"]
    with h5py.File(folder / "run.h5", "r") as fh:
        assert fh.attrs["format"] == "shakerlab.run"
        assert "software_version" in fh.attrs and "created" in fh.attrs
        assert "leuven-hexapod" in fh["rig/toml"][()].decode()
        json.loads(fh["settings"].attrs["json"])
        assert fh["target/data"].shape[1] == 6
        for key in ("excitation", "response"):
            assert fh[f"identification/{key}/data"].shape[1] == 6
        assert fh["identification/frf/H"].ndim == 3
        its = sorted(fh["iterations"])
        assert len(its) == out["iterations"]
        for k in its:
            g = fh["iterations"][k]
            assert g.attrs["complete"]
            assert list(g["drive/data"].attrs["names"]) == [b"leg1", b"leg2", b"leg3", b"leg4", b"leg5", b"leg6"] \
                or list(g["drive/data"].attrs["names"]) == ["leg1", "leg2", "leg3", "leg4", "leg5", "leg6"]
            json.loads(g.attrs["indicators"])
        assert "verification" in fh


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
