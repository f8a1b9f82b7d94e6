"""Fabrication files of a profiled layer: a STEP solid (gmsh's OpenCASCADE kernel) and an STL
surface, in millimetres.

The layer is the solid between its flat face y = 0 (the face that lines the channel) and the
profiled face y = Delta(x) (the face bonded to the platform: the profile a mould is machined or
printed to), for x[0] <= x <= x[-1] and the full width -w/2 <= z <= w/2 (w = ``width_mm``, the
scenes' 2W; not the half domain of the simulations). The profile is a cubic B-spline with the
given points as its control points (OpenCASCADE; it passes through the end points): it stays in
their convex hull, so it never overshoots the points (an interpolating spline can, next to a
steep rise), and it departs from their polyline by O(h^2 Delta''): the files' volumes came out
3e-6 (STL) and 1e-5 (STEP's check mesh) from the trapezoidal volume of a designed 1001-point
fig3b profile. The end faces x = x[0], x[-1] and the side faces z = +-w/2 are
planes.

The STL is not a mesh of the solid by a mesher: the layer is an extrusion, so it is written as
one (binary STL, :func:`_layer_triangles`). The profile curve, the STEP's own B-spline evaluated
through gmsh, is sampled so that no chord departs from it by more than ``chord_tol_mm``
(:func:`_samples`: C'' is linear on each polynomial span of the spline, which bounds the
chord error by the values at the chord's ends); the top and bottom faces are one strip of two
triangles per x step across the whole width, each side face one trapezoid (two triangles) per
step, each end two triangles: 8 (n - 1) + 4 triangles for n samples, whatever the width, all
wound counter-clockwise seen from outside (outward normals; the facet normal is the winding's),
watertight (every edge in two triangles, once in each direction). The count, the file's size
and the memory are known before anything is written, and an export above
:data:`MAX_TRIANGLES` is refused with them in the message.

``export_layer`` checks its input before it writes anything: the width, length, thickness and
point spacing must lie in the ranges of :data:`LIMITS_MM` (OpenCASCADE's confusion tolerance is
1e-7 mm; the ranges keep several decades of margin and float32 STL coordinates resolve them). It
writes both files beside their targets and renames them into place once both are complete (an
interrupted or failed export, a full disk included, leaves the previous files and no
temporary); a write that fails raises ``OSError`` naming the target file. ``read_back``
re-opens the files and measures them: the STL with a reader of its own that reads it as a
slicer does (:func:`read_stl`, no re-orientation: closed, consistently and outward oriented,
the signed volume, the facet normals against the winding), the STEP with gmsh (OpenCASCADE's
mass and a structured surface mesh of the solid read back, whose size does not depend on the
width): the check a user, or a test, makes that the files hold the designed layer.
"""
from __future__ import annotations

import errno
import math
import os
import re
import shutil
import struct
import tempfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ehd_reduced._io import atomic_path

#: Allowed ranges (mm) of the layer's full width, its length x[-1] - x[0] (and |x|), its
#: thickness Delta and the smallest spacing of the profile's points: OpenCASCADE's confusion
#: tolerance is 1e-7 mm (it failed to extrude a width of 1e-7 mm); float32 STL coordinates keep
#: 7 digits, 1e-2 mm at 1e5 mm, so the spacing must also be >= 1e-6 of the largest |x|.
LIMITS_MM = dict(width=(1e-3, 1e5), length=(1e-3, 1e5), thickness=(1e-4, 1e5), spacing=(1e-6, math.inf))
#: The smallest chord tolerance (mm): below it the STL's float32 coordinates cannot follow.
MIN_CHORD_TOL_MM = 1e-6
#: The most profile points (the spline's poles): on 1e5 of them the export took 14 s and
#: ``read_back`` 36 s, 0.8 GB (0.2 s and 0.4 s on a designed 1001).
MAX_POINTS = 100_000
#: The largest STL an export writes (250 MB); above it the export is refused before anything is
#: written, with the estimate.
MAX_TRIANGLES = 5_000_000
#: Facets written per block (bounds the writer's memory: about 200 bytes a facet in a block).
_BLOCK = 200_000
_HEADER = b"geo.cad layer, binary STL, mm, outward normals (counter-clockwise seen from outside)"[:80]
_FACET = np.dtype([("n", "<f4", (3,)), ("v", "<f4", (3, 3)), ("attr", "<u2")])  # 50 bytes


def default_chord_tol_mm(delta_mm) -> float:
    """The default chord tolerance: 1e-3 mm, or a thousandth of the thinnest point if smaller
    (the STL's volume is then within about 1e-3 / mean thickness of the spline's)."""
    return float(max(min(1e-3, 1e-3 * float(np.min(delta_mm))), MIN_CHORD_TOL_MM))


def _in_range(name, value, key, unit="mm") -> None:
    lo, hi = LIMITS_MM[key]
    if not (np.isfinite(value) and lo <= value <= hi):
        rng = f"[{lo:g}, {hi:g}] {unit}" if np.isfinite(hi) else f">= {lo:g} {unit}"
        raise ValueError(f"{name} must be in {rng} (OpenCASCADE's tolerance is 1e-7 mm); got {value!r}")


