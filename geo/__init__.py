"""geo: structured meshes of the fluid slab and the profiled soft layer, from inverse-B designs.

* :mod:`geo.tags` -- tag ids (cells FLUID, SOLID; facets INLET ... SOLID_SYMMETRY), shared with ehd3d.
* :mod:`geo.scene` -- scene files (TOML) into a frozen, validated :class:`~geo.scene.Scene`
  (imports no dolfinx or gmsh).
* :mod:`geo.layout` -- node placement, thin spots and exact measures (numpy only).
* :func:`build` -- gmsh (rank 0) -> dolfinx mesh with cell and facet tags, as a
  :class:`~geo.mesh.Geometry`; :mod:`geo.mesh` says how.
* ``python -m geo mesh SCENE.toml --level coarse --out DIR`` -- mesh.msh,
  mesh.xdmf, mesh.png and mesh.json (:mod:`geo.cli`).
"""
from . import tags
from .scene import Scene, load, loads

__all__ = ["tags", "Scene", "load", "loads", "build", "build_samples", "Geometry"]


def build(scene, level=None, comm=None, msh_path=None):
    """Build the mesh of ``scene`` (a Scene or a path to a scene file); see :func:`geo.mesh.build`."""
    from .mesh import build as _build

    if not isinstance(scene, Scene):
        scene = load(scene)
    return _build(scene, level=level, comm=comm, msh_path=msh_path)


def build_samples(*args, **kwargs):
    """See :func:`geo.mesh.build_samples`."""
    from .mesh import build_samples as _bs

    return _bs(*args, **kwargs)


def __getattr__(name):
    if name == "Geometry":
        from .mesh import Geometry

        return Geometry
    raise AttributeError(f"module 'geo' has no attribute {name!r}")
