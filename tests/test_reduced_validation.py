"""Every invalid input raises ValueError naming the parameter and its range."""
import math

import numpy as np
import pytest

from ehd_reduced import TABLE1, inverse_a, inverse_b, inverse_c, lame, solve
from ehd_reduced.params import Dimensionless, system

KW = dict(gamma=2e-4, kappa=0.2, phi0=2.846e-6, p0_bar=35.0)
X = np.linspace(-5, 5, 11)


@pytest.mark.parametrize("change, match", [
    (dict(gamma=0.0), "gamma must be > 0"),
    (dict(gamma=-1e-4), "gamma must be > 0"),
    (dict(kappa=math.nan), "kappa must be finite"),
    (dict(phi0=-1.0), "phi0 must be > 0"),
    (dict(p0_bar=math.inf), "p0_bar must be finite"),
    (dict(p0_bar="a lot"), "p0_bar must be a real number"),
    (dict(method="rk45"), "method must be one of"),
    (dict(rtol=0.5), r"rtol must lie in \[1e-15, 0.01\]"),
    (dict(interp="cubic"), "interp must be one of"),
    # ranges beyond finiteness: these returned NaN estimates, NaN pressure drops, or hung
    (dict(kappa=1e-13), r"kappa must lie in \[1e-12, 1e\+12\]; got 1e-13"),
    (dict(kappa=5e-324), r"kappa must lie in \[1e-12, 1e\+12\]"),
    (dict(kappa=1e300), r"kappa must lie in \[1e-12, 1e\+12\]"),
    (dict(gamma=1e-300), r"phi0/gamma = 2.85e\+294 .* gap of about .*: the gap must stay below 1e\+12"),
    (dict(phi0=1e300), r"phi0/gamma = 5e\+303 .*the gap must stay below 1e\+12"),
    (dict(p0_bar=1e300), r"p0_bar = 1e\+300, .*the gap must stay below 1e\+12.*largest contribution is p0_bar"),
    (dict(max_memory="lots"), "max_memory must be a number of bytes or a size like '16G'"),
])
def test_solve_scalar_arguments(change, match):
    with pytest.raises(ValueError, match=match):
        solve(1.0, 0.0, **{**KW, **change})


@pytest.mark.parametrize("xi, b, x, match", [
    (0.0, 0.0, None, "xi must be > 0; got 0.0"),
    (-0.5, 0.0, None, "xi must be > 0"),
    (math.nan, 0.0, None, "xi must be finite"),
    (1.0, -1.0, None, "b_over_H must be >= 0; got -1.0"),
    (1.0, 1e13, None, r"b_over_H must be <= 1e\+12; got 10000000000000.0"),
    (1.0, 1e308, None, r"b_over_H must be <= 1e\+12"),
    (lambda x: 1.0 - 0.3 * x, 0.0, None, "xi must be > 0; got .* at x = "),
    (1.0, lambda x: np.where(x > 4, np.nan, 0.0), None, "b_over_H must be finite; got nan at x = "),
    (np.ones(11), 0.0, None, "x is required"),
    (np.ones(10), 0.0, X, r"xi samples must match x: shape \(10,\)"),
    (np.ones(11), 0.0, X[::-1], "x must be strictly increasing"),
    (np.ones(3), 0.0, [-5, 0, 0], "x must be strictly increasing"),
    (np.ones(3), 0.0, [-4, 0, 5], "x must start at the inlet x = -5"),
    (np.ones(3), 0.0, [-5, 0, 4], "x must end at the outlet x = 5"),
    (np.ones(3), 0.0, [-5, np.nan, 5], "x must be finite"),
    (np.ones((2, 2)), 0.0, X, "xi samples must match x"),
    (np.array([1.0, 0.5, -0.1, 1, 1, 1, 1, 1, 1, 1, 1]), 0.0, X, "xi must be > 0; got -0.1 at x = -3"),
])
def test_solve_coefficients(xi, b, x, match):
    with pytest.raises(ValueError, match=match):
        solve(xi, b, x=x, **KW)


def test_unknown_solver_option():
    with pytest.raises(ValueError, match="unknown option|unexpected keyword"):
        solve(1.0, 0.0, method="fd-newton", wobble=3, **KW)


@pytest.mark.parametrize("E, nu, match", [
    (0.0, 0.3, "E must be > 0"),
    (9.5e3, 0.5, r"nu must lie in \[0, 0.5\)"),
    (9.5e3, -0.1, r"nu must lie in \[0, 0.5\)"),
    (9.5e3, math.nan, "nu must be finite"),
])
def test_material(E, nu, match):
    with pytest.raises(ValueError, match=match):
        lame(E, nu)
    with pytest.raises(ValueError, match=match):
        TABLE1.with_(E=E, nu=nu)


@pytest.mark.parametrize("field, value, match", [
    ("L", 0.0, r"L must be > 0 \(m\)"), ("H", -1e-6, r"H must be > 0 \(m\)"),
    ("Q", 0.0, r"Q must be > 0 \(m\^2/s\)"), ("mu", math.nan, "mu must be finite"),
    ("Delta_max", -1.0, "Delta_max must be > 0"), ("H", 1.0, "H must be < L"),
])
def test_system_fields(field, value, match):
    with pytest.raises(ValueError, match=match):
        TABLE1.with_(**{field: value})


def test_unknown_system_name():
    with pytest.raises(ValueError, match=r"system must be one of \['table1', 'table2'\]"):
        system("table3")


def test_dimensionless_checks():
    with pytest.raises(ValueError, match="beta must be > 0"):
        Dimensionless(gamma=2e-4, kappa=0.2, beta=0.0, phi0=1e-6)