def _check(x_mm, delta_mm, width_mm, chord_tol_mm=None):
    """(x, delta, width, chord tolerance) as floats, or a one-line ValueError naming the bad
    parameter, its value and the allowed range. Nothing is built or written."""
    x = np.asarray(x_mm, dtype=float)
    d = np.asarray(delta_mm, dtype=float)
    if x.ndim != 1 or x.size < 2 or d.shape != x.shape:
        raise ValueError(f"x_mm and delta_mm must be 1-D of the same length >= 2; got shapes {x.shape}, {d.shape}")
    if x.size > MAX_POINTS:
        raise ValueError(f"the profile has {x.size:,} points > the bound {MAX_POINTS:,} (the STEP's B-spline poles): "
                         f"resample it")
    if not (np.all(np.isfinite(x)) and np.all(np.diff(x) > 0)):
        raise ValueError("x_mm must be finite and strictly increasing")
    if not (np.all(np.isfinite(d)) and np.all(d > 0)):
        i = int(np.argmin(np.where(np.isfinite(d), d, -np.inf)))
        raise ValueError(f"delta_mm must be finite and > 0 (a layer of positive thickness); got {d[i]!r} at "
                         f"x = {x[i]:.6g} mm")
    try:
        w = float(width_mm)
    except (TypeError, ValueError):
        raise ValueError(f"width_mm (--width-mm, the layer's full width in mm) must be a number; "
                         f"got {width_mm!r}") from None
    if not (np.isfinite(w) and w > 0):
        raise ValueError(f"width_mm (the layer's full width 2W, mm) must be finite and > 0; got {width_mm!r}")
    _in_range("width_mm (--width-mm, the layer's full width)", w, "width")
    _in_range("the profile's length x[-1] - x[0]", float(x[-1] - x[0]), "length")
    if not np.abs(x).max() <= LIMITS_MM["length"][1]:
        raise ValueError(f"the profile's x must lie within +-{LIMITS_MM['length'][1]:g} mm (OpenCASCADE's tolerance is "
                         f"1e-7 mm, the STL's float32 keeps 7 digits); got x from {x[0]!r} to {x[-1]!r}")
    i = int(np.argmin(d))
    _in_range(f"the profile's thickness delta (at x = {x[i]:.6g} mm)", float(d[i]), "thickness")
    j = int(np.argmax(d))
    _in_range(f"the profile's thickness delta (at x = {x[j]:.6g} mm)", float(d[j]), "thickness")
    k = int(np.argmin(np.diff(x)))
    lo = max(LIMITS_MM["spacing"][0], 1e-6 * float(np.abs(x).max()))  # 8 float32 steps at the largest |x|
    if not x[k + 1] - x[k] >= lo:
        raise ValueError(f"the spacing of the profile's points must be >= {lo:g} mm (1e-6 mm, and 1e-6 of the "
                         f"largest |x|: OpenCASCADE's tolerance is 1e-7 mm, the STL's float32 keeps 7 digits); "
                         f"got {x[k + 1] - x[k]!r} from x = {x[k]:.9g} to {x[k + 1]:.9g} mm")
    tol = default_chord_tol_mm(d) if chord_tol_mm is None else chord_tol_mm
    try:
        tol = float(tol)
    except (TypeError, ValueError):
        raise ValueError(f"chord_tol_mm (--chord-tol-mm) must be a number; got {chord_tol_mm!r}") from None
    if not (np.isfinite(tol) and tol >= MIN_CHORD_TOL_MM):
        raise ValueError(f"chord_tol_mm (--chord-tol-mm, the STL's largest distance from the profile curve) must "
                         f"be finite and >= {MIN_CHORD_TOL_MM:g} mm; got {chord_tol_mm!r}")
    return x, d, w, tol


def _spans(n: int) -> int:
    """Polynomial spans of gmsh's B-spline on n control points (degree min(3, n - 1), uniform
    clamped knots)."""
    return max(1, n - 3)


def stl_estimate(samples: int) -> dict:
    """Triangles, file size and the writer's memory of a layer STL on ``samples`` x samples."""
    triangles = 8 * (samples - 1) + 4
    return dict(samples=int(samples), triangles=int(triangles), file_mb=(84 + 50 * triangles) / 1e6,
                memory_mb=(120 * samples + 200 * min(triangles, _BLOCK)) / 1e6)


def _refuse_above_bound(samples, tol, why, at_least=False):
    e = stl_estimate(samples)
    if e["triangles"] > MAX_TRIANGLES:
        raise ValueError(f"the layer's STL would have {'at least ' if at_least else ''}{e['triangles']:,} triangles "
                         f"({e['file_mb']:.0f} MB, about {e['memory_mb']:.0f} MB of memory to write) > the bound "
                         f"{MAX_TRIANGLES:,}: {why}; raise the chord tolerance (chord_tol_mm / --chord-tol-mm, now "
                         f"{tol:g} mm) or smooth the profile")
    return e


class _Gmsh:
    """gmsh for one job: initialised if it is not already, the job's model removed afterwards."""

    def __enter__(self):
        import gmsh
        self.gmsh = gmsh
        self.started = not gmsh.isInitialized()
        if self.started:
            gmsh.initialize(interruptible=False)
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("layer_cad")
        return gmsh

    def __exit__(self, *exc):
        self.gmsh.model.remove()
        if self.started:
            self.gmsh.finalize()
        return False


