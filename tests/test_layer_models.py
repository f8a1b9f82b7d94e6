"""The layer models' front (ehd_reduced.layer_models): the auto rule on a table of layers, the
honesty of its expected error on the layer map (in place and left one out) and on the committed
validation's scenes (an independent set of references), every refused combination, and the
shipped JSON against docs/layer-map.csv."""
import copy
import json
import math
import shutil
from pathlib import Path

import pytest

from ehd_reduced import layer_models as lm

ROOT = Path(__file__).resolve().parents[1]
MAP_CSV = ROOT / "docs" / "layer-map.csv"
CELLS_CSV = ROOT / "docs" / "layer-3d-cells.csv"
TABLE = lm.load_table()
POINTS = {p["point"]: p for p in TABLE["points"]}


def _at(point, **kw):
    """(Layer, beta_over_kappa, kappa) of a map point (overrides in kw)."""
    p = POINTS[point]
    slit = p["cls"] == "slit"
    layer = lm.Layer(nu=p["nu"], width=math.inf if slit else p["width"], sides=None if slit else p["cls"], **kw)
    kappa = None if slit else p["delta_over_W"] * p["width"] / p["thickness"]
    return layer, p["thickness"], kappa


def _layer_of(p):
    return _at(p["point"])


# ------------------------------------------------------------------ (a) the rule on a table of layers
THIN, THICK = POINTS["fig3b-table1-wL-w1.0-free"]["thickness"], POINTS["fig6a-table1-wL-w1.0-free"]["thickness"]
THIN2, THICK2 = POINTS["fig3b-table2-wL-w1.0-free"]["thickness"], POINTS["fig6a-table2-wL-w1.0-free"]["thickness"]

#: (layer, Delta_max / x_c, kappa, the model auto picks, holds within 1 %, extrapolated, words the reason has)
CASES = [
    # the slit: Winkler holds for the slender layer up to nu = 0.46; the plane-strain layer beyond
    (lm.Layer(nu=0.3), THIN, None, "winkler", True, False, ["cheapest"]),
    (lm.Layer(nu=0.3), THICK, None, "plane-strain", True, False, ["cheaper: winkler"]),
    (lm.Layer(nu=0.499), THIN, None, "plane-strain", True, False, ["cheaper: winkler"]),
    (lm.Layer(nu=0.499), THICK, None, "plane-strain", True, False, ["plane-strain"]),
    # W = L, nu 0.46 and 0.49, thin and thick layers, free and clamped sides
    (lm.Layer(nu=0.46, width=1.0, sides="free"), THIN, 0.2, "product", True, False, ["cheaper: winkler"]),
    (lm.Layer(nu=0.46, width=1.0, sides="clamped"), THIN, 0.2, "winkler", True, False, ["cheapest"]),
    (lm.Layer(nu=0.46, width=1.0, sides="free"), THICK, 0.2, "product", True, False, ["product"]),
    (lm.Layer(nu=0.46, width=1.0, sides="clamped"), THICK, 0.2, "product", True, False, ["product"]),
    (lm.Layer(nu=0.49, width=1.0, sides="free"), THIN2, 0.2, "product-span", True, False, ["product 3.2 %"]),
    (lm.Layer(nu=0.49, width=1.0, sides="clamped"), THIN2, 0.2, "product", True, False, ["product"]),
    (lm.Layer(nu=0.49, width=1.0, sides="free"), THICK2, 0.2, "layer-3d", True, False, ["product-span 7.2 %"]),
    (lm.Layer(nu=0.49, width=1.0, sides="clamped"), THICK2, 0.2, "product", True, False, ["product"]),
    # W = L/10
    (lm.Layer(nu=0.46, width=0.1, sides="free"), THIN, 0.2, "layer-3d", True, False, ["layer-3d"]),
    (lm.Layer(nu=0.49, width=0.1, sides="clamped"), THICK2, 0.2, "layer-3d", True, False, ["layer-3d"]),
    (lm.Layer(nu=0.49, width=0.1, sides="free"), THICK2, 0.2, "product-span", False, False,
     ["no model is expected to hold within 1 %", "may miss by up to 1.8 %"]),
    # W = L/30, thick, nu 0.49: clamped, no model within 1 % (the product 10.9 %, the 3D layer 1.16 %);
    # free, the product holds (0.67 %)
    (lm.Layer(nu=0.49, width=0.03, sides="clamped"), THICK2, 0.2, "layer-3d", False, False,
     ["no model is expected to hold within 1 %", "may miss by up to 1.2 %"]),
    (lm.Layer(nu=0.49, width=0.03, sides="free"), THICK2, 0.2, "product", True, False, ["product"]),
    # a thickness rounded in its third digit is the map's point (LEVEL_TOL)
    (lm.Layer(nu=0.49, width=0.03, sides="free"), 0.919, 0.2, "product", True, False, ["product"]),
    # outside the map's range: nu 0.3 at finite width, W = 3 L, a layer thinner than the map's
    (lm.Layer(nu=0.3, width=1.0, sides="free"), THIN, 0.2, "product", True, True,
     ["extrapolated", "nu below the map's range", "2 steps"]),
    (lm.Layer(nu=0.46, width=3.0, sides="free"), THIN, 0.2, "product-span", True, True,
     ["extrapolated", "Delta_max / W below the map's range", "cheaper: winkler 2.1 %, product 1.6 %"]),
    (lm.Layer(nu=0.46, width=0.1, sides="free"), 0.1, 0.2, "layer-3d", False, True,
     ["no model is expected to hold", "extrapolated", "Delta_max / x_c below the map's range"]),
    (lm.Layer(nu=0.499), 0.1, None, "plane-strain", True, True, ["extrapolated", "Delta_max / x_c below"]),
    # side rollers: no map points, the slit's plane-strain layer
    (lm.Layer(nu=0.46, width=1.0, sides="rollers"), THIN, 0.2, "plane-strain", True, True,
     ["side rollers have no map points"]),
]