def test_inverse_arguments():
    g = lambda x: 2 - 0.95 * np.tanh(x)
    with pytest.raises(ValueError, match="beta must be > 0"):
        inverse_b(g, gamma=2e-4, kappa=0.2, phi0=2.8e-6, beta=-1)
    with pytest.raises(ValueError, match=r"xi_floor must lie in \(0, 1\)"):
        inverse_b(g, gamma=2e-4, kappa=0.2, phi0=2.8e-6, beta=0.02, xi_floor=0.0)
    with pytest.raises(ValueError, match="gap at the outlet must differ from 1"):
        inverse_b(lambda x: 1.0 + 0.0 * x, gamma=2e-4, kappa=0.2, phi0=2.8e-6, beta=0.02)
    with pytest.raises(ValueError, match="gap must be > 0"):
        inverse_b(lambda x: -1 + 0 * x, gamma=2e-4, kappa=0.2, phi0=2.8e-6, beta=0.02)
    with pytest.raises(ValueError, match="shear must be > 0"):
        inverse_c(0.0, g, kappa=0.2)
    with pytest.raises(ValueError, match="b_cap must be > 0"):
        inverse_a(g, 1.0, gamma=2e-4, kappa=0.2, phi0=2.8e-6, b_cap=0)
    with pytest.raises(ValueError, match=r"kappa must lie in \[1e-12, 1e\+12\]"):
        inverse_b(g, gamma=2e-4, kappa=1e-20, phi0=2.8e-6, beta=0.02)
    with pytest.raises(ValueError, match=r"kappa must lie in \[1e-12, 1e\+12\]"):
        inverse_c(1.0, g, kappa=1e20)
    with pytest.raises(ValueError, match="accept must name steps of inverse B from"):
        inverse_b(g, gamma=2e-4, kappa=0.2, phi0=2.8e-6, beta=0.02, accept=("cap",))
    with pytest.raises(ValueError, match=r"tol must lie in \(0, 1\]"):
        inverse_c(1.0, g, kappa=0.2, tol=0.0)


def test_table_values():
    lam, G = lame(9.5e3, 0.46)
    assert G == pytest.approx(9.5e3 / 2.92)
    assert lam + 2 * G == pytest.approx(9.5e3 * 0.54 / (1.46 * 0.08))
    d = TABLE1.dimensionless()
    assert d.gamma == pytest.approx(2e-4) and d.beta == pytest.approx(0.02)
    assert d.phi0 == pytest.approx(2.846e-6, rel=1e-3)  # caption: 2.85e-6
    assert TABLE1.pressure_scale == pytest.approx(0.2 / 8e-12 * 1e-3 * 6.25e-10 / 0.05**2)
    assert TABLE1.reynolds == pytest.approx(2e-4 / 0.2 * 1e3 * 6.25e-10 / 1e-3)
    sys_p0 = TABLE1.with_(p0=137.0 * TABLE1.pressure_scale)
    assert sys_p0.dimensionless().p0_bar == pytest.approx(137.0)


def test_system_from_lame_parameters():
    lam, G = TABLE1.lam, TABLE1.G
    s = type(TABLE1).from_lame(lam=lam, G=G, L=0.05, H=10e-6, Delta_max=1e-3, mu=1e-3, rho=1e3, Q=6.25e-10)
    assert s.E == pytest.approx(TABLE1.E) and s.nu == pytest.approx(TABLE1.nu)
    assert s.dimensionless().phi0 == pytest.approx(TABLE1.dimensionless().phi0)
    with pytest.raises(ValueError, match=r"G must be > 0 \(Pa\)"):
        type(TABLE1).from_lame(lam=1e3, G=0.0, L=0.05, H=10e-6, Delta_max=1e-3, mu=1e-3, rho=1e3, Q=6.25e-10)


def test_coefficient_instance_is_reused_not_rebuilt():
    from ehd_reduced._coef import coefficient
    calls = []

    def xi(z):
        calls.append(np.size(z))
        return 1.0 + 0.1 * np.sin(z)
    c = coefficient("xi", xi, lo=-5.0, hi=5.0)
    assert calls == [257]  # validated once, on its probe
    assert coefficient("xi", c, lo=-5.0, hi=5.0) is c
    assert calls == [257]  # not probed again: already validated for these bounds
    s = coefficient("b_over_H", 0.5 + 0 * X, lo=-5.0, hi=5.0, x=X, allow_zero=True)
    assert coefficient("b_over_H", s, lo=-5.0, hi=5.0, x=X, allow_zero=True) is s
    # stricter bounds than it was checked for: its values are checked again
    with pytest.raises(ValueError, match="b_over_H must be <= 0.1; got 0.5"):
        coefficient("b_over_H", s, lo=-5.0, hi=5.0, allow_zero=True, upper=0.1)
    z = coefficient("b_over_H", 0.0, lo=-5.0, hi=5.0, allow_zero=True)
    with pytest.raises(ValueError, match="xi must be > 0; got 0.0"):
        coefficient("xi", z, lo=-1.0, hi=1.0)
    # another domain or another interpolation: refused
    with pytest.raises(ValueError, match=r"built for the domain \[-5.0, 5.0\], not \[-1, 1\]"):
        coefficient("xi", c, lo=-1.0, hi=1.0)
    with pytest.raises(ValueError, match="interpolated by 'pchip', not 'linear'"):
        coefficient("b_over_H", s, lo=-5.0, hi=5.0, interp="linear", allow_zero=True)
    # solve takes one as it is (the same object is its xi_at)
    r = solve(c, s, x=X, **KW)
    assert r.xi_at is c and r.b_over_H_at is s
    assert len(calls) > 1 and 257 not in calls[1:]  # evaluated by the solver, never probed again
