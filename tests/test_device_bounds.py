"""A layer that can be made (issue 20): with the device's bounds (min/max thickness, max_slope)
binding, ``ehd_reduced design`` refuses the inverse-B layer naming where and by how much, or,
with ``accept=("layer_bounds",)``, gives the best layer within them (bounded least squares with
the design's own model). Judged against independent baselines: the inverse-B layer from the
front itself, the cut layer solved by the front with the same model, and the bounds' numbers.

The device (tests/data/bounds-bump.toml): the paper's Table I slit with a target that bulges to
1.9 H at 90 mm, whose inverse-B (Winkler) layer rises to 2.5 mm there, above max_thickness = 2
mm over x = 87.2-93.1 mm; 201 grid points keep each design well under a second."""
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pint")

from ehd_reduced import device, front  # noqa: E402
from ehd_reduced import device_design as dd  # noqa: E402
from ehd_reduced.errors import InfeasibleTargetError  # noqa: E402
from ehd_reduced.layer_models import Layer  # noqa: E402

DATA = Path(__file__).resolve().parent / "data"
N = 201


def _device(replace=(), extra=""):
    text = (DATA / "bounds-bump.toml").read_text()
    for a, b in replace:
        assert a in text
        text = text.replace(a, b)
    text = text.replace('min_thickness = "50 um"', 'min_thickness = "50 um"\n' + extra)
    return device.loads(text, source=str(DATA / "bounds-bump.toml"), base_dir=DATA)


def _inverse_b(dev):
    """The device's inverse-B design by the front itself (the Winkler layer): (x, layer m, design)."""
    g = dev.groups
    x = np.linspace(-1 / g.kappa, 1 / g.kappa, N)
    des = front.inverse_b(dev.target_gap, dev.slip_input, gamma=g.gamma, kappa=g.kappa, phi0=g.phi0, beta=g.beta,
                          x=x, layer=dev.layer("winkler"))
    return x, des.beta * np.asarray(des.xi) * dev.L, des


def _misfit(dev, x, des, layer_m):
    """(height - target) / max target of a layer solved by the front with the design's model and
    outlet pressure (the baseline: not the bounded design's code)."""
    g = dev.groups
    b = float(layer_m.max()) / dev.L
    r = front.solve(layer_m / layer_m.max(), dev.slip_input, gamma=g.gamma, kappa=g.kappa,
                    phi0=des.phi0 / des.beta * b, p0_bar=des.p0_bar, x=x, beta=b,
                    layer=Layer(nu=dev.nu, ends=dev.ends, width=dev.width_over_L, sides=dev.sides, model="winkler"))
    target = dev.target_gap(x)
    return (np.asarray(r.gap) - target) / np.abs(target).max()


def test_the_bound_violation_is_refused_with_where_and_by_how_much():
    dev = _device()
    with pytest.raises(InfeasibleTargetError) as e:
        dd.design(dev, layer_model="winkler", n_points=N)
    msg = str(e.value)
    # the inverse-B layer's own peak (computed here, not by the design)
    x, t, _ = _inverse_b(dev)
    x_mm = 1e3 * dev.x_inlet(x)
    i = int(np.argmax(t))
    assert 2.4e-3 < t[i] < 2.6e-3  # the bump's layer: 2.5 mm, above the 2 mm bound
    assert f"{1e3 * t[i]:.3g} mm thick at x = {x_mm[i]:.4g} mm, above the max_thickness 2 mm" in msg
    over = x_mm[t > 2e-3]
    assert f"over x = {over[0]:.4g}-{over[-1]:.4g} mm" in msg and "--accept layer_bounds" in msg


def test_the_bounded_layer_is_within_the_bounds_and_fits_better_than_the_cut_one():
    dev = _device()
    res = dd.design(dev, layer_model="winkler", n_points=N, accept=("layer_bounds",))
    t = res.thickness_m
    # (a) the bounds, to 1e-9 relative
    assert t.max() <= 2e-3 * (1 + 1e-9) and t.min() >= 50e-6 * (1 - 1e-9)
    # (b) against the cut layer, solved by the front with the same model and outlet pressure
    x, tb, des = _inverse_b(dev)
    assert res.outlet_pressure_Pa == pytest.approx(des.p0_bar * dev.pressure_scale, rel=1e-12)  # kept
    cut = np.clip(tb, 50e-6, 2e-3)
    r_cut = _misfit(dev, x, des, cut)
    r_opt = _misfit(dev, x, des, t)
    np.testing.assert_allclose(r_opt, (res.height_m - res.target_m) / res.target_m.max(), atol=1e-9)
    differs = np.abs(cut - tb) > 0
    assert differs.any()
    ss_cut, ss_opt = float(r_cut @ r_cut), float(r_opt @ r_opt)
    assert ss_opt < ss_cut  # better overall: measured 0.997 of the cut layer's (soft L1: the target held
    # where the bound does not bind, not the least sum of squares)
    # the cut layer's pressure error upstream of the bound (the gap above target there) is gone
    up = dev.x_inlet(x) < 85e-3
    assert np.abs(r_cut[up]).max() > 1.5e-3 and np.abs(r_opt[up]).max() < 1e-4  # measured 2.2e-3, 3e-6
    # and downstream of it, where no bound binds either, the target is held to the reported miss
    down = dev.x_inlet(x) > 95e-3
    assert np.abs(r_opt[down]).max() < dd.MISS_REPORTED
    # (c) the miss is reported where the bound binds: the stretch that names max_thickness
    # covers the optimised layer's active set and the inverse-B layer's violation, its worst
    # miss inside them
    x_mm = 1e3 * res.x_m
    active = x_mm[t >= 2e-3 * (1 - 1e-9)]
    viol = x_mm[tb > 2e-3]
    named = [m for m in res.bounded["misses"] if m["bound"] == "max_thickness"]
    assert len(named) == 1
    m = named[0]
    assert m["x_from_mm"] <= min(active[0], viol[0]) + 0.5 and m["x_to_mm"] >= max(active[-1], viol[-1]) - 0.5
    assert m["x_from_mm"] >= viol[0] - 2.0 and m["x_to_mm"] <= viol[-1] + 2.0
    assert viol[0] <= m["worst_x_mm"] <= viol[-1] and m["error_of_target"] < -0.05  # the gap below target
    text = [s for s in res.misses if "max_thickness 2 mm" in s]
    assert len(text) == 1 and f"x = {m['x_from_mm']:.4g}-{m['x_to_mm']:.4g} mm" in text[0]
    assert f"{100 * abs(m['error_of_target']):.2g} % below target" in text[0]
    assert "the layer would have to exceed the max_thickness 2 mm" in text[0]
    rec = res.record()
    assert rec["bounded"]["rms"] < rec["bounded"]["rms_start"] and rec["misses"] == list(res.misses)


