"""Forward solver: closed forms, convergence orders, agreement between methods, error
estimates, parameter ranges."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ehd_reduced import ChannelClosedError, ConvergenceError, model, solve

GAMMA, KAPPA = 2e-4, 0.2
PHI0 = 2.846e-6  # Table I, beta = 0.02
A = PHI0 / GAMMA
X_OUT = 1.0 / KAPPA


def rel_err(p, ref):
    return np.abs(p - ref).max() / np.abs(ref).max()


def test_rigid_limit_gives_poiseuille_drop():
    # a -> 0: p' = -12 exactly, the drop over the length 2/kappa is 24/kappa
    r = solve(1.0, 0.0, gamma=GAMMA, kappa=KAPPA, phi0=1e-20, p0_bar=0.0)
    assert r.pressure_drop == pytest.approx(24.0 / KAPPA, rel=1e-9)
    # the pressure itself is linear: p = 12 (1/kappa - x)
    np.testing.assert_allclose(r.p, 12.0 * (X_OUT - r.x), rtol=1e-9, atol=1e-9)


def test_rigid_limit_with_uniform_slip():
    # p' = -12 (1 + bb) / (1 + 4 bb) in a rigid channel
    bb = 0.7
    r = solve(1.0, bb, gamma=GAMMA, kappa=KAPPA, phi0=1e-20, p0_bar=1.0)
    assert r.pressure_drop == pytest.approx(24.0 / KAPPA * (1 + bb) / (1 + 4 * bb), rel=1e-9)


@pytest.mark.parametrize("method", ["auto", "chebyshev", "hermite-simpson", "ivp"])
@pytest.mark.parametrize("p0_bar", [35.0, 137.0, -20.0])
def test_uniform_layer_closed_form(method, p0_bar):
    # (1 + a p)^4 = (1 + a p0)^4 + 48 a (1/kappa - x)
    r = solve(1.0, 0.0, gamma=GAMMA, kappa=KAPPA, phi0=PHI0, p0_bar=p0_bar, method=method)
    exact = model.uniform_noslip_pressure(r.x, a=A, p0_bar=p0_bar, x_out=X_OUT)
    assert rel_err(r.p, exact) < 1e-10
    assert np.isfinite(r.error_estimate) and r.error_estimate > 0


@pytest.mark.parametrize("method", ["auto", "chebyshev", "ivp"])
@pytest.mark.parametrize("bb", [0.3, 1.0, 10.0])
def test_uniform_layer_constant_slip_closed_form(method, bb):
    # Phi(g) = Phi(g_out) + 12 a (1/kappa - x), Phi from integrating g^3 (g + 4 bb)/(g + bb)
    r = solve(1.0, bb, gamma=GAMMA, kappa=KAPPA, phi0=PHI0, p0_bar=35.0, method=method)
    exact = model.uniform_slip_pressure(r.x, a=A, p0_bar=35.0, bb=bb, x_out=X_OUT)
    assert rel_err(r.p, exact) < 1e-10


def test_constant_xi_scales_a():
    # a constant xi = c acts as a -> a c
    c = 0.37
    r = solve(c, 0.0, gamma=GAMMA, kappa=KAPPA, phi0=PHI0, p0_bar=50.0)
    exact = model.uniform_noslip_pressure(r.x, a=A * c, p0_bar=50.0, x_out=X_OUT)
    assert rel_err(r.p, exact) < 1e-10


def _order(method, ns, **kw):
    errs = []
    for n in ns:
        x = np.linspace(-X_OUT, X_OUT, n)
        opts = dict(kw, n=n) if method == "fd-newton" else kw
        r = solve(1.0, 1.0, gamma=GAMMA, kappa=KAPPA, phi0=PHI0, p0_bar=35.0, x=x, method=method, **opts)
        errs.append(rel_err(r.p, model.uniform_slip_pressure(x, a=A, p0_bar=35.0, bb=1.0, x_out=X_OUT)))
    h = 2 * X_OUT / (np.array(ns) - 1)
    slope = np.polyfit(np.log(h), np.log(errs), 1)[0]
    return slope, errs


def test_fd_newton_is_second_order():
    slope, errs = _order("fd-newton", [101, 201, 401, 801, 1601], tol=1e-13)
    assert slope == pytest.approx(2.0, abs=0.1), errs


def test_hermite_simpson_is_fourth_order():
    slope, errs = _order("hermite-simpson", [21, 41, 81, 161], refine=1)
    assert slope == pytest.approx(4.0, abs=0.2), errs


def test_fd_newton_reproduces_paper_grid_accuracy():
    # the paper's n = 1001 scheme is second order: error ~ 1e-8..1e-6 on these cases
    r = solve(1.0, 1.0, gamma=GAMMA, kappa=KAPPA, phi0=PHI0, p0_bar=35.0, method="fd-newton", n=1001)
    err = rel_err(r.p, model.uniform_slip_pressure(r.x, a=A, p0_bar=35.0, bb=1.0, x_out=X_OUT))
    assert 1e-10 < err < 1e-6


def _xi_smooth(x):
    return 0.55 + 0.4 * np.cos(0.5 * x) + 0.05 * np.sin(1.3 * x)


def _b_smooth(x):
    return 3.0 * np.exp(-((x - 1.0) ** 2))


@pytest.mark.parametrize("method", ["auto", "hermite-simpson", "fd-newton"])
def test_methods_agree_with_spectral_reference(method):
    kw = dict(gamma=GAMMA, kappa=KAPPA, phi0=3 * PHI0, p0_bar=60.0)
    ref = solve(_xi_smooth, _b_smooth, method="chebyshev", rtol=1e-14, n_max=2049, **kw)
    ivp = solve(_xi_smooth, _b_smooth, method="ivp", rtol=1e-13, **kw)
    assert rel_err(ivp.p, ref.p) < 1e-11  # two independent references agree
    opts = dict(n=20001) if method == "fd-newton" else {}
    r = solve(_xi_smooth, _b_smooth, method=method, **opts, **kw)
    tol = 1e-7 if method == "fd-newton" else 1e-10
    assert rel_err(r.p, ref.p) < tol


def test_auto_error_estimate_is_honest():
    kw = dict(gamma=GAMMA, kappa=KAPPA, phi0=3 * PHI0, p0_bar=60.0)
    ref = solve(_xi_smooth, _b_smooth, method="chebyshev", rtol=1e-14, n_max=2049, **kw)
    for rtol in (1e-6, 1e-9):
        x = np.linspace(-X_OUT, X_OUT, 41)
        r = solve(_xi_smooth, _b_smooth, x=x, rtol=rtol, **kw)
        err = np.abs(r.p - ref.pressure_at(x)).max()
        assert err <= 10 * max(r.error_estimate, 1e-13)
        assert err / np.abs(ref.p).max() <= 10 * rtol


def _independent_pressure(xi, bb, a, p0, x):
    """The paper's ODE written out here and integrated by scipy alone (no ehd_reduced code):
    p' = -12 (g + bb) / (g^3 (g + 4 bb)), g = 1 + a xi p, p(1/kappa) = p0."""
    def f(z, p):
        g = 1 + a * xi(z) * p[0]
        return [-12 * (g + bb(z)) / (g**3 * (g + 4 * bb(z)))]
    s = solve_ivp(f, (x[-1], x[0]), [p0], method="Radau", rtol=1e-12, atol=1e-12, dense_output=True)
    return s.sol(x)[0]


