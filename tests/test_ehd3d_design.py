"""ehd3d design: the loop against the 2D reference on a coarse scene meets its tolerance on
the confirmation level, judged here from the run's own gap against the closed-form target;
its scene.toml reproduces that gap through `ehd3d run`; the CAD files hold the designed
layer; an unreachable target is refused before anything is written; the iteration limit ends
the loop with a clear error and a record."""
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
SCENE_2D = ROOT / "scenes" / "fig3b-table1-2d.toml"


def fig3b_target(x):
    """The fig3b target gap, written out here: 2 - 0.95 tanh(s / 0.2) with s = kappa x, kappa = 0.2."""
    return 2.0 - 0.95 * np.tanh(0.2 * np.asarray(x) / 0.2)


def _gap_csv(path):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return np.array([float(r["x"]) for r in rows]), np.array([float(r["gap_3d"]) for r in rows])


@pytest.fixture(scope="module")
def designed(tmp_path_factory):
    from ehd3d.design import design
    out = tmp_path_factory.mktemp("design") / "fig3b-2d"
    rec = design(SCENE_2D, out, level="coarse", tolerance=0.005, width_mm=10.0)
    return out, rec


def test_the_design_meets_its_tolerance_on_the_confirmation_level(designed):
    out, rec = designed
    assert rec["converged"] and rec["error"] is None
    assert (rec["loop_level"], rec["confirm_level"]) == ("coarse", "medium")
    assert 2 <= rec["iterations"] <= 5
    last = rec["history"][-1]
    assert last["level"] == "medium"
    # judged here, independently of the loop's own bookkeeping: the last (medium) solve's gap
    # against the closed-form target
    x, g = _gap_csv(out / last["run"] / "gap_midplane.csv")
    err = np.abs(g - fig3b_target(x)).max() / fig3b_target(x).max()
    assert err <= 0.005
    assert rec["final_error"] == pytest.approx(err, rel=1e-6)
    saved = json.loads((out / "design.json").read_text())
    for key in ("converged", "iterations", "final_error", "history", "errors_by_level", "reduced_model", "system",
                "p0_Pa", "cad"):
        assert key in saved
    assert saved["system"]["E_Pa"] == 9.5e3 and saved["system"]["nu"] == 0.46
    # the reduced model is the one ehd_reduced.layer_models picks for the layer (nu 0.46, the slit):
    # the paper's Winkler layer, by the rule, not by a fallback
    assert saved["reduced_model"]["model"] == "winkler" and saved["reduced_model"]["expected_error"] < 0.01
    assert saved["reduced_model"]["reason"].startswith("winkler: the cheapest model expected within 1 %")
    names = {p.name for p in out.iterdir()}
    assert {"design.json", "layer.csv", "scene.toml", "gap.png", "layer.step", "layer.stl", "iterations"} <= names


