"""``predict`` with its default layer model (auto) against the committed 3D references: the model
the layer map's rule picks for each appendix scene's layer (ehd_reduced.layer_models) gives a
midplane gap within max(1 %, a third of Winkler's error) of the fine-level 2D/3D reference
(issue 19's goal), and within the stated expected error plus the references' own discretisation
error (0.88 %, the largest medium-level one of the validation: the map's references are
medium-level runs); likewise against the validation's medium-level runs with the layer's sides
clamped and on rollers (its sensitivity runs)."""
import csv
import json
from pathlib import Path

import numpy as np
import pytest

from ehd_reduced import cli

ROOT = Path(__file__).resolve().parents[1]
REFERENCE_ERROR = 0.0088

SCENES = [(case, system, width) for case in ("fig3b", "fig6a") for system in ("table1", "table2")
          for width in ("inf", "1", "0.1")]


def _reference(case, system, width):
    name = {"inf": "2d", "1": "wL", "0.1": "wL10"}[width]
    path = ROOT / "validation" / "runs" / f"{case}-{system}-{name}-fine" / "gap_midplane.csv"
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    x = np.array([float(r["x"]) for r in rows])
    return x, np.array([float(r["gap_3d"]) for r in rows]), np.array([float(r["gap_reduced"]) for r in rows])


@pytest.mark.parametrize("case, system, width", SCENES, ids=[f"{c}-{s}-w{w}" for c, s, w in SCENES])
def test_auto_holds_the_reference_within_its_goal_and_its_stated_error(tmp_path, case, system, width, capsys):
    out = tmp_path / "p.json"
    assert cli.main(["predict", "--case", case, "--system", system, "--width", width,
                     "--json", "-o", str(out)]) == 0
    capsys.readouterr()
    d = json.loads(out.read_text())
    lm = d["layer_model"]
    assert lm["model"] in ("winkler", "plane-strain", "product", "product-span", "layer-3d") and lm["reason"]
    x3, g3, gw = _reference(case, system, width)
    scale = np.abs(g3).max()
    err = np.abs(np.interp(x3, d["x"], d["gap"]) - g3).max() / scale
    winkler = np.abs(gw - g3).max() / scale
    assert err <= max(0.01, winkler / 3), (lm["model"], err, winkler)
    assert err <= lm["expected_error"] + REFERENCE_ERROR, (lm["model"], err, lm["expected_error"])


SIDES = [("fig3b", "table1", "1", "clamped"), ("fig3b", "table1", "1", "rollers"),
         ("fig3b", "table1", "0.1", "clamped"), ("fig3b", "table2", "0.1", "clamped"),
         ("fig6a", "table1", "0.1", "clamped"), ("fig6a", "table2", "0.1", "clamped")]


@pytest.mark.parametrize("case, system, width, sides", SIDES, ids=[f"{c}-{s}-w{w}-{d}" for c, s, w, d in SIDES])
def test_auto_holds_the_references_with_other_sides(tmp_path, case, system, width, sides, capsys):
    out = tmp_path / "p.json"
    assert cli.main(["predict", "--case", case, "--system", system, "--width", width, "--sides", sides,
                     "--json", "-o", str(out)]) == 0
    capsys.readouterr()
    d = json.loads(out.read_text())
    lm = d["layer_model"]
    name = {"1": "wL", "0.1": "wL10"}[width]
    with open(ROOT / "validation" / "runs" / f"sensitivity-{case}-{system}-{name}-layer-sides-{sides}" /
              "gap_midplane.csv") as fh:
        rows = list(csv.DictReader(fh))
    x3 = np.array([float(r["x"]) for r in rows])
    g3, gw = (np.array([float(r[k]) for r in rows]) for k in ("gap_3d", "gap_reduced"))
    scale = np.abs(g3).max()
    err = np.abs(np.interp(x3, d["x"], d["gap"]) - g3).max() / scale
    winkler = np.abs(gw - g3).max() / scale
    assert err <= max(0.01, winkler / 3), (lm["model"], err, winkler)
    assert err <= lm["expected_error"] + REFERENCE_ERROR, (lm["model"], err, lm["expected_error"])


def test_auto_refuses_the_options_it_chooses_itself(capsys):
    for flag in (["--film", "span"], ["--layer-3d"]):
        assert cli.main(["predict", "--case", "fig3b", "--layer-model", "auto", "--width", "1", *flag]) == 2
        err = capsys.readouterr().err
        assert f"{flag[0]} does not apply with --layer-model auto" in err and err.count("\n") == 1


def test_the_stated_bound_holds_auto_against_the_validations_extrapolated_references():
    """The bound each choice states (the layer map's expected error plus its references' own
    discretisation error, ehd_reduced/data/layer_map.json's reference_error) against the actual
    error of the pick on every appendix scene of the committed validation (summary.json: the
    reduced model's gap against the Richardson extrapolation). In the slit the validation's fine 2D
    runs and the layer map's differ by up to 1e-4 of the max gap (plane-strain at fig3b-table2-2d
    and fig6a-table2-2d: 0.16 and 0.25 % actual, 0.15 and 0.23 % on the map, bounds 0.16 and
    0.24 %): held to that; at finite width the bound holds as stated."""
    from ehd3d.validate import honesty_rows
    summary = json.loads((ROOT / "validation" / "summary.json").read_text())
    rows = [r for r in honesty_rows(summary["results"], ROOT / "scenes") if r["auto"]]
    assert len(rows) == 12
    for r in rows:
        slack = 1e-4 if r["scene"].endswith("-2d") else 0.0
        assert r["actual"] <= r["bound"] + slack, r
