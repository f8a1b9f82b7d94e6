"""Scene files, node layout and tag names: no dolfinx or gmsh needed (host venv).

The twelve appendix scenes load and resolve to the paper's systems; every
bad key, type, range or region name is a ValueError naming it (and the file);
formulas go through the whitelisted parser, never eval; the node layout is
nested across levels and the thin-spot floor lifts exactly the thin nodes.
"""
import math
from pathlib import Path

import numpy as np
import pytest

import geo
from geo import layout, scene as gscene, tags
from ehd_reduced import TABLE1, TABLE2, cases

SCENES = Path(__file__).resolve().parent.parent / "scenes"
APPENDIX = [f"{c}-{s}-{w}" for c in ("fig3b", "fig6a") for s in ("table1", "table2") for w in ("wL", "wL10", "2d")]

MINIMAL_2D = '[case]\nname = "fig3b"\nsystem = "table1"\n[geometry]\ndimension = 2\n'
MINIMAL_3D = '[case]\nname = "fig3b"\nsystem = "table1"\n[geometry]\ndimension = 3\nwidth = 1.0\n'


def test_scene_module_imports_no_dolfinx_or_gmsh():
    import subprocess
    import sys

    code = "import sys, geo, geo.scene, geo.layout, geo.tags; print(any(m in sys.modules for m in ('dolfinx', 'gmsh')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=SCENES.parent)
    assert out.stdout.strip() == "False"


@pytest.mark.parametrize("name", APPENDIX)
def test_appendix_scene_loads_with_its_system_and_width(name):
    s = geo.load(SCENES / f"{name}.toml")
    case, system, width = name.split("-")
    ref = TABLE1 if system == "table1" else TABLE2
    assert (s.case.name, s.case.system) == (case, system)
    assert (s.L, s.H, s.E, s.nu, s.mu, s.rho, s.Q) == (ref.L, ref.H, ref.E, ref.nu, ref.mu, ref.rho, ref.Q)
    expected_W = {"wL": ref.L, "wL10": ref.L / 10, "2d": None}[width]
    if expected_W is None:
        assert s.W is None and s.dimension == 2 and s.boundary.layer_sides is None
    else:
        assert s.dimension == 3 and s.symmetry and s.W == pytest.approx(expected_W, rel=1e-12)
    assert s.boundary.layer_ends == "rollers"
    assert s.has_slip == (case == "fig6a")


def test_design_sets_thickness_and_outlet_pressure():
    s = geo.load(SCENES / "fig3b-table1-2d.toml")
    d = cases.run("fig3b", "table1")
    x_star = np.linspace(-s.L, s.L, 11)
    np.testing.assert_allclose(s.delta(x_star), d.beta * s.L * d.xi_at(x_star / (d.kappa * s.L)), rtol=1e-14)
    assert s.Delta_max == pytest.approx(d.beta * s.L, rel=1e-14)
    scale = d.kappa / (s.H / s.L) ** 3 * s.mu * s.Q / s.L**2
    assert s.p0 == pytest.approx(d.p0_bar * scale, rel=1e-14)
    assert s.reduced_x(s.L) == pytest.approx(5.0)


def test_defaults_fill_the_optional_sections():
    s = geo.loads(MINIMAL_3D)
    assert s.solver == gscene.SolverSpec("iqn-ils", 1e-8, 30, "auto", 1e-10)
    assert s.fluid == gscene.FluidSpec("navier-stokes") and s.fluid.inertia
    assert s.output.spanwise is True and s.boundary.layer_sides == "free" and s.boundary.fluid_sides == "no-slip"
    assert s.mesh.counts("coarse") == gscene.Counts(40, 2, 3, 4)
    assert s.mesh.counts("fine") == gscene.Counts(160, 8, 12, 16)
    assert geo.loads(MINIMAL_2D).mesh.counts("medium") == gscene.Counts(80, 4, 6, None)


@pytest.mark.parametrize("text, needle", [
    (MINIMAL_3D.replace("width = 1.0\n", "width = 1.0\nwidht = 1.0\n"), "widht"),
    (MINIMAL_3D + "[mesh]\nlevell = 'coarse'\n", "levell"),
    (MINIMAL_3D + "[mesh.coarse]\nnx = 4\nny = 2\n", "ny"),
    (MINIMAL_3D + "[solver]\ntol = 1e-8\n", "tol"),
    (MINIMAL_3D + "[outputs]\nfields = true\n", "outputs"),
])
def test_unknown_key_names_the_key_and_the_file(tmp_path, text, needle):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=needle) as exc:
        geo.load(path)
    assert str(path) in str(exc.value)


