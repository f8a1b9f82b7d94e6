"""ehd3d design's reduced model: the plan's model is the one ehd_reduced.layer_models' auto rule
picks for the scene's layer (compared here with layer_models.choose on the scene's own nu,
ends, width and sides), the fit solves with that model's keywords, a layer the rule refuses is
an error naming the reason (exit 2, nothing written), and no Winkler fallback remains: a model
that fails raises and says so."""
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.dolfinx
pytest.importorskip("dolfinx")

ROOT = Path(__file__).resolve().parents[1]
ARGS = (None, None, 0.005, 8, None, None, 1, None)  # target, level, tolerance, max_iterations, fluid, width, ranks, GB
SCENES = ["fig3b-table1-2d", "fig3b-table2-2d", "fig3b-table2-wL", "fig6a-table2-wL", "fig3b-table2-wL10",
          "fig6a-table1-wL10"]


def _auto(scene, sides=None):
    """layer_models.choose on the scene's own layer (written out here from the scene)."""
    import geo
    from ehd_reduced import layer_models as lm
    sc = geo.load(scene)
    width = math.inf if sc.dimension == 2 else sc.geometry.width
    sides = None if sc.dimension == 2 else (sides or sc.boundary.layer_sides or "free")
    layer = lm.Layer(nu=sc.nu, ends=sc.boundary.layer_ends, width=width, sides=sides)
    return lm.choose(layer, sc.beta / sc.kappa, sc.kappa), layer


@pytest.mark.parametrize("name", SCENES)
def test_the_plan_s_model_is_the_auto_choice(name):
    """The plan's model, reason, expected error and solve keywords are layer_models.choose's for
    the scene's own layer; design.json's record holds them; a dear model's Jacobian is another
    model's (JACOBIAN_MODEL), said in the note, its residual still the chosen one."""
    from ehd3d.design import JACOBIAN_MODEL, _check_options
    from ehd_reduced import layer_models as lm
    scene = ROOT / "scenes" / f"{name}.toml"
    want, layer = _auto(scene)
    plan = _check_options(scene, *ARGS)
    c = plan.reduced.choice
    assert (c.model, c.reason, c.expected_error) == (want.model, want.reason, want.expected_error)
    assert plan.model == want.model and want.reason in plan.model_note
    assert plan.reduced.keywords == lm.solve_keywords(want, layer)
    sens = plan.reduced.sensitivity
    if want.model in JACOBIAN_MODEL:
        assert sens is not None and sens.model == JACOBIAN_MODEL[want.model] != want.model
        assert f"finite differences of the {sens.model} model" in plan.model_note
    else:
        assert sens is None
    rec = plan.reduced.record()
    assert (rec["model"], rec["reason"], rec["expected_error"]) == (want.model, want.reason, want.expected_error)
    assert rec["jacobian_model"] == (want.model if sens is None else sens.model)


def test_the_side_condition_given_on_the_command_line_is_the_one_chosen_for():
    from ehd3d.design import _check_options
    scene = ROOT / "scenes" / "fig6a-table1-wL10.toml"
    free, _ = _auto(scene, "free")
    clamped, _ = _auto(scene, "clamped")
    assert free.model != clamped.model  # product-span and layer-3d on today's map
    assert _check_options(scene, *ARGS).reduced.choice.model == free.model
    assert _check_options(scene, *ARGS, layer_sides="clamped").reduced.choice.model == clamped.model


class _Called(Exception):
    pass


def test_the_fit_solves_with_the_model_s_keywords_and_winkler_only_where_it_is_the_choice(monkeypatch):
    """_forward calls solve_extended with the chosen model's film (the span film on
    fig3b-table2-wL) and never ehd_reduced.solve; on a scene where auto picks Winkler the other
    way round."""
    import ehd_reduced
    import ehd_reduced.extended
    from ehd3d.design import _check_options, _forward
    calls = []

    def ext(*a, **kw):
        calls.append(("extended", kw))
        raise _Called

    def wink(*a, **kw):
        calls.append(("winkler", kw))
        raise _Called
    monkeypatch.setattr(ehd_reduced.extended, "solve_extended", ext)
    monkeypatch.setattr(ehd_reduced, "solve", wink)
    for name, want in (("fig3b-table2-wL", "extended"), ("fig3b-table1-2d", "winkler")):
        plan = _check_options(ROOT / "scenes" / f"{name}.toml", *ARGS)
        assert (plan.model == "winkler") == (want == "winkler")
        calls.clear()
        with pytest.raises(_Called):
            _forward(plan, np.full(plan.x.size, plan.scene.beta), 0.0)
        assert [c[0] for c in calls] == [want]
        if want == "extended":
            kw = calls[0][1]
            assert plan.model == "product-span" and kw["film"] == "span" and kw["layer_3d"] is None
            assert (kw["nu"], kw["ends"], kw["width"], kw["sides"]) == (0.49, "rollers", 1.0, "free")


