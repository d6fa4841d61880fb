"""The thesis' published suspension-evaluation numbers (Deprez 2009), as printed.

These are the reference values the evaluation prints beside its own results; nothing in
shakerlab is fitted to them except where a docstring says so.

* :data:`TABLE_3_2` - comfort values at the **base** of the cab (in-situ, conditions V,
  VII, X, XIV, XVIII), weighted r.m.s. (m/s^2, rad/s^2) and 5-minute VDV.
* :data:`TABLE_3_3` - the same on the **cab floor** above the original rubber mounts
  (conditions X, XIV, XVIII).
* :data:`TABLE_5_2` - the **linear six-DOF model** of the air-spring cab (ch. 5.3)
  driven by the in-situ base signals: harvesting (condition X, 6 km/h), transport on
  an unpaved (XIV) and a paved road (XVIII); ``in`` and ``out`` columns.
* :data:`TABLE_7_2` - the **prototype on the shaker** (ch. 7.2): base (platform)
  replicated by TWR and cab output; harvesting (IX, 4 km/h), XIV and XVIII.
* :data:`AIR_SPRING_PEAKS` - ch. 5.3: vertical transmissibility peak (Hz, gain) of the
  1M1A-1 cab mount with a 0.6 l and a 2 l auxiliary volume.

Rows are ``x y z sum roll pitch yaw`` (``sum``: eq. 2.5 for r.m.s., eq. 3.2 for VDV).
A few printed values are inconsistent with their neighbours (Table 5.2 pitch VDV "in"
of harvesting reads 2.4105 where Table 3.2 has 2.1405 for the same signal; Table 3.3's
sum r.m.s. rows are computed without eq. 2.5's factors 1.4 on x and y): they are kept
as printed.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

from shakerlab.evaluation.results import ROWS, DofRow

__all__ = [
    "AIR_SPRING_PEAKS",
    "ROWS",
    "TABLE_3_2",
    "TABLE_3_3",
    "TABLE_5_2",
    "TABLE_7_2",
    "TABLE_7_2_CONDITIONS",
]

#: how the thesis labels the rows
ROW_LABELS: Mapping[str, str] = MappingProxyType({
    "x": "X-axis", "y": "Y-axis", "z": "Z-axis", "sum": "\u2211",
    "roll": "roll", "pitch": "pitch", "yaw": "yaw",
})


def _table(rows: Mapping[str, tuple[float, float, float, float]]) -> Mapping[str, DofRow]:
    assert tuple(rows) == ROWS
    return MappingProxyType({k: DofRow(k, *v) for k, v in rows.items()})


def _single(rms: tuple[float, ...], vdv: tuple[float, ...]) -> Mapping[str, tuple[float, float]]:
    return MappingProxyType({k: (r, v) for k, r, v in zip(ROWS, rms, vdv, strict=True)})


#: Table 3.2, cab base in situ: condition -> row -> (rms, vdv 5 min)
TABLE_3_2: Mapping[str, Mapping[str, tuple[float, float]]] = MappingProxyType({
    "V": _single((0.0662, 0.0486, 0.2722, 0.2955, 0.2797, 0.1105, 0.0780),
                 (0.3285, 0.2606, 1.4321, 1.4335, 1.6133, 0.6243, 0.4414)),
    "VII": _single((0.0737, 0.1135, 0.3501, 0.3981, 0.3558, 0.5411, 0.5551),
                   (0.3789, 0.5985, 1.9135, 1.9187, 1.9317, 3.0438, 3.0626)),
    "X": _single((0.1007, 0.1025, 1.0078, 1.0277, 0.9810, 0.3955, 0.1150),
                 (0.5421, 0.5670, 5.1673, 5.1677, 5.3093, 2.1405, 0.6273)),
    "XIV": _single((0.1661, 0.4583, 0.6759, 0.9605, 0.2172, 0.1893, 0.1224),
                   (1.0899, 3.2427, 3.7664, 4.2069, 1.6786, 1.1674, 0.8092)),
    "XVIII": _single((0.1335, 0.2800, 1.2081, 1.2838, 0.4270, 0.2787, 0.1126),
                     (0.6952, 1.5729, 6.9687, 6.9734, 2.3826, 1.5695, 0.6331)),
})

#: Table 3.3, cab floor above the original rubber mounts: condition -> row -> (rms, vdv 5 min)
TABLE_3_3: Mapping[str, Mapping[str, tuple[float, float]]] = MappingProxyType({
    "X": _single((0.1073, 0.1002, 1.4186, 1.4262, 0.9499, 0.3472, 0.1524),
                 (0.5773, 0.5534, 7.1820, 7.1821, 5.1298, 1.8879, 0.8313)),
    "XIV": _single((0.2473, 0.6039, 0.9779, 1.1756, 0.3016, 0.2247, 0.1441),
                   (1.6023, 4.2823, 5.4481, 5.9147, 2.3301, 1.3883, 0.9529)),
    "XVIII": _single((0.2026, 0.4750, 1.8706, 1.9406, 0.7623, 0.4417, 0.1358),
                     (1.0548, 2.6678, 10.7938, 10.8041, 4.2527, 2.4878, 0.7636)),
})

#: Table 5.2, linear model of the air-spring cab: condition -> row -> in/out
TABLE_5_2: Mapping[str, Mapping[str, DofRow]] = MappingProxyType({
    "X": _table({
        "x": (0.1007, 0.0743, 0.5421, 0.3890),
        "y": (0.1025, 0.0703, 0.5670, 0.3695),
        "z": (1.0078, 0.1074, 5.1673, 0.5206),
        "sum": (1.0277, 0.1790, 5.1677, 0.5823),
        "roll": (0.9810, 0.7346, 5.3093, 3.9850),
        "pitch": (0.3955, 0.1927, 2.4105, 1.0146),
        "yaw": (0.1150, 0.0367, 0.6373, 0.1892),
    }),
    "XIV": _table({
        "x": (0.1661, 0.0563, 1.0899, 0.3801),
        "y": (0.4583, 0.1734, 3.2427, 1.2200),
        "z": (0.6759, 0.0916, 3.7664, 0.5113),
        "sum": (0.9605, 0.2712, 4.2069, 1.2321),
        "roll": (0.2172, 0.1469, 1.6786, 1.1416),
        "pitch": (0.1893, 0.1837, 1.1674, 1.0189),
        "yaw": (0.1224, 0.0573, 0.8092, 0.3922),
    }),
    "XVIII": _table({
        "x": (0.1335, 0.0446, 0.6952, 0.2173),
        "y": (0.2800, 0.1054, 1.5729, 0.5651),
        "z": (1.2081, 0.2121, 6.9687, 1.8227),
        "sum": (1.2838, 0.2658, 6.9734, 1.8270),
        "roll": (0.4270, 0.2735, 2.3826, 1.5499),
        "pitch": (0.2787, 0.1863, 1.5695, 1.0185),
        "yaw": (0.1126, 0.0422, 0.6331, 0.2203),
    }),
})

#: Table 7.2, prototype cab suspension on the shaker: condition -> row -> in/out
TABLE_7_2: Mapping[str, Mapping[str, DofRow]] = MappingProxyType({
    "IX": _table({
        "x": (0.0869, 0.1040, 0.4228, 0.4540),
        "y": (0.0930, 0.0895, 0.4490, 0.4395),
        "z": (0.9106, 0.2172, 4.6173, 1.0685),
        "sum": (0.9279, 0.2900, 4.6175, 1.0845),
        "roll": (0.5277, 0.1818, 2.6314, 0.8880),
        "pitch": (0.2630, 0.1674, 1.3457, 0.7911),
        "yaw": (0.2931, 0.2073, 1.4170, 1.0089),
    }),
    "XIV": _table({
        "x": (0.3339, 0.1939, 1.6629, 0.9816),
        "y": (0.4872, 0.2786, 2.4888, 1.3968),
        "z": (0.9502, 0.7647, 4.7810, 3.9029),
        "sum": (1.2596, 0.9003, 4.8830, 3.9227),
        "roll": (2.5269, 1.4455, 13.4873, 7.5711),
        "pitch": (1.2244, 1.0540, 6.1086, 5.2943),
        "yaw": (1.3330, 0.7155, 6.5541, 3.9043),
    }),
    "XVIII": _table({
        "x": (0.3467, 0.1899, 1.7203, 0.9107),
        "y": (0.3819, 0.1488, 1.8740, 0.7169),
        "z": (1.0781, 0.8813, 5.1445, 3.5859),
        "sum": (1.2956, 0.9438, 5.1828, 3.5921),
        "roll": (2.5854, 1.5342, 12.3426, 7.0928),
        "pitch": (1.4642, 1.2063, 6.8184, 5.5655),
        "yaw": (1.2317, 0.6273, 6.0794, 3.0504),
    }),
})

#: the conditions of Table 7.2 and how the thesis heads them
TABLE_7_2_CONDITIONS: Mapping[str, str] = MappingProxyType({
    "IX": "harvesting", "XIV": "transport unpaved road", "XVIII": "transport paved road",
})

#: Table 5.2 heads its harvesting block with condition X (6 km/h, the Table 3.2 signal);
#: the thesis' Table 7.2 harvesting block is condition IX (4 km/h). This maps a Table 7.2
#: condition to the Table 5.2 block of the same kind of operation.
TABLE_5_2_FOR: Mapping[str, str] = MappingProxyType({"IX": "X", "XIV": "XIV", "XVIII": "XVIII"})

#: ch. 5.3: auxiliary volume (l) -> (vertical transmissibility peak frequency Hz, peak gain)
#: of the cab on four 1M1A-1 air springs (k_S = 86 kN/m; 0.6 l: k_SA = 27 kN/m, D = 0.11 s)
AIR_SPRING_PEAKS: Mapping[str, tuple[float, float]] = MappingProxyType({
    "0.6 l": (2.33, 1.8),
    "2 l": (1.93, 1.4),
})
