"""The layer's end and side conditions chosen on the command line
(``python3 -m ehd3d run SCENE --layer-ends ... --layer-sides ...``): each is recorded
in run.json and changes the physics as it must.

* ends (2D fig3b, Table I, coarse): clamped end faces pin the interface, so the gap is
  exactly 1 at x = +-L; free end faces let the thick inlet end of the layer bulge, and
  the inlet gap rises far above the rollers' value (which the reduced model, whose
  layer has u_x = 0, gives to a few per cent); away from the ends (Saint-Venant: end
  effects decay over a few layer thicknesses, ~3 mm of the 50 mm half length) all
  three give the same gap;
* sides (3D fig3b, Table I, W = L/10, half domain, coarse): rollers on the side face
  make the layer plane strain, so the midplane gap is the 2D gap on the same x-y mesh
  (a 2D scene with the 3D scene's cell counts), up to the fluid's side wall; free sides
  (the default) are much softer; clamped sides pin the gap to 1 at z = W.

Most runs call the command-line entry point in this process (``ehd3d.cli.main`` with
the same arguments); one goes through a real ``python3 -m ehd3d`` subprocess.
"""
import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.dolfinx
pytest.importorskip("dolfinx")

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "scenes"
SCENE_2D = SCENES / "fig3b-table1-2d.toml"
SCENE_3D = SCENES / "fig3b-table1-wL10.toml"


def _read(out):
    info = json.loads((out / "run.json").read_text())
    with open(out / "gap_midplane.csv") as f:
        rows = list(csv.DictReader(f))
    x = np.array([float(r["x"]) for r in rows])
    g = np.array([float(r["gap_3d"]) for r in rows])
    gr = np.array([float(r["gap_reduced"]) for r in rows])
    span = None
    if (out / "gap_spanwise.csv").exists():
        span = np.loadtxt(out / "gap_spanwise.csv", delimiter=",", skiprows=1, ndmin=2)
    return dict(info=info, x=x, gap=g, reduced=gr, span=span, out=out)


@pytest.fixture(scope="module")
def run_cli(tmp_path_factory):
    """run_cli(scene, *options, subprocess=False) -> outputs; each distinct run once per module."""
    from ehd3d import cli

    base = tmp_path_factory.mktemp("options")
    done = {}

    def go(scene, *options, subprocess_=False):
        key = (str(scene), options)
        if key not in done:
            out = base / f"run{len(done)}"
            argv = ["run", str(scene), "--level", "coarse", "--out", str(out), "--no-fields", "--no-png", *options]
            if subprocess_:
                r = subprocess.run([sys.executable, "-m", "ehd3d", *argv], capture_output=True, text=True, cwd=ROOT,
                                   timeout=600)
                assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
            else:
                assert cli.main(argv) == 0
            done[key] = _read(out)
        return done[key]

    return go


def test_layer_ends_from_the_command_line(run_cli):
    rollers = run_cli(SCENE_2D)
    free = run_cli(SCENE_2D, "--layer-ends", "free", subprocess_=True)
    clamped = run_cli(SCENE_2D, "--layer-ends", "clamped")
    for r, name in ((rollers, "rollers"), (free, "free"), (clamped, "clamped")):
        assert r["info"]["converged"]
        assert r["info"]["boundary"]["layer_ends"] == name
        assert r["info"]["scene"]["boundary"]["layer_ends"] == "rollers"  # the scene file's, overridden
    assert free["info"]["overrides"]["layer_ends"] == "free"
    x = rollers["x"]
    assert x[0] == pytest.approx(-5) and x[-1] == pytest.approx(5)
    for r in (free, clamped):
        np.testing.assert_allclose(r["x"], x, rtol=0, atol=1e-9)
    # rollers: the reduced model's layer (u_x = 0) is the right comparison everywhere
    assert np.abs(rollers["gap"] - rollers["reduced"]).max() < 0.05
    # clamped: u = 0 on the end faces, so the gap is exactly 1 there (the csv has 12 digits)
    assert clamped["gap"][0] == pytest.approx(1.0, abs=1e-11)
    assert clamped["gap"][-1] == pytest.approx(1.0, abs=1e-11)
    assert rollers["gap"][0] > 2.5  # where rollers leave the reduced model's 2.95
    # free: the 2.8 mm thick inlet end bulges; measured 9.07 against 2.95 with rollers
    assert free["gap"][0] > 2.0 * rollers["gap"][0]
    # Saint-Venant: in the middle 60 % of the channel (>= 20 mm, about 7 layer thicknesses,
    # from either end) the three agree to within 1 % of the deformation
    inner = np.abs(x) <= 3.0
    scale = (rollers["gap"] - 1).max()
    for r in (free, clamped):
        assert np.abs(r["gap"][inner] - rollers["gap"][inner]).max() < 0.01 * scale
    # and near the ends they do not
    for r in (free, clamped):
        assert np.abs(r["gap"][[0, -1]] - rollers["gap"][[0, -1]]).max() > 0.5


