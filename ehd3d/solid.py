"""Linear elasticity of the layer on its reference configuration.

Formulations (``formulation=``):

``"mixed"`` (default)
    displacement-pressure Q2/Q1: 2G (eps(u), eps(v)) - (pi, div v) - (psi, div u)
    - (pi, psi)/lambda = <t, v>; free of volumetric locking as nu -> 1/2, and
    valid at nu = 1/2 exactly (1/lambda = 0: the incompressible layer).
``"displacement"``
    pure displacement Q2: 2G (eps(u), eps(v)) + lambda (div u, div v) = <t, v>
    (nu < 1/2 only).

Boundary conditions: platform clamped; layer end faces (x = +-L) ``rollers``
(u_x = 0, default), ``free`` or ``clamped``; in 3D the side faces (z = +-W)
``free`` (default), ``clamped`` or ``rollers`` (u_z = 0), and u_z = 0 on a
symmetry plane. The matrix does not change between coupling iterations, so it
is assembled (and, for the direct solver, factorised) once; the load is a
vector of nodal forces on the interface dofs.

Solvers (``solver=``):

``"direct"``
    MUMPS LU of the whole matrix, factorised once; each load is one pair of
    triangular solves. Memory grows like n^(4/3) in 3D.
``"ldlt"``
    MUMPS LDL^T of the same matrix (PETSc's Cholesky factor type; MUMPS's
    symmetric-indefinite mode with 2x2 pivots, since the mixed form's matrix
    is symmetric but indefinite; the Dirichlet rows and columns are both
    zeroed, so the matrix stays symmetric): one factor stored instead of two,
    the same exact solve. Measured on fig3b-table1-wL fine (223 128 layer
    unknowns, 2 ranks, with the lubrication film): peak 3.36 GB against
    5.60 GB with LU, factorisation 12.2 s against 15.2 s, midplane gap equal
    to 1e-11.
``"iterative"``
    Krylov with algebraic multigrid, memory linear in n. The displacement form
    (symmetric positive definite): CG preconditioned by BoomerAMG. The mixed
    form (symmetric indefinite, [[A, B^T], [B, -C]], C = M_p / lambda):
    MINRES with the block-diagonal preconditioner diag(A, (1/(2G) + 1/lambda) M_p)
    (the pressure Schur complement C + B A^-1 B^T is spectrally equivalent to
    that scaled pressure mass matrix M_p, uniformly in lambda, up to lambda =
    infinity): A by one BoomerAMG V-cycle, M_p by six Chebyshev-Jacobi steps
    on its known spectrum. BoomerAMG's classical coarsening with a strong
    threshold of 0.8 follows the layer's thin cells (aspect ratios up to 700
    on fig3b's meshes), where smoothed aggregation (GAMG, which uses the
    rigid-body near-nullspace that is attached to A) needed 3 to 6 times the
    iterations. The blocks form a PETSc MatNest on the collapsed displacement
    (block size gdim) and pressure spaces; A is held in BoomerAMG's format,
    B^T as B's transpose.

    Each solve starts from the combination of the previous solutions whose
    images best match the new load (least squares; in a coupling the loads
    converge, and most of each load is in that span) and stops when its
    preconditioned residual is below ``rtol`` times that of the load; with
    ``adaptive`` (the coupling's setting) a solve stops earlier, at
    ADAPTIVE_ETA of its own initial residual if that is larger: the last
    solves of a converging coupling start close to their answer and so still
    end at ``rtol``. After the KSP stops, the true residual |b - A x| is
    checked against the target (a Krylov recurrence can go on falling below
    round-off while the true residual stalls). A solve that does not converge
    in ``max_it`` iterations, breaks down or stagnates is a RuntimeError,
    raised on every rank (the KSP's reason and the residual norms are
    collective). ``stats`` holds the iterations and time of every solve.

The "auto" choice is :func:`geo.resources.layer_solver_for` (re-exported
here): direct where the run's estimate with it fits the memory limit, else
iterative. PETSc options with the prefix ``solid_`` (e.g.
``-solid_fieldsplit_u_pc_hypre_boomeramg_strong_threshold``) override the
settings.
"""
from __future__ import annotations

