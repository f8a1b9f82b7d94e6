"""The film across the span (ehd_reduced.layer.SpanFilm, span_coupled; solve(..., film="span")):
the Reynolds equation over the channel's plane against closed forms, its convergence order,
its narrow-channel limit (the width-averaged film) and the 3D reference it was built for."""
import csv
import math
from pathlib import Path

import numpy as np
import pytest

import ehd_reduced as er
from ehd_reduced import cases
from ehd_reduced import extended as ex
from ehd_reduced import layer as ly

ROOT = Path(__file__).resolve().parents[1]


def _grid(n, m):
    x = np.linspace(-5.0, 5.0, n)
    z = 0.5 - 0.5 * np.cos(np.linspace(0.0, np.pi, m))  # graded to the midplane and the side wall
    return x, z


def test_separable_conductance_gives_the_closed_form():
    """c = a(x) b(z): p is uniform across the span and p(x) = int_x^5 12 / (a b_mean) (closed form
    for a = 2 + sin x, b = 1 + 3 z^4: b_mean = 8/5); FV error second order in x."""
    errs = []
    for k, n in enumerate((101, 201, 401)):
        x, z = _grid(n, 8 * 2 ** k + 1)
        c = (2.0 + np.sin(x))[:, None] * (1.0 + 3.0 * z ** 4)[None, :]
        p = ly.SpanFilm(x, z, W=3.0).pressure(c, np.ones(n))
        assert np.ptp(p, axis=1).max() < 1e-11 * p.max()
        # int 12 / ((2 + sin t) 8/5) dt, antiderivative of 1/(2 + sin t): (2/sqrt 3) atan((2 tan(t/2) + 1)/sqrt 3),
        # continuous across t = +-pi by adding the branch count
        def F(t):
            k = np.floor((t + np.pi) / (2 * np.pi))
            return (2 / math.sqrt(3)) * (np.arctan((2 * np.tan(t / 2) + 1) / math.sqrt(3)) + np.pi * k)
        exact = 12.0 / 1.6 * (F(5.0) - F(x))
        errs.append(np.abs(p[:, 0] - exact).max() / exact.max())
    order = [math.log2(errs[i] / errs[i + 1]) for i in range(2)]
    assert errs[-1] < 2e-3
    assert all(1.8 < o < 2.2 for o in order), (errs, order)


def test_non_separable_conductance_converges_at_second_order():
    """A bulged side strip whose height varies along x: the midplane pressure converges at
    order 2 on refining x and zeta together (Richardson against the finest of four grids)."""
    def mid(n, m):
        x, z = _grid(n, m)
        A = 1.5 * (1 - np.tanh(x))[:, None]
        g = 1.0 + A * (1.0 + 20.0 * np.exp(-((1.0 - z) / 0.08) ** 2))[None, :]
        p = ly.SpanFilm(x, z, W=5.0).pressure(g ** 3, g[:, -1])
        return np.interp(np.linspace(-5, 5, 11), x, p[:, 0])
    ps = [mid(40 * 2 ** k + 1, 12 * 2 ** k + 1) for k in range(4)]
    d = [np.abs(ps[k] - ps[k + 1]).max() for k in range(3)]
    order = [math.log2(d[k] / d[k + 1]) for k in range(2)]
    assert all(1.7 < o < 2.3 for o in order), (d, order)
    assert np.ptp(ps[-1]) > 1.0  # a real pressure field, not a trivial one


def test_side_wall_strip_comes_off_the_outer_columns():
    x, z = _grid(5, 9)
    film = ly.SpanFilm(x, z, W=1.0, side_wall=0.01)
    g_e = np.array([1.0, 5.0, 20.0, 50.0, 80.0])
    w = film.column_widths(g_e)
    assert np.allclose(w.sum(1), 1.0 - 0.01 * g_e, rtol=0, atol=1e-14)
    assert np.all(w >= 0) and np.allclose(w[:, 0], film.wz[0])  # the midplane column is untouched
    with pytest.raises(ValueError, match="increasing"):
        ly.SpanFilm(x[::-1], z, W=1.0)


def _fig3b_table2(width, film):
    res = cases.run("fig3b", "table2")
    return er.solve(res.xi_at, res.b_over_H_at, gamma=res.gamma, kappa=res.kappa, phi0=res.phi0, p0_bar=res.p0_bar,
                    x=res.x, layer="extended", beta=res.beta, nu=0.49, width=width, sides="free", film=film,
                    estimate=False)


