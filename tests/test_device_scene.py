"""A scene driven by a device file (``[case] device = ...``): the 3D check of a device's design.
The scene's system, width and layer conditions are the device's (and a scene that says otherwise
is refused); the paper's own device files give the paper's scenes' system and design; the scene
that ``ehd_reduced design`` writes beside a design loads, and its layer is the design's."""
import csv
import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pint")

import geo  # noqa: E402
from ehd_reduced import cli  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def _scene(tmp_path, body, device="paper-fig3b-table1-wL.toml"):
    path = tmp_path / "s.toml"
    path.write_text(f'[case]\ndevice = "{EXAMPLES / device}"\n\n{body}')
    return path


def test_the_papers_device_gives_the_papers_scene(tmp_path):
    sc = geo.load(_scene(tmp_path, "[geometry]\ndimension = 3\nsymmetry = true\n"))
    ref = geo.load(ROOT / "scenes" / "fig3b-table1-wL.toml")
    for k in ("L", "H", "W", "E", "nu", "mu", "rho", "Q"):
        assert getattr(sc, k) == pytest.approx(getattr(ref, k), rel=1e-12), k
    assert sc.boundary == ref.boundary and sc.geometry.width == pytest.approx(ref.geometry.width, rel=1e-12)
    # the device's inverse-B design (Winkler) is the paper case's layer and outlet pressure
    x = np.linspace(-ref.L, ref.L, 201)
    assert np.abs(sc.delta(x) - ref.delta(x)).max() <= 1e-9 * ref.delta(x).max()
    assert sc.p0 == pytest.approx(ref.p0, rel=1e-9)


@pytest.mark.parametrize("body, words", [
    ("[geometry]\ndimension = 3\nwidth = 0.5\n", "is not the device's W / L"),
    ("[geometry]\ndimension = 3\n[boundary]\nlayer_sides = \"clamped\"\n", "is not the device's [layer] sides"),
    ("[geometry]\ndimension = 3\n[boundary]\nlayer_ends = \"free\"\n", "is not the device's [layer] ends"),
])
def test_a_scene_that_contradicts_its_device_is_refused(tmp_path, body, words):
    with pytest.raises(ValueError, match=words.replace("[", r"\[").replace("]", r"\]")):
        geo.load(_scene(tmp_path, body))


def test_name_or_system_beside_a_device_is_refused(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(f'[case]\ndevice = "{EXAMPLES / "my-device.toml"}"\nsystem = "table1"\n[geometry]\ndimension = 3\n')
    with pytest.raises(ValueError, match=r"\[case\] system"):
        geo.load(path)


def test_the_designs_3d_check_scene_holds_the_designed_layer(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    out = tmp_path / "d"
    assert cli.main(["design", str(EXAMPLES / "my-device.toml"), "--out", str(out)]) == 0
    capsys.readouterr()
    sc = geo.load(out / "check-3d.toml")
    d = json.loads((out / "design.json").read_text())
    assert sc.dimension == 3 and sc.boundary.layer_sides == "clamped" and sc.p0 == pytest.approx(
        d["outlet_pressure_Pa"], rel=1e-12)
    with open(out / "layer.csv") as fh:
        rows = list(csv.DictReader(fh))
    x_in = np.array([float(r["x_mm"]) for r in rows]) * 1e-3
    t = np.array([float(r["thickness_mm"]) for r in rows]) * 1e-3
    got = sc.delta(x_in - sc.L)
    assert np.abs(got - t).max() <= 1e-6 * t.max()
    # its reduced model (the scene's own Winkler solve of the layer, which ehd3d run compares) gives the
    # design's target within the two models' stated errors: Winkler's here and the design model's bound
    h = sc.design().forward.gap_at(sc.reduced_x(x_in - sc.L)) * sc.H
    target = np.array(d["profile"]["target_um"]) * 1e-6
    lm = d["layer_model"]
    miss = np.abs(h - target).max() / target.max()
    assert 0.01 < miss <= lm["alternatives"]["winkler"] + lm["bound"], (miss, lm["alternatives"])