@pytest.mark.parametrize("layer, t, kappa, model, holds, extrapolated, words", CASES)
def test_auto_on_a_table_of_layers(layer, t, kappa, model, holds, extrapolated, words):
    c = lm.choose(layer, t, kappa)
    assert c.model == model, c.reason
    assert c.holds is holds and c.extrapolated is extrapolated, c.reason
    assert c.expected_error is not None and math.isfinite(c.expected_error) and c.expected_error > 0
    assert (c.expected_error <= lm.THRESHOLD) is holds
    for w in words:
        assert w in c.reason, (w, c.reason)
    assert model in c.reason
    assert c.cells == (lm.DEFAULT_CELLS if model == "layer-3d" else None)
    assert c.alternatives[model] == c.expected_error
    # auto is the cheapest that holds, or the best where none does
    alts = {n: e for n, e in c.alternatives.items()}
    ok = [n for n, e in alts.items() if e <= lm.THRESHOLD]
    if ok:
        assert model == min(ok, key=lambda n: lm.MODELS[n].rank)
    else:
        assert c.expected_error == min(alts.values())


def test_a_named_model_gets_its_expected_error_and_what_auto_would_pick():
    layer, t, kappa = _at("fig6a-table2-wL-w1.0-free", model="product-span")
    c = lm.choose(layer, t, kappa)
    assert c.model == "product-span" and not c.holds
    assert c.expected_error == pytest.approx(POINTS["fig6a-table2-wL-w1.0-free"]["errors"]["product-span"])
    assert "as named" in c.reason and "above the 1 % threshold" in c.reason and "auto would pick layer-3d" in c.reason


