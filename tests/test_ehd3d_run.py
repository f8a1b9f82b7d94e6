"""The scene runner end to end: outputs, failure handling, invalid scenes."""
import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.dolfinx
pytest.importorskip("dolfinx")
from mpi4py import MPI  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCENE_2D = ROOT / "scenes" / "fig3b-table1-2d.toml"


def _shared_dir(tmp_path):
    return Path(MPI.COMM_WORLD.bcast(str(tmp_path), root=0))


@pytest.mark.mpi
def test_2d_scene_runs_and_writes_its_outputs(tmp_path):
    from ehd3d.run import run
    out = _shared_dir(tmp_path) / "fig3b-2d"
    info = run(SCENE_2D, out, level="coarse")
    assert info["converged"] and info["coupling"]["iterations"] <= 8
    hist = [h["residual"] for h in info["coupling"]["history"]]
    assert hist[-1] < 1e-8
    assert info["ranks"] == MPI.COMM_WORLD.size
    if MPI.COMM_WORLD.rank == 0:
        names = {p.name for p in out.iterdir()}
        assert {"run.json", "gap_midplane.csv", "gap.png", "layer.png", "fields"} <= names
        assert "gap_spanwise.csv" not in names  # 2D: nothing span-wise
        with open(out / "gap_midplane.csv") as f:
            rows = list(csv.DictReader(f))
        assert list(rows[0]) == ["x", "gap_3d", "gap_reduced", "gap_extended", "x_deformed"]
        xd = np.array([float(r["x_deformed"]) for r in rows])
        assert 0 < np.abs(xd - np.array([float(r["x"]) for r in rows])).max() < 1e-3  # the layer moves a little along x
        x = np.array([float(r["x"]) for r in rows])
        g3 = np.array([float(r["gap_3d"]) for r in rows])
        gr = np.array([float(r["gap_reduced"]) for r in rows])
        ge = np.array([float(r["gap_extended"]) for r in rows])
        assert x[0] == pytest.approx(-5) and x[-1] == pytest.approx(5)
        assert np.abs(g3 - gr).max() < 0.05  # coarse level; the validation bounds it properly
        # the extended layer (end conditions included) follows the 2D reference closer than Winkler
        assert np.abs(g3 - ge).max() < 0.5 * np.abs(g3 - gr).max()
        saved = json.loads((out / "run.json").read_text())
        for key in ("scene", "versions", "git_commit", "dofs", "cells", "times_s", "wall_time_s", "peak_rss_mb"):
            assert key in saved
        assert saved["extended_model"]["nu"] == 0.46 and saved["extended_model"]["ends"] == "rollers"
        assert saved["gap_difference_extended"]["max"] == pytest.approx(np.abs(g3 - ge).max(), rel=1e-9)
        assert saved["versions"]["dolfinx"].startswith("0.9")
        cfg = saved["config"]  # the resolved configuration the run used
        assert (cfg["level"], cfg["dimension"], cfg["layer_solver"], cfg["layer_solver_setting"]) == \
            ("coarse", 2, "ldlt", "auto")
        assert cfg["p0_Pa"] == pytest.approx(saved["p0_Pa"], rel=1e-15) and cfg["overrides"] == {}
        assert [p.name for p in out.iterdir() if p.name.startswith(".")] == [".ehd-output"]  # no temporary left
        assert sorted(p.name for p in out.parent.iterdir()) == ["fig3b-2d"]


def test_a_run_that_does_not_converge_fails_cleanly(tmp_path):
    text = SCENE_2D.read_text().replace("max_iterations = 30", "max_iterations = 2")
    assert "max_iterations = 2" in text
    scene = tmp_path / "short.toml"
    scene.write_text(text)
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "ehd3d", "run", str(scene), "--out", str(out)],
                       capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 1, r.stderr
    assert "did not reach" in r.stdout
    info = json.loads((out / "run.json").read_text())
    assert info["converged"] is False and "did not reach 1e-08 in 2 iterations" in info["error"]
    assert sorted(p.name for p in out.iterdir()) == [".ehd-output", "run.json"]  # the record of why, no results


