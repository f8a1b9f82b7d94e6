"""Fabrication files of a layer (geo.cad): the STL read as a slicer reads it (a parser of this
file, no re-orientation) is closed, every edge met once in each direction, the facet normals
its winding's and the divergence-theorem volume the layer's, positive; its triangle count does
not depend on the width; the STEP and STL files re-opened hold the layer's volume and bounding
box; bad input (widths OpenCASCADE cannot build, an STL above the bound) is refused in one line
before anything is written; a full disk leaves the previous output as it was."""
import errno
import os
import struct
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.dolfinx  # gmsh lives in the FEniCSx environment
pytest.importorskip("gmsh")

from ehd_reduced import cases  # noqa: E402
from geo import cad  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _fig3b():
    """The paper's fig3b layer (Table I, L = 50 mm): x, Delta in mm (1001 points)."""
    c = cases.run("fig3b", "table1")
    return c.x * c.kappa * 50.0, c.beta * 50.0 * c.xi


def _plain_stl(path):
    """(normals (n, 3), triangles (n, 3, 3)) of an STL file as written, by the format alone:
    binary (80-byte header, uint32 count, 50 bytes a facet: normal, three vertices, uint16),
    else ASCII ('facet normal ... vertex ...')."""
    data = Path(path).read_bytes()
    n = struct.unpack_from("<I", data, 80)[0] if len(data) >= 84 else -1
    if len(data) == 84 + 50 * n:
        f = np.array([struct.unpack_from("<12f", data, 84 + 50 * k) for k in range(n)], dtype=np.float64)
        return f[:, :3], f[:, 3:].reshape(-1, 3, 3)
    words = data.decode().split()
    normals = [[float(w) for w in words[i + 2:i + 5]] for i, w in enumerate(words) if w == "facet"]
    verts = [[float(w) for w in words[i + 1:i + 4]] for i, w in enumerate(words) if w == "vertex"]
    return np.array(normals), np.array(verts).reshape(-1, 3, 3)


def _as_a_slicer_reads_it(path):
    """Edges, orientation, volume and normals of the STL: vertices with equal coordinates are
    one; nothing re-oriented."""
    normals, tri = _plain_stl(path)
    ids = {}
    t = [[ids.setdefault(tuple(v), len(ids)) for v in f] for f in tri]
    directed = Counter((f[i], f[(i + 1) % 3]) for f in t for i in range(3))
    undirected = Counter(frozenset(e) for e in directed.elements())
    c = tri - tri.reshape(-1, 3).mean(axis=0)
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    return dict(triangles=len(tri), closed=all(k == 2 for k in undirected.values()),
                twice_directed=sum(k > 1 for k in directed.values()),
                volume=float(np.einsum("ij,ij->i", c[:, 0], np.cross(c[:, 1], c[:, 2])).sum() / 6),
                normals_against=int(np.sum(np.einsum("ij,ij->i", normals, cross) <= 0)),
                normal_length=np.linalg.norm(normals, axis=1))


def test_a_box_is_exact(tmp_path):
    r = cad.export_layer([0.0, 5.0, 10.0], [1.0, 1.0, 1.0], 2.0, tmp_path / "b.step", tmp_path / "b.stl",
                         stl_size_mm=0.5)
    back = cad.read_back(tmp_path / "b.step", tmp_path / "b.stl")
    assert r["volume_mm3"] == pytest.approx(20.0, rel=1e-12)
    assert back["step_volume_mm3"] == pytest.approx(20.0, rel=1e-12)
    assert back["stl_volume_mm3"] == pytest.approx(20.0, rel=1e-12)
    assert r["stl_size_mm"] <= 0.5 and r["stl_triangles"] == back["stl_triangles"] == 8 * (r["stl_samples"] - 1) + 4
    np.testing.assert_allclose(back["stl_bbox_mm"], [0, 0, -1, 10, 1, 1], atol=1e-9)
    assert back["stl_closed"] and back["stl_oriented"] and back["stl_outward"]


