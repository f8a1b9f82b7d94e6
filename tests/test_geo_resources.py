"""Sizes and memory estimates of a scene's levels (geo.resources; numpy only).

The unknown counts are checked against the counts dolfinx reported in the
validation's run records (validation/runs/*/run.json, an independent source:
the function spaces that ehd3d built), the memory estimates against the peak
memory measured there."""
import json
from pathlib import Path

import pytest

import geo
from geo import resources

ROOT = Path(__file__).resolve().parents[1]
RUNS = sorted((ROOT / "validation" / "runs").glob("*-*-*-*/run.json"))
LEVELS = ("coarse", "medium", "fine")


def _record(name, level):
    return json.loads((ROOT / "validation" / "runs" / f"{name}-{level}" / "run.json").read_text())


@pytest.mark.parametrize("name", ["fig3b-table1-2d", "fig3b-table1-wL", "fig6a-table2-wL10"])
@pytest.mark.parametrize("level", LEVELS)
def test_unknowns_are_those_dolfinx_built(name, level):
    rec = _record(name, level)
    d = resources.dofs(geo.load(ROOT / "scenes" / f"{name}.toml"), level)
    assert (d["fluid"], d["solid"]) == (rec["dofs"]["fluid"], rec["dofs"]["solid"])
    assert d["cells_fluid"] + d["cells_solid"] == rec["cells"]["total"]


@pytest.mark.parametrize("name", ["fig3b-table1-2d", "fig3b-table1-wL", "fig6a-table2-wL10", "fig6a-table1-2d"])
@pytest.mark.parametrize("level", LEVELS)
def test_memory_estimate_is_within_30_percent_of_the_measured_peak(name, level):
    rec = _record(name, level)
    est = resources.solve_estimate_mb(geo.load(ROOT / "scenes" / f"{name}.toml"), level, ranks=rec["ranks"])
    assert est == pytest.approx(rec["peak_rss_mb"]["sum"], rel=0.3)


def test_a_level_above_the_limit_is_refused_with_the_estimate(monkeypatch):
    s = geo.load(ROOT / "scenes" / "fig3b-table1-wL.toml")
    monkeypatch.setenv(resources.ENV_LIMIT, "20")
    assert resources.check(s, "fine", ranks=2) == pytest.approx(resources.solve_estimate_mb(s, "fine", 2))
    with pytest.raises(ValueError, match=r"level finer .* needs about 156 GB to solve on 2 rank\(s\), "
                                         r"above the limit of 20 GB \(EHD_MEMORY_LIMIT_GB\)"):
        resources.check(s, "finer", ranks=2)
    assert resources.check(s, "finer", ranks=2, limit_gb=200.0) > 1e5  # an explicit limit overrides


@pytest.mark.parametrize("value", ["lots", "-1", "nan"])
def test_a_bad_limit_variable_is_named(monkeypatch, value):
    monkeypatch.setenv(resources.ENV_LIMIT, value)
    with pytest.raises(ValueError, match=resources.ENV_LIMIT):
        resources.limit_mb()


def test_the_default_limit_is_most_of_this_machine():
    lim, src = resources.limit_mb()
    assert 0.85 * resources.machine_memory_mb() < lim <= resources.machine_memory_mb() and "90 %" in src
