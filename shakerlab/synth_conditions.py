"""The operating conditions of thesis Table 3.1 and the synthesiser's calibrated levels.

:data:`CONDITIONS` describes the eighteen conditions measured at the base of the cab of
the New Holland CX820 combine harvester (Deprez 2009, Table 3.1) by their physical
settings: travel speed, threshing-drum and cleaning-fan speed, header engaged or not,
and the surface driven on. "Fully operational" means drum 850 rpm, fan 720 rpm, header
engaged; "transport" means separation and cleaning shut down and header dismantled.

:data:`CALIBRATION` holds, for the conditions with published comfort values, the
per-DOF path gains, patch contrasts and peaks of the physical source model in
:mod:`shakerlab.synth`. The conditions without published values borrow the gains of a
calibrated *parent* of the same kind (:attr:`Condition.parent`); their source levels,
line frequencies, shock rates and patch lengths follow from their own speed and drum
speed, so they are physically interpolated but **uncalibrated**.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Surface = Literal["none", "field", "unpaved", "paved"]


@dataclass(frozen=True)
class Condition:
    """One operating condition of thesis Table 3.1.

    Attributes:
        numeral: the Roman numeral of Table 3.1 (``"I"`` ... ``"XVIII"``).
        description: the table's wording.
        speed_kmh: travel speed, km/h (0 when stationary).
        drum_rpm: threshing-drum speed, rpm (0 when the separation section is off).
        fan_rpm: cleaning-fan speed, rpm (0 when off).
        header: True when the header (knife, auger) is engaged.
        surface: what the tyres roll on (``"none"`` when stationary).
        parent: the calibrated condition whose path gains this one uses (itself when
            calibrated).
    """

    numeral: str
    description: str
    speed_kmh: float
    drum_rpm: float
    fan_rpm: float
    header: bool
    surface: Surface
    parent: str

    @property
    def speed(self) -> float:
        """Travel speed, m/s."""
        return self.speed_kmh / 3.6

    @property
    def calibrated(self) -> bool:
        """True when this condition's comfort values were published (Table 3.2 / 7.2)."""
        return self.parent == self.numeral

    @property
    def separation_running(self) -> bool:
        """True when drum, fan, cleaning shoe and straw walkers run."""
        return self.drum_rpm > 0.0


def _stationary(numeral: str, drum: float, parent: str = "V") -> Condition:
    return Condition(numeral, f"Stationary, drum at {drum:g} rpm, fan at 720 rpm",
                     0.0, drum, 720.0, False, "none", parent)


def _field(numeral: str, speed: float, parent: str) -> Condition:
    return Condition(numeral, f"Driving on the field at {speed:g} km/h, fully operational",
                     speed, 850.0, 720.0, True, "field", parent)


def _road(numeral: str, speed: float, surface: Surface, parent: str) -> Condition:
    kind = "an unpaved" if surface == "unpaved" else "a paved"
    return Condition(numeral, f"Driving on {kind} road at {speed:g} km/h, transport",
                     speed, 0.0, 0.0, False, surface, parent)


#: thesis Table 3.1, by numeral
CONDITIONS: dict[str, Condition] = {
    c.numeral: c
    for c in (
        _stationary("I", 650.0),
        _stationary("II", 700.0),
        _stationary("III", 750.0),
        _stationary("IV", 800.0),
        _stationary("V", 850.0),
        _stationary("VI", 900.0),
        Condition("VII", "Stationary, fully operational", 0.0, 850.0, 720.0, True, "none", "VII"),
        _field("VIII", 2.0, "IX"),
        _field("IX", 4.0, "IX"),
        _field("X", 6.0, "X"),
        _field("XI", 8.0, "X"),
        _road("XII", 5.0, "unpaved", "XIV"),
        _road("XIII", 8.0, "unpaved", "XIV"),
        _road("XIV", 11.0, "unpaved", "XIV"),
        _road("XV", 15.0, "paved", "XVIII"),
        _road("XVI", 20.0, "paved", "XVIII"),
        _road("XVII", 25.0, "paved", "XVIII"),
        _road("XVIII", 28.0, "paved", "XVIII"),
    )
}


@dataclass(frozen=True)
class DofLevels:
    """Calibrated path gains of one DOF in one condition.

    The gains multiply the physical sources of :mod:`shakerlab.synth` (whose levels
    are set by speed and drum speed), so their units are (m/s^2 or rad/s^2) per unit
    source level.

    Attributes:
        principal: gain of the DOF's principal tonal source (e.g. the knife laterally).
        lines: gain of the other tonal sources (machine lines and lug lines).
        random: gain of the tyre modes (driven by the unevenness when moving, by the
            machine's forces when stationary).
        floor: gain of the broadband floor.
        shocks: gain of the shock train.
        line_contrast: how much the tonal sources at this DOF grow on the rough patches
            (0: steady, 1: present on the rough patches only).
        random_contrast: the same for the tyre modes.
        peak: the comfort-weighted peak of the record relative to its weighted RMS
            (the crest factor a several-minute recording reaches): the weighted record
            reaches it and stays within it (0: no limit).
    """

    principal: float
    lines: float
    random: float
    floor: float
    shocks: float
    line_contrast: float
    random_contrast: float
    peak: float = 0.0


