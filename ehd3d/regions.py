"""Cells and boundary facets of the fluid and solid parts.

The parts are taken from the mesh's cell tags (:mod:`geo.tags`). Their boundary
facets are found by position, since every boundary but the platform is a
coordinate plane: x = -L (inlet, layer inlet end), x = L (outlet, layer outlet
end), y = 0 (bottom), y = H (interface), z = W (side), z = -W (side, full
domain) or z = 0 (symmetry plane, half domain); the platform is the rest of
the solid's boundary. This works on a submesh without transferring facet tags.
"""
from __future__ import annotations

import numpy as np
from dolfinx import mesh as dmesh


def _plane(axis, value, tol):
    return lambda x: np.abs(x[axis] - value) < tol


def boundary_facets(msh, *, L, H, W=None, symmetric=False, part="fluid"):
    """Facet indices (local) of each named boundary of a part; lengths in mesh units."""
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
        out["interface"] = find(_plane(1, H, tol))
    else:
        out["layer_inlet_end"] = find(_plane(0, -L, tol))
        out["layer_outlet_end"] = find(_plane(0, L, tol))
        out["interface"] = find(_plane(1, H, tol))
    if tdim == 3:
        side_plus = find(_plane(2, W, tol))
        if symmetric:
            out["side"] = side_plus
            out["symmetry"] = find(_plane(2, 0.0, tol))
        else:
            out["side"] = np.union1d(side_plus, find(_plane(2, -W, tol))).astype(np.int32)
    if part == "solid":
        ext = dmesh.exterior_facet_indices(msh.topology)
        used = np.concatenate([v for v in out.values()]) if out else np.zeros(0, np.int32)
        out["platform"] = np.setdiff1d(ext, used).astype(np.int32)
    return out


def facet_tags(msh, facets: dict, ids: dict):
    """A MeshTags object from named facet arrays and their ids."""
    fdim = msh.topology.dim - 1
    idx = np.concatenate([facets[n] for n in facets]).astype(np.int32)
    val = np.concatenate([np.full(len(facets[n]), ids[n], dtype=np.int32) for n in facets])
    order = np.argsort(idx)
    return dmesh.meshtags(msh, fdim, idx[order], val[order])
