"""Output directories (ehd_reduced._io.OutputDir): built beside the target, swapped
in whole, never replacing what this project did not make, one run at a time."""
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from ehd_reduced import _io
from ehd_reduced._io import MARKER, OutputDir, OutputError, check_output_dir

ROOT = Path(__file__).resolve().parents[1]


def _write(target, files, commit=True):
    with OutputDir(target, tool="test") as od:
        for name, text in files.items():
            (od.tmp / name).write_text(text)
        if commit:
            od.commit()


def _listing(d):
    return sorted(p.name for p in Path(d).iterdir())


def test_new_directory_holds_the_files_and_the_marker_and_nothing_is_left_beside_it(tmp_path):
    _write(tmp_path / "out", {"a.csv": "1"})
    assert _listing(tmp_path / "out") == [MARKER, "a.csv"]
    assert _listing(tmp_path) == ["out"]


@pytest.mark.parametrize("exchange", [True, False], ids=["renameat2", "two-renames"])
def test_a_rerun_replaces_the_previous_output_as_a_whole(tmp_path, monkeypatch, exchange):
    if not exchange:
        monkeypatch.setattr(_io, "_exchange", lambda a, b: False)
    _write(tmp_path / "out", {"old.png": "x", "run.json": "old"})
    _write(tmp_path / "out", {"run.json": "new"})
    assert _listing(tmp_path / "out") == [MARKER, "run.json"]  # the old picture is gone with the old run
    assert (tmp_path / "out" / "run.json").read_text() == "new"
    assert _listing(tmp_path) == ["out"]


@pytest.mark.parametrize("exchange", [True, False], ids=["renameat2", "two-renames"])
def test_a_rerun_keeps_what_another_tool_wrote_inside_when_told(tmp_path, monkeypatch, exchange):
    """keep=("design",): ehd3d validate's rerun into validation/ keeps validation/design (ehd3d
    design-report's output) as it was, while its own old files go; without keep it would go
    too; a kept name that the new build writes itself is the new one."""
    if not exchange:
        monkeypatch.setattr(_io, "_exchange", lambda a, b: False)
    out = tmp_path / "validation"
    _write(out, {"report.md": "old", "old.png": "x"})
    (out / "design" / "fig3b").mkdir(parents=True)
    (out / "design" / "fig3b" / "design.json").write_text("{}")
    (out / "design" / "report.md").write_text("designs")
    with OutputDir(out, tool="test", keep=("design", "notes.txt")) as od:
        (od.tmp / "report.md").write_text("new")
        od.commit()
    assert _listing(out) == [MARKER, "design", "report.md"]
    assert (out / "report.md").read_text() == "new"
    assert (out / "design" / "fig3b" / "design.json").read_text() == "{}"
    assert (out / "design" / "report.md").read_text() == "designs"
    assert _listing(tmp_path) == ["validation"]
    with OutputDir(out, tool="test", keep=("design",)) as od:
        (od.tmp / "design").mkdir()
        (od.tmp / "design" / "report.md").write_text("rebuilt")
        od.commit()
    assert _listing(out / "design") == ["report.md"] and (out / "design" / "report.md").read_text() == "rebuilt"
    _write(out, {"report.md": "plain"})
    assert _listing(out) == [MARKER, "report.md"]


def test_a_run_that_fails_or_does_not_commit_leaves_the_previous_output_as_it_was(tmp_path):
    _write(tmp_path / "out", {"run.json": "good"})
    with pytest.raises(RuntimeError):
        with OutputDir(tmp_path / "out", tool="test") as od:
            (od.tmp / "run.json").write_text("half")
            raise RuntimeError("solver failed")
    _write(tmp_path / "out", {"run.json": "failed"}, commit=False)
    assert (tmp_path / "out" / "run.json").read_text() == "good"
    assert _listing(tmp_path) == ["out"]


@pytest.mark.parametrize("where", [".", "user"])
def test_a_directory_the_project_did_not_make_is_refused_and_untouched(tmp_path, monkeypatch, where):
    user = tmp_path / "user"
    user.mkdir()
    (user / "notes.txt").write_text("mine")
    monkeypatch.chdir(user if where == "." else tmp_path)
    with pytest.raises(OutputError, match=r"not empty and was not made by this project"):
        OutputDir(where, tool="test")
    assert _listing(user) == ["notes.txt"] and (user / "notes.txt").read_text() == "mine"
    assert _listing(tmp_path) == ["user"]


def test_an_empty_directory_is_accepted(tmp_path):
    (tmp_path / "out").mkdir()
    _write(tmp_path / "out", {"a": "1"})
    assert _listing(tmp_path / "out") == [MARKER, "a"]


