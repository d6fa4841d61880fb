"""The engine's identification of the rig (:meth:`Replication.identify
<shakerlab.twr.iteration.Replication.identify>`): the excitation designed for the
target's band and level within the envelope, played, and the MIMO FRF estimated from
it, with the measurement floor. Functions of the :class:`~shakerlab.twr.iteration.Replication`
they identify for."""

from __future__ import annotations

import time
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from shakerlab.errors import ReplicationError
from shakerlab.twr.estimate import h1, hv, multisine
from shakerlab.twr.excitation import band_limited_noise, orthogonal_multisine, shaped_density
from shakerlab.twr.frf import FRF
from shakerlab.twr.indicators import band_limit
from shakerlab.twr.inverse import pseudo_inverse
from shakerlab.twr.options import MIN_IDENTIFICATION_USAGE
from shakerlab.twr.records import Identification, NoiseFloor
from shakerlab.twr.update import correct_drive

if TYPE_CHECKING:
    from shakerlab.signals import TimeHistory
    from shakerlab.twr.iteration import Replication

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]


def identify(rep: Replication) -> Identification:
    """:meth:`Replication.identify <shakerlab.twr.iteration.Replication.identify>` (what and why: there)."""
    reason = rep.reachability()
    if reason is not None:
        raise ReplicationError(reason)
    if rep.space.kind != "sensor":
        # the twin (first_drive="twin") is fitted once, by rep.use_model below
        in_legs = type(rep)(rep.rig, rep.backend, rep.target,
                            options=replace(rep.options, space="sensor", first_drive="inverse"))
        ident = in_legs.identify()
        rep.adopt_backend(in_legs)
        rep.use_model(ident)
        return ident
    io = rep.options.identification
    rep._ensure_armed()
    steps: list[FRF] = []
    changes: list[float] = []
    levels: list[float] = []
    play_time = compute_time = played = 0.0
    drives: list[TimeHistory] = []
    responses: list[TimeHistory] = []
    previous: FRF | None = None
    for step in range(io.steps):
        t0 = time.perf_counter()
        records, design, level = design_excitation(rep, previous, step)
        compute_time += time.perf_counter() - t0
        drives, responses, resp_space = [], [], []
        for legs, _ in records:
            drive = rep._leg_history(legs)
            t1 = time.perf_counter()
            resp = rep.backend.play(drive)
            play_time += time.perf_counter() - t1
            played += legs.shape[0] / rep.fs
            drives.append(drive)
            responses.append(resp)
            resp_space.append(rep.space.responses(
                np.column_stack([resp.column(n) for n in rep.rig.response_names])))
        t0 = time.perf_counter()
        frf = estimate(rep, records, resp_space, design)
        compute_time += time.perf_counter() - t0
        reference = previous if previous is not None else FRF(
            rep._prior_on(frf.frequencies), frf.frequencies, frf.input_names, frf.output_names)
        changes.append(frf.relative_change(reference, rep.options.band)[1])
        levels.append(level)
        steps.append(frf)
        previous = frf
    assert previous is not None
    t0 = time.perf_counter()
    noise = noise_floor(rep, resp_space, design)
    ident = Identification(
        frf=previous, steps=tuple(steps), relative_change=tuple(changes), level=tuple(levels),
        drives=tuple(drives), responses=tuple(responses), play_time=play_time,
        compute_time=0.0, played_duration=played, noise=noise,
    )
    rep.use_model(ident)
    return replace(ident, compute_time=compute_time + time.perf_counter() - t0)


def noise_floor(rep: Replication, resp_space: list[FloatArray], design: Any) -> NoiseFloor | None:
    """The noise of one play from the multisine periods of the last step (None for noise)."""
    from shakerlab.sensors import dof_matrix
    from shakerlab.twr.estimate import period_noise

    if design is None or design.n_periods < 2:
        return None
    kw = dict(sample_rate=rep.fs, period=design.period, start=design.start, n_periods=design.n_periods,
              band=rep.options.band)
    sensor = period_noise(resp_space, **kw)
    d = dof_matrix(rep.rig)
    dof = period_noise([r @ d.T for r in resp_space], **kw)
    return NoiseFloor(tuple(map(float, sensor)), tuple(map(float, dof)),
                      (float(rep.options.band[0]), float(rep.options.band[1])))