def _build(gmsh, x, d, w):
    """The layer solid in the current gmsh model: (volume tag, tag of the profile spline at
    z = -w/2, parametrised from x[-1] to x[0])."""
    occ = gmsh.model.occ
    top = [occ.addPoint(xi, di, -w / 2) for xi, di in zip(x, d)]
    b0, b1 = occ.addPoint(x[0], 0.0, -w / 2), occ.addPoint(x[-1], 0.0, -w / 2)
    spline = occ.addBSpline(top[::-1], degree=3)
    curves = [occ.addLine(b0, b1), occ.addLine(b1, top[-1]), spline, occ.addLine(top[0], b0)]
    face = occ.addPlaneSurface([occ.addCurveLoop(curves)])
    out = occ.extrude([(2, face)], 0.0, 0.0, w)
    occ.synchronize()
    vols = [t for dim, t in out if dim == 3]
    if len(vols) != 1:
        raise RuntimeError(f"the layer's extrusion gave {len(vols)} volumes, not one")
    return vols[0], spline


def _samples(gmsh, spline, n_points, tol, max_step=None):
    """(x, y) samples of the profile spline, increasing in x, such that no chord departs from
    the curve by more than ``tol`` (measured normal to the chord) and no x step exceeds
    ``max_step``; refused (ValueError, with the count) as soon as the samples would exceed the
    bound, before any is written.

    gmsh's spline C(t) = (x, y)(t) is a polynomial of degree <= 3 on each span between its
    uniform knots, so C'' is linear there. On [a, b] inside a span, n . (C - chord), n the
    chord's unit normal, vanishes at a and b and has the second derivative n . C'', so it is at
    most (b - a)^2 / 8 max(|n . C''(a)|, |n . C''(b)|): the intervals are halved until that
    bound is below ``tol`` (a straight piece, however parametrised, stays one interval)."""
    model = gmsh.model
    (t0,), (t1,) = model.getParametrizationBounds(1, spline)
    spans = _spans(n_points)
    if not math.isclose(t1 - t0, spans, rel_tol=1e-9):  # gmsh's uniform clamped knots 0, 1, ..., spans
        raise RuntimeError(f"the profile spline's parameter runs over [{t0}, {t1}], not over its {spans} spans: "
                           f"this gmsh builds B-splines otherwise")
    most = (MAX_TRIANGLES - 4) // 8 + 1

    def at(t):
        c = np.asarray(model.getValue(1, spline, t)).reshape(-1, 3)[:, :2]
        d2 = np.asarray(model.getSecondDerivative(1, spline, t)).reshape(-1, 3)[:, :2]
        return c, d2
    knots = np.linspace(t0, t1, spans + 1)
    c, d2 = at(knots)
    a, b = knots[:-1], knots[1:]
    ca, cb, da, db = c[:-1], c[1:], d2[:-1], d2[1:]
    done = []
    count = 1  # the end t1
    while a.size:
        chord = cb - ca
        n = np.column_stack([-chord[:, 1], chord[:, 0]]) / np.hypot(chord[:, 0], chord[:, 1])[:, None]
        bound = (b - a) ** 2 / 8 * np.maximum(np.abs(np.einsum("ij,ij->i", n, da)),
                                              np.abs(np.einsum("ij,ij->i", n, db)))
        ok = bound <= tol
        if max_step is not None:
            ok &= np.abs(chord[:, 0]) <= max_step
        done.append(a[ok])
        count += int(ok.sum())
        keep = ~ok
        if count + 2 * int(keep.sum()) > most:  # each interval left becomes two or more
            _refuse_above_bound(count + 2 * int(keep.sum()), tol, "the profile curves too much for this chord "
                                "tolerance", at_least=True)
        a, b, ca, cb, da, db = a[keep], b[keep], ca[keep], cb[keep], da[keep], db[keep]
        if not a.size:
            break
        mid = (a + b) / 2
        cm, dm = at(mid)
        a, b = np.r_[a, mid], np.r_[mid, b]
        ca, cb, da, db = np.r_[ca, cm], np.r_[cm, cb], np.r_[da, dm], np.r_[dm, db]
    t = np.append(np.sort(np.concatenate(done)), t1)
    return np.asarray(model.getValue(1, spline, t)).reshape(-1, 3)[::-1, :2]  # increasing x


def _unique_float32(xy):
    """The samples whose float32 x differ (the STL's coordinates): the first of each run of
    equal float32 x, the last sample (the end x[-1]) in place of the last run's first."""
    x32 = xy[:, 0].astype(np.float32)
    idx = np.nonzero(np.r_[True, x32[1:] != x32[:-1]])[0]
    idx[-1] = len(xy) - 1
    if len(idx) < 2:
        raise RuntimeError("the profile's samples collapse to one x in float32")
    return xy[idx]


