"""The scorer's numpy kernels against SciPy's."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import convolve1d, median_filter
from scipy.optimize import minimize_scalar
from scipy.signal import savgol_coeffs

from bgrerun.core.numerics import (
    convolve_nearest,
    minimize_bounded,
    rolling_median,
    row_norms,
    row_squares,
    savgol_derivative_kernel,
)


@pytest.mark.parametrize(("window", "order"), [(5, 2), (9, 2), (21, 3), (41, 2), (7, 4)])
def test_savgol_kernel_matches_scipy(window: int, order: int) -> None:
    want = savgol_coeffs(window, order, deriv=1, delta=0.05, use="conv")
    np.testing.assert_allclose(savgol_derivative_kernel(window, order, 0.05), want, atol=1e-10)


def test_savgol_kernel_rejects_bad_windows() -> None:
    with pytest.raises(ValueError, match="odd"):
        savgol_derivative_kernel(8, 2, 1.0)


def test_convolution_and_median_match_scipy() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(300, 6))
    k = savgol_derivative_kernel(11, 2, 1.0)
    np.testing.assert_allclose(convolve_nearest(x, k), convolve1d(x, k, axis=0, mode="nearest"),
                               atol=1e-12)
    np.testing.assert_allclose(rolling_median(x, 7),
                               median_filter(x, size=(7, 1), mode="nearest"), atol=0)


@pytest.mark.parametrize("shift", [-1.3, 0.0, 0.7, 2.9])
def test_bounded_minimiser_matches_scipy(shift: float) -> None:
    def f(x: float) -> float:
        return (x - shift) ** 2 + 0.3 * np.sin(5 * x)

    x, fx = minimize_bounded(f, -2.0, 3.0, xatol=1e-6)
    ref = minimize_scalar(f, bounds=(-2.0, 3.0), method="bounded", options={"xatol": 1e-6})
    assert abs(x - ref.x) < 1e-4
    assert abs(fx - ref.fun) < 1e-8


@pytest.mark.parametrize("size", [1, 3, 5, 7, 9, 11])
def test_rolling_median_of_every_window_size_matches_scipy(size: int) -> None:
    # the sorting network (up to 9) and the general median (above), with ties and short
    # inputs (shorter than the window)
    rng = np.random.default_rng(size)
    for n in (3, 40, 501):
        x = np.round(rng.normal(size=(n, 3)), 1)
        np.testing.assert_array_equal(rolling_median(x, size),
                                      median_filter(x, size=(size, 1), mode="nearest"))


@pytest.mark.parametrize(("rows", "window"), [(1, 5), (4, 5), (300, 11), (301, 41)])
def test_convolution_with_edge_padding_matches_scipy(rows: int, window: int) -> None:
    rng = np.random.default_rng(rows)
    x = rng.normal(size=(rows, 4))
    k = savgol_derivative_kernel(window, 2, 0.05)
    np.testing.assert_allclose(convolve_nearest(x, k), convolve1d(x, k, axis=0, mode="nearest"),
                               atol=1e-9)


def test_the_median_of_seven_network_selects_the_median_of_every_order() -> None:
    # every ordering of 7 distinct values (then, by the 0-1 principle, of any values) as
    # seven columns of one window: the network's element 3 is the median
    import itertools

    from bgrerun.core.numerics import _MEDIAN7

    perms = np.array(list(itertools.permutations(range(7))), dtype=np.float64)
    p = [perms[:, i].copy() for i in range(7)]
    for i, j, _ in _MEDIAN7:
        p[i], p[j] = np.minimum(p[i], p[j]), np.maximum(p[i], p[j])
    np.testing.assert_array_equal(p[3], 3.0)
    # and on paths with ties, the pruned exchanges included
    x = np.round(np.random.default_rng(4).normal(size=(2000, 3)), 1)
    np.testing.assert_array_equal(rolling_median(x, 7),
                                  median_filter(x, size=(7, 1), mode="nearest"))


@pytest.mark.parametrize("cols", [1, 3, 4, 7, 9])
def test_row_norms_are_numpys_bit_for_bit(cols: int) -> None:
    rng = np.random.default_rng(cols)
    x = rng.normal(size=(5000, cols)) * 10.0 ** rng.integers(-8, 8, size=(5000, 1))
    np.testing.assert_array_equal(row_squares(x), np.sum(x ** 2, axis=1))
    np.testing.assert_array_equal(row_norms(x), np.linalg.norm(x, axis=1))
