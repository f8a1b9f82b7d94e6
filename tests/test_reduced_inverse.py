"""Inverse problems A, B, C: round trips forward(inverse(target)) == target, and
inverse(forward(input)) == input, the regularisation steps, and the verification that
refuses a regularised design that misses its target."""
import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid

from ehd_reduced import TABLE1, ConvergenceError, InfeasibleTargetError, inverse_a, inverse_b, inverse_c, solve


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
    # beta and phi0 rescaled together: phi0 is what the dimensional system gives for a layer
    # of thickness beta L (params' formula, not the rescaling code)
    sys_f = TABLE1.with_(Delta_max=d.beta * TABLE1.L)
    assert d.phi0 == pytest.approx(sys_f.dimensionless().phi0 * PHI0 / TABLE1.dimensionless().phi0, rel=1e-12)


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
    # the shifted design misses the target: an error by default, saying where, how much, which step, why
    with pytest.raises(InfeasibleTargetError, match=r"target gap missed by 0.20\d+ .* at x = -5 .*the shift step "
                       r"made it miss.*gap 0.8 < 1 needs suction") as e:
        inverse_b(target, phi0=PHI0, beta=BETA, **COMMON)
    assert e.value.step == "shift" and e.value.x == -5.0 and e.value.miss == pytest.approx(0.2016, abs=1e-4)
    # accepted explicitly: the result says by how much it misses
    d = inverse_b(target, phi0=PHI0, beta=BETA, accept=("shift",), **COMMON)
    assert any(s.startswith("shift") for s in d.regularisation)
    assert len(d.accepted) == 1 and d.accepted[0].startswith("shift: gap misses its target by up to 0.20")
    assert d.xi.min() > 0 and d.xi.max() == pytest.approx(1.0)
    assert d.target_error == pytest.approx(e.value.miss, rel=1e-12)
    assert d.gap[-1] == pytest.approx(target(5.0), rel=1e-10)  # the outlet gap still holds
    # a looser tolerance is a choice too: then the miss is within it and nothing is "accepted"
    loose = inverse_b(target, phi0=PHI0, beta=BETA, tol=0.2, **COMMON)
    assert loose.accepted == () and loose.tol == 0.2


def test_inverse_b_infeasible_constant_gap_is_refused():
    # a constant gap 0.5 < 1 needs suction everywhere, but the pressure that drives the flow rises
    # upstream and changes sign: the shift made a 10 km layer (beta 2e5) whose gap reached 82.7,
    # returned as a normal result
    with pytest.raises(InfeasibleTargetError) as e:
        inverse_b(0.5, 0.0, phi0=PHI0, beta=BETA, **COMMON)
    msg = str(e.value)
    assert e.value.step == "shift" and e.value.miss > 80 and e.value.x == -5.0
    assert "82.7" in msg and "against the target 0.5" in msg and "gap 0.5 < 1 needs suction (p < 0)" in msg
    assert "accept=('shift',)" in msg


def test_inverse_b_unresolved_design_is_a_convergence_error_not_a_result(monkeypatch):
    # no regularisation fired, yet the design misses: the design's representation is too coarse
    from ehd_reduced import inverse as inv
    monkeypatch.setattr(inv, "SPLINE_POINTS", 9)
    with pytest.raises(ConvergenceError, match="although no regularisation changed the design"):
        inverse_b(_tanh_gap, 0.0, phi0=PHI0, beta=BETA, **COMMON)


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
    with pytest.raises(InfeasibleTargetError, match="needs negative slip.*steeper than flow without slip allows"):
        inverse_a(steeper, 1.0, phi0=PHI0, regularize=False, **COMMON)
    with pytest.raises(InfeasibleTargetError, match="the shift step made it miss") as e:
        inverse_a(steeper, 1.0, phi0=PHI0, **COMMON)
    assert e.value.step == "shift" and e.value.miss > 0.1
    d = inverse_a(steeper, 1.0, phi0=PHI0, accept=("shift",), **COMMON)
    assert d.regularisation and d.regularisation[0].startswith("shift")
    assert d.accepted and d.target_error == pytest.approx(e.value.miss, rel=1e-12)
    assert d.b_over_H.min() == pytest.approx(0.0, abs=1e-8)