def test_a_target_within_the_bounds_gives_the_inverse_b_layer_unchanged():
    dev = _device(replace=[('max_thickness = "2 mm"', 'max_thickness = "3 mm"')], extra="max_slope = 1")
    res = dd.design(dev, layer_model="winkler", n_points=N)
    _, tb, _ = _inverse_b(dev)
    assert res.bounded is None and not res.misses
    assert np.array_equal(res.thickness_m, tb)


def test_a_layer_steeper_than_max_slope_is_refused_naming_the_slope_and_where():
    dev = _device(replace=[('max_thickness = "2 mm"', 'max_thickness = "3 mm"')], extra="max_slope = 0.2")
    x, tb, _ = _inverse_b(dev)
    x_m = dev.x_inlet(x)
    s = np.diff(tb) / np.diff(x_m)
    k = int(np.argmax(np.abs(s)))
    assert 0.25 < abs(s[k]) < 0.35  # the bump's flank
    with pytest.raises(InfeasibleTargetError) as e:
        dd.design(dev, layer_model="winkler", n_points=N)
    msg = str(e.value)
    assert f"|dDelta/dx| = {abs(s[k]):.3g} at x = {1e3 * (x_m[k] + x_m[k + 1]) / 2:.4g} mm" in msg
    assert "above the max_slope 0.2" in msg and "max_thickness" not in msg


def test_accepted_the_layer_keeps_max_slope_and_the_thickness_bounds():
    dev = _device(extra="max_slope = 0.2")
    res = dd.design(dev, layer_model="winkler", n_points=N, accept=("layer_bounds",))
    t, x_m = res.thickness_m, res.x_m
    s = np.abs(np.diff(t) / np.diff(x_m))
    assert s.max() <= 0.2 * (1 + 1e-9) and s.max() >= 0.2 * (1 - 1e-6)  # binding, respected
    assert t.max() <= 2e-3 * (1 + 1e-9) and t.min() >= 50e-6 * (1 - 1e-9)
    x, tb, des = _inverse_b(dev)
    # the start it improves on: the cut layer lowered to the slope (computed here: min_j t_j + s |x - x_j|)
    cut = np.clip(tb, 50e-6, 2e-3)
    start = np.min(cut[None, :] + 0.2 * np.abs(x_m[:, None] - x_m[None, :]), axis=1)
    assert np.abs(np.diff(start) / np.diff(x_m)).max() <= 0.2 * (1 + 1e-9)
    r0, r1 = _misfit(dev, x, des, start), _misfit(dev, x, des, t)
    assert float(r1 @ r1) < float(r0 @ r0)
    assert any("max_slope 0.2" in m for m in res.misses)


def test_the_projection_is_feasible_and_exact_on_a_feasible_layer():
    """_project: a feasible layer comes back unchanged; any layer comes back within [lo, hi] with
    |slope| <= s, and equal to min_j (cut_j + s |x - x_j|) (the brute-force envelope)."""
    rng = np.random.default_rng(0)
    x = np.sort(rng.uniform(0, 1, 300))
    u = np.exp(rng.normal(0, 1, 300))
    t, src, free = dd._project(u, x, 0.3, 2.0, 0.5)
    cut = np.clip(u, 0.3, 2.0)
    np.testing.assert_allclose(t, np.min(cut[None, :] + 0.5 * np.abs(x[:, None] - x[None, :]), axis=1), rtol=1e-13)
    assert t.min() >= 0.3 and t.max() <= 2.0 and np.abs(np.diff(t) / np.diff(x)).max() <= 0.5 * (1 + 1e-12)
    np.testing.assert_allclose(t, cut[src] + 0.5 * np.abs(x - x[src]), rtol=1e-13)
    same, _, _ = dd._project(t, x, 0.3, 2.0, 0.5)
    np.testing.assert_array_equal(same, t)


def test_bad_n_points_is_refused():
    with pytest.raises(ValueError, match=r"n_points \(the model's grid\) must be an integer in \[21, 100001\]"):
        dd.design(_device(), n_points=5)
