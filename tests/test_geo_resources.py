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


def _scene_as_run(name, rec):
    """The scene file with the record's [mesh] counts (the counts the record was run with:
    the committed records may predate a change of the scenes' levels)."""
    import tomllib

    from geo.scene import from_dict
    data = tomllib.loads((ROOT / "scenes" / f"{name}.toml").read_text())
    data["mesh"]["coarse"] = dict(rec["scene"]["mesh"]["coarse"])
    return from_dict(data, source=f"{name} as run")


# the 3D scenes' coarse counts before the mesh study (docs/mesh-study.md), which the bench
# measurements below were made with
OLD_3D = dict(scene=dict(mesh=dict(coarse=dict(nx=20, ny_fluid=1, ny_solid=2, nz=4))))


@pytest.mark.parametrize("name", ["fig3b-table1-2d", "fig3b-table1-wL", "fig6a-table2-wL10"])
@pytest.mark.parametrize("level", LEVELS)
def test_unknowns_are_those_dolfinx_built(name, level):
    rec = _record(name, level)
    d = resources.dofs(_scene_as_run(name, rec), level)
    assert (d["fluid"], d["solid"]) == (rec["dofs"]["fluid"], rec["dofs"]["solid"])
    assert d["cells_fluid"] + d["cells_solid"] == rec["cells"]["total"]


@pytest.mark.parametrize("name", ["fig3b-table1-2d", "fig3b-table1-wL", "fig6a-table2-wL10", "fig6a-table1-2d"])
@pytest.mark.parametrize("level", LEVELS)
def test_memory_estimate_is_within_30_percent_of_the_measured_peak(name, level):
    rec = _record(name, level)
    est = resources.solve_estimate_mb(_scene_as_run(name, rec), level, ranks=rec["ranks"],
                                      layer_solver=rec.get("layer_solver", "direct"))  # the records before it: LU
    assert est == pytest.approx(rec["peak_rss_mb"]["sum"], rel=0.3)


def test_a_level_above_the_limit_is_refused_with_the_estimate(monkeypatch):
    s = geo.load(ROOT / "scenes" / "fig3b-table1-wL.toml")
    monkeypatch.setenv(resources.ENV_LIMIT, "20")
    assert resources.check(s, "fine", ranks=2) == pytest.approx(resources.solve_estimate_mb(s, "fine", 2))
    with pytest.raises(ValueError, match=r"level finer .* needs about 8\d(\.\d)? GB to solve on 2 rank\(s\) with the "
                                         r"iterative layer solver and the navier-stokes fluid, above the limit of "
                                         r"20 GB \(EHD_MEMORY_LIMIT_GB\)"):
        resources.check(s, "finer", ranks=2)
    assert resources.check(s, "finer", ranks=2, limit_gb=200.0) > 4e4  # an explicit limit overrides


@pytest.mark.parametrize("value", ["lots", "-1", "nan"])
def test_a_bad_limit_variable_is_named(monkeypatch, value):
    monkeypatch.setenv(resources.ENV_LIMIT, value)
    with pytest.raises(ValueError, match=resources.ENV_LIMIT):
        resources.limit_mb()


def test_the_default_limit_is_most_of_this_machine():
    lim, src = resources.limit_mb()
    assert 0.85 * resources.machine_memory_mb() < lim <= resources.machine_memory_mb() and "90 %" in src


def test_auto_layer_solver_is_ldlt_where_it_fits(monkeypatch):
    """"auto": the LDL^T layer where the run's estimate with it is within the limit
    (exact, and faster there), the iterative one where it is not (memory linear in the
    unknowns); 2D always LDL^T; an explicit choice is kept."""
    s = geo.load(ROOT / "scenes" / "fig3b-table1-wL.toml")
    monkeypatch.setenv(resources.ENV_LIMIT, "21.6")  # 90 % of 24 GB
    assert [resources.layer_solver_for(s, lev) for lev in ("coarse", "medium", "fine", "finer")] == \
        ["ldlt", "ldlt", "ldlt", "iterative"]
    monkeypatch.setenv(resources.ENV_LIMIT, "7")
    assert resources.layer_solver_for(s, "fine") == "iterative"
    assert resources.layer_solver_for(s, "fine", limit_gb=16.0) == "ldlt"
    assert resources.layer_solver_for(s, "fine", "direct") == "direct"
    s2 = geo.load(ROOT / "scenes" / "fig3b-table1-2d.toml")
    assert resources.layer_solver_for(s2, "finest") == "ldlt"
    with pytest.raises(ValueError, match="layer solver must be one of auto, ldlt, direct, iterative"):
        resources.layer_solver_for(s, "fine", "lu")


def test_ldlt_and_finer_estimates_are_within_30_percent_of_the_measured_peaks():
    """Measured (ehd3d run, 2 ranks, fig3b-table1-wL, --no-fields --no-png): on the fine level
    (223 128 layer unknowns) with the lubrication film LDL^T 3360 MB, LU 5600 MB (LDL^T's
    layer term about half LU's), with Navier-Stokes LDL^T 7887 MB and LU 10117 MB; the finer
    level (1 658 988 layer unknowns) with the film and the iterative layer 17371 MB."""
    s = geo.load(ROOT / "scenes" / "fig3b-table1-wL.toml")
    assert resources.dofs(s, "fine")["solid"] == 223128 and resources.dofs(s, "finer")["solid"] == 1658988
    for level, solver, model, mb in (("fine", "ldlt", "lubrication", 3360), ("fine", "direct", "lubrication", 5600),
                                     ("fine", "ldlt", "navier-stokes", 7887), ("fine", "direct", "navier-stokes", 10117),
                                     ("finer", "iterative", "lubrication", 17371)):
        est = resources.solve_estimate_mb(s, level, 2, layer_solver=solver, fluid_model=model)
        assert est == pytest.approx(mb, rel=0.3), (level, solver, model, est, mb)


def test_iterative_layer_estimate_is_linear_and_within_30_percent_of_the_measured_peaks():
    """Measured (ehd3d bench, 2 ranks, fig3b W = L, --no-fields --no-png): iterative layer
    with the Navier-Stokes fluid 0.92 and 6.3 GB on the medium and fine levels, with the
    lubrication film 0.76 and 3.37 GB; direct layer with the film 1.03 and 8.38 GB (the
    counts of then: coarse nx 20, ny_fluid 1, ny_solid 2, nz 4)."""
    s = _scene_as_run("fig3b-table1-wL", OLD_3D)
    measured = {("medium", "iterative", "navier-stokes"): 921, ("fine", "iterative", "navier-stokes"): 6317,
                ("medium", "iterative", "lubrication"): 761, ("fine", "iterative", "lubrication"): 3374,
                ("medium", "direct", "lubrication"): 1034, ("fine", "direct", "lubrication"): 8375}
    for (level, solver, model), mb in measured.items():
        est = resources.solve_estimate_mb(s, level, 2, layer_solver=solver, fluid_model=model)
        assert est == pytest.approx(mb, rel=0.3), (level, solver, model, est, mb)
    per_dof = [resources.solve_estimate_mb(s, lev, 2, "iterative", "lubrication") / resources.dofs(s, lev)["solid"]
               for lev in ("fine", "finer")]
    assert per_dof[1] == pytest.approx(per_dof[0], rel=0.15)  # linear: no n^(4/3)
