"""The suspension-evaluation experiment of thesis ch. 7.2, on any backend.

For each payload (a suspended cab of :mod:`shakerlab.simulator.payloads`) and target:

1. **Replicate** the target (six-DOF accelerations at the cab base) on the platform with
   the suspended cab on board, through the TWR engine
   (:class:`shakerlab.twr.iteration.Replication`, DOF space), and play the best drive once
   more (the verification play) recording the platform's and the cab floor's
   accelerometers.
2. Turn both L-shaped devices into six-DOF records (input: the platform at its reference
   point, :func:`shakerlab.sensors.dof_from_sensors`; output: the cab floor at the corner
   of the cab's device, :func:`cab_floor_dofs`), remove the mean (the static gravity
   reading, as the thesis processed its records) and cut the target span.
3. **Compare** input and output (:func:`shakerlab.evaluation.results.compare_comfort`):
   weighted r.m.s., 5-minute VDV, attenuation, Directive 2002/44/EC.
4. **Linear prediction**: the linear six-DOF cab model (thesis ch. 5,
   :class:`~shakerlab.evaluation.linear_cab.LinearCab`) driven by the recorded input,
   compared the same way: the thesis' Table 5.2 beside its Table 7.2.
5. **Transmissibility** per DOF from the recorded input and output (H1), and, per
   payload, the vertical transmissibility from a dedicated random vertical excitation of
   the platform (:func:`measure_vertical_transmissibility`).

On the simulator (backend ``"sim"``) the output is the payload's own mount model with
its end zones; on hardware it is the measured cab.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from shakerlab.errors import EvaluationError, ReplicationError, SignalError
from shakerlab.evaluation.linear_cab import DOF_NAMES, DOF_UNITS, LinearCab
from shakerlab.evaluation.results import ComfortComparison, compare_comfort
from shakerlab.evaluation.transmissibility import Peak, Transmissibility, transmissibility
from shakerlab.progress import Progress
from shakerlab.signals import Channel, TimeHistory
from shakerlab.windows import half_cosine_window

if TYPE_CHECKING:
    from shakerlab.drivers.base import RigInterface
    from shakerlab.rig import Rig
    from shakerlab.simulator.payloads import SuspendedPayload
    from shakerlab.twr.iteration import IterationResult

__all__ = [
    "PayloadEvaluation",
    "TargetEvaluation",
    "cab_floor_dofs",
    "evaluate_payload",
    "evaluate_response",
    "measure_vertical_transmissibility",
    "platform_drive",
    "platform_dofs",
    "target_poses",
    "vertical_excitation",
]

FloatArray = NDArray[np.float64]
#: Hz, where the vertical transmissibility peak is looked for (air springs near 2 Hz,
#: rubber mounts near 15 Hz; below the platform's first mode)
PEAK_BAND: tuple[float, float] = (0.5, 30.0)


# --------------------------------------------------------------------------- records
#: TWR iterations of an evaluation: the air springs' end zones make the rig with the cab
#: on board more non-linear than with a rigid mass, and the thesis iterated about 12
#: times (Table 7.1); 6 leave the longitudinal direction of XIV and XVIII at 0.1-0.5.
EVALUATION_ITERATIONS = 12


def _dof_history(data: FloatArray, fs: float, where: str, metadata: dict[str, str]) -> TimeHistory:
    chans = [Channel(n, u, where) for n, u in zip(DOF_NAMES, DOF_UNITS, strict=True)]
    return TimeHistory(data, fs, chans, metadata=metadata)


def body_sensor_matrix(payload: SuspendedPayload) -> FloatArray:
    """``(n_sensors, 6)`` readings from rigid-body accelerations at the payload's first sensor
    (the corner of its L-shaped device): rows ``[d, r x d]``, ``r`` relative to that corner."""
    if not payload.sensors:
        raise SignalError(f"payload {payload.name!r} has no accelerometers")
    corner = np.asarray(payload.sensors[0].position, dtype=np.float64)
    rows = []
    for s in payload.sensors:
        d = np.asarray(s.direction, dtype=np.float64)
        r = np.asarray(s.position, dtype=np.float64) - corner
        rows.append(np.concatenate([d, np.cross(r, d)]))
    s_mat = np.array(rows)
    if np.linalg.matrix_rank(s_mat) < 6:
        raise SignalError(f"payload {payload.name!r}: its accelerometers do not observe all six DOFs")
    return s_mat


def cab_floor_dofs(payload: SuspendedPayload, record: TimeHistory) -> TimeHistory:
    """Six-DOF cab-floor accelerations (at the corner of the cab's L-shaped device) from
    a record holding the payload's accelerometer channels (m/s^2); mean not removed."""
    names = [s.name for s in payload.sensors]
    missing = [n for n in names if n not in record.names]
    if missing:
        raise SignalError(f"record lacks the cab-floor accelerometers {missing} (has {list(record.names)})")
    x = np.column_stack([record.to_unit("m/s^2", [n]).column(n) for n in names])
    data = x @ np.linalg.pinv(body_sensor_matrix(payload)).T
    return _dof_history(data, record.sample_rate, "cab floor", dict(record.metadata))


def platform_dofs(rig: Rig, record: TimeHistory) -> TimeHistory:
    """Six-DOF platform accelerations at its reference point (the rig's sensor transform)."""
    from shakerlab.sensors import dof_from_sensors

    return dof_from_sensors(rig, record)


def _demean(h: TimeHistory) -> TimeHistory:
    return h.with_data(h.data - h.data.mean(axis=0, keepdims=True))


# --------------------------------------------------------------------------- prescribed motion
def platform_drive(rig: Rig, poses: FloatArray) -> TimeHistory:
    """The drive (leg extensions from mid-stroke, m) that puts the platform at ``poses``
    ``(n, 6)`` [x y z roll pitch yaw] (m, rad) through the inverse kinematics (open loop:
    the inner loops follow it with their own lag)."""
    from shakerlab.kinematics import home_lengths, inverse

    legs = inverse(rig, np.asarray(poses, dtype=np.float64)) - home_lengths(rig)
    chans = [Channel(c.name, c.unit, "leg extension from mid-stroke") for c in rig.drive_channels]
    return TimeHistory(legs, rig.sample_rate, chans, metadata={"source": "shakerlab.evaluation"})


def target_poses(target: TimeHistory, *, band: tuple[float, float] = (0.3, 40.0),
                 fade: float = 1.0) -> FloatArray:
    """Platform poses ``(n, 6)`` (m, rad) whose second derivative is the six-DOF target
    ``x y z roll pitch yaw`` (m/s^2, rad/s^2): band-limited drift-free double integration
    (:func:`shakerlab.signals.integrate`) of the target faded in and out over ``fade`` s.
    Played open loop (:func:`platform_drive`) the platform follows it with the inner
    loops' lag: a prescribed platform motion, not a replication."""
    from shakerlab.signals import integrate, taper

    missing = [d for d in DOF_NAMES if d not in target.names]
    if missing:
        raise SignalError(f"target lacks DOF channels {missing} (has {list(target.names)})")
    acc = taper(target.select(list(DOF_NAMES)), fade)
    # the periodic (FFT) integral need not start at rest: fade the poses to home as well
    disp = taper(integrate(acc, 2, band=band), fade)
    return np.column_stack([disp.column(d) for d in DOF_NAMES])


def vertical_excitation(
    rig: Rig,
    *,
    duration: float = 120.0,
    level: float = 0.5,
    band: tuple[float, float] = (0.5, 20.0),
    fade: float = 2.0,
    seed: int = 0,
) -> FloatArray:
    """Poses ``(n, 6)`` of a random vertical platform motion for a transmissibility estimate.

    The vertical acceleration has a flat spectrum in ``band`` Hz (random phases and
    Rayleigh amplitudes, zero outside the band) and ``level`` m/s^2 r.m.s.; the
    displacement is its double integral, faded in and out over ``fade`` s (raised
    cosine). The default gives about 2 mm r.m.s. of displacement: the mounts stay in
    their linear range.
    """
    fs = float(rig.sample_rate)
    n = int(round(duration * fs))
    if n < 4 * int(fade * fs) or not (0 < band[0] < band[1] < fs / 2) or level <= 0:
        raise SignalError(f"vertical excitation: bad duration {duration}, band {band} or level {level}")
    rng = np.random.default_rng(seed)
    f = np.fft.rfftfreq(n, 1.0 / fs)
    inband = (f >= band[0]) & (f <= band[1])
    spec = (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size)) * inband
    acc = np.fft.irfft(spec, n)
    scale = level / float(np.std(acc))
    disp_spec = np.zeros_like(spec)
    disp_spec[inband] = -spec[inband] / (2.0 * np.pi * f[inband]) ** 2
    z = np.fft.irfft(disp_spec, n) * scale
    poses = np.zeros((n, 6))
    poses[:, 2] = z * half_cosine_window(n, int(round(fade * fs)))
    return poses


