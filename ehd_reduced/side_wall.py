"""The no-slip side wall's flux deficit in a thin film: c(b/h), the width (over the local gap h) of
the strip whose flux a rigid side wall takes away, with Navier slip b on the bottom wall. One
place for both the 3D film (ehd3d.lubrication, pointwise with the slip) and the reduced model's
films at finite width (ehd_reduced.layer, the no-slip value C_NO_SLIP).

The inner problem (a semi-infinite strip 0 < y < h, z' > 0 from the wall: mu lap u = grad p,
u = 0 at z' = 0 and at y = h, Navier slip at y = 0) has the solution u_inf(y) - sum_n a_n
phi_n(y) exp(-t_n z'/h) with phi_n = sin(t_n (1 - y/h)), tan t_n = -t_n b/h; the flux lost to
the wall is that of a strip of width c(b/h) h,

    c(beta) = sum_n a_n <1, phi_n> / (t_n q_inf),   c(0) = 0.3151 (96/pi^5 sum_odd n^-5,
    the classical 1 - 0.630 h/w of a wide duct of width w), c(inf) = 0.6302,

exact up to exp(-pi W/h) for a duct of uniform h. numpy only.
"""
from __future__ import annotations

import numpy as np


def side_wall_coefficient(beta, terms: int = 200, bisections: int = 50) -> np.ndarray:
    """Width of the no-slip side wall's flux deficit over h, c(b/h) (module docstring).

    The roots of tan t = -beta t, t_n = n pi - delta_n with tan delta = beta (n pi - delta),
    by bisection on delta in [0, pi/2); the integrals in closed form (s = 1 - y/h):
    u_inf = (2 - A) s - s^2 (A = 1/(1 + beta)), <phi, phi> = 1/2 - sin 2t / 4t,
    <1, phi> = (1 - cos t)/t, <s, phi> = (sin t - t cos t)/t^2,
    <s^2, phi> = -cos t / t + 2 sin t / t^2 + 2 (cos t - 1)/t^3. Terms fall as t^-5: 200
    terms leave 1e-10 of c, 50 bisections 1e-15 of pi/2 (one call on 161 wall nodes: 30 ms)."""
    beta = np.atleast_1d(np.asarray(beta, dtype=float))
    if np.any(beta < 0) or not np.all(np.isfinite(beta)):
        raise ValueError("side_wall_coefficient: b/h must be finite and >= 0")
    n = np.arange(1, terms + 1, dtype=float)[None, :]
    b = beta[:, None]
    lo = np.zeros((beta.size, terms))
    hi = np.full_like(lo, np.pi / 2)
    for _ in range(bisections):
        mid = 0.5 * (lo + hi)
        f = np.tan(mid) - b * (n * np.pi - mid)
        lo = np.where(f < 0, mid, lo)
        hi = np.where(f < 0, hi, mid)
    t = n * np.pi - 0.5 * (lo + hi)
    t = np.where(b == 0, n * np.pi, t)
    A = 1.0 / (1.0 + b)
    st, ct = np.sin(t), np.cos(t)
    norm = 0.5 - np.sin(2 * t) / (4 * t)
    one = (1 - ct) / t
    i1 = (st - t * ct) / t**2
    i2 = -ct / t + 2 * st / t**2 + 2 * (ct - 1) / t**3
    a = ((2 - A) * i1 - i2) / norm
    q_inf = (2 - A[:, 0]) / 2 - 1.0 / 3.0
    return (a * one / t).sum(axis=1) / q_inf


#: c(0) in closed form, 96/pi^5 sum over odd n of n^-5 (to 1e-17: the tail beyond 19999 is 1e-18);
#: the series above gives it to 1e-12 (tests/test_side_wall.py); microseconds at import
C_NO_SLIP = float(96.0 / np.pi**5 * np.sum(np.arange(1.0, 20000.0, 2.0) ** -5))  # 0.31512443814...
