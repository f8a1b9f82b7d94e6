"""The extended inverse B's thickness correction (ehd_reduced.extended.inverse_b_extended):
Anderson-accelerated, to tol 1e-3 of the max target in a few corrections, for each
extended layer model; its design solved afresh meets the target; a target the layer cannot make
(a roller end's bulge at nu = 0.49 below ~3e-4) is still refused with where and by how much.

The system is the device matrix's base device (ehd_reduced.device_matrix: 20 mm x 50 um,
E 10 kPa, the converging target 1.6 - 0.5 tanh, no slip) in its dimensionless groups, so that
the tests need neither pint nor the device files; at nu = 0.49 the plain correction took 16 to
reach 1e-3 (0.042, 0.0082, 0.0041, 0.0028, ... 0.00099)."""
import inspect
import math
import re

import numpy as np
import pytest

from ehd_reduced import extended as ex
from ehd_reduced.errors import InfeasibleTargetError

KW = dict(gamma=0.005, kappa=0.2, phi0=1.40625e-05, beta=0.02)


def target(x):
    return 1.6 - 0.5 * np.tanh(np.asarray(x, float))


def corrections(des):
    """The number of layers solved and their max error / max target, from the design's record."""
    text = des.regularisation[0]
    n = int(re.search(r"(\d+) thickness corrections", text).group(1))
    history = [float(e) for e in text.split("max error / max target ")[1].split(", ")]
    assert len(history) == n
    return n, history


MODELS = {  # the four extended models of ehd_reduced.layer_models (plane-strain in the slit)
    "plane-strain": dict(nu=0.49),
    "product": dict(nu=0.45, width=1.0, sides="free"),
    "product-span": dict(nu=0.45, width=1.0, sides="clamped", film="span"),
    "layer-3d": dict(nu=0.45, width=1.0, sides="free", layer_3d=True),
}


@pytest.mark.parametrize("model", list(MODELS))
def test_round_trip_meets_tol_1e_3_in_a_few_corrections(model):
    """Design with tol 1e-3, forget every cached layer, solve the designed layer afresh with
    solve_extended: its gap meets the target within tol; it took at most 10 layers (the plain
    correction needed 16 for the plane-strain layer at nu = 0.49)."""
    opts = MODELS[model]
    des = ex.inverse_b_extended(target, 0.0, tol=1e-3, **KW, **opts)
    assert des.tol == 1e-3
    n, history = corrections(des)
    assert n <= 10 and history[-1] <= 1e-3 and history[0] > 1e-3
    ex.clear_caches()
    q, h, e = ex.default_mesh("free")  # the design's layer mesh
    again = ex.solve_extended(des.xi, 0.0, gamma=des.gamma, kappa=des.kappa, phi0=des.phi0, p0_bar=des.p0_bar,
                              beta=des.beta, x=des.x, estimate=False, degree=q, h_max=h, end_fraction=e, **opts)
    scale = np.abs(des.gap_target).max()
    miss = np.abs(again.gap - des.gap_target).max() / scale
    assert miss <= des.tol
    assert miss == pytest.approx(des.target_error / scale, rel=1e-6, abs=1e-9)


def test_a_tighter_tol_converges_where_the_plain_correction_crawled():
    """tol 3e-4 on the clamped product layer at nu = 0.45: met in at most 10 layers (the plain
    correction's 13 ran 0.008, 0.0021, 0.00098, 0.00066, 0.00053, ...), below 1e-3 by the third."""
    des = ex.inverse_b_extended(target, 0.0, tol=3e-4, **KW, nu=0.45, width=1.0, sides="clamped")
    n, history = corrections(des)
    assert history[-1] <= 3e-4 and n <= 10
    assert min(history[:3]) <= 1e-3


def test_a_roller_ends_bulge_is_refused_with_where_and_by_how_much():
    """The nearly incompressible layer's roller end (nu = 0.49): the misfit narrows to the end's
    boundary layer and stalls near 3e-4 of the max target; tol 1e-4 is refused, at the end,
    with the miss; accept="miss" returns the best layer with it."""
    kw = dict(KW, nu=0.49, tol=1e-4, max_iter=12)
    with pytest.raises(InfeasibleTargetError, match="missed by the extended-layer design") as err:
        ex.inverse_b_extended(target, 0.0, **kw)
    assert abs(err.value.x) > 4.5  # at an end (x = +-5)
    assert 1e-4 * 2.1 < err.value.miss < 2e-3 * 2.1
    assert "after 12 corrections" in str(err.value) and "roller end" in str(err.value)
    des = ex.inverse_b_extended(target, 0.0, accept=("miss",), **kw)
    assert any(a.startswith("extended-layer correction: max |gap - target|") for a in des.accepted)
    n, history = corrections(des)
    assert n == 12 and des.target_error == pytest.approx(min(history) * np.abs(des.gap_target).max(), rel=0.05)


def test_one_correction_is_the_start_layer():
    """max_iter=1 (ehd3d design's start): the start layer solved once, not corrected; the
    default tol stays 1e-2 (the paper's fig3b designs with Table II's layer cannot meet 1e-3)."""
    assert inspect.signature(ex.inverse_b_extended).parameters["tol"].default == 1e-2
    des = ex.inverse_b_extended(target, 0.0, max_iter=1, accept=("miss",), tol=1e-3, **KW, nu=0.45)
    n, history = corrections(des)
    assert n == 1 and history[0] > 1e-3 and des.accepted


@pytest.mark.parametrize("memory", [5, 8])
def test_anderson_step_solves_a_linear_fixed_point(memory):
    """Type-II Anderson with mixing 1 on r(u) = b - A u is GMRES: n + 1 steps solve n unknowns
    (the plain step u + r diverges here: A's eigenvalues reach 1.9)."""
    rng = np.random.default_rng(3)
    Q, _ = np.linalg.qr(rng.standard_normal((4, 4)))
    A = Q @ np.diag([0.05, 0.3, 1.0, 1.9]) @ Q.T
    b = rng.standard_normal(4)
    mix = ex._Anderson(memory)
    u = np.zeros(4)
    for _ in range(5):
        u = u + mix.step(u, b - A @ u)
    np.testing.assert_allclose(A @ u, b, atol=1e-9)
    assert math.isfinite(float(np.abs(u).max()))
