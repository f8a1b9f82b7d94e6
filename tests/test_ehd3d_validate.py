"""The validation's grid-convergence analysis on manufactured level sequences
(numpy only: runs on the host too)."""
import json
from pathlib import Path

import numpy as np
import pytest

from ehd3d.validate import analyse, gci


def _levels(exact, c, p, hs):
    return [exact + c * h**p for h in hs]


@pytest.mark.parametrize("p", [1.0, 2.0, 3.0])
def test_gci_recovers_order_and_extrapolates_exactly(p):
    x = np.linspace(-5, 5, 21)
    exact = 2 - 0.95 * np.tanh(x)
    c = 0.3 * np.cos(x) + 0.5
    phis = _levels(exact, c, p, [0.4, 0.2, 0.1])
    g = gci(phis)
    assert g["p"] == pytest.approx(p, abs=1e-12)
    assert not g["formal"]
    np.testing.assert_allclose(g["ext"], exact, atol=1e-12)
    # GCI_fine = 1.25 |e21| / (2^p - 1) / |phi1| bounds the true fine-level error
    err = np.abs(phis[-1] - exact) / np.abs(phis[-1])
    assert np.all(g["gci_rel"] >= err * (1 - 1e-12))
    np.testing.assert_allclose(g["gci_rel"], 1.25 * err, rtol=1e-9)


def test_gci_falls_back_to_the_formal_order_when_convergence_is_oscillatory():
    x = np.linspace(0, 1, 5)
    phis = [1 + 0.1 + 0 * x, 1 - 0.05 + 0 * x, 1 + 0.1 + 0 * x]  # ratio of differences 1: p = 0
    g = gci(phis)
    assert g["formal"] and g["p_used"] == 2.0


def _write_run(d, x, g3, gr, converged=True):
    d.mkdir(parents=True)
    rows = ["x,gap_3d,gap_reduced"] + [f"{a:.15g},{b:.15g},{c:.15g}" for a, b, c in zip(x, g3, gr)]
    (d / "gap_midplane.csv").write_text("\n".join(rows) + "\n")
    info = dict(converged=converged, wall_time_s=1.0, dofs=dict(fluid=1, solid=1),
                coupling=dict(iterations=8), peak_rss_mb=dict(sum=10.0), times_s=dict(reduced_solve_s=1e-3))
    (d / "run.json").write_text(json.dumps(info))
    return info


def test_analyse_on_nested_levels(tmp_path):
    exact = lambda x: 2 - 0.95 * np.tanh(x)
    reduced = lambda x: exact(x) + 0.01 * np.exp(-x**2)  # a model difference of 0.01 at x = 0
    runs = {}
    for k, (lv, n, h) in enumerate((("coarse", 11, 0.4), ("medium", 21, 0.2), ("fine", 41, 0.1))):
        x = np.linspace(-5, 5, n)
        g3 = exact(x) + 0.5 * h**2 * np.cos(x)
        d = tmp_path / lv
        runs[lv] = (d, _write_run(d, x, g3, reduced(x)))
    res = analyse("case", runs, ["coarse", "medium", "fine"])
    assert res["p"] == pytest.approx(2.0, abs=1e-9)
    assert res["diff_max"] == pytest.approx(0.01, rel=1e-9)
    assert res["x_of_diff_max"] == pytest.approx(0.0)
    assert res["level_errors"]["fine"] == pytest.approx(0.5 * 0.01, rel=1e-9)
    assert res["gci_max"] > 0


# -- the command's arguments are checked before any run starts (numpy only, no run is made)
@pytest.mark.parametrize("argv, needle", [
    (["--levels", "junk", "coarse"], "invalid choice: 'junk'"),
    (["--ranks", "0"], "must lie in [1, 256]"),
    (["--ranks", "two"], "whole number"),
])
def test_bad_arguments_are_usage_errors(tmp_path, capsys, argv, needle):
    from ehd3d.validate import main
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--out", str(tmp_path / "v")])
    assert exc.value.code == 2
    assert needle in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("argv, needle", [
    (["--scenes", "nosuch"], "no scene 'nosuch'"),
    (["--levels", "fine", "coarse"], "from coarse to fine"),
    (["--levels", "coarse", "coarse"], "at most once"),
])
def test_bad_scenes_and_levels_stop_before_any_run(tmp_path, capsys, argv, needle):
    from ehd3d.validate import main
    assert main([*argv, "--out", str(tmp_path / "v")]) == 2
    assert needle in capsys.readouterr().err
    assert not list(tmp_path.iterdir())