@pytest.mark.parametrize("layer", ["uniform", "linear", "fig3b"])
def test_the_stl_is_outward_and_consistently_wound(tmp_path, layer):
    """Read by the format alone (no re-orientation): every edge in two triangles and each
    direction once (the z = -W face was wound inward, 48 of 48 triangles on a uniform layer),
    every facet normal the winding's, and the signed volume the layer's: exact for a uniform
    and a linear profile (the spline is their line), the trapezoidal area of the 1001 points
    times the width to 1e-4 for fig3b (spline against polyline: 3e-6), positive."""
    if layer == "fig3b":
        x, d = _fig3b()
        expected, rel = 10.0 * np.trapezoid(d, x), 1e-4
    else:
        x = np.linspace(-50.0, 50.0, 11)
        d = np.full_like(x, 1.5) if layer == "uniform" else 0.5 + 0.02 * (x + 50.0)
        expected, rel = 10.0 * 100.0 * (d[0] + d[-1]) / 2, 1e-6  # float32 coordinates
    cad.export_layer(x, d, 10.0, tmp_path / "layer.step", tmp_path / "layer.stl")
    s = _as_a_slicer_reads_it(tmp_path / "layer.stl")
    assert s["closed"] and s["twice_directed"] == 0, s
    assert s["normals_against"] == 0
    np.testing.assert_allclose(s["normal_length"], 1.0, atol=1e-6)
    assert s["volume"] > 0 and s["volume"] == pytest.approx(expected, rel=rel)
    back = cad.read_back(tmp_path / "layer.step", tmp_path / "layer.stl")
    assert back["stl_closed"] and back["stl_oriented"] and back["stl_outward"]
    assert back["stl_normals_disagree"] == back["stl_degenerate"] == 0
    assert back["stl_volume_mm3"] == pytest.approx(s["volume"], rel=1e-9)
    assert back["step_volume_mm3"] == pytest.approx(expected, rel=rel)


def test_read_back_reports_an_inward_face(tmp_path):
    """read_back reads the STL as it is: the same box with its z = -W face turned inward (as
    gmsh wrote it) is closed but not oriented, and its signed volume is short."""
    cad.export_layer([0.0, 10.0], [1.0, 1.0], 2.0, tmp_path / "b.step", tmp_path / "b.stl")
    data = bytearray((tmp_path / "b.stl").read_bytes())
    n = struct.unpack_from("<I", data, 80)[0]
    for k in range(n):
        f = list(struct.unpack_from("<12f", data, 84 + 50 * k))
        if f[5] == f[8] == f[11] == -1.0:  # the face z = -1: swap two vertices, flip the normal
            f = [-f[0], -f[1], -f[2], *f[3:6], *f[9:12], *f[6:9]]
            struct.pack_into("<12f", data, 84 + 50 * k, *f)
    (tmp_path / "b.stl").write_bytes(bytes(data))
    back = cad.read_back(tmp_path / "b.step", tmp_path / "b.stl")
    assert back["stl_closed"] and not back["stl_oriented"] and not back["stl_outward"]
    assert back["stl_volume_mm3"] < 20.0 - 1e-6 and back["step_volume_mm3"] == pytest.approx(20.0, rel=1e-12)


def test_the_triangle_count_does_not_depend_on_the_width(tmp_path):
    """1 mm, 100 mm and 1e-2 mm give the same STL (the width used to set the triangles' size:
    1/W^2 of them); the fig3b layer at 1e-2 mm is written in well under a few seconds."""
    x = np.linspace(0.0, 20.0, 41)
    d = 1.0 + 0.5 * np.sin(x / 3)
    counts = []
    for w in (1.0, 100.0, 1e-2):
        cad.export_layer(x, d, w, tmp_path / "a.step", tmp_path / "a.stl")
        counts.append(struct.unpack_from("<I", (tmp_path / "a.stl").read_bytes(), 80)[0])
        assert counts[-1] == counts[0], counts
    xf, df = _fig3b()
    t0 = time.perf_counter()
    r = cad.export_layer(xf, df, 1e-2, tmp_path / "n.step", tmp_path / "n.stl")
    assert time.perf_counter() - t0 < 5.0
    assert r["stl_triangles"] < 20_000 and (tmp_path / "n.stl").stat().st_size == 84 + 50 * r["stl_triangles"]


