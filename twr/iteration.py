"""Drive computation and iteration: the TWR loop (thesis eq. 7.1, 7.2).

::

    Drive_0     = H^-1 . Target  . Gain                     (eq. 7.1)
    Drive_{k+1} = Drive_k + H^-1 . Error_k . Gain           (eq. 7.2)

with ``H^-1`` the regularised, channel-weighted pseudo-inverse of
:mod:`shakerlab.twr.inverse`, all products line by line on the DFT of the whole
record.

Long records and edges. A non-periodic target of ``N`` samples is embedded in a
record with ``pad`` seconds before and after (the end pad grown to a fast FFT length);
the drive lives on the whole record and is corrected through the record's DFT. The
error that drives a correction is exactly what the indicators measure (target minus
response on the span, band-limited over the span); errors in the pads do not count.
Three things keep the span free of edge artefacts:

* the span error is continued periodically into the pads and faded out there
  (:meth:`Replication._pad`), so that the desired response has its spectrum inside the
  correction band and is realised up to the span edges (a zero-padded error would leak
  out of band at the edges and converge slowly there);
* return pulses in the pads (:class:`ReturnToRest`) take up the target's integral and
  first moment, which a span of acceleration leaves over: the platform is set moving
  as the span needs in the lead-in and brought home in the end pad, instead of
  drifting through the whole record;
* every correction is tapered to zero over the outer ``fade`` seconds, so every drive
  starts and ends at home at rest.

On the linear test plant these give a relative error of ~1e-9 after three iterations of
a 65 536-sample record. A *periodic* target (``periodic=True``) is treated circularly on
its own ``N`` samples (exact for a periodic signal) and played with a cyclic lead-in and
lead-out of ``pad`` seconds, faded in and out, so that the span is measured in periodic
steady state.

Model update. The identified FRF is the best linear approximation for independent
excitation; the drives the iteration plays are correlated and the rig's non-linearities
(seal friction, valve flow) make the local behaviour differ from it. With
``model_update="secant"`` each iteration's change of drive and response corrects the
model where the drive moved (:func:`secant_update`), a Broyden-type quasi-Newton
iteration; on the simulated hexapod it is what brings condition IX within 5 % in 5
iterations.

Operating level. The identification excites the legs independently, as fast as the
target's drive moves them (:attr:`IdentificationOptions.level_rule`), but no further into
the envelope than that drive goes: the rig's main non-linearity, seal friction, acts on
leg velocity, and a model identified with slower legs sees it as damping of the
oil-column modes that the target's drive, its legs sliding, does not meet; such a model
predicts a correction's effect at 6-15 Hz several times too small, and corrections
there diverge.

Setpoints. The controllers take leg setpoints on a grid (16 bits over the 0.3 m stroke on
the simulated rig: 4.58 um); a drive rounded plainly plays a new, white rounding error after
every correction, which for the small DOFs of a target with one dominant axis is what
stops the iteration. Every drive is therefore rounded by the engine onto the backend's
grid with the error shaped out of the band (:mod:`.setpoints`, ``setpoint_shaping``).

Floor and stop. The identification's multisine periods are one drive played again and
again; their scatter is the noise of one play (:class:`NoiseFloor`). A channel whose
noise over its target RMS (its floor) exceeds ``tolerance / floor_factor`` is judged
against ``floor_factor`` times its floor (:meth:`StopCriteria.tolerances`). A target the
rig file's nominal model shows beyond the envelope or the supply flow is refused before
identification (:meth:`Replication.reachability`).

Counting: every play of a drive after identification is one iteration, the initial
drive being the first. Indicators are computed on the target span in the target's own
channels, target and response band-limited alike to the replication band.

Entry point: the configured object :class:`Replication` (identify, iterate, resume,
verify) for a rig interface that plays drives, whatever its backend; its options are in
:mod:`.options`, what it returns in :mod:`.records`, the update maths it applies
(:func:`correction`, :func:`correct_drive`, :func:`secant_update`,
:func:`return_to_rest`) in :mod:`.update`, the identification in :mod:`.identification`,
and the whole identify -> iterate -> verify in :mod:`.replicate`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator, Sequence
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.fft
from numpy.typing import NDArray

from shakerlab.errors import Fix, ReplicationError, ShakerlabError
from shakerlab.kinematics import DOF_NAMES, check_extensions
from shakerlab.twr import identification, twin
from shakerlab.twr.excitation import fade_window
from shakerlab.twr.frf import FRF
from shakerlab.twr.indicators import Indicators, band_limit, compute_indicators, stop_reason
from shakerlab.twr.inverse import band_window, pseudo_inverse
from shakerlab.twr.options import REACH_CHECK_LEVEL, IdentificationOptions, ReplicationOptions
from shakerlab.twr.records import Identification, IterationResult, NoiseFloor, Verification
from shakerlab.twr.setpoints import on_grid
from shakerlab.twr.space import Space, target_kind
from shakerlab.twr.update import (
    ReturnToRest,
    correct_drive,
    correction,
    moving_sum,
    pooled_solve,
    prediction_error,
    return_to_rest,
    secant_update,
)

if TYPE_CHECKING:
    from shakerlab.drivers.base import RigInterface
    from shakerlab.rig import Rig
    from shakerlab.signals import TimeHistory

__all__ = [
    "Identification",
    "IdentificationOptions",
    "NoiseFloor",
    "IterationResult",
    "Replication",
    "ReplicationOptions",
    "Verification",
    "ReturnToRest",
    "correct_drive",
    "correction",
    "return_to_rest",
    "secant_update",
]

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]

# --------------------------------------------------------------------------- the engine
class Replication:
    """Time Waveform Replication of one target on one rig interface.

    Args:
        rig: the rig definition.
        backend: an opened (or openable) rig interface; it is armed when needed. The
            engine only calls :meth:`~shakerlab.drivers.base.RigInterface.play` and
            :meth:`~shakerlab.drivers.base.RigInterface.check_envelope`.
        target: the target accelerations, in the rig's sensor channels or DOF channels.
        options: :class:`ReplicationOptions`; keyword overrides of its fields may be
            given directly (``Replication(rig, backend, target, space="sensor")``).

    Raises:
        ReplicationError: a target whose rate is not the rig's (without ``resample``),
            channel names that match neither the sensors nor the DOFs, no content in
            the band, or invalid options.

    Use::

        rep = Replication(rig, backend, target)
        ident = rep.identify()
        for result in rep.iterate():     # one IterationResult per play
            save(result)
        final = rep.verify()
    """

    def __init__(
        self,
        rig: Rig,
        backend: RigInterface,
        target: TimeHistory,
        *,
        options: ReplicationOptions | None = None,
        **overrides: Any,
    ) -> None:
        opts = options or ReplicationOptions()
        if overrides:
            try:
                opts = replace(opts, **overrides)
            except TypeError as exc:
                raise ReplicationError(f"unknown replication option: {exc}") from None
        self.options = opts
        self.rig = rig
        self.backend = backend
        self.fs = float(rig.sample_rate)
        self.target = self._checked_target(target)
        self.target_kind = target_kind(rig, self.target.names)
        self.space = Space(rig, opts.space)
        kind_names = rig.response_names if self.target_kind == "sensor" else DOF_NAMES
        # target in its canonical channel order, then in iteration coordinates
        self._target_data = np.column_stack([self.target.column(n) for n in kind_names])
        self._target_names = tuple(kind_names)
        self._target_units = tuple(self.target.units[self.target.names.index(n)] for n in kind_names)
        self._layout()
        self._prepare_target()
        self.model: FRF | None = None
        self.noise: NoiseFloor | None = None       # the noise of one play (identification)
        self.twin: twin.Twin | None = None           # the calibrated twin (first_drive="twin")
        self.twin_worst: list[float] = []           # the first drive's offline plays' worst error
        self.twin_correction_worst: list[list[float]] = []   # each twin correction's, likewise
        self.twin_trust: list[float] = []           # the trust each twin correction was given
        self.twin_predicted: list[float] = []       # its drive's worst DOF / tolerance on the twin
        self._twin_solved: dict[int, dict[str, Any]] = {}   # iteration -> how its drive was solved on the twin
        self._twin_base: tuple[TimeHistory, TimeHistory, float] | None = None   # legs, response, score
        self._twin_prediction = math.nan          # the twin's score for the drive it gave last
        self._h: ComplexArray | None = None        # fine-grid model (n_lines, n_resp, n_drive)
        self._hinv: ComplexArray | None = None
        self._drive: FloatArray | None = None      # next drive record, iteration space
        self._iteration = 0
        self._history: list[Indicators] = []
        self._best: tuple[float, int, FloatArray, FloatArray] | None = None  # overall, k, drive, error
        self._gain_scale = 1.0
        self._line_scale = np.ones(self.lines.size)   # the local divergence guard's gain factors
        self._divergences = 0
        #: (drive, its played leg setpoints) of the last drive taken to legs, so that the drive the
        #: envelope check passed is played without going through the kinematics again
        self._checked_legs: tuple[FloatArray, FloatArray] | None = None
        self._previous: tuple[ComplexArray, ComplexArray] | None = None      # (D, R) spectra on lines
        self._model_error: FloatArray | None = None  # per response channel, the last play's (model_error)
        self._update_time = 0.0    # s, the last play's model error, update and inverse
        self._pairs: list[tuple[ComplexArray, ComplexArray]] = []
        self._finished: str | None = None
        self._opened = False       # the engine opened the backend (and closes it in release)
        self._armed = False        # the engine armed it (and disarms it in release)

    # ------------------------------------------------------------------ set-up
    def _checked_target(self, target: TimeHistory) -> TimeHistory:
        from shakerlab.signals import resample

        if abs(target.sample_rate - self.fs) > 1e-9 * self.fs:
            if not self.options.resample:
                raise ReplicationError(
                    f"target sample rate {target.sample_rate:g} Hz is not the rig's {self.fs:g} Hz",
                    fix=Fix("resample", True, "resample it"))
            target = resample(target, self.fs)
        units_ok = {"m/s^2", "rad/s^2", "g", ""}
        for name, unit in zip(target.names, target.units, strict=True):
            if unit not in units_ok:
                raise ReplicationError(f"target channel {name!r} is in {unit!r}; targets are accelerations")
        if any(u == "g" for u in target.units):
            target = target.to_unit("m/s^2", [n for n, u in zip(target.names, target.units, strict=True)
                                              if u == "g"])
        return target

    def _layout(self) -> None:
        opts = self.options
        self.n_span = self.target.n_samples
        self.n_pad = int(round(opts.pad * self.fs))
        self.n_fade = int(round(opts.fade * self.fs))
        if opts.periodic:
            self.n_record = self.n_span
            self.n_played = self.n_span + 2 * self.n_pad
            self.span = slice(self.n_pad, self.n_pad + self.n_span)
        else:
            # pad at least as asked, the end pad grown to a fast FFT length
            n = scipy.fft.next_fast_len(self.n_span + 2 * self.n_pad, real=True)
            self.n_record = n
            self.n_played = n
            self.span = slice(self.n_pad, self.n_pad + self.n_span)
        if self.n_played < 2 * self.n_fade + 2:
            raise ReplicationError(f"target of {self.n_span} samples is too short for the fades")
        f = np.fft.rfftfreq(self.n_record, 1.0 / self.fs)
        clo, chi = opts.corrected_band
        lo = clo - opts.transition[0]
        hi = min(chi + opts.transition[1], self.fs / 2.0)
        self.lines = np.flatnonzero((f > lo) & (f < hi) & (f > 0))
        if self.lines.size == 0:
            raise ReplicationError(f"no DFT line of the record lies in the band {opts.band}")
        self.line_frequencies = np.asarray(f[self.lines], dtype=np.float64)
        self.window = band_window(self.line_frequencies, (clo, chi), opts.transition)
        # the lines the indicators measure (the replication band), where the model error counts
        self._in_band = ((self.line_frequencies >= opts.band[0])
                         & (self.line_frequencies <= opts.band[1])).astype(np.float64)
        if opts.periodic:
            self.taper = None
            self.play_window: FloatArray | None = fade_window(self.n_played, self.n_fade)
            self._rest: ReturnToRest | None = None
        else:
            self.taper = fade_window(self.n_record, self.n_fade)
            self.play_window = None
            self._rest = self._return_design()
            ext = np.zeros(self.n_record)
            ext[self.span] = 1.0
            lead = self.span.start - self.n_fade
            tail = self.n_record - self.n_fade - self.span.stop
            ext[self.n_fade:self.span.start] = 0.5 * (1.0 - np.cos(np.pi * np.arange(lead) / lead))
            ext[self.span.stop:self.n_record - self.n_fade] = 0.5 * (
                1.0 + np.cos(np.pi * np.arange(tail) / tail))
            self._extension = ext

    def _return_design(self) -> ReturnToRest:
        """Return pulses in the pads, clear of the span by 0.75 s and of the end fades,
        at least 0.5 s long: a pad of at least ``fade + 1.25`` s."""
        gap = int(round(0.75 * self.fs))
        lead = (self.n_fade, self.span.start - gap)
        tail = (self.span.stop + gap, self.n_record - self.n_fade)
        short = min(lead[1] - lead[0], tail[1] - tail[0])
        if short < int(0.5 * self.fs):
            raise ReplicationError(
                f"pad {self.options.pad:g} s leaves {short / self.fs:.2f} s for the lead-in and "
                f"return motion (fade {self.options.fade:g} s); use a pad of at least "
                f"{self.options.fade + 1.25:g} s")
        return return_to_rest(self.n_record, self.fs, span=self.span, lead=lead, tail=tail)

    def _prepare_target(self) -> None:
        opts = self.options
        t_space = self.space.convert(self._target_data, self.target_kind, self.space.kind)
        self._target_space = t_space
        span_bl = band_limit(t_space, self.fs, opts.band)
        # Drive_0 is the correction of a zero drive whose error is the whole target
        self._desired = self._pad(span_bl)                                   # (n_record, n_resp)
        rms = np.sqrt(np.mean(span_bl**2, axis=0))
        names = self.space.response_names
        for j, r in enumerate(rms):
            if not r > 0:
                raise ReplicationError(
                    f"target channel {names[j]!r} has no content in {opts.band[0]:g}-{opts.band[1]:g} Hz")
        if opts.weighting == "rms":
            # a channel far below the others would get an enormous weight: cap the ratio
            self.weights = 1.0 / np.maximum(rms, 1e-3 * rms.max())
        elif opts.weighting is None:
            self.weights = np.ones(rms.size)
        else:
            w = np.asarray(opts.weighting, dtype=float)
            if w.shape != rms.shape:
                raise ReplicationError(f"weighting has {w.size} weights for {rms.size} response channels")
            self.weights = w
        self.target_rms = rms
        self._gain = self._gain_lines()

    def _gain_lines(self) -> FloatArray:
        g = self.options.gain
        n_resp = len(self.space.response_names)
        if callable(g):
            arr = np.asarray(g(self.line_frequencies), dtype=float)
        else:
            arr = np.asarray(g, dtype=float)
        try:
            if arr.ndim == 1 and arr.size == self.lines.size and callable(g):
                arr = arr[:, None]
            arr = np.broadcast_to(arr, (self.lines.size, n_resp)).astype(float)
        except ValueError:
            raise ReplicationError(
                f"gain of shape {np.shape(arr)} fits neither {n_resp} channels nor the frequency lines"
            ) from None
        if not (np.all(np.isfinite(arr)) and np.all(arr >= 0) and np.all(arr <= 2)):
            raise ReplicationError("gains must lie in [0, 2]")
        return arr

    # ------------------------------------------------------------------ plumbing
    def _ensure_armed(self) -> None:
        from shakerlab.drivers.base import RigState

        if self.backend.state is RigState.CLOSED:
            self.backend.open()
            self._opened = True
        if self.backend.state is RigState.DISARMED:
            self.backend.arm()
            self._armed = True

    def adopt_backend(self, other: Replication) -> None:
        """Take over what ``other`` (on the same backend) opened and armed, to release it."""
        self._opened, self._armed = self._opened or other._opened, self._armed or other._armed
        other._opened = other._armed = False

    def release(self) -> None:
        """Leave the backend as the engine found it: disarm it if the engine armed it (a
        FAULT or ESTOP stays latched for the operator to see), close it if the engine
        opened it. Whoever opens a device closes it; the one loop
        (:func:`shakerlab.twr.replicate.replicate`) and ``with Replication(...)`` call this."""
        from shakerlab.drivers.base import RigState

        try:
            if self._armed and self.backend.state is RigState.ARMED:
                self.backend.disarm()
        finally:
            self._armed = False
            if self._opened:
                self._opened = False
                self.backend.close()

    def __enter__(self) -> Replication:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    def _history_of(self, data: FloatArray, names: Sequence[str], units: Sequence[str]) -> TimeHistory:
        from shakerlab.signals import Channel, TimeHistory

        return TimeHistory(data, self.fs, [Channel(n, u) for n, u in zip(names, units, strict=True)])

    def _leg_history(self, legs: FloatArray) -> TimeHistory:
        return self._history_of(legs, self.rig.drive_names, ("m",) * 6)

    def leg_drive(self, drive: FloatArray) -> TimeHistory:
        """The leg drive (leg channels, m, the played record) that plays ``drive`` (a drive
        record, iteration coordinates); :meth:`drive_from_legs` goes the other way."""
        return self._leg_history(self._legs_of(drive))

    def target_shifted(self, shift: FloatArray) -> TimeHistory:
        """The target plus ``shift`` (``(n_samples, n_target)``, the target's channels and
        units): a target moved by what a model misses of the rig (:mod:`.twin`)."""
        return self._history_of(self._target_data + shift, self._target_names, self._target_units)

    def corrected(self, drive: FloatArray, error: FloatArray, *, gain: FloatArray | float) -> FloatArray:
        """``drive`` plus the model's inverse times ``error`` times ``gain`` (eq. 7.2), tapered
        and ending at home: drive and error records in iteration coordinates, ``gain`` a
        scalar or ``(n_lines, n_response)`` per correction line and channel. Not checked
        against the envelope (:meth:`trial` and the iteration do that)."""
        if self._hinv is None:
            raise ReplicationError("a correction needs a model: use_model(identification or FRF) first")
        return correct_drive(drive, error, self._hinv, self.lines, gain=gain, taper=self.taper, rest=self._rest)

    def trial(self, drive: FloatArray) -> tuple[Indicators, FloatArray] | None:
        """Play ``drive`` (a drive record, iteration coordinates) outside the iteration: its
        indicators and its error record (as the iteration's, target minus response, iteration
        coordinates), or None when it leaves the rig file's envelope (it is then not played).
        The history, the best drive and the model are untouched: what an offline search on
        a twin needs (:mod:`.twin`)."""
        legs = self._legs_of(drive)
        if self._envelope_messages(legs):
            return None
        self._ensure_armed()
        response = self.backend.play(self._leg_history(legs))
        sensors = self._sensors(response)
        return self._indicators(sensors), self._error(sensors)[0]

    @property
    def last_indicators(self) -> Indicators | None:
        """The indicators of the last play the iteration absorbed (None before the first)."""
        return self._history[-1] if self._history else None

    def _played(self, drive: FloatArray) -> FloatArray:
        """The played record of a drive record (cyclic extension for periodic targets)."""
        if not self.options.periodic:
            return drive
        idx = (np.arange(self.n_played) - self.n_pad) % self.n_record
        assert self.play_window is not None
        return drive[idx] * self.play_window[:, None]

    def _legs_of(self, drive: FloatArray) -> FloatArray:
        """The leg setpoints (m, ``(n_played, 6)``) that play ``drive`` (iteration
        coordinates): through the kinematics, then onto the backend's setpoint grid
        (:attr:`RigInterface.setpoint_step`) with the rounding error shaped out of the band
        (:mod:`.setpoints`), unless the backend takes setpoints unrounded."""
        cached = self._checked_legs
        if cached is not None and cached[0] is drive:
            return cached[1]
        legs = self.space.legs(self._played(drive))
        step = self.backend.setpoint_step
        if step is not None and self.options.setpoint_shaping:
            legs = on_grid(legs, step, order=self.options.setpoint_shaping)
        self._checked_legs = (drive, legs)
        return legs

    def _envelope_messages(self, legs: FloatArray) -> list[str]:
        """What in leg extensions ``legs`` (the played record) exceeds the rig file's envelope or
        supply flow, one phrase per limit, times in the target's time; empty when within."""
        from shakerlab.drivecheck import supply_flow

        env = self.rig.envelope
        report = check_extensions(legs, self.fs, half_stroke=env.half_stroke,
                                  max_velocity=env.max_velocity, max_acceleration=env.max_acceleration)
        msgs = []
        for label, unit, arr, limit in (
            ("stroke", "m", report.stroke_excess, env.half_stroke),
            ("velocity", "m/s", report.velocity_excess, env.max_velocity),
            ("acceleration", "m/s^2", report.acceleration_excess, env.max_acceleration),
        ):
            if not np.any(arr > 0):
                continue
            k, leg = np.unravel_index(int(np.argmax(arr)), arr.shape)
            lim = float(np.broadcast_to(np.asarray(limit), (6,))[leg])
            t_target = (k - self.n_pad) / self.fs
            count = int(np.count_nonzero(np.any(arr > 0, axis=1)))
            msgs.append(
                f"{self.rig.drive_names[leg]} {label} would exceed its limit {lim:.4g} {unit} by "
                f"{arr[k, leg]:.4g} {unit} ({100 * arr[k, leg] / lim:.0f} %) at t = {t_target:.3f} s "
                f"of the target ({count} samples over the limit)"
            )
        flow = supply_flow(self.rig, legs)
        if not flow.ok:
            worst = int(np.argmax(flow.deficit))
            msgs.append(
                f"the supply: the legs would draw up to {np.max(flow.flow) * 6e4:.0f} l/min against the pump's "
                f"{self.rig.hydraulics.pump_flow * 6e4:.0f} l/min and empty the accumulator's usable "
                f"{flow.usable * 1e3:.2f} l by {(flow.deficit[worst] - flow.usable) * 1e3:.2f} l at "
                f"t = {(worst - self.n_pad) / self.fs:.3f} s of the target")
        return msgs

    def _check_envelope(self, legs: FloatArray, what: str) -> None:
        msgs = self._envelope_messages(legs)
        if not msgs:
            self.backend.check_envelope(legs, what=what)
            return
        raise ReplicationError(f"{what}: the target is beyond the rig's reach: " + "; ".join(msgs))

    def reachability(self) -> str | None:
        """Why the rig cannot replicate the target, from the rig file's nominal model; None if it can.

        The drive :data:`REACH_CHECK_LEVEL` of the target needs through the nominal model
        (:meth:`Space.prior`: kinematics, the servo lag at the nominal bandwidth, tilted
        gravity; full gain) is checked against stroke, velocity, acceleration and supply
        flow: what can be told before anything moves. :meth:`identify` refuses an
        unreachable target with this reason; the identified model judges the closer calls
        (every drive is checked before it is played).
        """
        opts = self.options
        hinv = pseudo_inverse(self._model_on(None, self.line_frequencies), rcond=opts.rcond,
                              tikhonov=opts.tikhonov, output_weights=self.weights, window=self.window)
        zero = np.zeros((self.n_record, len(self.space.drive_names)))
        drive = correct_drive(zero, REACH_CHECK_LEVEL * self._desired, hinv, self.lines, taper=self.taper,
                              rest=self._rest)
        msgs = self._envelope_messages(self.space.legs(self._played(drive)))
        if not msgs:
            return None
        return (f"the target is beyond the rig's reach: even {REACH_CHECK_LEVEL:.0%} of it needs a drive that "
                f"leaves the envelope on the rig file's nominal model ({self.rig.name}, before identification): "
                + "; ".join(msgs))

    # ------------------------------------------------------------------ model
    def _prior_on(self, f: FloatArray) -> ComplexArray:
        return self.space.prior(f)

    @property
    def floor(self) -> FloatArray | None:
        """Measurement floor per target channel (noise RMS of one play over the target's RMS in
        the band, :class:`NoiseFloor`), or None when no noise was measured."""
        return None if self.noise is None else self.floor_of(self._target_names, self.target_kind)

    def floor_of(self, names: Sequence[str], kind: str) -> FloatArray | None:
        """The floor of channels ``names`` of ``kind`` (``"sensor"``, ``"dof"``: all of that kind, in
        the rig's order), against the target converted to that kind."""
        if self.noise is None:
            return None
        t = band_limit(self.space.convert(self._target_data, self.target_kind, kind), self.fs, self.options.band)
        rms = np.sqrt(np.mean(t**2, axis=0))
        return self.noise.of(names, kind) / np.maximum(rms, np.finfo(float).tiny)

    @property
    def tolerances(self) -> FloatArray:
        """Per target channel: the tolerance the stop criterion applies (floor-aware)."""
        return self.options.stop.tolerances(self.floor, len(self._target_names))

    def use_model(self, model: FRF | Identification) -> None:
        """Replicate with ``model`` (an identification, or an FRF in iteration coordinates; a
        leg-space FRF, legs -> the rig's sensors, is mapped with :meth:`Space.from_legs`).

        The FRF is interpolated onto the record's lines as a residual to the rig file's
        nominal model (so that the ``f^2`` growth and the gravity coupling are not
        interpolated linearly), then inverted with the channel weights.
        """
        frf = model.frf if isinstance(model, Identification) else model
        if isinstance(model, Identification):
            self.noise = model.noise
        if frf.input_names == self.rig.drive_names and frf.output_names == self.rig.response_names:
            frf = self.space.from_legs(frf)       # unchanged in the sensor space
        if frf.input_names != self.space.drive_names or frf.output_names != self.space.response_names:
            raise ReplicationError(
                f"model channels (inputs {list(frf.input_names)}, outputs {list(frf.output_names)}) are "
                f"not the {self.space.kind} space's (inputs {list(self.space.drive_names)}, outputs "
                f"{list(self.space.response_names)})"
            )
        lo, hi = self.line_frequencies[0], self.line_frequencies[-1]
        if frf.frequencies[0] > lo * 1.5 + 0.2 or frf.frequencies[-1] < hi * 0.9:
            raise ReplicationError(
                f"model covers {frf.frequencies[0]:g}-{frf.frequencies[-1]:g} Hz, the replication needs "
                f"{lo:g}-{hi:g} Hz")
        self.model = frf
        self._set_fine_model(self._model_on(frf, self.line_frequencies))
        if isinstance(model, Identification) and self.options.first_drive == "twin":
            self.use_twin(twin.calibrate(self.rig, model.drives, model.responses,
                                         records=self.options.twin_records))

    def use_twin(self, calibrated: twin.Twin) -> None:
        """Make the first drive on ``calibrated``, whatever :attr:`ReplicationOptions.first_drive`
        (``"twin"`` calibrates one from the rig file by itself when the model is an
        identification); a twin that is not :attr:`~twin.Twin.usable` is kept for the
        record and the first drive is the inverse's."""
        self.twin = calibrated

    def twin_record(self) -> dict[str, Any] | None:
        """The twin's fit and its first drive's offline plays (run file, bench); None without one."""
        if self.twin is None:
            return None
        return {**self.twin.to_dict(), "offline_worst": list(self.twin_worst)}

    def twin_correction_record(self, iteration: int) -> dict[str, Any] | None:
        """How the drive of ``iteration`` (1-based) was solved on the twin: the twin's worst
        DOF over its tolerance for it (what it predicted the rig would show), the trust it
        was given and its offline plays' worst error; None when it was not (the first
        drive, or corrections without the twin)."""
        return self._twin_solved.get(iteration)

    def _model_on(self, frf: FRF | None, f: FloatArray) -> ComplexArray:
        """``frf`` at ``f`` (Hz), interpolated as a residual to the nominal model (None: the nominal model)."""
        prior = self._prior_on(f)
        if frf is None:
            return prior
        residual = FRF(frf.data - self._prior_on(frf.frequencies), frf.frequencies,
                       frf.input_names, frf.output_names)
        return prior + residual.interpolate(f)

    def _set_fine_model(self, h: ComplexArray) -> None:
        self._h = h
        opts = self.options
        self._hinv = pseudo_inverse(h, rcond=opts.rcond, tikhonov=opts.tikhonov,
                                    output_weights=self.weights, window=self.window)

    @property
    def fine_model(self) -> FRF:
        """The current model on the record's lines (after any model updates), iteration coordinates."""
        if self._h is None:
            raise ReplicationError("no model yet: identify() or use_model() first")
        return FRF(self._h, self.line_frequencies, self.space.drive_names, self.space.response_names,
                   input_units=self.space.drive_units, output_units=self.space.response_units)

    # ------------------------------------------------------------------ identification
    def identify(self) -> Identification:
        """Identify the rig's FRF in iteration coordinates at the targets' operating level.

        The identification runs in leg coordinates whatever the iteration space (drives
        ``leg1..leg6``, responses the rig's sensors), and the FRF is then mapped with
        :meth:`Space.from_legs` (the returned identification keeps the leg-space FRF, with
        its coherences and variances): where the rig's non-linearities act, and a
        well-conditioned input at every line.

        Each step designs an excitation whose drives have the spectra the targets need
        through the current model (the nominal model first), independent between drives
        (orthogonal multisines or noise), scaled so that the predicted response RMS
        equals the targets' (times ``level``) and down to the envelope margin; plays it;
        estimates the FRF. The result becomes the replication model.
        """
        return identification.identify(self)

    # ------------------------------------------------------------------ iteration
    def initial_drive(self) -> FloatArray:
        """Drive_0 = H^-1 Target Gain (eq. 7.1), iteration coordinates, ``(n_record, 6)``.

        Raises:
            ReplicationError: no model, or the drive leaves the rig's envelope
                (naming the leg, the time in the target and the excess).
        """
        if self._hinv is None:
            raise ReplicationError("no model yet: identify() or use_model() first")
        if self.twin is not None and self.twin.usable:
            legs_h, self.twin_worst = twin.twin_first_drive(self, self.twin, plays=self.options.twin_plays)
            return self._checked_twin_drive(legs_h, "initial drive (from the twin)")
        zero = np.zeros((self.n_record, len(self.space.drive_names)))
        drive = correct_drive(zero, self._desired, self._hinv, self.lines, gain=self._gain,
                              taper=self.taper, rest=self._rest)
        self._check_envelope(self._legs_of(drive), "initial drive")
        return drive

    def resume(self, drive: TimeHistory, *, iteration: int, response: TimeHistory | None = None) -> None:
        """Continue from a saved iteration.

        Args:
            drive: the drive of iteration ``iteration`` (leg channels, or iteration-space
                channels), as :attr:`IterationResult.drive` holds it.
            iteration: its 1-based number.
            response: its measured response; when given the drive is not played again
                and :meth:`iterate` starts with iteration ``iteration + 1``; otherwise
                :meth:`iterate` plays ``drive`` as iteration ``iteration``.
        """
        if self._hinv is None:
            raise ReplicationError("resume needs a model: use_model(identification or FRF) first")
        if iteration < 1:
            raise ReplicationError(f"iteration must be >= 1, got {iteration}")
        if drive.n_samples != self.n_played:
            raise ReplicationError(f"drive has {drive.n_samples} samples; this replication plays "
                                   f"{self.n_played}")
        if set(drive.names) == set(self.rig.drive_names):
            data = self.drive_from_legs(drive)
        elif set(drive.names) == set(self.space.drive_names):
            data = np.column_stack([drive.column(n) for n in self.space.drive_names])
            if self.options.periodic:
                data = data[self.span]
        else:
            raise ReplicationError(f"drive channels {list(drive.names)} are neither the legs nor "
                                   f"{list(self.space.drive_names)}")
        self._iteration = iteration - 1
        self._history = []
        self._best = None
        self._previous = None
        self._model_error = None
        self._pairs = []
        self._line_scale = np.ones(self.lines.size)
        self._finished = None
        self._twin_base = None
        self._twin_prediction = math.nan
        self._drive = data
        if response is not None:
            self._iteration = iteration
            self._absorb(data, response)
            if self._twin_corrects:
                self._drive = self._twin_next_drive(self._legs_of(data), response)
            else:
                self._drive = self._next_drive(data)

    def _pad(self, span: FloatArray) -> FloatArray:
        """A span record completed over the record (desired response for a correction).

        The span signal (band-limited over the span, hence smooth as a periodic signal)
        is continued periodically into the pads and faded out there with half-cosine
        ramps that end at the record's end fades. Errors in the pads do not count, so the
        pads may hold anything; this continuation has nearly all its spectrum in the
        correction band, where the inverse realises it, so the span is corrected fully
        up to its edges (a zero-padded error would spread out of the band at the span
        edges and converge slowly there).
        """
        if self.options.periodic:
            return span
        idx = (np.arange(self.n_record) - self.span.start) % self.n_span
        return span[idx] * self._extension[:, None]

    def _error(self, sensors: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(error record, response record), iteration coordinates.

        The error is exactly what the indicators measure: target minus response on the
        target span, band-limited to the replication band over the span. Errors in the
        pads do not count: there the drive is free to set the rig moving as the span
        needs and to bring it home (:class:`ReturnToRest`), and :meth:`_pad` continues the
        span error there so that the correction stays in band.
        """
        r = self.space.responses(sensors)
        r_span = r[self.span]
        e_span = band_limit(self._target_space - r_span, self.fs, self.options.band)
        rec = r_span if self.options.periodic else r
        return self._pad(e_span), rec

    def _sensors(self, response: TimeHistory) -> FloatArray:
        """``(n_samples, n_sensors)``: a played response's sensor columns in the rig's order."""
        return np.column_stack([response.column(n) for n in self.rig.response_names])

    def _indicators(self, sensors: FloatArray) -> Indicators:
        span = sensors[self.span]
        resp = span if self.target_kind == "sensor" else self.space.convert(span, "sensor", "dof")
        opts = self.options
        return compute_indicators(
            self._target_data, resp, self.fs, names=self._target_names, units=self._target_units,
            band=opts.band, psd_bands=opts.psd_bands, fatigue=opts.fatigue, comfort=opts.comfort,
            wohler_exponent=opts.wohler_exponent)

    def _absorb(self, drive: FloatArray, response: TimeHistory) -> tuple[Indicators, bool]:
        """Book-keeping after a play: indicators, best drive, model update. Returns (ind, best)."""
        sensors = self._sensors(response)
        ind = self._indicators(sensors)
        error, r_space = self._error(sensors)
        overall = ind.overall_rms_ratio
        best = self._best is None or overall < self._best[0]
        if self._best is not None and overall > self.options.stop.divergence * self._best[0]:
            self._divergences += 1
        else:
            self._divergences = 0
        if best:
            self._best = (overall, self._iteration, drive.copy(), error.copy())
        self._history.append(ind)
        t0 = time.perf_counter()
        self._update_model(drive, r_space)
        self._update_time = time.perf_counter() - t0
        self._last_error = error
        return ind, best

    def _update_model(self, drive: FloatArray, r_space: FloatArray) -> None:
        """After a play: the model error of the change from the last play (:attr:`model_error`),
        then the model update (``model_update``) from that change."""
        d_spec = scipy.fft.rfft(drive, axis=0)[self.lines]
        r_spec = scipy.fft.rfft(r_space, axis=0)[self.lines]
        previous, self._previous = self._previous, (d_spec, r_spec)
        self._model_error = None
        if self._h is None:
            return
        mode = self.options.model_update
        if previous is not None:
            dd = d_spec - previous[0]
            dr = r_spec - previous[1]
            self._model_error = prediction_error(self._h, dd, dr, self._in_band)
            if mode == "secant":
                self._set_fine_model(secant_update(self._h, dd, dr, half_width=self.options.update_lines,
                                                   regularisation=self.options.update_regularisation,
                                                   limit=self.options.update_limit))
        if mode == "reestimate":
            self._pairs.append((d_spec, r_spec))
            self._set_fine_model(self._reestimated())

    @property
    def model_error(self) -> dict[str, float] | None:
        """Of the last play, per response channel of the iteration space: the part of the
        response's change since the play before that the model did not predict, over the
        replication band (:func:`~shakerlab.twr.update.prediction_error`); None after the
        first play.

        Near 0 the corrections do what the model expects (up to the noise over the
        change); near 1 the model predicts little of what they do; above 1 they do more
        harm than good. It is the model that computed the change that is judged, before
        the play's own model update."""
        if self._model_error is None:
            return None
        return {n: float(e) for n, e in zip(self.space.response_names, self._model_error, strict=True)}

    def _reestimated(self) -> ComplexArray:
        """Local least squares over all iterations' (drive, response) pairs, pulled to the identified model."""
        assert self._h is not None and self.model is not None
        base = self._model_on(self.model, self.line_frequencies)
        a = sum(d[:, :, None] * d.conj()[:, None, :] for d, _ in self._pairs)
        b = sum(r[:, :, None] * d.conj()[:, None, :] for d, r in self._pairs)
        return pooled_solve(np.asarray(a), np.asarray(b), half_width=self.options.update_lines,
                            regularisation=self.options.update_regularisation, prior=base)

    def _band_power(self, error: FloatArray) -> FloatArray:
        """``(n_lines,)`` weighted error power summed over the channels and over a band of
        :attr:`ReplicationOptions.guard_bandwidth` around each correction line."""
        spec = scipy.fft.rfft(error, axis=0)[self.lines] * self.weights[None, :]
        power = np.sum(np.abs(spec) ** 2, axis=1)
        half = int(round(0.5 * self.options.guard_bandwidth * self.n_record / self.fs))
        return moving_sum(power, max(half, 0))

    def _guarded_base(self, drive: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(drive, error) to correct from after a diverging iteration (divergence guard).

        Where the band error grew past the divergence factor against the best
        iteration's, the drive and error are the best iteration's and the gain there is
        lowered; elsewhere they are the last iteration's. When every band (or none)
        grew, or ``guard_bandwidth`` is 0, the best drive is taken whole and the gain
        lowered everywhere.
        """
        assert self._best is not None
        best_drive, best_error = self._best[2], self._best[3]
        opts = self.options
        if opts.guard_bandwidth > 0:
            grew = self._band_power(self._last_error) > opts.stop.divergence * self._band_power(best_error)
            if grew.any() and not grew.all():
                self._line_scale[grew] *= opts.divergence_gain
                mask = np.zeros(self.n_record // 2 + 1)
                mask[self.lines[grew]] = 1.0
                d_back = scipy.fft.irfft(mask[:, None] * scipy.fft.rfft(best_drive - drive, axis=0),
                                         self.n_record, axis=0)
                if self.taper is not None:
                    d_back *= self.taper[:, None]
                e_back = scipy.fft.irfft(mask[:, None] * scipy.fft.rfft(best_error - self._last_error, axis=0),
                                         self.n_record, axis=0)
                return drive + d_back, self._last_error + e_back
        self._gain_scale *= opts.divergence_gain
        return best_drive, best_error

    def _next_drive(self, drive: FloatArray) -> FloatArray:
        """The drive after ``drive`` given the last error (divergence guard, envelope)."""
        assert self._best is not None and self._hinv is not None
        if self._divergences:
            base, error = self._guarded_base(drive)
        else:
            base, error = drive, self._last_error
        scale = self._gain_scale
        last = ""
        for _ in range(6):
            new = self.corrected(base, error, gain=self._gain * scale * self._line_scale[:, None])
            try:
                self._check_envelope(self._legs_of(new), "corrected drive")
            except (ReplicationError, ShakerlabError) as exc:
                last = str(exc)
                scale *= 0.5
                continue
            self._gain_scale = scale
            return new
        raise ReplicationError(f"every correction of the drive leaves the rig's envelope ({last}) "
                               "(even at 1/64 of the gain)")

    @property
    def _twin_corrects(self) -> bool:
        """Whether the corrections are solved on the twin (a usable one, ``twin_corrections``)."""
        return self.twin is not None and self.twin.usable and self.options.twin_corrections > 0

    def _twin_next_drive(self, legs: FloatArray, response: TimeHistory) -> FloatArray:
        """The next drive solved on the twin (:func:`~shakerlab.twr.twin.twin_correction`).

        It is solved from the play with the lowest worst DOF over its tolerance so far (a
        play the twin's last correction made worse is not corrected from), and its band
        search may promise to remove at most the twin's trust times that score (from
        the option ``twin_trust``, updated after every play by
        :func:`~shakerlab.twr.twin.next_trust` from what the rig realised of the promise:
        where the twin's predictions of a change miss, its corrections are kept small)."""
        assert self.twin is not None
        score = self._history[-1].over_tolerance(self.tolerances)
        trust = self.twin_trust[-1] if self.twin_trust else self.options.twin_trust
        if self._twin_base is not None:
            trust = twin.next_trust(trust, base=self._twin_base[2], predicted=self._twin_prediction,
                                    realised=score)
        if self._twin_base is None or score < self._twin_base[2]:
            self._twin_base = (self._leg_history(legs), response, score)
        base_legs, base_response, base_score = self._twin_base
        best, worst, self._twin_prediction = twin.twin_correction(
            self, self.twin, base_legs, base_response, plays=self.options.twin_corrections,
            search=self.options.twin_search, floor=base_score * (1.0 - trust))
        self.twin_trust.append(trust)
        self.twin_predicted.append(self._twin_prediction)
        self.twin_correction_worst.append(worst)
        predicted = None if math.isnan(self._twin_prediction) else self._twin_prediction
        self._twin_solved[self._iteration + 1] = {"predicted_worst_over_tolerance": predicted, "trust": trust,
                                                  "offline_worst": list(worst)}
        return self._checked_twin_drive(best, "corrected drive (from the twin)")

    def drive_from_legs(self, legs: TimeHistory) -> FloatArray:
        """The drive record (iteration coordinates; the span of a periodic target) that plays
        the leg drive ``legs`` (a played record, leg channels)."""
        data = self.space.drive_from_legs(np.column_stack([legs.column(n) for n in self.rig.drive_names]))
        return data[self.span] if self.options.periodic else data

    def _checked_twin_drive(self, legs: TimeHistory, what: str) -> FloatArray:
        """A leg drive the twin's replication played, in this replication's coordinates and
        record, checked against the rig's envelope."""
        drive = self.drive_from_legs(legs)
        self._check_envelope(self._legs_of(drive), what)
        return drive

    def iterate(self) -> Iterator[IterationResult]:
        """Play, measure and correct until a stop criterion holds; one result per play.

        The first play (when not resumed) is the initial drive. The generator stops after
        yielding a result whose ``status`` is set (converged, stalled, diverged,
        max_iterations). The next drive is computed (and checked against the envelope)
        only when the consumer asks for the next result, so a result can be saved before
        anything else happens. :attr:`fine_model` is then the model the next correction
        uses; saving it with the result lets a resumed run continue with the same model
        (``use_model(saved)``, then :meth:`resume`); the secant update itself restarts
        after a resume (it needs two plays).
        """
        if self._hinv is None:
            raise ReplicationError("no model yet: identify() or use_model() first")
        self._ensure_armed()
        if self._drive is None:
            t0 = time.perf_counter()
            self._drive = self.initial_drive()
            self._correction_time = time.perf_counter() - t0
        elif not hasattr(self, "_correction_time"):
            self._correction_time = 0.0
        while True:
            drive = self._drive
            self._iteration += 1
            played = self._played(drive)
            legs = self._legs_of(drive)
            t1 = time.perf_counter()
            response = self.backend.play(self._leg_history(legs))
            play_time = time.perf_counter() - t1
            t2 = time.perf_counter()
            ind, best = self._absorb(drive, response)
            ind_time = time.perf_counter() - t2 - self._update_time
            # solved on the twin, a correction aims at the worst DOF over its tolerance, and
            # the stall rule watches that (the overall ratio can stand while it falls)
            progress = ([h.over_tolerance(self.tolerances) for h in self._history]
                        if self._twin_corrects else None)
            status = stop_reason(self._history, self.options.stop, self._divergences, self.tolerances,
                                 progress=progress)
            if status is None and self.options.stop.max_iterations <= self._iteration:
                status = "max_iterations"
            result = IterationResult(
                iteration=self._iteration, drive=self._leg_history(legs),
                drive_space=self._history_of(played, self.space.drive_names, self.space.drive_units),
                response=response, indicators=ind, gain_scale=self._gain_scale, best=best,
                model_error=self.model_error,
                status=status, correction_time=self._correction_time, play_time=play_time,
                indicator_time=ind_time, update_time=self._update_time)
            if status is not None:
                self._finished = status
                yield result
                return
            yield result
            t0 = time.perf_counter()
            try:
                if self._twin_corrects:
                    self._drive = self._twin_next_drive(legs, response)
                else:
                    self._drive = self._next_drive(drive)
            except ReplicationError as exc:
                # the best drive stands: no correction of it fits the rig's envelope
                self._finished = f"envelope: {exc}"
                return
            self._correction_time = time.perf_counter() - t0

    def run(self) -> list[IterationResult]:
        """All iterations at once (see :meth:`iterate`)."""
        return list(self.iterate())

    @property
    def best_drive(self) -> TimeHistory:
        """The best drive so far, leg channels, as played."""
        if self._best is None:
            raise ReplicationError("no iteration has been played yet")
        return self.leg_drive(self._best[2])

    @property
    def finished(self) -> str | None:
        """Why :meth:`iterate` stopped (the last result's status, or why no correction could be
        played after it), None while it runs."""
        return self._finished

    @property
    def best_iteration(self) -> int:
        if self._best is None:
            raise ReplicationError("no iteration has been played yet")
        return self._best[1]

    def verify(self, drive: TimeHistory | None = None) -> Verification:
        """Play the best drive once more (or ``drive``: the best as a drive file holds it,
        say) and compute every indicator (not an iteration)."""
        if self._best is None:
            raise ReplicationError("verify needs at least one iteration")
        self._ensure_armed()
        drive = self.best_drive if drive is None else drive
        t1 = time.perf_counter()
        response = self.backend.play(drive)
        play_time = time.perf_counter() - t1
        sensors = self._sensors(response)
        return Verification(drive=drive, response=response, indicators=self._indicators(sensors),
                            best_iteration=self._best[1], play_time=play_time)

    def response_in_target_channels(self, response: TimeHistory) -> TimeHistory:
        """The target span of a played response, in the target's channels."""
        sensors = self._sensors(response)[self.span]
        data = sensors if self.target_kind == "sensor" else self.space.convert(sensors, "sensor", "dof")
        return self._history_of(data, self._target_names, self._target_units)