def test_inverse_a_cap_that_changes_the_gap_is_refused_unless_accepted():
    xi = lambda x: 0.7 + 0.3 * np.cos(0.3 * x)
    f = solve(xi, lambda x: 2.0 + 1.5 * np.sin(0.5 * x), phi0=PHI0, p0_bar=40.0, **COMMON)
    with pytest.raises(InfeasibleTargetError, match=r"the cap step made it miss.*needs b/H = 3.\d+ > b_cap = 1") as e:
        inverse_a(f.gap_at, xi, phi0=PHI0, b_cap=1.0, **COMMON)
    assert e.value.step == "cap"
    d = inverse_a(f.gap_at, xi, phi0=PHI0, b_cap=1.0, accept=("cap",), **COMMON)
    assert d.b_over_H.max() == pytest.approx(1.0) and d.accepted[0].startswith("cap: gap misses")


def test_inverse_c_exact_and_capped():
    g = lambda x: 2 - 0.95 * np.tanh(x)
    tau = lambda x: 3.0 / g(x) ** 2  # half the no-slip shear: needs bb = g/4
    c = inverse_c(tau, g, kappa=KAPPA)
    assert c.regularisation == ()
    np.testing.assert_allclose(c.b_over_H, g(c.x) / 4, rtol=1e-10)
    np.testing.assert_allclose(c.shear, c.shear_target, rtol=1e-10)
    no_slip = inverse_c(lambda x: 6.0 / g(x) ** 2, g, kappa=KAPPA)
    np.testing.assert_allclose(no_slip.b_over_H, 0.0, atol=1e-12)
    # the cap changes the shear: refused by default, accepted on request (as figure 6 does)
    with pytest.raises(InfeasibleTargetError, match=r"bottom shear missed by .* the cap step made it miss"):
        inverse_c(0.12, g, kappa=KAPPA, b_cap=10.0)
    low = inverse_c(0.12, g, kappa=KAPPA, b_cap=10.0, accept=("cap",))
    assert low.b_over_H.max() == pytest.approx(10.0)
    assert low.regularisation[0].startswith("cap")
    # the accepted miss, from the closed form: the capped slip scales bb by 10/max(bb), and the
    # largest relative miss of the shear 6/(g (g + 4 bb)) is where bb is largest
    bb = g(low.x) / 4 * (6 / (g(low.x) ** 2 * 0.12) - 1)
    miss = np.abs(6 / (g(low.x) * (g(low.x) + 4 * bb * 10 / bb.max())) / 0.12 - 1).max()
    assert low.target_error == pytest.approx(miss, rel=1e-6) and f"{miss:.3g} relative" in low.accepted[0]
    with pytest.raises(InfeasibleTargetError, match=r"needs slip b/H = .* > b_cap"):
        inverse_c(0.12, g, kappa=KAPPA, regularize=False)
    with pytest.raises(InfeasibleTargetError, match="needs negative slip.*above the no-slip shear"):
        inverse_c(10.0, g, kappa=KAPPA, regularize=False)
    with pytest.raises(InfeasibleTargetError, match="the shift step made it miss"):
        inverse_c(10.0, g, kappa=KAPPA)


def test_inverse_c_then_b_gives_the_target_shear_and_gap():
    g = lambda x: 2 - 0.95 * np.tanh(x)
    tau = lambda x: 3.0 / g(x) ** 2
    c = inverse_c(tau, g, kappa=KAPPA)
    d = inverse_b(g, c.b_over_H_at, phi0=PHI0, beta=BETA, **COMMON)
    assert d.target_error < 1e-10
    np.testing.assert_allclose(d.forward.shear_bottom, tau(d.x), rtol=1e-9)


