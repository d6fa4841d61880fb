"""Fixtures shared by the test modules."""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import redirect_stderr, redirect_stdout
from dataclasses import dataclass
from io import StringIO
from pathlib import Path

import numpy as np
import pytest

from shakerlab import rig as rigmod
from shakerlab.rig import Rig


@pytest.hookimpl(wrapper=True)
def pytest_sessionstart(session: pytest.Session) -> Iterator[None]:
    """In the pytest-xdist controller: fill the numba cache (``cache=True``, next to the
    sources) with the simulator's kernels and the setpoint shaping before the workers run a
    test, while they collect. Without it every process that reaches them before the cache is
    written compiles them again, 13 s of CPU each: the two workers and the subprocesses the
    tests start (consoles, ``shakerlab`` commands), about 70 s of the suite's wall time in a
    clone. A warm cache loads in 0.4 s. Not in a worker, nor without workers (``-n 0``,
    ``--collect-only``), where the first test that needs a kernel compiles it as before."""
    yield                                             # xdist's own: the workers start
    config = session.config
    if hasattr(config, "workerinput") or config.getoption("dist", "no") == "no" or config.option.collectonly:
        return
    from shakerlab.simulator import Simulator
    from shakerlab.twr import setpoints

    Simulator(rigmod.load())                          # compiles the kernels on first use
    setpoints.on_grid(np.zeros((2, 6)), 1e-6)


@pytest.fixture(scope="session")
def rig() -> Rig:
    """The bundled Leuven hexapod (``rigs/leuven-hexapod.toml``)."""
    return rigmod.load()


@dataclass(frozen=True)
class ReplicatedRun:
    """A run file as ``shakerlab replicate`` writes it, with the command's JSON and exit code."""

    folder: Path
    run_path: Path
    target_path: Path
    out: dict
    code: int


def field_like_target(path: Path, seconds: float = 12.0, fs: float = 800.0) -> Path:
    """Cab-base-like DOF accelerations (a 0.5-2.5 Hz ride band, a 2.5-40 Hz floor and four
    machine lines; vertical largest, roughly thesis Table 3.2's levels), faded in and out."""
    from shakerlab import io
    from shakerlab.kinematics import DOF_NAMES
    from shakerlab.signals import Channel, TimeHistory

    rng = np.random.default_rng(7)
    n = round(seconds * fs)
    f = np.fft.rfftfreq(n, 1 / fs)
    shape = np.where((f >= 0.5) & (f <= 2.5), 1.0, 0.0) + np.where((f > 2.5) & (f <= 40.0), 0.25, 0.0)
    x = np.fft.irfft(np.fft.rfft(rng.standard_normal((n, 6)), axis=0) * shape[:, None], n, axis=0)
    t = np.arange(n) / fs
    for freq, dofs in {3.7: (0, 2), 5.1: (0, 4), 9.5: (1, 5), 12.0: (2, 3)}.items():
        for d in dofs:
            x[:, d] += 1.5 * np.std(x[:, d]) * np.sin(2 * np.pi * freq * t + rng.uniform(0, 2 * np.pi))
    x *= np.array([0.3, 0.3, 1.0, 1.0, 0.5, 0.5]) / np.std(x, axis=0)
    fade = np.minimum(1.0, np.minimum(t, t[::-1]) / 1.0)
    x *= (0.5 - 0.5 * np.cos(np.pi * fade))[:, None]
    units = ["m/s^2"] * 3 + ["rad/s^2"] * 3
    io.write(path, TimeHistory(x, fs, [Channel(nm, u) for nm, u in zip(DOF_NAMES, units, strict=True)]))
    return path


@pytest.fixture(scope="session")
def replicated_run(tmp_path_factory: pytest.TempPathFactory) -> ReplicatedRun:
    """``shakerlab replicate`` of a 12 s DOF target on the linear model backend (fast and
    deterministic), three iterations at most, no report: what the workflow really writes."""
    from shakerlab.cli import main

    folder = tmp_path_factory.mktemp("replicated")
    target = field_like_target(folder / "target.h5")
    run_path = folder / "run.h5"
    log = StringIO()
    with redirect_stderr(log), redirect_stdout(log):
        code = main(["replicate", "--backend", "model", "--target", str(target), "--out", str(run_path),
                     "--no-report", "--max-iterations", "3", "--json", str(folder / "out.json")])
    (folder / "log.txt").write_text(log.getvalue())
    out = json.loads((folder / "out.json").read_text())
    return ReplicatedRun(folder, run_path, target, out, code)
