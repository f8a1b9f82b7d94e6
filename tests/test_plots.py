"""Figures (ehd_reduced.plots): PNGs exist, are non-trivial images, and are written atomically."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("matplotlib")

import numpy as np  # noqa: E402
from matplotlib.image import imread  # noqa: E402

from ehd_reduced import plots  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def check_png(path: Path):
    assert path.is_file()
    assert path.stat().st_size > 10_000
    img = imread(path)
    assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 300
    assert float(np.std(img[..., :3])) > 0.01


def test_case_figure_png(tmp_path):
    path = plots.save(plots.case_figure("fig3b"), tmp_path / "fig3b.png")
    check_png(path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig3b.png"]  # no temporary file left


def test_case_figure_has_a_slip_panel_only_where_the_paper_does():
    n_axes = {name: len(plots.case_figure(name).axes) for name in ("fig2a", "fig2b", "fig6b")}
    # panels + colourbars: (a) and fig. 6 have 4 panels, (b) of figs 2-5 have 3; 2 colourbars each
    assert n_axes == {"fig2a": 6, "fig2b": 5, "fig6b": 6}


def test_fig9_via_make_all(tmp_path):
    paths = plots.make_all(tmp_path, names=("fig9",))
    assert paths == [tmp_path / "fig9.png"]
    check_png(paths[0])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig9.png"]


def test_make_all_rejects_unknown_names(tmp_path):
    with pytest.raises(ValueError, match="fig10"):
        plots.make_all(tmp_path, names=("fig10",))


def test_figures_command_writes_and_reports(tmp_path):
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    out = tmp_path / "figs"
    r = subprocess.run([sys.executable, "-m", "ehd_reduced", "figures", "--out", str(out), "--only", "fig4b",
                        "fig8"], capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0, r.stderr
    for name in ("fig4b", "fig8"):
        assert str(out / f"{name}.png") in r.stdout
        check_png(out / f"{name}.png")
    assert "total" in r.stdout
