"""Fabrication files of a layer (geo.cad): the STEP and STL files re-opened in gmsh hold the
layer's volume (against the trapezoidal volume of the profile and, for a box, exactly) and
bounding box; bad input is refused before anything is written."""
import numpy as np
import pytest

pytestmark = pytest.mark.dolfinx  # gmsh lives in the FEniCSx environment
pytest.importorskip("gmsh")

from ehd_reduced import cases  # noqa: E402
from geo import cad  # noqa: E402


def test_a_box_is_exact(tmp_path):
    r = cad.export_layer([0.0, 5.0, 10.0], [1.0, 1.0, 1.0], 2.0, tmp_path / "b.step", tmp_path / "b.stl",
                         stl_size_mm=0.5)
    back = cad.read_back(tmp_path / "b.step", tmp_path / "b.stl")
    assert r["volume_mm3"] == pytest.approx(20.0, rel=1e-12)
    assert back["step_volume_mm3"] == pytest.approx(20.0, rel=1e-12)
    assert back["stl_volume_mm3"] == pytest.approx(20.0, rel=1e-12)
    np.testing.assert_allclose(back["stl_bbox_mm"], [0, 0, -1, 10, 1, 1], atol=1e-9)


def test_the_fig3b_layer_round_trips(tmp_path):
    """The paper's fig3b layer (Table I, L = 50 mm), 10 mm wide: the files' volumes agree with
    the width times the profile's trapezoidal area to 1e-3 (the spline and the triangles follow
    the 1001 points), the bounding boxes with the design."""
    c = cases.run("fig3b", "table1")
    L = 50.0
    x, d = c.x * c.kappa * L, c.beta * L * c.xi
    expected = 10.0 * np.trapezoid(d, x)
    cad.export_layer(x, d, 10.0, tmp_path / "layer.step", tmp_path / "layer.stl")
    back = cad.read_back(tmp_path / "layer.step", tmp_path / "layer.stl")
    assert back["step_volume_mm3"] == pytest.approx(expected, rel=1e-3)
    assert back["stl_volume_mm3"] == pytest.approx(expected, rel=1e-3)
    for box in (back["step_bbox_mm"], back["stl_bbox_mm"]):
        np.testing.assert_allclose(box, [-L, 0.0, -5.0, L, d.max(), 5.0], atol=1e-5)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporary left


@pytest.mark.parametrize("args,match", [
    (([0.0, 1.0], [1.0, 0.0], 1.0), "delta_mm must be finite and > 0"),
    (([1.0, 0.0], [1.0, 1.0], 1.0), "strictly increasing"),
    (([0.0, 1.0], [1.0, 1.0], 0.0), "width_mm"),
])
def test_bad_input_is_refused_before_writing(tmp_path, args, match):
    with pytest.raises(ValueError, match=match):
        cad.export_layer(*args, tmp_path / "x.step", tmp_path / "x.stl")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match="must end in .stl"):
        cad.export_layer([0.0, 1.0], [1.0, 1.0], 1.0, tmp_path / "x.step", tmp_path / "x.obj")


def _geo(*args):
    import os
    import subprocess
    import sys
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=str(root) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "geo", *args], capture_output=True, text=True, env=env, cwd=root,
                          timeout=300)


def test_geo_cad_writes_the_scenes_layer(tmp_path):
    """`python -m geo cad SCENE --out DIR`: the scene's design layer at full width 2W; layer.csv is
    the profile, and the STEP file's volume is 2W times its trapezoidal area."""
    import json
    out = tmp_path / "cad"
    r = _geo("cad", "scenes/fig3b-table1-wL10.toml", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == \
        ["cad.json", "layer.csv", "layer.step", "layer.stl"]
    prof = np.loadtxt(out / "layer.csv", delimiter=",", skiprows=1)
    info = json.loads((out / "cad.json").read_text())
    assert info["width_mm"] == pytest.approx(10.0) and info["length_mm"] == pytest.approx(100.0)
    back = cad.read_back(out / "layer.step", out / "layer.stl")
    assert back["step_volume_mm3"] == pytest.approx(10.0 * np.trapezoid(prof[:, 1], prof[:, 0]), rel=1e-3)
    r2 = _geo("cad", "scenes/fig3b-table1-2d.toml", "--out", str(tmp_path / "x"))
    assert r2.returncode == 1 and "--width-mm" in r2.stderr and not (tmp_path / "x").exists()
