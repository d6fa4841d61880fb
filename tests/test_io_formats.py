"""CSV, HDF5 and MAT files: round trips, files made by other tools, bad input, atomicity."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.io
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from shakerlab import io
from shakerlab.errors import SignalFileError
from shakerlab.signals import Channel, TimeHistory

SUFFIXES = (".csv", ".h5", ".mat")


def _sample() -> TimeHistory:
    rng = np.random.default_rng(7)
    return TimeHistory(
        rng.normal(size=(257, 3)) * [1e-9, 1.0, 1e12],
        800.0,
        [Channel("ax", "m/s^2", "left front"), Channel("roll", "rad/s^2"), Channel("f", "")],
        metadata={"source": "unit test", "PART.CHAN_1": "1"},
    )


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_round_trip_exact(tmp_path: Path, suffix: str) -> None:
    h = _sample()
    p = tmp_path / f"x{suffix}"
    io.write(p, h)
    back = io.read(p)
    assert np.array_equal(back.data, h.data)
    assert back.channels == h.channels
    assert back.sample_rate == h.sample_rate
    assert back.metadata == h.metadata


def test_format_override_and_unknown_suffix(tmp_path: Path) -> None:
    h = _sample()
    p = tmp_path / "x.dat"
    with pytest.raises(SignalFileError, match=r"x\.dat: cannot tell the format"):
        io.write(p, h)
    io.write(p, h, format="hdf5")
    assert io.read(p, format="hdf5").names == h.names
    with pytest.raises(SignalFileError, match="unknown format 'xls'"):
        io.read(p, format="xls")


@settings(max_examples=40, deadline=None)
@given(
    data=hnp.arrays(
        np.float64,
        st.tuples(st.integers(1, 40), st.integers(1, 6)),
        elements=st.floats(allow_nan=False, allow_infinity=False, width=64),
    ),
    rate=st.floats(0.5, 1e5),
    suffix=st.sampled_from(SUFFIXES),
)
def test_property_round_trip(
    tmp_path_factory: pytest.TempPathFactory, data: np.ndarray, rate: float, suffix: str
) -> None:
    h = TimeHistory(data, rate, [Channel(f"c{i}", "g" if i % 2 else "m") for i in range(data.shape[1])])
    p = tmp_path_factory.mktemp("fmt") / f"h{suffix}"
    io.write(p, h)
    back = io.read(p)
    assert np.array_equal(back.data, h.data)
    assert back.channels == h.channels
    assert back.sample_rate == rate


# ---------------------------------------------------------------------- CSV specifics
def test_csv_layout_is_documented_one(tmp_path: Path) -> None:
    h = TimeHistory(np.array([[1.0, 2.0], [3.0, 4.0]]), 4.0, [Channel("ax", "g"), Channel("ay", "g")])
    p = tmp_path / "a.csv"
    io.write(p, h)
    assert p.read_text().splitlines() == [
        "# sample_rate: 4.0",
        "time,ax,ay",
        "s,g,g",
        "0.0,1.0,2.0",
        "0.25,3.0,4.0",
    ]


def test_csv_from_another_tool(tmp_path: Path) -> None:
    # times printed with 6 decimals, no metadata lines, Windows line ends, no units for time
    rows = ["Time,Fz,Mx", ",N,N*m"] + [f"{k / 1024:.6f},{k},{-k}" for k in range(2048)]
    p = tmp_path / "other.csv"
    p.write_bytes(("\r\n".join(rows) + "\r\n").encode())
    h = io.read(p)
    assert h.sample_rate == 1024.0 and h.names == ("Fz", "Mx") and h.units == ("N", "N*m")
    assert h.n_samples == 2048 and h.data[-1, 1] == -2047.0


def test_csv_without_time_needs_rate(tmp_path: Path) -> None:
    p = tmp_path / "nt.csv"
    p.write_text("a,b\n1,2\n3,4\n")
    with pytest.raises(SignalFileError, match=r"nt\.csv: no time column"):
        io.read(p)
    h = io.read(p, sample_rate=10.0)
    assert h.sample_rate == 10.0 and h.units == ("", "")
    np.testing.assert_array_equal(h.data, [[1, 2], [3, 4]])


def test_csv_ragged_row(tmp_path: Path) -> None:
    p = tmp_path / "r.csv"
    p.write_text("time,a,b\ns,g,g\n0,1,2\n0.1,1\n0.2,1,2\n")
    with pytest.raises(SignalFileError, match=r"r\.csv: line 4: 2 values, expected 3 \(ragged row\)"):
        io.read(p)


def test_csv_non_numeric_and_nan(tmp_path: Path) -> None:
    p = tmp_path / "n.csv"
    p.write_text("# sample_rate: 10\ntime,a,b\ns,g,g\n0,1,2\n0.1,1,oops\n")
    with pytest.raises(SignalFileError, match=r"n\.csv: line 5, column 'b': 'oops' is not a number"):
        io.read(p)
    p.write_text("time,a,b\ns,g,g\n0,1,2\n0.1,nan,2\n")
    with pytest.raises(SignalFileError, match=r"n\.csv: line 4, column 'a': 'nan' is not a finite"):
        io.read(p)


def test_csv_non_uniform_time(tmp_path: Path) -> None:
    p = tmp_path / "t.csv"
    p.write_text("time,a\ns,g\n0,1\n0.1,1\n0.25,1\n0.3,1\n")
    with pytest.raises(SignalFileError, match=r"t\.csv: line (4|5): time .* off the uniform"):
        io.read(p)


def test_csv_unknown_units(tmp_path: Path) -> None:
    p = tmp_path / "u.csv"
    p.write_text("time,a\ns,bananas\n0,1\n0.1,1\n")
    assert io.read(p).units == ("bananas",)
    with pytest.raises(SignalFileError, match=r"u\.csv: channel 'a': unknown unit 'bananas'"):
        io.read(p, strict_units=True)


# ---------------------------------------------------------------------- HDF5 / MAT specifics
def test_hdf5_layout_made_by_hand(tmp_path: Path) -> None:
    p = tmp_path / "hand.h5"
    with h5py.File(p, "w") as f:
        f.attrs["sample_rate"] = 200.0
        d = f.create_dataset("data", data=np.arange(12.0).reshape(6, 2))
        d.attrs["names"] = [b"x", b"y"]
        d.attrs["units"] = ["m", "m"]
    h = io.read(p)
    assert h.names == ("x", "y") and h.units == ("m", "m") and h.sample_rate == 200.0
    with h5py.File(tmp_path / "w.h5", "w") as f:
        f.attrs["sample_rate"] = 200.0
        f.create_dataset("data", data=np.array([[1.0], [np.nan]]))
    with pytest.raises(SignalFileError, match=r"w\.h5: /data: channel 'ch1': non-finite sample \(nan\) at index 1"):
        io.read(tmp_path / "w.h5")
    with h5py.File(tmp_path / "norate.h5", "w") as f:
        f.create_dataset("data", data=np.zeros((3, 1)))
    with pytest.raises(SignalFileError, match=r"norate\.h5: root attribute sample_rate missing"):
        io.read(tmp_path / "norate.h5")


def test_hdf5_documented_attributes(tmp_path: Path) -> None:
    p = tmp_path / "doc.h5"
    io.write(p, _sample())
    with h5py.File(p, "r") as f:
        assert f.attrs["format"] == "shakerlab.timehistory" and f.attrs["format_version"] == 1
        assert f["data"].shape == (257, 3) and f["data"].dtype == np.float64
        assert [s.decode() if isinstance(s, bytes) else s for s in f["data"].attrs["names"]] == ["ax", "roll", "f"]


def test_mat_made_by_scipy_and_corrupt(tmp_path: Path) -> None:
    p = tmp_path / "m.mat"
    scipy.io.savemat(p, {"data": np.ones((4, 2)), "sample_rate": 50.0, "channel_names": np.array(["u", "v"], dtype=object)})
    h = io.read(p)
    assert h.names == ("u", "v") and h.sample_rate == 50.0 and h.n_samples == 4
    scipy.io.savemat(p, {"data": np.ones((4, 2))})
    with pytest.raises(SignalFileError, match=r"m\.mat: variable 'sample_rate' missing"):
        io.read(p)
    p.write_bytes(b"garbage" * 30)
    with pytest.raises(SignalFileError, match=r"m\.mat: not a readable MAT file"):
        io.read(p)
    (tmp_path / "g.h5").write_bytes(b"garbage" * 30)
    with pytest.raises(SignalFileError, match=r"g\.h5: not a readable HDF5 file"):
        io.read(tmp_path / "g.h5")


# ---------------------------------------------------------------------- atomic writes
@pytest.mark.parametrize("suffix", SUFFIXES + (".rsp",))
def test_failed_rename_leaves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, suffix: str) -> None:
    import shakerlab.io as shio

    def boom(src: str, dst: str) -> None:
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(shio.os, "replace", boom)
    with pytest.raises(OSError, match="Input/output"):
        io.write(tmp_path / f"x{suffix}", _sample().with_metadata({}))
    assert list(tmp_path.iterdir()) == []


def test_csv_write_rejects_comma_in_name(tmp_path: Path) -> None:
    h = TimeHistory(np.zeros((3, 1)), 1.0, ["a,b"])
    with pytest.raises(SignalFileError, match="comma"):
        io.write(tmp_path / "c.csv", h)
    assert list(tmp_path.iterdir()) == []


def test_missing_file() -> None:
    with pytest.raises(SignalFileError, match="no such file"):
        io.read("/nonexistent/x.csv")


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_drive_header_in_every_format(tmp_path: Path, suffix: str, rig) -> None:  # type: ignore[no-untyped-def]
    from shakerlab.io.header import drive_header

    x = np.random.default_rng(5).normal(size=(500, 6)).astype(np.float32).astype(np.float64) * 1e-3
    h = TimeHistory(x, 800.0, [Channel(n, "m") for n in rig.drive_names],
                    metadata=drive_header(rig, target="T.rsp", span=(100, 300)))
    p = tmp_path / f"drive{suffix}"
    io.write(p, h)
    back = io.read(p)
    assert back.metadata == h.metadata and np.array_equal(back.data, x)
    if suffix == ".h5":       # HDF5 attributes, readable with plain h5py
        with h5py.File(p, "r") as fh:
            attrs = {k: (v.decode() if isinstance(v, bytes) else str(v)) for k, v in fh["metadata"].attrs.items()}
        assert attrs["time_type"] == "DRIVE" and attrs["rig"] == "leuven-hexapod"
        assert attrs["span_start"] == "100" and attrs["span_samples"] == "300"
    if suffix == ".csv":      # a header comment a person reads
        head = p.read_text().splitlines()[:10]
        assert "# time_type: DRIVE" in head and "# rig: leuven-hexapod" in head and "# target: T.rsp" in head