def design_excitation(
    rep: Replication, previous: FRF | None, step: int
) -> tuple[list[tuple[FloatArray, FloatArray]], Any, float]:
    io = rep.options.identification
    band = excitation_band(rep)
    seg = io.period if io.kind == "multisine" else io.nperseg
    f_psd, s_tt = target_psd(rep, seg)
    h_model = rep._model_on(previous, f_psd)
    hinv = pseudo_inverse(h_model, rcond=rep.options.rcond, output_weights=rep.weights)
    density = shaped_density(s_tt, hinv)                  # (n_f, n_in) on the Welch grid
    seed = io.phase_seed + 7919 * step
    n_in = len(rep.space.drive_names)

    def dens(f: FloatArray) -> FloatArray:
        return np.column_stack([np.interp(f, f_psd, density[:, i]) for i in range(n_in)])

    if io.kind == "multisine":
        design: Any = orthogonal_multisine(
            n_in, sample_rate=rep.fs, period=io.period, band=band, density=dens,
            n_realisations=io.n_realisations, n_periods=io.n_periods, settle=io.settle,
            fade=io.fade, seed=seed)
        # predicted response RMS over the measured lines, per output
        hl = rep._model_on(previous, design.frequencies)
        y = np.einsum("loi,rmli->rmlo", hl, design.spectra)
        pred = np.sqrt(np.mean(2.0 * np.sum(np.abs(y) ** 2, axis=2), axis=(0, 1))) / design.period
        wl = (2 * np.pi * design.frequencies) ** 2
        v_design = float(np.sum(np.mean(2.0 * np.sum(wl[None, None, :, None] * np.abs(design.spectra) ** 2,
                                                     axis=2), axis=(0, 1)))) / design.period**2
        raw = list(design.signals())
    else:
        n = int(round(io.duration * rep.fs))
        x = band_limited_noise(n, n_in, sample_rate=rep.fs, band=band, density=dens,
                               fade=io.fade, seed=seed)
        f_n = np.asarray(np.fft.rfftfreq(n, 1.0 / rep.fs), dtype=np.float64)
        sel = (f_n >= band[0]) & (f_n <= band[1])
        hl = rep._model_on(previous, f_n[sel])
        xs = np.fft.rfft(x, axis=0)[sel]
        y = np.einsum("loi,li->lo", hl, xs)
        pred = np.sqrt(2.0 * np.sum(np.abs(y) ** 2, axis=0)) / n
        v_design = float(np.sum(np.gradient(x, 1.0 / rep.fs, axis=0) ** 2)) / n
        design = None
        raw = [x]
    if io.level_rule == "velocity":
        # the legs move as fast as the target's drive makes them move (leg velocity RMS
        # over the six legs): the seal friction is linearised where the target lives
        s_dd = np.einsum("fio,fop,fjp->fij", hinv, s_tt, hinv.conj())
        w2 = (2 * np.pi * f_psd) ** 2
        v_target = float(np.sum(w2[:, None] * np.einsum("fii->fi", s_dd).real) * (f_psd[1] - f_psd[0]))
        scale = float(np.sqrt(v_target / max(v_design, 1e-300))) * io.level
    else:
        ratio = rep.target_rms / np.maximum(pred, 1e-300)
        scale = float(np.exp(np.mean(np.log(ratio)))) * io.level
    # down to the envelope margin, never up; and never further into the envelope than the
    # target's own drive goes (through this model): the rig is identified where the
    # target takes it, not near end stops, flow limits or kinematic extremes it never meets
    margin = io.envelope_margin
    if io.level_rule == "velocity":
        zero = np.zeros((rep.n_record, len(rep.space.drive_names)))
        t_inv = pseudo_inverse(rep._model_on(previous, rep.line_frequencies), rcond=rep.options.rcond,
                               output_weights=rep.weights, window=rep.window)
        t_drive = correct_drive(zero, rep._desired, t_inv, rep.lines, taper=rep.taper, rest=rep._rest)
        u_target = envelope_usage(rep, rep.space.legs(rep._played(t_drive)), acceleration=False)
        margin = min(margin, max(u_target, MIN_IDENTIFICATION_USAGE))
    level = 1.0
    records: list[tuple[FloatArray, FloatArray]] = []
    for _ in range(8):
        records = [(rep.space.legs(scale * level * r), scale * level * r) for r in raw]
        usage = max(max(envelope_usage(rep, legs, acceleration=False) / margin,
                        envelope_usage(rep, legs) / io.envelope_margin) for legs, _ in records)
        if usage <= 1.0:
            break
        level *= 0.97 / usage
    else:
        raise ReplicationError("identification excitation cannot be brought inside the envelope")
    for legs, _ in records:
        rep._check_envelope(legs, "identification excitation")
    if design is not None:
        design = design.scaled(scale * level)
    return records, design, level


