"""The engine's configuration: :class:`IdentificationOptions` (the identification's
excitation and estimator) and :class:`ReplicationOptions` (space, band, record layout,
inverse, gain, model update, stop), keyword-only and validated when built."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shakerlab.errors import ReplicationError
from shakerlab.twr.indicators import DEFAULT_BAND, StopCriteria
from shakerlab.twr.setpoints import MAX_ORDER
from shakerlab.twr.space import SPACES

#: The twin's largest trust (:func:`shakerlab.twr.twin.next_trust`; the option ``twin_trust``).
TWIN_TRUST_MAX = 0.9

FloatArray = NDArray[np.float64]


Gain = float | Sequence[float] | Callable[[FloatArray], ArrayLike]


#: Share of the target :meth:`Replication.reachability` judges on the rig file's nominal
#: model. The nominal model is not the rig (its servo lag is first order, it has no oil
#: columns): on the simulated Leuven rig XVIII at 2x its level needs a drive 1 % over a
#: leg's velocity limit on the nominal model at full level and one within it on the
#: identified model, so a target is refused before identification only when even 80 % of
#: it is out of reach.
REACH_CHECK_LEVEL = 0.8


#: Envelope usage (largest share of stroke, velocity or acceleration) the identification
#: excitation may reach even when the target's own drive uses less: below this the
#: excitation would be too small to rise above the sensors' noise at the band edges.
MIN_IDENTIFICATION_USAGE = 0.2


#: How the first drive is made (:attr:`ReplicationOptions.first_drive`).
FIRST_DRIVES = ("inverse", "twin")


# --------------------------------------------------------------------------- options
def _check(cond: bool, msg: str) -> None:
    if not cond:
        raise ReplicationError(msg)


@dataclass(frozen=True, kw_only=True)
class IdentificationOptions:
    """How the rig is identified.

    Attributes:
        kind: ``"multisine"`` (orthogonal random-phase multisines, periodic, estimator of
            thesis eq. 3.6) or ``"noise"`` (band-limited Gaussian noise, H1/Hv).
        period: multisine period, samples (line spacing ``fs / period``).
        n_periods: steady multisine periods per experiment (>= 2 gives the noise variance).
        n_realisations: multisine phase realisations (>= 2 gives the distortion variance).
            Four by default: the rig's non-linear distortions (seal friction, valve
            flow) act as noise on the best linear approximation and only averaging
            over phase realisations removes them; with two, single lines of the
            second step's FRF could be off enough to make an iteration diverge there.
        settle: multisine cyclic prefix discarded for transients, s.
        fade: fade-in/out of every identification record, s.
        duration: noise record length, s.
        nperseg: Welch segment of the noise estimators, samples.
        estimator: ``"H1"`` or ``"Hv"`` for noise.
        steps: identification steps; each re-shapes the excitation with the previous
            step's FRF (the first uses the nominal model of the rig file). Two by
            default: the nominal model misjudges the rig where its inner loops and oil
            columns resonate, so the first excitation reaches the operating level only
            roughly; the second, shaped through the identified FRF, does (on the
            simulated hexapod it halves the first iterations' errors for XVIII).
        level: excitation level relative to the target's operating level (1), as
            ``level_rule`` measures it.
        level_rule: what "the target's operating level" means. ``"velocity"`` (default):
            the legs move as fast as the target's drive makes them move (the RMS leg
            velocity over the six legs through the current model). The seal friction is
            what makes a servo-hydraulic rig non-linear, and it acts on leg velocity: a
            model identified with slower legs sees the friction as damping that the
            target's drive, with its legs sliding, does not meet, and over-damps the
            oil-column modes. ``"response"``: the rig's responses reach the targets' RMS
            (geometric mean over the channels); for a target whose small DOFs are much
            smaller than its dominant one, the independent excitation makes the small
            DOFs respond far above their targets and this rule then drives the legs far
            slower than the target does.
        floor: lowest amplitude used for shaping, relative to each channel's band mean
            (the target PSD is floored at ``floor**2`` times its band mean), so that no
            line is left to be identified from the rig's non-linear distortions alone.
        envelope_margin: excitation is scaled down until it uses at most this share of
            stroke, velocity and acceleration.
        phase_seed: seed of the multisine phases (or of the noise excitation); the
            backend's sensor-noise seed is the backend's own ``seed``.
    """

    kind: str = "multisine"
    period: int = 4096
    n_periods: int = 2
    n_realisations: int = 4
    settle: float = 1.0
    fade: float = 0.5
    duration: float = 60.0
    nperseg: int = 4096
    estimator: str = "H1"
    steps: int = 2
    level: float = 1.0
    floor: float = 0.2
    envelope_margin: float = 0.9
    phase_seed: int = 0
    level_rule: str = "velocity"

    def __post_init__(self) -> None:
        _check(self.kind in ("multisine", "noise"), f"identification kind {self.kind!r} is not 'multisine' or 'noise'")
        _check(self.period >= 64 and self.nperseg >= 64, "identification period and nperseg must be >= 64 samples")
        _check(self.n_periods >= 1 and self.n_realisations >= 1 and self.steps >= 1,
               "identification n_periods, n_realisations and steps must be >= 1")
        _check(self.settle >= 0 and self.fade >= 0 and self.duration > 0, "identification times must be >= 0")
        _check(self.estimator in ("H1", "Hv"), f"estimator {self.estimator!r} is not 'H1' or 'Hv'")
        _check(self.level > 0 and 0 <= self.floor < 1 and 0 < self.envelope_margin <= 1,
               "identification level > 0, 0 <= floor < 1, 0 < envelope_margin <= 1 required")
        _check(self.level_rule in ("velocity", "response"),
               f"identification level_rule {self.level_rule!r} is not 'velocity' or 'response'")


@dataclass(frozen=True, kw_only=True)
class ReplicationOptions:
    """Options of a replication (validated; keyword-only).

    Attributes:
        space: ``"sensor"`` (leg drives -> the rig's sensors, classic TWR) or ``"dof"``
            (platform poses through the exact inverse kinematics at every pose ->
            rigid-body accelerations, the default). Either way the rig is identified
            leg by leg (:meth:`Replication.identify`), so both iterate with the same
            FRF. Which converges where is measured in the README (The TWR engine's
            defaults).
        band: replication band, Hz; every indicator is computed in it.
        correction_band: the lines (Hz) corrected at full weight; default
            ``(band[0] / 3, band[1] + 1)``: a little wider than the band, because the
            span error, zero-padded into the record, spreads by about ``1 / T_span``.
        transition: widths (Hz) of the raised-cosine ramps to zero outside the
            correction band (smooth drives in time).
        gain: correction gain (eq. 7.1, 7.2): a scalar, one per response channel
            (iteration space), or a callable ``f (n,) -> (n,)`` or ``(n, n_resp)``
            (frequency-dependent). Below 1 it damps the over-correction a strongly
            non-linear rig provokes; 0.8 is a good compromise on the simulated hexapod.
        weighting: ``"rms"`` (errors divided by each target channel's RMS), None, or
            ``n_resp`` explicit weights.
        rcond, tikhonov: regularisation of the inverse (:func:`~shakerlab.twr.inverse.pseudo_inverse`).
        pad: rest (non-periodic) or cyclic lead-in/out (periodic) before and after the target, s.
        fade: taper of the drive at both ends of the played record, s.
        periodic: treat the target as one period of a periodic signal.
        resample: resample a target whose rate is not the rig's (else an error).
        model_update: ``"secant"`` (Broyden-type update from each iteration's change of
            drive and response), ``"reestimate"`` (local re-estimation from all
            iterations' drives and responses) or None.
        update_lines: half-width (lines of the record's DFT) of the neighbourhood the
            model update pools.
        update_regularisation: weight of the current model in the update, relative to
            the data (the mean ``|dD|^2`` of the pooled lines). 0.3 was better on two
            robustness families (final worst DOF over tolerance median 6.30 -> 5.90 and
            6.27 -> 5.74) but learnt a uniform 60 % model error on the linear plant in 12+
            plays instead of 7 (a model reused on a changed specimen), so 0.1 stays.
        update_limit: trust region of the secant update: at every line it changes the
            model by at most this fraction of the model's own (Frobenius) norm. Where
            the drive barely moved (the edges of the band, where the inverse is faded
            out) the secant condition divides the response's noise by a vanishing
            change of drive; unbounded, the model grew there to 1e25 on the simulated
            rig and its corrections near the band edge vanished.
        stop: stop criteria (tolerance on the true RMS ratio, patience, divergence).
        divergence_gain: factor on the gain after a diverging iteration.
        guard_bandwidth: width (Hz) of the bands the divergence guard compares. A
            diverging iteration usually blows up in one narrow band (a line the model
            misjudges near a lightly damped mode); when it does, the guard returns to
            the best drive and lowers the gain in the bands whose weighted error grew
            by more than the divergence factor only, and keeps the progress made
            elsewhere. 0 reverts the whole drive and lowers the gain everywhere.
        setpoint_shaping: order of the noise shaping with which every drive is rounded
            onto the backend's setpoint grid before it is played or written
            (:mod:`shakerlab.twr.setpoints`, :attr:`RigInterface.setpoint_step`: the
            simulated controllers' ``controller.setpoint_bits`` over the stroke, a CAN
            valve's position scale); 0 leaves the rounding to the controllers.
        identification: :class:`IdentificationOptions`.
        first_drive: ``"inverse"`` (eq. 7.1: the model's inverse times the target and
            the gain) or ``"twin"``: after identification the rig file's simulator is
            calibrated to the identification's records (:mod:`shakerlab.twr.twin`) and
            the first drive is the best of ``twin_plays`` offline iterations on it; a twin
            the fit could not bring to the rig falls back to the inverse.
        twin_plays: offline plays on the twin for the first drive (24: at 12 the seed-14
            family's offline iterations were still contracting, 0.8-0.9x per play; on the
            seed-16 family 24 gave a first play of median 0.20 instead of 0.22, p90 1.91
            instead of 2.40, and 15 of 28 cases within tolerance instead of 13).
        twin_corrections: offline plays on the twin for every later correction (0: the
            engine's own correction); each correction is then solved on the twin with the
            rig's last error added to the target (:func:`~shakerlab.twr.twin.twin_correction`).
        twin_gain: gain of the offline corrections on the twin (``twin_corrections``).
        twin_search: offline plays of each twin correction's band search, after its
            ``twin_corrections`` (0: none): one band of the error corrected at a time, at
            that band's own gain, within the twin's trust
            (:func:`~shakerlab.twr.twin.twin_correction`).
        twin_trust: the twin's starting trust, the share of the rig's worst DOF over its
            tolerance that the first twin correction may promise to remove (in (0, 0.9]:
            :data:`TWIN_TRUST_MAX`); later ones follow what the rig realised
            (:func:`~shakerlab.twr.twin.next_trust`).
        twin_records: identification records the twin's fit uses.
        psd_bands, fatigue, comfort, wohler_exponent: indicator options.
    """

    space: str = "dof"
    band: tuple[float, float] = DEFAULT_BAND
    correction_band: tuple[float, float] | None = None
    transition: tuple[float, float] = (0.05, 1.0)
    gain: Gain = 0.8
    weighting: str | Sequence[float] | None = "rms"
    rcond: float = 1e-3
    tikhonov: float = 0.0
    pad: float = 2.0
    fade: float = 0.5
    periodic: bool = False
    resample: bool = False
    model_update: str | None = "secant"
    update_lines: int = 12
    update_regularisation: float = 0.1
    update_limit: float = 0.5
    stop: StopCriteria = field(default_factory=StopCriteria)
    divergence_gain: float = 0.5
    guard_bandwidth: float = 1.0
    setpoint_shaping: int = 2
    identification: IdentificationOptions = field(default_factory=IdentificationOptions)
    first_drive: str = "inverse"
    twin_plays: int = 24
    twin_corrections: int = 0
    twin_gain: float = 0.15
    twin_search: int = 20
    twin_trust: float = 0.6
    twin_records: int = 2
    psd_bands: tuple[float, ...] | None = None
    fatigue: bool = True
    comfort: bool = True
    wohler_exponent: float = 5.0

    def __post_init__(self) -> None:
        _check(self.space in SPACES, f"space {self.space!r} is not one of {SPACES}")
        lo, hi = self.band
        _check(0 < lo < hi, f"band {self.band!r} must satisfy 0 < low < high Hz")
        clo, chi = self.corrected_band
        _check(0 < clo <= lo and chi >= hi, f"correction band {self.corrected_band!r} must contain "
               f"the band {self.band!r}")
        _check(self.transition[0] >= 0 and self.transition[1] >= 0 and self.transition[0] < clo,
               f"transition {self.transition!r} must be >= 0 and below {clo:g} Hz")
        if not callable(self.gain):
            g = np.asarray(self.gain, dtype=float)
            _check(bool(g.ndim <= 1 and np.all(np.isfinite(g)) and np.all(g > 0) and np.all(g <= 2)),
                   f"gain {self.gain!r} must be positive numbers up to 2")
        if isinstance(self.weighting, str):
            _check(self.weighting == "rms", f"weighting {self.weighting!r} is not 'rms', None or weights")
        elif self.weighting is not None:
            w = np.asarray(self.weighting, dtype=float)
            _check(bool(w.ndim == 1 and np.all(np.isfinite(w)) and np.all(w > 0)),
                   "weighting weights must be positive numbers")
        _check(self.rcond >= 0 and self.tikhonov >= 0, "rcond and tikhonov must be >= 0")
        _check(self.pad >= 0 and self.fade >= 0, "pad and fade must be >= 0 s")
        _check(self.periodic or self.pad >= self.fade, "pad must be at least fade for a non-periodic target")
        _check(self.model_update in (None, "secant", "reestimate"),
               f"model_update {self.model_update!r} is not 'secant', 'reestimate' or None")
        _check(self.update_lines >= 1 and self.update_regularisation >= 0,
               "update_lines >= 1 and update_regularisation >= 0 required")
        _check(bool(self.update_limit > 0), f"update_limit must be > 0, got {self.update_limit!r}")
        _check(0 < self.divergence_gain < 1, "divergence_gain must lie in (0, 1)")
        _check(self.guard_bandwidth >= 0, "guard_bandwidth must be >= 0 Hz")
        _check(self.wohler_exponent > 0, "wohler_exponent must be > 0")
        _check(self.first_drive in FIRST_DRIVES, f"first_drive {self.first_drive!r} is not one of {FIRST_DRIVES}")
        _check(self.twin_plays >= 1, f"twin_plays must be >= 1, got {self.twin_plays!r}")
        _check(self.twin_corrections >= 0, f"twin_corrections must be >= 0, got {self.twin_corrections!r}")
        _check(0 < self.twin_gain <= 2, f"twin_gain must lie in (0, 2], got {self.twin_gain!r}")
        _check(self.twin_search >= 0, f"twin_search must be >= 0, got {self.twin_search!r}")
        _check(0 < self.twin_trust <= TWIN_TRUST_MAX,
               f"twin_trust must lie in (0, {TWIN_TRUST_MAX:g}], got {self.twin_trust!r}")
        _check(self.twin_records >= 1, f"twin_records must be >= 1, got {self.twin_records!r}")
        _check(self.setpoint_shaping in range(MAX_ORDER + 1),
               f"setpoint_shaping {self.setpoint_shaping!r} must be an order 0..{MAX_ORDER}")

    @property
    def corrected_band(self) -> tuple[float, float]:
        """The correction band (Hz), with its default filled in."""
        if self.correction_band is not None:
            return (float(self.correction_band[0]), float(self.correction_band[1]))
        return (self.band[0] / 3.0, self.band[1] + 1.0)

    def to_dict(self) -> dict[str, Any]:
        """Plain form for run files (a callable gain is named, not serialised)."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in ("stop", "identification"):
                v = asdict(v)
            elif callable(v):
                v = f"callable {getattr(v, '__name__', type(v).__name__)}"
            elif isinstance(v, np.ndarray):
                v = v.tolist()
            elif isinstance(v, tuple):
                v = list(v)
            out[f.name] = v
        return out