def measure_vertical_transmissibility(
    rig: Rig,
    backend: RigInterface,
    payload: SuspendedPayload,
    *,
    duration: float = 120.0,
    level: float = 0.5,
    seed: int = 0,
    resolution: float = 0.05,
) -> tuple[Transmissibility, Peak]:
    """Play a random vertical platform motion (:func:`vertical_excitation`) on ``backend``
    (opened and armed here if needed) and estimate the six-DOF transmissibility (H1) from
    the recorded platform to the recorded cab floor; returns it with the vertical peak
    in :data:`PEAK_BAND`."""
    poses = vertical_excitation(rig, duration=duration, level=level, seed=seed)
    record = _play(backend, platform_drive(rig, poses))
    fade = int(2.0 * rig.sample_rate)
    inp = _demean(platform_dofs(rig, record)[fade:-fade])
    out = _demean(cab_floor_dofs(payload, record)[fade:-fade])
    tr = transmissibility(inp, out, resolution=resolution)
    return tr, tr.peak("z", PEAK_BAND)


def _play(backend: RigInterface, drive: TimeHistory) -> TimeHistory:
    from shakerlab.drivers.base import RigState

    if backend.state is RigState.CLOSED:
        backend.open()
    if backend.state is not RigState.ARMED:
        backend.arm()
    return backend.play(drive)