def test_a_model_that_fails_raises_and_no_winkler_fallback_remains(monkeypatch):
    """The chosen model failing in the start (a ConvergenceError injected into the extended
    solve) is a RuntimeError naming the model; the Winkler solve is never tried."""
    import ehd_reduced
    import ehd_reduced.extended
    from ehd3d.design import _check_options, _start
    from ehd_reduced.errors import ConvergenceError
    plan = _check_options(ROOT / "scenes" / "fig3b-table2-wL.toml", *ARGS)
    winkler = []

    def fails(*a, **kw):
        raise ConvergenceError("injected: the span film did not converge")
    monkeypatch.setattr(ehd_reduced.extended, "inverse_b_extended", fails)
    monkeypatch.setattr(ehd_reduced.extended, "solve_extended", fails)
    monkeypatch.setattr(ehd_reduced, "solve", lambda *a, **kw: winkler.append(1))
    monkeypatch.setattr(ehd_reduced, "inverse_b", lambda *a, **kw: winkler.append(1))
    with pytest.raises(RuntimeError, match=r"the reduced model product-span failed on the design's start "
                                           r"\(ConvergenceError\): injected"):
        _start(plan)
    assert winkler == []
    src = (ROOT / "ehd3d" / "design.py").read_text()
    assert "check_layer_args" not in src and 'model, note = "winkler"' not in src


def test_a_layer_the_rule_refuses_is_a_value_error_naming_the_reason():
    from ehd3d.design import reduced_model
    with pytest.raises(ValueError, match=r"x\.toml: the design's reduced model .* cannot take this layer: nu must "
                                         r"lie in \[0, 0\.5\)"):
        reduced_model(0.5, "rollers", math.inf, None, 0.3, 0.2, 2e-4, source="x.toml")
    with pytest.raises(ValueError, match=r"width \(W / L\) must be at least 10 gamma"):
        reduced_model(0.49, "rollers", 1e-3, "free", 0.3, 0.2, 2e-4, source="x.toml")


def test_a_layer_the_rule_refuses_exits_2_with_nothing_written(tmp_path):
    """A 3D scene narrower than the finite-width models' rule (W = 5 H): exit 2 before anything
    is built, one line naming the scene and the rule."""
    text = (ROOT / "scenes" / "fig3b-table2-wL.toml").read_text().replace("width = 1.0  # W / L", "width = 0.001")
    scene = tmp_path / "narrow.toml"
    scene.write_text(text)
    out = tmp_path / "d"
    r = subprocess.run([sys.executable, "-m", "ehd3d", "design", str(scene), "--out", str(out)], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, (r.stdout, r.stderr)
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {scene}: the design's reduced model"), r.stderr
    assert "width (W / L) must be at least 10 gamma" in err[0]
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["narrow.toml"]


def test_the_fit_s_layer_is_the_chosen_model_s_with_the_cheaper_model_s_jacobian():
    """fig3b-table2-wL (the span film; its Jacobian from the product layer): the fit cuts the
    chosen model's miss of the target, and the layer's reduced gap is the span film's (a fresh
    solve of it), not the Jacobian model's, which differs from it by percents there."""
    from ehd3d.design import _forward, _start
    plan = _check_coarse("fig3b-table2-wL")
    assert plan.model == "product-span" and plan.reduced.sensitivity.model == "product"
    layer = _start(plan)
    T = plan.target_x
    span = _forward(plan, layer.thick, layer.p0_bar)
    np.testing.assert_allclose(layer.reduced_gap, span.gap, rtol=0, atol=1e-12)
    product = _forward(plan, layer.thick, layer.p0_bar, plan.reduced.sensitivity)
    assert np.abs(product.gap - span.gap).max() > 0.01 * T.max()
    assert np.abs(span.gap - T).max() < 0.01 * T.max()
    miss0 = float(layer.note.split("(from ")[1].split(";")[0])
    assert np.abs(span.gap - T).max() / T.max() < 0.5 * miss0


def _check_coarse(name):
    from ehd3d.design import _check_options
    return _check_options(ROOT / "scenes" / f"{name}.toml", None, "coarse", 0.005, 8, None, None, 1, None)