def test_the_3d_layer_with_other_cells_says_its_error_is_the_default_meshs():
    layer, t, kappa = _at("fig6a-table2-wL-w0.1-free", model="layer-3d", cells=(40, 8, 14))
    c = lm.choose(layer, t, kappa)
    assert c.cells == (40, 8, 14)
    assert "not measured at 40 x 8 x 14" in c.reason
    assert c.expected_error == pytest.approx(POINTS["fig6a-table2-wL-w0.1-free"]["errors"]["layer-3d"])


@pytest.mark.skipif(not CELLS_CSV.exists(), reason="no 3D layer cell study")
def test_the_3d_layer_tall_free_sides_carry_its_mesh_change_as_an_estimate():
    layer, t, kappa = _at("fig6a-table2-wL-w0.1-free", model="layer-3d")
    c = lm.choose(layer, t, kappa)
    assert c.mesh_change is not None and c.mesh_change > 0
    assert "an estimate of its own mesh error, not an error against a 3D reference" in c.reason


@pytest.mark.parametrize("ends", ["free", "clamped"])
def test_ends_the_map_does_not_have_are_not_estimated(ends):
    c = lm.choose(lm.Layer(nu=0.46, ends=ends), THIN)
    assert c.model == "plane-strain" and c.expected_error is None and not c.holds and c.extrapolated
    assert f"ends={ends!r} is not estimated" in c.reason and "winkler" not in c.alternatives
    c = lm.choose(lm.Layer(nu=0.49, ends=ends, width=1.0), THICK2, 0.2)
    assert c.expected_error is None and c.model == "layer-3d"


def test_the_picks_at_three_map_points():
    for point, model in (("fig3b-table1-wL-w1.0-free", "product"), ("fig3b-table2-wL-w1.0-free", "product-span"),
                         ("fig6a-table2-wL-w1.0-free", "layer-3d")):
        layer, t, kappa = _at(point)
        c = lm.choose(layer, t, kappa)
        assert c.model == model and (c.cells == lm.DEFAULT_CELLS) is (model == "layer-3d")
        assert lm.MODELS[model].film == ("averaged" if model == "product" else "span")


def test_the_slits_two_models_through_the_front():
    """The front solves with the model the rule picks (cheap in the slit)."""
    import ehd_reduced as er
    from ehd_reduced import cases
    for case, model in (("fig3b", "winkler"), ("fig6a", "plane-strain")):
        d = cases.run(case, "table1")
        c = lm.choose(lm.Layer(nu=0.46), d.beta / d.kappa)
        assert c.model == model
        res = er.solve(d.xi_at, d.b_over_H_at, gamma=d.gamma, kappa=d.kappa, phi0=d.phi0, p0_bar=d.p0_bar, nu=0.46,
                       beta=d.beta, **({} if model == "winkler" else dict(estimate=False)))
        assert res.layer_model["model"] == model and res.layer_model["expected_error"] == c.expected_error
        assert res.gap.max() > 1.0 and (model == "winkler") is (type(res).__name__ == "ForwardResult")


# ------------------------------------------------------------------ (b) honesty on the layer map
def test_on_every_map_point_every_models_error_is_at_most_its_expected_error():
    for p in TABLE["points"]:
        c = lm.choose(*_layer_of(p))
        assert not c.extrapolated, p["point"]
        for m, e in p["errors"].items():
            assert e <= c.alternatives[m] * (1 + 1e-12), (p["point"], m)
        assert p["errors"][c.model] <= c.expected_error * (1 + 1e-12)


def leave_one_out(table=TABLE):
    """Per map point, with it dropped and the table rebuilt: (point, auto's model, expected,
    actual) and every model's under-statement (point, model, expected, actual)."""
    picks, misses = [], []
    for p in table["points"]:
        t = lm.without(table, p["point"])
        layer, th, kappa = _layer_of(p)
        c = lm.choose(layer, th, kappa, table=t)
        picks.append((p["point"], c.model, c.expected_error, p["errors"][c.model], c.extrapolated))
        for m, e in p["errors"].items():
            if e > c.alternatives[m]:
                misses.append((p["point"], m, c.alternatives[m], e))
    return picks, misses


