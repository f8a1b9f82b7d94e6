"""The reduced model's front (ehd_reduced.front): one entry point per problem, the layer given once,
the model that holds chosen and recorded; the paper's Winkler layer untouched where no physics is
given; every combination that does not apply refused, naming the option."""

import numpy as np
import pytest

import ehd_reduced as er
from ehd_reduced import cases, forward, inverse, params
from ehd_reduced.extended import solve_extended
from ehd_reduced.layer_models import Layer

T2 = cases.run("fig3b", "table2")
KW = dict(gamma=T2.gamma, kappa=T2.kappa, phi0=T2.phi0, p0_bar=T2.p0_bar)
NU = params.system("table2").nu


def test_without_physics_the_front_is_the_papers_winkler_solve_bit_for_bit():
    a = er.solve(T2.xi_at, T2.b_over_H_at, **KW)
    b = forward.solve(T2.xi_at, T2.b_over_H_at, **KW)
    for name in ("x", "p", "gap", "dpdx", "shear_bottom"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert a.layer_model is None
    # and the case's own design (the paper's figures) is the same solve
    assert np.array_equal(er.solve(T2.xi_at, T2.b_over_H_at, **KW, x=T2.x).gap, T2.forward.gap)
    d = er.inverse_b(T2.gap_target, T2.b_over_H_at, gamma=T2.gamma, kappa=T2.kappa, phi0=T2.phi0, beta=T2.beta)
    d0 = inverse.inverse_b(T2.gap_target, T2.b_over_H_at, gamma=T2.gamma, kappa=T2.kappa, phi0=T2.phi0, beta=T2.beta)
    assert np.array_equal(d.xi, d0.xi) and d.layer_model is None


def test_the_physics_picks_the_model_and_the_result_records_it():
    r = er.solve(T2.xi_at, T2.b_over_H_at, **KW, nu=NU, beta=T2.beta, width=1.0, sides="free")
    lm = r.layer_model
    assert lm["model"] == "product-span" and 0 < lm["expected_error"] <= 0.01 and "product-span" in lm["reason"]
    # the model it names, solved by its method module, is the same solution
    ref = solve_extended(T2.xi_at, T2.b_over_H_at, **KW, beta=T2.beta, nu=NU, width=1.0, sides="free", film="span")
    assert np.array_equal(r.gap, ref.gap)
    # a Layer says the same as the keywords, and a named model is taken as named
    r2 = er.solve(T2.xi_at, T2.b_over_H_at, **KW, layer=Layer(nu=NU, width=1.0, sides="free", beta=T2.beta))
    assert np.array_equal(r2.gap, r.gap)
    r3 = er.solve(T2.xi_at, T2.b_over_H_at, **KW, layer="product", nu=NU, beta=T2.beta, width=1.0)
    assert r3.layer_model["model"] == "product" and "auto would pick product-span" in r3.layer_model["reason"]
    assert r3.layer_model["expected_error"] > 0.01  # the averaged film misses this channel (3.2 % in the map)


def test_the_winkler_layer_with_physics_states_its_expected_error():
    r = er.solve(T2.xi_at, T2.b_over_H_at, **KW, layer="winkler", nu=NU, beta=T2.beta)
    assert np.array_equal(r.gap, forward.solve(T2.xi_at, T2.b_over_H_at, **KW).gap)
    assert r.layer_model["model"] == "winkler" and r.layer_model["expected_error"] > 0.05  # 12 % in the slit


@pytest.mark.parametrize("method, options", [("ivp", dict(integrator="LSODA")), ("chebyshev", dict(n=64)),
                                             ("hermite-simpson", dict(max_points=4000)), ("fd-newton", dict(max_iter=40))])
def test_the_winkler_layer_with_physics_takes_every_option_of_its_solvers(method, options):
    """Each Winkler method's own option passes through the front unchanged (a list typed by hand
    in the front missed the ivp method's integrator)."""
    r = er.solve(T2.xi_at, T2.b_over_H_at, **KW, layer="winkler", nu=NU, beta=T2.beta, method=method, **options)
    ref = forward.solve(T2.xi_at, T2.b_over_H_at, **KW, method=method, **options)
    assert np.array_equal(r.gap, ref.gap) and r.method == ref.method


def test_the_spelling_of_earlier_releases_names_its_model():
    kw = dict(KW, nu=NU, beta=T2.beta, layer="extended")
    assert er.solve(T2.xi_at, 0.0, **kw).layer_model["model"] == "plane-strain"
    assert er.solve(T2.xi_at, 0.0, **kw, width=1.0, sides="rollers").layer_model["model"] == "plane-strain"
    assert er.solve(T2.xi_at, 0.0, **kw, width=1.0, sides="clamped").layer_model["model"] == "product"
    assert er.solve(T2.xi_at, 0.0, **kw, width=1.0, film="span").layer_model["model"] == "product-span"


@pytest.mark.parametrize("extra, words", [
    (dict(width=1.0), "width: describe the layer for its extended models and need nu"),
    (dict(nu=NU, beta=T2.beta, film="span"), "film: an option of layer='extended' only"),
    (dict(nu=NU, beta=T2.beta, layer_3d=True, width=1.0), "layer_3d: an option of layer='extended' only"),
    (dict(nu=NU, beta=T2.beta, sides="free"), "sides does not apply to the 2D slit"),
    (dict(nu=NU), "beta (max Delta / L, the layer's thickness, > 0) is required"),
    (dict(nu=NU, beta=T2.beta, layer="product"), "model='product' does not apply to the 2D slit"),
    (dict(nu=NU, beta=T2.beta, layer="product", width=1.0, cells=(4, 2, 4)), "cells (the 3D layer's mesh) apply only"),
    (dict(nu=NU, beta=T2.beta, width=1.0, sides="free", method="chebyshev"),
     "method: not an option of solve with model 'product-span'"),
    (dict(nu=NU, beta=T2.beta, layer="winkler", degree=4), "degree: not an option of solve with model 'winkler'"),
    (dict(nu=NU, beta=T2.beta, layer="winkler", ends="free"), "ends='free' does not apply to model='winkler'"),
    (dict(layer=Layer(nu=NU), nu=NU, beta=T2.beta), "nu: given both in layer=Layer(...) and as a keyword"),
    (dict(layer=Layer(nu=NU, beta=0.1), beta=T2.beta), "beta: "),
    (dict(nu=NU, beta=T2.beta, width=1e-4, sides="free"), "width (W / L) must be at least 10 gamma"),
    (dict(nu=NU, beta=T2.beta, layer="extended-ish"), "layer must be a Layer, one of"),
    (dict(beta=T2.beta), "beta: the paper's Winkler layer does not take it"),
])
def test_what_does_not_apply_is_refused_naming_the_option(extra, words):
    with pytest.raises(ValueError) as e:
        er.solve(T2.xi_at, T2.b_over_H_at, **KW, **extra)
    assert words in str(e.value), str(e.value)


def test_inverse_b_with_the_physics_round_trips_through_an_independent_solve():
    s = params.system("table2").dimensionless()

    def target(x):
        return 1.6 - 0.4 * np.tanh(x)
    d = er.inverse_b(target, 0.0, gamma=s.gamma, kappa=s.kappa, phi0=s.phi0, beta=s.beta, nu=NU)
    assert d.layer_model["model"] == "plane-strain" and d.forward.layer_model["model"] == "plane-strain"
    # the designed layer, solved again through the front with the same physics, gives the target
    r = er.solve(d.xi_at, d.b_over_H_at, gamma=d.gamma, kappa=d.kappa, phi0=d.phi0, p0_bar=d.p0_bar, x=d.x,
                 nu=NU, beta=d.beta)
    assert r.layer_model["model"] == "plane-strain"
    scale = np.abs(d.gap_target).max()
    assert np.abs(r.gap - d.gap_target).max() <= d.tol * scale
    # while the paper's Winkler design of the same target, under the same layer, misses it by more
    w = er.inverse_b(target, 0.0, gamma=s.gamma, kappa=s.kappa, phi0=s.phi0, beta=s.beta)
    rw = er.solve(w.xi_at, 0.0, gamma=w.gamma, kappa=w.kappa, phi0=w.phi0, p0_bar=w.p0_bar, x=w.x, nu=NU,
                  beta=w.beta)
    assert np.abs(rw.gap - w.gap_target).max() > 3 * d.tol * scale


def test_inverse_a_picks_among_the_models_it_has_and_round_trips():
    def xi(x):
        return 1.0 - 0.3 * np.exp(-x ** 2)
    kw = dict(gamma=T2.gamma, kappa=T2.kappa, phi0=T2.phi0, beta=T2.beta, nu=NU, width=1.0, sides="free")
    made = er.solve(xi, 0.5, p0_bar=30.0, layer="product", **kw)  # a gap the product layer makes
    d = er.inverse_a(made.gap_at, xi, **kw)
    # solve would pick product-span here; inverse A has only winkler, plane-strain and product
    assert d.layer_model["model"] == "product"
    assert "product-span, layer-3d left out: inverse_a does not have them" in d.layer_model["reason"]
    inner = np.abs(d.x) < 4
    assert np.abs(d.b_over_H - 0.5)[inner].max() <= 1e-2  # the slip that made it
    assert abs(d.p0_bar - 30.0) <= 1e-3 * 30.0
    with pytest.raises(ValueError, match="model 'product-span' has no inverse A"):
        er.inverse_a(made.gap_at, xi, **kw, layer="product-span")


def test_method_modules_do_not_import_the_front():
    import ast
    from pathlib import Path
    root = Path(er.__file__).parent
    for name in ("forward", "inverse", "extended", "layer", "layer3d", "layer_models"):
        tree = ast.parse((root / f"{name}.py").read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                mods = [node.module or ""] + [a.name for a in node.names]
                assert "front" not in mods and not any(m.endswith(".front") for m in mods), (name, mods)