def _layer_triangles(xy, w):
    """Vertices (4 n, 3) and triangles (8 (n - 1) + 4, 3) of the extruded layer on profile
    samples ``xy`` (n, 2): counter-clockwise seen from outside."""
    n = len(xy)
    x, y = xy[:, 0], xy[:, 1]
    # vertex ids: bottom at z = -w/2, bottom at +w/2, top at -w/2, top at +w/2
    B0, B1, T0, T1 = (np.arange(n) + k * n for k in range(4))
    zlo, zhi = -w / 2, w / 2
    verts = np.concatenate([np.column_stack([x, np.zeros(n), np.full(n, zlo)]),
                            np.column_stack([x, np.zeros(n), np.full(n, zhi)]),
                            np.column_stack([x, y, np.full(n, zlo)]),
                            np.column_stack([x, y, np.full(n, zhi)])])
    i, j = np.arange(n - 1), np.arange(1, n)
    quads = [  # (a, b, c, d) counter-clockwise seen from outside: triangles (a, b, c), (a, c, d)
        (T0[i], T1[i], T1[j], T0[j]),  # top, normal ~ +y
        (B0[i], B0[j], B1[j], B1[i]),  # bottom y = 0, normal -y
        (B1[i], B1[j], T1[j], T1[i]),  # side z = +w/2, normal +z
        (B0[i], T0[i], T0[j], B0[j]),  # side z = -w/2, normal -z
    ]
    ends = [(B0[[0]], B1[[0]], T1[[0]], T0[[0]]),  # x = x[0], normal -x
            (B0[[-1]], T0[[-1]], T1[[-1]], B1[[-1]])]  # x = x[-1], normal +x
    tri = []
    for a, b, c, d in quads + ends:
        tri += [np.column_stack([a, b, c]), np.column_stack([a, c, d])]
    return verts, np.concatenate(tri)


def _facets(verts, tri):
    """Binary STL records (dtype _FACET) of the triangles: float32 vertices, unit normals from
    the winding."""
    rec = np.zeros(len(tri), _FACET)
    v = verts[tri]
    nrm = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    length = np.linalg.norm(nrm, axis=1, keepdims=True)
    rec["n"] = np.divide(nrm, length, out=np.zeros_like(nrm), where=length > 0)
    rec["v"] = v
    return rec


@contextmanager
def _target(path):
    """``atomic_path(path)``, with an OSError of the write re-raised naming ``path`` (a write's
    own OSError names no file, the temporary's a name the user never sees)."""
    path = Path(path)
    try:
        with atomic_path(path) as tmp:
            yield tmp
    except OSError as exc:
        f = None if exc.filename is None else Path(exc.filename)
        if f is not None and not (f.parent == path.parent and f.name.startswith(".ehd-tmp-")):
            raise  # another file's (named already)
        raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from None


def _write_blocks(tmp, blocks):
    """Write the byte blocks to the file ``tmp`` and make them durable (flush and fsync, so a
    full disk is an error here and not a short file later)."""
    with open(tmp, "wb") as f:
        for b in blocks:
            f.write(b)
        f.flush()
        os.fsync(f.fileno())


def _stl_blocks(verts, tri):
    """The binary STL of the triangles, in blocks of :data:`_BLOCK` facets."""
    yield _HEADER.ljust(80, b" ") + struct.pack("<I", len(tri))
    for k in range(0, len(tri), _BLOCK):
        yield _facets(verts, tri[k:k + _BLOCK]).tobytes()