def test_leave_one_out(capsys):
    """Drop each point, rebuild, and compare: how often and by how much the expected error would
    under-state the dropped point. The bounds asserted are the data's (docs/layer-map.csv of this
    commit: 8 of 42 points for auto's pick, at most 3.3 x; 19 of the 148 point-model pairs), to
    notice a rule or map that does worse, not a property of the rule."""
    picks, misses = leave_one_out()
    under = [r for r in picks if r[3] > r[2]]
    with capsys.disabled():
        print("\nleave-one-out, auto's pick: point | model | expected | actual")
        for point, model, e, a, ext in picks:
            print(f"{point} | {model} | {100 * e:.3f} %{' (extrapolated)' if ext else ''} | {100 * a:.3f} %"
                  f"{'  UNDER x%.2f' % (a / e) if a > e else ''}")
        print(f"under-stated for auto's pick on {len(under)} of {len(picks)}; over all models {len(misses)} of "
              f"{sum(len(p['errors']) for p in TABLE['points'])} pairs")
    assert len(under) <= 8
    assert max(a / e for _, _, e, a, _ in under) <= 3.3
    assert len(misses) <= 19


# ------------------------------------------------------------------ (c) the validation's scenes
def _validation_rows():
    """(label, Layer, beta/kappa, kappa, {model: actual}, level) of the committed validation:
    the appendix scenes against the Richardson-extrapolated 3D/2D reference, and the boundary-
    condition variants against their own medium-level run."""
    from geo.scene import load
    summary = json.loads((ROOT / "validation" / "summary.json").read_text())
    rows = []

    def layer_of(scene, ends, sides):
        fin = scene.dimension == 3
        return lm.Layer(nu=scene.system.nu, ends=ends, width=scene.W / scene.L if fin else math.inf,
                        sides=sides if fin else None), fin

    for r in summary["results"]:
        sc = load(ROOT / "scenes" / f"{r['scene']}.toml")
        d = sc.design()
        s = max(r["gap_ext"])
        layer, fin = layer_of(sc, "rollers", sc.boundary.layer_sides)
        act = {"winkler": r["diff_max"] / s}
        if fin:
            act.update({"product": r["diff_max_extended"] / s, "product-span": r["diff_max_span"] / s,
                        "layer-3d": r["diff_max_3d"] / s})
        else:
            act["plane-strain"] = r["diff_max_extended"] / s
        rows.append((r["scene"], layer, d.beta / d.kappa, d.kappa, act, "extrapolated"))
    for scene, level, name, info in summary["sensitivity"]:
        sc = load(ROOT / "scenes" / f"{scene}.toml")
        d = sc.design()
        s = info["gap_max_3d"]
        b = info["boundary"]
        layer, fin = layer_of(sc, b["layer_ends"], b.get("layer_sides"))

        def g(k):
            return (info.get(k) or {}).get("max")
        act = {"winkler": g("gap_difference") / s}
        ext = "plane-strain" if not fin or layer.sides == "rollers" else "product"
        act[ext] = g("gap_difference_extended") / s
        if g("gap_difference_span") is not None:
            act["product-span"] = g("gap_difference_span") / s
        if g("gap_difference_3d") is not None:
            act["layer-3d"] = g("gap_difference_3d") / s
        rows.append((f"{scene}, {name}", layer, d.beta / d.kappa, d.kappa, act, level))
    return rows, summary


