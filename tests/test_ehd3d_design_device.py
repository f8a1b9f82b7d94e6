"""``ehd3d design DEVICE.toml``: a device file (ehd_reduced.device) drives the 3D design loop and
its ``--check``. The scene is built from the device's own proportions; the final error is
recomputed here from the confirmation solve's midplane gap and the device's target written out
as a formula of x in mm (not the code's own error); refusals name the option."""
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.dolfinx
pytest.importorskip("dolfinx")

ROOT = Path(__file__).resolve().parents[1]
SLIT = ROOT / "examples" / "paper-fig3b-table1.toml"  # the paper's fig3b on Table I, as a device file
WIDE = ROOT / "examples" / "my-device.toml"  # 40 mm x 50 um x 10 mm, clamped sides


def _target_um(x_mm):
    """examples/paper-fig3b-table1.toml's [target]: 10 um (2 - 0.95 tanh((x - 5 cm) / 1 cm))."""
    return 10.0 * (2.0 - 0.95 * np.tanh((x_mm - 50.0) / 10.0))


def _plan(path, **kw):
    from ehd3d.design import _check_options
    args = dict(target=None, level=None, tolerance=None, max_iterations=8, fluid_model=None, width_mm=None,
                ranks=1, memory_limit_gb=None)
    args.update(kw)
    return _check_options(path, **args)


def test_a_device_file_is_a_design_s_scene_from_its_own_proportions():
    from ehd_reduced import device as dv
    from ehd_reduced import layer_models as lm
    dev = dv.load(WIDE)
    plan = _plan(WIDE)
    sc = plan.scene
    assert sc.dimension == 3 and sc.geometry.symmetry
    assert sc.geometry.width == pytest.approx(10.0 / 40.0, rel=1e-12)  # W / L = width / length
    # the cell next to the side wall is 5 H: W / (z_grading - 1) = 5 x 50 um
    assert 1e3 * dev.W / (sc.mesh.z_grading - 1.0) == pytest.approx(5 * 0.050, rel=1e-9)
    assert (plan.loop_level, plan.confirm_level) == ("medium", "fine")
    assert plan.tolerance == 0.01  # W < L: 1 %
    want = lm.choose(lm.Layer(nu=0.49, ends="rollers", width=0.25, sides="clamped"), sc.beta / sc.kappa, sc.kappa)
    assert plan.model == want.model
    slit = _plan(SLIT, level="coarse")
    assert slit.scene.dimension == 2 and slit.tolerance == 0.005 and slit.confirm_level == "medium"


@pytest.mark.parametrize("opt, kw", [("--target", dict(target="2 - x")), ("--layer-sides", dict(layer_sides="free")),
                                     ("--tolerance", dict(tolerance=0.0))])
def test_a_device_design_refuses_what_the_device_file_gives_or_cannot_be(opt, kw):
    with pytest.raises(ValueError, match=opt):
        _plan(WIDE, **kw)


def test_a_device_without_a_target_is_refused(tmp_path):
    text = SLIT.read_text(encoding="utf-8").split("[target]")[0]
    text = text.replace('pressure = "auto"', 'pressure = "2 kPa"').replace('outlet_thickness = "1 mm"', "")
    dev = tmp_path / "no-target.toml"
    dev.write_text(text.replace('[layer]\n', '[layer]\nthickness = "1 mm"\n'), encoding="utf-8")
    with pytest.raises(ValueError, match=r"\[target\]"):
        _plan(dev)


def _run(args, tmp_path):
    return subprocess.run([sys.executable, "-m", "ehd3d", "design", *map(str, args)], cwd=tmp_path,
                          capture_output=True, text=True, timeout=900)


def test_the_paper_s_slit_as_a_device_is_designed_against_the_3d_reference(tmp_path):
    out = tmp_path / "design"
    p = _run([SLIT, "--out", out, "--level", "coarse"], tmp_path)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    rec = json.loads((out / "design.json").read_text())
    assert rec["converged"] and rec["mode"] == "design" and rec["iterations"] <= 4
    last = rec["history"][-1]
    assert last["level"] == "medium"
    # the confirmation solve's own midplane gap against the device's target, recomputed here
    gap = np.genfromtxt(out / last["run"] / "gap_midplane.csv", delimiter=",", names=True)
    L_mm, H_um = 50.0, 10.0
    x_mm = 10.0 * gap["x"] + L_mm  # the reduced x is x* / x_c, x_c = kappa L = 1 cm; x* from mid-length
    err = np.abs(H_um * gap["gap_3d"] - _target_um(x_mm)).max() / _target_um(x_mm).max()
    assert err <= 0.005 + 1e-9
    assert err == pytest.approx(rec["final_error"], rel=1e-6, abs=1e-9)
    prof = np.genfromtxt(out / "layer.csv", delimiter=",", names=True)
    assert np.all(prof["delta_mm"] > 0) and prof["x_mm"][0] == pytest.approx(-L_mm)


def test_check_solves_the_reduced_design_once_against_its_stated_bound(tmp_path):
    out = tmp_path / "check"
    p = _run([SLIT, "--out", out, "--level", "coarse", "--check"], tmp_path)
    rec = json.loads((out / "design.json").read_text())
    assert rec["mode"] == "check" and rec["iterations"] == 1
    c = rec["check"]
    run = json.loads((out / rec["history"][0]["run"] / "run.json").read_text())
    assert c["error_3d"] == run["gap_difference_target"]["relative"]
    assert c["bound"] is not None and math.isfinite(c["bound"])
    assert (p.returncode == 0) == (c["error_3d"] <= c["bound"]) == c["within_bound"]
    assert c["error_3d"] < 0.05  # the reduced design of the paper's slit is near the target in 3D


