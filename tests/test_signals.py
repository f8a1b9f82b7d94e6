"""Signals under the command-line entry point (geo.parallel.main): a run stops within seconds of
SIGTERM or SIGINT wherever it is, even inside a long library call that holds off Python's
signal handlers (gmsh meshing), says why, exits 128 + N, and leaves no build directory or lock."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.dolfinx
pytest.importorskip("mpi4py")

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}

# an entry point whose run holds an output directory and then sits in one long gmsh call
# (a fine 3D mesh of a box: minutes of C++, no Python bytecode in between)
_STUCK = """
import sys
from geo.parallel import main
from ehd_reduced._io import OutputDir

def run():
    import gmsh
    with OutputDir(sys.argv[1], tool="test") as od:
        (od.tmp / "partial.txt").write_text("half")
        gmsh.initialize(interruptible=False)
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.occ.addBox(0, 0, 0, 1, 1, 1)
        gmsh.model.occ.synchronize()
        gmsh.option.setNumber("Mesh.MeshSizeMax", 0.01)
        print("meshing", flush=True)
        gmsh.model.mesh.generate(3)
        od.commit()
    return 0

sys.exit(main(run, prog="stuck"))
"""

_PYTHON = """
import sys, time
from geo.parallel import main
from ehd_reduced._io import OutputDir

def run():
    with OutputDir(sys.argv[1], tool="test") as od:
        (od.tmp / "partial.txt").write_text("half")
        print("meshing", flush=True)
        while True:
            sum(range(10000))
    return 0

sys.exit(main(run, prog="busy"))
"""


def _start(code, target):
    p = subprocess.Popen([sys.executable, "-c", code, str(target)], cwd=ROOT, env=ENV, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "meshing"
    time.sleep(0.5)  # inside the call
    return p


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_inside_a_long_library_call_stops_the_run_within_seconds(tmp_path, sig):
    """Before: the run went on until gmsh returned (612 s in an ehd3d design's CAD export)."""
    from geo.parallel import GRACE_S
    p = _start(_STUCK, tmp_path / "out")
    t0 = time.monotonic()
    p.send_signal(sig)
    try:
        _, err = p.communicate(timeout=GRACE_S + 20)
    except subprocess.TimeoutExpired:
        p.kill()
        p.communicate()
        pytest.fail(f"the run went on for more than {GRACE_S + 20:g} s after {sig.name}")
    waited = time.monotonic() - t0
    assert p.returncode == 128 + sig, err
    assert waited < GRACE_S + 10
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and f"stopped by {sig.name}" in lines[0] and "nothing of this run was kept" in lines[0]
    assert "a library call" in lines[0]
    assert sorted(q.name for q in tmp_path.iterdir()) == []  # no build directory, no lock file


@pytest.mark.parametrize("sig, name", [(signal.SIGTERM, "SIGTERM"), (signal.SIGINT, "SIGINT (Ctrl-C)")])
def test_a_signal_in_python_unwinds_and_says_why(tmp_path, sig, name):
    """Before: SIGINT read "ehd3d design: ; nothing of this run was kept" (no reason)."""
    p = _start(_PYTHON, tmp_path / "out")
    p.send_signal(sig)
    _, err = p.communicate(timeout=30)
    assert p.returncode == 128 + sig, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert lines == [f"busy: stopped by {name}; nothing of this run was kept (its build directory was removed; "
                     f"an earlier output is as it was)"]
    assert sorted(q.name for q in tmp_path.iterdir()) == []


# geo cad with its export stuck in gmsh (a fine mesh of a box in place of the layer's export)
_CAD = """
import sys
import geo.cad
from geo import cli

def slow_export(*args, **kwargs):
    import gmsh
    with geo.cad._Gmsh() as g:
        g.model.occ.addBox(0, 0, 0, 1, 1, 1)
        g.model.occ.synchronize()
        g.option.setNumber("Mesh.MeshSizeMax", 0.01)
        print("meshing", flush=True)
        g.model.mesh.generate(3)
    raise SystemExit("the export should not have finished")

geo.cad.export_layer = slow_export
sys.exit(cli.main(["cad", sys.argv[1], "--out", sys.argv[2]]))
"""


def test_sigterm_during_geo_cads_export_ends_it_and_leaves_the_previous_output(tmp_path):
    """Before: ehd3d design's CAD export ignored SIGTERM for as long as gmsh ran (612 s), and an
    interrupted geo cad left .ehd-new-* (with partial files) and .ehd-lock-* beside the target."""
    from ehd_reduced._io import OutputDir
    from geo.parallel import GRACE_S
    out = tmp_path / "cad"
    with OutputDir(out, tool="geo cad") as od:  # an earlier output
        (od.tmp / "layer.stl").write_text("old")
        od.commit()
    p = subprocess.Popen([sys.executable, "-c", _CAD, str(ROOT / "scenes/fig3b-table1-wL.toml"), str(out)],
                         cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "meshing"
    time.sleep(0.5)
    assert any(q.name.startswith(".ehd-new-") for q in tmp_path.iterdir())
    p.send_signal(signal.SIGTERM)
    try:
        _, err = p.communicate(timeout=GRACE_S + 20)
    except subprocess.TimeoutExpired:
        p.kill()
        p.communicate()
        pytest.fail("geo cad went on after SIGTERM")
    assert p.returncode == 143 and "geo cad: stopped by SIGTERM" in err, err
    assert sorted(q.name for q in tmp_path.iterdir()) == ["cad"]
    assert (out / "layer.stl").read_text() == "old"