def envelope_usage(rep: Replication, legs: FloatArray, *, acceleration: bool = True) -> float:
    """The largest share of stroke, velocity (and acceleration) ``legs`` use."""
    env = rep.rig.envelope
    vel = np.gradient(legs, 1.0 / rep.fs, axis=0)
    use = max(np.max(np.abs(legs)) / env.half_stroke, np.max(np.abs(vel) / env.max_velocity[None, :]))
    if acceleration:
        use = max(use, np.max(np.abs(np.gradient(vel, 1.0 / rep.fs, axis=0))) / env.max_acceleration)
    return float(use)


def estimate(rep: Replication, records: list[tuple[FloatArray, FloatArray]],
              resp_space: list[FloatArray], design: Any) -> FRF:
    io = rep.options.identification
    names_in, names_out = rep.space.drive_names, rep.space.response_names
    if io.kind == "multisine":
        frf = multisine(
            [r for _, r in records], resp_space, sample_rate=rep.fs, period=design.period,
            start=design.start, n_periods=design.n_periods, lines=design.lines,
            n_realisations=design.n_realisations, input_names=names_in, output_names=names_out,
            input_units=rep.space.drive_units, output_units=rep.space.response_units)
        return frf
    drive = rep._history_of(records[0][1], names_in, rep.space.drive_units)
    resp = rep._history_of(resp_space[0], names_out, rep.space.response_units)
    est = h1 if io.estimator == "H1" else hv
    frf = est(drive, resp, nperseg=io.nperseg)
    return frf.band(*excitation_band(rep))


def target_psd(rep: Replication, nperseg: int) -> tuple[FloatArray, ComplexArray]:
    from shakerlab.twr.estimate import cross_spectra

    t_space = rep.space.convert(rep._target_data, rep.target_kind, rep.space.kind)
    bl = band_limit(t_space, rep.fs, rep.options.band)
    n = min(nperseg, bl.shape[0])
    spec = cross_spectra(bl, bl, rep.fs, nperseg=n)
    s = spec.gyy.copy()
    floor = rep.options.identification.floor
    f = spec.frequencies
    inband = (f >= rep.options.band[0]) & (f <= rep.options.band[1])
    diag = np.einsum("foo->fo", s).real
    mean = diag[inband].mean(axis=0)
    low = np.maximum(floor**2 * mean[None, :] - diag, 0.0)
    idx = np.arange(s.shape[1])
    s[:, idx, idx] += low
    return f, s


def excitation_band(rep: Replication) -> tuple[float, float]:
    opts = rep.options
    clo, chi = opts.corrected_band
    return (max(min(opts.band[0] / 2.0, clo), 1e-3),
            min(chi + opts.transition[1], rep.fs / 2.0 * 0.95))
