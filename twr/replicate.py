"""One way through a replication -- identify, iterate to a stop, verify, judge -- and the one
definition of "converged" that the workflow, the cab evaluation and the benchmark share.

Converged (:func:`judge`): every DOF and every sensor channel of a play within its
tolerance in true RMS error ratio -- the stop tolerance, or ``floor_factor`` times the
channel's measurement floor where that is larger (no engine can bring a channel closer to
its target than the noise of one play; :class:`~shakerlab.twr.indicators.StopCriteria`)
-- both computed from the play's response over the target's span in the replication band
(:func:`channel_and_dof_indicators`). The engine's own ``status`` (converged, stalled,
diverged, max_iterations) says why it stopped iterating, on the channels it iterates in;
whether the replication reached the target is the verdict on the verification play.

The verification plays the best drive as a drive file holds it (float32, the sample type
of a FLOATING_POINT RPC III file), so that playing the drive file later gives that
response exactly.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from shakerlab.kinematics import DOF_NAMES

if TYPE_CHECKING:
    from shakerlab.progress import Progress
    from shakerlab.signals import TimeHistory
    from shakerlab.twr.indicators import Indicators
    from shakerlab.twr.iteration import Identification, IterationResult, Replication, Verification

FloatArray = NDArray[np.float64]

__all__ = ["Replicated", "Verdict", "channel_and_dof_indicators", "floors", "floors_and_tolerances", "judge",
           "replicate", "verification_drive", "verify_best"]


@dataclass(frozen=True)
class Verdict:
    """Whether a play reached the target (:func:`judge`).

    Attributes:
        converged: every DOF and every sensor channel within its tolerance.
        reason: one sentence for the operator: the rule, or the worst channel and its limit.
        worst_name, worst_value, worst_limit: the DOF or channel furthest above (or
            closest to) its tolerance, its true RMS error ratio and that tolerance.
        channel_tolerances, dof_tolerances: what each sensor channel and DOF was judged
            against (:meth:`StopCriteria.tolerances <shakerlab.twr.indicators.StopCriteria.tolerances>`).
    """

    converged: bool
    reason: str
    worst_name: str
    worst_value: float
    worst_limit: float
    channel_tolerances: FloatArray
    dof_tolerances: FloatArray


def channel_and_dof_indicators(rep: Replication, response: TimeHistory) -> tuple[Indicators, Indicators]:
    """Indicators of a played response per sensor channel and per DOF (the replication band):
    :func:`shakerlab.compare.compare` of the target and the response's span."""
    from shakerlab.compare import compare

    opts = rep.options
    c = compare(rep.target, rep.response_in_target_channels(response), rig=rep.rig, band=opts.band,
                psd_bands=opts.psd_bands, fatigue=opts.fatigue, comfort=opts.comfort,
                wohler_exponent=opts.wohler_exponent)
    assert c.dofs is not None   # a replication target is in the rig's sensor or DOF channels
    return c.channels, c.dofs


def floors(rep: Replication) -> tuple[FloatArray | None, FloatArray | None]:
    """The measurement floor of the rig's sensor channels and of the DOFs (None if not measured)."""
    return rep.floor_of(rep.rig.response_names, "sensor"), rep.floor_of(DOF_NAMES, "dof")


def floors_and_tolerances(rep: Replication, channels: Indicators, dofs: Indicators) -> dict[str, Any]:
    """``{"floor": {"channels": [...], "dofs": [...]}, "tolerance": {...}}`` for a run-file
    record (no ``"floor"`` where the engine measured none)."""
    fl_s, fl_d = floors(rep)
    stop = rep.options.stop
    out: dict[str, Any] = {"tolerance": {"channels": stop.tolerances(fl_s, len(channels.names)).tolist(),
                                         "dofs": stop.tolerances(fl_d, len(dofs.names)).tolist()}}
    if fl_s is not None and fl_d is not None:
        out["floor"] = {"channels": np.asarray(fl_s).tolist(), "dofs": np.asarray(fl_d).tolist()}
    return out


def judge(rep: Replication, channels: Indicators, dofs: Indicators, *, status: str | None = None) -> Verdict:
    """The one definition of converged: every DOF and every sensor channel of a play within
    its tolerance in true RMS error ratio -- the stop tolerance, or ``floor_factor`` x the
    channel's measurement floor where that is larger (:class:`~shakerlab.twr.indicators.StopCriteria`).
    ``status``: why the engine stopped, for the reason."""
    stop = rep.options.stop
    tol = stop.tolerance
    fl_s, fl_d = floors(rep)
    tol_s, tol_d = stop.tolerances(fl_s, len(channels.names)), stop.tolerances(fl_d, len(dofs.names))
    values = np.concatenate([dofs.rms_ratio, channels.rms_ratio])
    limits = np.concatenate([tol_d, tol_s])
    names = list(dofs.names) + list(channels.names)
    k = int(np.argmax(values / limits))
    converged = bool(np.all(values <= limits))
    floored = [n for n, t in zip(names, limits, strict=True) if t > tol]
    rule = (f"{tol:g}, or {stop.floor_factor:g} x the measurement floor where that is larger"
            + (f" ({', '.join(floored)})" if floored else "")) if fl_d is not None else f"{tol:g}"
    if converged:
        reason = f"converged: every channel and DOF within {rule} (true RMS error ratio)"
    else:
        reason = (f"not converged (engine stop: {status or 'no iterations'}): worst {names[k]} at "
                  f"{values[k]:.4f} > {limits[k]:.4g} "
                  f"(true RMS error ratio; every DOF and every sensor channel must be within {rule})")
    return Verdict(converged, reason, names[k], float(values[k]), float(limits[k]), tol_s, tol_d)


