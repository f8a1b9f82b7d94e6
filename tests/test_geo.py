"""The gmsh builder and its dolfinx mesh (run through docker/run; ``mpi`` tests also on 2 ranks).

Every appendix scene at the coarse level: each tag present, each measure
(volumes, facet areas) equal to its exact value to 1e-6 relative, min scaled
Jacobian > 0, the platform through Delta(x) at every node. Thin spots lifted
to the floor without bad cells; bad inputs are errors naming the value; the
command line writes its four files and fails cleanly on a bad scene. Imports
of dolfinx sit inside the tests so that the host venv can collect this file.
"""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import geo
from geo import tags

pytestmark = pytest.mark.dolfinx

ROOT = Path(__file__).resolve().parent.parent
SCENES = ROOT / "scenes"
APPENDIX = [f"{c}-{s}-{w}" for c in ("fig3b", "fig6a") for s in ("table1", "table2") for w in ("wL", "wL10", "2d")]
RTOL = 1e-6


def _small(dimension=3, symmetry=True, nx=8, extra=""):
    geom = f"dimension = {dimension}\n" + (f"width = 0.1\nsymmetry = {str(symmetry).lower()}\n" if dimension == 3 else "")
    counts = f"[mesh.coarse]\nnx = {nx}\nny_fluid = 1\nny_solid = 2\n" + ("nz = 2\n" if dimension == 3 else "")
    return geo.loads(f'[case]\nname = "fig3b"\nsystem = "table1"\n[geometry]\n{geom}{extra}{counts}', "small.toml")


def _polygon_area(x, d, H):
    """Area of the layer polygon (interface y = H from -L to L, back along the platform
    y = H + d) by the shoelace formula: an independent formula for the polyline's area."""
    px = np.concatenate([x, x[::-1]])
    py = np.concatenate([np.full_like(x, H), H + d[::-1]])
    return 0.5 * abs(np.dot(px, np.roll(py, -1)) - np.dot(py, np.roll(px, -1)))


def _platform_from_mesh(g):
    """(x, top y) of every node column of the dolfinx mesh, all ranks' nodes gathered."""
    X = np.concatenate(g.mesh.comm.allgather(g.mesh.geometry.x[:, :2]))
    keys, col = np.unique(np.round(X[:, 0], 9), return_inverse=True)
    top = np.full(keys.size, -np.inf)
    np.maximum.at(top, col, X[:, 1])
    xs = np.zeros(keys.size)
    np.add.at(xs, col, X[:, 0])
    return xs / np.bincount(col), top


def _check_measures(g, scene, layer_rtol=4e-3):
    """Every expected tag present with its measure equal to a value computed here independently
    of geo's own formulas: closed forms for the fluid slab, the shoelace area of the layer
    polygon, adaptive quadrature of the design's Delta(x) for the continuous layer."""
    from scipy.integrate import quad

    info = g.info
    mm = 1.0 / g.length_scale
    L, H = scene.L * mm, scene.H * mm
    span = 1.0 if scene.W is None else scene.W * mm * (1 if scene.symmetry else 2)
    x, d = g.x_nodes, g.delta_nodes
    floor = scene.mesh.thin_floor * scene.Delta_max * mm
    exact_vol = {"fluid": 2 * L * H * span, "solid": _polygon_area(x, d, H) * span}
    for region, value in exact_vol.items():
        assert info["volume"][region] == pytest.approx(value, rel=RTOL), region
        assert info["expected_volume"][region] == pytest.approx(value, rel=1e-12), region
    names = tags.facet_names(scene.dimension, scene.symmetry)
    assert set(info["area"]) == set(names)
    assert set(info["tags"]) == set(names) | {"fluid", "solid"}
    found = set(np.unique(g.facet_tags.values).tolist())
    found = set().union(*g.mesh.comm.allgather(found))
    assert found == {tags.NAMES[n] for n in names}
    for name in names:
        assert info["facets"][name] > 0, name
        assert info["area"][name] == pytest.approx(info["expected_area"][name], rel=RTOL), name
    assert info["expected_area"]["inlet"] == pytest.approx(H * span, rel=1e-12)
    assert info["expected_area"]["bottom"] == pytest.approx(2 * L * span, rel=1e-12)
    # the mesh's platform (top node of every column, read from the distributed dolfinx mesh)
    # lies at H + max(Delta(x), floor) of the design, at every node
    xs, top = _platform_from_mesh(g)
    assert xs.size == x.size
    np.testing.assert_allclose(top - H, np.maximum(scene.delta(xs * g.length_scale) * mm, floor), rtol=1e-12)

    def delta_c(t):
        return max(float(scene.delta(t * g.length_scale)) * mm, floor)

    continuous = quad(delta_c, -L, L, limit=400, epsabs=0, epsrel=1e-11)[0] * span
    assert info["solid_volume_continuous"] == pytest.approx(continuous, rel=1e-7)
    # the polyline's volume against the continuous Delta: second order in nx (the order itself
    # is measured on a closed-form profile below), 2.7e-3 at the 3D scenes' coarse nx = 20,
    # 1.5e-4 at the 2D scenes' nx = 40
    assert exact_vol["solid"] == pytest.approx(continuous, rel=layer_rtol)
    assert info["platform"]["max_node_deviation"] < 1e-12 * L
    assert info["min_scaled_jacobian"]["overall"] > 0