def test_validation_scenes(capsys):
    """The independent set: the expected error is against the layer map's references (3D at the
    medium level); the validation's scenes are against the Richardson extrapolation of three
    levels. Asserted: auto's pick's actual error is at most its expected error plus the largest
    own error of a medium-level 3D reference in this validation (its level_errors, read here);
    its misses of the expected error alone are printed (and in the report). Ends other than
    rollers: not estimated (no map points), said in the reason."""
    rows, summary = _validation_rows()
    u_med = max(r["level_errors"]["medium"] / max(r["gap_ext"]) for r in summary["results"] if "wL" in r["scene"])
    assert 0.005 < u_med < 0.01
    lines, misses = [], []
    for label, layer, t, kappa, act, level in rows:
        c = lm.choose(layer, t, kappa)
        a = act[c.model]
        e = c.expected_error
        lines.append(f"{label} | {layer.layer_class} nu {layer.nu:g} W/L {layer.width:g} ends {layer.ends} | {c.model} | "
                     f"{'not estimated' if e is None else '%.3f %%' % (100 * e)} | {100 * a:.3f} % ({level})"
                     + ("" if e is None or a <= e else f"  MISS +{100 * (a - e):.3f} pp"))
        if layer.ends != "rollers":
            assert e is None and "not estimated" in c.reason and layer.ends in c.reason
            continue
        if a > e:
            misses.append((label, c.model, e, a))
        assert a <= e + u_med, (label, c.model, e, a, c.reason)
        for m, am in act.items():  # every model, where the map has it
            assert am <= c.alternatives[m] + u_med + 0.0015, (label, m, c.alternatives[m], am)
    with capsys.disabled():
        print("\nvalidation: scene | layer | auto | expected | actual")
        print("\n".join(lines))
        print(f"auto's pick above its expected error on {len(misses)} of {len(rows) - 2} scenes (max "
              f"+{100 * max(a - e for *_, e, a in misses):.3f} pp); bound used: + {100 * u_med:.3f} % (the largest "
              "medium-level 3D reference's own error)")


# ------------------------------------------------------------------ (d) refused combinations
REFUSED = [
    (dict(nu=None), r"nu \(the layer's Poisson ratio\) is required"),
    (dict(nu=0.5), r"nu must lie in \[0, 0.5\)"),
    (dict(nu=-0.1), r"nu must lie in \[0, 0.5\)"),
    (dict(nu=float("nan")), "nu"),
    (dict(nu="soft"), "nu"),
    (dict(nu=0.4, ends="pinned"), "ends must be one of 'rollers', 'free', 'clamped'"),
    (dict(nu=0.4, width=0.0), r"width \(W / L"),
    (dict(nu=0.4, width=-1.0), r"width \(W / L"),
    (dict(nu=0.4, width=float("nan")), r"width \(W / L"),
    (dict(nu=0.4, width="wide"), r"width \(W / L"),
    (dict(nu=0.4, width=True), r"width \(W / L"),
    (dict(nu=0.4, sides="free"), "sides does not apply to the 2D slit"),
    (dict(nu=0.4, width=1.0, sides="glued"), "sides must be one of 'free', 'clamped', 'rollers'"),
    (dict(nu=0.4, model="extended"), "model must be one of 'auto', 'winkler', 'plane-strain'"),
    (dict(nu=0.4, model="product"), "model='product' does not apply to the 2D slit"),
    (dict(nu=0.4, model="product-span"), "model='product-span' does not apply to the 2D slit"),
    (dict(nu=0.4, model="layer-3d"), "model='layer-3d' does not apply to the 2D slit"),
    (dict(nu=0.4, width=1.0, model="plane-strain"), "model='plane-strain' does not apply at finite width with sides='free'"),
    (dict(nu=0.4, width=1.0, sides="clamped", model="plane-strain"),
     "model='plane-strain' does not apply at finite width with sides='clamped'"),
    (dict(nu=0.4, width=1.0, sides="rollers", model="product"), "model='product' does not apply with sides='rollers'"),
    (dict(nu=0.4, width=1.0, sides="rollers", model="product-span"),
     "model='product-span' does not apply with sides='rollers'"),
    (dict(nu=0.4, ends="free", model="winkler"), "ends='free' does not apply to model='winkler'"),
    (dict(nu=0.4, width=1.0, ends="clamped", model="winkler"), "ends='clamped' does not apply to model='winkler'"),
    (dict(nu=0.4, width=1.0, cells=(40, 4, 14)), r"cells \(the 3D layer's mesh\) apply only to model='layer-3d'"),
    (dict(nu=0.4, width=1.0, model="product", cells=(40, 4, 14)), "cells .* apply only to model='layer-3d'"),
    (dict(nu=0.4, cells=(40, 4, 14)), "cells .* apply only to model='layer-3d'"),
    (dict(nu=0.4, width=1.0, model="layer-3d", cells=(40, 4)), r"cells .* must be three integers \(nx, ny, nz\) in \[1, 400\]"),
    (dict(nu=0.4, width=1.0, model="layer-3d", cells=(40, 0, 14)), "cells .* must be three integers"),
    (dict(nu=0.4, width=1.0, model="layer-3d", cells=(40, 2.5, 14)), "cells .* must be three integers"),
    (dict(nu=0.4, width=1.0, model="layer-3d", cells=(40, 401, 14)), "cells .* must be three integers"),
    (dict(nu=0.4, width=1.0, model="layer-3d", cells="40x2x14"), "cells .* must be three integers"),
    (dict(nu=0.4, width=1.0, model="layer-3d", cells=(40, True, 14)), "cells .* must be three integers"),
]


