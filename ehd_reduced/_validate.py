"""Input validation shared by the public functions.

Every check raises :class:`ValueError` whose message names the parameter, the
value received and the allowed range, so that a bad call says what to change.
"""
from __future__ import annotations

import math
from numbers import Real

import numpy as np


def positive(name: str, value, *, unit: str = "") -> float:
    """Return ``value`` as float, requiring a finite number > 0."""
    v = _finite_scalar(name, value)
    if not v > 0.0:
        raise ValueError(f"{name} must be > 0{_u(unit)}; got {value!r}")
    return v


def nonnegative(name: str, value, *, unit: str = "") -> float:
    v = _finite_scalar(name, value)
    if v < 0.0:
        raise ValueError(f"{name} must be >= 0{_u(unit)}; got {value!r}")
    return v


def in_range(name: str, value, lo: float, hi: float, *, lo_open=False, hi_open=False) -> float:
    """Return ``value`` as float, requiring lo <= value <= hi (open ends as flagged)."""
    v = _finite_scalar(name, value)
    ok_lo = v > lo if lo_open else v >= lo
    ok_hi = v < hi if hi_open else v <= hi
    if not (ok_lo and ok_hi):
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        raise ValueError(f"{name} must lie in {lb}{lo:g}, {hi:g}{rb}; got {value!r}")
    return v


#: kappa = x_c / L: x runs over [-1/kappa, 1/kappa]. Outside this range the domain
#: or the grid spacing leave the floating-point range of the interpolants (measured:
#: kappa = 1e300 gave a NaN pressure drop, kappa = 5e-324 made 1/kappa infinite).
KAPPA_RANGE = (1e-12, 1e12)
#: the largest gap the solvers accept (an estimate made before solving): the flux
#: condition carries g^3 (g + 4 bb), so far larger gaps overflow double precision.
GAP_MAX = 1e12
#: the largest slip length over H: b/H = 1e12 is perfect slip to double precision
#: (the factor (g + bb) / (g + 4 bb) is 1/4 to 1e-12), and 4 b/H overflows near 4.5e307.
SLIP_MAX = 1e12


def kappa(value) -> float:
    """kappa in KAPPA_RANGE."""
    return in_range("kappa", value, *KAPPA_RANGE)


def finite(name: str, value) -> float:
    return _finite_scalar(name, value)


def integer(name: str, value, lo: int, hi: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer; got {value!r}")
    v = int(value)
    if v < lo or (hi is not None and v > hi):
        rng = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        raise ValueError(f"{name} must be an integer {rng}; got {value!r}")
    return v


def grid(name: str, x, *, lo: float | None = None, hi: float | None = None, min_points: int = 2) -> np.ndarray:
    """Return ``x`` as a float array, requiring finite, strictly increasing samples.

    With ``lo``/``hi`` the grid must start and end there (to 1e-12 relative).
    """
    arr = np.asarray(x, dtype=float)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a 1-D array of x samples; got shape {arr.shape}")
    if arr.size < min_points:
        raise ValueError(f"{name} must hold at least {min_points} points; got {arr.size}")
    if not np.all(np.isfinite(arr)):
        i = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise ValueError(f"{name} must be finite; {name}[{i}] = {arr[i]!r}")
    d = np.diff(arr)
    if np.any(d <= 0):
        i = int(np.flatnonzero(d <= 0)[0])
        raise ValueError(
            f"{name} must be strictly increasing; {name}[{i}] = {arr[i]!r} >= {name}[{i + 1}] = {arr[i + 1]!r}"
        )
    scale = max(abs(arr[0]), abs(arr[-1]), 1.0)
    if lo is not None and abs(arr[0] - lo) > 1e-12 * scale:
        raise ValueError(f"{name} must start at the inlet x = {lo:g}; got {arr[0]!r}")
    if hi is not None and abs(arr[-1] - hi) > 1e-12 * scale:
        raise ValueError(f"{name} must end at the outlet x = {hi:g}; got {arr[-1]!r}")
    return arr


def _finite_scalar(name, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (Real, np.floating, np.integer)):
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be a real number; got {value!r}") from None
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite; got {value!r}")
    return v


def _u(unit: str) -> str:
    return f" ({unit})" if unit else ""
