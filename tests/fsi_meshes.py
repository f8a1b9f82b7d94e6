"""Small structured meshes for the ehd3d unit tests (the scenes use geo's meshes).

A rectangle (2D) or box (3D) of nx x (ny_f + ny_s) [x nz] cells whose rows are
mapped so that the first ny_f rows fill the fluid 0 <= y <= H and the rest the
layer H <= y <= H + Delta(x); cell tag 1 = fluid, 2 = layer (geo.tags.FLUID, SOLID).
Lengths in mm. They have no facet tags: ehd3d.problem.FSIProblem tags such a mesh
by position (ehd3d.regions.tag_by_position, with geo.tags' ids, as geo.mesh tags its
meshes) and then carries the tags onto its parts as it does geo's.
In 3D the box spans 0 <= z <= W; ``z_nodes`` (nz + 1 increasing values from 0 to W)
moves its node planes, e.g. to grade the cells toward the side wall z = W.
``split=True`` (2D, 2 ranks) puts every fluid cell on rank 0 and every layer cell on
rank 1, so that all interface data must cross ranks.
"""
import numpy as np
from dolfinx import mesh as dmesh
from mpi4py import MPI


def slab(L, H, delta, nx, ny_f, ny_s, *, W=None, nz=0, z_nodes=None, split=False, comm=MPI.COMM_WORLD):
    n = ny_f + ny_s
    if W is None:
        kw = {}
        if split:
            assert comm.size == 2, "split needs 2 ranks"
            kw["partitioner"] = _fluid_layer_partitioner(n, ny_f)
        msh = dmesh.create_rectangle(comm, [[-L, 0.0], [L, float(n)]], [nx, n], dmesh.CellType.quadrilateral, **kw)
    else:
        msh = dmesh.create_box(comm, [[-L, 0.0, 0.0], [L, float(n), W]], [nx, n, nz], dmesh.CellType.hexahedron)
    x = msh.geometry.x
    if z_nodes is not None:
        z_nodes = np.asarray(z_nodes, dtype=float)
        assert W is not None and z_nodes.size == nz + 1 and z_nodes[0] == 0.0 and z_nodes[-1] == W
        x[:, 2] = np.interp(x[:, 2], np.linspace(0.0, W, nz + 1), z_nodes)
    eta = x[:, 1].copy()
    d = np.asarray(delta(x[:, 0]), dtype=float) * np.ones_like(eta)
    x[:, 1] = np.where(eta <= ny_f + 1e-12, H * eta / ny_f, H + d * (eta - ny_f) / ny_s)
    tdim = msh.topology.dim
    msh.topology.create_connectivity(tdim, 0)
    nc = msh.topology.index_map(tdim).size_local + msh.topology.index_map(tdim).num_ghosts
    mid = dmesh.compute_midpoints(msh, tdim, np.arange(nc, dtype=np.int32))
    tags = np.where(mid[:, 1] < H, 1, 2).astype(np.int32)
    ct = dmesh.meshtags(msh, tdim, np.arange(nc, dtype=np.int32), tags)
    if split:
        owned = tags[: msh.topology.index_map(tdim).size_local]
        assert np.all(owned == comm.rank + 1), "the partition did not put the fluid on rank 0 and the layer on rank 1"
    return msh, ct


def _fluid_layer_partitioner(n, ny_f):
    """Cells whose lowest vertex row is below ny_f (the fluid) to rank 0, the rest to rank 1.
    create_rectangle numbers the vertices of quadrilaterals column by column,
    v = i_x (n + 1) + i_y; slab checks the result."""
    from dolfinx import graph

    def partition(comm, nparts, cell_types, cells):
        c = np.asarray(cells[0]).reshape(-1, 4)
        row = c.min(axis=1) % (n + 1)
        return graph.adjacencylist(np.where(row < ny_f, 0, 1).astype(np.int32))

    return partition