@pytest.mark.parametrize("kw, message", REFUSED)
def test_refused(kw, message):
    with pytest.raises(ValueError, match=message):
        lm.Layer(**kw)


def test_accepted_combinations():
    assert lm.Layer(nu=0.4, width=1.0).sides == "free"
    assert lm.Layer(nu=0.4, width=1.0, sides="rollers", model="plane-strain").layer_class == "rollers"
    assert lm.Layer(nu=0.4, width=1.0, sides="rollers", model="layer-3d", cells=(40, 4, 14)).cells == (40, 4, 14)
    assert lm.Layer(nu=0.4, ends="clamped", model="plane-strain").ends == "clamped"
    assert lm.Layer(nu=0.4, width=1.0, model="winkler").model == "winkler"
    assert lm.Layer(nu=0, width=2).width == 2.0


def test_choose_refuses():
    with pytest.raises(ValueError, match=r"kappa \(x_c / L\) is required at finite width"):
        lm.choose(lm.Layer(nu=0.46, width=1.0), THIN)
    with pytest.raises(ValueError, match="beta_over_kappa must be > 0"):
        lm.choose(lm.Layer(nu=0.46), 0.0)
    with pytest.raises(ValueError, match="kappa must lie in"):
        lm.choose(lm.Layer(nu=0.46, width=1.0), THIN, kappa=0.0)
    with pytest.raises(TypeError, match="layer must be a Layer"):
        lm.choose(dict(nu=0.46), THIN)


def test_the_width_rule_has_the_extended_models_wording():
    from ehd_reduced.extended import solve_extended
    with pytest.raises(ValueError) as mine:
        lm.check_width(0.001, 2e-4)
    with pytest.raises(ValueError) as theirs:
        solve_extended(gamma=2e-4, kappa=0.2, phi0=1e-4, p0_bar=0.0, beta=0.05, nu=0.4, width=0.001, sides="free")
    assert str(mine.value) == str(theirs.value)
    assert lm.check_width(math.inf, 2e-4) == math.inf and lm.check_width(0.1, 2e-4) == 0.1


# ------------------------------------------------------------------ (e) the data
def _strip(table):
    t = copy.deepcopy(table)
    for k in ("date", "git_commit"):
        t["provenance"].pop(k, None)
    return t


