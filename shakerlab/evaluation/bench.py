"""``bench_evaluation``: the ch. 7.2 experiment on the simulated rig, beside thesis Table 7.2.

For the bench command (``shakerlab bench``): replicates conditions IX, XIV and XVIII with
the travel-limited air-spring cab on board, and reports per condition the vertical VDV
attenuation recorded (end zones included) and predicted by the linear model, beside the
thesis' Table 7.2 (prototype) and Table 5.2 (linear model), and the vertical
transmissibility peak against ch. 5.3. ``quick``: 20 s of each target, two iterations (else :data:`~shakerlab.evaluation.run.EVALUATION_ITERATIONS`).
"""

from __future__ import annotations

import time
from typing import Any

from shakerlab.evaluation.thesis import AIR_SPRING_PEAKS, TABLE_5_2, TABLE_5_2_FOR, TABLE_7_2

__all__ = ["bench_evaluation"]

PAYLOAD = "cab-air-springs-travel"
CONDITIONS = ("IX", "XIV", "XVIII")


def bench_evaluation(quick: bool = False) -> dict[str, Any]:
    """Metrics ``name -> {"value", "unit", "goal", "ok"}`` (see module docstring)."""
    from shakerlab import rig as rig_mod
    from shakerlab import synth
    from shakerlab.evaluation.run import EVALUATION_ITERATIONS, evaluate_payload
    from shakerlab.signals import trim
    from shakerlab.twr.indicators import StopCriteria

    rig = rig_mod.load()
    targets = []
    for cond in CONDITIONS:
        h = synth.synthesize(cond, sample_rate=rig.sample_rate)
        targets.append((cond, cond, trim(h, 0.0, 20.0) if quick else h))
    t0 = time.perf_counter()
    ev = evaluate_payload(rig, PAYLOAD, targets, backend="sim", seed=0,
                          twr={"stop": StopCriteria(max_iterations=2 if quick else EVALUATION_ITERATIONS)})
    elapsed = time.perf_counter() - t0
    out: dict[str, Any] = {}
    f0, g0 = AIR_SPRING_PEAKS["0.6 l"]
    if ev.vertical_peak is not None:
        out["vertical peak (0.6 l, end zones)"] = {
            "value": ev.vertical_peak.frequency, "unit": "Hz", "goal": f"{f0} +- 5 % (ch. 5.3)",
            "ok": abs(ev.vertical_peak.frequency / f0 - 1) <= 0.05}
        out["vertical peak gain"] = {
            "value": ev.vertical_peak.gain, "unit": "", "goal": f"{g0} +- 10 % (ch. 5.3)",
            "ok": abs(ev.vertical_peak.gain / g0 - 1) <= 0.10}
    for t in ev.targets:
        z, zl = t.comparison.row("z"), t.comparison_linear.row("z")
        th = TABLE_7_2[t.label]["z"]
        lin = TABLE_5_2[TABLE_5_2_FOR[t.label]]["z"]
        out[f"{t.label} z VDV in -> out"] = {
            "value": f"{z.vdv_in:.3f} -> {z.vdv_out:.3f}", "unit": "m/s^1.75",
            "goal": f"thesis T7.2 {th.vdv_in:.2f} -> {th.vdv_out:.2f}"}
        thesis_att = f"thesis T7.2 {100 * th.vdv_attenuation:.0f} %"
        if t.label == "IX":          # the goal: the 0.6 l cab halves the harvesting VDV at least
            goal, ok = f">= 50 % ({thesis_att})", z.vdv_attenuation >= 0.5
        else:                        # the end zones: well short of the linear prediction
            goal, ok = f">= 20 points below linear ({thesis_att})", zl.vdv_attenuation - z.vdv_attenuation >= 0.2
        out[f"{t.label} z VDV attenuation"] = {
            "value": 100 * z.vdv_attenuation, "unit": "%", "goal": goal, "ok": ok}
        out[f"{t.label} z VDV attenuation, linear model"] = {
            "value": 100 * zl.vdv_attenuation, "unit": "%",
            "goal": f"thesis T5.2 {100 * lin.vdv_attenuation:.0f} %"}
        worst = max(t.replication.get("rms_error_ratio", {"-": float("nan")}).values())
        key = f"{t.label} replication worst true RMS error ratio"
        if quick:                    # two iterations of 20 s: a smoke run, not the accuracy
            out[key] = {"value": worst, "unit": "", "goal": "<= 0.05 in the full run (quick: 2 iterations)"}
        else:
            out[key] = {"value": worst, "unit": "", "goal": "<= 0.05", "ok": worst <= 0.05}
    for label, why in ev.failures.items():
        out[f"{label} replication"] = {"value": "not replicated", "unit": "", "goal": why[:80],
                                       "ok": False}
    out["evaluation wall time"] = {"value": elapsed, "unit": "s"}
    return out
