"""Command line of the extended layer model: `python -m ehd_reduced predict` and
`design --layer-model extended` (subprocesses), their JSON against the library, and their
argument errors."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ehd_reduced import cases
from ehd_reduced.extended import solve_extended

ROOT = Path(__file__).resolve().parents[1]


def run_cli(*args):
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return subprocess.run([sys.executable, "-m", "ehd_reduced", *args], capture_output=True, text=True, env=env,
                          timeout=300)


def test_predict_json_is_the_extended_model_of_the_paper_design():
    r = run_cli("predict", "--case", "fig3b", "--system", "table2", "--width", "0.1", "--sides", "clamped",
                "--layer-model", "extended", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    for key in ("x", "gap", "solve_time_s", "layer_model", "settings"):
        assert key in d
    # --layer-model extended at finite width with clamped sides and no --film is the product layer
    assert d["layer_model"]["model"] == "product" and d["layer_model"]["expected_error"] > 0
    assert d["settings"] == dict(nu=0.49, ends="rollers", width=0.1, sides="clamped", film="averaged")
    c = cases.run("fig3b", "table2")
    lib = solve_extended(c.xi_at, c.b_over_H_at, gamma=c.gamma, kappa=c.kappa, phi0=c.phi0, p0_bar=c.p0_bar,
                         beta=c.beta, nu=0.49, width=0.1, sides="clamped", x=c.x)
    np.testing.assert_allclose(d["gap"], lib.gap, rtol=1e-12)
    w = run_cli("predict", "--case", "fig3b", "--system", "table2", "--layer-model", "winkler", "--json")
    assert w.returncode == 0, w.stderr
    dw = json.loads(w.stdout)
    np.testing.assert_allclose(dw["gap"], c.gap, rtol=1e-12)
    assert np.abs(np.array(d["gap"]) - np.array(dw["gap"])).max() > 0.1  # the sides and the thickness matter


def test_predict_film_span_is_the_library_span_film():
    r = run_cli("predict", "--case", "fig3b", "--system", "table2", "--width", "1", "--layer-model", "extended",
                "--film", "span", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["settings"]["film"] == "span" and "across the span" in d["message"]
    c = cases.run("fig3b", "table2")
    lib = solve_extended(c.xi_at, c.b_over_H_at, gamma=c.gamma, kappa=c.kappa, phi0=c.phi0, p0_bar=c.p0_bar,
                         beta=c.beta, nu=0.49, width=1.0, sides="free", x=c.x, film="span")
    np.testing.assert_allclose(d["gap"], lib.gap, rtol=1e-12)
    avg = solve_extended(c.xi_at, c.b_over_H_at, gamma=c.gamma, kappa=c.kappa, phi0=c.phi0, p0_bar=c.p0_bar,
                         beta=c.beta, nu=0.49, width=1.0, sides="free", x=c.x, estimate=False)
    assert np.abs(lib.gap - avg.gap).max() > 0.05  # the span's flow raises the inlet gap by 3 % of the max
    bad = run_cli("predict", "--case", "fig3b", "--width", "1", "--layer-model", "extended", "--film", "2d")
    assert bad.returncode == 2 and "--film" in bad.stderr


def test_predict_layer_3d_is_the_library_3d_layer():
    r = run_cli("predict", "--case", "fig6a", "--system", "table2", "--width", "1", "--layer-model", "extended",
                "--layer-3d", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)  # stdout is the JSON alone; the progress is on stderr (it had none)
    lines = r.stderr.splitlines()
    assert lines[0].startswith("predict: 3D layer 40 x 2 x 14 cells: case fig6a"), r.stderr
    assert lines[-1].startswith("predict: 3D layer 40 x 2 x 14 cells: 27632 dofs, built in "), r.stderr
    assert "factorising" in lines[-1] and "fixed-point steps" in lines[-1]
    assert d["settings"]["layer_3d"] == [40, 2, 14] and d["settings"]["film"] == "span" and "3D layer" in d["message"]
    assert d["layer_model"]["model"] == "layer-3d"
    c = cases.run("fig6a", "table2")
    lib = solve_extended(c.xi_at, c.b_over_H_at, gamma=c.gamma, kappa=c.kappa, phi0=c.phi0, p0_bar=c.p0_bar,
                         beta=c.beta, nu=0.49, width=1.0, sides="free", x=c.x, layer_3d=True)
    np.testing.assert_allclose(d["gap"], lib.gap, rtol=1e-12)
    bad = run_cli("predict", "--case", "fig6a", "--layer-model", "extended", "--layer-3d")
    # refused before anything ran, like every option that does not apply (ehd_reduced.cmdline); it was 1
    assert bad.returncode == 2 and bad.stderr.startswith("error: --layer-3d needs a finite --width")
    assert bad.stderr.count("\n") == 1


def test_predict_width_inf_is_the_slit_and_nu_overrides():
    r = run_cli("predict", "--case", "fig3b", "--layer-model", "extended", "--width", "inf", "--nu", "0.3",
                "--json")  # (--sides is refused there: the slit has no side faces)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["settings"]["sides"] is None and d["settings"]["width"] == "inf" and d["settings"]["nu"] == 0.3
    c = cases.run("fig3b", "table1")
    confined = lambda n: (1 - n) / ((1 + n) * (1 - 2 * n))  # noqa: E731  (lambda + 2G) / E
    lib = solve_extended(c.xi_at, 0.0, gamma=c.gamma, kappa=c.kappa, phi0=c.phi0 * confined(0.46) / confined(0.3),
                         p0_bar=c.p0_bar, beta=c.beta, nu=0.3, x=c.x)
    np.testing.assert_allclose(d["gap"], lib.gap, rtol=1e-12)


def test_design_with_the_extended_layer_meets_its_target():
    r = run_cli("design", "--case", "fig3b", "--system", "table2", "--layer-model", "extended", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    gap, target = np.array(d["gap"]), np.array(d["gap_target"])
    assert np.abs(gap - target).max() <= d["tol"] * np.abs(target).max()
    assert d["regularisation"][0].startswith("extended layer (rollers ends, nu = 0.49)")
    assert d["beta"] != pytest.approx(d["paper_design"]["beta"], rel=1e-3)


@pytest.mark.parametrize("args,code,match", [
    (("predict", "--case", "fig3b", "--width", "0"), 2, "--width: must be > 0 or inf"),
    (("predict", "--case", "fig3b", "--nu", "0.5"), 2, r"--nu: must lie in \[0, 0.5\)"),
    (("predict", "--case", "fig3b", "--sides", "glued"), 2, "--sides: invalid choice"),
    (("design", "--case", "fig2a", "--layer-model", "extended"), 2, "--case fig2a: it has no layer design"),  # was 1
])
def test_layer_arguments_are_checked(args, code, match):
    import re
    r = run_cli(*args)
    assert r.returncode == code and re.search(match, r.stderr), r.stderr
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("error: "), r.stderr  # no usage block
