"""The fluid and solid parts' boundary facets, by the ids of :mod:`geo.tags`.

A geo mesh arrives with facet tags (:attr:`geo.mesh.Geometry.facet_tags`): the
ids of :mod:`geo.tags` on the whole mesh, the interface y = H among them (as
interior facets). :func:`transfer` carries them onto a part made by
``dolfinx.mesh.create_submesh`` (whose vertex map gives each submesh vertex its
parent vertex): a submesh facet takes the tag of the parent facet with the same
vertices. The parts' names of :mod:`geo.tags` (:func:`geo.tags.part_facets`)
then name every boundary condition and the coupling interface, in
:mod:`ehd3d.fluid`, :mod:`ehd3d.solid` and :mod:`ehd3d.problem`.

A mesh that arrives without facet tags (the unit tests' structured slabs,
``tests/fsi_meshes.py``) is tagged the same way first, by position
(:func:`tag_by_position`): every boundary but the platform is a coordinate plane
(x = -L inlet / layer inlet end, x = L outlet / layer outlet end, y = 0 bottom,
y = H interface, z = +-W sides, z = 0 symmetry plane of a half domain), split into
fluid and solid by the cell tags; the platform is the rest of the solid's
boundary. :func:`boundary_facets` is that search on a part alone (for a layer
made without the fluid, as ``ehd3d.bench`` does).
"""
from __future__ import annotations

import numpy as np
from dolfinx import mesh as dmesh

from geo import tags


def _plane(axis, value, tol):
    return lambda x: np.abs(x[axis] - value) < tol


def _n_local(msh, dim):
    im = msh.topology.index_map(dim)
    return im.size_local + im.num_ghosts


def boundary_facets(msh, *, L, H, W=None, symmetric=False, part="fluid"):
    """Facet indices (local) of each boundary of a part, by :mod:`geo.tags` name, found by
    position on the part alone; lengths in mesh units."""
    tdim = msh.topology.dim
    fdim = tdim - 1
    msh.topology.create_connectivity(fdim, tdim)
    tol = 1e-6 * H
    find = lambda marker: dmesh.locate_entities_boundary(msh, fdim, marker)
    out = {}
    if part == "fluid":
        out["inlet"] = find(_plane(0, -L, tol))
        out["outlet"] = find(_plane(0, L, tol))
        out["bottom"] = find(_plane(1, 0.0, tol))
    else:
        out["layer_inlet_end"] = find(_plane(0, -L, tol))
        out["layer_outlet_end"] = find(_plane(0, L, tol))
    out["interface"] = find(_plane(1, H, tol))
    if tdim == 3:
        side_plus = find(_plane(2, W, tol))
        if symmetric:
            out[f"{part}_side"] = side_plus
            out[f"{part}_symmetry"] = find(_plane(2, 0.0, tol))
        else:
            out[f"{part}_side"] = np.union1d(side_plus, find(_plane(2, -W, tol))).astype(np.int32)
    if part == "solid":
        ext = dmesh.exterior_facet_indices(msh.topology)
        used = np.concatenate([v for v in out.values()]) if out else np.zeros(0, np.int32)
        out["platform"] = np.setdiff1d(ext, used).astype(np.int32)
    return out


def facet_tags(msh, facets: dict, ids: dict | None = None):
    """A MeshTags object from named facet arrays; ``ids`` default: :data:`geo.tags.FACETS`.
    A facet named twice keeps the first name's id."""
    ids = tags.FACETS if ids is None else ids
    fdim = msh.topology.dim - 1
    idx = np.concatenate([np.asarray(facets[n], dtype=np.int32) for n in facets] + [np.zeros(0, np.int32)])
    val = np.concatenate([np.full(len(facets[n]), ids[n], dtype=np.int32) for n in facets] + [np.zeros(0, np.int32)])
    idx, first = np.unique(idx, return_index=True)
    return dmesh.meshtags(msh, fdim, idx.astype(np.int32), val[first])


def by_name(ft, names) -> dict:
    """The local facet indices of each region ``names`` (geo.tags names) in the MeshTags ``ft``."""
    return {n: ft.find(tags.id_of(n)) for n in names}