def _fake_runs(monkeypatch, fail=()):
    """ehd3d.validate._run replaced by manufactured runs (gap = 2 - tanh(x) + c h^2): no solver."""
    import ehd3d.validate as v
    hs = {"coarse": 0.4, "medium": 0.2, "fine": 0.1}

    def fake(scene, level, out, ranks, extra=(), reuse=False):
        out.mkdir(parents=True)
        ok = f"{scene.stem}-{level}" not in fail
        x = np.linspace(-5, 5, 11)
        g = 2 - np.tanh(x) + 0.1 * hs[level] ** 2
        if ok:
            rows = "\n".join(f"{a},{b},{2 - np.tanh(a)}" for a, b in zip(x, g))
            (out / "gap_midplane.csv").write_text("x,gap_3d,gap_reduced\n" + rows + "\n")
        info = dict(converged=ok, error=None if ok else "manufactured failure", wall_time_s=1.0,
                    dofs=dict(fluid=1, solid=1), coupling=dict(iterations=3), peak_rss_mb=dict(sum=1.0),
                    times_s=dict(reduced_solve_s=1e-3))
        (out / "run.json").write_text(json.dumps(info))
        return info

    monkeypatch.setattr(v, "_run", fake)


@pytest.mark.dolfinx  # the plots need matplotlib, which the host's test venv does not hold
def test_a_validation_with_a_failed_run_leaves_the_previous_report_and_keeps_its_own_aside(tmp_path, monkeypatch):
    pytest.importorskip("matplotlib")
    from ehd3d.validate import main
    out = tmp_path / "validation"
    args = ["--scenes", "fig3b-table1-2d", "--levels", "coarse", "medium", "fine", "--no-stability", "--out", str(out)]
    _fake_runs(monkeypatch)
    assert main(args) == 0
    report = (out / "report.md").read_text()
    assert "| fig3b-table1-2d | 2.00 |" in report  # the manufactured order
    _fake_runs(monkeypatch, fail={"fig3b-table1-2d-fine"})
    assert main(args) == 1
    assert (out / "report.md").read_text() == report
    failed = tmp_path / "validation.failed"
    assert "manufactured failure" in (failed / "runs" / "fig3b-table1-2d-fine" / "run.json").read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["validation", "validation.failed"]


# -- the one launcher of `ehd3d validate` and `ehd3d bench` (subprocess replaced: no solver)
def _fake_subprocess(monkeypatch, write=True, rc=0, stderr=""):
    import subprocess

    import ehd3d.validate as v
    calls = []

    def fake(cmd, cwd=None, text=None, capture_output=None):
        calls.append(cmd)
        out = Path(cmd[cmd.index("--out") + 1])
        if write:
            out.mkdir(parents=True, exist_ok=True)
            x = np.linspace(-5, 5, 5)
            (out / "gap_midplane.csv").write_text("x,gap_3d,gap_reduced\n" + "\n".join(f"{a},{2 - np.tanh(a)},{2 - np.tanh(a)}" for a in x) + "\n")
            info = dict(converged=rc == 0, wall_time_s=1.0, dofs=dict(fluid=3, solid=4), coupling=dict(iterations=5),
                        peak_rss_mb=dict(sum=10.0, max_rank=6.0), fluid_model="lubrication", layer_solver="direct",
                        times_s=dict(mesh_s=0.1, setup_s=0.2, coupling_s=0.3, reduced_solve_s=1e-3),
                        fluid_stats={}, layer_stats={}, gap_difference=dict(max=0.01))
            (out / "run.json").write_text(json.dumps(info))
        return subprocess.CompletedProcess(cmd, rc, "", stderr)

    monkeypatch.setattr(v.subprocess, "run", fake)
    return calls


def test_launch_builds_the_command_and_reads_run_json(tmp_path, monkeypatch):
    from ehd3d.validate import launch
    calls = _fake_subprocess(monkeypatch)
    info = launch(Path("scenes/a.toml"), "medium", tmp_path / "r", 2, ["--fluid-model", "lubrication"], tag="t")
    cmd = calls[0]
    assert cmd[:3] == ["mpirun", "-n", "2"] and cmd[4:7] == ["-m", "ehd3d", "run"]
    assert cmd[cmd.index("--level") + 1] == "medium" and "--no-fields" in cmd and "--no-png" in cmd
    assert cmd[-2:] == ["--fluid-model", "lubrication"]
    assert info["converged"] and info["returncode"] == 0 and info["fluid_model"] == "lubrication"
    assert info["subprocess_wall_s"] >= 0 and "stderr_tail" not in info
    # reuse: a converged run.json is returned without a launch
    again = launch(Path("scenes/a.toml"), "medium", tmp_path / "r", 2, reuse=True)
    assert again["reused"] and again["returncode"] is None and len(calls) == 1
    # fields kept on request
    launch(Path("scenes/a.toml"), "fine", tmp_path / "s", 1, fields=True)
    assert "--no-fields" not in calls[-1]


