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
    #: the domain [lo, hi] and the value bounds (allow_zero, lower, upper) it was validated for
    lo: float | None = None
    hi: float | None = None
    checked: tuple = field(default=(False, None, None), repr=False)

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
    value : number, callable of x (vectorised), samples on ``x``, or a
        :class:`Coefficient`. A Coefficient is returned as it is, after checking
        that it was built for the same domain [lo, hi] (and, for samples, the same
        ``interp``); its values are checked again only when they were validated
        against weaker bounds than ``allow_zero``, ``lower``, ``upper`` ask for.
    lo, hi : the domain [-1/kappa, 1/kappa].
    x : sample grid, required when ``value`` is an array.
    allow_zero : whether 0 is allowed (b = 0 is no slip; xi must be > 0).
    lower, upper : optional inclusive bounds on the values.
    check_grid : for callables, where to evaluate the callable once to validate it.
    """
    if interp not in INTERPOLANTS:
        raise ValueError(f"interp must be one of {INTERPOLANTS}; got {interp!r}")
    checked = (allow_zero, lower, upper)
    if isinstance(value, Coefficient):
        return _reuse(name, value, lo, hi, interp, checked, check_grid)
    if callable(value):
        c = Coefficient(name, "callable", func=value, interp=interp, lo=lo, hi=hi, checked=checked)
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
        return Coefficient(name, "constant", value=val, interp=interp, lo=lo, hi=hi, checked=checked)
    if x is None:
        raise ValueError(f"{name} is given as samples, so x (the sample grid) is required")
    xs = v.grid("x", x, lo=lo, hi=hi)
    if arr.shape != xs.shape:
        raise ValueError(f"{name} samples must match x: shape {arr.shape} vs x shape {xs.shape}")
    _check_values(name, arr, xs, allow_zero, lower, upper)
    pch = PchipInterpolator(xs, arr, extrapolate=True) if interp == "pchip" else None
    return Coefficient(name, "samples", xs=xs, ys=arr.copy(), interp=interp, _pchip=pch, lo=lo, hi=hi,
                       checked=checked)


def _implies(have, want) -> bool:
    """Whether values validated for bounds ``have`` also satisfy bounds ``want``
    (each (allow_zero, lower, upper))."""
    (z0, l0, u0), (z1, l1, u1) = have, want
    return ((z1 or not z0) and (l1 is None or (l0 is not None and l0 >= l1))
            and (u1 is None or (u0 is not None and u0 <= u1)))


def _reuse(name, c: Coefficient, lo, hi, interp, checked, check_grid) -> Coefficient:
    """``c`` itself, if it was built for the domain [lo, hi] (constants fit any domain)
    and validated for bounds at least as strict as ``checked``; else ValueError."""
    if c.kind != "constant":
        scale = max(abs(lo), abs(hi), 1.0)
        if c.lo is None or c.hi is None or abs(c.lo - lo) > 1e-12 * scale or abs(c.hi - hi) > 1e-12 * scale:
            raise ValueError(f"{name}: the coefficient was built for the domain [{c.lo}, {c.hi}], "
                             f"not [{lo:g}, {hi:g}]")
        if c.kind == "samples" and c.interp != interp:
            raise ValueError(f"{name}: the coefficient's samples are interpolated by {c.interp!r}, "
                             f"not {interp!r}")
    if not _implies(c.checked, checked):
        if c.kind == "constant":
            _check_values(name, np.array([c.value]), None, *checked)
        elif c.kind == "samples":
            _check_values(name, c.ys, c.xs, *checked)
        else:
            probe = np.linspace(lo, hi, 257) if check_grid is None else check_grid
            _check_values(name, c(probe), probe, *checked)
    return c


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