@pytest.mark.parametrize("name", APPENDIX)
def test_appendix_scene_coarse_mesh_is_tagged_measured_and_valid(name):
    scene = geo.load(SCENES / f"{name}.toml")
    g = geo.build(scene, level="coarse")
    _check_measures(g, scene)
    counts = scene.mesh.counts("coarse")
    cells = counts.nx * (counts.ny_fluid + counts.ny_solid) * (1 if counts.nz is None else counts.nz)
    assert g.info["cells"]["total"] == cells
    assert g.info["cells"]["fluid"] == counts.nx * counts.ny_fluid * (counts.nz or 1)
    assert g.mesh.topology.cell_name() == ("quadrilateral" if scene.dimension == 2 else "hexahedron")
    assert g.unit == "mm" and g.info["unit"] == "mm" and g.length_scale == 1e-3
    assert g.info["clamped"]["count"] == 0


@pytest.mark.mpi
@pytest.mark.parametrize("dimension, symmetry", [(2, False), (3, True), (3, False)])
def test_build_distributes_and_measures_on_all_ranks(dimension, symmetry):
    from mpi4py import MPI

    scene = _small(dimension, symmetry)
    g = geo.build(scene, comm=MPI.COMM_WORLD)
    _check_measures(g, scene, layer_rtol=0.05)
    assert g.info == MPI.COMM_WORLD.bcast(g.info, root=0)
    local = g.mesh.topology.index_map(g.mesh.topology.dim).size_local
    assert MPI.COMM_WORLD.allreduce(local) == g.info["cells"]["total"]
    if MPI.COMM_WORLD.size > 1:
        assert 0 < local < g.info["cells"]["total"]