def test_launch_without_run_json_says_why(tmp_path, monkeypatch):
    from ehd3d.validate import launch
    _fake_subprocess(monkeypatch, write=False, rc=2, stderr="noise\nerror: scene x: [mesh] nz must be >= 1\n")
    info = launch(Path("scenes/a.toml"), "coarse", tmp_path / "r", 2)
    assert not info["converged"] and info["returncode"] == 2
    assert info["error"] == "no run.json (exit 2): error: scene x: [mesh] nz must be >= 1"
    assert "noise" in info["stderr_tail"]


def test_bench_runs_through_the_launcher(tmp_path, monkeypatch):
    from ehd3d.bench import run_levels
    calls = _fake_subprocess(monkeypatch)
    rows = run_levels(Path("scenes/a.toml"), ["coarse", "medium"], 2, tmp_path, ("direct", "iterative"),
                      ["--fluid-model", "lubrication"])
    assert len(rows) == 4 and not any(r["failed"] for r in rows)
    assert [c[c.index("--layer-solver") + 1] for c in calls] == ["direct", "iterative"] * 2
    assert all(c[c.index("--fluid-model") + 1] == "lubrication" for c in calls)
    assert rows[0]["gap_vs_finest"] == 0.0 and rows[0]["peak_mb"] == 10.0
    _fake_subprocess(monkeypatch, write=False, rc=1)
    bad = run_levels(Path("scenes/a.toml"), ["coarse"], 2, tmp_path / "b")
    assert bad[0]["failed"] and "no run.json" in bad[0]["error"]


def test_the_report_says_how_each_level_was_built():
    """validate.level_builds reads the scene (no mesh is built) and levels_table writes one row
    per level: counts, x grading, the z map with its wall cell and edge zone, models, memory."""
    from ehd3d.validate import level_builds, levels_table
    ROOT = Path(__file__).resolve().parent.parent  # the checkout's scenes (the host run imports an installed ehd3d)
    levels = ["coarse", "medium", "fine"]
    build = level_builds(ROOT / "scenes" / "fig3b-table2-wL.toml", levels)
    assert [build[lv]["counts"]["nz"] for lv in levels] == [6, 12, 24]
    z = [build[lv]["z"] for lv in levels]
    assert z[0]["map"] == "two-scale edge map" and z[0]["zone_mm"] == pytest.approx(2.9514, rel=1e-4)
    assert z[0]["wall_mm"] > z[1]["wall_mm"] > z[2]["wall_mm"] and z[2]["cells_in_zone"] > z[0]["cells_in_zone"]
    runs = {lv: dict(converged=True, wall_s=1.0, dofs=dict(fluid=1, solid=2), peak_mb=3.0,
                     fluid_model="navier-stokes", layer_solver="direct") for lv in levels}
    text = "\n".join(levels_table([dict(scene="fig3b-table2-wL", levels=runs, build=build)]))
    assert "## How each level was built" in text
    assert "| fig3b-table2-wL | coarse | 20 / 1 / 1 / 6 | 3, " in text
    assert "| fig3b-table2-wL | fine | 80 / 4 / 4 / 24 |" in text and "| navier-stokes | direct | 1 + 2 | 3 | 1.0 |" in text
    two_d = level_builds(ROOT / "scenes" / "fig3b-table1-2d.toml", ["coarse"])
    assert "z" not in two_d["coarse"]
    assert level_builds(ROOT / "scenes" / "no-such.toml", ["coarse"]) == {}


def test_layer_models_table_and_goal():
    """The layer-model table: both models' relative errors from the scene summaries and the
    variants' run.json, and issue 11's goal (extended <= 1 %, or <= Winkler / 3 above 3 %)."""
    from ehd3d.validate import layer_goal, layer_models_table
    assert layer_goal(0.02, 0.0099) and not layer_goal(0.02, 0.011)
    assert layer_goal(0.09, 0.029) and not layer_goal(0.09, 0.031) and not layer_goal(0.029, 0.0101)
    res = [dict(scene="s1", gap_ext=[1.0, 4.0], diff_max=0.2, diff_max_extended=0.02, x_of_diff_max_extended=-5.0,
                extended_time_s=0.012),
           dict(scene="s3", gap_ext=[1.0, 4.0], diff_max=0.16, diff_max_extended=0.12, x_of_diff_max_extended=-5.0,
                extended_time_s=0.5, diff_max_span=0.01, x_of_diff_max_span=0.5, span_time_s=0.9, diff_max_3d=0.02,
                x_of_diff_max_3d=-1.0, layer_3d_time_s=3.0)]
    sens = [("s2", "medium", "layer ends free", dict(gap_difference=dict(max=6.0), gap_difference_extended=dict(max=0.04),
                                                      gap_max_3d=8.0, extended_model=dict(solve_time_s=0.02))),
            ("s4", "medium", "layer sides clamped", dict(gap_difference=dict(max=0.8), gap_difference_extended=dict(max=0.2),
                                                          gap_difference_span=dict(max=0.3), span_time_s=0.1,
                                                          gap_difference_3d=dict(max=0.1), layer_3d_time_s=2.5,
                                                          gap_max_3d=8.0, extended_model=dict(solve_time_s=0.02)))]
    text = "\n".join(layer_models_table(res, sens))
    assert "| s1 | 5.00 % | 0.50 % (-5.00) | yes | – | – | – | – | 12, –, – |" in text
    assert "| s3 | 4.00 % | 3.00 % (-5.00) | no | 0.25 % (0.50) | yes | 0.50 % (-1.00) | yes | 500, 900, 3000 |" in text
    assert "| s2, layer ends free (medium) | 75.00 % | 0.50 % | yes | – | – | – | – | 20, –, – |" in text
    assert "| s4, layer sides clamped (medium) | 10.00 % | 2.50 % | yes | 3.75 % | no | 1.25 % | yes | 20, 100, 2500 |" in text


