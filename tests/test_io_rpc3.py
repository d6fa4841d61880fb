"""RPC III reader/writer: nCode fixtures, round trips, the independent `rpc3` package, bad input."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import shakerlab.io.rpc3 as rpc3mod
from shakerlab import io
from shakerlab.errors import SignalFileError
from shakerlab.io.rpc3 import read_header
from shakerlab.signals import Channel, TimeHistory

FIXTURES = Path(__file__).resolve().parent / "fixtures" / "rpc3"
TEST1 = FIXTURES / "ncode-test1.rsp"
BELGIAN = FIXTURES / "ncode-belgian-road-20kph.rsp"


def _ncode_cases() -> list[tuple[Path, int]]:
    return [(TEST1, i) for i in range(1, 6)] + [(BELGIAN, i) for i in range(1, 7)]


# ---------------------------------------------------------------------- nCode fixtures
def test_fixture_shapes_from_header() -> None:
    t1 = io.read(TEST1)
    assert (t1.n_samples, t1.n_channels, t1.sample_rate) == (2048, 5, 250.0)
    assert t1.units == ("N", "m/s^2", "N", "N", "mm")
    assert t1.names[0] == "FDO_54xLoc_sh"
    be = io.read(BELGIAN)
    # 75 frames x 1024 points; the 38th group of 2 frames is half used and padded
    assert (be.n_samples, be.n_channels, be.sample_rate) == (75 * 1024, 6, 256.0)
    assert be.duration == pytest.approx(300.0)
    assert set(be.units) == {"g"}
    size = BELGIAN.stat().st_size
    assert size == 20 * 512 + 38 * 2048 * 6 * 2  # the padding is in the file


@pytest.mark.parametrize(("path", "chan"), _ncode_cases(), ids=lambda v: str(v)[-12:])
def test_ncode_statistics(path: Path, chan: int) -> None:
    """nCode's own header statistics (computed before int16 quantisation)."""
    h = io.read(path)
    hdr = read_header(path)
    x = h.data[:, chan - 1]
    lsb = float(hdr[f"SCALE.CHAN_{chan}"])
    mx, mn, mean, std, rms = (float(v) for v in hdr[f"NCODE_STAT1_CHAN_{chan}"].split(","))
    i_max, i_min = (int(v) for v in hdr[f"NCODE_STAT2_CHAN_{chan}"].split(",")[:2])
    ours = {
        "max": x.max(),
        "min": x.min(),
        "mean": x.mean(),
        "std": x.std(ddof=1),
        "rms": np.sqrt(np.mean(x**2)),
    }
    print(
        f"\n{path.name} ch{chan}: max {(ours['max'] - mx) / lsb:+.3f} LSB, "
        f"min {(ours['min'] - mn) / lsb:+.3f} LSB, mean {(ours['mean'] - mean) / lsb:+.4f} LSB, "
        f"std {(ours['std'] - std) / std:+.2e} rel, rms {(ours['rms'] - rms) / rms:+.2e} rel, "
        f"argmax {int(np.argmax(x)) + 1}/{i_max}, argmin {int(np.argmin(x)) + 1}/{i_min}"
    )
    assert abs(ours["max"] - mx) <= 2 * lsb
    assert abs(ours["min"] - mn) <= 2 * lsb
    assert abs(ours["std"] - std) <= max(1e-4 * std, lsb)
    assert abs(ours["rms"] - rms) <= max(1e-4 * rms, lsb)
    assert abs(ours["mean"] - mean) <= max(1e-4 * rms, lsb)
    assert int(np.argmax(x)) + 1 == i_max
    assert int(np.argmin(x)) + 1 == i_min


def test_fixture_agrees_with_independent_reader() -> None:
    import rpc3

    rpc3.progressbar = False
    for path in (TEST1, BELGIAN):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            chans, _params = rpc3.read(str(path), strip=False)
        ours = io.read(path)
        theirs = np.column_stack([c.data for c in chans]).astype(np.float64)
        assert theirs.shape == ours.data.shape
        # strip=False: rpc3 would otherwise guess the padding from repeated trailing
        # values and drop 112 real (constant) samples of the Belgian record
        # rpc3 returns float32: agree to float32 rounding
        np.testing.assert_allclose(ours.data, theirs, rtol=2e-7, atol=0)
        assert [c.name for c in chans] == list(ours.names)


