"""The FRF object: indexing by name, derived quantities, HDF5 round trip and bad files."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from shakerlab.errors import SignalError, SignalFileError
from shakerlab.twr.frf import FRF


def _frf(seed: int = 0, n_f: int = 17) -> FRF:
    rng = np.random.default_rng(seed)
    h = rng.standard_normal((n_f, 3, 2)) + 1j * rng.standard_normal((n_f, 3, 2))
    f = np.linspace(0.5, 40.0, n_f)
    return FRF(h, f, ["leg1", "leg2"], ["x", "z1", "z2"], input_units=["m", "m"],
               output_units="m/s^2", coherence=rng.random((n_f, 3)),
               noise_variance=rng.random((n_f, 3, 2)), metadata={"estimator": "test"})


def test_index_by_name_is_out_in() -> None:
    frf = _frf()
    np.testing.assert_array_equal(frf["z1", "leg2"], frf.data[:, 1, 1])
    np.testing.assert_array_equal(frf[2, 0], frf.data[:, 2, 0])
    sub = frf[["z2", "x"], "leg1"]
    assert isinstance(sub, FRF)
    assert sub.output_names == ("z2", "x") and sub.input_names == ("leg1",)
    np.testing.assert_array_equal(sub.data[:, 0, 0], frf.data[:, 2, 0])
    # multiple coherence needs every input: dropped when inputs are sub-selected
    assert sub.coherence is None
    assert frf[["x"], :].coherence is not None


def test_unknown_names_and_bad_shapes() -> None:
    frf = _frf()
    with pytest.raises(SignalError, match="no output 'y1'"):
        frf["y1", "leg1"]
    with pytest.raises(SignalError, match="no input 'leg9'"):
        frf["x", "leg9"]
    with pytest.raises(SignalError, match="does not match"):
        FRF(np.zeros((3, 2, 2)), [1, 2, 3], ["a"], ["b", "c"])
    with pytest.raises(SignalError, match="strictly increasing"):
        FRF(np.zeros((2, 1, 1)), [2.0, 1.0], ["a"], ["b"])
    with pytest.raises(SignalError, match="not unique"):
        FRF(np.zeros((1, 2, 1)), [1.0], ["a"], ["b", "b"])


def test_singular_values_and_condition_against_numpy() -> None:
    frf = _frf(3)
    s = np.linalg.svd(frf.data, compute_uv=False)
    np.testing.assert_allclose(frf.singular_values(), s, rtol=1e-12)
    np.testing.assert_allclose(frf.condition_number(), s[:, 0] / s[:, -1], rtol=1e-12)


def test_relative_change_closed_form() -> None:
    frf = _frf(1)
    scaled = frf.replace(data=frf.data * 1.1)
    per_line, total = scaled.relative_change(frf)
    np.testing.assert_allclose(per_line, 0.1, rtol=1e-12)
    assert total == pytest.approx(0.1, rel=1e-12)


def test_interpolate_is_exact_for_linear_data() -> None:
    f = np.linspace(1.0, 10.0, 10)
    h = (2.0 + 3.0j) * f[:, None, None] * np.ones((1, 2, 2))
    frf = FRF(h, f, ["a", "b"], ["c", "d"])
    fi = np.array([1.5, 7.25])
    np.testing.assert_allclose(frf.interpolate(fi)[:, 1, 0], (2.0 + 3.0j) * fi, rtol=1e-14)


def test_hdf5_round_trip(tmp_path) -> None:
    frf = _frf(2)
    path = frf.save(tmp_path / "model.h5")
    back = FRF.load(path)
    np.testing.assert_array_equal(back.data, frf.data)
    np.testing.assert_array_equal(back.frequencies, frf.frequencies)
    np.testing.assert_array_equal(back.coherence, frf.coherence)
    np.testing.assert_array_equal(back.noise_variance, frf.noise_variance)
    assert back.distortion_variance is None
    assert back.input_names == frf.input_names and back.output_names == frf.output_names
    assert back.input_units == ("m", "m") and back.output_units == ("m/s^2",) * 3
    assert back.metadata == {"estimator": "test"}
    assert [p.name for p in tmp_path.iterdir()] == ["model.h5"]   # no temporary left behind
    # the documented layout, read with h5py alone
    with h5py.File(path, "r") as h5:
        assert h5.attrs["format"] == "shakerlab-frf"
        assert h5["data"].shape == (17, 3, 2) and h5["data"].dtype == np.complex128


def test_version_1_files_with_the_matrix_as_H_still_load(tmp_path) -> None:
    f = np.linspace(1.0, 10.0, 5)
    data = (np.arange(5 * 2 * 2) + 1j).reshape(5, 2, 2)
    path = FRF(data, f, ["a", "b"], ["p", "q"]).save(tmp_path / "old.h5")
    with h5py.File(path, "r+") as h5:       # the layout version 1 wrote
        h5.move("data", "H")
        h5.attrs["version"] = 1
    np.testing.assert_array_equal(FRF.load(path).data, data)


def test_load_rejects_foreign_files(tmp_path) -> None:
    with pytest.raises(SignalFileError, match="no such FRF file"):
        FRF.load(tmp_path / "missing.h5")
    (tmp_path / "text.h5").write_text("not hdf5")
    with pytest.raises(SignalFileError, match="not an HDF5 file"):
        FRF.load(tmp_path / "text.h5")
    with h5py.File(tmp_path / "other.h5", "w") as h5:
        h5.attrs["format"] = "something-else"
    with pytest.raises(SignalFileError, match="'format'"):
        FRF.load(tmp_path / "other.h5")
    path = _frf().save(tmp_path / "ok.h5")
    with h5py.File(path, "a") as h5:
        del h5["frequency"]
    with pytest.raises(SignalFileError, match="'frequency' is missing"):
        FRF.load(path)