def test_result_is_frozen_and_its_fields_match_independent_physics():
    r = solve(_xi_smooth, _b_smooth, gamma=GAMMA, kappa=KAPPA, phi0=PHI0, p0_bar=35.0)
    with pytest.raises(ValueError):
        r.p[0] = 1.0
    p = _independent_pressure(_xi_smooth, _b_smooth, A, 35.0, r.x)
    assert rel_err(r.p, p) < 1e-9
    # the layer's deflection and the gap (units: phi0 L downward, H): Winkler h = -xi p
    np.testing.assert_allclose(r.h, -_xi_smooth(r.x) * p, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(r.gap, 1 + A * _xi_smooth(r.x) * p, rtol=1e-10)
    # dp/dx against differentiating the independent p (fourth-order differences, fine grid)
    xf = np.linspace(-X_OUT, X_OUT, 4001)
    pf = _independent_pressure(_xi_smooth, _b_smooth, A, 35.0, xf)
    hstep = xf[1] - xf[0]
    d = (-pf[4:] + 8 * pf[3:-1] - 8 * pf[1:-3] + pf[:-4]) / (12 * hstep)
    np.testing.assert_allclose(np.interp(r.x[2:-2], xf[2:-2], d), r.dpdx[2:-2], rtol=1e-6, atol=1e-6)
    # the bottom shear from the velocity profile's own conditions, solved as a linear system at
    # each x: v = A2 y^2 + B y + C with A2 = p'/2 (momentum), v(g) = 0 (no slip at the layer),
    # C = bb B (Navier slip), and unit flux int_0^g v dy = 1; the shear at the wall is B
    g, bb = r.gap, r.b_over_H
    for i in range(0, r.x.size, 50):
        M = np.array([[g[i] ** 2, g[i], 1.0], [g[i] ** 3 / 3, g[i] ** 2 / 2, g[i]], [0.0, -bb[i], 1.0]])
        A2, B, C = np.linalg.solve(M, [0.0, 1.0, 0.0])
        assert r.shear_bottom[i] == pytest.approx(B, rel=1e-10)
        assert r.dpdx[i] == pytest.approx(2 * A2, rel=1e-10)  # the flux fixes p' too
    assert r.p[-1] == pytest.approx(35.0, abs=1e-12)


# ---------------------------------------------------------------- samples
def test_samples_with_a_step_match_integration_of_the_interpolant():
    x = np.linspace(-X_OUT, X_OUT, 201)
    xi = np.where(x < 0.5, 1.0, 0.2)  # a step in the layer thickness
    b = np.where(np.abs(x) < 2.0, 5.0, 0.0)  # a slip patch with steps
    kw = dict(gamma=GAMMA, kappa=KAPPA, phi0=PHI0, p0_bar=40.0, x=x)
    for interp in ("pchip", "linear"):
        r = solve(xi, b, interp=interp, **kw)
        ref = solve(xi, b, interp=interp, method="hermite-simpson", refine=256, **kw)
        ivp = solve(xi, b, interp=interp, method="ivp", rtol=1e-12, **kw)
        assert rel_err(ivp.p, ref.p) < 1e-8  # an adaptive integrator meets the kinks between samples
        assert rel_err(r.p, ref.p) < 1e-10
        assert r.method == "hermite-simpson"
        assert np.all(np.isfinite(r.p)) and np.all(r.gap > 0)


def test_kinked_samples_linear_interpolation_keeps_fourth_order():
    # xi piecewise linear with a kink at x = 0: the grid contains the kink, so the order stays 4
    errs = []
    for n in (21, 41, 81):
        x = np.linspace(-X_OUT, X_OUT, n)
        xi = 1.0 - 0.8 * np.abs(x) / X_OUT
        ref = solve(xi, 0.0, x=x, interp="linear", method="ivp", rtol=1e-13, gamma=GAMMA, kappa=KAPPA,
                    phi0=5 * PHI0, p0_bar=35.0)
        r = solve(xi, 0.0, x=x, interp="linear", method="hermite-simpson", refine=1, gamma=GAMMA, kappa=KAPPA,
                  phi0=5 * PHI0, p0_bar=35.0)
        errs.append(rel_err(r.p, ref.p))
    slope = np.polyfit(np.log([21, 41, 81]), np.log(errs), 1)[0]
    assert slope == pytest.approx(-4.0, abs=0.3), errs


@pytest.mark.slow
def test_million_point_grid():
    x = np.linspace(-X_OUT, X_OUT, 1_000_001)
    xi = 0.6 + 0.4 * np.cos(0.6 * x)
    r = solve(xi, 0.0, x=x, gamma=GAMMA, kappa=KAPPA, phi0=PHI0, p0_bar=35.0)
    ref = solve(lambda z: 0.6 + 0.4 * np.cos(0.6 * z), 0.0, gamma=GAMMA, kappa=KAPPA, phi0=PHI0, p0_bar=35.0,
                method="chebyshev", rtol=1e-14)
    assert r.p.size == x.size
    assert np.abs(r.p[::1000] - ref.pressure_at(x[::1000])).max() / ref.p.max() < 1e-10


# --------------------------------------------------------- stiff and extreme
def test_closed_at_outlet_is_reported():
    with pytest.raises(ChannelClosedError, match="closes at x = 5"):
        solve(1.0, 0.0, gamma=GAMMA, kappa=KAPPA, phi0=PHI0, p0_bar=-1.0 / A)


def test_near_closure_suction_is_accurate():
    # outlet gap 0.05: strong suction, stiff near the outlet
    p0 = (0.05 - 1.0) / A
    r = solve(1.0, 0.0, gamma=GAMMA, kappa=KAPPA, phi0=PHI0, p0_bar=p0)
    exact = model.uniform_noslip_pressure(r.x, a=A, p0_bar=p0, x_out=X_OUT)
    assert rel_err(r.p, exact) < 1e-10
    assert r.gap[-1] == pytest.approx(0.05, rel=1e-12)


def test_steep_suction_front_is_solved_not_closed():
    # Suction p0 = -100 with a thin layer at the outlet (gap 0.29) that thickens sharply
    # just upstream of x = 4.98. Going upstream, dg/d(-x) = -a xi' p + 12 a xi (g + bb) /
    # (g^3 (g + 4 bb)): the second term blows up as g -> 0, so for a layer with a finite
    # slope the gap cannot close inside the channel, only at the outlet. The collocation
    # methods cannot follow the front on the default grid; auto falls back to the adaptive
    # integrator and says so.
    xi = lambda x: 0.75 - 0.25 * np.tanh((x - 4.98) / 0.003)
    kw = dict(gamma=GAMMA, kappa=KAPPA, phi0=PHI0, p0_bar=-100.0)
    r = solve(xi, 0.0, **kw)
    assert r.method == "ivp" and "fell back to ivp" in r.message
    ref = solve(xi, 0.0, method="ivp", rtol=1e-13, **kw)
    assert rel_err(r.p, ref.p) < 1e-9
    assert 0.1 < r.gap.min() < 0.2
    with pytest.raises(ConvergenceError, match="chebyshev did not converge near x = 4.9"):
        solve(xi, 0.0, method="chebyshev", **kw)


@pytest.mark.parametrize("a_over", [1.0, 10.0])
def test_large_phi0_over_gamma(a_over):
    # a = phi0/gamma of order 1 and 10: the gap grows far beyond 1
    r = solve(1.0, 0.0, gamma=GAMMA, kappa=KAPPA, phi0=a_over * GAMMA, p0_bar=35.0)
    exact = model.uniform_noslip_pressure(r.x, a=a_over, p0_bar=35.0, x_out=X_OUT)
    assert rel_err(r.p, exact) < 1e-10


def test_very_thin_layer():
    r = solve(1e-3, 0.0, gamma=GAMMA, kappa=KAPPA, phi0=PHI0, p0_bar=35.0)
    exact = model.uniform_noslip_pressure(r.x, a=A * 1e-3, p0_bar=35.0, x_out=X_OUT)
    assert rel_err(r.p, exact) < 1e-10
    x = np.linspace(-X_OUT, X_OUT, 401)
    xi = np.where(np.abs(x) < 1, 1e-3, 1.0)  # thin spot
    r = solve(xi, 0.0, x=x, gamma=GAMMA, kappa=KAPPA, phi0=PHI0, p0_bar=35.0)
    ref = solve(xi, 0.0, x=x, gamma=GAMMA, kappa=KAPPA, phi0=PHI0, p0_bar=35.0, method="ivp", rtol=1e-12)
    assert rel_err(r.p, ref.p) < 1e-9


def test_huge_slip():
    # (the closed form loses digits to cancellation at bb = 1000; compare two methods)
    r = solve(1.0, 1000.0, gamma=GAMMA, kappa=KAPPA, phi0=PHI0, p0_bar=35.0)
    ref = solve(1.0, 1000.0, gamma=GAMMA, kappa=KAPPA, phi0=PHI0, p0_bar=35.0, method="chebyshev", rtol=1e-14)
    assert rel_err(r.p, ref.p) < 1e-10
    # slip length 1000 H: the drop tends to a quarter of the no-slip one
    assert r.pressure_drop < 0.26 * 24 / KAPPA


def test_convergence_failure_is_an_error_not_garbage():
    with pytest.raises(ConvergenceError, match="fd-newton did not converge near x = "):
        solve(_xi_smooth, 0.0, gamma=GAMMA, kappa=KAPPA, phi0=PHI0, p0_bar=35.0, method="fd-newton", max_iter=1)


# ------------------------------------------------------------- error estimates
@pytest.mark.parametrize("method, opts", [
    ("fd-newton", dict(n=101)), ("fd-newton", dict(n=1001)),
    ("ivp", dict(rtol=1e-6)), ("ivp", dict(rtol=1e-9)),
    ("hermite-simpson", dict(refine=1)),
])
def test_every_method_estimates_its_error(method, opts):
    # the uniform layer with b = H has a closed form; each method's error estimate must be a real
    # number of the size of its true error (fd-newton and ivp returned NaN, hermite-simpson with
    # refine NaN too)
    x = np.linspace(-X_OUT, X_OUT, 41 if method == "hermite-simpson" else 1001)
    r = solve(1.0, 1.0, gamma=GAMMA, kappa=KAPPA, phi0=PHI0, p0_bar=35.0, x=x, method=method, **opts)
    err = np.abs(r.p - model.uniform_slip_pressure(r.x, a=A, p0_bar=35.0, bb=1.0, x_out=X_OUT)).max()
    assert np.isfinite(r.error_estimate)
    assert 0.3 * err <= r.error_estimate <= 100 * err, (err, r.error_estimate)


def test_tiny_kappa_solves_with_a_finite_error_estimate():
    # kappa = 1e-12 returned error_estimate = nan: the default method cannot resolve the front
    # near the outlet on 1001 points over a channel 2e12 long, falls back to ivp, and ivp had
    # no estimate. Closed form: (1 + a p_in)^4 = (1 + a p0)^4 + 96 a / kappa.
    kappa = 1e-12
    r = solve(1.0, 0.0, gamma=GAMMA, kappa=kappa, phi0=PHI0, p0_bar=35.0)
    assert r.method == "ivp" and "fell back to ivp" in r.message
    p_in = (((1 + A * 35.0) ** 4 + 96 * A / kappa) ** 0.25 - 1) / A
    assert r.p[0] == pytest.approx(p_in, rel=1e-9)
    assert np.isfinite(r.error_estimate) and r.error_estimate <= 1e-9 * p_in
    assert abs(r.p[0] - p_in) <= 10 * r.error_estimate


def test_damped_update_halves_until_the_gap_stays_positive():
    # the one line search of the three Newton solvers: gap 1 + a xi p with a = 1, xi = 1
    from ehd_reduced.forward import _damped_update, _NotConverged
    X = np.array([0.0, 1.0, 2.0])
    XI = np.ones(3)
    p = np.array([1.0, 0.5, 0.0])  # gaps 2, 1.5, 1
    dp = np.array([-4.0, 0.0, 0.0])  # full step: gap -2; half: 0; quarter: 1 > 0
    new, step = _damped_update(p, dp, XI, 1.0, X)
    assert step == 0.25
    np.testing.assert_array_equal(new, [0.0, 0.5, 0.0])
    new, step = _damped_update(p, np.array([0.1, 0.1, 0.1]), XI, 1.0, X)  # harmless: taken whole
    assert step == 1.0
    np.testing.assert_array_equal(new, p + 0.1)
    with pytest.raises(_NotConverged, match="cannot keep the gap positive") as ei:  # no step keeps the gap open
        _damped_update(p, np.array([0.0, 0.0, -np.inf]), XI, 1.0, X)
    assert ei.value.x == 2.0  # where the current gap is smallest
    with pytest.raises(_NotConverged):  # a step to NaN is never taken
        _damped_update(p, np.array([np.nan, 0.0, 0.0]), XI, 1.0, X)


def test_banded_solve_is_scipys_to_the_last_bit():
    from scipy.linalg import LinAlgError, solve_banded

    from ehd_reduced.forward import _solve_banded
    rng = np.random.default_rng(3)
    for lu in ((0, 1), (1, 2)):
        ab = rng.normal(size=(sum(lu) + 1, 50))
        ab[lu[1]] += 4.0  # diagonally dominant
        b = rng.normal(size=50)
        np.testing.assert_array_equal(_solve_banded(lu, ab, b.copy()), solve_banded(lu, ab, b, check_finite=False))
    with pytest.raises(LinAlgError, match="singular"):
        _solve_banded((0, 1), np.array([[0.0, 1.0], [1.0, 0.0]]), np.ones(2))


def test_default_solve_evaluates_the_layer_on_the_output_grid_once():
    # the coefficients on the output grid are computed once and reused by the solver and the
    # result (a spline layer costs ~0.1 ms per 1001 points); the dense interpolant of p is
    # built only when asked for
    sizes = []

    def xi(z):
        sizes.append(np.size(z))
        return 1.0 - 0.3 * np.exp(-np.asarray(z) ** 2)
    r = solve(xi, 0.1, gamma=GAMMA, kappa=KAPPA, phi0=PHI0, p0_bar=35.0)
    assert r.n_nodes == 1001 and sizes.count(1001) == 1, sizes
    assert r.pressure_at._spline is None
    np.testing.assert_allclose(r.pressure_at(r.x), r.p, rtol=1e-15)  # at the nodes: the nodes' values
    assert r.pressure_at._spline is not None
    f = solve(xi, 0.1, gamma=GAMMA, kappa=KAPPA, phi0=PHI0, p0_bar=35.0, method="fd-newton")
    assert f.pressure_drop == pytest.approx(r.pressure_drop, rel=1e-5)