import math
import time

import numpy as np
import ufl
from basix.ufl import element, mixed_element
from dolfinx import fem, la
from dolfinx.fem.petsc import assemble_matrix
from petsc4py import PETSc

from geo import tags
from geo.resources import auto_layer_solver, layer_solver_for  # noqa: F401  (the "auto" rule lives with the memory model)

from .regions import by_name

END_CONDITIONS = tags.LAYER_ENDS
SIDE_CONDITIONS = tags.LAYER_SIDES
FORMULATIONS = ("mixed", "displacement")
SOLVERS = ("direct", "ldlt", "iterative")
FACTOR_TYPES = {"direct": "lu", "ldlt": "cholesky"}  # PETSc PC types of the direct solvers
DEFAULT_MAX_IT = 400
PRESSURE_CHEBYSHEV_STEPS = 6
PROJECTION_VECTORS = 12  # previous solutions kept for the initial guess
ADAPTIVE_ETA = 1e-3  # adaptive: a solve reduces the new part of its load by this much (at least to rtol)
# BoomerAMG for the displacement block (measured on fig3b-table1-wL's layer, cells of aspect
# ratio up to 700: CG iterations 15, 21, 32 on the coarse, medium, fine levels, where GAMG's
# smoothed aggregation needed 71, 124, ...): a strong threshold of 0.8 lets the coarsening
# follow the thin cells; HMIS with ext+i interpolation truncated to 4 entries keeps the
# operator complexity low
AMG_OPTIONS = {
    "pc_type": "hypre",
    "pc_hypre_type": "boomeramg",
    "pc_hypre_boomeramg_strong_threshold": "0.8",
    "pc_hypre_boomeramg_coarsen_type": "HMIS",
    "pc_hypre_boomeramg_interp_type": "ext+i",
    "pc_hypre_boomeramg_P_max": "4",
}



def _defaults(prefix, options, inserted):
    """Put ``options`` under ``prefix`` into PETSc's options database unless already set
    there (so that -solid_... options on the command line win); the keys put there are
    appended to ``inserted``, to be removed once the solver has read them (another layer,
    of another dimension or formulation, must not inherit them)."""
    db = PETSc.Options()
    for k, v in options.items():
        if not db.hasName(prefix + k):
            db[prefix + k] = v
            inserted.append(prefix + k)


_REASONS = {v: k for k, v in vars(PETSc.KSP.ConvergedReason).items() if isinstance(v, int)}


def lame(E, nu, formulation="mixed"):
    """(G, 1/lambda); nu = 1/2 (1/lambda = 0) only for the mixed form."""
    if not (math.isfinite(nu) and 0.0 <= nu <= 0.5):
        raise ValueError(f"nu must lie in [0, 0.5] (0.5: incompressible, mixed form only); got {nu!r}")
    if nu == 0.5 and formulation != "mixed":
        raise ValueError("nu = 0.5 (incompressible, lambda = infinity) needs the mixed formulation; the "
                         f"{formulation!r} formulation has lambda (div u, div v) and accepts nu < 0.5 only")
    G = E / (2 * (1 + nu))
    inv_lam = (1 + nu) * (1 - 2 * nu) / (E * nu) if nu > 0 else math.inf
    return G, inv_lam


def _check_options(ends, sides, formulation, solver, rtol, max_it):
    """ValueError naming an option outside its range."""
    if ends not in END_CONDITIONS:
        raise ValueError(f"layer_ends must be one of {END_CONDITIONS}; got {ends!r}")
    if sides not in SIDE_CONDITIONS:
        raise ValueError(f"layer_sides must be one of {SIDE_CONDITIONS}; got {sides!r}")
    if formulation not in FORMULATIONS:
        raise ValueError(f"formulation must be 'mixed' or 'displacement'; got {formulation!r}")
    if solver not in SOLVERS:
        raise ValueError(f"layer solver must be one of {SOLVERS} ('auto' is resolved by the caller with "
                         f"auto_layer_solver); got {solver!r}")
    if solver == "iterative" and not (0.0 < rtol < 1.0 and math.isfinite(rtol)):
        raise ValueError(f"layer_rtol must lie in (0, 1); got {rtol!r}")
    if solver == "iterative" and not (isinstance(max_it, int) and max_it >= 1):
        raise ValueError(f"max_it must be an integer >= 1; got {max_it!r}")


