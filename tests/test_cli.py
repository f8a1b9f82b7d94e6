"""Command line (ehd_reduced.cli): `python -m ehd_reduced` run as a subprocess, and the formula parser."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from ehd_reduced import cases, cli
from ehd_reduced.formula import FUNCTIONS, Formula

ROOT = Path(__file__).resolve().parents[1]


def run_cli(*args, cwd=None):
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return subprocess.run([sys.executable, "-m", "ehd_reduced", *args], capture_output=True, text=True,
                          env=env, cwd=cwd, timeout=120)


@pytest.fixture(scope="module")
def fig3b_json():
    r = run_cli("design", "--case", "fig3b", "--json")
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_design_json_is_one_object_with_the_case_groups(fig3b_json):
    d = fig3b_json
    for key in ("case", "system", "beta", "phi0", "p0_bar", "gamma", "kappa", "x", "xi", "gap", "gap_target",
                "b_over_H", "regularisation", "pressure_drop"):
        assert key in d
    assert d["case"] == "fig3b" and d["system"] == "table1"
    assert d["beta"] == pytest.approx(0.0579, rel=1e-3)
    assert d["p0_bar"] == pytest.approx(3.52, rel=1e-3)
    assert d["phi0"] == pytest.approx(8.24e-6, rel=1e-3)


def test_design_json_arrays_share_the_grid_and_the_gap_meets_the_target(fig3b_json):
    d = fig3b_json
    assert len(d["x"]) == len(d["xi"]) == len(d["gap"]) == len(d["gap_target"]) == len(d["b_over_H"]) == 1001
    # against fig3b's target written out here (s = kappa x): gap = 2 - 0.95 tanh(s / 0.2)
    x = np.array(d["x"])
    target = 2 - 0.95 * np.tanh(0.2 * x / 0.2)
    np.testing.assert_allclose(d["gap_target"], target, rtol=1e-14)
    assert np.max(np.abs(np.array(d["gap"]) - target)) <= 1e-8
    assert 0 <= d["target_error"] <= 1e-8 and d["accepted"] == []


def test_design_grid_size_and_output_file(tmp_path):
    out = tmp_path / "sub" / "fig2a.json"
    r = run_cli("design", "--case", "fig2a", "--n", "101", "--json", "-o", str(out))
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert len(d["x"]) == 101 and d["gap_target"] is None
    assert json.loads(out.read_text()) == d
    assert [p.name for p in out.parent.iterdir()] == ["fig2a.json"]  # no temporary file left


def test_design_summary_names_values_and_regularisation():
    r = run_cli("design", "--case", "fig6a", "--layer-model", "winkler")  # the paper's design
    assert r.returncode == 0, r.stderr
    assert "beta = 0.181" in r.stdout
    assert "regularisation:" in r.stdout and "inverse C cap" in r.stdout
    assert "gap: min" in r.stdout and "xi: min" in r.stdout


def test_unknown_case_exits_2_naming_the_allowed_names():
    r = run_cli("design", "--case", "fig9z")
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("error: ")  # one line, no usage block
    assert "--case" in r.stderr
    for name in cases.NAMES:
        assert name in r.stderr
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize("args, param", [
    (("design", "--case", "fig2a", "--n", "3"), "--n"),
    (("design", "--case", "fig2a", "--system", "table9"), "--system"),
    (("solve", "--phi0", "abc", "--p0-bar", "1"), "--phi0"),
    (("solve", "--phi0", "-1e-5", "--p0-bar", "1"), "--phi0"),
    (("solve", "--xi", "__import__('os').getcwd()", "--phi0", "1e-5", "--p0-bar", "1"), "--xi"),
    # an empty path meant the current directory: figures were written into it
    (("figures", "--out", ""), "--out"),
    (("design", "--case", "fig2a", "-o", ""), "-o/--output"),
    (("bench", "--plot", ""), "--plot"),
])
def test_bad_arguments_exit_2_naming_the_parameter(args, param, tmp_path):
    r = run_cli(*args, cwd=tmp_path)  # in a scratch directory: a wrongly accepted "" writes there
    assert list(tmp_path.iterdir()) == []
    assert r.returncode == 2
    assert param in r.stderr
    assert "Traceback" not in r.stderr
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("error: "), r.stderr


def test_library_value_error_is_a_refusal_exit_2_in_one_line():
    # the library's input validation refuses before anything runs: 2 (cmdline); it was 1
    r = run_cli("solve", "--xi", "-1", "--phi0", "1e-5", "--p0-bar", "1")
    assert r.returncode == 2
    assert r.stderr.startswith("error: ") and "xi" in r.stderr and r.stderr.count("\n") == 1
    assert "Traceback" not in r.stderr


def test_solve_uniform_layer_matches_the_closed_form():
    # model docstring: (1 + a p)^4 = (1 + a p0)^4 + 48 a (1/kappa - x) for xi = 1, b = 0
    phi0, gamma, p0, kappa = 2.85e-6, 2e-4, 35.0, 0.2
    r = run_cli("solve", "--xi", "1", "--b", "0", "--phi0", str(phi0), "--p0-bar", str(p0), "--n", "201",
                "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    x, p = np.array(d["x"]), np.array(d["p"])
    a = phi0 / gamma
    exact = (((1 + a * p0) ** 4 + 48 * a * (1 / kappa - x)) ** 0.25 - 1) / a
    assert np.max(np.abs(p - exact)) <= 1e-8 * np.max(np.abs(exact))


def test_help_lists_every_command():
    r = run_cli("--help")
    assert r.returncode == 0
    for cmd in ("design", "solve", "figures", "bench"):
        assert cmd in r.stdout


def test_importing_the_cli_does_not_import_matplotlib():
    code = "import sys, ehd_reduced, ehd_reduced.cli; print('matplotlib' in sys.modules)"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "False"


def test_bench_hands_its_arguments_to_bench_main(monkeypatch):
    seen = []
    fake = types.ModuleType("ehd_reduced.bench")
    fake.main = lambda argv: seen.append(argv) or 0
    monkeypatch.setitem(sys.modules, "ehd_reduced.bench", fake)
    assert cli.main(["bench", "--json", "--quick"]) == 0
    assert seen == [["--json", "--quick"]]


def test_bench_exit_code_is_passed_on(monkeypatch):
    fake = types.ModuleType("ehd_reduced.bench")
    fake.main = lambda argv: 3
    monkeypatch.setitem(sys.modules, "ehd_reduced.bench", fake)
    assert cli.main(["bench"]) == 3


@pytest.mark.parametrize("text, expected", [
    ("1", lambda x: np.ones_like(x)),
    ("2 - 0.95*tanh(0.2*x/0.2)", lambda x: 2 - 0.95 * np.tanh(x)),
    ("-x**2 + 3/2", lambda x: -x**2 + 1.5),
    ("sqrt(exp(x)) * cos(pi*x) + arctanh(0.1*x) - sin(x)", lambda x: np.sqrt(np.exp(x)) * np.cos(np.pi * x)
     + np.arctanh(0.1 * x) - np.sin(x)),
    ("10*(0.5*(1 + cos(2*pi*x/10)))**10", cases.slip_fig2a),
])
def test_formula_evaluates_the_whitelisted_syntax(text, expected):
    x = np.linspace(-5, 5, 11)
    np.testing.assert_allclose(Formula(text)(x), expected(x), rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize("text", [
    "__import__('os')", "x.real", "np.sin(x)", "open('f')", "lambda: 1", "x if x else 1", "[x]", "x[0]",
    "y + 1", "sin(x, x)", "sin(x=1)", "x // 2", "x % 2", "x @ x", "x < 1", "'a'", "1j", "True", "", "   ",
    "x" * 600,
])
def test_formula_rejects_everything_else(text):
    with pytest.raises(ValueError):
        Formula(text)


def test_formula_deep_nesting_within_the_length_limit_is_fine():
    assert Formula("(" * 100 + "x" + ")" * 100)(np.array([2.0]))[0] == 2.0
    with pytest.raises(ValueError, match="cannot parse"):  # Python's parser caps nesting at 200
        Formula("(" * 240 + "x" + ")" * 240)
    assert Formula("-" * 490 + "x")(np.array([2.0]))[0] == 2.0


def test_formula_huge_power_overflows_instead_of_hanging():
    assert np.all(np.isinf(Formula("10**10**10")(np.zeros(3))))


# ------------------------------------------------------------ outputs that cannot be written
def _unwritable_dir(tmp_path):
    """A directory this process cannot write in (a read-only one, or /sys as root), or None."""
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    candidates = [ro, Path("/sys"), Path("/proc/sys")]
    for d in candidates:
        try:
            (d / ".probe").write_text("x")
        except OSError:
            return d
        else:
            (d / ".probe").unlink()
    return None


def _bad_outputs(tmp_path):
    regular = tmp_path / "a-file"
    regular.write_text("x")
    long_name = tmp_path / ("n" * 300)
    out = {"under a regular file": (regular / "x.json", f"{regular} is not a directory"),
           "name too long": (long_name / "x.json", "has 300 bytes; this file system allows at most"),
           "a directory": (tmp_path, "is a directory, not a file")}
    ro = _unwritable_dir(tmp_path)
    if ro is not None:
        out["permission denied"] = (ro / "x.json", f"no permission to write in {ro}")
    return out


@pytest.mark.parametrize("kind", ["under a regular file", "name too long", "a directory", "permission denied"])
@pytest.mark.parametrize("command", [("design", "--case", "fig3b", "-o"), ("solve", "--phi0", "1e-5", "--p0-bar", "1",
                                                                          "-o"),
                                     ("bench", "--quick", "--plot"),
                                     ("figures", "--only", "fig4b", "--out")])
def test_an_output_that_cannot_be_written_is_one_error_line_before_any_work(tmp_path, capsys, command, kind):
    bad = _bad_outputs(tmp_path)
    if kind not in bad:
        pytest.skip("no unwritable directory on this machine")
    path, why = bad[kind]
    if command[0] == "figures":
        if kind == "a directory":  # a directory is what --out wants; a regular file is not
            path, why = tmp_path / "a-file", "exists and is not a directory"
        elif kind != "name too long":
            path = path.parent if kind == "permission denied" else path.with_suffix("")
        if kind == "permission denied":
            path = path / "figs"
    import time
    t0 = time.perf_counter()
    rc = cli.main([*command, str(path)])
    err = capsys.readouterr().err
    assert rc == 2  # refused before anything ran (cmdline); it was 1
    assert err.count("\n") == 1 and err.startswith("error: ")
    assert str(path)[:200] in err and why in err, err
    assert time.perf_counter() - t0 < 2.0  # refused before the work (the benchmark takes a minute)


def test_no_traceback_from_a_bad_output_in_a_real_process(tmp_path):
    regular = tmp_path / "a-file"
    regular.write_text("x")
    r = run_cli("figures", "--out", str(regular / "figs"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr == f"error: --out {regular / 'figs'}: {regular} is not a directory\n"


def test_a_grid_above_the_memory_limit_is_refused_before_it_is_made(capsys, monkeypatch):
    # before: np.linspace of 1e10 points raised a MemoryError traceback (or ran the machine out of memory)
    # a request above the memory limit is refused before anything is allocated: 2 (cmdline); it was 1
    assert cli.main(["design", "--case", "fig3b", "--n", "10000000000"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: design --case fig3b on 10000000000 points needs about") and "EHD_REDUCED_MAX_MEMORY" in err
    monkeypatch.setenv("EHD_REDUCED_MAX_MEMORY", "1M")
    assert cli.main(["solve", "--phi0", "1e-5", "--p0-bar", "1"]) == 2
    assert "above the memory limit of 1.05 MB" in capsys.readouterr().err


def test_solve_json_has_no_constant_flags_and_a_real_error_estimate(capsys):
    for method in ("fd-newton", "ivp", "auto"):
        assert cli.main(["solve", "--phi0", "1e-5", "--p0-bar", "1", "--n", "101", "--method", method, "--json"]) == 0
        d = json.loads(capsys.readouterr().out)
        assert "success" not in d and "status" not in d
        assert isinstance(d["error_estimate"], float) and d["error_estimate"] > 0  # was null (NaN) for fd, ivp


def test_formula_module_is_the_one_the_cli_and_the_scenes_use():
    import geo.scene
    assert geo.scene.Formula is Formula and cli.Formula is Formula
    assert FUNCTIONS == ("sin", "cos", "tan", "sinh", "cosh", "tanh", "exp", "log", "sqrt", "arctanh", "arctan",
                         "abs")
    assert "arctanh arctan abs" in cli.build_parser()._subparsers._group_actions[0].choices["solve"].description
