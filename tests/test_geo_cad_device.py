"""``python3 -m geo cad DIR`` on an ``ehd_reduced design`` output directory (issue 20): the
device's layer.csv (mm from the inlet) as layer.step and layer.stl in mm, the full width the
device's channel width; re-opened (gmsh for the STEP, a slicer's reading for the STL), the
solid's volume is the width times the trapezoid integral of layer.csv's thickness, computed here
from the CSV. The slit has no width: without --width-mm it is refused, naming the option."""
import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.dolfinx  # gmsh lives in the FEniCSx environment
pytest.importorskip("gmsh")
pytest.importorskip("pint")
pytest.importorskip("matplotlib")

from ehd_reduced import cli  # noqa: E402
from geo import cad  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def _layer_csv(path):
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    return np.array([float(r["x_mm"]) for r in rows]), np.array([float(r["thickness_mm"]) for r in rows])


def _geo(*args):
    return subprocess.run([sys.executable, "-m", "geo", *map(str, args)], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)


def _design(tmp_path, device, name, capsys):
    out = tmp_path / name
    assert cli.main(["design", str(device), "--layer-model", "winkler", "--out", str(out)]) == 0
    capsys.readouterr()
    return out


def test_a_device_designs_layer_is_exported_with_the_devices_width_and_its_volume(tmp_path, capsys):
    d = _design(tmp_path, EXAMPLES / "my-device.toml", "my-device", capsys)  # 40 mm long, 10 mm wide
    before = {p.name: p.read_bytes() for p in d.iterdir() if p.is_file()}
    p = _geo("cad", d)
    assert p.returncode == 0, p.stderr
    assert "layer.step, layer.stl" in p.stdout
    # the design's own files are as they were; the CAD files beside them, nothing else left
    for name, data in before.items():
        assert (d / name).read_bytes() == data
    assert {"layer.step", "layer.stl", "cad.json"} <= {q.name for q in d.iterdir()}
    assert not [q for q in d.iterdir() if q.name.startswith(".ehd-cad-")]
    x, t = _layer_csv(d / "layer.csv")
    assert x[0] == 0.0 and x[-1] == pytest.approx(40.0, rel=1e-9)
    width = 10.0  # the device file's channel width
    want = width * float(np.sum(np.diff(x) * (t[1:] + t[:-1]) / 2))
    back = cad.read_back(d / "layer.step", d / "layer.stl")
    assert back["step_volume_mm3"] == pytest.approx(want, rel=1e-4)
    assert back["stl_volume_mm3"] == pytest.approx(want, rel=1e-4)
    assert back["stl_closed"] and back["stl_oriented"] and back["stl_outward"]
    np.testing.assert_allclose(back["step_bbox_mm"], [0, 0, -5, 40, t.max(), 5], atol=1e-3 * t.max())
    rec = json.loads((d / "cad.json").read_text())
    assert rec["width_mm"] == pytest.approx(width, rel=1e-12) and "channel width" in rec["width_from"]
    assert rec["trapezoid_volume_mm3"] == pytest.approx(want, rel=1e-12)


def test_the_slit_needs_a_width(tmp_path, capsys):
    d = _design(tmp_path, EXAMPLES / "paper-fig3b-table1.toml", "slit", capsys)
    p = _geo("cad", d)
    assert p.returncode == 2, p.stdout + p.stderr
    assert "--width-mm" in p.stderr and "slit" in p.stderr and p.stderr.count("\n") == 1
    assert not (d / "layer.step").exists() and not (d / "layer.stl").exists()
    # with a width, to another directory
    out = tmp_path / "cad"
    p = _geo("cad", d, "--width-mm", "3", "--out", out)
    assert p.returncode == 0, p.stderr
    x, t = _layer_csv(d / "layer.csv")
    back = cad.read_back(out / "layer.step", out / "layer.stl")
    assert back["step_volume_mm3"] == pytest.approx(3.0 * float(np.sum(np.diff(x) * (t[1:] + t[:-1]) / 2)), rel=1e-4)
    assert json.loads((out / "cad.json").read_text())["width_mm"] == 3.0


def test_a_directory_that_is_not_a_design_is_refused(tmp_path):
    (tmp_path / "empty").mkdir()
    p = _geo("cad", tmp_path / "empty")
    assert p.returncode == 2 and "design.json is missing" in p.stderr, p.stderr