def test_the_fig3b_layer_round_trips(tmp_path):
    """The paper's fig3b layer (Table I, L = 50 mm), 10 mm wide: the files' volumes agree with
    the width times the profile's trapezoidal area to 1e-3 (the spline and the triangles follow
    the 1001 points), the bounding boxes with the design."""
    x, d = _fig3b()
    L = 50.0
    expected = 10.0 * np.trapezoid(d, x)
    r = cad.export_layer(x, d, 10.0, tmp_path / "layer.step", tmp_path / "layer.stl")
    back = cad.read_back(tmp_path / "layer.step", tmp_path / "layer.stl")
    assert back["step_volume_mm3"] == pytest.approx(expected, rel=1e-3)
    assert back["stl_volume_mm3"] == pytest.approx(expected, rel=1e-3)
    assert r["volume_mm3"] == pytest.approx(back["stl_volume_mm3"], rel=1e-6)
    assert r["chord_tol_mm"] == pytest.approx(1e-3 * d.min()) and r["stl_triangles"] == back["stl_triangles"]
    for box in (back["step_bbox_mm"], back["stl_bbox_mm"]):
        np.testing.assert_allclose(box, [-L, 0.0, -5.0, L, d.max(), 5.0], atol=1e-5)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporary left


@pytest.mark.parametrize("args,match", [
    (([0.0, 1.0], [1.0, 0.0], 1.0), "delta_mm must be finite and > 0"),
    (([1.0, 0.0], [1.0, 1.0], 1.0), "strictly increasing"),
    (([0.0, 1.0], [1.0, 1.0], 0.0), "width_mm"),
    (([0.0, 1.0], [1.0, 1.0], 1e-7), r"width_mm \(--width-mm.*\[0\.001, 100000\] mm.*got 1e-07"),
    (([0.0, 1.0], [1.0, 1.0], 1e9), r"width_mm \(--width-mm.*\[0\.001, 100000\] mm.*got 1000000000\.0"),
    (([0.0, 1e-4], [1.0, 1.0], 1.0), r"length.*\[0\.001, 100000\] mm"),
    (([0.0, 1.0], [1.0, 1e-5], 1.0), r"thickness.*\[0\.0001, 100000\] mm"),
])
def test_bad_input_is_refused_before_writing(tmp_path, args, match):
    with pytest.raises(ValueError, match=match) as e:
        cad.export_layer(*args, tmp_path / "x.step", tmp_path / "x.stl")
    assert "\n" not in str(e.value)
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match="must end in .stl"):
        cad.export_layer([0.0, 1.0], [1.0, 1.0], 1.0, tmp_path / "x.step", tmp_path / "x.obj")


def test_an_stl_above_the_bound_is_refused_before_writing(tmp_path):
    """A profile that curves hard at the smallest chord tolerance, or too many points: refused
    with the count (and the file's size and memory) before anything is written."""
    x = np.linspace(-5e4, 5e4, 2001)
    d = 5e4 + 4e4 * np.sin(x / 2e3)  # 8 periods of a 40 m wave: 7e6 triangles at 1e-6 mm
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match=r"would have at least [0-9,]+ triangles \([0-9]+ MB, about [0-9]+ MB of "
                                         r"memory.*> the bound 5,000,000.*chord_tol_mm") as e:
        cad.export_layer(x, d, 1.0, tmp_path / "x.step", tmp_path / "x.stl", chord_tol_mm=1e-6)
    assert "\n" not in str(e.value) and time.perf_counter() - t0 < 30
    with pytest.raises(ValueError, match=r"200,000 points > the bound 100,000"):
        cad.export_layer(np.linspace(0.0, 100.0, 200_000), np.ones(200_000), 1.0, tmp_path / "x.step",
                         tmp_path / "x.stl")
    with pytest.raises(ValueError, match=r"chord_tol_mm.*>= 1e-06 mm"):
        cad.export_layer([0.0, 1.0], [1.0, 1.0], 1.0, tmp_path / "x.step", tmp_path / "x.stl", chord_tol_mm=1e-9)
    assert list(tmp_path.iterdir()) == []


def _geo(*args):
    import subprocess
    import sys
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "geo", *args], capture_output=True, text=True, env=env, cwd=ROOT,
                          timeout=300)