def test_the_json_is_what_build_table_makes_from_the_layer_map():
    """Fails when docs/layer-map.csv (or the cell study) changes and the JSON was not
    regenerated: python3 -m ehd_reduced.layer_models build docs/layer-map.csv
    ehd_reduced/data/layer_map.json --cells docs/layer-3d-cells.csv --validation validation/summary.json"""
    lm.check_table(MAP_CSV)
    cells = CELLS_CSV if "layer_3d_cells" in TABLE else None
    summary = ROOT / "validation" / "summary.json" if "reference_error" in TABLE else None
    built = json.loads(json.dumps(lm.build_table(MAP_CSV, cells, summary), sort_keys=True))
    assert _strip(built) == _strip(TABLE)
    assert TABLE["provenance"]["csv"] == "docs/layer-map.csv"
    assert len(TABLE["points"]) == 42
    if cells is not None:
        assert TABLE["layer_3d_cells"]["sha256"] == lm._sha256(CELLS_CSV)


def test_a_changed_csv_is_noticed(tmp_path):
    changed = tmp_path / "layer-map.csv"
    shutil.copy(MAP_CSV, changed)
    with open(changed, "a") as fh:
        fh.write("\n")
    with pytest.raises(RuntimeError, match="regenerate it with"):
        lm.check_table(changed)


def test_the_ranks_follow_the_maps_measured_times():
    costs = TABLE["costs"]
    assert costs["winkler"]["median_ms"] is None and lm.MODELS["winkler"].rank == 0
    timed = sorted((n for n in lm.MODELS if n != "winkler"), key=lambda n: costs[n]["median_ms"])
    assert [lm.MODELS[n].rank for n in timed] == [1, 2, 3, 4]
    assert timed == ["plane-strain", "product", "product-span", "layer-3d"]


def test_markdown_table_is_generated_from_the_json():
    text = lm.markdown_table()
    rows = [ln for ln in text.splitlines() if ln.startswith("| ") and not ln.startswith("| model")]
    assert [r.split(" | ")[0][2:] for r in rows] == list(lm.MODEL_NAMES)
    assert TABLE["provenance"]["sha256"][:12] in text
    assert "1 %" in text


def test_the_command_line(tmp_path, capsys):
    out = tmp_path / "t.json"
    assert lm.main(["build", str(MAP_CSV), str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    assert json.loads(out.read_text())["provenance"]["sha256"] == TABLE["provenance"]["sha256"]
    assert lm.main(["choose", "--nu", "0.49", "--width", "0.03", "--sides", "clamped", "--beta-over-kappa",
                    str(THICK2), "--kappa", "0.2"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["model"] == "layer-3d" and rec["holds"] is False and "no model" in rec["reason"]
    assert lm.main(["choose", "--nu", "0.4", "--sides", "free", "--beta-over-kappa", "0.3"]) == 2
    assert "sides does not apply" in capsys.readouterr().err


@pytest.mark.skipif(not CELLS_CSV.exists(), reason="no 3D layer cell study")
def test_the_cell_study_covers_the_maps_tall_free_sides():
    """docs/layer-3d-cells.csv (python3 -m ehd3d.layer_map_cells) has every free-sides map point
    with Delta_max / W >= 0.5, at ny = 2, 4, 8, the change vanishing at the finest and largest at 2."""
    study = {p["point"]: p for p in TABLE["layer_3d_cells"]["points"]}
    tall = [p["point"] for p in TABLE["points"] if p["cls"] == "free" and p["delta_over_W"] >= 0.5]
    assert len(tall) == 10 and set(tall) <= set(study)
    for name in tall:
        ch = study[name]["change"]
        assert set(ch) == {"2", "4", "8"} and ch["8"] == 0.0 and ch["2"] > ch["4"] > 0
        p = POINTS[name]
        assert study[name]["delta_over_W"] == pytest.approx(p["delta_over_W"], rel=1e-12)
        assert study[name]["thickness"] == pytest.approx(p["thickness"], rel=1e-12)


def test_the_readme_table_is_the_generated_one():
    """README's "which model, where" table is markdown_table()'s output, not a copy that drifts."""
    from ehd_reduced import layer_models as lm
    readme = (ROOT / "README.md").read_text()
    inside = readme.split("<!-- layer-model table: generated -->\n")[1].split("\n<!-- /layer-model table -->")[0]
    assert inside.strip() == lm.markdown_table().strip()
