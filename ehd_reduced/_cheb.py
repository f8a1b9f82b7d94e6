"""Chebyshev tools on an interval [a, b]: Lobatto points, differentiation,
coefficients, barycentric interpolation and integration.

Points are ordered from a to b (x_0 = a, x_{n-1} = b). Formulas from
Trefethen, "Spectral Methods in MATLAB" (SIAM 2000), ch. 6, and Berrut &
Trefethen, SIAM Review 46 (2004), for barycentric interpolation.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.polynomial import chebyshev as C
from scipy.fft import dct

from .errors import UnresolvedError


@lru_cache(maxsize=64)
def _ref(n: int):
    """Reference Lobatto points t in [-1, 1] (ascending), diff matrix, weights."""
    k = np.arange(n)
    t = -np.cos(np.pi * k / (n - 1))
    c = np.ones(n)
    c[0] = c[-1] = 2.0
    c *= (-1.0) ** k
    T = t[:, None] - t[None, :]
    D = np.outer(c, 1.0 / c) / (T + np.eye(n))
    D -= np.diag(D.sum(axis=1))
    w = (-1.0) ** k * np.ones(n)
    w[0] *= 0.5
    w[-1] *= 0.5
    for arr in (t, D, w):
        arr.setflags(write=False)
    return t, D, w


def points(n: int, a: float, b: float) -> np.ndarray:
    t = _ref(n)[0]
    return 0.5 * (a + b) + 0.5 * (b - a) * t


def diffmat(n: int, a: float, b: float) -> np.ndarray:
    return _ref(n)[1] * (2.0 / (b - a))


def coeffs(values: np.ndarray) -> np.ndarray:
    """Chebyshev coefficients of the interpolant through Lobatto-point values."""
    n = values.shape[0]
    if n == 1:
        return values.copy()
    # values are ordered from t = -1 to 1; the DCT-I wants cos(pi k/(n-1)) ordering (t from 1 to -1)
    c = dct(values[::-1], type=1) / (n - 1)
    c[0] *= 0.5
    c[-1] *= 0.5
    return c


def tail(values: np.ndarray) -> float:
    """Size of the last eighth of the coefficients relative to the largest one (resolution check)."""
    c = np.abs(coeffs(values))
    scale = max(c.max(), 1e-300)
    m = max(2, c.size // 8)
    return float(c[-m:].max() / scale)


def interp(values: np.ndarray, a: float, b: float, x: np.ndarray) -> np.ndarray:
    """Barycentric interpolation of Lobatto-point values at x (inside [a, b])."""
    n = values.shape[0]
    x = np.asarray(x, dtype=float)
    # in chunks of points, so that the (points x n) work matrices stay near _CHUNK entries
    # (unchunked, 1e7 points at n = 65 took 21.5 GB)
    rows = max(1, _CHUNK // n)
    if x.ndim == 1 and x.size > rows:
        out = np.empty(x.size)
        for i in range(0, x.size, rows):
            out[i:i + rows] = _interp(values, a, b, x[i:i + rows])
        return out
    return _interp(values, a, b, x)


_CHUNK = 1 << 18  # entries of one chunk's work matrix (2 MB)


def _interp(values, a, b, x):
    n = values.shape[0]
    t, _, w = _ref(n)
    s = (2.0 * x - (a + b)) / (b - a)
    d = s[..., None] - t
    exact = d == 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        q = w / d
        out = (q @ values) / q.sum(axis=-1)
    hit = exact.any(axis=-1)
    if np.any(hit):
        out = np.asarray(out)
        out[hit] = values[np.argmax(exact[hit], axis=-1)]
    return out


def cumint_from_right(values: np.ndarray, a: float, b: float) -> np.ndarray:
    """Values at the Lobatto points of int_x^b f(s) ds, f given at the points."""
    c = coeffs(values)
    ci = C.chebint(c, lbnd=1.0) * (0.5 * (b - a))  # antiderivative zero at t = 1 (x = b)
    t = _ref(values.shape[0])[0]
    return -C.chebval(t, ci)


class Piecewise:
    """A function held as Chebyshev interpolants on adjacent intervals."""

    def __init__(self, pieces):
        self.pieces = sorted(pieces, key=lambda t: t[0])
        self._starts = np.array([pc[0] for pc in self.pieces])

    @property
    def size(self) -> int:
        return sum(pc[2].size for pc in self.pieces)

    def __call__(self, x):
        x = np.asarray(x, dtype=float)
        flat = x.ravel()
        out = np.empty_like(flat)
        k = np.clip(np.searchsorted(self._starts, flat, side="right") - 1, 0, len(self.pieces) - 1)
        for j in np.unique(k):
            m = k == j
            xa, xb, vals = self.pieces[j]
            out[m] = interp(vals, xa, xb, flat[m])
        return out.reshape(x.shape)

    def derivative(self) -> "Piecewise":
        return Piecewise([(xa, xb, diffmat(vals.size, xa, xb) @ vals) for xa, xb, vals in self.pieces])

    def integral_from_right(self) -> "Piecewise":
        """x -> int_x^b f, b the right end of the last interval."""
        out, offset = [], 0.0
        for xa, xb, vals in reversed(self.pieces):
            ci = cumint_from_right(vals, xa, xb) + offset
            out.append((xa, xb, ci))
            offset = ci[0]
        return Piecewise(out)


def adapt(fn, a: float, b: float, tol: float = 1e-14, n_max: int = 1025, depth: int = 0) -> Piecewise:
    """Chebyshev interpolants of a vectorised ``fn`` on [a, b], refined until the
    coefficient tail is below ``tol`` (relative), splitting intervals as needed; a function
    still unresolved after 14 halvings raises :class:`ehd_reduced.errors.UnresolvedError`
    (a ValueError carrying the interval: a step, a kink or a singularity lies in it)."""
    n = 17
    while n <= n_max:
        vals = np.asarray(fn(points(n, a, b)), dtype=float)
        if not np.all(np.isfinite(vals)):
            raise ValueError(f"function is not finite on [{a:g}, {b:g}]")
        if tail(vals) < tol:
            return Piecewise([(a, b, vals)])
        n = 2 * n - 1
    if depth >= 14:
        raise UnresolvedError(a, b)  # a ValueError with the interval (a, b)
    m = 0.5 * (a + b)
    left = adapt(fn, a, m, tol, n_max, depth + 1)
    right = adapt(fn, m, b, tol, n_max, depth + 1)
    return Piecewise(left.pieces + right.pieces)
