"""The command-line tools under faults: bad inputs stop before anything is
written, a failed rerun keeps the previous result, a rerun replaces it whole,
concurrent runs into one directory are refused, user directories are never
replaced, and an error on one MPI rank ends every rank within seconds."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.dolfinx
pytest.importorskip("dolfinx")

ROOT = Path(__file__).resolve().parents[1]
SCENE_2D = ROOT / "scenes" / "fig3b-table1-2d.toml"
SCENE_2D_B = ROOT / "scenes" / "fig6a-table1-2d.toml"
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


def _ehd3d(*args, timeout=300, cwd=ROOT, mpi=0):
    cmd = [sys.executable, "-m", "ehd3d", *map(str, args)]
    if mpi:
        cmd = ["mpirun", "-n", str(mpi), *cmd]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, timeout=timeout, env=ENV)


def _snapshot(d):
    return {p.relative_to(d).as_posix(): p.read_bytes() for p in sorted(Path(d).rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def previous(tmp_path_factory):
    """A complete earlier result (2D coarse, pictures, no fields) and its bytes."""
    out = tmp_path_factory.mktemp("prev") / "result"
    r = _ehd3d("run", SCENE_2D, "--level", "coarse", "--out", out, "--no-fields")
    assert r.returncode == 0, r.stderr
    return out, _snapshot(out)


def _fresh_copy(previous, tmp_path):
    import shutil
    out = tmp_path / "result"
    shutil.copytree(previous[0], out)
    return out


def test_a_failing_rerun_leaves_the_previous_result_as_it_was(previous, tmp_path):
    out = _fresh_copy(previous, tmp_path)
    short = tmp_path / "short.toml"
    short.write_text(SCENE_2D.read_text().replace("max_iterations = 30", "max_iterations = 2"))
    r = _ehd3d("run", short, "--level", "coarse", "--out", out)
    assert r.returncode == 1
    assert "did not reach 1e-08 in 2 iterations" in r.stdout and "left as it was" in r.stdout
    assert _snapshot(out) == previous[1]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result", "short.toml"]


def test_a_rerun_of_another_scene_replaces_the_whole_result(previous, tmp_path):
    out = _fresh_copy(previous, tmp_path)
    r = _ehd3d("run", SCENE_2D_B, "--level", "coarse", "--out", out, "--no-fields", "--no-png")
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.iterdir()) == [".ehd-output", "gap_midplane.csv", "run.json"]
    assert json.loads((out / "run.json").read_text())["scene"]["case"]["name"] == "fig6a"


@pytest.mark.parametrize("args, needle", [
    (["--level", "junk"], "invalid choice: 'junk'"),
    (["--flow-factor", "inf"], "--flow-factor must lie in (0, 1e+06]"),
    (["--flow-factor", "-1"], "--flow-factor must lie in (0, 1e+06]"),
    (["--nu", "0.7"], "--nu must lie in [0, 0.5]"),
    (["--thin-floor", "nan"], "--thin-floor must lie in (0, 1)"),
    (["--layer-sides", "free"], "--layer-sides applies to 3D scenes only"),
    (["--memory-limit", "0.05"], "needs about 0.2 GB to solve on 1 rank(s), above the limit of 0.05 GB"),
])
def test_bad_options_stop_before_anything_is_written(previous, tmp_path, capsys, args, needle):
    from ehd3d.cli import main
    out = _fresh_copy(previous, tmp_path)
    try:
        code = main(["run", str(SCENE_2D), "--out", str(out), *args])
    except SystemExit as exc:  # argparse
        code = exc.code
    assert code == 2
    assert needle in capsys.readouterr().err
    assert _snapshot(out) == previous[1]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result"]


def test_outputs_that_cannot_be_used_are_one_line_errors(tmp_path, capsys, monkeypatch):
    from ehd3d.cli import main
    (tmp_path / "f").write_text("x")
    (tmp_path / "mine.txt").write_text("user's")
    monkeypatch.chdir(tmp_path)
    for out, needle in ((".", "not empty and was not made by this project"), ("f", "exists and is not a directory"),
                        ("f/sub", "is not a directory"), ("x" * 300, "allows at most 255")):
        assert main(["run", str(SCENE_2D), "--out", out]) == 2
        err = capsys.readouterr().err
        assert needle in err and len(err.strip().splitlines()) == 1, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f", "mine.txt"]
    assert (tmp_path / "mine.txt").read_text() == "user's"


@pytest.fixture
def small_disk(tmp_path, request):
    """A small tmpfs, 1 MB unless the test's parameter says (root in the environment's own mount
    namespace; skipped where it cannot mount)."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    size = getattr(request, "param", "1m")
    if subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mnt)],
                      capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    yield mnt
    subprocess.run(["umount", str(mnt)], check=True)