# --------------------------------------------------------------------------- results
@dataclass(frozen=True)
class TargetEvaluation:
    """The evaluation of one payload under one target.

    Attributes:
        label: the target's name (condition numeral or file name).
        condition: the thesis condition (``"IX"``...) when known, else None.
        inp: recorded platform DOF accelerations over the target span (mean removed).
        out: recorded cab-floor DOF accelerations (the payload's own mounts).
        out_linear: the linear cab model's prediction from ``inp``.
        comparison: Table 7.2 rows of ``inp`` against ``out``.
        comparison_linear: the same against ``out_linear``.
        transmissibility: H1 per DOF from ``inp`` to ``out``.
        replication: summary of the TWR run (iterations, status, true RMS error ratio per DOF).
    """

    label: str
    condition: str | None
    inp: TimeHistory
    out: TimeHistory
    out_linear: TimeHistory
    comparison: ComfortComparison
    comparison_linear: ComfortComparison
    transmissibility: Transmissibility
    replication: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (no time histories)."""
        pk = self.transmissibility.peak("z", PEAK_BAND)
        return {
            "label": self.label,
            "condition": self.condition,
            **self.comparison.to_dict(),
            "linear": self.comparison_linear.to_dict(),
            "vertical_peak_hz": pk.frequency,
            "vertical_peak_gain": pk.gain,
            "replication": self.replication,
        }


@dataclass(frozen=True)
class PayloadEvaluation:
    """One payload: its vertical transmissibility peak and the evaluation per target.

    Attributes:
        payload: registry name.
        description: the payload's description.
        vertical_peak: from the dedicated random vertical excitation (None when not run).
        vertical_peak_linear: ``(Hz, gain)`` of the linear cab model's ``|H_zz|``.
        vertical_transmissibility: the H1 estimate of the dedicated excitation (or None).
        targets: one :class:`TargetEvaluation` per evaluated target.
        linear_model: the linear cab model of the payload.
        failures: target label -> why it could not be replicated.
    """

    payload: str
    description: str
    vertical_peak: Peak | None
    vertical_peak_linear: tuple[float, float]
    vertical_transmissibility: Transmissibility | None
    targets: tuple[TargetEvaluation, ...]
    linear_model: LinearCab | None = field(default=None, repr=False, compare=False)
    failures: dict[str, str] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``vertical_peak_hz``/``vertical_peak_gain`` (random excitation, else
        the linear model's), the linear model's, and per target the Table 7.2 values."""
        vp = self.vertical_peak
        lf, lg = self.vertical_peak_linear
        return {
            "payload": self.payload,
            "description": self.description,
            "vertical_peak_hz": vp.frequency if vp is not None else lf,
            "vertical_peak_gain": vp.gain if vp is not None else lg,
            "vertical_peak_source": "random excitation" if vp is not None else "linear model",
            "vertical_peak_linear_hz": lf,
            "vertical_peak_linear_gain": lg,
            "targets": {t.label: t.to_dict() for t in self.targets},
            "failed": dict(self.failures),
        }


