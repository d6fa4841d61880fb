"""Time Waveform Replication: MIMO identification, SVD inverse, drive iteration, indicators.

Modules: :mod:`~shakerlab.twr.frf` (the FRF object), :mod:`~shakerlab.twr.excitation`
(identification signals), :mod:`~shakerlab.twr.estimate` (H1, Hv, multisine estimator,
coherences), :mod:`~shakerlab.twr.inverse` (regularised pseudo-inverse),
:mod:`~shakerlab.twr.space` (sensor / DOF coordinates), :mod:`~shakerlab.twr.iteration`
(the engine: :class:`Replication`, the loop of plays) with its :mod:`~shakerlab.twr.options`,
its :mod:`~shakerlab.twr.records` (what it returns), its update maths
(:mod:`~shakerlab.twr.update`) and its :mod:`~shakerlab.twr.identification`;
:mod:`~shakerlab.twr.replicate` (the one identify -> iterate -> verify loop and the one
definition of converged), :mod:`~shakerlab.twr.indicators` (thesis eq. 7.3-7.4 and more),
:mod:`~shakerlab.twr.twin` (the rig file's simulator calibrated to the identification's
records, and the first drive iterated on it), :mod:`~shakerlab.twr.bench` (performance and
headline benchmark).
"""

from shakerlab.twr.frf import FRF
from shakerlab.twr.indicators import Indicators, StopCriteria, compute_indicators, indicators
from shakerlab.twr.iteration import (
    Identification,
    IdentificationOptions,
    IterationResult,
    Replication,
    ReplicationOptions,
    Verification,
    correct_drive,
    correction,
    secant_update,
)

__all__ = [
    "FRF",
    "Identification",
    "IdentificationOptions",
    "Indicators",
    "IterationResult",
    "Replication",
    "ReplicationOptions",
    "StopCriteria",
    "Verification",
    "compute_indicators",
    "correct_drive",
    "correction",
    "indicators",
    "secant_update",
]
