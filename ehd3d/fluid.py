"""Steady incompressible Navier-Stokes in the deformed channel (ALE).

Taylor-Hood Q2/Q1 on quadrilaterals or hexahedra. Weak form (mm, Pa, s)::

    mu (grad u, grad v) + rho (grad(u) u, v) - (p, div v) - (q, div u)
      + p_in <n, v>_inlet + p0 <n, v>_outlet + Nitsche-Robin slip terms = 0,

so the inlet and outlet carry the traction -p n + mu du/dn = -p_ext n (fully
developed flow) and p_in is the unknown inlet pressure that makes the flux
exactly Q. Walls: no slip on the interface (steady: the wall does not move)
and on the fluid side walls; on the bottom wall no penetration (u_y = 0,
strong) and Navier slip u_t = b du_t/dy for the tangential components,
imposed with the Nitsche form of Juntunen & Stenberg (Math. Comp. 78, 2009)
for the Robin condition b du_t/dn + u_t = 0 (n outward)::

    + <mu/(b + g h) u_t, v_t> - <mu g h/(b + g h) du_t/dn, v_t>
    - <mu g h/(b + g h) u_t, dv_t/dn> - <mu b g h/(b + g h) du_t/dn, dv_t/dn>,

with h the wall-normal cell size and g a small constant: no division by b,
b = 0 gives Nitsche's no-slip and b -> infinity free slip. On a symmetry plane
z = 0, u_z = 0 and the rest is natural.

The flux constraint is met exactly in every Newton step: with one LU
factorisation of the Jacobian J, solve J d1 = -R and J d2 = -dR/dp_in, then
choose the step in p_in so that the flux of u + d1 + lambda d2 is Q (the flux
is linear in u).
"""
from __future__ import annotations

import numpy as np
import ufl
from basix.ufl import element, mixed_element
from dolfinx import fem
from dolfinx.fem.petsc import assemble_matrix, assemble_vector, create_matrix, set_bc
from petsc4py import PETSc

from geo import tags

from .regions import by_name, facet_tags

NITSCHE_GAMMA = 0.02  # penalty 1/(gamma h) = 50/h for Q2 in the no-slip limit
CONTRACTION = 0.1  # a chord step with a lagged Jacobian must shrink the step at least this much
LAGGED_FIRST_STEP = 0.05  # ... and its first step may move the state by at most this fraction of it