@pytest.mark.parametrize("text, needle", [
    (MINIMAL_2D + "width = 1.0\n", "width"),
    (MINIMAL_2D + "symmetry = true\n", "symmetry"),
    (MINIMAL_2D + "[boundary]\nlayer_sides = 'free'\n", "layer_sides"),
    (MINIMAL_2D + "[mesh.coarse]\nnz = 3\n", "nz"),
    (MINIMAL_2D + "[output]\nspanwise = true\n", "spanwise"),
    (MINIMAL_3D.replace("width = 1.0\n", ""), "width"),
    (MINIMAL_3D.replace("width = 1.0", "width = 0"), "width"),
    (MINIMAL_3D.replace("dimension = 3", 'dimension = "3"'), "dimension"),
    (MINIMAL_2D.replace('"fig3b"', '"fig9z"'), "name"),
    (MINIMAL_2D.replace('"table1"', '"table3"'), "system"),
    (MINIMAL_2D + "[mesh.coarse]\nnx = 0\n", "nx"),
    (MINIMAL_2D + "[mesh.coarse]\nny_solid = 0\n", "ny_solid"),
    (MINIMAL_2D + "[mesh.coarse]\nny_fluid = 2.5\n", "ny_fluid"),
    (MINIMAL_2D + "[mesh]\nthin_floor = 0\n", "thin_floor"),
    (MINIMAL_2D + "[mesh]\nthin_floor = nan\n", "thin_floor"),
    (MINIMAL_2D + "[mesh]\nlevel = 'ultra'\n", "level"),
    (MINIMAL_2D + "[boundary]\nlayer_ends = 'glued'\n", "layer_ends"),
    (MINIMAL_2D + "[solver]\ncoupling = 'newton'\n", "coupling"),
    (MINIMAL_2D + "[solver]\nmax_iterations = 0\n", "max_iterations"),
    (MINIMAL_2D + "[solver]\ninertia = true\n", r"\[solver\] inertia: is replaced by \[fluid\] model"),
    (MINIMAL_2D + "[fluid]\nmodel = 'euler'\n", r"\[fluid\] model: must be one of"),
    (MINIMAL_2D + "[solver]\nlayer_solver = 'cg'\n", r"\[solver\] layer_solver: must be one of"),
    (MINIMAL_2D + "[solver]\nlayer_rtol = 0.1\n", r"\[solver\] layer_rtol: must be <= 0.0001"),
    (MINIMAL_2D + "[solver]\ncontinuation_steps = 1\n", "unknown key 'continuation_steps'"),
    (MINIMAL_2D.replace("[geometry]\ndimension = 2\n", ""), "geometry"),
])
def test_bad_value_is_a_value_error_naming_the_key(text, needle):
    with pytest.raises(ValueError, match=needle):
        geo.loads(text, source="scene.toml")


def test_unreadable_file_and_bad_toml_name_the_file(tmp_path):
    with pytest.raises(ValueError, match="missing.toml"):
        geo.load(tmp_path / "missing.toml")
    bad = tmp_path / "broken.toml"
    bad.write_text("[case\nname = 1")
    with pytest.raises(ValueError, match="broken.toml.*TOML"):
        geo.load(bad)


def test_a_scene_that_is_not_utf8_names_the_file_and_the_line(tmp_path):
    latin1 = tmp_path / "latin1.toml"
    latin1.write_bytes(MINIMAL_2D.encode() + "# r\xe9sum\xe9\n".encode("latin-1"))
    n_lines = MINIMAL_2D.count("\n") + 1
    with pytest.raises(ValueError, match=rf"latin1.toml: not a UTF-8 text file \(byte \d+, line {n_lines}\)"):
        geo.load(latin1)


def test_custom_slip_formula_feeds_the_design():
    s = geo.loads(MINIMAL_2D.replace('system = "table1"', 'system = "table1"\nslip = "2*exp(-x**2)"'))
    d = s.design()
    assert "custom slip" in d.title
    np.testing.assert_allclose(d.b_over_H_at(np.array([0.0, 1.0])), [2.0, 2.0 * math.exp(-1.0)], rtol=1e-12)
    assert max(d.xi) == pytest.approx(1.0, abs=1e-6)  # inverse B rescaled
    assert s.has_slip


@pytest.mark.parametrize("formula", ["__import__('os').system('true')", "x.real", "open('f')", "[1, 2]",
                                     "lambda: 1", "sin(x, x)"])
def test_formulas_are_parsed_never_evaluated(formula):
    text = MINIMAL_2D.replace('system = "table1"', f'system = "table1"\nslip = "{formula}"')
    with pytest.raises(ValueError, match="slip"):
        geo.loads(text)


def test_to_dict_round_trips_through_from_dict():
    s = geo.load(SCENES / "fig6a-table2-wL10.toml")
    d = s.to_dict()
    d.pop("source")
    assert gscene.from_dict(d).to_dict() | {"source": s.source} == s.to_dict()


