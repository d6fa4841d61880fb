"""Benchmark of the TWR engine: the headline replication and the compute goals.

:func:`bench_twr` replicates the synthesised targets of thesis ch. 7.1.3 (conditions IX,
XIV, XVIII, :mod:`shakerlab.synth`) on the simulated Leuven hexapod with its 500 kg
payload and reports, per condition and iteration, the true RMS error ratio of every DOF
(band-limited to the replication band) beside the thesis' Table 7.1, together with the
identification and per-iteration times; and it times the two compute goals of the issue:
one iteration's drive correction for 6 drives x 65 536 samples (goal <= 50 ms) and the FRF
estimation from 6 drives and 6 responses of 2^17 samples (goal <= 1 s).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["THESIS_TABLE_7_1", "bench_compute", "bench_replication", "bench_twr"]

#: Deprez 2009, Table 7.1: (sum e^2 / sum t^2, sum r^2 / sum t^2) -- printed there as
#: "RMS_error/RMS_target" and "RMS_signal/RMS_target" -- for the TWR-produced signals and
#: for the drives played without TWR ("measurement").
THESIS_TABLE_7_1: dict[str, dict[str, dict[str, tuple[float, float]]]] = {
    "IX": {
        "TWR": {"z": (0.1630, 1.0100), "y": (0.5043, 1.1033), "x": (0.8642, 1.3186)},
        "measurement": {"z": (0.2765, 1.1135), "y": (0.6731, 1.1931), "x": (0.9849, 1.3954)},
    },
    "XIV": {
        "TWR": {"z": (0.0242, 1.0001), "y": (0.3160, 1.0424), "x": (0.8246, 1.3278)},
        "measurement": {"z": (0.0374, 1.0054), "y": (0.3704, 1.0601), "x": (0.9106, 1.3478)},
    },
    "XVIII": {
        "TWR": {"z": (0.0672, 1.0225), "y": (1.7869, 2.0135), "x": (5.1728, 5.2399)},
        "measurement": {"z": (0.2430, 1.0722), "y": (3.4173, 3.6064), "x": (6.1385, 6.3476)},
    },
}


def _per(names: Sequence[str], values: np.ndarray) -> dict[str, float]:
    return {n: float(v) for n, v in zip(names, values, strict=True)}


def bench_replication(
    condition: str,
    *,
    tolerance: float = 0.05,
    max_iterations: int = 6,
    seed: int = 0,
    options: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Replicate one synthesised condition on the simulator (rigid 500 kg payload)."""
    from shakerlab import rig as rigfile
    from shakerlab import synth
    from shakerlab.errors import ShakerlabError
    from shakerlab.simulator import SimulatorBackend
    from shakerlab.twr.indicators import StopCriteria
    from shakerlab.twr.iteration import Replication
    from shakerlab.twr.replicate import replicate

    t_start = time.perf_counter()
    rig = rigfile.load()
    target = synth.synthesize(condition)
    backend = SimulatorBackend(rig, seed=seed)
    out: dict[str, Any] = {"condition": condition, "band_hz": [0.3, 40.0],
                           "payload": "rigid 500 kg (rig file)", "tolerance": tolerance}
    try:
        with backend:
            opts = dict(options or {})
            opts.setdefault("stop", StopCriteria(tolerance=tolerance, max_iterations=max_iterations,
                                                 patience=max_iterations))
            rep = Replication(rig, backend, target, **opts)
            out["options"] = rep.options.to_dict()
            done = replicate(rep, judge_each=True)
            assert done.identification is not None
            out["identification"] = done.identification.to_dict()
            out["iterations"] = [{
                "iteration": res.iteration,
                "rms_ratio": _per(res.indicators.names, res.indicators.rms_ratio),
                "energy_ratio": _per(res.indicators.names, res.indicators.energy_ratio),
                "worst_rms_ratio": res.indicators.worst_rms_ratio,
                "correction_time_s": res.correction_time,
                "play_time_s": res.play_time,
                "indicator_time_s": res.indicator_time,
                "update_time_s": res.update_time,
                "gain_scale": res.gain_scale,
                "status": res.status,
            } for res in done.iterations]
            reached = done.first_converged
            out["iterations_to_tolerance"] = reached
            ver = done.verification
            vi = ver.indicators
            out["verification"] = {
                "best_iteration": ver.best_iteration,
                "rms_ratio": _per(vi.names, vi.rms_ratio),
                "energy_ratio (eq. 7.3)": _per(vi.names, vi.energy_ratio),
                "response_energy_ratio (eq. 7.4)": _per(vi.names, vi.response_energy_ratio),
                "damage_ratio": _per(vi.names, vi.damage_ratio) if vi.damage_ratio is not None else None,
                "table": vi.table(f"condition {condition}, verification of iteration {ver.best_iteration}"),
                "converged": done.verdict.converged,
                "reason": done.verdict.reason,
            }
            out["met"] = bool(reached is not None and reached <= max_iterations)
    except ShakerlabError as exc:
        out["error"] = str(exc)
        out["met"] = False
    out["thesis_table_7_1"] = THESIS_TABLE_7_1.get(condition)
    out["wall_time_s"] = time.perf_counter() - t_start
    return out


