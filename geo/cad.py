"""Fabrication files of a profiled layer: a STEP solid (gmsh's OpenCASCADE kernel) and an STL
surface, in millimetres.

The layer is the solid between its flat face y = 0 (the face that lines the channel) and the
profiled face y = Delta(x) (the face bonded to the platform: the profile a mould is machined or
printed to), for -L <= x <= L and the full width -W <= z <= W (not the half domain of the
simulations). The profile is a cubic B-spline with the given points as its control points
(OpenCASCADE; it passes through the end points): it stays in their convex hull, so it never
overshoots the points (an interpolating spline can, next to a steep rise), and it departs from
their polyline by O(h^2 Delta''), 6e-5 of the volume for a designed 1001-point profile. The end
faces x = +-L and the side faces z = +-W are planes.

``export_layer`` checks its input before it writes anything and writes each file beside its
target and renames it into place (an interrupted export leaves the previous files). ``read_back``
re-opens the files with gmsh and measures them (volume, bounding box): the check a user, or a
test, makes that the files hold the designed layer.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ehd_reduced._io import atomic_path


def _check(x_mm, delta_mm, width_mm):
    x = np.asarray(x_mm, dtype=float)
    d = np.asarray(delta_mm, dtype=float)
    if x.ndim != 1 or x.size < 2 or d.shape != x.shape:
        raise ValueError(f"x_mm and delta_mm must be 1-D of the same length >= 2; got shapes {x.shape}, {d.shape}")
    if not (np.all(np.isfinite(x)) and np.all(np.diff(x) > 0)):
        raise ValueError("x_mm must be finite and strictly increasing")
    if not (np.all(np.isfinite(d)) and np.all(d > 0)):
        i = int(np.argmin(np.where(np.isfinite(d), d, -np.inf)))
        raise ValueError(f"delta_mm must be finite and > 0 (a layer of positive thickness); got {d[i]!r} at "
                         f"x = {x[i]:.6g} mm")
    w = float(width_mm)
    if not (np.isfinite(w) and w > 0):
        raise ValueError(f"width_mm (the layer's full width 2W, mm) must be finite and > 0; got {width_mm!r}")
    return x, d, w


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
    occ = gmsh.model.occ
    top = [occ.addPoint(xi, di, -w / 2) for xi, di in zip(x, d)]
    b0, b1 = occ.addPoint(x[0], 0.0, -w / 2), occ.addPoint(x[-1], 0.0, -w / 2)
    curves = [occ.addLine(b0, b1), occ.addLine(b1, top[-1]), occ.addBSpline(top[::-1], degree=3), occ.addLine(top[0], b0)]
    face = occ.addPlaneSurface([occ.addCurveLoop(curves)])
    out = occ.extrude([(2, face)], 0.0, 0.0, w)
    occ.synchronize()
    vols = [t for dim, t in out if dim == 3]
    if len(vols) != 1:
        raise RuntimeError(f"the layer's extrusion gave {len(vols)} volumes, not one")
    return vols[0]


def export_layer(x_mm, delta_mm, width_mm, step_path, stl_path, *, stl_size_mm=None) -> dict:
    """Write the layer (profile Delta(x) in mm on x in mm, full width ``width_mm``) as STEP and
    STL. ``stl_size_mm``: the STL's largest triangle (default: a twentieth of the layer's length
    or width, whichever is smaller; the triangles shrink where the profile curves, 24 per turn).
    Returns the solid's volume (mm^3) and bounding box (mm) as OpenCASCADE measures them."""
    x, d, w = _check(x_mm, delta_mm, width_mm)
    size = float(min(x[-1] - x[0], w) / 20 if stl_size_mm is None else stl_size_mm)
    if not (np.isfinite(size) and size > 0):
        raise ValueError(f"stl_size_mm must be finite and > 0; got {stl_size_mm!r}")
    step_path, stl_path = Path(step_path), Path(stl_path)
    for p, suffix in ((step_path, ".step"), (stl_path, ".stl")):
        if p.suffix.lower() not in (suffix, ".stp" if suffix == ".step" else suffix):
            raise ValueError(f"{p}: the file name must end in {suffix} (gmsh writes by extension)")
    with _Gmsh() as gmsh:
        vol = _build(gmsh, x, d, w)
        bbox = gmsh.model.getBoundingBox(3, vol)
        with atomic_path(step_path) as tmp:  # a temporary name with the same extension, beside it
            gmsh.write(tmp)
        _surface_mesh(gmsh, size)
        volume = _mesh_volume(gmsh)["volume_mm3"]
        with atomic_path(stl_path) as tmp:
            gmsh.write(tmp)
    return dict(volume_mm3=float(volume), bbox_mm=[float(b) for b in bbox], stl_size_mm=size)


def _surface_mesh(gmsh, size):
    gmsh.option.setNumber("Mesh.MeshSizeMax", size)
    gmsh.option.setNumber("Mesh.MeshSizeMin", size / 100)
    gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 24)
    gmsh.model.mesh.generate(2)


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
    """Re-open the two files with gmsh: the STEP solid's bounding box (OpenCASCADE) and volume,
    and the STL surface's enclosed volume and bounding box. Both volumes are the divergence
    theorem over oriented triangles: the STEP's of a fresh surface mesh of the solid read back
    (triangles of at most ``step_size_mm``, default a fortieth of the solid's smaller extent
    in x and z, shrinking where it curves). OpenCASCADE's own mass (``step_occ_mass_mm3``) is
    reported too, but it is not the check: on a designed layer with 1000 spline points it came
    out 3-6 % too large while both meshes of the same surfaces agree with the profile to 1e-4."""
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
        size = min(box[3] - box[0], box[5] - box[2]) / 40 if step_size_mm is None else step_size_mm
        _surface_mesh(gmsh, size)
        out["step_volume_mm3"] = _mesh_volume(gmsh)["volume_mm3"]
    with _Gmsh() as gmsh:
        gmsh.merge(str(stl_path))
        m = _mesh_volume(gmsh)
        out["stl_volume_mm3"], out["stl_bbox_mm"], out["stl_triangles"] = m["volume_mm3"], m["bbox_mm"], m["triangles"]
    return out


def _oriented(xyz, tri):
    """(points, triangles) of a closed surface: the triangles turned so that every edge is met once in each direction
    (then the divergence theorem gives the enclosed volume). Vertices with the same coordinates
    are one vertex (an STL has no connectivity). Raises if the surface is not closed (an edge
    not shared by exactly two triangles) or not orientable."""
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
        raise RuntimeError(f"the STL surface is not closed: {len(bad)} edge(s) not shared by two triangles")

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
                            raise RuntimeError("the STL surface is not orientable")
                        t[j] = t[j][[0, 2, 1]]
                    if not seen[j]:
                        seen[j] = True
                        queue.append(j)
    return pts, t