# ------------------------------------------------------------------ tags
def test_tag_ids_are_the_contract():
    assert (tags.FLUID, tags.SOLID) == (1, 2)
    assert [tags.INLET, tags.OUTLET, tags.BOTTOM, tags.INTERFACE, tags.PLATFORM, tags.LAYER_INLET_END,
            tags.LAYER_OUTLET_END, tags.FLUID_SIDE, tags.SOLID_SIDE, tags.FLUID_SYMMETRY,
            tags.SOLID_SYMMETRY] == list(range(11, 22))
    assert len(set(tags.NAMES.values())) == len(tags.NAMES)
    assert all(tags.name_of(v) == k for k, v in tags.NAMES.items())


@pytest.mark.parametrize("bad", ["flud", "", None])
def test_unknown_region_name_is_an_error_naming_it(bad):
    with pytest.raises(ValueError, match="unknown region name"):
        tags.id_of(bad)


def test_unknown_tag_id_is_an_error():
    with pytest.raises(ValueError, match="99"):
        tags.name_of(99)


# ------------------------------------------------------------------ layout
def test_x_nodes_are_nested_across_levels_and_graded_where_xi_is_steep():
    d = cases.run("fig3b", "table1")
    X = layout.x_map([d.xi_at], -5.0, 5.0, 3.0)
    coarse, medium = layout.uniform_nodes(X, 40), layout.uniform_nodes(X, 80)
    np.testing.assert_array_equal(medium[::2], coarse)
    h = np.diff(coarse)
    steep = np.argmax(np.abs(np.gradient(d.xi_at(coarse), coarse)))
    assert h[min(steep, h.size - 1)] < 0.5 * h.max()
    assert h.max() / h.min() == pytest.approx(4.0, rel=0.25)  # 1 + x_grading
    uniform = layout.uniform_nodes(layout.x_map([d.xi_at], -5.0, 5.0, 0.0), 10)
    np.testing.assert_allclose(uniform, np.linspace(-5, 5, 11), atol=1e-12)


@pytest.mark.parametrize("symmetry", [True, False])
def test_z_nodes_graded_toward_the_side_and_nested(symmetry):
    z4, z8 = layout.z_nodes(2.0, 4, 4.0, symmetry), layout.z_nodes(2.0, 8, 4.0, symmetry)
    np.testing.assert_allclose(z8[::2], z4, rtol=0, atol=1e-15)
    assert z4[-1] == 2.0 and z4[0] == (0.0 if symmetry else -2.0)
    h = np.diff(layout.z_nodes(2.0, 64, 4.0, True))
    assert h[0] / h[-1] == pytest.approx(4.0, rel=0.05)
    if not symmetry:
        assert z4.size == 9 and 0.0 in z4


def test_thin_spots_lifted_to_the_floor_and_reported():
    x = np.linspace(-1.0, 1.0, 21)
    raw = np.abs(x) + 0.0
    p = layout.sample_profile(x, raw, 0.15)
    assert p.floor == pytest.approx(0.15)
    assert p.count == 3 and p.delta.min() == pytest.approx(0.15)
    assert p.ranges == ((-0.1, 0.1),) or np.allclose(p.ranges, [(-0.1, 0.1)])
    rep = p.report("mm")
    assert rep["count"] == 3 and rep["x_range"] == pytest.approx([-0.1, 0.1]) and rep["min_raw_thickness"] == 0.0


@pytest.mark.parametrize("x, delta, needle", [
    ([0.0, 1.0, 2.0], [1.0, -0.5, 1.0], "-0.5"),
    ([0.0, 1.0, 2.0], [1.0, float("nan"), 1.0], "nan"),
    ([0.0, 1.0, 1.0], [1.0, 1.0, 1.0], "strictly increasing"),
    ([0.0, 2.0, 1.0], [1.0, 1.0, 1.0], "strictly increasing"),
    ([0.0, float("inf")], [1.0, 1.0], "finite"),
    ([0.0, 1.0], [1.0], "match"),
    ([0.0, 1.0], [0.0, 0.0], "> 0 somewhere"),
])
def test_bad_samples_are_errors_naming_the_value(x, delta, needle):
    with pytest.raises(ValueError, match=needle):
        layout.sample_profile(x, delta, 0.01)


@pytest.mark.parametrize("n", [0, -1, 2.0, True])
def test_zero_or_non_integer_cell_counts_are_errors(n):
    with pytest.raises(ValueError, match="nz"):
        layout.z_nodes(1.0, n, 2.0, True)