@contextmanager
def _quiet_stdout():
    """OpenCASCADE's STEP writer prints its statistics on the process's stdout: send fd 1 to
    /dev/null for the call."""
    import sys
    try:
        sys.stdout.flush()
    except (AttributeError, ValueError, OSError):
        pass
    try:
        saved, null = os.dup(1), os.open(os.devnull, os.O_WRONLY)
    except OSError:  # no fd 1, or no /dev/null: leave it
        yield
        return
    try:
        os.dup2(null, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(null)


def _step_bytes(gmsh):
    """The current model as STEP: gmsh writes it into a private scratch directory (its own
    error names no reason; an OSError here names the scratch file), Python writes it into
    place."""
    with tempfile.TemporaryDirectory(prefix="ehd-cad-") as scratch:
        tmp = os.path.join(scratch, "layer.step")
        try:
            with _quiet_stdout():
                gmsh.write(tmp)
        except Exception as exc:  # gmsh raises a bare Exception: "Could not create file ..."
            full = shutil.disk_usage(scratch).free < 1 << 20
            code = errno.ENOSPC if full else errno.EIO
            raise OSError(code, f"{os.strerror(code)} (gmsh: {exc})", tmp) from None
        data = Path(tmp).read_bytes()
    if b"END-ISO-10303-21;" not in data[-256:]:
        raise RuntimeError(f"gmsh wrote an incomplete STEP file ({len(data)} bytes)")
    return data


def export_layer(x_mm, delta_mm, width_mm, step_path, stl_path, *, stl_size_mm=None, chord_tol_mm=None) -> dict:
    """Write the layer (profile Delta(x) in mm on x in mm, full width ``width_mm``) as STEP and
    STL.

    ``chord_tol_mm``: the STL's largest distance from the profile curve (default
    :func:`default_chord_tol_mm`); ``stl_size_mm``: the largest x step of the STL's samples
    (default: none beyond the tolerance; the triangles span the whole width either way).
    Everything is checked, and the STL's triangles counted, before anything is written.

    Returns the STL solid's volume ``volume_mm3`` (width times the area under the sampled
    profile), the solid's bounding box ``bbox_mm`` as OpenCASCADE measures it, the STL's
    ``stl_triangles``, ``stl_samples``, ``stl_file_mb``, ``chord_tol_mm`` and ``stl_size_mm``
    (its largest x step)."""
    x, d, w, tol = _check(x_mm, delta_mm, width_mm, chord_tol_mm)
    if stl_size_mm is not None and not (np.isfinite(float(stl_size_mm)) and float(stl_size_mm) > 0):
        raise ValueError(f"stl_size_mm must be finite and > 0; got {stl_size_mm!r}")
    step_path, stl_path = Path(step_path), Path(stl_path)
    for p, suffix in ((step_path, ".step"), (stl_path, ".stl")):
        if p.suffix.lower() not in (suffix, ".stp" if suffix == ".step" else suffix):
            raise ValueError(f"{p}: the file name must end in {suffix}")
    with _Gmsh() as gmsh:
        vol, spline = _build(gmsh, x, d, w)
        bbox = gmsh.model.getBoundingBox(3, vol)
        xy = _unique_float32(_samples(gmsh, spline, x.size, tol,
                                      None if stl_size_mm is None else float(stl_size_mm)))
        verts, tri = _layer_triangles(xy, w)
        step = _step_bytes(gmsh)
    with _target(step_path) as step_tmp:  # both complete before either is renamed into place
        _write_blocks(step_tmp, [step])
        with _target(stl_path) as stl_tmp:
            _write_blocks(stl_tmp, _stl_blocks(verts, tri))
    xs, ys = xy[:, 0], xy[:, 1]
    area = float(np.sum((xs[1:] - xs[:-1]) * (ys[1:] + ys[:-1])) / 2)
    e = stl_estimate(len(xy))
    return dict(volume_mm3=w * area, bbox_mm=[float(b) for b in bbox], stl_triangles=e["triangles"],
                stl_samples=e["samples"], stl_file_mb=e["file_mb"], chord_tol_mm=tol,
                stl_size_mm=float(np.diff(xs).max()))


# -- reading back ----------------------------------------------------------------------------

def read_stl(path) -> dict:
    """Read an STL file (binary, or ASCII) as a slicer does: no re-orientation; vertices with
    the same coordinates are one vertex. Returns ``triangles``, ``bbox_mm``, ``closed`` (every
    undirected edge in exactly two triangles), ``oriented`` (every directed edge exactly once:
    the neighbours agree on the winding), ``volume_mm3`` (the divergence theorem over the
    triangles as wound: the enclosed volume if closed and oriented, positive if the normals
    point outward), ``outward`` (closed, oriented and volume > 0), ``normals_disagree`` (facet
    normals that point against their winding; zero normals are allowed), ``degenerate``
    (triangles of zero area), ``open_edges``, ``misoriented_edges`` and ``format``. Memory:
    about 300 bytes a triangle."""
    data = Path(path).read_bytes()
    binary = len(data) >= 84 and len(data) == 84 + 50 * struct.unpack_from("<I", data, 80)[0]
    if binary:
        rec = np.frombuffer(data, _FACET, offset=84)
        v = rec["v"].astype(np.float64)
        normal = rec["n"].astype(np.float64)
        raw = rec["v"].reshape(-1, 3) + np.float32(0)  # a copy, -0 made +0
    elif data.lstrip()[:5].lower() == b"solid":
        text = data.decode("ascii", errors="replace")
        num = r"([-+0-9.eEinfaINFA]+)"
        normal = np.array(re.findall(rf"facet\s+normal\s+{num}\s+{num}\s+{num}", text), dtype=float).reshape(-1, 3)
        v = np.array(re.findall(rf"vertex\s+{num}\s+{num}\s+{num}", text), dtype=float).reshape(-1, 3, 3)
        if len(v) != len(normal):
            raise ValueError(f"{path}: an ASCII STL with {len(normal)} facets and {len(v)} vertex triples")
        raw = v.reshape(-1, 3) + 0.0
    else:
        raise ValueError(f"{path}: neither a binary STL (84 + 50 n bytes) nor an ASCII one ('solid ...')")
    nt = len(v)
    if nt == 0:
        raise ValueError(f"{path}: an STL without triangles")
    key = np.ascontiguousarray(raw).view(np.dtype((np.void, raw.dtype.itemsize * 3))).ravel()
    _, vid = np.unique(key, return_inverse=True)
    t = vid.reshape(-1, 3).astype(np.int64)
    nv = int(t.max()) + 1
    a, b = t.ravel(), t[:, [1, 2, 0]].ravel()
    directed = a * nv + b
    undirected = np.minimum(a, b) * nv + np.maximum(a, b)
    _, counts = np.unique(undirected, return_counts=True)
    _, dcounts = np.unique(directed, return_counts=True)
    lo, hi = v.reshape(-1, 3).min(axis=0), v.reshape(-1, 3).max(axis=0)
    c = (v - (lo + hi) / 2).transpose(1, 0, 2)  # about the box's centre: less cancellation
    cross = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    volume = float(np.einsum("ij,ij->i", c[0], np.cross(c[1], c[2])).sum() / 6.0)
    closed = bool(np.all(counts == 2))
    oriented = bool(closed and np.all(dcounts == 1))
    return dict(format="binary" if binary else "ascii", triangles=int(nt), vertices=nv,
                bbox_mm=[*map(float, lo), *map(float, hi)], closed=closed, oriented=oriented,
                open_edges=int(np.sum(counts != 2)), misoriented_edges=int(np.sum(dcounts > 1)),
                volume_mm3=volume, outward=bool(oriented and volume > 0),
                normals_disagree=int(np.sum(np.einsum("ij,ij->i", normal, cross) < 0)),
                degenerate=int(np.sum(~np.any(cross != 0, axis=1))))


def _step_mesh(gmsh, size):
    """A structured surface mesh of the solid read back, whose size does not grow with the
    width (nor with any extent but the curves' lengths): a straight curve in one segment, a
    curved one in segments of at most ``size``, the two opposite curves of each four-sided face
    with the same count (a face's curves are opposite if they share no point), and every
    four-sided face transfinite: the extruded layer's faces become strips of two triangles per
    segment, as the STL. A face of another shape is meshed by gmsh's MeshAdapt at ``size``.
    Refused above 2e6 estimated triangles."""
    model = gmsh.model
    ends = {c: frozenset(t for _, t in model.getBoundary([(1, c)], oriented=False)) for _, c in model.getEntities(1)}
    nodes = {c: 2 if model.getType(1, c) == "Line" else max(2, math.ceil(model.occ.getMass(1, c) / size) + 1)
             for c in ends}
    faces = {s: sorted({abs(t) for _, t in model.getBoundary([(2, s)], oriented=False)})
             for _, s in model.getEntities(2)}
    pairs = []
    for s, cs in faces.items():
        if len(cs) == 4:
            pairs += [(p, q) for i, p in enumerate(cs) for q in cs[i + 1:] if not ends[p] & ends[q]]
    for _ in range(len(nodes) + 1):  # equal counts on opposite curves: the largest, passed on
        changed = False
        for p, q in pairs:
            if nodes[p] != nodes[q]:
                nodes[p] = nodes[q] = max(nodes[p], nodes[q])
                changed = True
        if not changed:
            break
    estimate = 0.0
    for c, k in nodes.items():
        model.mesh.setTransfiniteCurve(c, k)
    for s, cs in faces.items():
        if len(cs) == 4 and sum(1 for p, q in pairs if p in cs and q in cs) == 2:
            model.mesh.setTransfiniteSurface(s)
            n = sorted(nodes[c] for c in cs)
            estimate += 2 * (n[0] - 1) * (n[-1] - 1)
        else:  # MeshAdapt: gmsh's Delaunay meshers took 10 times longer next to a 1000-pole spline
            model.mesh.setAlgorithm(2, s, 1)
            estimate += 2.5 * model.occ.getMass(2, s) / size ** 2 + sum(nodes[c] for c in cs)
    if estimate > 2e6:
        raise ValueError(f"read_back: the STEP's check mesh would have about {estimate:.3g} triangles (> 2e6) at "
                         f"step_size_mm = {size:g}: give a larger step_size_mm")
    gmsh.option.setNumber("Mesh.MeshSizeMax", size)
    gmsh.option.setNumber("Mesh.MeshSizeMin", size / 100)
    gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
    model.mesh.generate(2)


def _mesh_volume(gmsh) -> dict:
    """The enclosed volume (divergence theorem over the oriented triangles) and bounding box
    of the current model's surface mesh."""
    node_tags, coords, _ = gmsh.model.mesh.getNodes()
    xyz = coords.reshape(-1, 3)
    index = {int(t): i for i, t in enumerate(node_tags)}
    tri = []
    for etype, _, enodes in zip(*gmsh.model.mesh.getElements(2)):
        if etype == 2:  # 3-node triangles
            tri.append(np.array([index[int(n)] for n in enodes]).reshape(-1, 3))
    pts, t = _oriented(xyz, np.concatenate(tri))
    a, b, c = pts[t[:, 0]], pts[t[:, 1]], pts[t[:, 2]]
    return dict(volume_mm3=float(abs(np.einsum("ij,ij->i", a, np.cross(b, c)).sum()) / 6.0),
                bbox_mm=[*map(float, xyz.min(axis=0)), *map(float, xyz.max(axis=0))], triangles=int(t.shape[0]))


def read_back(step_path, stl_path, *, step_size_mm=None) -> dict:
    """Re-open the two files and measure them.

    STL (:func:`read_stl`, read as it is, never re-oriented): ``stl_volume_mm3`` (the signed
    divergence-theorem volume as wound: the enclosed volume only if ``stl_oriented`` and
    ``stl_outward``), ``stl_bbox_mm``, ``stl_triangles``, ``stl_closed``, ``stl_oriented``,
    ``stl_outward``, ``stl_normals_disagree``, ``stl_degenerate``.

    STEP (gmsh, OpenCASCADE): ``step_bbox_mm``, ``step_volume_mm3`` (the divergence theorem over
    a structured surface mesh of the solid read back, :func:`_step_mesh`: the curved curves in
    segments of at most ``step_size_mm``, default a four-hundredth of the solid's larger extent
    in x and y, the straight ones in one, so its size does not depend on the width) and
    ``step_triangles``. OpenCASCADE's own mass (``step_occ_mass_mm3``) is reported too, but it
    is not the check: on a designed layer with 1000 spline points it came out 3-6 % too large
    while both meshes of the same surfaces agree with the profile to 1e-4."""
    out = {}
    with _Gmsh() as gmsh:
        tags = gmsh.model.occ.importShapes(str(step_path))
        gmsh.model.occ.synchronize()
        vols = [t for dim, t in tags if dim == 3]
        if len(vols) != 1:
            raise RuntimeError(f"{step_path}: {len(vols)} solids, expected one")
        out["step_occ_mass_mm3"] = float(gmsh.model.occ.getMass(3, vols[0]))
        box = [float(b) for b in gmsh.model.getBoundingBox(3, vols[0])]
        out["step_bbox_mm"] = box
        size = max(box[3] - box[0], box[4] - box[1]) / 400 if step_size_mm is None else float(step_size_mm)
        _step_mesh(gmsh, size)
        m = _mesh_volume(gmsh)
        out["step_volume_mm3"], out["step_triangles"] = m["volume_mm3"], m["triangles"]
    s = read_stl(stl_path)
    out.update(stl_volume_mm3=s["volume_mm3"], stl_bbox_mm=s["bbox_mm"], stl_triangles=s["triangles"],
               stl_closed=s["closed"], stl_oriented=s["oriented"], stl_outward=s["outward"],
               stl_normals_disagree=s["normals_disagree"], stl_degenerate=s["degenerate"])
    return out


def _oriented(xyz, tri):
    """(points, triangles) of a closed surface mesh (gmsh's of the STEP solid: its faces are
    wound each its own way): the triangles turned so that every edge is met once in each
    direction (then the divergence theorem gives the enclosed volume). Vertices with the same
    coordinates are one vertex. Raises if the surface is not closed (an edge not shared by
    exactly two triangles) or not orientable."""
    from collections import deque
    _, first, inv = np.unique(np.round(xyz, 9), axis=0, return_index=True, return_inverse=True)
    pts = xyz[first]
    t = inv.reshape(-1)[tri].copy()
    edges = {}
    for k, (a, b, c) in enumerate(t):
        for u, v in ((a, b), (b, c), (c, a)):
            edges.setdefault((min(u, v), max(u, v)), []).append(k)
    bad = [e for e, ks in edges.items() if len(ks) != 2]
    if bad:
        raise RuntimeError(f"the surface mesh is not closed: {len(bad)} edge(s) not shared by two triangles")

    def directed(k):
        a, b, c = t[k]
        return {(a, b), (b, c), (c, a)}
    seen = np.zeros(len(t), bool)
    for start in range(len(t)):
        if seen[start]:
            continue
        seen[start] = True
        queue = deque([start])
        while queue:
            k = queue.popleft()
            dk = directed(k)
            for u, v in dk:
                for j in edges[(min(u, v), max(u, v))]:
                    if j == k:
                        continue
                    if (u, v) in directed(j):  # the same direction: turn j
                        if seen[j]:
                            raise RuntimeError("the surface mesh is not orientable")
                        t[j] = t[j][[0, 2, 1]]
                    if not seen[j]:
                        seen[j] = True
                        queue.append(j)
    return pts, t


# -- a device's design (ehd_reduced design DEVICE.toml --out DIR) ------------------------------

def device_layer(directory, width_mm=None):
    """The layer of an ``ehd_reduced design`` (or ``predict``) output directory: its
    ``layer.csv`` (x_mm from the inlet, thickness_mm) and the full width from ``design.json``
    (the device's channel width, 2W). The slit (width = "inf") has no width: ``width_mm`` is then
    required; with a finite width ``width_mm`` overrides it (a layer wider than the channel).

    Returns (x_mm, delta_mm, width_mm, info): info has the directory, the device file, the kind
    and where the width came from. A directory without those files, or a design.json that is
    not a device's, is refused (ValueError naming the file)."""
    import json

    from ehd_reduced.device_design import read_layer_csv

    d = Path(directory)
    js, csv = d / "design.json", d / "layer.csv"
    for f in (js, csv):
        if not f.is_file():
            raise ValueError(f"{d}: not an ehd_reduced design output directory: {f.name} is missing (python3 -m "
                             "ehd_reduced design DEVICE.toml --out DIR writes design.json and layer.csv)")
    try:
        rec = json.loads(js.read_text())
        derived = rec["device"]["derived"]
        w_half = derived["W_m"]
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{js}: not a device's design.json (no device.derived.W_m: {exc})") from None
    slit = w_half in ("inf", None) or not math.isfinite(float(w_half))
    if slit:
        if width_mm is None:
            raise ValueError(f"{js}: the device is the 2D slit (width = \"inf\"): it has no width; give the "
                             "layer's full width in mm with --width-mm (width_mm)")
        width, source = width_mm, "--width-mm (the device is the slit)"
    elif width_mm is None:
        width, source = 2e3 * float(w_half), "the device's channel width (2W)"
    else:
        width, source = width_mm, f"--width-mm (the device's channel width is {2e3 * float(w_half):g} mm)"
    x_m, t_m = read_layer_csv(csv)
    info = dict(directory=str(d), device=rec["device"].get("source"), kind=rec.get("kind"), width_from=source,
                layer_csv=str(csv))
    return 1e3 * x_m, 1e3 * t_m, width, info


def export_device(directory, *, out=None, width_mm=None, chord_tol_mm=None) -> dict:
    """The STEP and STL (mm) of a device design's layer (:func:`device_layer`), written into
    ``out`` (default: the design's directory itself) as ``layer.step``, ``layer.stl`` and
    ``cad.json``: built and read back (:func:`read_back`; the STL must be closed, consistently
    and outward wound) in a scratch directory beside the target, then moved into place (an
    export that fails leaves the directory as it was). x runs from the inlet (0) to the
    outlet, y = 0 is the face that lines the channel, z across the full width. Returns the
    record written to cad.json."""
    import json
    import time

    from ehd_reduced._io import json_text

    t0 = time.perf_counter()
    x, delta, width, info = device_layer(directory, width_mm)
    _check(x, delta, width, chord_tol_mm)  # before anything is written
    target = Path(directory if out is None else out)
    target.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=".ehd-cad-", dir=target) as scratch:
        s = Path(scratch)
        res = export_layer(x, delta, width, s / "layer.step", s / "layer.stl", chord_tol_mm=chord_tol_mm)
        back = read_back(s / "layer.step", s / "layer.stl")
        bad = [k for k in ("stl_closed", "stl_oriented", "stl_outward") if not back[k]]
        bad += [k for k in ("stl_normals_disagree", "stl_degenerate") if back[k]]
        if bad:
            raise RuntimeError(f"{target / 'layer.stl'}: the STL written fails its read-back ({', '.join(bad)}): "
                               f"{back}; not kept")
        trapezoid = float(width * np.sum(np.diff(x) * (delta[1:] + delta[:-1]) / 2))
        record = dict(**info, width_mm=float(width), length_mm=float(x[-1] - x[0]),
                      max_thickness_mm=float(delta.max()), min_thickness_mm=float(delta.min()),
                      trapezoid_volume_mm3=trapezoid, **res, read_back=back,
                      step_volume_difference=back["step_volume_mm3"] / trapezoid - 1,
                      stl_volume_difference=back["stl_volume_mm3"] / trapezoid - 1,
                      time_s=time.perf_counter() - t0,
                      note="mm; x from the inlet (0) to the outlet, y = 0 the face that lines the channel, y = "
                           "Delta(x) the face bonded to the platform (the mould's profile), z across the full "
                           "width; the STL is binary, its triangles wound counter-clockwise seen from outside")
        (s / "cad.json").write_text(json_text(record))
        for name in ("layer.step", "layer.stl", "cad.json"):
            os.replace(s / name, target / name)
    json.loads((target / "cad.json").read_text())
    return record


