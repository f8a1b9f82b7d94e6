"""Stiff and extreme cases (issue 10 item 4): continuation in the flow rate, the
failure message when every attempt fails, the thin-spot floor and the layer's strain
in run.json, and the stability sweep's rows (mesh study) and report table."""
import json
import types
from pathlib import Path

import numpy as np
import pytest


# ---------------------------------------------------------------- continuation (no mesh)
def _fake(radius, N=5, gdim=2):
    """An FSIProblem stand-in whose fixed point d*(q) = a q + 0.3 a q^2 / Q depends
    nonlinearly on the flow rate q = phys.flux; like the fluid's Newton far from its
    answer, an evaluation more than ``radius`` from d*(q) fails (RuntimeError); nearer,
    the map contracts toward d*(q) (d_out = d* + 0.5 (d - d*))."""
    from ehd3d.problem import FSIProblem
    Q = 2.0
    a = np.linspace(0.5, 1.5, N * gdim).reshape(N, gdim)
    pb = types.SimpleNamespace(x_if=np.zeros((N, gdim)), gdim=gdim, times={}, log=lambda *m: None,
                               phys=types.SimpleNamespace(p0=0.0, flux=Q), move_fluid=lambda d: None,
                               AUTO_FLOW_STEPS=FSIProblem.AUTO_FLOW_STEPS)
    pb.fluid = types.SimpleNamespace(p_in=types.SimpleNamespace(value=0.0), flux_target=Q)
    star = lambda: a * pb.fluid.flux_target * (1.0 + 0.3 * pb.fluid.flux_target / Q)

    def evaluate(d, p):
        assert pb.fluid.flux_target == pb.phys.flux  # set_flux moves both
        t = star()
        if np.abs(d - t).max() > radius:
            raise RuntimeError(f"fluid: Newton did not converge (|d - d*| = {np.abs(d - t).max():.3g})")
        pb.fluid.p_in.value = float(t.sum())
        return t + 0.5 * (d - t), 2

    pb.evaluate = evaluate
    for name in ("solve", "set_flux", "_continuation", "solve_continued"):
        setattr(pb, name, types.MethodType(getattr(FSIProblem, name), pb))
    return pb, Q, star


@pytest.mark.dolfinx
def test_continuation_reaches_the_direct_solve_answer():
    pytest.importorskip("dolfinx")
    pb, Q, star = _fake(radius=1e9)
    direct = pb.solve_continued(np.zeros((5, 2)), flow_steps=1, tolerance=1e-12, max_iterations=60)
    target = star()
    cont = pb.solve_continued(np.zeros((5, 2)), flow_steps=5, tolerance=1e-12, max_iterations=60)
    assert np.abs(direct.d_if - target).max() < 1e-9 and np.abs(cont.d_if - target).max() < 1e-9
    assert pb.phys.flux == Q and pb.fluid.flux_target == Q  # the flux target is back at Q
    fr = sorted({h["flow_fraction"] for h in cont.history})
    assert fr == pytest.approx([0.2, 0.4, 0.6, 0.8, 1.0])
    assert cont.iterations == len(cont.history) and cont.times["flow_steps"] == 5
    assert [h["iteration"] for h in cont.history] == list(range(1, cont.iterations + 1))


@pytest.mark.dolfinx
def test_auto_retries_with_continuation_when_the_direct_coupling_fails():
    pytest.importorskip("dolfinx")
    pb, Q, star = _fake(radius=1.0)  # d*(Q) is 2.6 x 1.5 away from 0: the direct solve fails
    with pytest.raises(RuntimeError, match="Newton did not converge"):
        pb.solve_continued(np.zeros((5, 2)), flow_steps=1, tolerance=1e-10)
    res = pb.solve_continued(np.zeros((5, 2)), flow_steps=0, tolerance=1e-10)
    assert res.converged and res.times["flow_steps"] == 4
    assert res.times["flow_attempts"][0].startswith("1 flow step(s): fluid: Newton did not converge")
    assert np.abs(res.d_if - star()).max() < 1e-8


@pytest.mark.dolfinx
def test_a_case_that_fails_every_attempt_says_so():
    pytest.importorskip("dolfinx")
    pb, Q, _ = _fake(radius=1e-3)  # even Q/16 from the scaled guess is too far
    with pytest.raises(RuntimeError) as exc:
        pb.solve_continued(np.zeros((5, 2)), flow_steps=0, tolerance=1e-10)
    msg = str(exc.value)
    assert "1 flow step(s): fluid: Newton did not converge" in msg
    assert "4 flow step(s): at flow step 1/4 (flow rate 0.25 Q)" in msg
    assert "16 flow step(s): at flow step 1/16 (flow rate 0.0625 Q)" in msg
    assert pb.phys.flux == Q and pb.fluid.flux_target == Q