@pytest.mark.parametrize("small_disk", ["64k"], indirect=True)
def test_a_disk_too_small_for_the_fields_is_refused_before_the_solve(small_disk):
    """Before: ADIOS2's writer met the full disk and ended the process in C++ (std::terminate,
    exit 134, no message). Now: one line naming the output, the need and the free space, exit 1,
    before the coupled solve; nothing left on the disk."""
    out = small_disk / "run"
    r = _ehd3d("run", SCENE_2D, "--level", "coarse", "--out", out)
    assert r.returncode == 1, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {out}: not enough free space for this run's outputs")
    assert "MB free" in lines[0] and "--no-fields" in lines[0]
    assert "coupling" not in r.stdout  # refused before the solve
    assert list(small_disk.iterdir()) == []


def test_a_disk_that_fills_while_writing_is_one_line_and_keeps_the_previous_output(small_disk, previous,
                                                                                     monkeypatch, capsys):
    """Before (--no-fields): a PIL traceback. A full disk met while writing (the space check
    disabled here, so that the disk fills): one line naming the file as the output would be named
    and the reason, exit 1; the previous output byte for byte; no build directory or lock."""
    import shutil

    import ehd3d.run
    from ehd3d.cli import main
    out = small_disk / "result"
    shutil.copytree(previous[0], out)
    (small_disk / "ballast").write_bytes(b"x" * (1024 * 1024 - sum(len(b) for b in previous[1].values()) - 120_000))
    monkeypatch.setattr(ehd3d.run, "_check_space", lambda *a: None, raising=False)
    assert main(["run", str(SCENE_2D), "--level", "coarse", "--out", str(out), "--no-fields"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "No space left on device" in err[0] and f"{out}" in err[0], err
    assert ".ehd-new-" not in err[0] and f"{out} is as it was" in err[0]
    assert _snapshot(out) == previous[1]
    assert sorted(q.name for q in small_disk.iterdir()) == ["ballast", "result"]


def test_an_infeasible_target_in_a_scene_stops_before_meshing(tmp_path, capsys):
    from ehd3d.cli import main
    scene = tmp_path / "flat.toml"
    scene.write_text(SCENE_2D.read_text().replace('system = "table1"', 'system = "table1"\ntarget = "0.5"'))
    assert main(["run", str(scene), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "flat.toml" in err and "target" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["flat.toml"]


def test_a_second_run_into_the_same_directory_is_refused_while_the_first_runs(tmp_path):
    out = tmp_path / "out"
    first = subprocess.Popen([sys.executable, "-m", "ehd3d", "run", str(SCENE_2D), "--level", "coarse",
                              "--out", str(out), "--no-fields", "--no-png"], cwd=ROOT, env=ENV,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 120
        while not list(tmp_path.glob(".ehd-new-*")):  # the first run has its lock and build directory
            assert first.poll() is None and time.time() < deadline, first.communicate()
            time.sleep(0.02)
        first.send_signal(signal.SIGSTOP)  # hold the first run inside its output transaction
        try:
            second = _ehd3d("run", SCENE_2D_B, "--level", "coarse", "--out", out, "--no-fields", "--no-png")
        finally:
            first.send_signal(signal.SIGCONT)
        assert second.returncode == 2 and "another run is writing this directory" in second.stderr
    finally:
        stdout, stderr = first.communicate(timeout=300)
    assert first.returncode == 0, stderr
    info = json.loads((out / "run.json").read_text())
    assert info["scene"]["case"]["name"] == "fig3b"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_an_error_on_one_rank_ends_every_rank_within_seconds(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text("import sys\nfrom mpi4py import MPI\nfrom geo.parallel import main\n"
                     "def fn():\n    if MPI.COMM_WORLD.rank == 1:\n        raise KeyError('on rank 1 only')\n"
                     "    MPI.COMM_WORLD.barrier()\n"
                     "sys.exit(main(fn, prog='probe'))\n")
    t0 = time.perf_counter()
    r = subprocess.run(["mpirun", "-n", "2", sys.executable, str(probe)], capture_output=True, text=True,
                       timeout=120, env=ENV)
    assert r.returncode != 0
    assert time.perf_counter() - t0 < 60
    assert "probe: error on rank 1 of 2: KeyError" in r.stderr


def test_a_bad_output_on_two_ranks_is_one_message_and_exit_2(tmp_path):
    (tmp_path / "f").write_text("x")
    r = _ehd3d("run", SCENE_2D, "--out", tmp_path / "f", mpi=2, timeout=120)
    assert r.returncode == 2
    assert r.stderr.count("exists and is not a directory") == 1


# -- geo mesh
def test_geo_mesh_refuses_a_user_directory_and_a_huge_mesh(tmp_path, capsys, monkeypatch):
    from geo.cli import main
    (tmp_path / "mine.txt").write_text("user's")
    monkeypatch.chdir(tmp_path)
    assert main(["mesh", str(SCENE_2D), "--out", "."]) == 2
    assert "not empty and was not made by this project" in capsys.readouterr().err
    huge = tmp_path / "huge.toml"
    huge.write_text(SCENE_2D.read_text().replace("nx = 40", "nx = 100000000"))
    t0 = time.perf_counter()
    assert main(["mesh", str(huge), "--out", "m"]) == 2
    err = capsys.readouterr().err
    assert "huge.toml: [mesh] level coarse" in err and "needs about" in err and "EHD_MEMORY_LIMIT_GB" in err
    assert time.perf_counter() - t0 < 10
    assert sorted(p.name for p in tmp_path.iterdir()) == ["huge.toml", "mine.txt"]


def test_geo_mesh_takes_a_long_legal_name_and_replaces_its_own_output(tmp_path):
    out = tmp_path / ("m" * 248)
    for _ in range(2):
        r = subprocess.run([sys.executable, "-m", "geo", "mesh", str(SCENE_2D), "--level", "coarse", "--no-png",
                            "--out", str(out)], capture_output=True, text=True, cwd=ROOT, timeout=300, env=ENV)
        assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.iterdir()) == [".ehd-output", "mesh.h5", "mesh.json", "mesh.msh", "mesh.xdmf"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]


def test_sigterm_leaves_the_previous_result_and_no_temporary(previous, tmp_path):
    out = _fresh_copy(previous, tmp_path)
    p = subprocess.Popen([sys.executable, "-m", "ehd3d", "run", str(SCENE_2D), "--level", "fine", "--out", str(out)],
                         cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    for line in p.stdout:  # signal it inside the coupling loop (mesh built, layer factorised, outputs half-way)
        if line.startswith("coupling   1"):
            break
    assert list(tmp_path.glob(".ehd-new-*")), "the run should be building its output beside the target"
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 143 and "nothing of this run was kept" in err
    assert _snapshot(out) == previous[1]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result"]


@pytest.mark.mpi
def test_output_dir_is_one_directory_for_every_rank(tmp_path):
    """geo.parallel.output_dir (used by geo mesh and ehd3d run), on every rank: the same
    build directory beside the target, swapped in whole by a collective commit; leaving
    without a commit keeps the target as it was; a refused target (a user's directory)
    is a RunError with the caller's code on every rank, and nothing is made beside it."""
    from mpi4py import MPI

    from geo.parallel import RunError, output_dir
    comm = MPI.COMM_WORLD
    base = Path(comm.bcast(str(tmp_path), root=0))
    target = base / "out"
    with output_dir(comm, target, "test") as out:
        assert comm.allgather(str(out.tmp)) == [str(out.tmp)] * comm.size
        assert out.tmp.parent == base and out.tmp.name.startswith(".ehd-new-") and not out.previous
        (out.tmp / f"rank{comm.rank}.txt").write_text(str(comm.rank))
        assert out.commit() == target
    comm.barrier()
    assert sorted(p.name for p in target.iterdir()) == [".ehd-output"] + [f"rank{r}.txt" for r in range(comm.size)]
    with output_dir(comm, target, "test") as out:  # no commit: the earlier output stays
        assert out.previous
        (out.tmp / "new.txt").write_text("x")
    comm.barrier()
    assert not (target / "new.txt").exists() and (target / "rank0.txt").exists()
    assert sorted(p.name for p in base.iterdir()) == ["out"]  # no build directory, no lock left
    user = base / "mine"
    comm.barrier()  # every rank has looked before rank 0 makes the user's directory
    if comm.rank == 0:
        user.mkdir()
        (user / "notes.txt").write_text("keep")
    comm.barrier()
    with pytest.raises(RunError) as exc:
        with output_dir(comm, user, "test", code=7):
            pytest.fail("entered a user's directory")
    assert exc.value.code == 7 and "mine" in str(exc.value)
    comm.barrier()
    assert sorted(p.name for p in base.iterdir()) == ["mine", "out"]
    assert [p.name for p in user.iterdir()] == ["notes.txt"]