@pytest.mark.parametrize("case, needle", [
    ("file", "exists and is not a directory"),
    ("under-file", "is not a directory"),
    ("too-long", "this file system allows at most"),
    ("root", "root directory"),
    ("empty", "empty path"),
])
def test_unusable_paths_are_refused_before_anything_is_made(tmp_path, case, needle):
    (tmp_path / "f").write_text("x")
    path = {"file": tmp_path / "f", "under-file": tmp_path / "f" / "sub" / "out",
            "too-long": tmp_path / ("y" * 300), "root": "/", "empty": ""}[case]
    with pytest.raises(OutputError, match=needle):
        OutputDir(path, tool="test").__enter__()
    assert _listing(tmp_path) == ["f"]


def test_a_long_legal_name_works(tmp_path):
    name = "n" * 250  # temporary and lock names are short, whatever the target's name
    _write(tmp_path / name, {"a": "1"})
    assert _listing(tmp_path) == [name]


def test_the_check_resolves_relative_paths(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert check_output_dir("a/b") == tmp_path / "a" / "b"


_HOLD = """
import sys, time
from ehd_reduced._io import OutputDir
od = OutputDir(sys.argv[1], tool="holder").__enter__()
(od.tmp / "partial").write_text("x")
print("holding", flush=True)
time.sleep(60)
"""


def _holder(target):
    p = subprocess.Popen([sys.executable, "-c", _HOLD, str(target)], stdout=subprocess.PIPE, text=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert p.stdout.readline().strip() == "holding"
    return p


def test_a_second_run_into_the_same_directory_is_refused_while_the_first_runs(tmp_path):
    p = _holder(tmp_path / "out")
    try:
        with pytest.raises(OutputError, match="another run is writing this directory"):
            OutputDir(tmp_path / "out", tool="test").__enter__()
    finally:
        p.kill()
        p.wait()


def test_after_a_killed_run_the_next_one_works_and_removes_the_killed_runs_build(tmp_path):
    (tmp_path / ".ehd-new-users-own").mkdir()  # not ours (no marker): kept
    p = _holder(tmp_path / "out")
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert any(n.startswith(".ehd-new-") and n != ".ehd-new-users-own" for n in _listing(tmp_path))
    _write(tmp_path / "out", {"a": "1"})
    assert _listing(tmp_path) == [".ehd-new-users-own", "out"]


def test_another_tools_output_is_refused_untouched_naming_what_it_holds(tmp_path):
    """layer-check --out DIR, where DIR holds an hour-long design: refused, byte for byte as it was
    (before: exit 0 and design.json, layer.step, iterations/ replaced)."""
    out = tmp_path / "d"
    with OutputDir(out, tool="ehd3d design") as od:
        (od.tmp / "design.json").write_text("{}")
        (od.tmp / "iterations").mkdir()
        od.commit()
    before = {q.relative_to(out): q.read_bytes() for q in out.rglob("*") if q.is_file()}
    for tool in ("ehd3d layer-check", "ehd3d run", "geo cad"):
        with pytest.raises(OutputError, match=r"holds the output of `ehd3d design` \(design.json, iterations\)"
                                              rf", not of `{tool}`"):
            OutputDir(out, tool=tool).__enter__()
    assert {q.relative_to(out): q.read_bytes() for q in out.rglob("*") if q.is_file()} == before
    assert _listing(tmp_path) == ["d"]
    with OutputDir(out, tool="ehd3d design") as od:  # the same tool replaces it
        od.commit()


def test_a_marker_naming_no_tool_is_refused_by_a_tool(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / MARKER).write_text("{}")
    (out / "x.csv").write_text("1")
    with pytest.raises(OutputError, match="whose tool is not recorded"):
        OutputDir(out, tool="ehd3d run").__enter__()
    assert _listing(out) == [MARKER, "x.csv"]


def test_a_mount_point_is_refused_before_any_work(tmp_path, monkeypatch):
    """An empty mount point as --out passed the checks and failed at the final rename (EBUSY)."""
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    real = os.path.ismount
    monkeypatch.setattr(os.path, "ismount", lambda q: Path(q) == mnt or real(q))
    with pytest.raises(OutputError, match="is a mount point"):
        OutputDir(mnt, tool="test").__enter__()
    assert _listing(tmp_path) == ["mnt"]


def test_a_real_mount_point_is_refused(tmp_path):
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mnt)], capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        with pytest.raises(OutputError, match="is a mount point"):
            OutputDir(mnt, tool="test").__enter__()
        assert _listing(tmp_path) == ["mnt"] and _listing(mnt) == []
        _write(mnt / "results", {"a": "1"})  # a directory inside it works
        assert _listing(mnt) == ["results"]
    finally:
        subprocess.run(["umount", str(mnt)], check=True)


