"""Linear elasticity of the layer on its reference configuration.

Formulations (``formulation=``):

``"mixed"`` (default)
    displacement-pressure Q2/Q1: 2G (eps(u), eps(v)) - (pi, div v) - (psi, div u)
    - (pi, psi)/lambda = <t, v>; free of volumetric locking as nu -> 1/2.
``"displacement"``
    pure displacement Q2: 2G (eps(u), eps(v)) + lambda (div u, div v) = <t, v>.

Boundary conditions: platform clamped; layer end faces (x = +-L) ``rollers``
(u_x = 0, default), ``free`` or ``clamped``; in 3D the side faces (z = +-W)
``free`` (default), ``clamped`` or ``rollers`` (u_z = 0), and u_z = 0 on a
symmetry plane. The matrix does not change between coupling iterations, so it
is assembled and factorised (MUMPS) once; each load is one pair of triangular
solves. The load is a vector of nodal forces on the interface dofs.
"""
from __future__ import annotations

import numpy as np
import ufl
from basix.ufl import element, mixed_element
from dolfinx import fem
from dolfinx.fem.petsc import assemble_matrix
from petsc4py import PETSc

END_CONDITIONS = ("rollers", "free", "clamped")
SIDE_CONDITIONS = ("free", "clamped", "rollers")


class Solid:
    def __init__(self, msh, facets, *, E, nu, ends="rollers", sides="free", symmetric=False,
                 formulation="mixed"):
        if ends not in END_CONDITIONS:
            raise ValueError(f"layer_ends must be one of {END_CONDITIONS}; got {ends!r}")
        if sides not in SIDE_CONDITIONS:
            raise ValueError(f"layer_sides must be one of {SIDE_CONDITIONS}; got {sides!r}")
        if formulation not in ("mixed", "displacement"):
            raise ValueError(f"formulation must be 'mixed' or 'displacement'; got {formulation!r}")
        self.msh = msh
        self.comm = msh.comm
        tdim = msh.topology.dim
        fdim = tdim - 1
        gdim = msh.geometry.dim
        cell = msh.basix_cell()
        G = E / (2 * (1 + nu))
        lam = E * nu / ((1 + nu) * (1 - 2 * nu))
        vec = element("Lagrange", cell, 2, shape=(gdim,))
        self.formulation = formulation
        if formulation == "mixed":
            self.S = fem.functionspace(msh, mixed_element([vec, element("Lagrange", cell, 1)]))
            self.U = self.S.sub(0)
            (u, pi), (v, psi) = ufl.TrialFunctions(self.S), ufl.TestFunctions(self.S)
            eps = lambda w: ufl.sym(ufl.grad(w))
            a = (2 * G * ufl.inner(eps(u), eps(v)) - pi * ufl.div(v) - psi * ufl.div(u) - pi * psi / lam) * ufl.dx
        else:
            self.S = fem.functionspace(msh, vec)
            self.U = self.S
            u, v = ufl.TrialFunction(self.S), ufl.TestFunction(self.S)
            eps = lambda w: ufl.sym(ufl.grad(w))
            a = (2 * G * ufl.inner(eps(u), eps(v)) + lam * ufl.div(u) * ufl.div(v)) * ufl.dx
        self.sol = fem.Function(self.S)
        zero = lambda: fem.Constant(msh, PETSc.ScalarType(0.0))
        fixed = {c: [facets["platform"]] for c in range(gdim)}
        end_facets = np.union1d(facets["layer_inlet_end"], facets["layer_outlet_end"]).astype(np.int32)
        if ends == "rollers":
            fixed[0].append(end_facets)
        elif ends == "clamped":
            for c in range(gdim):
                fixed[c].append(end_facets)
        if tdim == 3:
            if sides == "rollers":
                fixed[2].append(facets["side"])
            elif sides == "clamped":
                for c in range(gdim):
                    fixed[c].append(facets["side"])
            if symmetric:
                fixed[2].append(facets["symmetry"])
        self.bcs = []
        for c, lists in fixed.items():
            fs = np.unique(np.concatenate(lists)).astype(np.int32)
            dofs = fem.locate_dofs_topological(self.U.sub(c), fdim, fs)
            self.bcs.append(fem.dirichletbc(zero(), dofs, self.U.sub(c)))
        self.bc_dofs = np.unique(np.concatenate([bc.dof_indices()[0] for bc in self.bcs]))
        self.a = fem.form(a)
        self.A = assemble_matrix(self.a, bcs=self.bcs)
        self.A.assemble()
        self.ksp = PETSc.KSP().create(self.comm)
        self.ksp.setOperators(self.A)
        self.ksp.setType("preonly")
        pc = self.ksp.getPC()
        pc.setType("lu")
        pc.setFactorSolverType("mumps")
        self.ksp.setOptionsPrefix("solid_")
        self.ksp.setFromOptions()
        self.ksp.setUp()  # factorise once
        self.b = self.A.createVecLeft()
        self.G, self.lam = G, lam

    @property
    def displacement(self):
        """The displacement part of the solution (a view: no copy)."""
        return self.sol.sub(0) if self.formulation == "mixed" else self.sol

    @property
    def dofs(self) -> int:
        return self.S.dofmap.index_map.size_global * self.S.dofmap.index_map_bs

    def solve(self, owned_dofs: np.ndarray, forces: np.ndarray):
        """Displacement under nodal forces ``forces`` at the owned dofs ``owned_dofs``."""
        self.b.zeroEntries()
        arr = self.b.getArray()
        arr[owned_dofs] = forces
        n_owned = arr.size
        bcd = self.bc_dofs[self.bc_dofs < n_owned]
        arr[bcd] = 0.0
        self.b.setArray(arr)
        self.ksp.solve(self.b, self.sol.x.petsc_vec)
        self.sol.x.scatter_forward()
        return self.sol
