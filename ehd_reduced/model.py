"""The reduced model's equations (derived here, not copied from the paper).

Lubrication flow in a slit of dimensionless height g(x) (the gap, deformed
height over H), Navier slip bb = b/H on the bottom wall, no slip on top:

    v_x(x, y) = (1/2) p'(x) [y^2 - g^2 (y + bb) / (g + bb)]

satisfies v_x(g) = 0 and v_x(0) = bb dv_x/dy(0). The flux condition
int_0^g v_x dy = 1 gives

    -p' g^3 (g + 4 bb) / (12 (g + bb)) = 1,  i.e.  p' = f = -12 (g + bb) / (g^3 (g + 4 bb)).

The layer is Winkler-like: h = -xi p, so g = 1 - phi0 h / gamma = 1 + a xi p
with a = phi0 / gamma. Bottom-wall shear dv_x/dy(0) = 6 / (g (g + 4 bb)).

Checks: rigid no-slip (a = 0) gives p' = -12 and a drop of 24/kappa; a uniform
layer without slip gives (1 + a p)^4 = (1 + a p0)^4 + 48 a (1/kappa - x).
"""
from __future__ import annotations

import numpy as np


def gap(p, xi, a):
    """g = 1 + a xi p."""
    return 1.0 + a * xi * p


def dpdx_of_gap(g, bb):
    """p' = -12 (g + bb) / (g^3 (g + 4 bb))."""
    return -12.0 * (g + bb) / (g**3 * (g + 4.0 * bb))


def rhs(p, xi, bb, a):
    """dp/dx for pressure p at points with layer profile xi and slip bb."""
    return dpdx_of_gap(gap(p, xi, a), bb)


def drhs_dp(p, xi, bb, a):
    """d(dp/dx)/dp = a xi * 36 (g + 2 bb)^2 / (g^4 (g + 4 bb)^2)."""
    g = gap(p, xi, a)
    return a * xi * 36.0 * (g + 2.0 * bb) ** 2 / (g**4 * (g + 4.0 * bb) ** 2)


def rhs_and_derivative(p, xi, bb, a):
    """(dp/dx, d(dp/dx)/dp) together, sharing the common factors."""
    g = 1.0 + a * xi * p
    q = g + 4.0 * bb
    g3 = g**3
    f = -12.0 * (g + bb) / (g3 * q)
    s = (g + 2.0 * bb) / (g * g * q)
    return f, 36.0 * a * xi * s * s


def bottom_shear(g, bb):
    """dv_x/dy at y = 0: 6 / (g (g + 4 bb))."""
    return 6.0 / (g * (g + 4.0 * bb))


def uniform_noslip_pressure(x, *, a, p0_bar, x_out):
    """Closed form for xi = 1, b = 0: (1 + a p)^4 = (1 + a p0)^4 + 48 a (x_out - x)."""
    x = np.asarray(x, dtype=float)
    if a == 0.0:
        return p0_bar + 12.0 * (x_out - x)
    return (((1.0 + a * p0_bar) ** 4 + 48.0 * a * (x_out - x)) ** 0.25 - 1.0) / a


def frozen_guess(x, xi, bb, *, a, p0_bar, x_out):
    """A starting pressure for Newton: the uniform closed form with the local a*xi,
    with the no-slip gradient reduced by the local slip factor."""
    ax = a * np.asarray(xi, dtype=float)
    g0 = 1.0 + ax * p0_bar
    g0 = np.maximum(g0, 1e-3)
    slip = (1.0 + bb) / (1.0 + 4.0 * bb)
    arg = g0**4 + 48.0 * ax * slip * (x_out - np.asarray(x, dtype=float))
    with np.errstate(divide="ignore", invalid="ignore"):
        p = np.where(ax > 1e-12, (np.maximum(arg, 1e-12) ** 0.25 - 1.0) / np.where(ax > 1e-12, ax, 1.0),
                     p0_bar + 12.0 * slip * (x_out - np.asarray(x, dtype=float)))
    return p


def uniform_slip_potential(g, bb):
    """The potential of the uniform layer with constant slip::

        Phi(g) = int g^3 (g + 4 bb) / (g + bb) dg
               = g^4/4 + bb g^3 - (3/2) bb^2 g^2 + 3 bb^3 g - 3 bb^4 ln(g + bb).

    For xi = 1 and constant bb the ODE reads dPhi(g)/dx = -12 a."""
    g = np.asarray(g, dtype=float)
    return g**4 / 4 + bb * g**3 - 1.5 * bb**2 * g**2 + 3 * bb**3 * g - 3 * bb**4 * np.log(g + bb)


def uniform_slip_pressure(x, *, a, p0_bar, bb, x_out):
    """Closed form for xi = 1 and constant slip bb: Phi(g(x)) = Phi(g_out) + 12 a (x_out - x),
    solved for g by Newton's method (Phi is increasing), then p = (g - 1) / a."""
    x = np.asarray(x, dtype=float)
    g_out = 1.0 + a * p0_bar
    target = uniform_slip_potential(g_out, bb) + 12.0 * a * (x_out - x)
    g = (g_out**4 + 48.0 * a * (x_out - x)) ** 0.25
    for _ in range(100):
        step = (uniform_slip_potential(g, bb) - target) / (g**3 * (g + 4 * bb) / (g + bb))
        g = g - step
        if np.abs(step).max() < 1e-15 * np.abs(g).max():
            break
    return (g - 1.0) / a
