"""Flow and solid fields of a forward solution, in closed form.

With g the gap, bb = b/H, p' = dp/dx and K = g^2 / (g + bb)::

    v_x(x, y)   = (1/2) p' [y^2 - K (y + bb)]
    dv_x/dy     = (1/2) p' [2 y - K]
    v_y(x, y)   = -d/dx int_0^y v_x dy'                       (continuity, v_y(x, 0) = 0)
                = -(1/2) p'' [y^3/3 - K (y^2/2 + bb y)] + (1/2) p' [K' (y^2/2 + bb y) + K bb' y]
    dv_x/dx     = (1/2) p'' [y^2 - K (y + bb)] - (1/2) p' [K' (y + bb) + K bb']

and in the layer u_ybar = (xi - ybar) p, so u_ybar*/Delta* = (phi0/beta) (1 - eta) p
with eta = ybar/xi in [0, 1] across the layer (0 at the interface). p'' , K'
and bb' are second-order finite differences of the exact p', K, bb on a fine
grid (``n_fine`` points), so v_y and dv_x/dx carry an O(h^2) error; v_x and
dv_x/dy are exact to the solver's accuracy.

For an extended-layer solution (``solve(..., layer="extended")``) the gap is its
midplane gap and p' its film's (uniform across the span); ``solid_field`` is Winkler's
closed form and refuses it.

Coordinates: x dimensionless (units x_c = kappa L), y in units of H, velocities
v_x in units of Q/H and v_y in units of Q/(kappa L), as in the paper.
"""
from __future__ import annotations

import numpy as np

from . import _validate as v
from . import model
from .forward import ForwardResult


def _extended(res):
    return res.method == "extended-layer"


def _gap_and_dp(res, x):
    """The gap and p' at x: Winkler's closed relations, or the extended layer's solution (its
    midplane gap; p', uniform across the span, from its film: at finite width the midplane
    carries more or less than the mean flux)."""
    bb = res.b_over_H_at(x)
    if _extended(res):
        return res.gap_at(x), np.interp(x, res.x, res.dpdx), bb
    g = model.gap(res.pressure_at(x), res.xi_at(x), res.a)
    return g, model.dpdx_of_gap(g, bb), bb


def _profiles(res: ForwardResult, x, n_fine=4001):
    x = np.asarray(x, dtype=float)
    lo, hi = -1.0 / res.kappa, 1.0 / res.kappa
    xf = np.linspace(lo, hi, n_fine)
    g, dp, bb = _gap_and_dp(res, xf)
    K = g**2 / (g + bb)
    d2p = np.gradient(dp, xf, edge_order=2)
    dK = np.gradient(K, xf, edge_order=2)
    dbb = np.gradient(bb, xf, edge_order=2)
    at = {name: np.interp(x, xf, arr) for name, arr in
          dict(d2p=d2p, dK=dK, dbb=dbb).items()}
    ge, dpe, be = _gap_and_dp(res, x)
    return dict(g=ge, bb=be, dp=dpe, K=ge**2 / (ge + be), **at)


def flow_field(res: ForwardResult, nx: int = 201, ny: int = 41):
    """Velocity and shear rate on a grid that fills the deformed channel.

    Returns a dict of 2-D arrays (ny, nx): ``X``, ``Y`` (y = eta g(x), eta in
    [0, 1]), ``vx``, ``vy``, ``shear`` (dv_x/dy), ``ext`` (dv_x/dx).
    """
    nx = v.integer("nx", nx, 2)
    ny = v.integer("ny", ny, 2)
    x = np.linspace(-1.0 / res.kappa, 1.0 / res.kappa, nx)
    pr = _profiles(res, x)
    eta = np.linspace(0.0, 1.0, ny)[:, None]
    Y = eta * pr["g"]
    X = np.broadcast_to(x, Y.shape).copy()
    dp, K, bb, d2p, dK, dbb = (pr[k] for k in ("dp", "K", "bb", "d2p", "dK", "dbb"))
    vx = 0.5 * dp * (Y**2 - K * (Y + bb))
    shear = 0.5 * dp * (2.0 * Y - K)
    vy = -0.5 * d2p * (Y**3 / 3.0 - K * (Y**2 / 2.0 + bb * Y)) + 0.5 * dp * (dK * (Y**2 / 2.0 + bb * Y) + K * dbb * Y)
    ext = 0.5 * d2p * (Y**2 - K * (Y + bb)) - 0.5 * dp * (dK * (Y + bb) + K * dbb)
    return dict(X=X, Y=Y, vx=vx, vy=vy, shear=shear, ext=ext)


def centreline(res: ForwardResult, x=None):
    """Centre-line (y = g/2) velocity and extensional rate, and bottom shear, along x.

    Returns a dict of 1-D arrays: ``x``, ``y`` (= g/2), ``vx``, ``ext`` (dv_x/dx at
    y = g/2), ``shear_bottom`` (dv_x/dy at y = 0), ``p``.
    """
    x = res.x if x is None else v.grid("x", x)
    pr = _profiles(res, x)
    y = 0.5 * pr["g"]
    dp, K, bb, d2p, dK, dbb = (pr[k] for k in ("dp", "K", "bb", "d2p", "dK", "dbb"))
    vx = 0.5 * dp * (y**2 - K * (y + bb))
    ext = 0.5 * d2p * (y**2 - K * (y + bb)) - 0.5 * dp * (dK * (y + bb) + K * dbb)
    shear = 0.5 * dp * (-K) if _extended(res) else model.bottom_shear(pr["g"], bb)  # dv_x/dy at y = 0
    return dict(x=np.asarray(x, dtype=float), y=y, vx=vx, ext=ext, shear_bottom=shear, p=res.pressure_at(x))


def solid_field(res: ForwardResult, beta: float, nx: int = 201, neta: int = 21):
    """Vertical displacement over local thickness, u_ybar*/Delta* = (phi0/beta)(1 - eta) p.

    Parameters
    ----------
    beta : the layer's thickness ratio max Delta / L used with this solution.

    Returns a dict of 2-D arrays (neta, nx): ``X``, ``ETA`` (ybar/xi, 0 at the
    interface, 1 at the platform), ``YBAR`` (ybar in units of max Delta), ``ratio``.
    """
    if _extended(res):
        raise ValueError("solid_field is the Winkler layer's closed form, u = (xi - ybar) p; the extended "
                         "layer's displacement is not a closed form (its surface: res.gap, res.h)")
    beta = v.positive("beta", beta)
    x = np.linspace(-1.0 / res.kappa, 1.0 / res.kappa, v.integer("nx", nx, 2))
    eta = np.linspace(0.0, 1.0, v.integer("neta", neta, 2))[:, None]
    p = res.pressure_at(x)
    xi = res.xi_at(x)
    ratio = (res.phi0 / beta) * (1.0 - eta) * p
    X = np.broadcast_to(x, ratio.shape).copy()
    return dict(X=X, ETA=np.broadcast_to(eta, ratio.shape).copy(), YBAR=eta * xi, ratio=ratio)