class Fluid:
    """The fluid part: spaces, forms, boundary conditions and a flux-constrained Newton solver.

    Parameters
    ----------
    msh : the fluid (sub)mesh, coordinates in mm.
    facets : its facet tags, with the ids of :mod:`geo.tags` (inlet, outlet, bottom,
        interface, fluid_side, fluid_symmetry: :func:`geo.tags.part_facets`), as
        :func:`ehd3d.regions.transfer` makes them; or a dict of facet arrays by those names.
    mu : viscosity (Pa s); rho : density (kg/m^3), scaled inside.
    p0 : outlet pressure (Pa).
    flux : target flux through the inlet (mm^2/s in 2D, mm^3/s in 3D).
    slip : callable of x (mm) -> slip length b (mm), or None for no slip.
    inertia : keep the convective term.
    symmetric : a half domain: u_z = 0 on the symmetry plane (3D).
    """

    def __init__(self, msh, facets, *, mu, rho, p0, flux, slip=None, inertia=True, symmetric=False,
                 log=print):
        self.msh = msh
        self.log = log
        self.comm = msh.comm
        self.tdim = msh.topology.dim
        self.fdim = self.tdim - 1
        self.gdim = msh.geometry.dim
        self.ft = facets if hasattr(facets, "find") else facet_tags(msh, facets)
        self.facets = by_name(self.ft, tags.part_facets("fluid", self.tdim, symmetric))
        self.flux_target = float(flux)
        self._spaces()
        self._forms(mu=mu, rho=rho, p0=p0, slip=slip, inertia=inertia)
        self.bcs = self._boundary_conditions(symmetric)
        self._solver()
        self.stats = dict(newton_iterations=0, factorisations=0, assembly_s=0.0, solve_s=0.0)

    # ------------------------------------------------------------ setup
    def _spaces(self):
        """Taylor-Hood Q2/Q1; the wall-normal cell size h (DG0, follows the moving mesh)."""
        cell = self.msh.basix_cell()
        self.W = fem.functionspace(self.msh, mixed_element([element("Lagrange", cell, 2, shape=(self.gdim,)),
                                                            element("Lagrange", cell, 1)]))
        self.w = fem.Function(self.W)
        self.h = fem.Function(fem.functionspace(self.msh, ("DG", 0)))
        self.update_cell_height()

    def _forms(self, *, mu, rho, p0, slip, inertia):
        """The residual F(w; p_in), its Jacobian, dF/dp_in and the inlet flux functional."""
        from .units import density
        msh = self.msh
        self.p_in = fem.Constant(msh, PETSc.ScalarType(0.0))
        self.p0 = fem.Constant(msh, PETSc.ScalarType(p0))
        ds = ufl.Measure("ds", domain=msh, subdomain_data=self.ft)
        u, p = ufl.split(self.w)
        v, q = ufl.TestFunctions(self.W)
        n = ufl.FacetNormal(msh)
        mu_c = fem.Constant(msh, PETSc.ScalarType(mu))
        rho_c = fem.Constant(msh, PETSc.ScalarType(density(rho) if inertia else 0.0))
        # Quadrature degree 4: exact for the Q2 x Q2 viscous term on affine cells; UFL's own
        # estimate (with the convective term and the non-affine geometry) is about twice that
        # and made the Jacobian assembly ten times slower for no change in the answer at
        # these Reynolds numbers (~1e-6).
        dx = ufl.dx(domain=msh, metadata={"quadrature_degree": 4})
        F = (mu_c * ufl.inner(ufl.grad(u), ufl.grad(v)) * dx
             + rho_c * ufl.inner(ufl.grad(u) * u, v) * dx
             - p * ufl.div(v) * dx - q * ufl.div(u) * dx
             + self.p_in * ufl.inner(n, v) * ds(tags.INLET) + self.p0 * ufl.inner(n, v) * ds(tags.OUTLET))
        self.b = None
        if slip is not None:
            F += self._slip_terms(slip, u, v, n, mu_c, ds(tags.BOTTOM))
        self.F = F
        dw = ufl.TrialFunction(self.W)
        self.J = ufl.derivative(F, self.w, dw)
        self.F_form = fem.form(F)
        self.J_form = fem.form(self.J)
        self.dF_dpin = fem.form(ufl.inner(n, v) * ds(tags.INLET))
        self.flux_form = fem.form(-ufl.inner(n, v) * ds(tags.INLET))  # c . w = inlet flux

    def _slip_terms(self, slip, u, v, n, mu_c, ds_bottom):
        """Nitsche's form of the Navier (Robin) condition on the bottom wall (module docstring)."""
        Q1 = fem.functionspace(self.msh, ("Lagrange", 1))
        self.b = fem.Function(Q1)
        self.b.interpolate(lambda x: np.asarray(slip(x[0]), dtype=float))
        P = ufl.Identity(self.gdim) - ufl.outer(n, n)
        ut, vt = P * u, P * v
        dut, dvt = P * (ufl.grad(u) * n), P * (ufl.grad(v) * n)
        gh = NITSCHE_GAMMA * self.h
        den = self.b + gh
        return mu_c * (ufl.inner(ut, vt) / den - gh / den * (ufl.inner(dut, vt) + ufl.inner(ut, dvt))
                       - self.b * gh / den * ufl.inner(dut, dvt)) * ds_bottom

    def _boundary_conditions(self, symmetric):
        """Homogeneous Dirichlet conditions: no slip on the interface and the side walls; on the
        bottom no penetration (u_y = 0) with slip, no slip without; u_z = 0 on a symmetry plane."""
        f, V, fdim = self.facets, self.W.sub(0), self.fdim
        zero = lambda: fem.Constant(self.msh, PETSc.ScalarType(0.0))
        bcs = []

        def fix(comp, facets):
            dofs = fem.locate_dofs_topological(V.sub(comp), fdim, facets)
            bcs.append(fem.dirichletbc(zero(), dofs, V.sub(comp)))

        walls = [f["interface"]] + ([f["fluid_side"]] if self.tdim == 3 else [])
        for comp in range(self.gdim):
            for fs in walls:
                fix(comp, fs)
        for comp in ([1] if self.b is not None else range(self.gdim)):
            fix(comp, f["bottom"])
        if self.tdim == 3 and symmetric:
            fix(2, f["fluid_symmetry"])
        return bcs

    def _solver(self):
        """MUMPS LU (options prefix ``fluid_``); the matrix is made at the first solve."""
        self.ksp = PETSc.KSP().create(self.comm)
        self.ksp.setType("preonly")
        self.ksp.getPC().setType("lu")
        self.ksp.getPC().setFactorSolverType("mumps")
        self.ksp.setOptionsPrefix("fluid_")
        self.ksp.setFromOptions()
        self.c = None
        self.A = None
        self.lag_jacobian = True  # keep an earlier geometry's factorisation while it contracts (solve)

    @property
    def dofs(self) -> int:
        im = self.W.dofmap.index_map
        return im.size_global * self.W.dofmap.index_map_bs

    def update_cell_height(self):
        """DG0 wall-normal (y) extent of each cell, from the current geometry."""
        x = self.msh.geometry.x
        dm = self.msh.geometry.dofmap
        ys = x[dm, 1]
        n_local = self.msh.topology.index_map(self.tdim).size_local + self.msh.topology.index_map(self.tdim).num_ghosts
        hv = ys.max(axis=1) - ys.min(axis=1)
        self.h.x.array[:n_local] = hv[:n_local]
        self.h.x.scatter_forward()

    def flux(self, vec) -> float:
        return self.c.dot(vec)

    def solve(self, p_in_guess: float, rtol=1e-10, max_iter=25):
        """Newton's method with the exact flux constraint; returns the number of iterations.

        Chord Newton with a lagged Jacobian: the factorisation of an earlier geometry (the
        previous coupling iteration's) is kept while the steps it gives contract by at least
        CONTRACTION per step; a step that contracts less asks for the Jacobian of the current
        geometry, assembled and factorised at the next step. At the Reynolds numbers here
        (~1e-6) the problem is nearly linear, and once the coupling's interface moves by a
        fraction of the gap the old factorisation contracts by orders of magnitude per step,
        so most coupling iterations need none. The flux constraint is exact with any
        Jacobian (the flux is linear in w), and the converged state is the same to rtol.
        A lagged step that grows, or a first lagged step larger than LAGGED_FIRST_STEP of the
        state, is undone and the current Jacobian made (an earlier geometry too far away: the
        stiff nu = 0.499 layer of fig6a diverged under it).
        ``lag_jacobian = False`` factorises at the first step of every solve."""
        import time
        self.update_cell_height()
        if self.c is not None:
            self.c.destroy()
        self.c = assemble_vector(self.flux_form)  # on the current (moved) geometry
        self.c.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        self.p_in.value = p_in_guess
        x = self.w.x.petsc_vec
        need_jacobian = self.A is None or not self.lag_jacobian
        d2 = None
        last = np.inf
        for it in range(1, max_iter + 1):
            t0 = time.perf_counter()
            refactor = need_jacobian
            if refactor:
                if self.A is None:
                    self.A = create_matrix(self.J_form)  # sparsity computed once
                A = self.A
                A.zeroEntries()
                assemble_matrix(A, self.J_form, bcs=self.bcs)
                A.assemble()
                self.ksp.setOperators(self.A)  # factorised at the next solve
                need_jacobian = False
                if d2 is not None:
                    d2.destroy()
                    d2 = None
            R = assemble_vector(self.F_form)
            R.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
            set_bc(R, self.bcs, x, -1.0)  # R = -(0 - x) at Dirichlet dofs: keeps them at 0
            t1 = time.perf_counter()
            if d2 is None:  # the p_in direction, with this solve's inlet and the current factors
                B = assemble_vector(self.dF_dpin)
                B.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
                set_bc(B, self.bcs)
                B.scale(-1.0)
                d2 = self.A.createVecRight()
                self.ksp.solve(B, d2)
                B.destroy()
                if refactor:
                    self.stats["factorisations"] += 1
            d1 = self.A.createVecRight()
            R.scale(-1.0)
            self.ksp.solve(R, d1)
            t2 = time.perf_counter()
            c2 = self.flux(d2)
            lam = (self.flux_target - self.flux(x) - self.flux(d1)) / c2
            if not refactor:
                x_old, p_old = x.copy(), float(self.p_in.value)
            x.axpy(1.0, d1)
            x.axpy(lam, d2)
            x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
            self.p_in.value = float(self.p_in.value) + lam
            step = d1.copy()
            step.axpy(lam, d2)
            size = step.norm(PETSc.NormType.NORM_INFINITY)
            scale = max(x.norm(PETSc.NormType.NORM_INFINITY), 1e-300)
            for v in (R, d1, step):
                v.destroy()
            self.stats["assembly_s"] += t1 - t0
            self.stats["solve_s"] += t2 - t1
            self.stats["newton_iterations"] += 1
            if not refactor and (size > last or (last == np.inf and size > LAGGED_FIRST_STEP * scale)):
                # a lagged Jacobian that does not contract (or whose first step moves the state by
                # more than LAGGED_FIRST_STEP of it: an earlier geometry too far from this one) is
                # not trusted with the state: the step is undone and the current Jacobian made
                x_old.copy(x)
                x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
                self.p_in.value = p_old
                x_old.destroy()
                self.stats["lagged_steps_undone"] = self.stats.get("lagged_steps_undone", 0) + 1
                need_jacobian = True
                continue
            if not refactor:
                x_old.destroy()
            if size <= rtol * scale:
                d2.destroy()
                return it
            if not refactor and size > CONTRACTION * last:
                need_jacobian = True  # slow contraction: the current geometry's Jacobian next
            last = size
        d2.destroy()
        raise RuntimeError(f"fluid Newton did not converge in {max_iter} iterations (last relative step "
                           f"{size / scale:.2e})")

    def interface_reaction(self):
        """Force on the fluid's interface dofs: the residual without the interface
        Dirichlet rows, R_i = int (sigma n_f) . phi_i; the layer feels -R_i."""
        R = assemble_vector(self.F_form)
        R.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        arr = R.array.copy()  # owned entries
        R.destroy()
        return arr
