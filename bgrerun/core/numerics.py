"""Small numeric kernels the scorer needs, in numpy alone.

SciPy's ``signal``, ``optimize`` and ``ndimage`` modules would supply these, but importing
them costs about a second before any work starts (``scipy.signal`` pulls in
``scipy.stats``); the command line analyses a recording in about that time, so the scorer
carries its own:

- :func:`savgol_derivative_kernel`: the Savitzky-Golay first-derivative filter;
- :func:`convolve_nearest`: convolution along axis 0 with edge padding;
- :func:`rolling_median`: a centred running median along axis 0;
- :func:`row_squares`, :func:`row_norms`: sums of squares and norms of short rows;
- :func:`blas_one_thread`: BLAS on one thread for a while;
- :func:`minimize_bounded`: a bounded scalar minimiser (golden section with parabolic
  steps, i.e. Brent's method as SciPy's ``minimize_scalar(method="bounded")``).

Each is tested against SciPy (``tests/scorer/test_numerics.py``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from contextlib import AbstractContextManager
from functools import lru_cache
from typing import Any, cast

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import NDArray

F64 = NDArray[np.float64]


@lru_cache(maxsize=64)
def savgol_derivative_kernel(window: int, order: int, delta: float) -> F64:
    """Convolution kernel ``(window,)`` of the Savitzky-Golay first derivative.

    Fits a polynomial of ``order`` to ``window`` (odd) equally spaced samples ``delta``
    apart by least squares and returns the weights that give its slope at the centre, in
    convolution order (``np.convolve(x, k, "valid")`` is the derivative).
    """
    if window % 2 != 1 or window < order + 2:
        msg = f"window must be odd and larger than order + 1, got {window} and {order}"
        raise ValueError(msg)
    half = window // 2
    x = np.arange(-half, half + 1, dtype=np.float64)
    vander = np.vander(x, order + 1, increasing=True)  # columns 1, x, x^2, ...
    pinv = np.linalg.pinv(vander)  # (order+1, window): coefficient = pinv @ y
    slope = pinv[1] / delta
    return np.asarray(slope[::-1], dtype=np.float64)


def convolve_nearest(x: F64, kernel: F64, *, out: F64 | None = None) -> F64:
    """Convolve every column of ``x`` ``(M, D)`` with ``kernel`` (odd length), padding the
    ends with the edge values (SciPy's ``mode="nearest"``); into ``out`` ``(M, D)`` where
    given (a caller's rows, so that no second result is made and copied)."""
    half = kernel.shape[0] // 2
    m, d = x.shape
    if out is None:
        out = np.empty((m, d))
    # one column at a time as a contiguous row, its edge values repeated (np.pad is far
    # slower): one column's copy held, not all of them
    padded = np.empty(m + 2 * half)
    for j in range(d):
        padded[half : half + m] = x[:, j]
        if m:
            padded[:half] = x[0, j]
            padded[half + m :] = x[-1, j]
        out[:, j] = np.convolve(padded, kernel, mode="valid")
    return out


def rolling_median(x: F64, size: int) -> F64:
    """Centred running median of ``x`` ``(M, D)`` over ``size`` (odd) samples, edges
    padded with the edge values (SciPy's ``median_filter(size=(size, 1), mode="nearest")``)."""
    half = size // 2
    padded = np.pad(x, ((half, half), (0, 0)), mode="edge")
    if size == 7:
        # the scorer's window: a median-selection network (13 exchanges, 20 minima and
        # maxima where only one side is used later, against the sort's 42; exact), one
        # column at a time (its intermediate columns: a third of the memory of all at once)
        m = x.shape[0]
        out = np.empty((m, x.shape[1]), dtype=np.float64)
        for d in range(x.shape[1]):
            col = padded[:, d]
            p = [col[i : i + m] for i in range(7)]
            for i, j, keep in _MEDIAN7:
                lo = np.minimum(p[i], p[j]) if keep != "max" else None
                hi = np.maximum(p[i], p[j]) if keep != "min" else None
                if lo is not None:
                    p[i] = lo
                if hi is not None:
                    p[j] = hi
            out[:, d] = p[3]
        return out
    if size % 2 == 1 and size <= SORTING_NETWORK_SIZE:
        # small windows (the scorer's 7): an odd-even transposition sort of the window's
        # shifted copies, element-wise minima and maxima (exact, about 5x faster)
        m = x.shape[0]
        rows = [padded[i : i + m] for i in range(size)]
        for r in range(size):
            for i in range(r % 2, size - 1, 2):
                rows[i], rows[i + 1] = (np.minimum(rows[i], rows[i + 1]),
                                        np.maximum(rows[i], rows[i + 1]))
        return np.asarray(rows[half], dtype=np.float64)
    win = sliding_window_view(padded, size, axis=0)  # (M, D, size)
    return np.asarray(np.median(win, axis=2), dtype=np.float64)


#: The largest window :func:`rolling_median` sorts with a network of minima and maxima.
SORTING_NETWORK_SIZE = 9
#: The median of 7 by compare-exchanges ``(i, j)`` (``i`` gets the minimum, ``j`` the
#: maximum) after which the median is element 3 (N. Devillard, "Fast median search", 1998:
#: ``opt_med7``); ``"min"`` / ``"max"``: only that side is used later.
_MEDIAN7: tuple[tuple[int, int, str], ...] = (
    (0, 5, "both"), (0, 3, "both"), (1, 6, "both"), (2, 4, "both"), (0, 1, "max"),
    (3, 5, "both"), (2, 6, "both"), (2, 3, "max"), (3, 6, "min"), (4, 5, "min"),
    (1, 4, "both"), (1, 3, "max"), (3, 4, "min"),
)


#: Row and column indices of a symmetric 3x3 matrix's upper triangle, in the order
#: ``00 01 02 11 12 22``.
UPPER3 = (np.array([0, 0, 0, 1, 1, 2]), np.array([0, 1, 2, 1, 2, 2]))


def symmetric3(six: F64) -> F64:
    """Symmetric 3x3 matrices ``(..., 3, 3)`` from their upper triangles ``(..., 6)``
    (:data:`UPPER3`)."""
    out = np.empty((*six.shape[:-1], 3, 3))
    iu, ju = UPPER3
    out[..., iu, ju] = six
    out[..., ju, iu] = six
    return out


def row_squares(x: F64) -> F64:
    """``np.sum(x ** 2, axis=1)`` of ``(N, D)`` rows, bit for bit for ``D`` at most 7 (numpy
    sums fewer than 8 values in order), without its reduction over short rows (several
    times slower)."""
    if x.ndim != 2 or not 1 <= x.shape[1] <= 7:
        return np.asarray(np.sum(x ** 2, axis=1), dtype=np.float64)
    sq = x[:, 0] * x[:, 0]
    for j in range(1, x.shape[1]):
        sq += x[:, j] * x[:, j]
    return np.asarray(sq, dtype=np.float64)


def row_norms(x: F64) -> F64:
    """``np.linalg.norm(x, axis=1)`` of ``(N, D)`` rows, bit for bit (:func:`row_squares`)."""
    return np.asarray(np.sqrt(row_squares(x)), dtype=np.float64)


_GOLDEN = 0.5 * (3.0 - math.sqrt(5.0))


def minimize_bounded(
    func: Callable[[float], float], lo: float, hi: float, *, xatol: float = 1e-5,
    maxiter: int = 200,
) -> tuple[float, float]:
    """Minimise ``func`` on ``[lo, hi]`` (Brent's bounded method).

    Returns ``(x, func(x))``. The same algorithm as SciPy's
    ``minimize_scalar(method="bounded")``: golden-section steps, parabolic interpolation
    where it is safe.
    """
    a, b = float(lo), float(hi)
    x = w = v = a + _GOLDEN * (b - a)
    fx = fw = fv = float(func(x))
    d = e = 0.0
    for _ in range(maxiter):
        m = 0.5 * (a + b)
        tol1 = math.sqrt(np.finfo(float).eps) * abs(x) + xatol / 3.0
        tol2 = 2.0 * tol1
        if abs(x - m) <= tol2 - 0.5 * (b - a):
            break
        golden = True
        if abs(e) > tol1:
            r = (x - w) * (fx - fv)
            q = (x - v) * (fx - fw)
            p = (x - v) * q - (x - w) * r
            q = 2.0 * (q - r)
            if q > 0.0:
                p = -p
            q = abs(q)
            r, e = e, d
            if abs(p) < abs(0.5 * q * r) and q * (a - x) < p < q * (b - x):
                d = p / q
                u = x + d
                if (u - a) < tol2 or (b - u) < tol2:
                    d = tol1 if x < m else -tol1
                golden = False
        if golden:
            e = (b - x) if x < m else (a - x)
            d = _GOLDEN * e
        u = x + (d if abs(d) >= tol1 else (tol1 if d > 0 else -tol1))
        fu = float(func(u))
        if fu <= fx:
            if u < x:
                b = x
            else:
                a = x
            v, fv, w, fw, x, fx = w, fw, x, fx, u, fu
        else:
            if u < x:
                a = u
            else:
                b = u
            if fu <= fw or w == x:
                v, fv, w, fw = w, fw, u, fu
            elif fu <= fv or v in (x, w):
                v, fv = u, fu
    return x, fx


def one_native_thread() -> None:
    """Limit the native thread pools loaded in this process (OpenBLAS, OpenMP) to one
    thread each, for processes that share the cores with others doing the same (batch
    workers, the scorer's pair workers).

    A BLAS call that spreads over both cores of a 2-core machine in each of two workers
    oversubscribes them (OpenBLAS' threads spin while they wait). A pool loaded after the
    call keeps its default (numpy's is loaded with this module).
    """
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)


@lru_cache(maxsize=1)
def _controller() -> Any:
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


def blas_one_thread() -> AbstractContextManager[Any]:
    """A context in which BLAS runs on one thread: for many small matrix products (the
    scale bootstrap's), which OpenBLAS would otherwise spread over every core, and which
    then take 20x longer when the cores are busy (its threads spin while they wait). The
    controller is built once (about a millisecond per use after that)."""
    return cast(AbstractContextManager[Any], _controller().limit(limits=1, user_api="blas"))