def _check_round_trip(mean, amp, freq, b0, shift):
    """The properties that hold for every smooth target of this family:

    1. inverse B either meets the target within its tolerance, or refuses with
       InfeasibleTargetError, and then the target truly is infeasible: the pressure that
       carries the flow, p = p0 + int_x^{1/kappa} 12 (g + bb) / (g^3 (g + 4 bb)) (computed here
       by quadrature), has the wrong sign for the gap somewhere (xi = (g - 1)/(a p) <= 0).
    2. inverse A on the designed layer reproduces the gap (the gap round trip);
    3. and recovers the slip wherever the gap is sensitive to it: the slip enters only through
       p' = -12 (g + bb) / (g^3 (g + 4 bb)), whose sensitivity is S = dp'/dbb = 36 / (g^2 (g + 4 bb)^2),
       so the recovered slip must reproduce p' (|S (bb_rec - bb)| <= ETA |p'|), not bb itself:
       where S is small (large slip) a slip error moves the gap by almost nothing.

    ETA: inverse A takes p' from the target it is given, here the forward solution's cubic
    Hermite interpolant on h = 0.01, whose derivative errs by at most h^3 max|p^(4)| / (72 sqrt 3)
    ~ 8e-9 max|p^(4)|, with p^(4) within about 10 |p'| for these targets: ~1e-7 |p'|; ETA = 1e-6
    leaves a factor 10. The gap round trip follows: |d gap| = a xi |d p| <= a (2/kappa) ETA
    max|p'|, and so does the slip where S > 0.1: |d bb| <= ETA |p'| / 0.1.
    """
    target = lambda x: mean + amp * np.sin(freq * x + shift) - 0.01 * x
    slip = lambda x: b0 * np.exp(-x**2)
    try:
        d = inverse_b(target, slip, phi0=PHI0, beta=BETA, **COMMON)
    except InfeasibleTargetError as exc:
        a0 = PHI0 / GAMMA
        xs = np.linspace(-5, 5, 20001)
        g, bb = target(xs), slip(xs)
        flux = 12 * (g + bb) / (g**3 * (g + 4 * bb))
        # p = p0 + int_x^5 flux, by the trapezoidal rule from the outlet (error ~1e-8 here)
        p = (target(5.0) - 1) / a0 + cumulative_trapezoid(flux[::-1], -xs[::-1], initial=0)[::-1]
        xi_raw = (g - 1) / (a0 * p)
        assert xi_raw.min() <= 1e-6 * np.abs(xi_raw).max(), exc
        return
    assert d.target_error <= 1e-6 * np.abs(d.gap_target).max()
    assert d.target_error < 1e-9  # in fact far better than the tolerance for smooth targets
    a = inverse_a(d.forward.gap_at, d.xi_at, phi0=d.phi0, b_cap=1e6, **COMMON)
    eta = 1e-6
    g, bb_true = a.gap_target, slip(a.x)
    S = 36 / (g**2 * (g + 4 * bb_true) ** 2)
    dpdx = 12 * (g + bb_true) / (g**3 * (g + 4 * bb_true))
    assert np.max(np.abs(S * (a.b_over_H - bb_true)) / dpdx) <= eta
    assert a.target_error <= d.phi0 / GAMMA * (2 / KAPPA) * eta * dpdx.max()
    # where the gap is sensitive to the slip (S above 0.1: small slip) the slip itself matches
    sensitive = S > 0.1
    assert np.all(np.abs(a.b_over_H - bb_true)[sensitive] <= eta * dpdx[sensitive] / 0.1)


@pytest.mark.parametrize("draw", [
    (1.109375, 0.015625, 0.5, 5.75, 1.0),  # failed: slip off by 1.6e-6 where dp'/dbb = 0.05
    (1.1, -0.08, 1.5, 0.0, 0.0),  # gap below 1 upstream: infeasible, refused
    (2.5, 0.08, 0.1, 6.0, 5.0),
])
def test_round_trip_examples(draw):
    _check_round_trip(*draw)


def test_property_random_smooth_targets_round_trip():
    pytest.importorskip("hypothesis")
    from hypothesis import given, settings, strategies as st

    @settings(max_examples=25, deadline=None)
    @given(st.floats(1.1, 2.5), st.floats(-0.08, 0.08), st.floats(0.1, 1.5), st.floats(0.0, 6.0),
           st.floats(0.0, 5.0))
    def check(mean, amp, freq, b0, shift):
        _check_round_trip(mean, amp, freq, b0, shift)
    check()