def test_an_invalid_scene_fails_before_meshing(tmp_path):
    scene = tmp_path / "bad.toml"
    scene.write_text(SCENE_2D.read_text().replace("[solver]", "[solver]\nwobble = 3"))
    r = subprocess.run([sys.executable, "-m", "ehd3d", "run", str(scene), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 2
    assert "wobble" in r.stderr and "bad.toml" in r.stderr
    assert not (tmp_path / "o" / "run.json").exists()


def test_a_scene_and_its_overrides_resolve_into_one_frozen_configuration():
    """ehd3d.run.prepare: the scene plus options -> one frozen RunConfig, from which both the
    3D physics and the reduced model's inputs come, consistently: a flow factor q scales the
    3D flux by q, the reduced phi0 by q and p0_bar by 1/q with the outlet pressure p0* =
    p0_bar x pressure scale held; a Poisson ratio nu scales phi0 by the confined moduli's
    ratio (lambda + 2G = E (1 - nu) / ((1 + nu)(1 - 2 nu))) and is the layer's nu."""
    import dataclasses

    from ehd3d.run import prepare
    base = prepare(SCENE_2D, "coarse")
    cfg = prepare(SCENE_2D, "coarse", {"flow_factor": 2.0, "nu": 0.3, "layer_ends": "free", "png": False})
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.nu = 0.4
    ph0, ph = base.physics(), cfg.physics()
    assert ph is not cfg.physics()  # a fresh Physics each time (the continuation changes its flux)
    assert ph.flux == pytest.approx(2.0 * ph0.flux, rel=1e-15) and ph.p0 == ph0.p0
    assert (ph.nu, ph0.nu, ph.layer_ends, ph0.layer_ends) == (0.3, 0.46, "free", "rollers")
    assert ph.layer_solver == cfg.layer_solver == "ldlt"
    assert not cfg.png and base.png
    red = cfg.reduced_inputs()
    confined = lambda n: (1 - n) / ((1 + n) * (1 - 2 * n))
    assert red["phi0"] == pytest.approx(base.phi0 * 2.0 * confined(0.46) / confined(0.3), rel=1e-14)
    assert red["p0_bar"] == pytest.approx(base.p0_bar / 2.0, rel=1e-15)
    for c in (base, cfg):
        assert c.p0_bar * c.pressure_scale_Pa == pytest.approx(c.p0_Pa, rel=1e-12)
    assert (base.phi0, base.p0_bar) == (base.design.phi0, base.design.p0_bar)
    red_solution, pscale = cfg.reduced()
    assert pscale == cfg.pressure_scale_Pa and red_solution is not cfg.design.forward
    assert base.reduced()[0] is base.design.forward  # the design's own flow and layer: its own solution
    d = cfg.to_dict()
    assert d["overrides"] == {"flow_factor": 2.0, "nu": 0.3, "layer_ends": "free", "png": False}
    assert "scene" not in d and "design" not in d and d["Q"] == pytest.approx(2.0 * base.Q, rel=1e-15)


def test_run_records_the_reduced_model_that_auto_picks_and_its_actual_error(tmp_path):
    """run.json's reduced_auto: the model ehd_reduced.layer_models picks for the run's layer (here the
    3D layer, fig3b Table I at W = L/10 with free sides), solved for its own column
    gap_extended_3d, and gap_difference_auto its difference from this run's gap, read from the
    CSV here; the choice is the rule's for the scene's layer."""
    from ehd_reduced import layer_models as lm
    out = tmp_path / "r"
    r = subprocess.run([sys.executable, "-m", "ehd3d", "run", str(ROOT / "scenes" / "fig3b-table1-wL10.toml"),
                        "--level", "coarse", "--fluid-model", "lubrication", "--no-fields", "--no-png",
                        "--out", str(out)], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    info = json.loads((out / "run.json").read_text())
    auto = info["reduced_auto"]
    want = lm.choose(lm.Layer(nu=0.46, width=0.1, sides="free"), info["beta"] / 0.2, 0.2)
    assert auto["model"] == want.model == "layer-3d" and auto["column"] == "gap_extended_3d"
    assert auto["expected_error"] == pytest.approx(want.expected_error)
    with open(out / "gap_midplane.csv") as fh:
        rows = list(csv.DictReader(fh))
    g3 = np.array([float(v["gap_3d"]) for v in rows])
    ga = np.array([float(v["gap_extended_3d"]) for v in rows])
    assert info["gap_difference_auto"]["relative"] == pytest.approx(np.abs(g3 - ga).max() / g3.max(), rel=1e-9)
    assert 0 < info["gap_difference_auto"]["relative"] < 0.05