def test_its_scene_file_reproduces_the_confirmed_gap(designed, tmp_path):
    out, rec = designed
    r = subprocess.run([sys.executable, "-m", "ehd3d", "run", str(out / "scene.toml"), "--out", str(tmp_path / "r"),
                        "--no-fields", "--no-png"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    info = json.loads((tmp_path / "r" / "run.json").read_text())
    assert info["level"] == "medium" and info["p0_Pa"] == pytest.approx(rec["p0_Pa"], rel=1e-12)
    x, g = _gap_csv(tmp_path / "r" / "gap_midplane.csv")
    x0, g0 = _gap_csv(out / rec["history"][-1]["run"] / "gap_midplane.csv")
    np.testing.assert_allclose(x, x0, atol=1e-12)
    np.testing.assert_allclose(g, g0, atol=1e-9)
    assert info["gap_difference_target"]["relative"] == pytest.approx(rec["final_error"], rel=1e-6)


def test_the_cad_files_hold_the_designed_layer(designed):
    from geo import cad
    out, rec = designed
    prof = np.loadtxt(out / "layer.csv", delimiter=",", skiprows=1)
    assert (out / "layer.csv").read_text().splitlines()[0] == "x_mm,delta_mm"
    x, d = prof[:, 0], prof[:, 1]
    assert x[0] == pytest.approx(-50.0) and x[-1] == pytest.approx(50.0)
    assert d.max() == pytest.approx(rec["max_thickness_mm"], rel=1e-9)
    back = cad.read_back(out / "layer.step", out / "layer.stl")
    expected = 10.0 * np.trapezoid(d, x)  # --width-mm 10 for the 2D design
    assert back["step_volume_mm3"] == pytest.approx(expected, rel=1e-3)
    assert back["stl_volume_mm3"] == pytest.approx(expected, rel=1e-3)
    for box in (back["step_bbox_mm"], back["stl_bbox_mm"]):
        np.testing.assert_allclose(box, [-50.0, 0.0, -5.0, 50.0, d.max(), 5.0], atol=1e-5)


def _design_cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "ehd3d", "design", *map(str, args)], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


def test_an_unreachable_target_is_refused_before_anything_is_written(tmp_path):
    """A gap below 1 everywhere needs suction: refused with where and why, exit 2, nothing made."""
    r = _design_cli(SCENE_2D, "--target", "0.5", "--level", "coarse", "--out", tmp_path / "d")
    assert r.returncode == 2, r.stderr
    # named as given (before: blamed the scene's [case] target and advised accept=('shift',), which the
    # command line cannot pass)
    assert r.stderr.startswith("error: --target '0.5': no layer gives this gap") and "suction" in r.stderr
    assert "accept" not in r.stderr and "[case]" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_a_second_design_into_a_directory_being_written_is_refused_before_the_reduced_fit(tmp_path):
    """Another run holds --out: refused (exit 2) before the reduced model's fit (its log line
    never comes), and an unreachable target into an earlier output leaves that output as it
    was, with nothing beside it."""
    from ehd_reduced._io import OutputDir
    target = tmp_path / "d"
    with OutputDir(target, tool="test"):  # another run is writing it now
        r = _design_cli(SCENE_2D, "--level", "coarse", "--out", target)
    assert r.returncode == 2 and "another run is writing this directory" in r.stderr, r.stderr
    assert "reduced model" not in r.stdout
    with OutputDir(target, tool="test") as od:  # an earlier output of the project
        (od.tmp / "design.json").write_text("{}")
        od.commit()
    before = sorted(p.name for p in target.iterdir())
    r = _design_cli(SCENE_2D, "--target", "0.5", "--level", "coarse", "--out", target)
    assert r.returncode == 2 and "suction" in r.stderr, r.stderr
    assert sorted(p.name for p in target.iterdir()) == before and (target / "design.json").read_text() == "{}"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d"]


@pytest.mark.parametrize("args,match", [
    (("--tolerance", "0"), "--tolerance must lie in"),
    (("--max-iterations", "0"), "--max-iterations must be an integer in"),
    (("--level", "finest"), "invalid choice"),
    (("--layer-sides", "clamped"), "--layer-sides is the 3D layer's side faces"),
    (("--layer-sides", "glued"), "invalid choice"),
])
def test_bad_options_are_refused_before_anything_is_written(tmp_path, args, match):
    r = _design_cli(SCENE_2D, *args, "--out", tmp_path / "d")
    assert r.returncode == 2 and match in r.stderr, r.stderr
    assert list(tmp_path.iterdir()) == []


def test_layer_sides_are_the_system_s_and_reach_the_reduced_model_and_every_scene_file():
    """--layer-sides clamped on a W = L/10 scene: the plan's scene, its extended layer model and
    the tables every iteration's scene.toml is written from all have clamped sides; without
    it, the scene's own (free)."""
    import tomllib

    from ehd3d.design import _check_options, _scene_text
    scene = ROOT / "scenes" / "fig3b-table1-wL10.toml"
    args = (None, "coarse", 0.01, 4, None, None, 1, None)
    for sides, want in ((None, "free"), ("clamped", "clamped")):
        plan = _check_options(scene, *args, layer_sides=sides)
        assert plan.scene.boundary.layer_sides == want and plan.layer_args["sides"] == want
        assert want in plan.model_note
        written = tomllib.loads(_scene_text(plan, 22.0, "coarse", True))
        assert written["boundary"]["layer_sides"] == want


def test_the_iteration_limit_ends_the_loop_with_a_record(tmp_path):
    """A tolerance the coarse 2D reference cannot meet in one iteration: exit 1, the message
    names the limit, and design.json (the record of why) holds the history; no layer files."""
    r = _design_cli(SCENE_2D, "--level", "coarse", "--tolerance", "1e-5", "--max-iterations", "1",
                    "--out", tmp_path / "d")
    assert r.returncode == 1, r.stderr
    assert "within 1 iterations" in r.stdout
    rec = json.loads((tmp_path / "d" / "design.json").read_text())
    assert rec["converged"] is False and rec["final_error"] is None and len(rec["history"]) == 1
    assert rec["history"][0]["error"] > 1e-5
    assert not (tmp_path / "d" / "layer.step").exists() and not (tmp_path / "d" / "scene.toml").exists()


def test_a_correction_step_cuts_the_3d_error():
    """fig3b Table II in 2D: the reduced model's layer misses by about 1.5 % on the coarse level
    (the roller end at the outlet). Within LOOP_BAND x the tolerance (1 %) the corrected layer is
    solved on the confirmation level at once and meets 1 % there (judged here from its gap
    against the closed-form target): two solves. With a tolerance of 0.1 % the error is beyond
    the band: the correction stays on the coarse level and at least halves the error there."""
    import tempfile

    from ehd3d.design import LOOP_BAND, design
    scene = ROOT / "scenes" / "fig3b-table2-2d.toml"
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "d"
        rec = design(scene, out, level="coarse", tolerance=0.01)
        h = rec["history"]
        assert h[0]["level"] == "coarse" and 0.01 < h[0]["error"] <= LOOP_BAND * 0.01
        assert rec["converged"] and len(h) == 2 and h[1]["level"] == "medium"
        x, g = _gap_csv(out / h[-1]["run"] / "gap_midplane.csv")
        assert np.abs(g - fig3b_target(x)).max() / fig3b_target(x).max() <= 0.01
        assert h[1]["p0_Pa"] != h[0]["p0_Pa"]  # the fit moves the outlet pressure with the layer
        rec = design(scene, Path(tmp) / "e", level="coarse", tolerance=0.001, max_iterations=2)
        h = rec["history"]
        assert h[0]["error"] > LOOP_BAND * 0.001 and not rec["converged"]
        assert h[1]["level"] == "coarse" and h[1]["error"] < 0.5 * h[0]["error"]


@pytest.mark.parametrize("seed", range(5))
def test_the_manifold_mapping_inverts_the_observed_changes(seed):
    """S^-1 takes each observed 3D change (an earlier solve's gap minus the base's) to the
    reduced model's change for the same layers, and leaves what is orthogonal to them alone;
    with no earlier solve it is the identity."""
    from types import SimpleNamespace

    from ehd3d.design import _mapped
    rng = np.random.default_rng(seed)
    n, m = 200, 3

    def state(g, r):
        return {"g": g, "layer": SimpleNamespace(reduced_gap=r)}
    base = state(rng.normal(size=n), rng.normal(size=n))
    others = [state(rng.normal(size=n), rng.normal(size=n)) for _ in range(m)]
    for o in others:
        np.testing.assert_allclose(_mapped(o["g"] - base["g"], base, others),
                                   o["layer"].reduced_gap - base["layer"].reduced_gap, atol=1e-10)
    dF = np.stack([o["g"] - base["g"] for o in others], axis=1)
    d = rng.normal(size=n)
    d -= dF @ np.linalg.lstsq(dF, d, rcond=None)[0]  # orthogonal to the observed changes
    np.testing.assert_allclose(_mapped(d, base, others), d, atol=1e-10)
    np.testing.assert_array_equal(_mapped(d, base, []), d)


def test_a_disk_that_fills_is_one_line_naming_the_file_and_keeps_the_previous_design(tmp_path, monkeypatch, capsys):
    """Before: a traceback naming no output path. A write that fails (ENOSPC injected into the
    first iteration's scene file): one line naming the file as it would be named in DIR, exit 1,
    the previous design byte for byte, nothing beside it."""
    import errno

    import ehd3d.design
    from ehd3d.design import main
    from ehd_reduced._io import OutputDir
    out = tmp_path / "d"
    with OutputDir(out, tool="ehd3d design") as od:
        (od.tmp / "design.json").write_text("{}")
        od.commit()

    def full(plan, where, *a):
        raise OSError(errno.ENOSPC, "No space left on device", str(where / "scene.toml"))
    monkeypatch.setattr(ehd3d.design, "_write_scene", full)
    assert main([str(SCENE_2D), "--level", "coarse", "--out", str(out)]) == 1
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert err == [f"error: {out}/iterations/00-coarse/scene.toml: No space left on device (nothing of this run "
                   f"was kept; {out} is as it was)"]
    assert sorted(q.name for q in out.iterdir()) == [".ehd-output", "design.json"]
    assert (out / "design.json").read_text() == "{}"
    assert sorted(q.name for q in tmp_path.iterdir()) == ["d"]