def rigid_body_modes(V):
    """The rigid-body modes of a blocked vector space V (3 in 2D, 6 in 3D), orthonormalised,
    as a PETSc near-nullspace over V's owned dofs."""
    gdim = V.dofmap.index_map_bs
    nmodes = 3 if gdim == 2 else 6
    basis = [la.vector(V.dofmap.index_map, bs=gdim, dtype=PETSc.ScalarType) for _ in range(nmodes)]
    b = [v.array.reshape(-1, gdim) for v in basis]
    x = V.tabulate_dof_coordinates()
    for c in range(gdim):
        b[c][:, c] = 1.0
    if gdim == 2:
        b[2][:, 0], b[2][:, 1] = -x[:, 1], x[:, 0]
    else:
        b[3][:, 0], b[3][:, 1] = -x[:, 1], x[:, 0]
        b[4][:, 0], b[4][:, 2] = x[:, 2], -x[:, 0]
        b[5][:, 2], b[5][:, 1] = x[:, 1], -x[:, 2]
    la.orthonormalize(basis)
    n = V.dofmap.index_map.size_local * gdim
    vecs = [PETSc.Vec().createWithArray(v.array[:n], bsize=gdim, comm=V.mesh.comm) for v in basis]
    return PETSc.NullSpace().create(vectors=vecs), basis


