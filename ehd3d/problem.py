"""The coupled problem: fluid and layer on the two parts of one conforming mesh.

Phases: :meth:`FSIProblem.setup` (submeshes with the mesh's facet tags carried
onto them, :mod:`ehd3d.regions`; spaces, forms, the layer's LU factorisation,
interface maps) and :meth:`FSIProblem.solve` (the coupling loop).

Coupling (partitioned, Dirichlet-Neumann on the interface displacement d):

1. move the fluid mesh: every fluid node under interface point (x, z) moves by
   (y / H) d(x, z) (a slit needs no more than this extension);
2. solve Navier-Stokes on the moved mesh with the flux fixed (:mod:`ehd3d.fluid`);
3. the fluid's residual at its interface dofs is the force of the layer on the
   fluid; minus that is the nodal load on the layer (pressure and viscous
   traction of the deformed interface, consistent with the discrete fluid
   equations, so the forces balance exactly);
4. solve the layer (factorised once) and read d_out at the interface vertices;
5. IQN-ILS (or Aitken) gives the next d from (d, d_out); stop when
   |d_out - d| / |d_out| < tolerance.

Continuation in the flow rate (:meth:`FSIProblem.solve_continued`, ``[solver]
flow_steps``): the coupled problem at Q/n, 2Q/n, ..., Q, each step started from
the previous converged state extrapolated linearly in the flow rate; "auto"
(flow_steps = 0) solves at Q directly and, if that coupling fails (diverges,
stalls or the fluid's Newton fails), retries with 4 and then 16 steps. Far from
the design flow the gap is far from 1 and the fixed-point map strongly
nonlinear; the steps keep each coupling solve near its answer.

Started from the reduced model's interface displacement this needs a handful of
iterations; every iteration prints one line (rank 0).

Fluid models (``Physics.fluid_model``): "navier-stokes" (above; the convective
term as ``Physics.inertia`` says), "stokes" (the same without the convective
term), "lubrication" (:mod:`ehd3d.lubrication`: a Reynolds film on the layer's
interface instead of the fluid mesh: a ``LubricationProblem``, the subclass with the same
interface; :func:`ehd3d.fsi.coupled_problem` builds the one for a fluid model).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from dolfinx import fem
from dolfinx import mesh as dmesh

from geo import tags

from . import interface as itf
from . import regions
from .coupling import CouplingError, fixed_point  # noqa: F401  (CouplingError: ehd3d.problem's API)
from .fluid import Fluid
from .solid import Solid


@dataclass
class Physics:
    """Physical data in solver units (mm, Pa, s)."""

    L: float  # half length (mm)
    H: float  # channel height (mm)
    mu: float  # Pa s
    rho: float  # kg/m^3
    E: float  # Pa
    nu: float
    p0: float  # outlet pressure (Pa)
    flux: float  # inlet flux: mm^2/s (2D) or mm^3/s (3D, of the mesh's part of the span)
    W: float | None = None  # half width (mm), 3D
    symmetric: bool = False
    slip: object = None  # callable x (mm) -> b (mm), or None
    inertia: bool = True  # the convective term (False for the Stokes model)
    layer_ends: str = "rollers"
    layer_sides: str = "free"
    formulation: str = "mixed"
    fluid_model: str = "navier-stokes"  # "navier-stokes" | "stokes" | "lubrication"
    layer_solver: str = "direct"  # "direct" (MUMPS LU) | "ldlt" (MUMPS LDL^T) | "iterative"; run.py resolves "auto"
    layer_rtol: float = 1e-10  # relative residual of the iterative layer solve


from ehd_reduced.names import FLUID_MODELS  # noqa: E402  (spelled once)


@dataclass
class Result:
    converged: bool
    iterations: int
    history: list
    x_if: np.ndarray  # interface vertex coordinates (N, gdim), canonical order
    d_if: np.ndarray  # interface displacement (N, gdim)
    p_in: float
    times: dict = field(default_factory=dict)


class FSIProblem:
    """The coupled problem. ``phys.fluid_model``: "navier-stokes" (the convective term as
    ``phys.inertia`` says) or "stokes" (no convective term); "lubrication" is the subclass
    :class:`ehd3d.lubrication.LubricationProblem` (a Reynolds film on the interface instead of
    the fluid mesh; the same interface for run.py): :func:`ehd3d.fsi.coupled_problem` builds
    the one for a fluid model."""

    def __init__(self, msh, cell_tags, phys: Physics, *, facet_tags=None, fluid_id=tags.FLUID, solid_id=tags.SOLID,
                 log=None):
        if phys.fluid_model not in FLUID_MODELS:
            raise ValueError(f"fluid_model must be one of {', '.join(FLUID_MODELS)}; got {phys.fluid_model!r}")
        if phys.fluid_model == "lubrication" and type(self) is FSIProblem:
            raise ValueError("fluid_model 'lubrication' is the LubricationProblem: build it with "
                             "ehd3d.fsi.coupled_problem (or ehd3d.lubrication.LubricationProblem)")
        self.parent = msh
        self.cell_tags = cell_tags
        self.facet_tags = facet_tags  # geo's (ids of geo.tags); None: tagged by position in setup
        self.phys = phys
        self.ids = (fluid_id, solid_id)
        self.comm = msh.comm
        self.rank = self.comm.rank
        self.log = log or (lambda *a: print(*a, flush=True) if self.rank == 0 else None)
        self.times = {}

    # ------------------------------------------------------------ setup
    def _part(self, cell_id, part, parent_tags):
        """The submesh of a part, its cells in the parent, and its facet tags (geo's ids,
        carried over from the parent's)."""
        tdim = self.tdim
        sub, cells, vertices, _ = dmesh.create_submesh(self.parent, tdim, self.cell_tags.find(cell_id))
        names = tags.part_facets(part, tdim, self.phys.symmetric)
        return sub, cells, regions.transfer(self.parent, parent_tags, sub, vertices, names, part)

    def setup(self):
        t0 = time.perf_counter()
        ph = self.phys
        self.tdim = self.parent.topology.dim
        film = ph.fluid_model == "lubrication"  # no fluid mesh: the film lives on the layer's interface
        parent_tags, self.facets_from = self.facet_tags, "mesh facet tags"
        if parent_tags is None:  # a mesh without facet tags (the tests' structured slabs)
            parent_tags = regions.tag_by_position(self.parent, self.cell_tags, L=ph.L, H=ph.H, W=ph.W,
                                                  symmetric=ph.symmetric, fluid_id=self.ids[0],
                                                  solid_id=self.ids[1])
            self.facets_from = "position"
        ff = {}
        if not film:
            self.fmesh, self.fcells, self.fluid_tags = self._part(self.ids[0], "fluid", parent_tags)
            ff = regions.by_name(self.fluid_tags, tags.part_facets("fluid", self.tdim, ph.symmetric))
        self.smesh, self.scells, self.solid_tags = self._part(self.ids[1], "solid", parent_tags)
        sf = regions.by_name(self.solid_tags, tags.part_facets("solid", self.tdim, ph.symmetric))
        self.times["submesh_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        if not film:  # the film is made in _interface_maps, from the layer's interface
            self.fluid = Fluid(self.fmesh, self.fluid_tags, mu=ph.mu, rho=ph.rho, p0=ph.p0, flux=ph.flux,
                               slip=ph.slip, inertia=ph.inertia and ph.fluid_model != "stokes",
                               symmetric=ph.symmetric)
            self.times["fluid_setup_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        self.solid = Solid(self.smesh, self.solid_tags, E=ph.E, nu=ph.nu, ends=ph.layer_ends, sides=ph.layer_sides,
                           symmetric=ph.symmetric, formulation=ph.formulation,
                           solver=ph.layer_solver, rtol=ph.layer_rtol, adaptive=True)
        self.times["solid_setup_factorise_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        self._interface_maps(ff, sf)
        self.times["interface_maps_s"] = time.perf_counter() - t0
        return self

    def destroy(self):
        """Free the PETSc objects of the fluid and the layer (solvers with their factorisations,
        matrices, vectors) now. Python's collection of them does not free them in parallel
        (measured: 350 MB per rank kept after each medium 3D run on 2 ranks, gc and
        PETSc.garbage_cleanup notwithstanding), and ehd3d design runs one solve after another
        in one process."""
        from petsc4py import PETSc
        for part in (getattr(self, "fluid", None), getattr(self, "solid", None)):
            if part is None:
                continue
            objs = [v for v in vars(part).values() if isinstance(v, PETSc.Object)]
            for v in sorted(objs, key=lambda o: not isinstance(o, PETSc.KSP)):  # solvers first
                v.destroy()

    def _interface_vertices(self, sf):
        """(a) layer interface vertices: a Q1 vector space on the solid mesh; x_if, the
        canonical order (sorted keys), and each rank's owned rows in it."""
        gdim = self.parent.geometry.dim
        self.gdim = gdim
        axes = (0, 2) if self.tdim == 3 else (0,)
        self.axes = axes
        fdim = self.tdim - 1
        self.S1 = fem.functionspace(self.smesh, ("Lagrange", 1, (gdim,)))
        self.s1 = fem.Function(self.S1)
        dofs = fem.locate_dofs_topological(self.S1, fdim, sf["interface"])
        n_owned = self.S1.dofmap.index_map.size_local
        dofs = dofs[dofs < n_owned]
        coords = self.S1.tabulate_dof_coordinates()[dofs]
        k = itf.keys(coords, axes)
        self.if_keys, self.x_if = itf.allgather_table(self.comm, k, coords[:, :gdim])
        self.s1_owned = dofs
        self.s1_rows = itf.lookup(self.if_keys, k, "layer interface")

    def _interface_maps(self, ff, sf):
        self._interface_vertices(sf)
        gdim, axes, fdim = self.gdim, self.axes, self.tdim - 1
        # (b) fluid geometry nodes -> interface column
        X = self.fmesh.geometry.x
        self.X0 = X.copy()
        self.f_rows = itf.lookup(self.if_keys, itf.keys(X, axes), "fluid mesh motion")
        # (c) fluid interface velocity dofs -> layer interface displacement dofs, per component
        W = self.fluid.W
        n_owned_W = W.dofmap.index_map.size_local * W.dofmap.index_map_bs
        Sd = self.solid.U
        n_owned_S = self.solid.S.dofmap.index_map.size_local * self.solid.S.dofmap.index_map_bs
        self.transfer = []
        for c in range(gdim):
            Vc, _ = W.sub(0).sub(c).collapse()
            wd, vd = fem.locate_dofs_topological((W.sub(0).sub(c), Vc), fdim, ff["interface"])
            keep = wd < n_owned_W
            fk = itf.keys(Vc.tabulate_dof_coordinates()[vd[keep]], axes)
            Sc, _ = Sd.sub(c).collapse()
            sd, scd = fem.locate_dofs_topological((Sd.sub(c), Sc), fdim, sf["interface"])
            keep_s = sd < n_owned_S
            sk = itf.keys(Sc.tabulate_dof_coordinates()[scd[keep_s]], axes)
            # the table of fluid interface dofs (all ranks) and where each rank's entries sit in it
            tk, _ = itf.allgather_table(self.comm, fk, np.zeros(len(fk)))
            f_rows = itf.lookup(tk, fk, "force transfer")
            s_rows = itf.lookup(tk, sk, "force transfer")
            self.transfer.append((wd[keep], f_rows, len(tk), sd[keep_s], s_rows))

    # ------------------------------------------------------------ pieces
    def move_fluid(self, d):
        """Fluid nodes follow the interface: X = X0 + (y0 / H) d(column)."""
        X = self.fmesh.geometry.x
        frac = self.X0[:, 1] / self.phys.H
        X[:, : self.gdim] = self.X0[:, : self.gdim] + frac[:, None] * d[self.f_rows]

    def layer_load(self):
        """Nodal forces on the layer's interface dofs from the fluid's residual."""
        R = self.fluid.interface_reaction()
        forces_dofs, forces_vals = [], []
        for wd, f_rows, n, sd, s_rows in self.transfer:
            table = np.zeros(n)
            for rows, v in zip(self.comm.allgather(f_rows), self.comm.allgather(-R[wd])):
                table[rows] = v
            forces_dofs.append(sd)
            forces_vals.append(table[s_rows])
        return np.concatenate(forces_dofs), np.concatenate(forces_vals)

    def interface_displacement(self):
        """The layer's displacement at the interface vertices, in the canonical order
        (each rank's owned values placed by the rows found at setup)."""
        self.s1.interpolate(self.solid.displacement)
        vals = self.s1.x.array.reshape(-1, self.gdim)[self.s1_owned]
        d = np.zeros((self.x_if.shape[0], self.gdim))
        for rows, v in zip(self.comm.allgather(self.s1_rows), self.comm.allgather(vals)):
            d[rows] = v
        return d

    def evaluate(self, d, p_in_guess):
        """One pass of the fixed-point map: d -> d_out."""
        t0 = time.perf_counter()
        self.move_fluid(d)
        its = self.fluid.solve(p_in_guess)
        t1 = time.perf_counter()
        dofs, f = self.layer_load()
        self.solid.solve(dofs, f)
        d_out = self.interface_displacement()
        t2 = time.perf_counter()
        self.times["fluid_s"] = self.times.get("fluid_s", 0.0) + t1 - t0
        self.times["solid_and_transfer_s"] = self.times.get("solid_and_transfer_s", 0.0) + t2 - t1
        return d_out, its

    # ------------------------------------------------------------ continuation
    def set_flux(self, flux):
        """The flux target of the fluid (Navier-Stokes/Stokes) or of the film (phys.flux)."""
        self.phys.flux = float(flux)
        if hasattr(self.fluid, "flux_target"):
            self.fluid.flux_target = float(flux)

    AUTO_FLOW_STEPS = (1, 4, 16)

    def solve_continued(self, d0=None, p_in0=None, *, flow_steps=1, **kw):
        """:meth:`solve` with continuation in the flow rate: ``flow_steps`` n >= 1 solves at
        Q k/n, k = 1..n, each from the previous state (the first from d0 and p_in0, the guess
        at Q, scaled by 1/n); 0 ("auto") tries 1, 4 and 16 steps in turn while the coupling
        fails. The history's entries carry ``flow_fraction``; Result.times["flow_steps"] is
        the number of steps used. A failure raises CouplingError naming every attempt."""
        Q = float(self.phys.flux)
        tries = self.AUTO_FLOW_STEPS if flow_steps == 0 else (int(flow_steps),)
        errors, history = [], []
        for n in tries:
            try:
                res = self._continuation(d0, p_in0, n, Q, history, kw)
                res.times["flow_steps"] = n
                res.times["flow_attempts"] = errors + [f"{n} flow step(s): converged"]
                return res
            except CouplingError as exc:
                errors.append(f"{n} flow step(s): {exc}")
                if len(tries) > 1 and n != tries[-1]:
                    self.log(f"coupling: {n} flow step(s) failed ({exc}); retrying with continuation in "
                             f"{tries[tries.index(n) + 1]} steps")
            finally:
                self.set_flux(Q)
        raise CouplingError("; ".join(errors) if len(errors) > 1 else errors[0], history)

    def _continuation(self, d0, p_in0, n, Q, history, kw):
        p0 = self.phys.p0
        d0 = None if d0 is None else np.asarray(d0, dtype=float)
        prev = [(0.0, None if d0 is None else np.zeros_like(d0), p0)]  # (fraction, d, p_in) converged
        its = 0
        for k in range(1, n + 1):
            f = k / n
            if k == 1:
                d = None if d0 is None else d0 * f
                p = None if p_in0 is None else p0 + (p_in0 - p0) * f
            else:  # linear extrapolation in the flow rate from the last two states
                (fa, da, pa), (fb, db, pb_) = prev[-2], prev[-1]
                t = (f - fb) / (fb - fa)
                d = db + t * (db - da) if da is not None else db * (f / fb)
                p = pb_ + t * (pb_ - pa)
            self.set_flux(Q * f)
            if n > 1:
                self.log(f"coupling: flow step {k}/{n}: flow rate {f:.4g} Q")
            try:
                res = self.solve(d, p, **kw)
            except RuntimeError as exc:  # CouplingError, or the fluid's Newton / the layer's solver
                exc.history = list(getattr(exc, "history", []))
                for h in exc.history:
                    h.update(flow_steps=n, flow_fraction=f)
                history.extend(exc.history)
                if n > 1:
                    raise CouplingError(f"at flow step {k}/{n} (flow rate {f:.4g} Q): {exc}", history) from None
                raise CouplingError(str(exc), history) from None
            for h in res.history:
                h.update(flow_steps=n, flow_fraction=f, iteration=its + h["iteration"])
            its += res.iterations
            history.extend(res.history)
            prev.append((f, res.d_if.copy(), res.p_in))
        res.iterations = its
        res.history = list(history)
        return res

    # ------------------------------------------------------------ solve
    def solve(self, d0=None, p_in0=None, *, tolerance=1e-8, max_iterations=30, coupling="iqn-ils"):
        """Coupling iterations (:func:`ehd3d.coupling.fixed_point`) from the interface
        displacement d0 (N x gdim, canonical order); each starts the fluid's Newton from
        the last inlet pressure."""
        N = self.x_if.shape[0]
        d = np.zeros((N, self.gdim)) if d0 is None else np.array(d0, dtype=float).reshape(N, self.gdim)
        p_in = [self.phys.p0 if p_in0 is None else float(p_in0)]

        def step(d):
            d_out, its = self.evaluate(d, p_in[0])
            p_in[0] = float(self.fluid.p_in.value)
            return d_out, dict(newton=its, p_in=p_in[0])

        fp = fixed_point(step, d, tolerance=tolerance, max_iterations=max_iterations, coupling=coupling,
                         log=self.log)
        self.d = fp.x
        self.move_fluid(fp.x)
        return Result(True, fp.iterations, fp.history, self.x_if, fp.x, p_in[0], dict(self.times))
