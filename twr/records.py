"""What the engine returns: the identification (:class:`Identification`, with the
measurement floor :class:`NoiseFloor`), one play of the iteration
(:class:`IterationResult`) and the verification play (:class:`Verification`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from shakerlab.twr.frf import FRF
from shakerlab.twr.indicators import Indicators

if TYPE_CHECKING:

    from shakerlab.signals import TimeHistory

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]


# --------------------------------------------------------------------------- results
@dataclass(frozen=True)
class NoiseFloor:
    """What one play of a drive does not repeat: the noise RMS of each channel in the band.

    Measured in the identification: its multisine periods are the same drive played
    again and again, so the scatter between the periods of one experiment is the noise
    (sensors, and whatever of the rig does not repeat), without the non-linear
    distortion, which repeats with the drive. A channel's *floor* is this RMS over the
    target's RMS in the band: the true RMS error ratio that two plays of one drive
    differ by, per play; no engine can get a channel closer to its target.

    Attributes:
        sensor: ``(n_sensors,)`` noise RMS of the rig's sensor channels (their units).
        dof: ``(6,)`` noise RMS of the DOF accelerations (m/s^2, rad/s^2).
        band: the band, Hz.
    """

    sensor: tuple[float, ...]
    dof: tuple[float, ...]
    band: tuple[float, float]

    def of(self, names: Sequence[str], kind: str) -> FloatArray:
        """Noise RMS of channels ``names`` of ``kind`` (``"sensor"`` or ``"dof"``), rig order known."""
        values = self.sensor if kind == "sensor" else self.dof
        return np.asarray(values, dtype=float)

    def to_dict(self) -> dict[str, Any]:
        return {"sensor_rms": list(self.sensor), "dof_rms": list(self.dof), "band_hz": list(self.band)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> NoiseFloor:
        return cls(tuple(float(v) for v in data["sensor_rms"]), tuple(float(v) for v in data["dof_rms"]),
                   (float(data["band_hz"][0]), float(data["band_hz"][1])))


@dataclass(frozen=True)
class Identification:
    """Outcome of :meth:`Replication.identify`.

    Attributes:
        frf: the final FRF as identified, legs -> the rig's sensors, with its coherences
            and variances (in any iteration space; :attr:`Replication.model` holds it in
            the iteration coordinates).
        steps: the FRF of every identification step.
        relative_change: band-total relative change of each step against the previous
            (the first is against the nominal model).
        level: excitation scale of each step relative to the target-level design (< 1
            where the envelope forced it down).
        drives, responses: the played records of the last step (legs, sensors).
        play_time, compute_time: wall time, s.
        played_duration: total played time of all steps, s.
        noise: the noise of one play, measured in the last step (None for noise excitation).
    """

    frf: FRF
    steps: tuple[FRF, ...]
    relative_change: tuple[float, ...]
    level: tuple[float, ...]
    drives: tuple[TimeHistory, ...]
    responses: tuple[TimeHistory, ...]
    play_time: float
    compute_time: float
    played_duration: float
    noise: NoiseFloor | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "noise": self.noise.to_dict() if self.noise is not None else None,
            "steps": len(self.steps), "relative_change": list(self.relative_change),
            "level": list(self.level), "play_time_s": self.play_time,
            "compute_time_s": self.compute_time, "played_duration_s": self.played_duration,
            "frf": {"lines": self.frf.n_freq, "inputs": list(self.frf.input_names),
                    "outputs": list(self.frf.output_names), **self.frf.metadata},
        }


def worst_model_error(errors: Mapping[str, float] | None) -> tuple[str, float] | None:
    """The channel with the largest model error and its value (:attr:`IterationResult.model_error`,
    or the same dict as a run file's iteration summary holds it); None for none."""
    if not errors:
        return None
    name = max(errors, key=errors.__getitem__)
    return name, float(errors[name])


@dataclass(frozen=True)
class IterationResult:
    """One iteration: the drive played, the response measured and its indicators.

    Attributes:
        iteration: 1-based count of plays after identification.
        drive: leg extensions as played (the whole record), m.
        drive_space: the same drive in iteration coordinates (poses in DOF space).
        response: the rig's sensors as measured (whole record).
        indicators: on the target span, in the target's channels.
        gain_scale: factor the divergence guard applied to the gain for this drive.
        best: True when this is the best iteration so far (lowest overall error).
        status: the stop reason when this is the last iteration, else None.
        correction_time, play_time, indicator_time: wall time, s: computing this drive
            (correction, kinematics, setpoint grid, envelope), playing it, and its
            indicators.
        update_time: wall time, s, of learning from this play (model error, model update,
            the model's inverse); with ``correction_time`` of the next play, the engine's
            computation per play.
        model_error: per response channel of the iteration space, the part of the
            response's change since the previous play that the model did not predict
            (:attr:`Replication.model_error`); None for the first play.
    """

    iteration: int
    drive: TimeHistory
    drive_space: TimeHistory
    response: TimeHistory
    indicators: Indicators
    gain_scale: float
    best: bool
    status: str | None
    correction_time: float
    play_time: float
    indicator_time: float
    model_error: dict[str, float] | None = None
    update_time: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {"iteration": self.iteration, "gain_scale": self.gain_scale, "best": self.best,
                "status": self.status, "correction_time_s": self.correction_time,
                "play_time_s": self.play_time, "indicator_time_s": self.indicator_time,
                "update_time_s": self.update_time, "model_error": self.model_error, "indicators": self.indicators.to_dict()}


@dataclass(frozen=True)
class Verification:
    """A repeat play of the best drive, with its indicators (not counted as an iteration)."""

    drive: TimeHistory
    response: TimeHistory
    indicators: Indicators
    best_iteration: int
    play_time: float

    def to_dict(self) -> dict[str, Any]:
        return {"best_iteration": self.best_iteration, "play_time_s": self.play_time,
                "indicators": self.indicators.to_dict()}