# Calibrated by tools/calibrate_synth.py against thesis Table 3.2 (V, VII, X, XIV,
# XVIII: weighted RMS, 5-minute VDV and crest factor per DOF) and Table 7.2 (IX: the
# harvesting "in" column, RMS and VDV; crest chosen, see the tool), on five records (the
# sources on the 200 Hz generation grid): the default (81.92 s, seed 2009), three of
# 60 s (seeds 2010, 2012, 2013) and one of 300 s (seed 2011).
# Rows are the DOFs x y z roll pitch yaw.
# CALIBRATION-TABLE-START
# DofLevels(principal, lines, random, floor, shocks, line_contrast, random_contrast,
#           peak)
CALIBRATION: dict[str, tuple[DofLevels, ...]] = {
    "V": (
        DofLevels(0.0292253, 0.779695, 0.0245097, 0.0102665, 0.0116256, 0.01203, 0.00133537, 2.53898),
        DofLevels(0.0367832, 1.21022, 0.0404582, 0.00272843, 0.0731939, 0, 0, 3.61918),
        DofLevels(0.30812, 0.298913, 0.0176841, 0.0154726, 0.112899, 0.283586, 0.156265, 3.49467),
        DofLevels(1.42958, 0.0957993, 0.019855, 0.0200073, 0.0623035, 0.725383, 0, 2.5585),
        DofLevels(0.123471, 0.424341, 0.0860634, 0.387177, 0.421384, 0.00214418, 0.0568933, 4.10321),
        DofLevels(0.0756642, 1.03571, 0.102269, 0.404941, 0.34368, 0, 0.0313442, 4.25428),
    ),
    "VII": (
        DofLevels(0.0050094, 0.814247, 0.0452152, 0.00414721, 0.0128646, 0.0361382, 0.0202063, 2.69247),
        DofLevels(0.0113244, 0.500723, 0.156839, 0.00634876, 0.0965758, 0.0191908, 0.00692789, 3.00747),
        DofLevels(0.366044, 0.548334, 0.0544896, 0.0221766, 0.252467, 0.327622, 0.0571482, 4.02381),
        DofLevels(0.928034, 0.463662, 0.3835, 0.106678, 0.763343, 0.570629, 0.00475494, 3.48544),
        DofLevels(0.0417153, 1.69066, 0.614454, 0.0344684, 0.10675, 0.577171, 0.425623, 3.30049),
        DofLevels(1.85304, 5.61499, 2.20618, 0.623683, 0.249342, 1, 0.300339, 3.64706),
    ),
    "IX": (
        DofLevels(0.288579, 0.0205406, 0.0198606, 0.0592683, 0.204493, 0.0400947, 0.321878, 3.02899),
        DofLevels(0.602595, 0.0362284, 0.0118477, 0.00822013, 0.259096, 0, 0, 4.25823),
        DofLevels(1.05892, 0.388254, 0.0738955, 0.0776719, 1.33241, 6.71961e-06, 5.60199e-05, 3.09631),
        DofLevels(2.5033, 0.148857, 0.387059, 0.0662666, 1.46026, 0.192331, 0.0171496, 2.683),
        DofLevels(0.247034, 4.34138, 0.0584546, 0.157276, 1.18077, 2.38088e-06, 0.759383, 3.76274),
        DofLevels(3.68418, 1.49014, 0.112654, 0.0334497, 1.8053, 0.0236701, 0.542295, 3.63683),
    ),
    "X": (
        DofLevels(0.0069645, 0.0215209, 0.218295, 0.00741658, 0.0263033, 0, 0.196696, 3.04748),
        DofLevels(0.00777432, 0.0366952, 0.179248, 0.00724488, 0.226212, 0, 0, 4.26555),
        DofLevels(1.19238, 0.220293, 0.067852, 0.0702055, 0.300247, 0.25815, 0, 3.12741),
        DofLevels(5.01201, 0.670181, 0.0906463, 0.0907209, 0.316996, 0.607971, 1, 2.72702),
        DofLevels(0.315872, 0.0768335, 0.534282, 0.0322344, 1.44599, 0.646767, 0, 3.7872),
        DofLevels(0.0703938, 0.700677, 0.626453, 0.0106191, 0.20655, 0.723383, 0.00629262, 3.66694),
    ),
    "XIV": (
        DofLevels(0.278891, 0.0612038, 0.268447, 0.0535532, 0.0119964, 0.206174, 0.769457, 4.51195),
        DofLevels(6.03842, 0.521904, 0.509745, 0.189515, 0.738624, 0.73803, 1, 6.25777),
        DofLevels(1.70827, 1.35995, 0.0381002, 0.16792, 0.492345, 0.137195, 0, 5.16473),
        DofLevels(0.139565, 5.59098, 0.073306, 0.0193915, 0.928864, 0.605145, 0.982702, 7.61408),
        DofLevels(2.39708, 7.37312, 0.0626399, 0.0100917, 0.626384, 0.032976, 0.0687338, 6.2505),
        DofLevels(0.200047, 12.2497, 0.0234785, 0.249694, 0.503541, 0, 0.00259457, 4.19594),
    ),
    "XVIII": (
        DofLevels(0.0227056, 0.0234559, 0.134789, 0.00448049, 0.00673653, 0, 0.00569037, 3.14723),
        DofLevels(0.132538, 0.136917, 0.242552, 0.00979022, 0.0147646, 0, 0.432786, 3.57857),
        DofLevels(0.079515, 0.102679, 0.0372458, 0.949849, 0.323506, 0, 0, 5.68592),
        DofLevels(0.0978631, 0.1251, 0.333846, 0.0184194, 0.0278775, 0.0012135, 0.42393, 4.17189),
        DofLevels(0.0304771, 0.0369303, 0.191732, 0.0105299, 0.0157931, 0.999994, 0.346656, 4.48904),
        DofLevels(0.0677167, 0.0699543, 0.282588, 0.00499957, 0.0517261, 0.00670256, 0.503053, 3.61857),
    ),
}
# CALIBRATION-TABLE-END