def test_the_fit_holds_an_outlet_pressure_the_device_gives(tmp_path):
    """[outlet] pressure = a value: the design's fit moves the layer only (p0 as given, to the
    last bit); "auto": the fit may move it (a design variable, written to scene.toml)."""
    from ehd3d.design import _correct, _start
    text = SLIT.read_text(encoding="utf-8").replace('pressure = "auto"', 'pressure = "30 Pa"')
    text = text.replace('outlet_thickness = "1 mm"', "")
    dev = tmp_path / "given-p0.toml"
    dev.write_text(text, encoding="utf-8")
    plan = _plan(dev, level="coarse")
    assert plan.outlet_pressure_given
    layer = _start(plan)
    assert layer.p0_bar * plan.scene.system.pressure_scale == pytest.approx(30.0, rel=1e-12)
    # a correction towards a gap 3 % above the layer's own near the outlet: the layer moves, p0 stays
    lift = 1.0 + 0.03 * (plan.x > 0)
    nxt = _correct(plan, layer.reduced_gap * lift, layer, "coarse")
    assert nxt.p0_bar == layer.p0_bar and not np.array_equal(nxt.thick, layer.thick)
    auto = _plan(SLIT, level="coarse")
    assert not auto.outlet_pressure_given
    a0 = _start(auto)
    assert _correct(auto, a0.reduced_gap * lift, a0, "coarse").p0_bar != a0.p0_bar  # auto: a design variable


def test_the_loop_s_layers_keep_the_device_s_manufacturing_bounds(tmp_path):
    """A device's max_thickness below the reduced design's peak (2.9 mm for the paper's slit):
    the loop's start layer is within it (the reduced model's layer cut there), and so is every
    corrected layer."""
    from ehd3d.design import _correct, _start
    text = SLIT.read_text(encoding="utf-8").replace('outlet_thickness = "1 mm"',
                                                    'outlet_thickness = "1 mm"\nmax_thickness = "2.5 mm"')
    dev = tmp_path / "bounded.toml"
    dev.write_text(text, encoding="utf-8")
    plan = _plan(dev, level="coarse")
    L_mm = 1e3 * plan.scene.L
    free = _start(_plan(SLIT, level="coarse"))
    assert free.thick.max() * L_mm > 2.8  # the unbounded design exceeds the bound
    layer = _start(plan)
    assert layer.thick.max() * L_mm <= 2.5 * (1 + 1e-12)
    nxt = _correct(plan, layer.reduced_gap * 1.02, layer, "coarse")
    assert nxt.thick.max() * L_mm <= 2.5 * (1 + 1e-12)


def test_the_loop_s_layers_keep_the_device_s_steepest_slope(tmp_path):
    """max_slope below the reduced design's steepest (the paper's slit design: about 0.7 near its
    transition): the loop's layers are no steeper, measured here between grid points in mm."""
    from ehd3d.design import _correct, _start, _profile
    base = _start(_plan(SLIT, level="coarse"))
    x_mm, d_mm, _ = _profile(_plan(SLIT, level="coarse"), base)
    steepest = float(np.abs(np.diff(d_mm) / np.diff(x_mm)).max())
    limit = 0.5 * steepest
    text = SLIT.read_text(encoding="utf-8").replace('outlet_thickness = "1 mm"',
                                                    f'outlet_thickness = "1 mm"\nmax_slope = {limit!r}')
    dev = tmp_path / "sloped.toml"
    dev.write_text(text, encoding="utf-8")
    plan = _plan(dev, level="coarse")
    first = _start(plan)
    nxt = _correct(plan, first.reduced_gap * 1.02, first, "coarse")
    for layer in (first, nxt):
        x_mm, d_mm, _ = _profile(plan, layer)
        assert float(np.abs(np.diff(d_mm) / np.diff(x_mm)).max()) <= limit * (1 + 1e-9)


def test_a_device_design_s_levels_follow_from_its_tolerance():
    """Without --level: the coarsest confirmation level whose error in the validation (its 2D or 3D
    scenes, validation/summary.json read here) is at most half the tolerance, the loop one coarser."""
    import json
    summary = json.loads((ROOT / "validation" / "summary.json").read_text())

    def worst(level, two_d):
        return max(r["level_errors"][level] / max(abs(g) for g in r["gap_ext"]) for r in summary["results"]
                   if r["scene"].endswith("-2d") == two_d)
    slit = _plan(SLIT)  # the slit at 0.5 %: confirmed on the coarsest level within 0.25 %
    confirm = next(lv for lv in ("medium", "fine") if worst(lv, True) <= 0.0025)
    assert confirm == "medium"  # 0.044 % in the committed validation
    assert (slit.loop_level, slit.confirm_level) == ("coarse", "medium") and "medium level" in slit.level_note
    wide = _plan(WIDE)  # 3D at 1 %: fine (the medium level's error is above 0.5 %)
    assert worst("medium", False) > 0.005 >= worst("fine", False)
    assert (wide.loop_level, wide.confirm_level) == ("medium", "fine")
    assert _plan(WIDE, level="coarse").level_note is None  # --level given: taken as given
    # 0.5 %: no level within 0.25 % in 3D (fine 0.32 %): the finest the validation measured, said so
    assert worst("fine", False) > 0.0025
    tight = _plan(WIDE, tolerance=0.005)
    assert (tight.loop_level, tight.confirm_level) == ("medium", "fine") and "more than" in tight.level_note
