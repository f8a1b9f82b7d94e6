"""ehd3d: steady Navier-Stokes / linear-elasticity reference for the profiled
soft layer, with dolfinx 0.9 and PETSc, in 2D (plane strain) and 3D, under MPI.

The coupled problem is solved by a partitioned scheme on the interface
displacement (see :mod:`ehd3d.problem`); the fluid and the solid are separate
problems on the two parts of one conforming mesh (:mod:`ehd3d.fluid`,
:mod:`ehd3d.solid`), and :mod:`ehd3d.interface` moves data between them.
Lengths are in millimetres inside the solver (see :mod:`ehd3d.units`).
"""
__all__ = ["units"]