def test_reuse_keeps_only_runs_of_the_scene_file_as_it_reads_now(tmp_path):
    """--reuse takes an earlier run only if its recorded scene (with its recorded overrides
    applied, where the file was read from and the output switches aside) is the scene file as
    it reads now, at the same level: a scene whose mesh counts changed is run again."""
    import shutil

    from ehd3d.validate import _reuse_from
    root = Path(__file__).resolve().parents[1]
    scene = root / "scenes" / "fig3b-table1-wL.toml"
    for rel, level in (("fig3b-table1-wL-fine", "fine"),
                       ("stability-thin-floor-2-pc-fig3b-table1-wL-medium", "medium")):  # --thin-floor 0.02
        dest = tmp_path / "new" / rel
        assert _reuse_from(root / "validation", Path("runs") / rel, dest, scene, level)
        assert (dest / "run.json").is_file()
    assert not _reuse_from(root / "validation", Path("runs") / "fig3b-table1-wL-fine", tmp_path / "x", scene, "medium")
    changed = tmp_path / "scenes" / "fig3b-table1-wL.toml"
    changed.parent.mkdir()
    text = scene.read_text()
    assert "\nnz = 6" in text
    changed.write_text(text.replace("\nnz = 6", "\nnz = 12", 1))
    old = tmp_path / "old" / "runs" / "fig3b-table1-wL-fine"
    shutil.copytree(root / "validation" / "runs" / "fig3b-table1-wL-fine", old)
    assert not _reuse_from(tmp_path / "old", Path("runs") / "fig3b-table1-wL-fine", tmp_path / "y", changed, "fine")
    assert not (tmp_path / "y").exists()


@pytest.mark.dolfinx
def test_replot_adds_every_reduced_model_to_the_error_against_time_table(tmp_path, capsys):
    """validate --replot on a copy of the committed validation: the report's error-against-run-time
    table has every appendix scene with its levels and each reduced model (Winkler, the extended
    layer's averaged and span films, the 3D layer) and auto's pick, read from summary.json; a
    directory without a validation is refused."""
    pytest.importorskip("matplotlib")
    import shutil

    from ehd3d.validate import main
    from ehd_reduced import layer_models  # noqa: F401  (the rule the auto column reads)
    root = Path(__file__).resolve().parents[1]
    out = tmp_path / "v"
    shutil.copytree(root / "validation", out, ignore=shutil.ignore_patterns("design"))
    summary = json.loads((out / "summary.json").read_text())
    assert main(["--replot", "--out", str(out)]) == 0
    text = (out / "report.md").read_text()
    table = text.split("## Error against run time")[1].split("\n## ")[0]
    rows = {ln.split(" | ")[0].strip("| "): ln for ln in table.splitlines() if ln.startswith("| fig")}
    assert len(rows) == 12
    for r in summary["results"]:
        scale = max(abs(g) for g in r["gap_ext"])
        cells = [c.strip() for c in rows[r["scene"]].strip("|").split("|")]
        assert cells[4] == f"{100 * r['diff_max'] / scale:.2g} % in {1e3 * r['reduced_time_s']:.3g} ms"
        if "diff_max_3d" in r:
            assert cells[7] == f"{100 * r['diff_max_3d'] / scale:.2g} % in {1e3 * r['layer_3d_time_s']:.3g} ms"
        assert cells[8].split(",")[0] in ("winkler", "plane-strain", "product", "product-span", "layer-3d")
    assert (out / "work_precision.png").stat().st_size > 50_000
    empty = tmp_path / "none"
    empty.mkdir()
    assert main(["--replot", "--out", str(empty)]) == 2
    assert "--replot needs an earlier validation there" in capsys.readouterr().err