def test_geo_cad_writes_the_scenes_layer(tmp_path):
    """`python -m geo cad SCENE --out DIR`: the scene's design layer at full width 2W; layer.csv is
    the profile, the STEP file's volume is 2W times its trapezoidal area, and cad.json records
    the STL's triangles, chord tolerance and read-back checks."""
    import json
    out = tmp_path / "cad"
    r = _geo("cad", "scenes/fig3b-table1-wL10.toml", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert len(r.stdout.splitlines()) == 1, r.stdout  # OpenCASCADE's STEP statistics are not printed
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == \
        ["cad.json", "layer.csv", "layer.step", "layer.stl"]
    prof = np.loadtxt(out / "layer.csv", delimiter=",", skiprows=1)
    info = json.loads((out / "cad.json").read_text())
    assert info["width_mm"] == pytest.approx(10.0) and info["length_mm"] == pytest.approx(100.0)
    assert info["stl_triangles"] == info["read_back"]["stl_triangles"] and info["chord_tol_mm"] > 0
    assert info["read_back"]["stl_oriented"] and info["read_back"]["stl_outward"]
    assert abs(info["stl_step_volume_difference"]) < 1e-4
    back = cad.read_back(out / "layer.step", out / "layer.stl")
    assert back["step_volume_mm3"] == pytest.approx(10.0 * np.trapezoid(prof[:, 1], prof[:, 0]), rel=1e-3)
    r2 = _geo("cad", "scenes/fig3b-table1-2d.toml", "--out", str(tmp_path / "x"))
    assert r2.returncode == 2 and "--width-mm" in r2.stderr and not (tmp_path / "x").exists()


@pytest.mark.parametrize("width", ["1e-7", "1e9"])
def test_geo_cad_refuses_a_width_in_one_line(tmp_path, capsys, width):
    from geo import cli
    rc = cli.main(["cad", str(ROOT / "scenes/fig3b-table1-2d.toml"), "--width-mm", width, "--out",
                   str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.splitlines()) == 1, err
    assert err.startswith("error: width_mm (--width-mm") and "[0.001, 100000] mm" in err
    assert list(tmp_path.iterdir()) == []


class _Full:
    """A file whose writes fail with ENOSPC after 1000 bytes (the first part written), as on a
    full disk."""

    def __init__(self, f):
        self.f, self.n = f, 0

    def write(self, b):
        if self.n + len(b) > 1000:
            self.f.write(b[:max(0, 1000 - self.n)])
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.n += len(b)
        return self.f.write(b)

    def __getattr__(self, name):
        return getattr(self.f, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.f.close()


def _fill_disk(monkeypatch, suffix):
    """geo.cad's writes to files ending in ``suffix`` fail with ENOSPC."""
    def full_open(path, *a, **k):
        f = open(path, *a, **k)
        return _Full(f) if str(path).endswith(suffix) else f
    monkeypatch.setattr(cad, "open", full_open, raising=False)


def test_a_full_disk_leaves_both_previous_files(tmp_path, monkeypatch):
    """export_layer on a full disk: OSError naming the STL, and the previous STEP and STL both as
    they were (not a new STEP beside an old STL), no temporary beside them."""
    step, stl = tmp_path / "layer.step", tmp_path / "layer.stl"
    cad.export_layer([0.0, 5.0, 10.0], [1.0, 1.5, 1.0], 2.0, step, stl)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    _fill_disk(monkeypatch, ".stl")
    with pytest.raises(OSError) as e:
        cad.export_layer([0.0, 5.0, 10.0], [1.0, 1.5, 1.0], 3.0, step, stl)
    assert e.value.errno == errno.ENOSPC and e.value.filename == str(stl)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


@pytest.mark.parametrize("victim", ["layer.stl", "layer.step"])
def test_a_full_disk_leaves_the_previous_output(tmp_path, capsys, monkeypatch, victim):
    """ENOSPC while writing a file (injected: the write fails after a few bytes, as on a full
    disk): `geo cad` says so in one line naming the file and the reason, exits 1, and leaves
    the previous output byte for byte, with no temporary beside it or in it."""
    from geo import cli
    scene = str(ROOT / "scenes/fig3b-table1-2d.toml")
    out = tmp_path / "cad"
    assert cli.main(["cad", scene, "--width-mm", "10", "--out", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    capsys.readouterr()
    _fill_disk(monkeypatch, Path(victim).suffix)
    rc = cli.main(["cad", scene, "--width-mm", "20", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 1 and err == f"error: {out / victim}: No space left on device\n"
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cad"]  # no .ehd-new-*, .ehd-tmp-*, .ehd-lock-*
