"""The shared identification's target: one record whose level covers a group of targets.

RPC practice identifies the rig once per specimen set-up and replicates every road event
of the programme with that FRF. The TWR engine designs its identification excitation
from a target: the drives get the spectral shape the target needs through the current
model and are scaled so that the rig responds at the target's RMS (the thesis'
operating-level rule, :meth:`shakerlab.twr.iteration.Replication.identify`). For a group
of targets (one rig, one payload) the excitation is designed from an *envelope target*:

* its in-band RMS per DOF is the group's RMS envelope, ``max_k rms_k(dof)`` over the
  group's targets (each band-limited to the replication band), so the identification
  runs at the level of the most severe target in every DOF;
* its spectral shape per DOF is the envelope of the targets' power spectral densities,
  ``max_k PSD_k(f, dof)``, so every line that any target excites is excited;
* it is Gaussian noise, independent between DOFs (the identification drives the legs
  independently anyway), of :data:`ENVELOPE_SECONDS`, seeded.

A :class:`TargetSurvey` is what the envelope needs of one target (a few kB per target
instead of the record), so that the targets are read and checked in parallel on the
workers and only their surveys travel to the identification task.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from shakerlab.errors import ShakerlabError

if TYPE_CHECKING:
    from shakerlab.rig import Rig
    from shakerlab.signals import TimeHistory
    from shakerlab.twr.iteration import Replication

FloatArray = NDArray[np.float64]

#: Welch segment of the surveys' PSDs, samples (the identification multisine's period)
SURVEY_SEGMENT = 4096
#: length of the envelope target, s (2^15 samples at 800 Hz: 15 Welch segments of 4096)
ENVELOPE_SECONDS = 40.96
#: units of the DOF channels x y z roll pitch yaw
DOF_UNITS = ("m/s^2",) * 3 + ("rad/s^2",) * 3


@dataclass(frozen=True)
class TargetSurvey:
    """Level and spectrum of one target per DOF, band-limited to the replication band.

    Attributes:
        sample_rate: Hz.
        frequencies: ``(n_f,)`` Hz, the grid of a :data:`SURVEY_SEGMENT`-sample Welch estimate.
        psd: ``(n_f, 6)`` one-sided PSD per DOF, (m/s^2)^2/Hz and (rad/s^2)^2/Hz.
        rms: ``(6,)`` in-band RMS per DOF, m/s^2 and rad/s^2.
    """

    sample_rate: float
    frequencies: FloatArray
    psd: FloatArray
    rms: FloatArray


def dof_accelerations(rig: Rig, target: TimeHistory) -> FloatArray:
    """A target's accelerations in the DOF channels ``x y z roll pitch yaw``, ``(n, 6)``;
    a target in the rig's sensor channels goes through the sensor transform."""
    from shakerlab.kinematics import DOF_NAMES
    from shakerlab.sensors import dof_from_sensors

    if set(DOF_NAMES) <= set(target.names):
        return np.column_stack([target.column(n) for n in DOF_NAMES])
    dof = dof_from_sensors(rig, target)
    return np.column_stack([dof.column(n) for n in DOF_NAMES])


def survey(rep: Replication) -> TargetSurvey:
    """The survey of a validated replication's target (:func:`shakerlab.workflow.validate`)."""
    from scipy.signal import welch

    from shakerlab.twr.indicators import band_limit

    fs = float(rep.rig.sample_rate)
    band = rep.options.band
    x = band_limit(dof_accelerations(rep.rig, rep.target), fs, band)
    grid = np.asarray(np.fft.rfftfreq(SURVEY_SEGMENT, 1.0 / fs), dtype=np.float64)
    f, p = welch(x, fs=fs, nperseg=min(SURVEY_SEGMENT, x.shape[0]), axis=0)
    psd = np.column_stack([np.interp(grid, f, p[:, j]) for j in range(6)])
    return TargetSurvey(fs, grid, psd, np.sqrt(np.mean(x**2, axis=0)))


def envelope_target(surveys: Sequence[TargetSurvey], *, band: tuple[float, float],
                    seconds: float = ENVELOPE_SECONDS, seed: int = 0) -> TimeHistory:
    """The envelope target of a group (module docstring), DOF channels.

    Raises:
        ShakerlabError: no surveys, or surveys at different sample rates.
    """
    from shakerlab.kinematics import DOF_NAMES
    from shakerlab.signals import Channel, TimeHistory
    from shakerlab.twr.excitation import band_limited_noise
    from shakerlab.twr.indicators import band_limit

    if not surveys:
        raise ShakerlabError("an envelope target needs at least one target")
    fs = surveys[0].sample_rate
    if any(s.sample_rate != fs for s in surveys):
        raise ShakerlabError("the targets of one identification group must share a sample rate")
    grid = surveys[0].frequencies
    psd = np.max(np.stack([s.psd for s in surveys]), axis=0)
    rms = np.max(np.stack([s.rms for s in surveys]), axis=0)
    asd = np.sqrt(psd)

    def density(f: FloatArray) -> FloatArray:
        return np.column_stack([np.interp(f, grid, asd[:, j]) for j in range(6)])

    n = int(round(seconds * fs))
    x = band_limited_noise(n, 6, sample_rate=fs, band=band, density=density, seed=seed)
    got = np.sqrt(np.mean(band_limit(x, fs, band) ** 2, axis=0))
    x *= rms / np.maximum(got, np.finfo(float).tiny)
    channels = [Channel(name, unit, "group RMS envelope")
                for name, unit in zip(DOF_NAMES, DOF_UNITS, strict=True)]
    return TimeHistory(x, fs, channels, metadata={"envelope_of": str(len(surveys))})