def test_a_killed_runs_leftovers_are_removed_by_a_run_into_another_target(tmp_path):
    """After SIGKILL, the next run of any tool in that directory removes the dead run's build
    directory and lock; a live run's are left alone, as is what is not ours."""
    (tmp_path / ".ehd-new-users-own").mkdir()  # not ours (no marker): kept
    live = _holder(tmp_path / "b")
    dead = _holder(tmp_path / "a")
    dead.send_signal(signal.SIGKILL)
    dead.wait()
    try:
        names = _listing(tmp_path)
        assert sum(n.startswith(".ehd-new-") for n in names) == 3 and sum(n.startswith(".ehd-lock-") for n in names) == 2
        _write(tmp_path / "c", {"x": "1"})
        names = _listing(tmp_path)
        live_lock = _io.lock_path(tmp_path / "b").name
        assert [n for n in names if n.startswith(".ehd-lock-")] == [live_lock]
        left = [n for n in names if n.startswith(".ehd-new-") and n != ".ehd-new-users-own"]
        assert len(left) == 1 and (tmp_path / left[0] / "partial").is_file()  # the live run's build
        assert ".ehd-new-users-own" in names and "c" in names
    finally:
        live.kill()
        live.wait()
    _write(tmp_path / "c", {"x": "2"})  # now b's run is dead too
    assert _listing(tmp_path) == [".ehd-new-users-own", "c"]


def test_emergency_cleanup_removes_this_processs_build_and_lock(tmp_path):
    od = OutputDir(tmp_path / "out", tool="test").__enter__()
    (od.tmp / "half").write_text("x")
    assert _io.emergency_cleanup() == [od.tmp]
    assert _listing(tmp_path) == []
    od.__exit__(None, None, None)
    assert _listing(tmp_path) == []


def test_files_are_written_atomically(tmp_path):
    _io.write_text(tmp_path / "r.json", "{}")
    with pytest.raises(RuntimeError):
        with _io.atomic_path(tmp_path / "r.json") as tmp:
            Path(tmp).write_text("half")
            raise RuntimeError
    assert (tmp_path / "r.json").read_text() == "{}"
    assert _listing(tmp_path) == ["r.json"]


def test_json_helpers(tmp_path):
    import json

    import numpy as np
    obj = {"a": np.float64(1.5), 2: [np.int64(3), np.nan, np.inf, np.bool_(True)], "arr": np.arange(2.0)}
    clean = _io.jsonable(obj)
    assert clean == {"a": 1.5, "2": [3, None, None, True], "arr": [0.0, 1.0]}
    assert type(clean["2"][0]) is int and type(clean["2"][3]) is bool
    p = _io.write_json(tmp_path / "x.json", clean, indent=1)
    text = p.read_text()
    assert text.endswith("}\n") and not text.endswith("\n\n") and json.loads(text) == clean
    assert text == json.dumps(clean, indent=1) + "\n"
    assert oct(p.stat().st_mode & 0o777) == "0o644" and _listing(tmp_path) == ["x.json"]
    with pytest.raises(ValueError):  # NaN refused where the caller asks for strict JSON
        _io.json_text({"v": float("nan")}, allow_nan=False)


def test_git_commit_is_the_checkouts_head():
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    if not head or not Path(_io.__file__).resolve().is_relative_to(ROOT):
        pytest.skip("not run from a git checkout")
    assert _io.git_commit() == head


@pytest.mark.parametrize("text, needle", [
    ("", "empty"),
    ("x\n1\n2\n", "line 1: expected a header of two column names"),
    ("x,v\n0,1\n1\n", "line 3: expected two numbers x,v"),
    ("x,v\n0,1\n1,inf\n", "line 3: not finite"),
    ("x,v\n0,1\n# a comment\n\n0,2\n", "line 5: x must increase strictly"),
    ("x,v\n0,1\n1,0\n", "line 3: v must be > 0"),
    ("x,v\n0,1\n", "at least 2 points; got 1"),
])
def test_read_points_names_the_file_and_the_line(tmp_path, text, needle):
    from ehd_reduced._io import read_points
    p = tmp_path / "p.csv"
    p.write_text(text)
    with pytest.raises(ValueError, match="P.CSV: ") as e:
        read_points(p, "P.CSV", value="v")
    assert needle in str(e.value)


def test_read_points_reads_what_it_checks(tmp_path):
    from ehd_reduced._io import read_points
    p = tmp_path / "p.csv"
    p.write_text("# made by hand\nx_mm , slip_um\n0,0\n\n2.5,1e-3\n")
    header, rows = read_points(p, "p", zero_ok=True)
    assert header == ["x_mm", "slip_um"] and rows == [(3, 0.0, 0.0), (5, 2.5, 1e-3)]
    seen = []
    got, _ = read_points(p, "p", zero_ok=True, check_header=lambda h: seen.append(h) or "ok")
    assert got == "ok" and seen == [["x_mm", "slip_um"]]
    with pytest.raises(ValueError, match="cannot read"):
        read_points(tmp_path / "missing.csv", "p")
