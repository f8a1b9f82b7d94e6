"""Inverse problem A with the extended layer (ehd_reduced.extended.inverse_a_extended,
inverse_a(..., layer="extended")): round trips through the extended forward solve, the thin
layer's Winkler limit and the refusals."""
import math

import numpy as np
import pytest

import ehd_reduced as er
from ehd_reduced import cases
from ehd_reduced import extended as ex
from ehd_reduced.errors import InfeasibleTargetError


def _slip(z):
    return 0.5 + 0.4 * np.tanh(np.asarray(z, float))


@pytest.fixture(scope="module")
def base():
    return cases.run("fig3b", "table2")


@pytest.mark.parametrize("width, sides, slip_tol", [(math.inf, None, 2e-4), (0.1, "free", 5e-3),
                                                    (1.0, "clamped", 2e-4)])
def test_round_trip_recovers_the_slip(base, width, sides, slip_tol):
    """Forward-solve the extended model with a known slip, give its gap (the solution's own
    callable) as the target: the designed slip is the known one (away from the outlet end,
    where the gap barely depends on it) and its forward solve meets the target."""
    kw = dict(gamma=base.gamma, kappa=base.kappa, phi0=base.phi0, beta=base.beta, nu=0.49, width=width, sides=sides)
    fw = ex.solve_extended(base.xi_at, _slip, p0_bar=base.p0_bar, estimate=False, **dict(kw, sides=sides or "free"))
    d = er.inverse_a(fw.gap_at, base.xi_at, x=fw.x, layer="extended", **kw)
    assert d.problem == "A" and not d.regularisation
    assert d.target_error < 1e-6 * fw.gap.max()
    inner = np.abs(d.x) < 4.0
    assert np.abs(d.b_over_H - _slip(d.x))[inner].max() < slip_tol
    assert abs(d.p0_bar - base.p0_bar) < 1e-4 * base.p0_bar
    np.testing.assert_allclose(d.forward.gap, d.gap)


def test_sampled_target_meets_its_tolerance(base):
    kw = dict(gamma=base.gamma, kappa=base.kappa, phi0=base.phi0, beta=base.beta, nu=0.49, width=0.1, sides="free")
    fw = ex.solve_extended(base.xi_at, _slip, p0_bar=base.p0_bar, estimate=False, **kw)
    d = ex.inverse_a_extended(fw.gap, base.xi_at, x=fw.x, **kw)  # samples: pchip between them
    assert d.target_error < 1e-4 * fw.gap.max() and d.tol == 1e-3


def test_a_winkler_gap_up_to_the_layer_end_is_refused_there():
    """The gap of the paper's (Winkler) model with slip, on a thin uniform layer (beta / kappa =
    0.01), as the extended model's target: the extended layer's surface near its roller end
    answers a sloping pressure with a boundary layer about Delta wide, so holding the Winkler
    gap right up to the end needs a pressure whose gradient steepens there beyond what any
    positive slip gives: the design is refused, naming the end and why (not a silent miss)."""
    kw = dict(gamma=2e-4, kappa=0.2, phi0=2.846e-6)
    gap = er.solve(1.0, _slip, p0_bar=3.5, **kw).gap_at
    with pytest.raises(InfeasibleTargetError, match=r"shift: at x = -5 .* steeper than the flow without slip"):
        er.inverse_a(gap, 1.0, layer="extended", nu=0.3, beta=0.002, **kw)


def test_refusals(base):
    kw = dict(gamma=base.gamma, kappa=base.kappa, phi0=base.phi0)
    target = base.gap  # the no-slip design's gap: a steeper target needs negative slip
    steep = lambda z: 1.0 + 1.3 * (np.interp(z, base.x, target) - 1.0)  # noqa: E731
    with pytest.raises(InfeasibleTargetError, match="negative slip"):
        er.inverse_a(steep, base.xi_at, layer="extended", beta=base.beta, nu=0.49, regularize=False, **kw)
    with pytest.raises(ValueError, match="ends='clamped' has no inverse A"):
        er.inverse_a(target, base.xi_at, layer="extended", beta=base.beta, nu=0.49, ends="clamped", x=base.x, **kw)
    with pytest.raises(ValueError, match=r"beta \(max Delta / L, the layer's thickness, > 0\) is required"):
        er.inverse_a(target, base.xi_at, layer="extended", nu=0.49, x=base.x, **kw)
    with pytest.raises(ValueError, match=r"nu \(the layer's Poisson ratio, in \[0, 0.5\)\) is required"):
        er.inverse_a(target, base.xi_at, layer="extended", beta=base.beta, x=base.x, **kw)
    with pytest.raises(ValueError, match="width: describe the layer for its extended models and need nu"):
        er.inverse_a(target, base.xi_at, width=1.0, x=base.x, **kw)
