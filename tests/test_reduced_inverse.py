"""Inverse problems A, B, C: round trips forward(inverse(target)) == target, and
inverse(forward(input)) == input, plus the regularisation steps."""
import numpy as np
import pytest

from ehd_reduced import InfeasibleTargetError, inverse_a, inverse_b, inverse_c, solve



GAMMA, KAPPA, PHI0, BETA = 2e-4, 0.2, 2.846e-6, 0.02
COMMON = dict(gamma=GAMMA, kappa=KAPPA)


def _tanh_gap(x):
    return 2 - 0.95 * np.tanh(x)


def test_inverse_b_round_trip_without_slip():
    d = inverse_b(_tanh_gap, 0.0, phi0=PHI0, beta=BETA, **COMMON)
    assert d.target_error < 1e-10
    # independent check with another forward method on the design
    f = solve(d.xi_at, 0.0, phi0=d.phi0, p0_bar=d.p0_bar, method="ivp", rtol=1e-12, **COMMON)
    assert np.abs(f.gap - d.gap_target).max() < 1e-9
    fine = np.linspace(-5, 5, 200001)
    assert d.xi_at(fine).max() == pytest.approx(1.0, abs=1e-10)
    assert d.xi.max() <= 1.0 + 1e-12
    assert d.beta / BETA == pytest.approx(d.phi0 / PHI0)  # rescaled together


def test_inverse_b_round_trip_with_slip():
    slip = lambda x: 4.0 * np.exp(-(x - 1) ** 2)
    d = inverse_b(_tanh_gap, slip, phi0=PHI0, beta=BETA, **COMMON)
    assert d.target_error < 1e-10


def test_inverse_b_of_a_forward_solution_returns_the_layer():
    # inverse B fixes xi(1/kappa) = 1, so take a layer that is thickest at the outlet
    xi_true = lambda x: 0.6 + 0.4 * np.cos(0.4 * (x - 5.0))
    f = solve(xi_true, 0.5, phi0=PHI0, p0_bar=30.0, **COMMON)
    d = inverse_b(f.gap_at, 0.5, phi0=PHI0, beta=BETA, **COMMON)
    np.testing.assert_allclose(d.xi, xi_true(d.x), atol=1e-9)
    assert d.p0_bar == pytest.approx(30.0, rel=1e-12)
    assert d.regularisation == () and d.beta == BETA


def test_inverse_b_shift_when_thickness_would_be_negative():
    # gap below 1 upstream while the outlet gap is above 1: p > 0 everywhere, g - 1 < 0 upstream
    target = lambda x: 1.3 - 0.05 * (5 - x)
    with pytest.raises(InfeasibleTargetError, match="needs a non-positive layer thickness .* at x = "):
        inverse_b(target, phi0=PHI0, beta=BETA, regularize=False, **COMMON)
    d = inverse_b(target, phi0=PHI0, beta=BETA, **COMMON)
    assert any(s.startswith("shift") for s in d.regularisation)
    assert d.xi.min() > 0 and d.xi.max() == pytest.approx(1.0)
    assert np.all(np.isfinite(d.gap))
    assert d.target_error > 1e-3  # the regularised design no longer meets the target
    assert d.gap[-1] == pytest.approx(target(5.0), rel=1e-10)  # but the outlet gap still holds


def test_inverse_a_recovers_slip_of_a_forward_solution():
    xi = lambda x: 0.7 + 0.3 * np.cos(0.3 * x)
    b_true = lambda x: 2.0 + 1.5 * np.sin(0.5 * x)
    f = solve(xi, b_true, phi0=PHI0, p0_bar=40.0, **COMMON)
    d = inverse_a(f.gap_at, xi, phi0=PHI0, b_cap=100.0, **COMMON)
    assert d.regularisation == ()
    np.testing.assert_allclose(d.b_over_H, b_true(d.x), atol=1e-8)
    assert d.p0_bar == pytest.approx(40.0, rel=1e-12)
    assert d.target_error < 1e-10


def test_inverse_a_negative_slip_is_shifted_or_refused():
    # a target steeper than no slip allows would need negative slip
    f = solve(1.0, 0.0, phi0=PHI0, p0_bar=40.0, **COMMON)
    steeper = lambda x: 1.0 + 1.1 * (f.gap_at(x) - 1.0) * (1 + 0.02 * (5 - x))
    with pytest.raises(InfeasibleTargetError, match="needs negative slip"):
        inverse_a(steeper, 1.0, phi0=PHI0, regularize=False, **COMMON)
    d = inverse_a(steeper, 1.0, phi0=PHI0, **COMMON)
    assert d.regularisation and d.regularisation[0].startswith("shift")
    assert d.b_over_H.min() == pytest.approx(0.0, abs=1e-8)


def test_inverse_c_exact_and_capped():
    g = lambda x: 2 - 0.95 * np.tanh(x)
    tau = lambda x: 3.0 / g(x) ** 2  # half the no-slip shear: needs bb = g/4
    c = inverse_c(tau, g, kappa=KAPPA)
    assert c.regularisation == ()
    np.testing.assert_allclose(c.b_over_H, g(c.x) / 4, rtol=1e-10)
    np.testing.assert_allclose(c.shear, c.shear_target, rtol=1e-10)
    no_slip = inverse_c(lambda x: 6.0 / g(x) ** 2, g, kappa=KAPPA)
    np.testing.assert_allclose(no_slip.b_over_H, 0.0, atol=1e-12)
    low = inverse_c(0.12, g, kappa=KAPPA, b_cap=10.0)
    assert low.b_over_H.max() == pytest.approx(10.0)
    assert low.regularisation[0].startswith("cap")
    with pytest.raises(InfeasibleTargetError, match=r"needs slip b/H = .* > b_cap"):
        inverse_c(0.12, g, kappa=KAPPA, regularize=False)
    with pytest.raises(InfeasibleTargetError, match="needs negative slip"):
        inverse_c(10.0, g, kappa=KAPPA, regularize=False)


def test_inverse_c_then_b_gives_the_target_shear_and_gap():
    g = lambda x: 2 - 0.95 * np.tanh(x)
    tau = lambda x: 3.0 / g(x) ** 2
    c = inverse_c(tau, g, kappa=KAPPA)
    d = inverse_b(g, c.b_over_H_at, phi0=PHI0, beta=BETA, **COMMON)
    assert d.target_error < 1e-10
    np.testing.assert_allclose(d.forward.shear_bottom, tau(d.x), rtol=1e-9)


def test_property_random_smooth_targets_round_trip():
    pytest.importorskip("hypothesis")
    from hypothesis import given, settings, strategies as st

    @settings(max_examples=25, deadline=None)
    @given(st.floats(1.1, 2.5), st.floats(-0.08, 0.08), st.floats(0.1, 1.5), st.floats(0.0, 6.0),
           st.floats(0.0, 5.0))
    def check(mean, amp, freq, b0, shift):
        target = lambda x: mean + amp * np.sin(freq * x + shift) - 0.01 * x
        d = inverse_b(target, lambda x: b0 * np.exp(-x**2), phi0=PHI0, beta=BETA, **COMMON)
        if any(s.startswith("shift") for s in d.regularisation):
            return  # not exactly reachable; covered by the shift test
        assert d.target_error < 1e-8
        a = inverse_a(d.gap_at if hasattr(d, "gap_at") else d.forward.gap_at, d.xi_at, phi0=d.phi0,
                      b_cap=1e6, **COMMON)
        if a.regularisation:
            return
        np.testing.assert_allclose(a.b_over_H, b0 * np.exp(-a.x**2), atol=1e-7)
        assert a.target_error < 1e-8
    check()