# ---------------------------------------------------------------- a real run: thin floor, strain
@pytest.mark.dolfinx
def test_thin_floor_above_the_thinnest_point_is_clamped_and_reported(tmp_path):
    pytest.importorskip("dolfinx")
    from mpi4py import MPI

    from pathlib import Path

    from ehd3d import run as er
    scene = Path(__file__).resolve().parents[1] / "scenes" / "fig3b-table1-2d.toml"
    info = er.run(scene, tmp_path / "out", level="coarse", comm=MPI.COMM_WORLD,
                  overrides=dict(fields=False, png=False, thin_floor=0.1))
    assert info["converged"], info["error"]
    t = info["thin_spots"]
    assert t["count"] > 0 and t["min_raw_thickness"] < t["floor"] and t["x_ranges"]
    s = info["layer_strain"]
    assert 0 < s["interior_max"] <= s["max"] < 0.1 and not s["beyond_linear"]
    assert info["coupling"]["flow_steps"] == 1 and info["coupling"]["attempts"] == ["1 flow step(s): converged"]
    on_disk = json.loads((tmp_path / "out" / "run.json").read_text())
    assert on_disk["thin_spots"]["count"] == t["count"]


@pytest.mark.dolfinx
def test_lagged_jacobian_survives_the_stiff_thick_layer(tmp_path, monkeypatch):
    """fig6a Table I 2D at nu = 0.499 (its 4.5 mm layer: Pi = 400): the fluid's lagged Jacobian
    diverged here at every flow step (fluid Newton did not converge, all three continuation
    attempts) until a lagged step that grows, or moves the state by more than 5 % at once,
    is undone for the current Jacobian. Same gap as with a fresh Jacobian at every step."""
    pytest.importorskip("dolfinx")
    from mpi4py import MPI

    from ehd3d import fluid
    from ehd3d import run as er
    scene = Path(__file__).resolve().parents[1] / "scenes" / "fig6a-table1-2d.toml"
    ov = dict(fields=False, png=False, nu=0.499)
    lagged = er.run(scene, tmp_path / "lag", level="coarse", comm=MPI.COMM_WORLD, overrides=ov)
    assert lagged["converged"], lagged["error"]
    assert lagged["fluid_stats"]["lagged_steps_undone"] > 0
    orig = fluid.Fluid._solver

    def fresh(self):
        orig(self)
        self.lag_jacobian = False
    monkeypatch.setattr(fluid.Fluid, "_solver", fresh)
    ref = er.run(scene, tmp_path / "fresh", level="coarse", comm=MPI.COMM_WORLD, overrides=ov)
    assert ref["converged"] and ref["fluid_stats"]["factorisations"] > lagged["fluid_stats"]["factorisations"]
    g = [np.loadtxt(tmp_path / d / "gap_midplane.csv", delimiter=",", skiprows=1)[:, 1] for d in ("lag", "fresh")]
    assert np.abs(g[0] - g[1]).max() < 1e-8 * g[1].max()


# ---------------------------------------------------------------- the sweep's rows and table
def _write_run(d, x, gap, converged=True, **extra):
    d.mkdir(parents=True)
    (d / "gap_midplane.csv").write_text("x,gap_3d,gap_reduced\n" + "".join(f"{a},{b},{b}\n" for a, b in zip(x, gap)))
    info = dict(converged=converged, error=None if converged else "coupling diverges: residual 1 at iteration 4\n| x",
                coupling=dict(iterations=9, flow_steps=4), gap_difference=dict(max=0.01), wall_time_s=3.0,
                layer_strain=dict(max=0.2, interior_max=0.12, beyond_linear=True),
                thin_spots=dict(count=3, floor=0.1, unit="mm", min_raw_thickness=0.05), **extra)
    return d, info


def test_stability_rows_mesh_study_and_report(tmp_path):
    from ehd3d import validate as v
    x = np.linspace(-5, 5, 11)
    a = _write_run(tmp_path / "a", x, 1 + np.exp(-x**2))
    xf = np.linspace(-5, 5, 21)
    b = _write_run(tmp_path / "b", xf, 1 + np.exp(-xf**2) + 0.01 * (xf == 0))
    row = v.stability_row("100 x design flow rate", "fig3b-table1-2d", dict(medium=a, fine=b))
    assert row["mesh_change"] == pytest.approx(0.01 / 2.01)
    bad = v.stability_row("nu=0.5", "fig3b-table1-wL", dict(coarse=a, medium=_write_run(tmp_path / "c", x, x, False)))
    assert "mesh_change" not in bad and bad["converged"] == dict(coarse=True, medium=False)
    text = v.report([], [row, bad], [], ["coarse"], 2, 60.0, tmp_path)
    line = [ln for ln in text.splitlines() if ln.startswith("| 100 x design flow rate")][0]
    assert "| medium / fine | yes / yes | 9 | 12 % (20 %) |" in line and "5.0e-03" in line
    assert "continuation in 4 flow steps" in line and "3 node(s) lifted to the floor" in line
    assert "beyond linear elasticity" in line
    nu = [ln for ln in text.splitlines() if ln.startswith("| nu=0.5 ")][0]
    assert "yes / no" in nu and "coupling diverges: residual 1 at iteration 4 / x |" in nu
    checkout = Path(__file__).resolve().parents[1]  # not v.ROOT: the host tests import the installed package
    assert all(len(s) >= 3 and (checkout / "scenes" / f"{s[1]}.toml").is_file() for s in v.STABILITY)
