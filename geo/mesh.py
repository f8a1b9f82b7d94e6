"""The builder: a structured, conforming fluid + layer mesh from a sampled layer profile.

Steps (gmsh on rank 0 only, then dolfinx distributes the mesh):

1. **Nodes along x** from the fixed grading map of :mod:`geo.layout`, and the
   layer thickness Delta(x_i) = beta L xi(x_i / (kappa L)) of the scene's
   inverse-B design at every node, lifted to the thin-spot floor where needed.
2. **Columns.** For every interval [x_i, x_i+1] two quadrilateral patches are
   added with gmsh's built-in kernel: a fluid patch 0 <= y <= H and a solid
   patch H <= y <= H + Delta, whose top edge is the straight segment between
   (x_i, H + Delta_i) and (x_i+1, H + Delta_i+1). The platform is therefore
   the polyline through the sampled points: it passes through Delta(x) at
   every node (deviation zero up to round-off) and the deviation between
   nodes is the interpolation error, reported from a fine sampling. Each
   patch is transfinite (ny_fluid cells across the gap, ny_solid through the
   layer, one along x) and recombined into quadrilaterals; fluid and solid
   share the interface edge, so the mesh is conforming with shared nodes.
3. **3D**: the whole x-y mesh is extruded along z with one layer per cell
   (``heights`` from the z nodes, ``recombine=True``: hexahedra). The z nodes
   come from the two-scale edge map of :func:`geo.layout.z_nodes`: cells spread
   over the side-edge zone (a few Delta_max beside the side wall, where the
   free side face bulges and the flow crowds into the bulged edge), geometric
   ones next to the wall (``z_grading``), few in the centre (docs/mesh-study.md).
4. **Tags**: cells by patch; boundary facets classified by the coordinates of
   their mesh nodes (constant x, y or z), ids from :mod:`geo.tags`.
5. **dolfinx**: ``gmshio.model_to_mesh`` on rank 0, with the shared-facet
   ghost mode (interface integrals ``dS`` work in parallel); the measures of
   every tag are assembled and compared with exact values.

Unit
----
Coordinates are in millimetres (``unit = "mm"``, ``length_scale = 1e-3`` m per
unit). dolfinx's geometric searches use absolute tolerances near 1e-6 in
distance; in mm that is 1 nm, a ten-thousandth of H = 10 um, while in metres it
would be a tenth of H. Millimetres also keep every coordinate (L = 50, H =
0.01, Delta up to 9) within a few decades of 1.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from . import layout, tags

UNIT = "mm"
LENGTH_SCALE = 1e-3  # metres per mesh unit

log = logging.getLogger("geo")


@dataclass(frozen=True)
class Geometry:
    """A built mesh: the dolfinx mesh (fluid + solid), its tags and the mesh.json dict.

    Attributes
    ----------
    mesh : dolfinx.mesh.Mesh, coordinates in ``unit`` (x along the channel, y
        across, z the span in 3D).
    cell_tags, facet_tags : dolfinx MeshTags with the ids of :mod:`geo.tags`.
    unit : "mm"; ``length_scale`` metres per unit (1e-3).
    info : the mesh.json dictionary (the same on every rank).
    x_nodes, delta_nodes : the platform samples (unit), after the thin floor.
    z_nodes : span nodes (unit), None in 2D.
    """

    mesh: Any
    cell_tags: Any
    facet_tags: Any
    unit: str
    length_scale: float
    info: dict
    x_nodes: np.ndarray
    delta_nodes: np.ndarray
    z_nodes: np.ndarray | None = None

    def cells(self, name: str) -> np.ndarray:
        """Local cell indices of region ``name`` ("fluid" or "solid")."""
        tid = tags.id_of(name)
        if name not in tags.CELLS:
            raise ValueError(f"{name!r} is a facet region, not a cell region; cell regions: {', '.join(tags.CELLS)}")
        return self.cell_tags.find(tid)

    def facets(self, name: str) -> np.ndarray:
        """Local facet indices of region ``name``; ValueError if unknown or absent from this mesh."""
        tid = tags.id_of(name)
        if name not in tags.FACETS:
            raise ValueError(f"{name!r} is a cell region, not a facet region; facet regions: {', '.join(tags.FACETS)}")
        if name not in self.info["tags"]:
            raise ValueError(f"region {name!r} is not in this mesh (dimension {self.info['dimension']}, "
                             f"symmetry {self.info.get('symmetry')}); present: {', '.join(self.info['tags'])}")
        return self.facet_tags.find(tid)


def build(scene, level: str | None = None, comm=None, msh_path=None) -> Geometry:
    """Build the mesh of a scene at a mesh level (default: the scene's level).

    Parameters
    ----------
    scene : geo.scene.Scene
    level : "coarse" | "medium" | "fine" | "finer" | "finest"
    comm : MPI communicator (default COMM_WORLD); gmsh runs on its rank 0.
    msh_path : if given, rank 0 also writes the gmsh mesh there (.msh).
    """
    from mpi4py import MPI

    comm = MPI.COMM_WORLD if comm is None else comm
    level = scene.mesh.level if level is None else level
    counts = scene.mesh.counts(level)
    t0 = time.perf_counter()
    s = 1.0 / LENGTH_SCALE
    L, H = scene.L * s, scene.H * s

    def exact(x_mm):  # Delta(x) in mm of x in mm, from the design
        return scene.delta(np.asarray(x_mm) * LENGTH_SCALE) * s

    # The design and the node placement are deterministic; rank 0 computes them once.
    payload = None
    if comm.rank == 0:
        try:
            xn = x_nodes(scene, counts)
            payload = ("ok", xn, exact(xn), time.perf_counter() - t0)
        except ValueError as exc:
            payload = ("error", str(exc))
    payload = comm.bcast(payload, root=0)
    if payload[0] == "error":
        raise ValueError(payload[1])
    _, xn, raw, t_design = payload
    z = _z_nodes(scene, counts)
    meta = dict(scene=scene.to_dict(), case=scene.case.name, system=scene.case.system, level=level,
                counts={k: v for k, v in vars(counts).items() if v is not None},
                design=dict(beta=scene.beta, kappa=scene.kappa, p0_bar=scene.design().p0_bar,
                            Delta_max_m=scene.Delta_max, regularisation=list(scene.design().regularisation)),
                SI=dict(L=scene.L, H=scene.H, W=scene.W, E=scene.E, nu=scene.nu, mu=scene.mu, rho=scene.rho,
                        Q=scene.Q, p0=scene.p0))
    geom = build_samples(xn, raw, L=L, H=H, z=z, ny_fluid=counts.ny_fluid, ny_solid=counts.ny_solid,
                         thin_floor=scene.mesh.thin_floor, comm=comm, exact=exact, msh_path=msh_path, meta=meta,
                         delta_max=scene.Delta_max * s)
    geom.info["timing"]["design_s"] = t_design
    geom.info["level_summary"] = level_summary(scene, level)
    return geom


def x_nodes(scene, counts):
    """x nodes (mm) of a level: the fixed grading map of the design (layout.x_map), exact ends."""
    s = 1.0 / LENGTH_SCALE
    des = scene.design()
    L = scene.L * s
    kl = des.kappa * L
    X = layout.x_map([lambda x: des.xi_at(x / kl), lambda x: np.interp(x / kl, des.x, des.gap)],
                     -L, L, scene.mesh.x_grading)
    xn = layout.uniform_nodes(X, counts.nx)
    xn[0], xn[-1] = -L, L
    return xn


def edge_zone(scene) -> float | None:
    """The side-edge zone's length scale (mm) of the z map: the layer's largest thickness
    Delta_max. The free side face of the layer bulges, and the flow it draws into the bulged
    edge reaches a few Delta_max into the span (docs/mesh-study.md). None in 2D."""
    if scene.W is None:
        return None
    return EDGE_ZONE_FACTOR * scene.Delta_max / LENGTH_SCALE


EDGE_ZONE_FACTOR = 1.0


def _z_nodes(scene, counts):
    """z nodes (mm) of a level, None in 2D: layout.z_nodes with the scene's z_grading and the edge zone."""
    if scene.W is None:
        return None
    return layout.z_nodes(scene.W / LENGTH_SCALE, counts.nz, scene.mesh.z_grading, scene.symmetry,
                          zone=edge_zone(scene))


def level_summary(scene, level: str | None = None) -> dict:
    """How a level is built, without building it (numpy only): the cell counts, the x grading
    (shortest and longest cell), the y distribution, and in 3D the z map (its wall cell, the
    edge zone and how many cells lie in it). Lengths in mm."""
    level = scene.mesh.level if level is None else level
    c = scene.mesh.counts(level)
    x = x_nodes(scene, c)
    dx = np.diff(x)
    out = dict(level=level, counts={k: v for k, v in vars(c).items() if v is not None},
               x=dict(grading=scene.mesh.x_grading, cells=int(dx.size), min_mm=float(dx.min()), max_mm=float(dx.max())),
               y=dict(fluid=f"{c.ny_fluid} uniform cells across H", solid=f"{c.ny_solid} uniform cells through Delta(x)"))
    z = _z_nodes(scene, c)
    if z is not None:
        W = float(z[-1])
        dz = np.diff(z[z >= 0])
        zone = edge_zone(scene)
        s_mid = W - 0.5 * (z[z >= 0][1:] + z[z >= 0][:-1])
        out["z"] = dict(grading=scene.mesh.z_grading, zone_mm=zone, cells=int(dz.size), wall_mm=float(dz[-1]),
                        min_mm=float(dz.min()), max_mm=float(dz.max()),
                        cells_in_zone=None if zone is None else int(np.count_nonzero(s_mid < layout.EDGE_BULK * zone)),
                        map="geometric" if zone is None else "two-scale edge map")
    return out


def build_samples(x, delta, *, L: float, H: float, z=None, ny_fluid: int, ny_solid: int, thin_floor: float = 0.01,
                  comm=None, exact: Callable | None = None, msh_path=None, meta: dict | None = None,
                  delta_max: float | None = None) -> Geometry:
    """Build the mesh from platform samples: x nodes (unit), raw thickness Delta at them (unit).

    x must run from -L to L, strictly increasing; delta finite and >= 0 (values
    below thin_floor x max are lifted to that floor). ``z``: span nodes
    (increasing; [0, W] for a half domain, [-W, W] for a full one), None for 2D.
    ``exact``: Delta as a function of x for the between-node deviation
    (default: the polyline itself). ``delta_max``: the maximum thickness the
    floor refers to (default: the largest sample). Every bad input raises ValueError naming it.
    """
    from mpi4py import MPI

    comm = MPI.COMM_WORLD if comm is None else comm
    t0 = time.perf_counter()
    profile = layout.sample_profile(x, delta, thin_floor, delta_max)
    x = profile.x
    if abs(x[0] + L) > 1e-12 * L or abs(x[-1] - L) > 1e-12 * L:
        raise ValueError(f"x samples must run from -L = {-L!r} to L = {L!r}; got {x[0]!r} .. {x[-1]!r}")
    if not (math.isfinite(H) and H > 0):
        raise ValueError(f"H must be a finite number > 0; got {H!r}")
    for name, n in (("ny_fluid", ny_fluid), ("ny_solid", ny_solid)):
        layout._count(name, n)
    dim = 2 if z is None else 3
    symmetry = False
    if z is not None:
        z = np.asarray(z, dtype=float)
        if z.ndim != 1 or z.size < 2 or not np.all(np.isfinite(z)) or np.any(np.diff(z) <= 0):
            raise ValueError(f"z nodes must be a finite, strictly increasing 1-D array of >= 2 points; got {z!r}")
        if abs(z[0]) < 1e-12 * z[-1]:
            symmetry = True
        elif abs(z[0] + z[-1]) > 1e-9 * z[-1]:
            raise ValueError(f"z nodes must span [0, W] or [-W, W]; got {z[0]!r} .. {z[-1]!r}")
    if profile.count:
        msg = (f"thin spots: {profile.count} node(s) with Delta below the floor {profile.floor:.4g} {UNIT} "
               f"({thin_floor:g} of max) lifted to it, at x in "
               + ", ".join(f"[{a:.4g}, {b:.4g}]" for a, b in profile.ranges) + f" {UNIT}")
        if comm.rank == 0:
            log.warning(msg)

    result = None
    if comm.rank == 0:
        try:
            result = ("ok", _gmsh_build(profile, H, z, ny_fluid, ny_solid, msh_path))
        except Exception as exc:  # a gmsh failure must not leave the other ranks waiting
            result = ("error", f"{type(exc).__name__}: {exc}")
    status = comm.bcast(None if result is None else result[0], root=0)
    if status == "error":
        if comm.rank == 0:
            _finalize()
        raise RuntimeError(f"gmsh failed: {result[1] if comm.rank == 0 else 'see rank 0'}")
    t_gmsh = time.perf_counter() - t0
    gm = result[1] if comm.rank == 0 else None

    import gmsh
    from dolfinx.io import gmshio
    from dolfinx.mesh import GhostMode, create_cell_partitioner

    t1 = time.perf_counter()
    try:
        msh, cell_tags, facet_tags = gmshio.model_to_mesh(
            gmsh.model, comm, 0, gdim=dim, partitioner=create_cell_partitioner(GhostMode.shared_facet))
    finally:
        if comm.rank == 0:
            _finalize()
    t_dist = time.perf_counter() - t1
    cell_tags.name, facet_tags.name = "cells", "facets"
    gm = comm.bcast(gm, root=0)

    info = _info(msh, cell_tags, facet_tags, profile, thin_floor, L, H, z, dim, symmetry, exact, gm, meta)
    info["timing"] = comm.bcast(dict(gmsh_s=t_gmsh, distribute_s=t_dist,
                                     measure_s=time.perf_counter() - t1 - t_dist, ranks=comm.size), root=0)
    info["clamped"] = profile.report(UNIT)
    return Geometry(mesh=msh, cell_tags=cell_tags, facet_tags=facet_tags, unit=UNIT, length_scale=LENGTH_SCALE,
                    info=info, x_nodes=profile.x.copy(), delta_nodes=profile.delta.copy(),
                    z_nodes=None if z is None else z.copy())


_STARTED_GMSH = []


def _finalize():
    import gmsh

    if _STARTED_GMSH and gmsh.isInitialized():
        gmsh.finalize()
        _STARTED_GMSH.clear()


def _gmsh_build(profile, H, z, ny_fluid, ny_solid, msh_path):
    """Rank 0: the gmsh model with physical groups; returns the diagnostics gmsh knows best."""
    import gmsh

    if not gmsh.isInitialized():
        gmsh.initialize(interruptible=False)
        _STARTED_GMSH.append(True)
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.model.add("profiled_layer")
    g = gmsh.model.geo
    x, d = profile.x, profile.delta
    n = x.size
    z0 = 0.0 if z is None else float(z[0])
    pb = [g.addPoint(xi, 0.0, z0) for xi in x]
    pi = [g.addPoint(xi, H, z0) for xi in x]
    pp = [g.addPoint(xi, H + di, z0) for xi, di in zip(x, d)]
    bot = [g.addLine(pb[i], pb[i + 1]) for i in range(n - 1)]
    ifc = [g.addLine(pi[i], pi[i + 1]) for i in range(n - 1)]
    plt = [g.addLine(pp[i], pp[i + 1]) for i in range(n - 1)]
    vf = [g.addLine(pb[i], pi[i]) for i in range(n)]
    vs = [g.addLine(pi[i], pp[i]) for i in range(n)]
    fluid = [g.addPlaneSurface([g.addCurveLoop([bot[i], vf[i + 1], -ifc[i], -vf[i]])]) for i in range(n - 1)]
    solid = [g.addPlaneSurface([g.addCurveLoop([ifc[i], vs[i + 1], -plt[i], -vs[i]])]) for i in range(n - 1)]
    for c in bot + ifc + plt:
        g.mesh.setTransfiniteCurve(c, 2)
    for c in vf:
        g.mesh.setTransfiniteCurve(c, ny_fluid + 1)
    for c in vs:
        g.mesh.setTransfiniteCurve(c, ny_solid + 1)
    for srf in fluid + solid:
        g.mesh.setTransfiniteSurface(srf)
        g.mesh.setRecombine(2, srf)
    if z is None:
        tdim, fluid_cells, solid_cells = 2, fluid, solid
    else:
        tdim = 3
        span = float(z[-1] - z[0])
        heights = list((z[1:] - z0) / span)
        heights[-1] = 1.0
        out = g.extrude([(2, s) for s in fluid + solid], 0.0, 0.0, span, numElements=[1] * (z.size - 1),
                        heights=heights, recombine=True)
        vols = [t for (dd, t) in out if dd == 3]
        if len(vols) != 2 * (n - 1):
            raise RuntimeError(f"extrusion gave {len(vols)} volumes, expected {2 * (n - 1)}")
        fluid_cells, solid_cells = vols[: n - 1], vols[n - 1:]
    g.synchronize()
    gmsh.model.mesh.generate(tdim)

    gmsh.model.addPhysicalGroup(tdim, fluid_cells, tags.FLUID, name="fluid")
    gmsh.model.addPhysicalGroup(tdim, solid_cells, tags.SOLID, name="solid")
    groups = _classify(tdim, H, x[0], x[-1], z, profile.floor)
    for name, ents in groups.items():
        gmsh.model.addPhysicalGroup(tdim - 1, ents, tags.NAMES[name], name=name)

    # diagnostics from the gmsh mesh
    def quality(ents):
        et = [gmsh.model.mesh.getElements(tdim, e)[1] for e in ents]
        et = np.concatenate([np.concatenate(t) for t in et]) if et else np.array([])
        q = np.asarray(gmsh.model.mesh.getElementQualities(et, "minSJ"))
        return float(q.min()), int(q.size)

    qf, nf = quality(fluid_cells)
    qs, ns = quality(solid_cells)
    plat_nodes = np.concatenate([gmsh.model.mesh.getNodes(tdim - 1, e, includeBoundary=True)[1].reshape(-1, 3)
                                 for e in groups["platform"]])
    types = set()
    for e in fluid_cells + solid_cells:
        types.update(int(t) for t in gmsh.model.mesh.getElements(tdim, e)[0])
    cell_type = [gmsh.model.mesh.getElementProperties(t)[0] for t in sorted(types)]
    if msh_path is not None:
        gmsh.option.setNumber("Mesh.MshFileVersion", 4.1)
        gmsh.write(str(msh_path))
    return dict(min_sj=dict(fluid=qf, solid=qs), gmsh_cells=dict(fluid=nf, solid=ns), platform_xyz=plat_nodes,
                cell_type=cell_type, num_nodes=int(gmsh.model.mesh.getNodes()[0].size))


def _classify(tdim, H, x0, x1, z, floor):
    """Boundary entities of dimension tdim - 1 by the coordinates of their mesh nodes."""
    import gmsh

    tol = 1e-9 * max(abs(x0), abs(x1))
    groups = {name: [] for name in tags.facet_names(tdim, z is not None and abs(z[0]) < tol)}
    for _, e in gmsh.model.getEntities(tdim - 1):
        p = gmsh.model.mesh.getNodes(tdim - 1, e, includeBoundary=True)[1].reshape(-1, 3)
        lo, hi = p.min(axis=0), p.max(axis=0)
        fluid = hi[1] <= H + tol
        if hi[0] - lo[0] < tol:
            if abs(lo[0] - x0) < tol:
                groups["inlet" if fluid else "layer_inlet_end"].append(e)
            elif abs(lo[0] - x1) < tol:
                groups["outlet" if fluid else "layer_outlet_end"].append(e)
            continue  # interior column walls
        if z is not None and hi[2] - lo[2] < tol:
            if abs(lo[2] - z[-1]) < tol or abs(lo[2] + z[-1]) < tol and abs(z[0]) > tol:
                groups["fluid_side" if fluid else "solid_side"].append(e)
            elif abs(lo[2]) < tol and abs(z[0]) < tol:
                groups["fluid_symmetry" if fluid else "solid_symmetry"].append(e)
            else:
                raise RuntimeError(f"facet entity {e} at z = {lo[2]!r} is neither a side nor a symmetry plane")
            continue
        if hi[1] < tol:
            groups["bottom"].append(e)
        elif abs(lo[1] - H) < tol and abs(hi[1] - H) < tol:
            groups["interface"].append(e)
        elif lo[1] > H + 0.5 * floor:
            groups["platform"].append(e)
        else:
            raise RuntimeError(f"facet entity {e} (bounding box {lo}, {hi}) could not be classified")
    empty = [k for k, v in groups.items() if not v]
    if empty:
        raise RuntimeError(f"no facets found for {', '.join(empty)}")
    return groups


def _info(msh, cell_tags, facet_tags, profile, thin_fraction, L, H, z, dim, symmetry, exact, gm, meta):
    """The mesh.json dictionary: counts, measures against exact values, quality, platform deviation."""
    import ufl
    from dolfinx import fem

    comm = msh.comm
    tdim = msh.topology.dim
    msh.topology.create_connectivity(tdim - 1, tdim)
    one = fem.Constant(msh, 1.0)
    dx = ufl.Measure("dx", domain=msh, subdomain_data=cell_tags)
    ds = ufl.Measure("ds", domain=msh, subdomain_data=facet_tags)
    dS = ufl.Measure("dS", domain=msh, subdomain_data=facet_tags)

    def total(form):
        return comm.allreduce(fem.assemble_scalar(fem.form(form)), op=_sum())

    n_owned = msh.topology.index_map(tdim).size_local
    cells = {}
    for name, tid in tags.CELLS.items():
        idx = cell_tags.find(tid)
        cells[name] = int(comm.allreduce(int(np.count_nonzero(idx < n_owned)), op=_sum()))
    cells["total"] = int(msh.topology.index_map(tdim).size_global)

    x, d = profile.x, profile.delta
    span = 1.0 if z is None else float(z[-1] - z[0])
    nsides = 1 if symmetry else 2
    solid_area = layout.trapezoid(d, x)  # exact area of the polyline layer
    exact_fn = (lambda xs: np.interp(xs, x, d)) if exact is None else exact
    xf = np.linspace(x[0], x[-1], 200001)
    solid_cont = layout.trapezoid(np.maximum(exact_fn(xf), profile.floor), xf)
    volume = dict(fluid=total(one * dx(tags.FLUID)), solid=total(one * dx(tags.SOLID)))
    expected_volume = dict(fluid=2 * L * H * span, solid=solid_area * span)

    plat_len = float(np.sum(np.hypot(np.diff(x), np.diff(d))))
    exp_area = dict(inlet=H * span, outlet=H * span, bottom=2 * L * span, interface=2 * L * span,
                    platform=plat_len * span, layer_inlet_end=d[0] * span, layer_outlet_end=d[-1] * span)
    if dim == 3:
        exp_area.update(fluid_side=nsides * 2 * L * H, solid_side=nsides * solid_area)
        if symmetry:
            exp_area.update(fluid_symmetry=2 * L * H, solid_symmetry=solid_area)
    area = {}
    for name in exp_area:
        meas = dS if name == "interface" else ds
        area[name] = total(one * meas(tags.NAMES[name]))
    facet_counts = {}
    n_owned_f = msh.topology.index_map(tdim - 1).size_local
    for name in exp_area:
        idx = facet_tags.find(tags.NAMES[name])
        facet_counts[name] = int(comm.allreduce(int(np.count_nonzero(idx < n_owned_f)), op=_sum()))

    pxyz = gm["platform_xyz"]
    node_dev = float(np.max(np.abs(pxyz[:, 1] - H - np.maximum(exact_fn(pxyz[:, 0]), profile.floor))))
    between = layout.between_node_deviation(profile, exact_fn)
    dmax = profile.floor / thin_fraction
    present = dict(tags.CELLS)
    present.update({k: tags.NAMES[k] for k in exp_area})
    dx_cells = np.diff(x)
    info = dict(
        unit=UNIT, length_scale=LENGTH_SCALE, dimension=dim, symmetry=symmetry if dim == 3 else None,
        cell_type="quadrilateral" if dim == 2 else "hexahedron",
        L=L, H=H, W=None if z is None else float(z[-1]), Delta_max=dmax,
        cells=cells, facets=facet_counts, nodes=int(gm["num_nodes"]),
        volume=volume, expected_volume=expected_volume,
        volume_rel_error={k: abs(volume[k] - expected_volume[k]) / expected_volume[k] for k in volume},
        solid_volume_continuous=solid_cont * span,
        solid_volume_discretisation_rel=abs(solid_area - solid_cont) / solid_cont,
        area=area, expected_area=exp_area,
        area_rel_error={k: abs(area[k] - exp_area[k]) / exp_area[k] for k in area},
        min_scaled_jacobian=dict(gm["min_sj"], overall=min(gm["min_sj"].values())),
        tags=present,
        platform=dict(max_node_deviation=node_dev, max_deviation_between_nodes=between,
                      relative_between_nodes=between / dmax, description=(
                          "platform = polyline through (x_i, H + Delta(x_i)); node deviation from the mesh's platform "
                          "nodes, between-node deviation from 16 samples per segment against the design's Delta")),
        x_cells=dict(count=int(x.size - 1), min=float(dx_cells.min()), max=float(dx_cells.max())),
        z_cells=None if z is None else dict(count=int(z.size - 1), min=float(np.diff(z).min()),
                                            max=float(np.diff(z).max())),
        thin_floor=dict(fraction=profile.floor / dmax, thickness=profile.floor),
    )
    if meta:
        info.update(meta)
    try:
        import dolfinx
        import gmsh

        info["versions"] = dict(dolfinx=dolfinx.__version__, gmsh=gmsh.__version__)
    except Exception:  # pragma: no cover - informative only
        pass
    return info


def _sum():
    from mpi4py import MPI

    return MPI.SUM