def test_layer_sides_from_the_command_line(run_cli, tmp_path):
    # the 2D scene with the 3D scene's cells (same x nodes: same design and x grading)
    text = SCENE_2D.read_text()
    for old, new in (("nx = 40", "nx = 20"), ("ny_fluid = 2", "ny_fluid = 1"), ("ny_solid = 3", "ny_solid = 2")):
        assert old in text
        text = text.replace(old, new)
    scene2 = tmp_path / "fig3b-table1-2d-as-3d.toml"
    scene2.write_text(text)
    plane = run_cli(scene2)
    rollers = run_cli(SCENE_3D, "--layer-sides", "rollers")
    free = run_cli(SCENE_3D)
    clamped = run_cli(SCENE_3D, "--layer-sides", "clamped")
    for r, name in ((rollers, "rollers"), (free, "free"), (clamped, "clamped")):
        assert r["info"]["converged"]
        assert r["info"]["boundary"]["layer_sides"] == name
        assert r["info"]["boundary"]["layer_ends"] == "rollers"
    np.testing.assert_allclose(rollers["x"], plane["x"], rtol=0, atol=1e-9)
    scale = (plane["gap"] - 1).max()
    # rollers: plane strain; the remaining difference is the fluid's no-slip side wall, whose
    # ~H-wide layer the last z cell (0.046 W = 230 H here) does not resolve: measured 0.39 %
    assert np.abs(rollers["gap"] - plane["gap"]).max() < 0.01 * scale
    # free sides: a 5 mm half-width layer up to 2.8 mm thick bulges sideways; measured 1.65 more
    assert np.abs(free["gap"] - plane["gap"]).max() > 0.3 * scale
    assert free["gap"].max() > rollers["gap"].max()
    # clamped sides: the gap is exactly 1 on the side face z = W, at x = 0 (gap_spanwise.csv)
    z, g = clamped["span"][:, 0], clamped["span"][:, 1]
    assert z[-1] == pytest.approx(0.1)  # z / L at the side face
    assert g[-1] == pytest.approx(1.0, abs=1e-11)
    # and only there: at x = 0, 1.97 mid-span, 1.33 one cell (0.15 mm) from the side on the
    # two-scale z map of the scenes' levels
    assert g[:-1].min() > 1.2 and g[0] > 1.9
    span = rollers["span"][:, 1]
    assert span.max() - span.min() < 1e-5 * scale  # plane strain: flat in z (measured 7e-7)
    # the reduced model with the film across the span: written for free and clamped sides, not rollers
    for r in (free, clamped):
        info = r["info"]
        assert info["extended_model_span"]["film"] == "span" and info["extended_model_span"]["span_steps"] >= 1
        assert info["gap_difference_extended_span"]["max"] < 0.1 * scale
    assert "extended_model_span" not in rollers["info"]
    with open(free["out"] / "gap_midplane.csv") as f:
        cols = next(csv.reader(f))
    assert cols[:5] == ["x", "gap_3d", "gap_reduced", "gap_extended", "gap_extended_span"]


def test_memory_limit_decides_what_auto_layer_solver_picks(run_cli, tmp_path, monkeypatch):
    """[solver] layer_solver = "auto" is resolved once, before the run, with the run's
    --memory-limit (geo.resources.layer_solver_for: ldlt if the run's estimate with it fits
    the limit, else iterative): a limit between the iterative and the ldlt estimate picks
    the iterative layer, and run.json says so; without it (this machine's 90 %) auto picks
    ldlt. The 3D scene's layer has 8 cells across (coarse: 19764 layer unknowns); at this
    size LDL^T's estimate is below the iterative one's (the crossing is near 1e5 layer
    unknowns), so the test scales the LDL^T memory model up 20 times (as for a larger
    mesh) to put the limit between them; the tolerances are loose (the choice, not the
    answer, is tested here)."""
    from geo import resources
    monkeypatch.setattr(resources, "LDLT3D_SOLID_MB", 20 * resources.LDLT3D_SOLID_MB)
    import re

    import geo
    text = re.sub(r"(?m)^ny_solid = \d+", "ny_solid = 8", SCENE_3D.read_text(), count=1)
    for old, new in (("ny_solid = 8", "ny_solid = 8"), ("tolerance = 1e-8", "tolerance = 1e-4"),
                     ('layer_solver = "auto"', 'layer_solver = "auto"\nlayer_rtol = 1e-6')):
        assert old in text
        text = text.replace(old, new, 1)
    scene = tmp_path / "thick-layer.toml"
    scene.write_text(text)
    sc = geo.load(scene)
    ldlt = resources.solve_estimate_mb(sc, "coarse", 1, layer_solver="ldlt")
    iterative = resources.solve_estimate_mb(sc, "coarse", 1, layer_solver="iterative")
    assert iterative < ldlt
    limit_gb = 0.5 * (ldlt + iterative) / 1024.0
    assert resources.layer_solver_for(sc, "coarse") == "ldlt"
    small = run_cli(scene, "--memory-limit", f"{limit_gb:.6f}")
    default = run_cli(scene)
    for r, solver in ((small, "iterative"), (default, "ldlt")):
        info = r["info"]
        assert info["converged"], info["error"]
        assert info["layer_solver"] == solver and info["layer_stats"]["solver"] == solver
        assert info["scene"]["solver"]["layer_solver"] == "auto"
    assert len(small["info"]["layer_stats"]["iterations"]) >= 3 and default["info"]["layer_stats"]["iterations"] == []
    assert small["info"]["memory_estimate_mb"] == pytest.approx(iterative, rel=1e-12)  # checked with what runs
    assert default["info"]["memory_estimate_mb"] == pytest.approx(ldlt, rel=1e-12)
    scale = (default["gap"] - 1).max()
    assert np.abs(small["gap"] - default["gap"]).max() < 1e-2 * scale  # the same answer, to the loose tolerances