# ------------------------------------------------------------------ [layer]: a given profile
def _write_profile(path, x_mm, d_mm):
    path.write_text("x_mm,delta_mm\n" + "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(x_mm, d_mm)))


def test_a_layer_profile_reproduces_the_design_it_was_written_from(tmp_path):
    """The fig3b design written as a [layer] profile (its 1001 points, its outlet pressure) is the
    same layer: thickness between the points to 1e-5 of max Delta (PCHIP of a smooth profile),
    p0 exactly, beta to 1e-6 and the Winkler forward gap to 1e-8; the TOML that dumps() writes reads back."""
    base = geo.load(SCENES / "fig3b-table1-2d.toml")
    d = base.design()
    L_mm = 1e3 * base.L
    x_mm = d.x * d.kappa * L_mm
    x_mm[0], x_mm[-1] = -L_mm, L_mm
    _write_profile(tmp_path / "layer.csv", x_mm, d.beta * L_mm * d.xi)
    import tomllib
    tables = tomllib.loads((SCENES / "fig3b-table1-2d.toml").read_text())
    tables["layer"] = {"profile": "layer.csv", "p0_Pa": base.p0}
    (tmp_path / "scene.toml").write_text(gscene.dumps(tables, "a header\nof two lines"))
    s = geo.load(tmp_path / "scene.toml")
    assert s.layer is not None and s.layer.path == str(tmp_path / "layer.csv") and len(s.layer.x_mm) == 1001
    assert s.p0 == pytest.approx(base.p0, rel=1e-14)
    # beta: the largest sample (the design's max sits between grid points, found on a finer grid)
    assert s.beta == pytest.approx(base.beta * d.xi.max(), rel=1e-14) and s.beta == pytest.approx(base.beta, rel=1e-6)
    xs = np.linspace(-base.L, base.L, 4001)
    assert np.abs(s.delta(xs) - base.delta(xs)).max() < 1e-5 * base.Delta_max
    assert np.abs(s.design().gap - d.gap).max() < 1e-8
    assert s.target()(0.0) == pytest.approx(2.0)  # the case's target, for the comparison
    assert s.to_dict()["layer"]["points"] == 1001
    assert gscene.from_dict(tomllib.loads(gscene.dumps(tables)), str(tmp_path / "again.toml")).layer.p0_Pa == base.p0


def _scene_with(tmp_path, rows, p0="10.0"):
    (tmp_path / "layer.csv").write_text(rows)
    text = MINIMAL_2D + f'[layer]\nprofile = "layer.csv"\np0_Pa = {p0}\n'
    (tmp_path / "s.toml").write_text(text)
    return tmp_path / "s.toml"


@pytest.mark.parametrize("rows,needle", [
    ("x,d\n-50,1\n0,1\n25,1\n50,1\n", "header x_mm,delta_mm"),
    ("x_mm,delta_mm\n-50,1\n0,1\n0,1\n50,1\n", "line 4: x must increase strictly"),
    ("x_mm,delta_mm\n-50,1\n0,-1\n25,1\n50,1\n", "line 3: Delta (mm) must be > 0"),
    ("x_mm,delta_mm\n-50,1\n0,nan\n25,1\n50,1\n", "line 3: not finite"),
    ("x_mm,delta_mm\n-50,1\n0,one\n25,1\n50,1\n", "line 3: expected two numbers"),
    ("x_mm,delta_mm\n-50,1\n0,1\n25,1\n49,1\n", "x must run from -L to L = 50 mm"),
    ("x_mm,delta_mm\n-50,1\n50,1\n", "at least 4 points"),
])
def test_a_bad_profile_names_the_file_and_the_line(tmp_path, rows, needle):
    with pytest.raises(ValueError, match="s.toml: \\[layer\\] profile: .*layer.csv") as e:
        geo.load(_scene_with(tmp_path, rows))
    assert needle in str(e.value)


def test_layer_needs_its_profile_and_outlet_pressure(tmp_path):
    (tmp_path / "s.toml").write_text(MINIMAL_2D + '[layer]\nprofile = "layer.csv"\n')
    with pytest.raises(ValueError, match=r"\[layer\] p0_Pa: is required"):
        geo.load(tmp_path / "s.toml")
    with pytest.raises(ValueError, match="profile: /nonexistent/layer.csv: cannot read"):
        gscene.loads(MINIMAL_2D + '[layer]\nprofile = "/nonexistent/layer.csv"\np0_Pa = 1.0\n')


def test_dumps_refuses_what_toml_cannot_hold():
    with pytest.raises(ValueError, match="finite"):
        gscene.dumps({"a": {"v": float("nan")}})
    with pytest.raises(ValueError, match="control characters"):
        gscene.dumps({"a": {"v": "two\nlines"}})
    assert gscene.dumps({"a": {"s": 'q"\\', "b": True, "n": 3, "t": {"f": 1e-08}}}) == \
        '[a]\ns = "q\\"\\\\"\nb = true\nn = 3\n\n[a.t]\nf = 1e-08\n'