def evaluate_response(
    rig: Rig,
    payload: SuspendedPayload,
    record: TimeHistory,
    *,
    label: str,
    condition: str | None = None,
    span: slice | None = None,
    replication: dict[str, Any] | None = None,
    linear: LinearCab | None = None,
) -> TargetEvaluation:
    """Evaluate one recorded play (platform and cab-floor accelerometers).

    Args:
        rig: the rig (its sensor transform gives the platform DOFs).
        payload: the suspended payload (its accelerometers give the cab-floor DOFs; its
            mounts give the linear prediction).
        record: the played record with the rig's and the payload's accelerometers.
        label, condition: names for the tables.
        span: the samples to evaluate (the target span), default all.
        replication: a summary of how the record was obtained, stored as is.
        linear: a prepared :class:`LinearCab` (default: built from ``payload``).
    """
    inp = platform_dofs(rig, record)
    out = cab_floor_dofs(payload, record)
    if span is not None:
        inp, out = inp[span], out[span]
    inp, out = _demean(inp), _demean(out)
    model = linear or LinearCab(payload)
    out_lin = model.predict(inp)
    return TargetEvaluation(
        label=label, condition=condition, inp=inp, out=out, out_linear=out_lin,
        comparison=compare_comfort(inp, out), comparison_linear=compare_comfort(inp, out_lin),
        transmissibility=transmissibility(inp, out, resolution=0.1),
        replication=dict(replication or {}),
    )


class _Labelled(Progress):
    """The evaluation's progress for one target: stages prefixed with the payload and the
    target's label, each iteration's worst error as a stage line."""

    def __init__(self, progress: Progress, prefix: str) -> None:
        self.inner = progress
        self.prefix = prefix

    def stage(self, text: str) -> None:
        self.inner.stage(f"{self.prefix}{text}")

    def iteration(self, result: IterationResult) -> None:
        self.inner.stage(f"{self.prefix}iteration {result.iteration}: worst true RMS error ratio "
                         f"{result.indicators.worst_rms_ratio:.4f}")


def _replicate(
    rig: Rig, backend: RigInterface, target: TimeHistory, options: dict[str, Any], progress: Progress,
    prefix: str = "",
) -> tuple[TimeHistory, slice, dict[str, Any]]:
    """TWR of ``target`` on ``backend`` (:func:`shakerlab.twr.replicate.replicate`); the
    verification play, its span, a summary."""
    from shakerlab.twr.iteration import Replication
    from shakerlab.twr.replicate import replicate

    rep = Replication(rig, backend, target, **options)
    done = replicate(rep, progress=_Labelled(progress, prefix))
    ind = done.verification.indicators
    summary = {
        "iterations": done.last.iteration,
        "best_iteration": done.verification.best_iteration,
        "status": done.last.status,
        "converged": done.verdict.converged,
        "band_hz": list(ind.band),
        "rms_error_ratio": {n: float(v) for n, v in zip(ind.names, ind.rms_ratio, strict=True)},
    }
    return done.verification.response, rep.span, summary


