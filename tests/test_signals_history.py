"""TimeHistory data model and unit conversion."""

from __future__ import annotations

import numpy as np
import pytest

from shakerlab.errors import ShakerlabError, SignalError
from shakerlab.signals import STANDARD_GRAVITY, Channel, TimeHistory, conversion_factor
from shakerlab.units import integral_unit, normalize_unit


def _h() -> TimeHistory:
    x = np.arange(30, dtype=float).reshape(10, 3)
    return TimeHistory(
        x, 100.0, [Channel("ax", "g", "left"), Channel("ay", "m/s^2"), "d"],
        metadata={"source": "test"},
    )


def test_basic_properties() -> None:
    h = _h()
    assert h.names == ("ax", "ay", "d") and h.units == ("g", "m/s^2", "")
    assert (h.n_samples, h.n_channels) == (10, 3)
    assert h.duration == pytest.approx(0.1)
    np.testing.assert_allclose(h.time, np.arange(10) / 100.0)
    assert h.data.dtype == np.float64 and not h.data.flags.writeable
    with pytest.raises(ValueError):
        h.data[0, 0] = 1.0
    np.testing.assert_array_equal(h.column("ay"), np.arange(1, 30, 3))
    assert h.channels[0].description == "left"
    assert h.metadata == {"source": "test"}
    md = h.metadata
    md["x"] = "y"
    assert "x" not in h.metadata


def test_input_is_copied() -> None:
    x = np.zeros((4, 1))
    h = TimeHistory(x, 10.0, ["a"])
    x[0, 0] = 5.0
    assert h.data[0, 0] == 0.0


def test_selection_and_slicing() -> None:
    h = _h()
    s = h.select(["d", "ax"])
    assert s.names == ("d", "ax")
    np.testing.assert_array_equal(s.data[:, 1], h.column("ax"))
    assert h["ay"].names == ("ay",)
    assert h[["ay", "d"]].names == ("ay", "d")
    part = h[2:6]
    assert part.n_samples == 4 and part.sample_rate == 100.0
    np.testing.assert_array_equal(part.data, h.data[2:6])
    dec = h[::2]
    assert dec.sample_rate == 50.0 and dec.n_samples == 5
    assert part.metadata == h.metadata
    with pytest.raises(SignalError, match="step must be positive"):
        h[::-1]
    with pytest.raises(SignalError, match=r"no channel 'az'; available channels: ax, ay, d"):
        h.column("az")
    with pytest.raises(SignalError, match="az"):
        h.select(["ax", "az"])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"data": np.zeros(5), "channels": ["a", "b"]}, "2-D"),
        ({"data": np.zeros((5, 2)), "channels": ["a"]}, "2 columns but 1 channels"),
        ({"data": np.zeros((5, 2)), "channels": ["a", "a"]}, "duplicate channel name 'a'"),
        ({"data": np.zeros((5, 2)), "channels": ["a", ""]}, "non-empty"),
        ({"data": np.zeros((5, 1)), "channels": ["a"], "sample_rate": 0.0}, "finite and > 0"),
        ({"data": np.zeros((5, 1)), "channels": ["a"], "sample_rate": np.inf}, "finite and > 0"),
        ({"data": np.zeros((5, 1)), "channels": ["a"], "sample_rate": "fast"}, "not a number"),
        ({"data": [["x"]], "channels": ["a"]}, "not numeric"),
    ],
)
def test_validation(kwargs: dict, message: str) -> None:
    args = {"sample_rate": 10.0, **kwargs}
    with pytest.raises(SignalError, match=message):
        TimeHistory(args["data"], args["sample_rate"], args["channels"])


def test_non_finite_sample_names_channel_and_index() -> None:
    x = np.zeros((10, 3))
    x[7, 2] = np.inf
    x[4, 1] = np.nan
    with pytest.raises(SignalError, match=r"channel 'b': non-finite sample \(nan\) at index 4"):
        TimeHistory(x, 10.0, ["a", "b", "c"])
    assert issubclass(SignalError, ShakerlabError) and issubclass(SignalError, ValueError)


def test_one_channel_accepts_1d() -> None:
    h = TimeHistory(np.arange(4.0), 2.0, ["x"])
    assert h.data.shape == (4, 1)


def test_from_columns() -> None:
    h = TimeHistory.from_columns(
        {"z": [1.0, 2.0, 3.0], "x": [4.0, 5.0, 6.0]}, 50.0, units={"z": "m/s^2"}
    )
    assert h.names == ("z", "x") and h.units == ("m/s^2", "")
    np.testing.assert_array_equal(h.data, [[1, 4], [2, 5], [3, 6]])
    with pytest.raises(SignalError, match="differ in length"):
        TimeHistory.from_columns({"a": [1.0], "b": [1.0, 2.0]}, 1.0)
    with pytest.raises(SignalError, match="unknown column 'q'"):
        TimeHistory.from_columns({"a": [1.0]}, 1.0, units={"q": "g"})


def test_with_data_and_rename() -> None:
    h = _h()
    h2 = h.with_data(h.data * 2)
    assert h2.channels == h.channels and h2.sample_rate == h.sample_rate
    np.testing.assert_array_equal(h2.data, 2 * h.data)
    r = h.rename({"ax": "x"})
    assert r.names == ("x", "ay", "d") and r.units == h.units


def test_to_unit_g_and_mm() -> None:
    h = _h()
    si = h.to_unit("m/s^2", ["ax"])
    assert si.units == ("m/s^2", "m/s^2", "")
    np.testing.assert_allclose(si.column("ax"), h.column("ax") * 9.80665, rtol=1e-15)
    np.testing.assert_array_equal(si.column("ay"), h.column("ay"))
    back = si.to_unit("g", ["ax", "ay"])
    np.testing.assert_allclose(back.column("ax"), h.column("ax"), rtol=1e-15)
    np.testing.assert_allclose(back.column("ay"), h.column("ay") / 9.80665, rtol=1e-15)
    d = TimeHistory(np.array([[1500.0]]), 1.0, [Channel("s", "mm")]).to_unit("m")
    assert d.data[0, 0] == pytest.approx(1.5) and d.units == ("m",)
    assert conversion_factor("deg", "rad") == pytest.approx(np.pi / 180)
    assert STANDARD_GRAVITY == 9.80665


def test_unknown_units_raise_naming_channel() -> None:
    h = _h()
    with pytest.raises(SignalError, match=r"channel 'd': cannot convert '' to 'm/s\^2'"):
        h.to_unit("m/s^2")
    with pytest.raises(SignalError, match=r"channel 'ax'.*different quantities"):
        h.to_unit("m", ["ax"])
    with pytest.raises(SignalError, match="unknown unit 'parsec/s'"):
        h.to_unit("parsec/s", ["ax"])


def test_unit_aliases_and_integrals() -> None:
    assert normalize_unit("m/s2") == "m/s^2"
    assert normalize_unit(" G ") == "g"
    assert normalize_unit("µε") == "µε"
    assert integral_unit("g") == ("m/s", 9.80665)
    assert integral_unit("mm/s") == ("m", 1e-3)
    assert integral_unit("rad/s^2") == ("rad/s", 1.0)
    with pytest.raises(SignalError):
        integral_unit("N")
