"""The regularised, weighted pseudo-inverse against numpy's inverse, pinv and lstsq."""

from __future__ import annotations

import numpy as np
import pytest

from shakerlab.errors import SignalError
from shakerlab.twr.frf import FRF
from shakerlab.twr.inverse import band_window, inverse_frf, pseudo_inverse


def _random(shape, seed=0):
    rng = np.random.default_rng(seed)
    return rng.standard_normal(shape) + 1j * rng.standard_normal(shape)


def test_square_well_conditioned_equals_inverse() -> None:
    h = _random((20, 6, 6))
    np.testing.assert_allclose(pseudo_inverse(h, rcond=0.0), np.linalg.inv(h), rtol=1e-10, atol=1e-12)
    # weights do not change the exact inverse of a square matrix
    w = np.array([1.0, 10.0, 0.1, 3.0, 2.0, 0.5])
    np.testing.assert_allclose(pseudo_inverse(h, rcond=0.0, output_weights=w), np.linalg.inv(h),
                               rtol=1e-9, atol=1e-12)


def test_truncation_matches_numpy_pinv() -> None:
    u, _, vh = np.linalg.svd(_random((5, 4, 4), 1))
    s = np.array([1.0, 0.3, 1e-2, 1e-5])
    h = (u * s) @ vh
    np.testing.assert_allclose(pseudo_inverse(h, rcond=1e-3), np.linalg.pinv(h, rcond=1e-3),
                               rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("n_out", [4, 6])
def test_mixed_conditioning_matches_weighted_pinv_line_by_line(n_out: int) -> None:
    """Lines inverted without the SVD (all singular values kept) and lines truncated by it,
    side by side, square and tall: each equals numpy's pinv of the weighted line, times W."""
    rng = np.random.default_rng(4)
    spectra = [[1.0, 0.5, 0.2, 0.05], [1.0, 0.3, 1e-2, 2e-3], [2.0, 1.0, 0.5, 1e-4],
               [1.0, 1.0, 1.0, 1.0], [1.0, 0.5, 1e-3 * 0.999, 1e-6], [3.0, 1e-3 * 3.0 * 1.001, 1e-5, 0.0]]
    lines = []
    for sv in spectra:
        u, _ = np.linalg.qr(_random((n_out, 4), int(rng.integers(100))))
        v, _ = np.linalg.qr(_random((4, 4), int(rng.integers(100))))
        lines.append((u * np.array(sv)) @ v.conj().T)
    h = np.array(lines)
    w = np.linspace(0.5, 2.0, n_out)
    inv = pseudo_inverse(h, rcond=1e-3, output_weights=w)
    for k in range(len(h)):
        ref = np.linalg.pinv(w[:, None] * h[k], rcond=1e-3) * w[None, :]
        np.testing.assert_allclose(inv[k], ref, rtol=1e-8, atol=1e-8 * np.abs(ref).max())
    # an exactly singular line (a zero row: no direct inverse anywhere) beside regular ones
    h[0, 0, :] = 0.0
    inv = pseudo_inverse(h, rcond=1e-3, output_weights=w)
    for k in range(len(h)):
        ref = np.linalg.pinv(w[:, None] * h[k], rcond=1e-3) * w[None, :]
        np.testing.assert_allclose(inv[k], ref, rtol=1e-8, atol=1e-8 * np.abs(ref).max())


def test_tikhonov_filter_factors() -> None:
    s = np.array([2.0, 0.5, 0.01])
    h = np.diag(s).astype(complex)[None]
    alpha = 0.1
    inv = pseudo_inverse(h, rcond=0.0, tikhonov=alpha)[0]
    expected = s / (s**2 + (alpha * s.max()) ** 2)
    np.testing.assert_allclose(np.diag(inv).real, expected, rtol=1e-12)


def test_weighted_least_squares_for_tall_matrices() -> None:
    h = _random((3, 6, 4), 2)       # six outputs, four drives: least squares
    w = np.array([1.0, 5.0, 0.2, 1.0, 3.0, 0.7])
    e = _random((3, 6), 3)
    inv = pseudo_inverse(h, rcond=0.0, output_weights=w)
    for k in range(3):
        ref = np.linalg.lstsq(w[:, None] * h[k], w * e[k], rcond=None)[0]
        np.testing.assert_allclose(inv[k] @ e[k], ref, rtol=1e-10)


def test_band_window_shape() -> None:
    f = np.array([0.0, 0.05, 0.2, 0.3, 20.0, 40.0, 40.5, 41.0, 50.0])
    w = band_window(f, (0.3, 40.0), (0.2, 1.0))
    # raised-cosine ramps: half way down (0.5) half way across each transition
    np.testing.assert_allclose(w, [0.0, 0.0, 0.5, 1.0, 1.0, 1.0, 0.5, 0.0, 0.0], atol=1e-12)
    with pytest.raises(SignalError):
        band_window(f, (40.0, 0.3))


def test_inverse_frf_swaps_channels_and_zeroes_outside_band() -> None:
    f = np.linspace(0.1, 50.0, 50)
    frf = FRF(_random((50, 2, 2), 4), f, ["a", "b"], ["c", "d"], input_units="m", output_units="g")
    inv = inverse_frf(frf, band=(1.0, 40.0))
    assert inv.input_names == ("c", "d") and inv.output_names == ("a", "b")
    assert inv.input_units == ("g", "g") and inv.output_units == ("m", "m")
    inside = (f >= 1.0) & (f <= 40.0)
    np.testing.assert_allclose(inv.data[inside] @ frf.data[inside], np.broadcast_to(np.eye(2), (inside.sum(), 2, 2)),
                               atol=1e-9)
    assert np.all(inv.data[~inside] == 0)