def evaluate_payload(
    rig: Rig,
    payload_name: str,
    targets: Sequence[tuple[str, str | None, TimeHistory]],
    *,
    backend: str = "sim",
    backend_options: dict[str, Any] | None = None,
    seed: int = 0,
    twr: dict[str, Any] | None = None,
    mode: str = "twr",
    transmissibility_run: bool = True,
    progress: Progress | None = None,
) -> PayloadEvaluation:
    """Replicate every target with ``payload_name`` on board and evaluate it.

    A target the rig cannot replicate (:class:`~shakerlab.errors.ReplicationError`, e.g.
    beyond its reach) is recorded in :attr:`PayloadEvaluation.failures` and the others
    go on.

    Args:
        rig: the rig.
        payload_name: a registered suspended payload.
        targets: ``(label, condition or None, six-DOF target)`` per target.
        backend: rig backend name (``"sim"``, or ``"can"``/``"serial"`` with
            ``virtual``: the simulator carries the payload).
        backend_options: further keyword options of the backend (e.g. ``connect`` for
            ``"remote"``, ``virtual`` and ``clock`` for ``"can"``).
        seed: simulator seed.
        twr: keyword options of :class:`~shakerlab.twr.iteration.Replication`.
        mode: ``"twr"`` (replicate the target) or ``"open-loop"`` (play the target's
            motion through the inverse kinematics, :func:`target_poses`: a prescribed
            platform motion, whose recorded input differs from the target by the rig's
            dynamics; input and output are still both recorded).
        transmissibility_run: also measure the vertical transmissibility with a random
            vertical excitation.
        progress: told a short message at each step (:meth:`Progress.stage`).
    """
    from shakerlab.drivers import open_backend
    from shakerlab.simulator.payloads import build_payload

    say = (progress or Progress()).stage
    if mode not in ("twr", "open-loop"):
        raise EvaluationError(f"evaluation mode {mode!r} is not 'twr' or 'open-loop'")
    payload = build_payload(rig, payload_name)
    if payload is None:
        raise EvaluationError(f"payload {payload_name!r} is not a suspended payload; nothing to evaluate")
    config = dict(backend_options or {})
    if backend == "sim" or config.get("virtual"):
        config.update(payload=payload_name, seed=seed)
    model = LinearCab(payload)
    rig_if = open_backend(backend, rig, **config)
    recorded = {c.name for c in rig_if.response_channels()}
    missing = [s.name for s in payload.sensors if s.name not in recorded]
    if missing:
        raise EvaluationError(
            f"backend {backend!r} does not record the cab-floor accelerometers {missing} "
            f"(it records {sorted(recorded)}); the evaluation compares them with the platform's")
    rig_if.open()
    try:
        vp = tr = None
        if transmissibility_run:
            say(f"{payload_name}: random vertical excitation")
            tr, vp = measure_vertical_transmissibility(rig, rig_if, payload, seed=seed)
        results = []
        failures: dict[str, str] = {}
        for label, cond, target in targets:
            say(f"{payload_name}: {'replicating' if mode == 'twr' else 'playing'} {label}")
            try:
                if mode == "twr":
                    record, span, summary = _replicate(rig, rig_if, target, dict(twr or {}),
                                                       progress or Progress(), f"{payload_name} {label}: ")
                else:
                    dofs = target if set(DOF_NAMES) <= set(target.names) else platform_dofs(rig, target)
                    record = _play(rig_if, platform_drive(rig, target_poses(dofs)))
                    span, summary = None, {"mode": "open-loop"}
            except ReplicationError as exc:
                failures[label] = " ".join(str(exc).split())
                say(f"{payload_name} {label}: not replicated: {failures[label]}")
                continue
            results.append(evaluate_response(rig, payload, record, label=label, condition=cond,
                                             span=span, replication=summary, linear=model))
    finally:
        rig_if.close()
    return PayloadEvaluation(
        payload=payload_name, description=payload.description, vertical_peak=vp,
        vertical_peak_linear=model.vertical_peak(), vertical_transmissibility=tr,
        targets=tuple(results), linear_model=model, failures=failures,
    )


def thesis_condition(label: str) -> str | None:
    """The Table 3.1 numeral a target label names (``"IX"``, ``"xviii.rsp"`` ...), else None."""
    from shakerlab.synth_conditions import CONDITIONS

    stem = label.rsplit("/", 1)[-1].split(".")[0].strip().upper()
    return stem if stem in CONDITIONS else None