def test_narrow_channel_limit_is_the_width_averaged_film():
    """The span film tends to the averaged one as the span-wise conductance grows (W / x_c -> 0 in
    its Reynolds equation): 1.5 %, 0.34 %, 0.06 % of max p at W x 0.3, 0.1, 0.03 (then the FV's
    own discretisation error, 4e-4, on the layer's 211 nodes), 3.6 % at the true W = L."""
    res = cases.run("fig3b", "table2")
    kappa, beta, W = res.kappa, res.beta, 1.0 / res.kappa
    delta = lambda z: (beta / kappa) * res.xi_at(z)  # noqa: E731
    lay = ex.discrete_layer(delta, kappa, 0.49, "rollers", 4, 0.1, 0.25)
    nodes = lay.mesh.nodes
    r = delta(nodes) / W
    sec = ex.cross_section(float(r.min()), float(r.max()), 0.49, "free", 8)
    kw = dict(section=sec, delta=lambda z: delta(z) / W, width_over_H=1.0 / res.gamma)
    aw = res.phi0 / res.gamma * kappa / beta
    avg = ly.coupled(lay, res.b_over_H_at, a_w=aw, p0_bar=res.p0_bar, p_guess=np.full(len(nodes), res.p0_bar), **kw)
    out = {}
    for scale in (0.03, 1.0):
        P, zeta, steps, first = ly.span_coupled(lay, res.b_over_H_at, a_w=aw, p0_bar=res.p0_bar, W=W * scale,
                                                p_start=avg.p, **kw)
        out[scale] = np.abs(P[:, 0] - avg.p).max() / np.abs(avg.p).max()
        # the fixed point: the film on the gap that P makes is P again
        S = sec.shape(delta(nodes) / W)[:, sec.z >= -1e-12]
        g = 1.0 + aw * lay.solve(P) * S
        film = ly.SpanFilm(nodes, zeta, W * scale, side_wall=ly.C_SIDE_WALL * res.gamma)
        assert np.abs(res.p0_bar + film.pressure(g ** 3, g[:, -1]) - P).max() < 1e-6 * np.abs(P).max()
    assert out[0.03] < 1e-3, out
    assert out[1.0] > 0.03, out


def test_span_film_meets_the_3d_reference_where_the_averaged_film_misses():
    """fig3b Table II at W = L, free sides (validation/runs, dolfinx Navier-Stokes, fine level):
    the side strips bulge to 8x the midplane gap and carry most of the flux, and the flow
    between them and the middle costs pressure; the averaged film misses by 3.4 % of the max
    gap at the inlet, the span film meets it within 0.5 %."""
    rows = list(csv.DictReader(open(ROOT / "validation/runs/fig3b-table2-wL-fine/gap_midplane.csv")))
    x = np.array([float(r["x"]) for r in rows])
    g3 = np.array([float(r["gap_3d"]) for r in rows])
    errs = {f: np.abs(_fig3b_table2(1.0, f).gap_at(x) - g3).max() / g3.max() for f in ex.FILMS}
    assert errs["span"] < 0.005 and errs["averaged"] > 0.03, errs


def test_span_film_settings_and_refusals():
    r = _fig3b_table2(0.1, "span")
    assert r.layer_model["film"] == "span" and r.layer_model["span_steps"] >= 1
    assert "across the span" in r.message
    assert np.all(np.isfinite(r.dpdx)) and np.all(r.dpdx < 0)
    with pytest.raises(ValueError, match="model='product-span' does not apply to the 2D slit"):  # it has no span
        er.solve(1.0, 0.0, gamma=2e-4, kappa=0.2, phi0=0.3, p0_bar=1.0, layer="extended", beta=0.02, nu=0.45,
                 film="span")
    with pytest.raises(ValueError, match="film must be one of 'averaged', 'span'"):
        _fig3b_table2(0.1, "reynolds")


def test_newton_stops_when_the_guess_already_solves_the_film():
    """A uniform layer on rollers under a nearly uniform pressure (a gap of 1500 H: the film
    drops almost no pressure) is Winkler's uniaxial compression exactly; its Winkler start is
    the solution to round-off, where a line search can gain nothing (this raised "did not
    converge in 50 iterations" at a residual of 2e-16)."""
    kw = dict(gamma=2e-4, kappa=0.2, phi0=0.3, p0_bar=1.0)
    ext = er.solve(1.0, 0.0, layer="extended", beta=0.02, nu=0.45, **kw)
    wink = er.solve(1.0, 0.0, **kw)
    assert ext.newton_iterations <= 1
    assert np.abs(ext.gap - wink.gap).max() < 1e-9 * wink.gap.max()
