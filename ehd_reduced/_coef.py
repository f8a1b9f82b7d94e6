"""Coefficient functions xi(x) and b(x)/H given as numbers, callables or samples.

A :class:`Coefficient` evaluates the input anywhere on the domain. Samples are
interpolated: ``"pchip"`` (default; C1, monotone between samples, so steps do
not overshoot and a positive xi stays positive) or ``"linear"`` (kinks kept
exactly). Samples live on the output grid, which the Hermite-Simpson solver
uses as its own, so the interpolant is smooth inside every interval.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.interpolate import PchipInterpolator

from . import _validate as v

INTERPOLANTS = ("pchip", "linear")


@dataclass(frozen=True)
class Coefficient:
    name: str
    kind: str  # "constant", "callable" or "samples"
    value: float | None = None
    func: Callable | None = None
    xs: np.ndarray | None = None
    ys: np.ndarray | None = None
    interp: str = "pchip"
    _pchip: object = field(default=None, repr=False, compare=False)

    def __call__(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if self.kind == "constant":
            return np.full(x.shape, self.value)
        if self.kind == "callable":
            y = np.asarray(self.func(x), dtype=float)
            if y.shape != x.shape:
                y = np.broadcast_to(y, x.shape).astype(float)
            return y
        if self.interp == "linear":
            return np.interp(x, self.xs, self.ys)
        return self._pchip(x)


def coefficient(name: str, value, *, lo: float, hi: float, x=None, interp: str = "pchip",
                allow_zero: bool = False, lower: float | None = None, upper: float | None = None,
                check_grid: np.ndarray | None = None) -> Coefficient:
    """Build and validate a coefficient.

    Parameters
    ----------
    name : parameter name used in error messages ("xi", "b_over_H", ...).
    value : number, callable of x (vectorised), or samples on ``x``.
    lo, hi : the domain [-1/kappa, 1/kappa].
    x : sample grid, required when ``value`` is an array.
    allow_zero : whether 0 is allowed (b = 0 is no slip; xi must be > 0).
    lower, upper : optional inclusive bounds on the values.
    check_grid : for callables, where to evaluate the callable once to validate it.
    """
    if interp not in INTERPOLANTS:
        raise ValueError(f"interp must be one of {INTERPOLANTS}; got {interp!r}")
    if callable(value):
        c = Coefficient(name, "callable", func=value, interp=interp)
        probe = np.linspace(lo, hi, 257) if check_grid is None else check_grid
        try:
            vals = c(probe)
        except Exception as exc:  # a callable that cannot be evaluated on arrays
            raise ValueError(f"{name}: calling it on an array of x failed: {exc}") from exc
        _check_values(name, vals, probe, allow_zero, lower, upper)
        return c
    arr = np.asarray(value, dtype=float) if not np.isscalar(value) else None
    if arr is None or arr.ndim == 0:
        val = v.finite(name, value)
        _check_values(name, np.array([val]), None, allow_zero, lower, upper)
        return Coefficient(name, "constant", value=val, interp=interp)
    if x is None:
        raise ValueError(f"{name} is given as samples, so x (the sample grid) is required")
    xs = v.grid("x", x, lo=lo, hi=hi)
    if arr.shape != xs.shape:
        raise ValueError(f"{name} samples must match x: shape {arr.shape} vs x shape {xs.shape}")
    _check_values(name, arr, xs, allow_zero, lower, upper)
    pch = PchipInterpolator(xs, arr, extrapolate=True) if interp == "pchip" else None
    return Coefficient(name, "samples", xs=xs, ys=arr.copy(), interp=interp, _pchip=pch)


def _check_values(name, vals, xs, allow_zero, lower, upper):
    where = (lambda i: "" if xs is None else f" at x = {xs[i]:.6g}")
    bad = ~np.isfinite(vals)
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{name} must be finite; got {float(vals[i])!r}{where(i)}")
    if allow_zero:
        bad = vals < 0
        rng = ">= 0"
    else:
        bad = vals <= 0
        rng = "> 0"
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{name} must be {rng}; got {float(vals[i])!r}{where(i)}")
    if lower is not None and np.any(vals < lower):
        i = int(np.argmin(vals))
        raise ValueError(f"{name} must be >= {lower:g}; got {float(vals[i])!r}{where(i)}")
    if upper is not None and np.any(vals > upper):
        i = int(np.argmax(vals))
        raise ValueError(f"{name} must be <= {upper:g}; got {float(vals[i])!r}{where(i)}")