def verification_drive(rep: Replication) -> TimeHistory:
    """The best drive as a drive file holds it: rounded to float32."""
    best = rep.best_drive
    return best.with_data(np.asarray(best.data, dtype=np.float32).astype(np.float64))


def verify_best(rep: Replication, *, status: str | None) -> tuple[Verification, Indicators, Indicators, Verdict]:
    """Play the best drive as a drive file holds it (:func:`verification_drive`) and judge that
    play (:func:`judge`; ``status``: why the engine stopped): the verification, its indicators
    per sensor channel and per DOF, the verdict. The loop's last step, and what verifies a run
    stopped during its verification play (:func:`shakerlab.workflow.verify_stopped`)."""
    ver = rep.verify(verification_drive(rep))
    sens, dof = channel_and_dof_indicators(rep, ver.response)
    return ver, sens, dof, judge(rep, sens, dof, status=status)


@dataclass
class Replicated:
    """What :func:`replicate` did: the verdict on the verification play, that play and its
    indicators per channel and per DOF, the identification (None when the model was
    given), every iteration in order, the times (s) of the steps and the first iteration
    judged converged (with ``judge_each``)."""

    verdict: Verdict
    verification: Verification
    channels: Indicators
    dofs: Indicators
    identification: Identification | None
    iterations: list[IterationResult]
    timings: dict[str, float]
    first_converged: int | None = None

    @property
    def last(self) -> IterationResult:
        return self.iterations[-1]


def replicate(
    rep: Replication,
    *,
    identify: bool = True,
    progress: Progress | None = None,
    identified: Callable[[Identification], None] | None = None,
    iterated: Callable[[IterationResult], None] | None = None,
    judge_each: bool = False,
) -> Replicated:
    """Identify (unless ``identify`` is False: the model or a resumed state is already in
    ``rep``), iterate until the engine stops, verify the best drive and judge it.

    ``identified`` and ``iterated`` are called with each step's result before the next
    step starts (the workflow writes them to the run file there); ``progress`` gets the
    stages and every iteration. ``judge_each``: also judge every iteration's play, giving
    :attr:`Replicated.first_converged` (the first iteration that was converged).

    The backend is left as it was found (:meth:`Replication.release
    <shakerlab.twr.iteration.Replication.release>`): disarmed again if the loop armed it,
    closed if it opened it.

    Raises:
        ReplicationError: the engine's (and "the replication played no iteration").
    """
    from shakerlab.progress import Progress

    progress = progress or Progress()
    with rep:
        return _replicate(rep, identify, progress, identified, iterated, judge_each)


def _replicate(rep: Replication, identify: bool, progress: Progress,
               identified: Callable[[Identification], None] | None,
               iterated: Callable[[IterationResult], None] | None, judge_each: bool) -> Replicated:
    import time

    from shakerlab.errors import ReplicationError

    t0 = time.perf_counter()
    ident = None
    if identify:
        progress.stage("identification")
        ident = rep.identify()
        if identified is not None:
            identified(ident)
    t1 = time.perf_counter()
    if rep.twin is not None:
        progress.stage(f"twin of the rig (first drive{'' if rep.twin.usable else ': not used'}):\n"
                       f"{rep.twin.table()}")
    progress.stage("iteration")
    results: list[IterationResult] = []
    first = None
    for result in rep.iterate():
        results.append(result)
        if iterated is not None:
            iterated(result)
        progress.iteration(result)
        if judge_each and first is None and judge(rep, *channel_and_dof_indicators(rep, result.response)).converged:
            first = result.iteration
    if not results:
        raise ReplicationError("the replication played no iteration")
    t2 = time.perf_counter()
    progress.stage("verification")
    ver, sens, dof, verdict = verify_best(rep, status=results[-1].status or rep.finished or "stopped")
    timings = {"iterations": t2 - t1, "verification": time.perf_counter() - t2}
    if identify:
        timings = {"identification": t1 - t0, **timings, "total": time.perf_counter() - t0}
    return Replicated(verdict, ver, sens, dof, ident, results, timings, first)
