"""ehd3d layer-check: the 3D layer-only solve against closed forms and the reduced model's
cross-section, and its refusals."""
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.dolfinx
def test_uniform_layer_on_rollers_is_winkler_exactly():
    """Uniform thickness, rollers at the ends and the sides: uniaxial strain, u = Delta p / (lambda + 2G)
    exactly (Q2 holds the linear field), in the 3D solve and in the reduced model."""
    pytest.importorskip("dolfinx")
    from ehd3d.layer_check import reduced, solve_3d
    delta = lambda x: 0.8 + 0 * np.asarray(x, float)  # noqa: E731
    x, z, r3 = solve_3d(delta, 0.2, 0.45, 5.0, "rollers", "rollers", nx=4, ny=2, nz=3)
    assert np.abs(r3 - 1.0).max() < 1e-8
    assert np.abs(reduced(delta, 0.2, 0.45, 5.0, "rollers", "rollers", x, z) - 1.0).max() < 1e-8


@pytest.mark.dolfinx
def test_profiled_layer_on_side_rollers_is_the_plane_strain_layer():
    """fig6a's profiled layer (Delta up to 0.92 x_c, thinning 20-fold) on side rollers is in plane
    strain: the 3D solve (its film face flat and loaded, its platform face profiled and bonded, as in
    the device) is ehd_reduced's plane-strain layer, whose thickness changes make a real x effect
    (up to 8.6 % above Winkler): within 0.3 % away from the roller ends at 40 x 2 cells (0.09 % at
    80 x 4). (With the faces swapped, loaded on the profiled face, they differ by 7.5 %.)"""
    pytest.importorskip("dolfinx")
    from ehd_reduced import cases
    from ehd3d.layer_check import reduced, solve_3d
    c = cases.run("fig6a", "table2")
    delta = lambda x: (c.beta / c.kappa) * c.xi_at(np.asarray(x, float))  # noqa: E731
    x, z, r3 = solve_3d(delta, c.kappa, 0.49, 5.0, "rollers", "rollers", nx=40, ny=2, nz=1)
    rr = reduced(delta, c.kappa, 0.49, 5.0, "rollers", "rollers", x, z)
    inner = np.isclose(z, 0.0) & (np.abs(x) < 4.5)
    assert r3[inner].max() > 1.05
    assert np.abs(rr[inner] / r3[inner] - 1).max() < 0.003


@pytest.mark.dolfinx
def test_uniform_layer_with_free_sides_is_the_reduced_cross_section():
    """Uniform thickness with free sides and rollers at the ends: the 3D surface is the plane-strain
    cross-section's shape at every x (an independent FE: ehd_reduced's section, P2 x degree 8 in
    (y, z), against dolfinx Q2 hexahedra): 3D midplane ratios 1.4659, 1.4761, 1.4819 with 2, 4, 8
    cells through the thickness against the section's 1.4881 (the free edge's corner singularity
    slows the 3D convergence); at 8 cells within 1 % on the midplane and 2 % away from the edge."""
    pytest.importorskip("dolfinx")
    from ehd3d.layer_check import reduced, solve_3d
    delta = lambda x: 1.0 + 0 * np.asarray(x, float)  # noqa: E731
    x, z, r3 = solve_3d(delta, 0.2, 0.49, 5.0, "rollers", "free", nx=2, ny=8, nz=32)
    rr = reduced(delta, 0.2, 0.49, 5.0, "rollers", "free", x, z)
    mid = np.isclose(z, 0.0)
    assert np.ptp(r3[mid]) < 1e-6 * r3[mid].mean()  # x-invariant
    assert r3[mid].min() > 1.1
    assert np.abs(rr[mid] / r3[mid] - 1).max() < 0.01
    inner = z < 0.9 * 5.0
    assert np.abs(rr[inner] / r3[inner] - 1).max() < 0.02


@pytest.mark.dolfinx
@pytest.mark.parametrize("argv, needle", [
    (["scenes/fig3b-table1-2d.toml"], "needs a 3D scene"),
    (["scenes/fig3b-table1-wL.toml", "--nu", "0.5"], "--nu must lie in [0, 0.5)"),
    # each count allowed, together 10 million cells: before, straight into the mesh (std::bad_alloc)
    (["scenes/fig3b-table1-wL.toml", "--nx", "400", "--ny", "64", "--nz", "400"],
     "(1.02e+07 Q2 cells, 2.48e+08 unknowns) needs about 5.25e+04 GB, above the limit"),
    (["scenes/fig3b-table1-wL.toml", "--memory-limit", "1"], "needs about 5.43 GB, above the limit of 1 GB"),
])
def test_bad_input_is_refused_before_anything_is_written(tmp_path, capsys, argv, needle):
    pytest.importorskip("dolfinx")
    from ehd3d.cli import main
    out = tmp_path / "lc"
    assert main(["layer-check", str(ROOT / argv[0]), *argv[1:], "--out", str(out)]) == 2
    assert needle in capsys.readouterr().err
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_the_memory_estimate_bounds_the_measured_peaks():
    """The estimate against the peaks measured on this project's machine (geo.resources): at most
    2 % below, at most 30 % above."""
    from geo.resources import layer_check_estimate_mb
    for cells, measured_mb in (((40, 4, 14), 1079.0), ((80, 4, 28), 4387.0)):
        est = layer_check_estimate_mb(*cells)
        assert 0.98 * measured_mb <= est <= 1.3 * measured_mb, (cells, est)


@pytest.mark.dolfinx
def test_no_estimate_says_so_instead_of_nan(tmp_path, capsys):
    """Before: "3D level change nan %"."""
    pytest.importorskip("dolfinx")
    from ehd3d.cli import main
    out = tmp_path / "lc"
    assert main(["layer-check", str(ROOT / "scenes/fig3b-table1-wL.toml"), "--nx", "8", "--ny", "1", "--nz", "2",
                 "--no-estimate", "--out", str(out)]) == 0
    text = capsys.readouterr()
    assert "nan" not in text.out and "3D level change not estimated (--no-estimate)" in text.out
    assert "layer-check: 3D layer 8 x 1 x 2 Q2 cells" in text.err


@pytest.mark.dolfinx
def test_a_design_output_is_refused_untouched(tmp_path, capsys):
    """Before: layer-check --out DIR over an hour-long ehd3d design's output exited 0 and replaced
    design.json, layer.step, layer.stl and iterations/ with its own files."""
    pytest.importorskip("dolfinx")
    from ehd3d.cli import main
    from ehd_reduced._io import OutputDir
    out = tmp_path / "design"
    with OutputDir(out, tool="ehd3d design") as od:
        for name in ("design.json", "layer.step", "layer.stl"):
            (od.tmp / name).write_text(name)
        (od.tmp / "iterations" / "00-coarse").mkdir(parents=True)
        od.commit()
    before = {q.relative_to(out): q.read_bytes() for q in out.rglob("*") if q.is_file()}
    assert main(["layer-check", str(ROOT / "scenes/fig3b-table1-wL.toml"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds the output of `ehd3d design` (design.json, iterations, layer.step, layer.stl)" \
        in err[0] and "not of `ehd3d layer-check`" in err[0]
    assert {q.relative_to(out): q.read_bytes() for q in out.rglob("*") if q.is_file()} == before
    assert sorted(q.name for q in tmp_path.iterdir()) == ["design"]
