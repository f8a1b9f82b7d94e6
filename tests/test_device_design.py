"""``python3 -m ehd_reduced design DEVICE.toml --out DIR`` and ``predict DEVICE.toml --layer
layer.csv``: the device's design in physical units, checked against the paper's own design (its
Winkler layer, from ehd_reduced.cases), by a round trip through the written layer.csv, and its
refusals (bounds, options that do not apply) before anything is written."""
import csv
import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pint")
pytest.importorskip("matplotlib")

from ehd_reduced import cases, cli, params  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def _layer(path):
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    return np.array([float(r["x_mm"]) for r in rows]), np.array([float(r["thickness_mm"]) for r in rows])


def test_the_paper_device_with_the_winkler_layer_is_the_papers_design(tmp_path, capsys):
    out = tmp_path / "d"
    assert cli.main(["design", str(EXAMPLES / "paper-fig3b-table1.toml"), "--layer-model", "winkler",
                     "--out", str(out)]) == 0
    capsys.readouterr()
    x_mm, t_mm = _layer(out / "layer.csv")
    c = cases.run("fig3b", "table1")  # the paper's design, in its dimensionless groups
    L_mm = 1e3 * 0.05
    want = c.beta * np.interp((x_mm / L_mm - 1.0) / c.kappa, c.x, c.xi) * L_mm
    assert np.abs(t_mm - want).max() <= 1e-6 * want.max()
    d = json.loads((out / "design.json").read_text())
    assert d["layer_model"]["model"] == "winkler"
    assert d["outlet_pressure_Pa"] == pytest.approx(c.p0_bar * params.system("table1").pressure_scale, rel=1e-9)
    assert d["target_error"] <= 1e-6 and (out / "design.png").stat().st_size > 20_000


def test_my_device_round_trips_through_its_layer_csv(tmp_path, capsys):
    out, again = tmp_path / "d", tmp_path / "p"
    dev = EXAMPLES / "my-device.toml"
    assert cli.main(["design", str(dev), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    d = json.loads((out / "design.json").read_text())
    lm = d["layer_model"]
    assert lm["model"] in ("product", "product-span", "layer-3d") and f"{lm['model']} layer model" in text
    assert d["target_error"] <= 0.01
    # every input as written and in SI
    q = d["device"]["inputs"]["fluid"]["flow_rate"]
    assert q["as_written"] == "100 uL/min" and q["si"] == pytest.approx(100e-9 / 60, rel=1e-12) and q["unit"] == "m^3/s"
    p0 = d["outlet_pressure_Pa"]
    assert d["inlet_pressure_Pa"] - p0 == pytest.approx(d["pressure_drop_Pa"]) and d["pressure_drop_Pa"] > 0
    # the layer as the file gives it, solved again at the design's outlet pressure: the same height
    assert cli.main(["predict", str(dev), "--layer", str(out / "layer.csv"), "--outlet-pressure", f"{p0!r} Pa",
                     "--out", str(again)]) == 0
    capsys.readouterr()
    p = json.loads((again / "design.json").read_text())
    h1, h2 = np.array(d["profile"]["height_um"]), np.array(p["profile"]["height_um"])
    assert np.abs(h1 - h2).max() <= 1e-4 * h1.max()
    assert p["target_error"] <= 0.01


def test_a_layer_beyond_the_bounds_is_refused_with_where_and_by_how_much(tmp_path, capsys):
    text = (EXAMPLES / "my-device.toml").read_text().replace('max_thickness = "5 mm"', 'max_thickness = "0.8 mm"')
    dev = tmp_path / "thin.toml"
    dev.write_text(text)
    out = tmp_path / "d"
    assert cli.main(["design", str(dev), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "above the max_thickness 0.8 mm" in err and " mm thick at x = " in err and "--accept layer_bounds" in err
    lines = err.strip().splitlines()  # a progress line may come first (a design past a few seconds)
    assert not out.exists() and lines[-1].startswith("error: ") and sum(ln.startswith("error") for ln in lines) == 1
    assert all(ln.startswith("design: ") for ln in lines[:-1])
    # accepted: the layer cut to the bound, and where the height then misses, in the record
    assert cli.main(["design", str(dev), "--out", str(out), "--accept", "layer_bounds"]) == 0
    summary = capsys.readouterr().out
    x_mm, t_mm = _layer(out / "layer.csv")
    assert t_mm.max() <= 0.8 + 1e-9
    d = json.loads((out / "design.json").read_text())
    assert d["misses"] and "miss: x = " in summary and d["target_error"] > 0.01


@pytest.mark.parametrize("argv, words", [
    (["design", "DEV", "--out", "OUT", "--case", "fig3b"], "--case does not apply with a device file"),
    (["design", "DEV"], "--out DIR is required"),
    (["predict", "DEV", "--layer", "L", "--out", "OUT"], "[outlet] pressure = \"auto\" is a design's"),
    (["predict", "--case", "fig3b", "--layer", "L"], "--layer (a layer CSV) applies to a device file"),
    (["design"], "give a device file (design DEVICE.toml --out DIR) or --case NAME"),
])
def test_what_does_not_apply_is_refused(tmp_path, capsys, argv, words):
    layer = tmp_path / "layer.csv"
    layer.write_text("x_mm,thickness_mm\n0,1\n40,1\n")
    subs = {"DEV": str(EXAMPLES / "my-device.toml"), "OUT": str(tmp_path / "o"), "L": str(layer)}
    assert cli.main([subs.get(a, a) for a in argv]) == 2
    err = capsys.readouterr().err
    assert words in err and err.count("\n") == 1, err
    assert not (tmp_path / "o").exists()
