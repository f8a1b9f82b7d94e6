"""A pyvista picture of a built geometry: cells coloured by region, y exaggerated.

The gap (H = 10 um) and the layer (up to 9 mm) differ by three decades, so no
single y-scale shows both. The picture maps y piecewise linearly: the layer is
stretched so that its thickest point is a quarter of the channel length, and
the fluid so that the gap shows as a third of the thickest layer. The two
factors are printed on the picture. Under MPI the local pieces are gathered to
rank 0, which renders.
"""
from __future__ import annotations

import numpy as np

from . import tags


def y_factors(geom) -> tuple[float, float]:
    """(fluid, solid) y exaggeration factors for a geometry."""
    L, H, dmax = geom.info["L"], geom.info["H"], geom.info["Delta_max"]
    solid = max(1.0, 0.25 * 2 * L / dmax)
    fluid = max(solid, dmax * solid / 3.0 / H)
    return fluid, solid


def render(geom, path, window=(1600, 700)) -> None:
    """Write a PNG of ``geom`` to ``path`` (collective; rank 0 writes)."""
    from dolfinx import plot

    msh = geom.mesh
    tdim = msh.topology.dim
    n_owned = msh.topology.index_map(tdim).size_local
    cells, types, x = plot.vtk_mesh(msh, tdim, np.arange(n_owned, dtype=np.int32))
    values = np.zeros(n_owned, dtype=np.int32)
    ct = geom.cell_tags
    keep = ct.indices < n_owned
    values[ct.indices[keep]] = ct.values[keep]
    parts = msh.comm.gather((cells, types, x, values), root=0)
    if msh.comm.rank != 0:
        return
    import pyvista

    pyvista.OFF_SCREEN = True
    grids = []
    for c, t, xx, v in parts:
        if t.size == 0:
            continue
        # dolfinx gives VTK Lagrange cells (70, 72), which VTK tessellates into
        # triangles when drawn; the degree-1 node order equals VTK_QUAD / VTK_HEXAHEDRON's.
        t = np.where(t == 70, 9, np.where(t == 72, 12, t)).astype(t.dtype)
        grid = pyvista.UnstructuredGrid(c, t, xx.copy())
        grid.cell_data["region"] = v
        grids.append(grid)
    grid = grids[0] if len(grids) == 1 else grids[0].merge(grids[1:])
    fy, sy = y_factors(geom)
    H = geom.info["H"]
    y = grid.points[:, 1]
    grid.points[:, 1] = np.where(y <= H, y * fy, H * fy + (y - H) * sy)
    p = pyvista.Plotter(off_screen=True, window_size=list(window))
    names = {tags.FLUID: "fluid", tags.SOLID: "solid"}
    for tid, colour in ((tags.FLUID, "#4a90d9"), (tags.SOLID, "#e8a33d")):
        part = grid.extract_cells(np.flatnonzero(grid.cell_data["region"] == tid))
        if part.n_cells:
            p.add_mesh(part, color=colour, show_edges=True, edge_color="#333333", line_width=0.5,
                       label=names[tid])
    info = geom.info
    title = (f"{info.get('case', '')} {info.get('system', '')} {info.get('level', '')}: "
             f"{info['cells']['fluid']} fluid + {info['cells']['solid']} solid cells "
             f"({info['unit']}); y exaggerated: fluid x{fy:.3g}, layer x{sy:.3g}")
    p.add_text(title, font_size=10, position="upper_left")
    p.add_legend(bcolor="white", size=(0.1, 0.1), loc="upper right")
    p.view_xy()
    if tdim == 3:
        p.camera.azimuth = 30
        p.camera.elevation = 30
    p.reset_camera()
    p.camera.zoom(2.0 if tdim == 2 else 1.25)
    p.screenshot(str(path))
    p.close()
