"""Simulator benchmark for ``shakerlab bench``: real-time factor of the nominal rig.

The goal: 81.92 s of the nominal rig (800 Hz I/O, 4 kHz controllers, RK4 at
4 kHz) in <= 1 s on one core, i.e. a real-time factor >= 80. The drive is a broadband
random heave-pitch-roll motion at the thesis' level. Timing is the best of several runs
(the machine is shared), both wall-clock and process CPU time; numba compilation is
excluded (compiled code is cached on disk).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from shakerlab.rig import Rig


def _drive(rig: Rig, seconds: float, seed: int = 0) -> np.ndarray:
    from shakerlab.kinematics import home_lengths, inverse

    fs = rig.sample_rate
    n = int(round(seconds * fs))
    rng = np.random.default_rng(seed)
    spec = np.zeros((n // 2 + 1, 6), complex)
    f = np.fft.rfftfreq(n, 1 / fs)
    band = (f >= 0.5) & (f <= 20.0)
    spec[band] = np.exp(2j * np.pi * rng.random((band.sum(), 6))) / np.maximum(f[band, None], 2.0) ** 2
    poses = np.fft.irfft(spec, n, axis=0)
    poses *= np.array([0.01, 0.01, 0.02, 0.01, 0.01, 0.01]) / poses.std(axis=0)
    env = np.clip(np.minimum(np.arange(n), n - 1 - np.arange(n)) / fs / 0.5, 0.0, 1.0)
    return inverse(rig, poses * env[:, None]) - home_lengths(rig)


def bench_simulator(quick: bool = False) -> dict[str, Any]:
    """Real-time factor etc. of the simulator on the nominal rig (see module docstring)."""
    from shakerlab import rig as rigmod
    from shakerlab.simulator import Simulator

    rig = rigmod.load()
    seconds = 20.48 if quick else 81.92
    repeats = 2 if quick else 3
    sp = _drive(rig, seconds)
    t0 = time.perf_counter()
    sim = Simulator(rig)
    sim.step(sp[:8])                        # compile / load the cached machine code
    setup = time.perf_counter() - t0
    walls, cpus = [], []
    for _ in range(repeats):
        sim.reset()
        w0, c0 = time.perf_counter(), time.process_time()
        sim.step(sp)
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    wall, cpu = min(walls), min(cpus)
    rtf = seconds / wall
    cab = Simulator(rig, payload="cab-air-springs")
    cab.step(sp[:8])
    c0 = time.process_time()
    cab.step(sp)
    cab_cpu = time.process_time() - c0
    return {
        "simulated_seconds": {"value": seconds, "unit": "s"},
        "wall_time": {"value": wall, "unit": "s", "goal": f"<= {seconds / 81.92:.3g}", "ok": wall <= seconds / 81.92},
        "real_time_factor": {"value": rtf, "unit": "x", "goal": ">= 80", "ok": rtf >= 80},
        "real_time_factor_cpu": {"value": seconds / cpu, "unit": "x", "goal": ">= 80", "ok": seconds / cpu >= 80},
        "real_time_factor_cab_cpu": {"value": seconds / cab_cpu, "unit": "x"},
        "integration_rate": {"value": sim.integration_rate, "unit": "Hz", "goal": ">= 4000",
                             "ok": sim.integration_rate >= 4000},
        "setup_time": {"value": setup, "unit": "s"},
        "noise_density": {"value": sim.noise_density * 1e6, "unit": "ug/sqrt(Hz)", "goal": ">= 10",
                          "ok": sim.noise_density >= 10e-6},
    }
