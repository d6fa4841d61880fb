"""Table 7.2 rows: weighted r.m.s. and 5-minute VDV at input and output, attenuation, Directive."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shakerlab.comfort import EIGHT_HOURS, combined_rms, combined_vdv
from shakerlab.errors import SignalError
from shakerlab.evaluation.results import DofRow, compare_comfort
from shakerlab.evaluation.thesis import TABLE_3_2, TABLE_3_3, TABLE_5_2, TABLE_7_2
from shakerlab.signals import Channel, TimeHistory

DOFS = ("x", "y", "z", "roll", "pitch", "yaw")
UNITS = ("m/s^2",) * 3 + ("rad/s^2",) * 3


def _record(data: np.ndarray, fs: float = 200.0) -> TimeHistory:
    return TimeHistory(data, fs, [Channel(d, u) for d, u in zip(DOFS, UNITS, strict=True)])


@pytest.fixture(scope="module")
def pair() -> tuple[TimeHistory, TimeHistory]:
    rng = np.random.default_rng(7)
    x = rng.standard_normal((200 * 120, 6)) * np.array([0.1, 0.1, 1.0, 0.5, 0.3, 0.1])
    return _record(x), _record(0.5 * x)


def test_halving_the_signal_attenuates_by_half(pair) -> None:  # type: ignore[no-untyped-def]
    # the weightings are linear; r.m.s. and VDV are homogeneous of degree one
    c = compare_comfort(*pair)
    assert [r.dof for r in c.rows] == ["x", "y", "z", "sum", "roll", "pitch", "yaw"]
    for r in c.rows:
        assert r.rms_attenuation == pytest.approx(0.5, abs=1e-12)
        assert r.vdv_attenuation == pytest.approx(0.5, abs=1e-12)


def test_sum_rows_follow_eq_2_5_and_3_2(pair) -> None:  # type: ignore[no-untyped-def]
    c = compare_comfort(*pair)
    x, y, z, s = (c.row(d) for d in ("x", "y", "z", "sum"))
    assert s.rms_in == pytest.approx(math.sqrt((1.4 * x.rms_in) ** 2 + (1.4 * y.rms_in) ** 2 + z.rms_in**2))
    assert s.vdv_out == pytest.approx((x.vdv_out**4 + y.vdv_out**4 + z.vdv_out**4) ** 0.25)


def test_vdv_is_the_five_minute_equivalent(pair) -> None:  # type: ignore[no-untyped-def]
    from shakerlab.comfort import vdv, weight

    inp, _ = pair
    c = compare_comfort(*pair)
    raw = vdv(weight(inp.column("z"), inp.sample_rate, "Wk"), inp.sample_rate)
    assert c.row("z").vdv_in == pytest.approx(raw * (300.0 / inp.duration) ** 0.25)


def test_directive_verdict_and_times(pair) -> None:  # type: ignore[no-untyped-def]
    c = compare_comfort(*pair)
    d = c.directive("in")
    z = c.exposure_in["z"]
    # the vertical axis dominates; A(8) of the input exceeds 0.5 m/s^2 but not 1.15
    assert d["action_rms"]["axis"] == "z"
    assert d["action_rms"]["met"] is (z.a8 <= 0.5)
    assert d["action_rms"]["time"] == pytest.approx(EIGHT_HOURS * (0.5 / z.rms) ** 2)
    assert d["limit_vdv"]["time"] == pytest.approx(c.duration * (21.0 / z.vdv) ** 4)
    out = c.to_dict()
    assert set(out["dofs"]["z"]) >= {"rms_in", "rms_out", "vdv_in", "vdv_out"}


def test_mismatched_records_are_refused(pair) -> None:  # type: ignore[no-untyped-def]
    inp, out = pair
    with pytest.raises(SignalError):
        compare_comfort(inp, out[0:1000])
    with pytest.raises(SignalError):
        compare_comfort(inp, out.select(["x", "y", "z"]))


def test_combined_values_give_the_thesis_sum_rows() -> None:
    # shakerlab.comfort's eq. 3.2 (VDV) and eq. 2.5 (r.m.s., k = 1.4, 1.4, 1) on the
    # thesis' printed per-axis values give its printed "sum" rows (4-digit rounding);
    # a wrong exponent or axis factor misses them by far more than the rounding
    rows_checked = 0
    for table in (TABLE_7_2, TABLE_5_2):
        for rows in table.values():
            x, y, z, s = (rows[d] for d in ("x", "y", "z", "sum"))
            assert isinstance(s, DofRow) and s.dof == "sum"
            for side in ("in", "out"):
                vx, vy, vz, vs = (getattr(r, f"vdv_{side}") for r in (x, y, z, s))
                assert float(combined_vdv(vx, vy, vz)) == pytest.approx(vs, rel=2e-3)
                rx, ry, rz, rs = (getattr(r, f"rms_{side}") for r in (x, y, z, s))
                assert float(combined_rms(rx, ry, rz)) == pytest.approx(rs, rel=2e-3)
                rows_checked += 1
    # Tables 3.2 (cab base) and 3.3 (cab floor, rubber mounts); Table 3.3's r.m.s. sums
    # are printed without eq. 2.5's 1.4 factors on x and y (they fit k = 1, 1, 1 only)
    for table, k in ((TABLE_3_2, (1.4, 1.4, 1.0)), (TABLE_3_3, (1.0, 1.0, 1.0))):
        for rows in table.values():
            (rx, vx), (ry, vy), (rz, vz), (rs, vs) = (rows[d] for d in ("x", "y", "z", "sum"))
            assert float(combined_vdv(vx, vy, vz)) == pytest.approx(vs, rel=2e-3)
            assert float(combined_rms(rx, ry, rz, k)) == pytest.approx(rs, rel=2e-3)
            rows_checked += 1
    assert float(combined_rms(0.1073, 0.1002, 1.4186)) == pytest.approx(1.4334, abs=1e-4)  # 3.3 X, eq. 2.5
    assert rows_checked == 2 * (len(TABLE_7_2) + len(TABLE_5_2)) + len(TABLE_3_2) + len(TABLE_3_3)
    # the attenuation of a row is 1 - out/in of its printed values
    assert TABLE_7_2["IX"]["z"].vdv_attenuation == pytest.approx(
        1.0 - TABLE_7_2["IX"]["z"].vdv_out / TABLE_7_2["IX"]["z"].vdv_in)