def tag_by_position(msh, cell_tags, *, L, H, W=None, symmetric=False, fluid_id=tags.FLUID, solid_id=tags.SOLID):
    """Facet tags with the ids of :mod:`geo.tags` for a whole mesh (fluid and solid cells
    by ``cell_tags``: ``fluid_id``, ``solid_id``) that has none, found by position (the
    module docstring). Every local facet (owned and ghost) is tagged."""
    tdim = msh.topology.dim
    fdim = tdim - 1
    msh.topology.create_connectivity(fdim, tdim)
    msh.topology.create_connectivity(tdim, fdim)
    tol = 1e-6 * H
    cell_part = np.zeros(_n_local(msh, tdim), dtype=np.int32)
    cell_part[cell_tags.indices] = cell_tags.values
    f2c = msh.topology.connectivity(fdim, tdim)
    part_of = lambda fs: np.array([cell_part[f2c.links(f)[0]] for f in fs], dtype=np.int32)
    find = lambda marker: dmesh.locate_entities(msh, fdim, marker)
    value = np.zeros(_n_local(msh, fdim), dtype=np.int32)

    fluid_cells, solid_cells = fluid_id, solid_id

    def put(fs, fluid_id, solid_id):
        p = part_of(fs)
        value[fs[p == fluid_cells]] = fluid_id
        value[fs[p == solid_cells]] = solid_id

    put(find(_plane(0, -L, tol)), tags.INLET, tags.LAYER_INLET_END)
    put(find(_plane(0, L, tol)), tags.OUTLET, tags.LAYER_OUTLET_END)
    value[find(_plane(1, 0.0, tol))] = tags.BOTTOM
    value[find(_plane(1, H, tol))] = tags.INTERFACE
    if tdim == 3:
        put(find(_plane(2, W, tol)), tags.FLUID_SIDE, tags.SOLID_SIDE)
        if symmetric:
            put(find(_plane(2, 0.0, tol)), tags.FLUID_SYMMETRY, tags.SOLID_SYMMETRY)
        else:
            put(find(_plane(2, -W, tol)), tags.FLUID_SIDE, tags.SOLID_SIDE)
    # the platform: the rest of the (owned) exterior facets, where a solid cell meets them
    ext = dmesh.exterior_facet_indices(msh.topology)
    ext = ext[value[ext] == 0]
    value[ext[part_of(ext) == solid_cells]] = tags.PLATFORM
    value = _share(msh, fdim, value)  # every local copy of a facet (owned or ghost) carries its tag
    idx = np.flatnonzero(value).astype(np.int32)
    return dmesh.meshtags(msh, fdim, idx, value[idx])


def _share(msh, dim, value):
    """Tag values of the local entities of dimension ``dim`` made the same on every rank that
    holds an entity: a rank's tag reaches the entity's owner (the ids are positive; every
    tagged copy carries the same one) and from there every ghost copy."""
    from dolfinx import la
    im = msh.topology.index_map(dim)
    n = im.size_local
    total, count = la.vector(im, 1, dtype=np.float64), la.vector(im, 1, dtype=np.float64)
    total.array[:] = value
    count.array[:] = value > 0
    total.scatter_reverse(la.InsertMode.add)
    count.scatter_reverse(la.InsertMode.add)
    owned = np.where(count.array[:n] > 0, total.array[:n] / np.maximum(count.array[:n], 1.0), 0.0)
    total.array[:n] = owned
    total.scatter_forward()
    return np.rint(total.array).astype(np.int32)


def _vertex_keys(msh, facets, vertex_map=None):
    """Each facet's sorted vertices (parent numbering through ``vertex_map``), one row each."""
    fdim = msh.topology.dim - 1
    msh.topology.create_connectivity(fdim, 0)
    c = msh.topology.connectivity(fdim, 0)
    nv = c.offsets[1] - c.offsets[0] if c.offsets.size > 1 else 0
    v = c.array.reshape(-1, nv)[facets] if nv else np.zeros((0, 0), np.int32)
    if vertex_map is not None:
        v = np.asarray(vertex_map)[v]
    return np.sort(v, axis=1)


def transfer(parent, parent_tags, sub, vertex_map, names, part):
    """The facet tags of a part ``sub`` (from ``create_submesh(parent, tdim, cells)``, with
    its vertex map) for the regions ``names`` of ``part`` ("fluid" or "solid"): each owned
    facet of ``sub`` takes the tag of the parent facet with the same vertices (the parent's
    tags are first shared among the ranks that hold a facet). RuntimeError naming a region
    that has no facet on the part."""
    fdim = parent.topology.dim - 1
    parent.topology.create_connectivity(fdim, 0)
    sub.topology.create_connectivity(fdim, 0)
    sub.topology.create_connectivity(fdim, fdim + 1)  # for the boundary conditions' dof search
    wanted = np.array([tags.id_of(n) for n in names], dtype=np.int32)
    value = np.zeros(_n_local(parent, fdim), dtype=np.int32)
    keep = np.isin(parent_tags.values, wanted)
    value[parent_tags.indices[keep]] = parent_tags.values[keep]
    value = _share(parent, fdim, value)
    pf = np.flatnonzero(value).astype(np.int32)
    pkeys = _vertex_keys(parent, pf)
    s_owned = sub.topology.index_map(fdim).size_local
    skeys = _vertex_keys(sub, np.arange(s_owned, dtype=np.int32), vertex_map)
    val = np.zeros(s_owned, dtype=np.int32)
    if pkeys.size and skeys.size:
        _, inv = np.unique(np.vstack([pkeys, skeys]), axis=0, return_inverse=True)
        inv = inv.ravel()
        lut = np.zeros(inv.max() + 1, dtype=np.int32)
        lut[inv[: pf.size]] = value[pf]
        val = lut[inv[pf.size:]]
    idx = np.flatnonzero(val).astype(np.int32)
    ft = dmesh.meshtags(sub, fdim, idx, val[idx])
    for n, tid in zip(names, wanted):
        if parent.comm.allreduce(int(np.count_nonzero(ft.values == tid))) == 0:
            raise RuntimeError(f"mesh has no '{n}' facets on its {part} part: check the geometry and its facet tags")
    return ft
