"""The accelerometer chain of the simulated rig: noise, anti-alias filter, ADC.

The thesis measured with Kistler K-Beam 8305A capacitive accelerometers (ch. 3.2.1),
which sense down to DC, so every reading includes the gravity component along the
sensing axis. The chain per channel, run at the integration rate:

1. specific force along the sensing axis (m/s^2, from the model);
2. plus white noise of one-sided density ``rig.sensors.noise_density`` (g/sqrt(Hz)),
   floored at :data:`MIN_NOISE_DENSITY`;
3. a Butterworth anti-alias low-pass of order :data:`ANTI_ALIAS_ORDER` at
   ``rig.sensors.anti_alias_frequency`` (bilinear transform at the integration rate);
4. sampled at the I/O rate by an ADC of ``rig.sensors.adc_bits`` over +- ``rig.sensors.range``
   (two's complement counts, clipped at full scale).

Noise density: the value used is the rig file's ``sensors.noise_density`` (2e-5 g/sqrt(Hz),
i.e. 20 ug/sqrt(Hz), marked *assumed* there). A K-Beam 8305A datasheet figure could not
be found with the tools available, so the density is an assumption typical of +-2 g
capacitive MEMS accelerometers of that generation; the issue's floor of 10 ug/sqrt(Hz)
is enforced here (:data:`MIN_NOISE_DENSITY`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from shakerlab.units import STANDARD_GRAVITY

if TYPE_CHECKING:
    from shakerlab.rig import Rig

#: g/sqrt(Hz): the quietest accelerometer noise the simulator accepts
MIN_NOISE_DENSITY = 10e-6
#: order of the anti-alias Butterworth low-pass (assumed; a typical DAQ front end)
ANTI_ALIAS_ORDER = 4
#: where the noise density comes from (reported by the benchmark / docs)
NOISE_SOURCE = ("rig file sensors.noise_density (assumed; no K-Beam 8305A datasheet value found), "
                f"floored at {MIN_NOISE_DENSITY * 1e6:g} ug/sqrt(Hz)")


@dataclass(frozen=True)
class SensorChain:
    """Numbers of the accelerometer chain.

    Attributes:
        noise_density: g/sqrt(Hz), one-sided, as simulated.
        noise_sigma: m/s^2, standard deviation of the white noise per integration step.
        sos: ``(n_sections, 6)`` anti-alias filter at the integration rate.
        adc_lsb: m/s^2 per count.
        adc_max_count: counts at positive full scale + 1 (2^(bits-1)).
        unit_scale: ``(n,)`` output unit per m/s^2 for each channel.
    """

    noise_density: float
    noise_sigma: float
    sos: NDArray[np.float64]
    adc_lsb: float
    adc_max_count: float
    unit_scale: NDArray[np.float64]

    def initial_state(self, readings: NDArray[np.float64]) -> NDArray[np.float64]:
        """Filter state ``(n, n_sections, 2)`` at rest with constant input ``readings`` (n,)."""
        zi = signal.sosfilt_zi(self.sos)
        return np.ascontiguousarray(zi[None, :, :] * np.asarray(readings, dtype=float)[:, None, None])


def sensor_chain(rig: Rig, integration_rate: float, units: Sequence[str]) -> SensorChain:
    """The chain for ``rig`` at ``integration_rate`` Hz; ``units`` per channel ('m/s^2' or 'g')."""
    s = rig.sensors
    density = max(float(s.noise_density), MIN_NOISE_DENSITY)
    sigma = density * STANDARD_GRAVITY * math.sqrt(integration_rate / 2.0)
    fc = min(s.anti_alias_frequency, 0.45 * integration_rate)
    sos = signal.butter(ANTI_ALIAS_ORDER, fc, btype="low", fs=integration_rate, output="sos")
    # the loop's sections are normalised with a0 = 1 (scipy's convention)
    lsb = 2.0 * s.range / 2.0**s.adc_bits
    scale = np.array([1.0 / STANDARD_GRAVITY if u == "g" else 1.0 for u in units])
    return SensorChain(density, sigma, np.ascontiguousarray(sos, dtype=float), lsb,
                       float(2 ** (s.adc_bits - 1)), scale)