def device_main(argv=None) -> int:
    """``python3 -m geo cad DIR [--out OUT] [--width-mm MM] [--chord-tol-mm MM]``: the layer of
    an ``ehd_reduced design`` output directory DIR as layer.step, layer.stl and cad.json (in DIR,
    or OUT). Exit 0; 2 refused before anything is written (not a design directory, the slit
    without --width-mm, a width or profile OpenCASCADE cannot build); 1 it ran and failed."""
    import argparse
    import sys

    from ehd_reduced import cmdline

    from .parallel import main as guarded

    p = cmdline.ArgumentParser(prog="python -m geo cad", description=device_main.__doc__.split("\n\n")[0])
    p.add_argument("directory", help="an ehd_reduced design output directory (design.json, layer.csv)")
    p.add_argument("--out", default=None, help="where to write layer.step, layer.stl, cad.json (default: DIR)")
    p.add_argument("--width-mm", type=float, default=None,
                   help="the layer's full width in mm (default: the device's channel width; required for the slit)")
    p.add_argument("--chord-tol-mm", type=float, default=None, metavar="MM",
                   help="the STL's largest distance from the profile curve (default: 1e-3 mm, or a thousandth "
                        "of the thinnest point if smaller; at least 1e-6)")
    args = p.parse_args(sys.argv[2:] if argv is None else argv)

    def run():
        try:
            rec = export_device(args.directory, out=args.out, width_mm=args.width_mm, chord_tol_mm=args.chord_tol_mm)
        except ValueError as exc:
            cmdline.error(exc)
            return cmdline.EXIT_REFUSED
        except RuntimeError as exc:
            cmdline.error(exc)
            return cmdline.EXIT_FAILED
        except OSError as exc:
            cmdline.error(f"{exc.filename or args.directory}: {exc.strerror or exc}")
            return cmdline.EXIT_FAILED
        out = Path(args.directory if args.out is None else args.out)
        print(f"{out}: layer.step, layer.stl ({rec['stl_triangles']} triangles, {rec['length_mm']:g} x "
              f"{rec['width_mm']:g} mm, {rec['min_thickness_mm']:.4g} to {rec['max_thickness_mm']:.4g} mm thick; "
              f"STEP {rec['read_back']['step_volume_mm3']:.6g} mm^3, width x trapezoid of layer.csv "
              f"{rec['trapezoid_volume_mm3']:.6g} mm^3), cad.json, {rec['time_s']:.1f} s")
        return 0
    return guarded(run, prog="geo cad")