class Solid:
    """The layer: spaces, the bilinear form, boundary conditions and the (direct or
    iterative) solver, set up once; :meth:`solve` takes nodal loads.

    Parameters
    ----------
    msh : the layer's (sub)mesh, coordinates in mm.
    facets : its facet tags, with the ids of :mod:`geo.tags` (platform, layer_inlet_end,
        layer_outlet_end, solid_side, solid_symmetry: :func:`geo.tags.part_facets`), as
        :func:`ehd3d.regions.transfer` makes them; or a dict of facet arrays by those names.
    E, nu : Young's modulus (Pa) and Poisson ratio (up to 1/2 for the mixed form).
    ends, sides : the conditions on the end faces and (3D) the side faces
        (:data:`geo.tags.LAYER_ENDS`, :data:`geo.tags.LAYER_SIDES`).
    symmetric : a half domain: u_z = 0 on the symmetry plane.
    formulation, solver, rtol, max_it, adaptive : module docstring.
    """

    def __init__(self, msh, facets, *, E, nu, ends="rollers", sides="free", symmetric=False,
                 formulation="mixed", solver="direct", rtol=1e-10, max_it=DEFAULT_MAX_IT, adaptive=False):
        t0 = time.perf_counter()
        _check_options(ends, sides, formulation, solver, rtol, max_it)
        self.msh = msh
        self.comm = msh.comm
        self.solver = solver
        self.rtol = float(rtol)
        self.max_it = max_it
        self.adaptive = bool(adaptive)
        self.formulation = formulation
        self.G, self.inv_lam = lame(E, nu, formulation)
        self.lam = math.inf if self.inv_lam == 0.0 else 1.0 / self.inv_lam
        self._W, self._Z = [], []  # projection basis: A Z = W, W orthonormal
        self._inserted = []  # option keys this layer put into PETSc's database
        tdim = msh.topology.dim
        self.fdim = tdim - 1
        self.gdim = msh.geometry.dim
        if hasattr(facets, "find"):
            facets = by_name(facets, tags.part_facets("solid", tdim, symmetric))
        self._spaces()
        self._fixed = self._fixed_facets(facets, ends, sides, symmetric, tdim, self.gdim)
        self.bcs = self._bcs(self.U)
        self.bc_dofs = np.unique(np.concatenate([bc.dof_indices()[0] for bc in self.bcs]))
        self.stats = dict(solver=solver, formulation=formulation, iterations=[], solve_s=[], setup_s=0.0)
        self._setup_solver()
        self.stats["setup_s"] = time.perf_counter() - t0

    # ------------------------------------------------------------ setup
    def _spaces(self):
        """Q2 displacement, with a Q1 pressure for the mixed form; the solution ``sol``."""
        cell = self.msh.basix_cell()
        vec = element("Lagrange", cell, 2, shape=(self.gdim,))
        if self.formulation == "mixed":
            self.S = fem.functionspace(self.msh, mixed_element([vec, element("Lagrange", cell, 1)]))
            self.U = self.S.sub(0)
        else:
            self.S = fem.functionspace(self.msh, vec)
            self.U = self.S
        self.sol = fem.Function(self.S)

    def _setup_solver(self):
        """The matrix and its solver: MUMPS LU or LDL^T (factorised here), MINRES (mixed) or CG."""
        if self.solver in FACTOR_TYPES:
            self._setup_direct(FACTOR_TYPES[self.solver])
        elif self.formulation == "mixed":
            self._setup_minres()
        else:
            self._setup_cg()

    @staticmethod
    def _fixed_facets(facets, ends, sides, symmetric, tdim, gdim):
        """The facets where each displacement component is held at 0: the platform (all),
        the end faces (rollers: u_x; clamped: all), the side faces (rollers: u_z; clamped:
        all) and the symmetry plane (u_z)."""
        fixed = {c: [facets["platform"]] for c in range(gdim)}
        end_facets = np.union1d(facets["layer_inlet_end"], facets["layer_outlet_end"]).astype(np.int32)
        if ends == "rollers":
            fixed[0].append(end_facets)
        elif ends == "clamped":
            for c in range(gdim):
                fixed[c].append(end_facets)
        if tdim == 3:
            if sides == "rollers":
                fixed[2].append(facets["solid_side"])
            elif sides == "clamped":
                for c in range(gdim):
                    fixed[c].append(facets["solid_side"])
            if symmetric:
                fixed[2].append(facets["solid_symmetry"])
        return {c: np.unique(np.concatenate(lists)).astype(np.int32) for c, lists in fixed.items()}

    def _bcs(self, V):
        zero = lambda: fem.Constant(self.msh, PETSc.ScalarType(0.0))
        out = []
        for c, fs in self._fixed.items():
            dofs = fem.locate_dofs_topological(V.sub(c), self.fdim, fs)
            out.append(fem.dirichletbc(zero(), dofs, V.sub(c)))
        return out

    @staticmethod
    def _eps(w):
        return ufl.sym(ufl.grad(w))

    def _form(self):
        """The bilinear form on the whole space S (mixed, or pure displacement), compiled."""
        eps, G = self._eps, self.G
        if self.formulation == "mixed":
            (u, pi), (v, psi) = ufl.TrialFunctions(self.S), ufl.TestFunctions(self.S)
            il = fem.Constant(self.msh, PETSc.ScalarType(self.inv_lam))  # kept at 0: the pressure diagonal stays
            a = (2 * G * ufl.inner(eps(u), eps(v)) - pi * ufl.div(v) - psi * ufl.div(u) - il * pi * psi) * ufl.dx
        else:
            u, v = ufl.TrialFunction(self.S), ufl.TestFunction(self.S)
            a = (2 * G * ufl.inner(eps(u), eps(v)) + self.lam * ufl.div(u) * ufl.div(v)) * ufl.dx
        return fem.form(a)

    def _assembled_operator(self):
        """A on S with the Dirichlet rows and columns set (the diagonal 1)."""
        self.a = self._form()
        self.A = assemble_matrix(self.a, bcs=self.bcs)
        self.A.assemble()
        self.b = self.A.createVecLeft()
        self.x = self.sol.x.petsc_vec
        self._from = None

    def _setup_direct(self, factor="lu"):
        """MUMPS LU (``factor="lu"``) or LDL^T (``"cholesky"``) of A, factorised once
        (options prefix ``solid_``)."""
        self._assembled_operator()
        self.ksp = PETSc.KSP().create(self.comm)
        self.ksp.setOperators(self.A)
        self.ksp.setType("preonly")
        pc = self.ksp.getPC()
        pc.setType(factor)
        pc.setFactorSolverType("mumps")
        self.ksp.setOptionsPrefix("solid_")
        self.ksp.setFromOptions()
        self.ksp.setUp()  # factorise once

    def _setup_cg(self):
        """Displacement form: CG + BoomerAMG (the rigid-body near-nullspace attached for GAMG)."""
        self._assembled_operator()
        self.nullspace, self._ns_basis = rigid_body_modes(self.S)
        self.A.setNearNullSpace(self.nullspace)
        ksp = self.ksp = PETSc.KSP().create(self.comm)
        ksp.setOptionsPrefix("solid_")
        ksp.setOperators(self.A)
        ksp.setType("cg")
        _defaults("solid_", AMG_OPTIONS, self._inserted)
        self._finish_krylov(ksp)

    def _setup_minres(self):
        """Mixed form: MINRES, block-diagonal preconditioner diag(AMG(A), Chebyshev((1/2G + 1/lambda) M_p))."""
        eps = self._eps
        V, umap = self.S.sub(0).collapse()
        Q, pmap = self.S.sub(1).collapse()
        self.V, self.Q = V, Q
        u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
        p, q = ufl.TrialFunction(Q), ufl.TestFunction(Q)
        il = fem.Constant(self.msh, PETSc.ScalarType(self.inv_lam))
        a_uu = fem.form(2 * self.G * ufl.inner(eps(u), eps(v)) * ufl.dx)
        a_pu = fem.form(-q * ufl.div(u) * ufl.dx)
        a_pp = fem.form(-il * p * q * ufl.dx)
        self.a = [[a_uu, None], [a_pu, a_pp]]
        bcs_V = self._bcs(V)

        def assembled(form, bcs):
            M = assemble_matrix(form, bcs=bcs)
            M.assemble()
            return M

        # A in BoomerAMG's own format (PCHYPRE then works on it without a copy), B^T as B's
        # transpose (assembly zeroes the same Dirichlet rows of B^T as columns of B): each
        # block is stored once
        Auu = assembled(a_uu, bcs_V)
        self.nullspace, self._ns_basis = rigid_body_modes(V)
        if AMG_OPTIONS["pc_type"] == "hypre" and not PETSc.Options().hasName("solid_fieldsplit_u_pc_type"):
            Auu = Auu.convert("hypre")  # a new matrix; the AIJ one is freed with the last reference
        Auu.setNearNullSpace(self.nullspace)
        self.B = assembled(a_pu, bcs_V)
        self.Bt = PETSc.Mat().createTranspose(self.B)
        self.C = assembled(a_pp, [])
        self.A = PETSc.Mat().createNest([[Auu, self.Bt], [self.B, self.C]], comm=self.comm)
        self.A.assemble()
        scale = fem.Constant(self.msh, PETSc.ScalarType(1.0 / (2 * self.G) + self.inv_lam))
        self.Mp = assemble_matrix(fem.form(scale * p * q * ufl.dx))
        self.Mp.assemble()
        self.P = PETSc.Mat().createNest([[Auu, None], [None, self.Mp]], comm=self.comm)
        self.P.assemble()
        ksp = self.ksp = PETSc.KSP().create(self.comm)
        ksp.setOptionsPrefix("solid_")  # before the splits: their sub-solvers take solid_fieldsplit_u_, ..._p_
        ksp.setOperators(self.A, self.P)
        ksp.setType("minres")
        pc = ksp.getPC()
        pc.setType("fieldsplit")
        isu, isp = self.P.getNestISs()[0]
        isu.compose("nearnullspace", self.nullspace)
        pc.setFieldSplitIS(("u", isu), ("p", isp))
        pc.setFieldSplitType(PETSc.PC.CompositeType.ADDITIVE)
        lo, hi = (0.125, 3.375) if self.fdim == 2 else (0.25, 2.25)
        _defaults("solid_fieldsplit_u_", dict(ksp_type="preonly", **AMG_OPTIONS), self._inserted)
        # M_p^-1 by a fixed number of Chebyshev-Jacobi steps (a fixed linear operator, as MINRES
        # needs): D^-1 M_p of Q1 has its spectrum in [1/8, 27/8] on hexahedra ([1/4, 9/4] on
        # quadrilaterals), whatever the cells' aspect ratio
        _defaults("solid_fieldsplit_p_", dict(ksp_type="chebyshev", ksp_max_it=str(PRESSURE_CHEBYSHEV_STEPS),
                                              ksp_norm_type="none", pc_type="jacobi",
                                              ksp_chebyshev_eigenvalues=f"{0.95 * lo},{1.05 * hi}"),
                  self._inserted)
        for k in pc.getFieldSplitSubKSP():
            k.setFromOptions()
        self._finish_krylov(ksp)
        # a plain vector in the nest's layout: [owned u dofs (V's order) | owned p dofs]
        nu_loc = V.dofmap.index_map.size_local * V.dofmap.index_map_bs
        np_loc = Q.dofmap.index_map.size_local
        self.b = PETSc.Vec().createMPI((nu_loc + np_loc, PETSc.DETERMINE), comm=self.comm)
        self.x = self.b.duplicate()
        self.x.zeroEntries()
        umap, pmap = np.asarray(umap), np.asarray(pmap)
        # owned V and Q dofs are owned dofs of S (dolfinx's collapse keeps the owners)
        self._from = np.concatenate([umap[:nu_loc], pmap[:np_loc]])  # plain position -> S local dof

    def _finish_krylov(self, ksp):
        ksp.setTolerances(rtol=self.rtol, atol=0.0, max_it=self.max_it)
        ksp.setInitialGuessNonzero(True)  # x0 from the previous solutions (_initial_guess)
        ksp.setFromOptions()
        ksp.setConvergenceTest(self._converged)
        t0 = time.perf_counter()
        ksp.setUp()  # the multigrid hierarchy, once
        db = PETSc.Options()
        for key in self._inserted:
            db.delValue(key)
        self.stats["pc_setup_s"] = time.perf_counter() - t0
        self.stats["ksp"] = ksp.getType()

    # ------------------------------------------------------------ use
    @property
    def displacement(self):
        """The displacement part of the solution (a view: no copy)."""
        return self.sol.sub(0) if self.formulation == "mixed" else self.sol

    @property
    def dofs(self) -> int:
        return self.S.dofmap.index_map.size_global * self.S.dofmap.index_map_bs

    def solve(self, owned_dofs: np.ndarray, forces: np.ndarray):
        """Displacement under nodal forces ``forces`` at the owned dofs ``owned_dofs``
        (local indices of the owned dofs of ``S``). RuntimeError (every rank) if an
        iterative solve does not converge."""
        t0 = time.perf_counter()
        n_owned = self.S.dofmap.index_map.size_local * self.S.dofmap.index_map_bs
        load = np.zeros(n_owned)
        load[owned_dofs] = forces
        load[self.bc_dofs[self.bc_dofs < n_owned]] = 0.0
        self.b.setArray(load if self._from is None else load[self._from])
        if self.solver == "iterative":
            self._initial_guess()
            self.ksp.solve(self.b, self.x)
            self._check(self.ksp)
            self._remember()
            if self._from is not None:
                self.sol.x.array[self._from] = self.x.getArray(readonly=True)
        else:
            self.ksp.solve(self.b, self.x)
        self.sol.x.scatter_forward()
        self.stats["solve_s"].append(time.perf_counter() - t0)
        return self.sol

    def _initial_guess(self):
        """x0 = the combination of the previous solutions whose image is closest to b (least
        squares over span(A X), A X kept orthonormal): in a coupling the loads converge, and
        most of each new load is a combination of the earlier ones."""
        self.x.zeroEntries()
        if self._W:
            c = np.array([w.dot(self.b) for w in self._W])
            self.x.maxpy(c, self._Z)
        self._conv = dict(target=None)

    def _converged(self, ksp, its, rnorm):
        """Stop when the (preconditioned) residual is below rtol |B b| or, with ``adaptive``,
        below ADAPTIVE_ETA times this solve's initial residual if that is larger; a
        non-finite or growing residual is divergence (max_it is PETSc's own check)."""
        st = self._conv
        if its == 0:
            bnorm = self._norm(self.b)  # |B b|: the reference of rtol
            st.update(r0=rnorm, target=max(self.rtol * bnorm, ADAPTIVE_ETA * rnorm if self.adaptive else 0.0),
                      rtol_eff=max(self.rtol, ADAPTIVE_ETA * rnorm / bnorm if self.adaptive and bnorm > 0 else 0.0))
        if not math.isfinite(rnorm):
            return PETSc.KSP.ConvergedReason.DIVERGED_NANORINF
        if rnorm <= st["target"]:
            return PETSc.KSP.ConvergedReason.CONVERGED_RTOL if its else PETSc.KSP.ConvergedReason.CONVERGED_ATOL
        if its > 0 and rnorm > 1e5 * max(st["r0"], 1e-300):
            return PETSc.KSP.ConvergedReason.DIVERGED_DTOL
        return PETSc.KSP.ConvergedReason.ITERATING

    def _remember(self):
        """Add (x, A x) to the projection basis (modified Gram-Schmidt, twice)."""
        if len(self._W) >= PROJECTION_VECTORS:
            for v in self._W + self._Z:
                v.destroy()
            self._W, self._Z = [], []
        w = self.b.duplicate()
        self.A.mult(self.x, w)
        z = self.x.copy()
        norm0 = w.norm()
        for _ in range(2):
            for wi, zi in zip(self._W, self._Z):
                h = wi.dot(w)
                w.axpy(-h, wi)
                z.axpy(-h, zi)
        nw = w.norm()
        if nw <= 1e-12 * norm0 or nw == 0.0:  # nothing new
            w.destroy()
            z.destroy()
            return
        w.scale(1.0 / nw)
        z.scale(1.0 / nw)
        self._W.append(w)
        self._Z.append(z)

    def _norm(self, r):
        """The KSP's norm of a residual r: |B r| (CG), sqrt(r . B r) (MINRES)."""
        z = r.duplicate()
        self.ksp.getPC().apply(r, z)
        out = z.norm() if self.formulation == "displacement" else math.sqrt(max(z.dot(r), 0.0))
        z.destroy()
        return out

    def _check(self, ksp):
        """RuntimeError unless the KSP converged and the true residual |b - A x| (in the
        KSP's norm, not its recurrence, which can go on falling below round-off) meets the
        target: a stagnating solve is an error, never an answer."""
        rtol = self._conv.get("rtol_eff", self.rtol)
        reason = ksp.getConvergedReason()
        its = ksp.getIterationNumber()
        self.stats["iterations"].append(its)
        why = None
        if reason < 0:
            why = f"{_REASONS.get(reason, reason)} after {its} iterations (residual {ksp.getResidualNorm():.3e})"
        else:
            r = self.b.duplicate()
            self.A.mult(self.x, r)
            r.aypx(-1.0, self.b)
            true = self._norm(r)
            r.destroy()
            target = self._conv["target"]
            if true > 10.0 * target:
                why = (f"stagnated after {its} iterations: its true residual {true:.3e} is above the "
                       f"target {target:.3e} (below round-off?)")
        if why is not None:
            raise RuntimeError(
                f"layer solve ({ksp.getType()}, {self.formulation} form) did not converge: {why}; asked "
                f"for rtol {rtol:g}, max_it {ksp.getTolerances()[3]}; use the direct layer solver "
                f"(--layer-solver direct) or a larger layer_rtol")