@pytest.mark.parametrize("dimension", [2, 3])
def test_layer_volume_converges_at_second_order_to_a_closed_form(dimension):
    """Delta(x) = a + b cos(pi x / 2L) on uniform nodes: the exact layer area is
    2 a L + 4 b L / pi, and the polyline (trapezoid) underestimates it by
    h^2 (Delta'(L) - Delta'(-L)) / 12 = h^2 b pi / (12 L) + O(h^4). The assembled
    dolfinx volume must follow that, with observed order 2, and geo's continuous
    volume must equal the closed form. The platform's assembled area (the chords' length)
    falls short of the arc length int sqrt(1 + Delta'^2) dx at second order too."""
    L, H, a, b, W = 50.0, 0.01, 0.5, 2.0, 3.0
    span = 1.0 if dimension == 2 else W

    def delta(x):
        return a + b * np.cos(np.pi * np.asarray(x) / (2 * L))

    exact = (2 * a * L + 4 * b * L / np.pi) * span
    from scipy.integrate import quad
    arc = quad(lambda t: np.hypot(1.0, b * np.pi / (2 * L) * np.sin(np.pi * t / (2 * L))), -L, L,
               epsabs=0, epsrel=1e-13)[0]  # the platform's length, exact
    err, hs, arc_err = [], [], []
    for nx in (8, 16, 32):
        x = np.linspace(-L, L, nx + 1)
        z = None if dimension == 2 else np.array([0.0, 1.0, W])
        g = geo.build_samples(x, delta(x), L=L, H=H, z=z, ny_fluid=1, ny_solid=2, exact=delta)
        h = 2 * L / nx
        vol = g.info["volume"]["solid"]
        assert g.info["solid_volume_continuous"] == pytest.approx(exact, rel=1e-9)
        # the leading term of the trapezoid error, to O(h^4)
        assert (exact - vol) / span == pytest.approx(h**2 * b * np.pi / (12 * L), rel=0.02), nx
        err.append(exact - vol)
        hs.append(h)
        if dimension == 3:  # the layer's side face is the same polyline area
            assert g.info["area"]["solid_side"] == pytest.approx(vol / span, rel=RTOL)
        arc_err.append(arc * span - g.info["area"]["platform"])  # chords are shorter than the arc
    order = np.polyfit(np.log(hs), np.log(err), 1)[0]
    assert order == pytest.approx(2.0, abs=0.02), (err, order)
    assert min(arc_err) > 0
    arc_order = np.polyfit(np.log(hs), np.log(arc_err), 1)[0]
    assert arc_order == pytest.approx(2.0, abs=0.05), (arc_err, arc_order)


def test_interface_is_conforming_with_shared_nodes():
    """Every interface facet has one fluid and one solid cell."""
    g = geo.build(_small(3, True))
    msh = g.mesh
    tdim = msh.topology.dim
    msh.topology.create_connectivity(tdim - 1, tdim)
    f2c = msh.topology.connectivity(tdim - 1, tdim)
    region = np.zeros(msh.topology.index_map(tdim).size_local + msh.topology.index_map(tdim).num_ghosts, dtype=int)
    region[g.cell_tags.indices] = g.cell_tags.values
    for f in g.facets("interface"):
        assert sorted(region[f2c.links(f)]) == [tags.FLUID, tags.SOLID]


def test_levels_refine_every_direction_by_two_with_nested_nodes():
    scene = _small(2, nx=10)
    a, b = geo.build(scene, level="coarse"), geo.build(scene, level="medium")
    assert b.info["cells"]["fluid"] == 4 * a.info["cells"]["fluid"]
    assert b.info["cells"]["solid"] == 4 * a.info["cells"]["solid"]
    np.testing.assert_array_equal(b.x_nodes[::2], a.x_nodes)
    assert b.info["platform"]["max_deviation_between_nodes"] < a.info["platform"]["max_deviation_between_nodes"]


def test_thin_spots_are_lifted_reported_and_never_degenerate(caplog):
    """fig3b's thinnest point is 5.2% of its maximum: a 6% floor lifts the nodes around it."""
    scene = _small(2, nx=40, extra="[mesh]\nthin_floor = 0.06\n")
    with caplog.at_level("WARNING", logger="geo"):
        g = geo.build(scene)
    c = g.info["clamped"]
    assert c["count"] > 0 and c["x_range"][0] <= c["x_range"][1]
    assert g.delta_nodes.min() == pytest.approx(0.06 * scene.Delta_max * 1e3, rel=1e-12)
    assert g.info["min_scaled_jacobian"]["overall"] > 0
    _check_measures(g, scene, layer_rtol=0.05)
    if g.mesh.comm.rank == 0:
        assert "thin spots" in caplog.text