def bench_compute(repeats: int = 5) -> dict[str, Any]:
    """Time one drive correction (6 x 65 536 samples: the correction, the legs through the
    kinematics and their rounding onto the setpoint grid), the engine's whole computation
    between two plays (learning from the play: model error, secant update, the model's
    inverse; then the correction, the legs and the envelope check of the next drive) and
    one H1 estimate (6 + 6 x 2^17)."""
    from shakerlab import rig as rigfile
    from shakerlab.signals import Channel, TimeHistory
    from shakerlab.simulator.linear import LinearPlant
    from shakerlab.twr.estimate import h1
    from shakerlab.twr.excitation import band_limited_noise
    from shakerlab.twr.iteration import Replication
    from shakerlab.twr.setpoints import on_grid

    rig = rigfile.load()
    fs = rig.sample_rate
    x = band_limited_noise(65536, 6, sample_rate=fs, band=(0.5, 30.0), fade=1.0, seed=0) * 0.05
    target = TimeHistory(x, fs, [Channel(n, "m/s^2") for n in rig.response_names])
    plant = LinearPlant(rig)
    rep = Replication(rig, plant, target)
    rep.use_model(plant.frf(np.fft.rfftfreq(4096, 1.0 / fs)[1:]))
    drive = np.zeros((rep.n_record, 6))
    error = rep._desired          # a full-size error record
    times = []
    step = rig.setpoint_step                       # the simulated controllers' setpoint grid
    on_grid(np.zeros((16, 6)), step)                 # compile the error-feedback loop first
    for _ in range(repeats):
        t0 = time.perf_counter()
        new = rep.corrected(drive, error, gain=rep._gain)
        on_grid(rep.space.legs(new), step, order=rep.options.setpoint_shaping)   # as played
        times.append(time.perf_counter() - t0)
    # between two plays: the last play (drive d1 -> response r1) after one before it (d0 -> r0)
    rng = np.random.default_rng(1)
    d0 = rep.corrected(drive, error, gain=rep._gain)
    d1 = rep.corrected(d0, 0.2 * error, gain=rep._gain)
    r0 = rep._desired * 0.7 + 1e-3 * rng.standard_normal(rep._desired.shape)
    r1 = rep._desired * 0.9 + 1e-3 * rng.standard_normal(rep._desired.shape)
    h_start = rep._h
    assert h_start is not None
    play = []
    for k in range(repeats + 1):           # the first is a warm-up (caches, compiled kernels)
        rep._set_fine_model(h_start)
        rep._previous = None
        rep._update_model(d0, r0)
        t0 = time.perf_counter()
        rep._update_model(d1, r1)
        new = rep.corrected(d1, error, gain=rep._gain)
        legs = on_grid(rep.space.legs(new), step, order=rep.options.setpoint_shaping)
        rep._check_envelope(legs, "corrected drive")
        if k:
            play.append(time.perf_counter() - t0)
    rng = np.random.default_rng(0)
    u = rng.standard_normal((2**17, 6))
    y = u @ rng.standard_normal((6, 6))
    est = []
    for _ in range(max(1, repeats // 2)):
        t0 = time.perf_counter()
        h1(u, y, fs, nperseg=4096)
        est.append(time.perf_counter() - t0)
    return {
        "correction_6x65536_s": float(np.median(times)),
        "correction_goal_s": 0.05,
        "correction_record_samples": int(rep.n_record),
        "engine_per_play_6x65536_s": float(np.median(play)),
        "frf_estimation_6x6x2^17_s": float(np.median(est)),
        "frf_estimation_goal_s": 1.0,
    }


def bench_twr(quick: bool = False, conditions: Sequence[str] = ("IX", "XIV", "XVIII"),
              **kw: Any) -> dict[str, Any]:
    """The TWR benchmark: per-condition accuracy and iterations beside Table 7.1, and timings.

    Returns ``metric -> {value, unit, goal, ok}`` rows for ``shakerlab bench`` and the full
    per-iteration record under ``"_details"``. ``quick`` replicates IX only.
    """
    if quick:
        conditions = ("IX",)
    compute = bench_compute(3 if quick else 5)
    runs = {c: bench_replication(c, **kw) for c in conditions}
    rows: dict[str, Any] = {
        "drive correction 6 x 65536": {"value": compute["correction_6x65536_s"] * 1e3, "unit": "ms",
                                       "goal": "<= 50", "ok": compute["correction_6x65536_s"] <= 0.05},
        "engine compute between two plays 6 x 65536 (model error, secant update, inverse, "
        "correction, kinematics, grid, envelope)": {
            "value": compute["engine_per_play_6x65536_s"] * 1e3, "unit": "ms", "goal": "<= 50",
            "ok": compute["engine_per_play_6x65536_s"] <= 0.05},
        "H1 estimate 6+6 x 2^17": {"value": compute["frf_estimation_6x6x2^17_s"], "unit": "s",
                                   "goal": "<= 1", "ok": compute["frf_estimation_6x6x2^17_s"] <= 1.0},
    }
    for c, run in runs.items():
        if "error" in run:
            rows[f"{c}: replication"] = {"value": "refused", "unit": "", "goal": run["error"][:120], "ok": False}
            continue
        ver = run["verification"]
        worst = max(ver["rms_ratio"].values())
        rows[f"{c}: worst true RMS error ratio (6 DOF)"] = {"value": worst, "goal": "<= 0.05", "ok": worst <= 0.05}
        reached = run["iterations_to_tolerance"]
        rows[f"{c}: iterations to tolerance"] = {"value": reached if reached is not None else "not reached",
                                                 "goal": "<= 6", "ok": reached is not None and reached <= 6}
        thesis = THESIS_TABLE_7_1[c]["TWR"]
        for dof in ("z", "y", "x"):
            rows[f"{c}: {dof} energy ratio (eq. 7.3)"] = {
                "value": ver["energy_ratio (eq. 7.3)"][dof], "goal": f"thesis TWR {thesis[dof][0]:.4f}"}
        ident = run["identification"]
        rows[f"{c}: identification wall time"] = {"value": ident["play_time_s"] + ident["compute_time_s"], "unit": "s"}
        per_it = [it["correction_time_s"] + it["play_time_s"] + it["indicator_time_s"] + it["update_time_s"]
                  for it in run["iterations"]]
        rows[f"{c}: time per iteration (play + compute)"] = {"value": float(np.mean(per_it)), "unit": "s"}
    rows["_details"] = {"compute": compute, "replication": runs,
                        "criterion": "true RMS ratio sqrt(sum e^2/sum t^2) <= 0.05 in every DOF and every "
                                     "sensor channel (shakerlab.twr.replicate.judge) within 6 iterations "
                                     "after identification, band-limited to 0.3-40 Hz"}
    return rows
