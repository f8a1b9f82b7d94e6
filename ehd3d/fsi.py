"""The coupled problem of a run, for its fluid model: :func:`coupled_problem`.

"navier-stokes" and "stokes" are :class:`ehd3d.problem.FSIProblem` (the fluid mesh beside the
layer's); "lubrication" is :class:`ehd3d.lubrication.LubricationProblem` (a Reynolds film on the
layer's interface instead of the fluid mesh), a subclass with the same interface (setup, solve,
solve_continued, x_if, fluid, solid, S1, smesh, times, destroy). Built here, so that the base
class does not import its subclass (the two modules import one way: lubrication -> problem).
"""
from __future__ import annotations


def coupled_problem(msh, cell_tags, phys, **kwargs):
    """The coupled problem for ``phys.fluid_model`` on the mesh ``msh`` with its ``cell_tags``;
    ``kwargs`` as :class:`ehd3d.problem.FSIProblem` takes them (facet_tags, fluid_id, solid_id, log)."""
    if getattr(phys, "fluid_model", None) == "lubrication":
        from .lubrication import LubricationProblem
        return LubricationProblem(msh, cell_tags, phys, **kwargs)
    from .problem import FSIProblem
    return FSIProblem(msh, cell_tags, phys, **kwargs)