def test_keep_header_round_trip_keeps_ncode_keys(tmp_path: Path) -> None:
    h = io.read(TEST1, keep_header=True)
    assert h.metadata["OPERATION"] == "nCode File Creation"
    assert h.metadata["NCODE_STAT2_CHAN_1"] == "531,1963,531"
    assert "FRAMES" not in h.metadata and "SCALE.CHAN_1" not in h.metadata
    out = tmp_path / "kept.rsp"
    io.write(out, h, keep_header=True)
    hdr = read_header(out)
    for key in ("OPERATION", "DATE", "TIME_TYPE", "NCODE_STAT1_CHAN_3", "NCODE_STAT_DATE"):
        assert hdr[key] == read_header(TEST1)[key]
    # without keep_header the nCode keys are not written
    io.write(out, h)
    assert "NCODE_STAT1_CHAN_1" not in read_header(out)
    assert read_header(out)["OPERATION"] == "shakerlab"


def test_writer_layout_matches_fixture(tmp_path: Path) -> None:
    """Same keys, order and record layout as the nCode files (plus three explicit keys)."""
    h = io.read(TEST1)
    out = tmp_path / "same.rsp"
    io.write(out, h)
    ours = list(read_header(out))
    ref = [k for k in read_header(TEST1) if not k.startswith("NCODE_")]
    assert [k for k in ours if k not in ("DATA_TYPE", "INT_FULL_SCALE", "SAMPLES")] == ref
    raw = out.read_bytes()
    nb, npar = int(read_header(out)["NUM_HEADER_BLOCKS"]), int(read_header(out)["NUM_PARAMS"])
    assert nb == -(-npar // 4)
    assert raw[npar * 128 : nb * 512] == b"\0" * (nb * 512 - npar * 128)
    assert len(raw) == nb * 512 + 1 * 2048 * 5 * 2
    # nCode pads keys and values with NUL
    assert raw[:32] == b"FORMAT".ljust(32, b"\0")
    assert raw[32:128] == b"BINARY".ljust(96, b"\0")


# ---------------------------------------------------------------------- round trips
def _lsb(path: Path, n: int) -> np.ndarray:
    hdr = read_header(path)
    return np.array([float(hdr[f"SCALE.CHAN_{i}"]) for i in range(1, n + 1)])


def test_short_integer_scale_and_lsb(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    x = rng.normal(size=(5000, 3)) * [1e-3, 1.0, 5e4]
    h = TimeHistory(x, 800.0, [Channel("a", "g"), Channel("b", "m"), Channel("c", "N")])
    out = tmp_path / "i.drv"
    io.write(out, h, data_type="SHORT_INTEGER")   # a .drv defaults to FLOATING_POINT
    back = io.read(out)
    lsb = _lsb(out, 3)
    counts = np.max(np.abs(x), axis=0) / lsb
    assert np.all(counts <= 32752) and np.all(counts > 32752 * (1 - 1e-5))
    err = np.max(np.abs(back.data - x), axis=0) / lsb
    print(f"\nSHORT_INTEGER worst error {err} LSB, peak counts {counts}")
    assert np.all(err <= 0.5 + 1e-9)
    assert back.names == h.names and back.units == h.units and back.sample_rate == 800.0


def test_floating_point_bit_exact(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    x = (rng.normal(size=(3001, 4)) * [1e-8, 1.0, 1e3, 1e20]).astype(np.float32)
    h = TimeHistory(x.astype(np.float64), 1000.0 / 3.0, ["p", "q", "r", "s"])
    for order in ("little", "big"):
        out = tmp_path / f"f_{order}.rsp"
        io.write(out, h, data_type="FLOATING_POINT", byte_order=order)
        back = io.read(out)
        assert np.array_equal(back.data, h.data)
        assert back.sample_rate == h.sample_rate
    assert read_header(tmp_path / "f_big.rsp")["FORMAT"] == "BINARY_IEEE_BIG_END"


@settings(max_examples=50, deadline=None)
@given(
    n_chan=st.integers(1, 8),
    n=st.integers(0, 2500),
    log_scale=st.floats(-8, 8),
    ppf=st.sampled_from([16, 128, 1024]),
    fpg=st.integers(1, 3),
    seed=st.integers(0, 2**31),
    big=st.booleans(),
)
def test_property_round_trip(
    tmp_path_factory: pytest.TempPathFactory,
    n_chan: int,
    n: int,
    log_scale: float,
    ppf: int,
    fpg: int,
    seed: int,
    big: bool,
) -> None:
    rng = np.random.default_rng(seed)
    scales = 10.0 ** (log_scale + rng.uniform(-2, 2, n_chan))
    x = rng.standard_t(3, size=(n, n_chan)) * scales
    if n and rng.random() < 0.3:
        x[:, 0] = 0.0  # an all-zero channel
    h = TimeHistory(x, float(rng.choice([100.0, 256.0, 800.0, 1234.5])), [f"c{i}" for i in range(n_chan)])
    d = tmp_path_factory.mktemp("rt")
    order = "big" if big else "little"
    io.write(d / "i.rsp", h, pts_per_frame=ppf, pts_per_group=ppf * fpg, byte_order=order)
    back = io.read(d / "i.rsp")
    assert back.data.shape == x.shape and back.sample_rate == h.sample_rate
    lsb = _lsb(d / "i.rsp", n_chan)
    assert np.all(np.abs(back.data - x) <= lsb * (0.5 + 1e-9))
    x32 = x.astype(np.float32).astype(np.float64)
    io.write(d / "f.rsp", h.with_data(x32), data_type="FLOATING_POINT", pts_per_frame=ppf,
             pts_per_group=ppf * fpg, byte_order=order)
    assert np.array_equal(io.read(d / "f.rsp").data, x32)


# ---------------------------------------------------------------------- independent reader
@pytest.mark.parametrize("data_type", ["SHORT_INTEGER", "FLOATING_POINT"])
@pytest.mark.parametrize("n", [2048, 3000])
def test_independent_reader_reads_ours(tmp_path: Path, data_type: str, n: int) -> None:
    import rpc3

    rpc3.progressbar = False
    rng = np.random.default_rng(3)
    x = rng.normal(size=(n, 3)) * [2.0, 300.0, 1e-4]
    x[-10:] = 0.0  # trailing constant values must not be mistaken for padding
    h = TimeHistory(x, 512.0, [Channel("acc", "m/s^2"), Channel("force", "N"), Channel("d", "m")])
    out = tmp_path / "ours.rsp"
    io.write(out, h, data_type=data_type)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        chans, params = rpc3.read(str(out))
    assert [c.name for c in chans] == ["acc", "force", "d"]
    assert [c.unit for c in chans] == ["m/s^2", "N", "m"]
    assert all(c.dt == pytest.approx(1 / 512.0, rel=1e-12) for c in chans)
    theirs = np.column_stack([c.data for c in chans]).astype(np.float64)
    assert theirs.shape == x.shape
    if data_type == "SHORT_INTEGER":
        lsb = _lsb(out, 3)
        assert np.all(np.abs(theirs - x) <= lsb * (0.5 + 1e-3))
    else:
        np.testing.assert_array_equal(theirs, x.astype(np.float32))


@pytest.mark.parametrize("datatype", [int, float])
def test_we_read_independent_writer(tmp_path: Path, datatype: type) -> None:
    import rpc3

    rpc3.progressbar = False
    rng = np.random.default_rng(4)
    n = 5000
    cols = rng.normal(size=(n, 2)) * [9.81, 0.02]
    chans = [
        rpc3.Channel("z_acc", "m/s^2", 1 / 400.0, cols[:, 0]),
        rpc3.Channel("x_disp", "m", 1 / 400.0, cols[:, 1]),
    ]
    out = tmp_path / "theirs.rsp"
    rpc3.write(str(out), chans, datatype=datatype, pts_per_group=1024)
    h = io.read(out)
    assert h.names == ("z_acc", "x_disp") and h.units == ("m/s^2", "m")
    assert h.sample_rate == 400.0 and h.n_samples == n
    if datatype is int:
        # rpc3 scales max|x| to 32752 counts
        lsb = np.max(np.abs(cols), axis=0) / 32752
        assert np.all(np.abs(h.data - cols) <= lsb * (0.5 + 1e-6))
    else:
        np.testing.assert_array_equal(h.data, cols.astype(np.float32))


# ---------------------------------------------------------------------- bad input
def _patch_value(raw: bytes, key: str, value: str) -> bytes:
    buf = bytearray(raw)
    for i in range(0, 512 * 40, 128):
        if buf[i : i + 32].rstrip(b"\0") == key.encode():
            buf[i + 32 : i + 128] = value.encode().ljust(96, b"\0")
            return bytes(buf)
    raise KeyError(key)


def _bad(tmp_path: Path, raw: bytes) -> Path:
    p = tmp_path / "bad.rsp"
    p.write_bytes(raw)
    return p


def test_truncated_header(tmp_path: Path) -> None:
    p = _bad(tmp_path, TEST1.read_bytes()[:5000])
    with pytest.raises(SignalFileError, match=r"bad\.rsp.*NUM_HEADER_BLOCKS=18.*9216.*5000"):
        io.read(p)
    p = _bad(tmp_path, TEST1.read_bytes()[:200])
    with pytest.raises(SignalFileError, match="bad.rsp: truncated"):
        io.read(p)


def test_data_shorter_than_header_promises(tmp_path: Path) -> None:
    p = _bad(tmp_path, BELGIAN.read_bytes()[:-100])
    with pytest.raises(SignalFileError, match=r"bad\.rsp: data shorter.*offset 10240.*100 bytes missing"):
        io.read(p)


def test_unknown_format_and_data_type(tmp_path: Path) -> None:
    p = _bad(tmp_path, _patch_value(TEST1.read_bytes(), "FORMAT", "ASCII"))
    with pytest.raises(SignalFileError, match=r"bad\.rsp: header key FORMAT = 'ASCII'"):
        io.read(p)
    p = _bad(tmp_path, _patch_value(TEST1.read_bytes(), "FILE_TYPE", "CONFIGURATION"))
    with pytest.raises(SignalFileError, match="FILE_TYPE"):
        io.read(p)


def test_non_numeric_header_value(tmp_path: Path) -> None:
    p = _bad(tmp_path, _patch_value(TEST1.read_bytes(), "DELTA_T", "fast"))
    with pytest.raises(SignalFileError, match=r"bad\.rsp: header key DELTA_T = 'fast' is not a number"):
        io.read(p)
    p = _bad(tmp_path, _patch_value(TEST1.read_bytes(), "SCALE.CHAN_4", "1,5"))
    with pytest.raises(SignalFileError, match="SCALE.CHAN_4"):
        io.read(p)
    p = _bad(tmp_path, _patch_value(TEST1.read_bytes(), "NUM_HEADER_BLOCKS", "x"))
    with pytest.raises(SignalFileError, match=r"NUM_HEADER_BLOCKS \(offset 160\)"):
        io.read(p)


def test_not_an_rpc_file(tmp_path: Path) -> None:
    p = _bad(tmp_path, b"time,a\ns,g\n" + b"0,1\n" * 200)
    with pytest.raises(SignalFileError, match=r"bad\.rsp: not an RPC III file: record 1"):
        io.read(p)


def test_nan_samples_in_float_file(tmp_path: Path) -> None:
    h = TimeHistory(np.ones((100, 2)), 100.0, ["a", "b"])
    out = tmp_path / "nan.rsp"
    io.write(out, h, data_type="FLOATING_POINT", pts_per_frame=16, pts_per_group=32)
    raw = bytearray(out.read_bytes())
    header = int(read_header(out)["NUM_HEADER_BLOCKS"]) * 512
    # channel b (2nd block of each group), sample 40 -> group 1, point 8
    offset = header + 4 * (1 * 32 * 2 + 1 * 32 + 8)
    raw[offset : offset + 4] = np.float32(np.nan).tobytes()
    out.write_bytes(bytes(raw))
    with pytest.raises(SignalFileError, match=rf"nan\.rsp: channel 2 sample 40 at offset {offset}"):
        io.read(out)


def test_unknown_units_strict(tmp_path: Path) -> None:
    h = TimeHistory(np.zeros((10, 1)), 10.0, [Channel("wx", "furlong/fortnight")])
    out = tmp_path / "u.rsp"
    io.write(out, h)
    assert io.read(out).units == ("furlong/fortnight",)
    with pytest.raises(SignalFileError, match=r"u\.rsp: channel 'wx': unknown unit 'furlong/fortnight'"):
        io.read(out, strict_units=True)


def test_failed_write_leaves_no_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    h = TimeHistory(np.arange(5000.0).reshape(-1, 2), 100.0, ["a", "b"])
    real_open = open

    class DiskFull:
        def __init__(self, path: os.PathLike[str], mode: str) -> None:
            self.fh = real_open(path, mode)
            self.writes = 0

        def write(self, data: bytes) -> int:
            self.writes += 1
            if self.writes > 1:
                raise OSError(28, "No space left on device")
            return self.fh.write(data)

        def __enter__(self) -> DiskFull:
            return self

        def __exit__(self, *exc: object) -> None:
            self.fh.close()

    monkeypatch.setattr(rpc3mod, "open", DiskFull, raising=False)
    dest = tmp_path / "out.rsp"
    with pytest.raises(OSError, match="No space"):
        io.write(dest, h)
    assert list(tmp_path.iterdir()) == []
    # an existing destination survives a failed write untouched
    monkeypatch.undo()
    io.write(dest, h)
    before = dest.read_bytes()
    monkeypatch.setattr(rpc3mod, "open", DiskFull, raising=False)
    with pytest.raises(OSError):
        io.write(dest, h.with_data(h.data * 2))
    assert dest.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["out.rsp"]


def test_write_rejects_oversized_header_value(tmp_path: Path) -> None:
    h = TimeHistory(np.zeros((4, 1)), 10.0, ["x" * 97])
    with pytest.raises(SignalFileError, match="does not fit a record"):
        io.write(tmp_path / "long.rsp", h)
    assert list(tmp_path.iterdir()) == []


def test_written_file_mode_is_not_private(tmp_path: Path) -> None:
    out = tmp_path / "m.rsp"
    io.write(out, TimeHistory(np.zeros((4, 1)), 10.0, ["x"]))
    assert out.stat().st_mode & 0o044  # readable by group/others under a usual umask


# ---------------------------------------------------------------------- drive headers
def _drive(rig, n: int = 3000) -> TimeHistory:  # type: ignore[no-untyped-def]
    from shakerlab.io.header import drive_header

    rng = np.random.default_rng(11)
    x = rng.normal(size=(n, 6)) * 1e-3 * np.linspace(1.0, 3.0, 6)
    return TimeHistory(x, rig.sample_rate, [Channel(c, "m") for c in rig.drive_names],
                       metadata=drive_header(rig, target="/lab/targets/T.rsp", span=(1600, 1200), band=(0.3, 40.0)))


def test_a_drive_is_written_as_the_float_drive_with_its_header(tmp_path: Path, rig) -> None:  # type: ignore[no-untyped-def]
    import rpc3

    from shakerlab import __version__
    from shakerlab.io.header import rig_fingerprint

    rpc3.progressbar = False
    drive = _drive(rig)
    for suffix in (".drv", ".rsp"):          # a drive is a drive whatever its suffix
        out = tmp_path / f"d{suffix}"
        io.write(out, drive)                 # no options: the defaults are the drive's
        hdr = read_header(out)
        assert hdr["DATA_TYPE"] == "FLOATING_POINT" and hdr["TIME_TYPE"] == "DRIVE"
        assert hdr["SHAKERLAB_RIG"] == "leuven-hexapod"
        assert hdr["SHAKERLAB_RIG_SHA256"] == rig_fingerprint(rig) and len(hdr["SHAKERLAB_RIG_SHA256"]) == 64
        assert hdr["SHAKERLAB_TARGET"] == "T.rsp"     # the file's name, not the engineer's folder
        assert (hdr["SHAKERLAB_SPAN_START"], hdr["SHAKERLAB_SPAN_SAMPLES"]) == ("1600", "1200")
        assert hdr["SHAKERLAB_VERSION"] == __version__
        back = io.read(out)
        # float32 in the file: every sample within float32 rounding, and bit-exact once rounded
        np.testing.assert_array_equal(back.data, np.asarray(drive.data, dtype=np.float32).astype(np.float64))
        assert back.metadata == drive.metadata
        # the independent reader sees the same header and samples
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            chans, params = rpc3.read(str(out))
        assert params["TIME_TYPE"] == "DRIVE" and params["DATA_TYPE"] == "FLOATING_POINT"
        assert params["SHAKERLAB_RIG"] == "leuven-hexapod" and params["SHAKERLAB_TARGET"] == "T.rsp"
        assert int(params["SHAKERLAB_SPAN_START"]) == 1600 and int(params["SHAKERLAB_SPAN_SAMPLES"]) == 1200
        np.testing.assert_array_equal(np.column_stack([c.data for c in chans]), back.data.astype(np.float32))
    # a response keeps the 16-bit default; a drive written 16-bit on request says so
    resp = TimeHistory(drive.data, drive.sample_rate, ["a", "b", "c", "d", "e", "f"])
    io.write(tmp_path / "r.rsp", resp)
    assert read_header(tmp_path / "r.rsp")["DATA_TYPE"] == "SHORT_INTEGER"
    assert read_header(tmp_path / "r.rsp")["TIME_TYPE"] == "RESPONSE"
    io.write(tmp_path / "i.drv", drive, data_type="SHORT_INTEGER")
    assert read_header(tmp_path / "i.drv")["DATA_TYPE"] == "SHORT_INTEGER"


def test_ncode_time_type_is_read_and_kept(tmp_path: Path) -> None:
    h = io.read(TEST1)
    assert h.metadata == {"time_type": "RESPONSE"}
    kept = io.read(TEST1, keep_header=True)
    assert kept.metadata["time_type"] == "RESPONSE" and "TIME_TYPE" not in kept.metadata
    io.write(tmp_path / "k.rsp", kept, keep_header=True)
    assert read_header(tmp_path / "k.rsp")["TIME_TYPE"] == "RESPONSE"


def test_span_and_band_in_a_header_are_checked(rig) -> None:  # type: ignore[no-untyped-def]
    from shakerlab.io.header import band_of, span_of

    drive = _drive(rig)
    assert span_of(drive) == slice(1600, 2800)
    assert band_of(drive.metadata) == (0.3, 40.0)
    assert span_of(drive.with_metadata({})) is None and band_of({}) is None
    bad = [({"span_start": "1600"}, "no span_samples"),
           ({"span_start": "x", "span_samples": "10"}, "'x' is not a whole number"),
           ({"span_start": "2000", "span_samples": "1001"}, "does not lie within the record of 3000")]
    for md, needle in bad:
        with pytest.raises(SignalFileError, match=needle) as exc:
            span_of(drive.with_metadata(md), "d.drv")
        assert str(exc.value).startswith("d.drv: ")
    with pytest.raises(SignalFileError, match="band_hz"):
        band_of({"band_hz": "40 0.3"})


def test_a_long_or_non_latin_target_name_never_stops_a_drive(tmp_path: Path, rig) -> None:  # type: ignore[no-untyped-def]
    drive = _drive(rig)
    md = dict(drive.metadata, target="Fahrt_测试_" + "x" * 120 + ".rsp")
    io.write(tmp_path / "d.drv", drive.with_metadata(md))
    name = io.read(tmp_path / "d.drv").metadata["target"]
    assert len(name) == 96 and name.endswith("x.rsp")        # the record's 96 bytes, the end kept
    io.write(tmp_path / "e.drv", drive.with_metadata(dict(md, target="Fahrt_测试.rsp")))
    assert io.read(tmp_path / "e.drv").metadata["target"] == "Fahrt_??.rsp"