def test_zero_thickness_profile_is_lifted_to_a_valid_mesh():
    x = np.linspace(-50.0, 50.0, 21)
    raw = np.clip(np.abs(x) / 25.0 - 0.5, 0.0, None)  # zero over the middle fifth
    g = geo.build_samples(x, raw, L=50.0, H=0.01, ny_fluid=1, ny_solid=2, thin_floor=0.01)
    assert g.info["clamped"]["count"] == 5
    assert g.info["clamped"]["x_range"] == pytest.approx([-10.0, 10.0])
    assert g.info["min_scaled_jacobian"]["overall"] > 0
    # by hand: nodes every 5 mm, Delta = 0.015 (floor, 1 % of 1.5) at |x| <= 10, then
    # 0.1, 0.3, ..., 1.5 at |x| = 15 ... 50; trapezoids on x >= 0: 5 (0.015/2 + 2 x 0.015
    # + 0.1 + 0.3 + ... + 1.3 + 1.5/2) = 28.4375 mm^2, twice that in all
    assert g.info["volume"]["solid"] == pytest.approx(56.875, rel=RTOL)
    assert g.info["expected_volume"]["solid"] == pytest.approx(56.875, rel=1e-12)


@pytest.mark.parametrize("x, delta, kw, needle", [
    (np.linspace(-1, 1, 5), [1, 1, -0.2, 1, 1], {}, "-0.2"),
    (np.linspace(-1, 1, 5), [1, 1, np.nan, 1, 1], {}, "nan"),
    ([-1, 0.5, 0.0, 0.6, 1], [1] * 5, {}, "strictly increasing"),
    (np.linspace(-1, 1, 5), [1] * 5, dict(ny_fluid=0), "ny_fluid"),
    (np.linspace(-1, 1, 5), [1] * 5, dict(ny_solid=0), "ny_solid"),
    (np.linspace(-1, 1, 5), [1] * 5, dict(L=2.0), "from -L"),
    (np.linspace(-1, 1, 5), [1] * 5, dict(z=[0.0, 0.5, 0.5]), "z nodes"),
])
def test_bad_inputs_raise_naming_the_value(x, delta, kw, needle):
    args = dict(L=1.0, H=0.01, ny_fluid=1, ny_solid=1) | kw
    with pytest.raises(ValueError, match=needle):
        geo.build_samples(np.asarray(x, float), np.asarray(delta, float), **args)


def test_unknown_or_absent_region_names_are_errors():
    g = geo.build(_small(3, symmetry=False))
    assert g.facets("solid_side").size > 0 and g.cells("fluid").size > 0
    with pytest.raises(ValueError, match="unknown region name 'flud'"):
        g.cells("flud")
    with pytest.raises(ValueError, match="not in this mesh"):
        g.facets("fluid_symmetry")
    with pytest.raises(ValueError, match="facet region"):
        g.cells("inlet")


def test_cli_writes_msh_xdmf_png_json(tmp_path):
    out = tmp_path / "mesh"
    scene = SCENES / "fig3b-table1-2d.toml"
    r = subprocess.run([sys.executable, "-m", "geo", "mesh", str(scene), "--level", "coarse", "--out", str(out)],
                       capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    assert {p.name for p in out.iterdir()} >= {"mesh.msh", "mesh.xdmf", "mesh.h5", "mesh.png", "mesh.json"}
    info = json.loads((out / "mesh.json").read_text())
    for key in ("cells", "volume", "expected_volume", "min_scaled_jacobian", "tags", "clamped", "unit"):
        assert key in info
    assert info["unit"] == "mm" and info["tags"]["interface"] == tags.INTERFACE
    assert (out / "mesh.png").stat().st_size > 10_000
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left behind


@pytest.mark.parametrize("text, needle", [
    ('[case]\nname = "fig3b"\nsystem = "table1"\n[geometry]\ndimension = 2\ncolour = 1\n', "colour"),
    ('[case]\nname = "fig3b"\nsystem = "table1"\n[geometry]\ndimension = 2\n[mesh.coarse]\nnx = 0\n', "nx"),
])
def test_cli_bad_scene_exits_nonzero_naming_key_and_file(tmp_path, text, needle):
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    r = subprocess.run([sys.executable, "-m", "geo", "mesh", str(bad), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 2  # refused before anything ran (ehd_reduced.cmdline)
    assert needle in r.stderr and str(bad) in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()
