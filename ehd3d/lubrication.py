"""The lubrication fluid model: a Reynolds film on the layer's interface, coupled to the layer.

``Physics(fluid_model="lubrication")`` replaces the Navier-Stokes film of
:mod:`ehd3d.fluid` (and its mesh, its ALE motion and its LU) by the Reynolds
equation on the interface surface: 1D in x for 2D scenes, 2D in (x, z) for 3D
ones. The layer (:mod:`ehd3d.solid`) is the same.

Flux of the film (derived here; no slip on the layer, Navier slip u = b du/dy on
the bottom wall y = 0). For a film 0 < y < h with the pressure p(x, z) uniform
across it, mu u_yy = grad p, so u = (grad p / 2 mu) (y^2 - A y - B); u(h) = 0 and
u(0) = b u_y(0) give A = h^2 / (h + b), B = b A, and the flux per unit width::

    q = int_0^h u dy = -(h^3 / 12 mu) (h + 4 b) / (h + b) grad p = -k(h, b) grad p.

Mass conservation, div q = 0 on the interface surface, with

- p = p_in at the inlet x = -L (uniform: the full model's inlet carries the
  uniform traction -p_in n), p = p0 at the outlet x = +L,
- q . n = 0 at the symmetry plane z = 0 (natural),
- and at a no-slip side wall z = +-W (3D) the wall's own layer (below).

The equation is linear in p for a given gap: p = p0 + (p_in - p0) phi, with
phi = 1 at the inlet, 0 at the outlet. The flux through the inlet is
(p_in - p0) C with the conductance C = a(phi, phi) = int k |grad phi|^2 (the
discrete equations make it the inlet reaction exactly), so the flux constraint
gives p_in = p0 + Q / C with no iteration.

Side walls. A no-slip wall z = W (fluid side wall, rigid) slows the flow in a
layer of width ~h beside it. The inner problem (a semi-infinite strip 0 < y < h,
z' = W - z > 0, mu lap u = grad p, u = 0 at z' = 0 and at y = h, Navier slip at
y = 0) has the solution u_inf(y) - sum_n a_n phi_n(y) exp(-t_n z'/h) with
phi_n = sin(t_n (1 - y/h)), tan t_n = -t_n b/h; the flux lost to the wall is
that of a strip of width c(b/h) h with::

    c(beta) = sum_n a_n <1, phi_n> / (t_n q_inf),   c(0) = 0.3151 (96/pi^5 sum_odd n^-5,
    the classical 1 - 0.630 h/w of a wide duct of width w = 2W), c(inf) = 0.6302,

exact up to exp(-pi W/h) for a duct of uniform h. The correction is applied
(``side_walls="corrected"``, default) as a line term along each side wall,
a(p, v) -= int_wall c h k dp/dx dv/dx dx (the strip's conductance removed along the
wall), or neglected (``side_walls="neglected"``). run.json reports its size.

Load on the layer: the film's traction on the deformed interface y = H + u_y,
per unit reference area (x, z): normal p (viscous normal stress vanishes on a
no-slip wall), and tangential -p grad h (the pressure on the tilted wall) plus
the wall shear -(h/2) (h + 2b)/(h + b) grad p. Both tangential parts are
O(H/L) of p along x (up to 2 % of p across a free side edge's bulge, where
grad h is largest); they change the gap by 7e-5 of its maximum in the 2D test
case, which is what the Navier-Stokes model's traction has too, so they are kept
(``tangential_load=False`` drops them). The nodal forces are the integrals of the traction against the
film's Q2 basis, which is the trace of the layer's Q2 basis on its interface
facets (the film mesh is made of those facets, so its Q2 nodes are the layer's
interface Q2 nodes): consistent nodal forces, replicated on every rank.

The film lies on the deformed interface: its mesh follows the interface's
in-plane displacement (u_x, u_z) (the layer stretches its surface by O(p/E)
strains, which change the film's resistance at first order: 2.8e-4 of the max
gap in the 2D test case, as large as the rest of the difference to the
Navier-Stokes model together; ``in_plane=False`` keeps the film on the
reference x, z).

Coupling variable: u_y, u_x (and u_z) at the layer's interface Q2 nodes (so the
gap h = H + u_y has the layer's Q2 resolution; the Navier-Stokes model's moving
mesh has a piecewise bilinear wall between the vertices, ``gap_from_vertices=True``
imitates that). IQN-ILS (:mod:`ehd3d.coupling`)
works on this replicated vector. Each iteration: one film assembly and
factorisation ((2 nx + 1) x (2 nz + 1) unknowns at most, on COMM_SELF on every
rank), one layer solve (the layer's LU is computed once).

Left out, and reported (``LubricationProblem.estimates``, in run.json's
fluid_stats): inertia (reduced Reynolds number Re h/L, Re = rho q / mu, and the
first inertial correction of the pressure, -(27/35) rho q^2 (1/h^2 - 1/h_out^2)),
the film's curvature and slope ((H/L)^2 and max |grad h|^2), the shift of the
gap by the in-plane motion (included), the tangential load (included) and the
side-wall layer (applied or not: its size c h / W and the pressure change it makes).
"""
from __future__ import annotations

import time

import numpy as np
import ufl
from basix.ufl import element
from dolfinx import fem
from dolfinx import mesh as dmesh
from dolfinx.fem.petsc import apply_lifting, assemble_matrix, create_matrix, create_vector, set_bc
from mpi4py import MPI
from petsc4py import PETSc

from ehd_reduced.side_wall import C_NO_SLIP, side_wall_coefficient  # noqa: F401  (re-exported)

from . import interface as itf
from .coupling import fixed_point
from .problem import FSIProblem, Result
from .units import density

SIDE_WALLS = ("corrected", "neglected")
QUADRATURE_DEGREE = 8  # h^3 (Q2) times grad Q2 x grad Q2: exact enough for the rational k(h, b)


# the side-wall layer's coefficient c(b/h): ehd_reduced.side_wall (the reduced model's films use it too)


def conductance(h, b, mu):
    """k(h, b) = h^3 (h + 4b) / (12 mu (h + b)) (UFL or numpy); b None: h^3 / (12 mu)."""
    if b is None:
        return h**3 / (12 * mu)
    return h**3 * (h + 4 * b) / (12 * mu * (h + b))


# ------------------------------------------------------------------ the film
class Film:
    """The Reynolds film on the layer's interface surface, replicated on every rank.

    Parameters
    ----------
    facet_coords : (n_facets, n_vertices, dim) vertex coordinates of the interface facets
        in the film's coordinates ((x,) in 2D, (x, z) in 3D; mm), the same on every rank.
    phys : :class:`ehd3d.problem.Physics` (L, H, mu, rho, p0, flux, W, symmetric, slip).
    side_walls : "corrected" | "neglected" (3D; ignored in 2D).
    tangential_load : include the tangential traction (tilted pressure and wall shear).
    """

    def __init__(self, facet_coords, phys, *, side_walls="corrected", tangential_load=True, comm=None):
        if side_walls not in SIDE_WALLS:
            raise ValueError(f"side_walls must be one of {SIDE_WALLS}; got {side_walls!r}")
        t0 = time.perf_counter()
        self.phys = phys
        self.comm = comm if comm is not None else MPI.COMM_WORLD  # the parent's (for logging / writing)
        fc = np.asarray(facet_coords, dtype=float)
        self.facet_coords = fc
        self.dim = fc.shape[2]
        self.side_walls = side_walls if self.dim == 2 else None
        self.tangential_load = tangential_load
        self.msh = _film_mesh(fc)
        msh, dim = self.msh, self.dim
        self.V = fem.functionspace(msh, ("Lagrange", 2))
        self.V1 = fem.functionspace(msh, ("Lagrange", 1))
        X = self.V.tabulate_dof_coordinates()[:, :dim]
        self.x = X
        self.axes = tuple(range(dim))
        self.keys = itf.keys(X, self.axes)
        # the film follows the interface's in-plane motion (u_x, u_z): its geometry nodes
        # (the vertices) are film Q2 dofs
        self.X0 = msh.geometry.x.copy()
        self.geo_rows = itf.lookup(self.keys, itf.keys(self.X0[:, :dim], self.axes), "film geometry")
        self.inplane = np.zeros((X.shape[0], dim))
        self.h = fem.Function(self.V, name="gap_mm")
        self.h.x.array[:] = phys.H
        self.phi = fem.Function(self.V)
        self.p = fem.Function(self.V, name="pressure_Pa")
        self.mu = float(phys.mu)
        self.b = None
        if phys.slip is not None:
            self.b = fem.Function(self.V, name="slip_mm")
            self.b.x.array[:] = np.asarray(phys.slip(X[:, 0]), dtype=float) * np.ones(X.shape[0])
            if np.any(self.b.x.array < 0):
                raise ValueError("slip length b(x) must be >= 0")
            if not np.any(self.b.x.array > 0):
                self.b = None  # b = 0 everywhere: k = h^3/(12 mu), no slip factor anywhere
        # boundaries of the film: inlet, outlet (Dirichlet), side walls (3D)
        fdim = dim - 1
        msh.topology.create_connectivity(fdim, dim)
        tol = 1e-6 * phys.H
        find = lambda f: dmesh.locate_entities_boundary(msh, fdim, f)
        inlet = find(lambda x: np.abs(x[0] + phys.L) < tol)
        outlet = find(lambda x: np.abs(x[0] - phys.L) < tol)
        if inlet.size == 0 or outlet.size == 0:
            raise RuntimeError(f"film mesh has no inlet or outlet at x = -+{phys.L} mm")
        self.inlet_dofs = fem.locate_dofs_topological(self.V, fdim, inlet)
        self.outlet_dofs = fem.locate_dofs_topological(self.V, fdim, outlet)
        one = fem.Constant(msh, PETSc.ScalarType(1.0))
        zero = fem.Constant(msh, PETSc.ScalarType(0.0))
        self.bcs = [fem.dirichletbc(one, self.inlet_dofs, self.V), fem.dirichletbc(zero, self.outlet_dofs, self.V)]
        self.span = None
        self.wall_dofs = np.zeros(0, dtype=np.int32)
        if dim == 2:
            W = phys.W
            self.span = W if phys.symmetric else 2 * W
            walls = [W] if phys.symmetric else [W, -W]
            wf = np.unique(np.concatenate([find(lambda x, w=w: np.abs(x[1] - w) < tol) for w in walls]))
            if wf.size == 0:
                raise RuntimeError(f"film mesh has no side wall at z = {W} mm")
            self.wall_dofs = fem.locate_dofs_topological(self.V, fdim, wf)
            ft = dmesh.meshtags(msh, fdim, wf.astype(np.int32), np.full(wf.size, 1, dtype=np.int32))
            self.ds_wall = ufl.Measure("ds", domain=msh, subdomain_data=ft,
                                       metadata={"quadrature_degree": QUADRATURE_DEGREE})(1)
        # forms
        dx = ufl.dx(domain=msh, metadata={"quadrature_degree": QUADRATURE_DEGREE})
        u, v = ufl.TrialFunction(self.V), ufl.TestFunction(self.V)
        k = conductance(self.h, self.b, self.mu)
        a = k * ufl.inner(ufl.grad(u), ufl.grad(v)) * dx
        energy = k * ufl.inner(ufl.grad(self.phi), ufl.grad(self.phi)) * dx
        self.wall = None
        if self.side_walls == "corrected":
            # c(b/h) h at the wall nodes (a Q2 function; c constant without slip)
            self.wall = fem.Function(self.V, name="side_wall_strip_mm")
            a = a - self.wall * k * u.dx(0) * v.dx(0) * self.ds_wall
            energy = energy - self.wall * k * self.phi.dx(0) ** 2 * self.ds_wall
        self.a = fem.form(a)
        self.L0 = fem.form(zero * v * dx)
        self.energy = fem.form(energy)
        self.A = create_matrix(self.a)
        self.rhs = create_vector(self.L0)
        self.ksp = PETSc.KSP().create(MPI.COMM_SELF)
        self.ksp.setType("preonly")
        self.ksp.getPC().setType("lu")
        self.ksp.setOptionsPrefix("film_")
        self.ksp.setFromOptions()
        # load: traction on the layer per reference area, against the film's Q2 basis
        gp = ufl.grad(self.p)
        gh = ufl.grad(self.h)
        shear = self.h / 2 if self.b is None else self.h / 2 * (self.h + 2 * self.b) / (self.h + self.b)
        t_tan = -shear * gp - self.p * gh  # (x) or (x, z) components
        comps = {1: self.p * v * dx}  # y: the pressure pushes the layer toward its platform
        if tangential_load:
            comps[0] = t_tan[0] * v * dx
            if dim == 2:
                comps[2] = t_tan[1] * v * dx
        self.load_forms = {c: fem.form(f) for c, f in comps.items()}
        self.conductance_value = None
        self.p_in = None
        self.stats = dict(model="lubrication", film_dofs=self.dofs, film_cells=self.cells,
                          side_walls=self.side_walls, tangential_load=bool(tangential_load),
                          slip=self.b is not None, solves=0, factorisations=0, newton_iterations=0,
                          assembly_s=0.0, solve_s=0.0, load_s=0.0,
                          setup_s=time.perf_counter() - t0)

    # -------------------------------------------------------------- sizes
    @property
    def dofs(self) -> int:
        return self.V.dofmap.index_map.size_global

    @property
    def cells(self) -> int:
        return self.msh.topology.index_map(self.dim).size_global

    # -------------------------------------------------------------- solve
    def set_gap(self, uy):
        """Gap h = H + u_y at the film's Q2 nodes (mm)."""
        h = self.phys.H + np.asarray(uy, dtype=float)
        if not np.all(np.isfinite(h)):
            raise RuntimeError("film: the gap is not finite")
        if h.min() <= 0:
            i = int(np.argmin(h))
            raise RuntimeError(f"film: the channel closes (gap {h[i] / self.phys.H:.3g} H at "
                               f"{'(x, z) = ' if self.dim == 2 else 'x = '}{np.round(self.x[i], 4).tolist()} mm)")
        self.h.x.array[:] = h
        if self.wall is not None:
            hw = h[self.wall_dofs]
            c = C_NO_SLIP if self.b is None else side_wall_coefficient(self.b.x.array[self.wall_dofs] / hw)
            self.wall.x.array[:] = 0.0
            self.wall.x.array[self.wall_dofs] = c * hw

    def set_geometry(self, inplane):
        """Move the film with the interface's in-plane displacement, (n, dim) at the film's
        Q2 nodes ((u_x,) in 2D, (u_x, u_z) in 3D; the vertices' values move the cells)."""
        u = np.asarray(inplane, dtype=float).reshape(self.keys.shape[0], self.dim)
        self.inplane = u.copy()
        x = self.msh.geometry.x
        x[:, : self.dim] = self.X0[:, : self.dim] + u[self.geo_rows]

    def solve(self, uy, flux=None, inplane=None):
        """Pressure for the gap H + uy (and, if given, the film moved by ``inplane``) with
        the flux exactly ``flux`` (default phys.flux): p_in (Pa)."""
        t0 = time.perf_counter()
        if inplane is not None:
            self.set_geometry(inplane)
        self.set_gap(uy)
        A = self.A
        A.zeroEntries()
        assemble_matrix(A, self.a, bcs=self.bcs)
        A.assemble()
        b = self.rhs
        with b.localForm() as loc:
            loc.set(0.0)
        apply_lifting(b, [self.a], bcs=[self.bcs])
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        set_bc(b, self.bcs)
        t1 = time.perf_counter()
        self.ksp.setOperators(A)
        self.ksp.solve(b, self.phi.x.petsc_vec)
        self.phi.x.scatter_forward()
        C = fem.assemble_scalar(self.energy)
        if not (np.isfinite(C) and C > 0):
            raise RuntimeError(f"film: conductance {C!r} is not positive")
        Q = self.phys.flux if flux is None else float(flux)
        self.conductance_value = float(C)
        self.p_in = self.phys.p0 + Q / C
        self.p.x.array[:] = self.phys.p0 + (self.p_in - self.phys.p0) * self.phi.x.array
        t2 = time.perf_counter()
        self.stats["assembly_s"] += t1 - t0
        self.stats["solve_s"] += t2 - t1
        self.stats["solves"] += 1
        self.stats["factorisations"] += 1
        self.stats["newton_iterations"] += 1  # the equation is linear: one solve per gap
        return self.p_in

    def inlet_flux(self) -> float:
        """Flux through the inlet from the inlet reaction, sum_i (A0 p)_i over the inlet dofs
        (A0 the matrix without Dirichlet rows): a check of the constraint."""
        A0 = assemble_matrix(self.a)
        A0.assemble()
        r = A0.createVecLeft()
        A0.mult(self.p.x.petsc_vec, r)
        out = float(r.getArray()[self.inlet_dofs].sum())
        A0.destroy()
        r.destroy()
        return out

    def loads(self) -> dict:
        """Nodal forces on the interface Q2 nodes (film dof order), per solid component."""
        t0 = time.perf_counter()
        out = {}
        for c, f in self.load_forms.items():
            out[c] = fem.assemble_vector(f).array.copy()
        self.stats["load_s"] += time.perf_counter() - t0
        return out

    # -------------------------------------------------------------- output
    def write_fields(self, path):
        """VTX file of the film (pressure, gap) on rank 0; the mesh is in (x, z) (3D) or x (2D)
        of the interface, on its reference position. Collective: every rank calls it."""
        if self.comm.rank == 0:
            from dolfinx.io import VTXWriter
            with VTXWriter(MPI.COMM_SELF, str(path), [self.p, self.h], engine="BP4") as w:
                w.write(0.0)
        self.comm.barrier()


def _film_mesh(fc: np.ndarray):
    """A COMM_SELF mesh of the interface facets (vertices deduplicated by position)."""
    nf, nv, dim = fc.shape
    pts = fc.reshape(-1, dim)
    k = itf.keys(pts, tuple(range(dim)))
    uk, inv = np.unique(k, axis=0, return_inverse=True)
    inv = inv.reshape(nf, nv)
    x = np.zeros((uk.shape[0], dim))
    x[inv.ravel()] = pts
    if dim == 1:
        if nv != 2:
            raise RuntimeError(f"film: interface facets with {nv} nodes (the layer's geometry must be linear)")
        cells = np.sort(inv, axis=1)  # by key = by x
        cname = "interval"
    else:
        if nv != 4:
            raise RuntimeError(f"film: interface facets with {nv} nodes (quadrilaterals with a linear geometry expected)")
        # dolfinx's quadrilateral order: v0, v1, v2, v3 with v3 opposite v0 (counter-clockwise
        # order c0 c1 c2 c3 -> c0 c1 c3 c2)
        cen = fc.mean(axis=1, keepdims=True)
        ang = np.arctan2(fc[:, :, 1] - cen[:, :, 1], fc[:, :, 0] - cen[:, :, 0])
        ccw = np.take_along_axis(inv, np.argsort(ang, axis=1), axis=1)
        cells = ccw[:, [0, 1, 3, 2]]
        cname = "quadrilateral"
    e = ufl.Mesh(element("Lagrange", cname, 1, shape=(dim,)))
    return dmesh.create_mesh(MPI.COMM_SELF, cells.astype(np.int64), x, e)


# ------------------------------------------------------------------ the coupled problem
class LubricationProblem(FSIProblem):
    """Film + layer: the interface of :class:`ehd3d.problem.FSIProblem` (setup, solve,
    x_if, fluid.dofs, fluid.stats, solid, S1, smesh, tdim, gdim, times), with the film
    as ``fluid``. ``ehd3d.fsi.coupled_problem(msh, tags, Physics(fluid_model="lubrication"))`` makes one."""

    side_walls = "corrected"  # or "neglected" (3D)
    tangential_load = True  # the film's tangential traction on the layer
    in_plane = True  # the film follows the interface's in-plane motion (u_x, u_z)
    gap_from_vertices = False  # True: the gap bilinear between the vertices, as the NS model's moving mesh

    def _interface_maps(self, ff, sf):
        t0 = time.perf_counter()
        self._interface_vertices(sf)
        gdim, tdim = self.gdim, self.tdim
        fdim = tdim - 1
        axes = self.axes
        # the interface facets' vertices, gathered (every rank builds the same film)
        facets = np.asarray(sf["interface"], dtype=np.int32)
        if self.smesh.geometry.cmap.degree != 1:
            raise RuntimeError("lubrication: the layer's geometry must be linear (degree 1)")
        g = dmesh.entities_to_geometry(self.smesh, fdim, facets, False)
        fc = self.smesh.geometry.x[g][:, :, list(axes)]
        allfc = np.concatenate(self.comm.allgather(fc), axis=0)
        cen = itf.keys(allfc.mean(axis=1), tuple(range(len(axes))))
        _, first = np.unique(cen, axis=0, return_index=True)
        allfc = allfc[np.sort(first)]
        self.fluid = Film(allfc, self.phys, side_walls=self.side_walls, tangential_load=self.tangential_load,
                          comm=self.comm)
        film = self.fluid
        nfilm = film.keys.shape[0]
        # the layer's interface Q2 dofs, per component -> film dofs
        Sd = self.solid.U
        n_owned_S = self.solid.S.dofmap.index_map.size_local * self.solid.S.dofmap.index_map_bs
        self.lub_transfer = {}
        for c in range(gdim):
            Sc, _ = Sd.sub(c).collapse()
            sd, scd = fem.locate_dofs_topological((Sd.sub(c), Sc), fdim, sf["interface"])
            keep = sd < n_owned_S
            sk = itf.keys(Sc.tabulate_dof_coordinates()[scd[keep]], axes)
            rows = itf.lookup(film.keys, sk, "film / layer interface")
            self.lub_transfer[c] = (sd[keep], rows)
            covered = np.zeros(nfilm, dtype=int)
            for r in self.comm.allgather(rows):
                covered[r] += 1
            if not np.all(covered == 1):
                raise RuntimeError(f"lubrication: {int((covered != 1).sum())} film nodes are not owned by "
                                   f"exactly one rank's layer dofs (component {c})")
        # interface vertices (canonical order) -> the film's Q1 dofs (initial guesses)
        k1 = itf.keys(film.V1.tabulate_dof_coordinates()[:, : len(axes)], tuple(range(len(axes))))
        self.v1_rows = itf.lookup(self.if_keys, k1, "film vertices")
        self.times["film_setup_s"] = film.stats["setup_s"]
        self.times["interface_maps_s_film"] = time.perf_counter() - t0

    # -------------------------------------------------------------- pieces
    def gather_component(self, c) -> np.ndarray:
        """The layer's displacement component c at the film's Q2 nodes (replicated)."""
        sd, rows = self.lub_transfer[c]
        out = np.zeros(self.fluid.keys.shape[0])
        for r, v in zip(self.comm.allgather(rows), self.comm.allgather(self.solid.sol.x.array[sd])):
            out[r] = v
        return out

    def layer_load(self):
        """Nodal forces on the layer's owned interface dofs from the film's pressure."""
        F = self.fluid.loads()
        dofs, vals = [], []
        for c, f in F.items():
            sd, rows = self.lub_transfer[c]
            dofs.append(sd)
            vals.append(f[rows])
        return np.concatenate(dofs), np.concatenate(vals)

    @property
    def components(self):
        """The layer components in the coupling vector: u_y first, then the in-plane ones
        ((u_x,) in 2D, (u_x, u_z) in 3D) that move the film."""
        return (1, 0) if self.tdim == 2 else (1, 0, 2)

    def film_guess(self, d0):
        """The coupling vector (n_film x len(components)) from interface vertex
        displacements (N x gdim, canonical order), or the coupling vector itself."""
        film = self.fluid
        n, comps = film.keys.shape[0], self.components
        d0 = np.asarray(d0, dtype=float)
        if d0.shape == (n, len(comps)):
            return d0.copy()
        d0 = d0.reshape(self.x_if.shape[0], self.gdim)
        out = np.zeros((n, len(comps)))
        u1, u2 = fem.Function(film.V1), fem.Function(film.V)
        for j, c in enumerate(comps):
            u1.x.array[:] = d0[self.v1_rows, c]
            u2.interpolate(u1)
            out[:, j] = u2.x.array
        return out

    def evaluate(self, u, p_in_guess=None):
        """One pass of the fixed-point map on the coupling vector (film nodes x components):
        film on the gap H + u_y, moved by the in-plane components -> the layer's response."""
        t0 = time.perf_counter()
        inplane = u[:, 1:] if self.in_plane else None
        uy = self._vertex_interpolant(u[:, 0]) if self.gap_from_vertices else u[:, 0]
        self.fluid.solve(uy, inplane=inplane)
        t1 = time.perf_counter()
        dofs, f = self.layer_load()
        self.solid.solve(dofs, f)
        out = np.stack([self.gather_component(c) for c in self.components], axis=1)
        t2 = time.perf_counter()
        self.times["fluid_s"] = self.times.get("fluid_s", 0.0) + t1 - t0
        self.times["solid_and_transfer_s"] = self.times.get("solid_and_transfer_s", 0.0) + t2 - t1
        return out, 1

    def _vertex_interpolant(self, f):
        """f (film Q2 nodes) replaced by its Q1 interpolant of the vertex values."""
        film = self.fluid
        if not hasattr(self, "_v1_film"):
            k1 = itf.keys(film.V1.tabulate_dof_coordinates()[:, : film.dim], film.axes)
            self._v1_film = itf.lookup(film.keys, k1, "film vertices")
        u1, u2 = fem.Function(film.V1), fem.Function(film.V)
        u1.x.array[:] = f[self._v1_film]
        u2.interpolate(u1)
        return u2.x.array.copy()

    def move_fluid(self, d):  # no fluid mesh
        pass

    # -------------------------------------------------------------- solve
    def solve(self, d0=None, p_in0=None, *, tolerance=1e-8, max_iterations=30, coupling="iqn-ils"):
        """Coupling iterations (:func:`ehd3d.coupling.fixed_point`) from d0: interface vertex
        displacements (N x gdim, canonical order, e.g. the reduced model's) or the coupling
        vector; p_in0 is not needed (the film's p_in is exact for every gap) and is ignored.
        Converged when the change of the coupling vector (u_y and the in-plane components at
        the film nodes) is below ``tolerance`` relative to it."""
        shape = (self.fluid.keys.shape[0], len(self.components))
        u = np.zeros(shape) if d0 is None else self.film_guess(d0)
        if not self.in_plane:
            u[:, 1:] = 0.0

        def step(u):
            out, its = self.evaluate(u)
            if not self.in_plane:
                out[:, 1:] = 0.0
            return out, dict(newton=its, p_in=float(self.fluid.p_in))

        fp = fixed_point(step, u, tolerance=tolerance, max_iterations=max_iterations, coupling=coupling,
                         log=self.log, label=lambda record: "film")
        # the film on the converged interface (so pressure, load and gap belong together)
        self.u = out = fp.x
        self.fluid.solve(out[:, 0], inplane=out[:, 1:] if self.in_plane else None)
        d = self.interface_displacement()
        self.fluid.stats["estimates"] = self.estimates()
        return Result(True, fp.iterations, fp.history, self.x_if, d, float(self.fluid.p_in), dict(self.times))

    # -------------------------------------------------------------- what is left out
    def estimates(self) -> dict:
        """Sizes of the terms the film leaves out, and their estimated effect on the gap,
        on the converged state (the same on every rank). Gap changes are relative to the
        largest gap; "order" estimates take the neglected term's coefficient as 1."""
        film, ph = self.fluid, self.phys
        H, L = ph.H, ph.L
        h = film.h.x.array.copy()
        p = film.p.x.array.copy()
        x = film.x
        gmax = h.max() / H
        rel = lambda dg: float(np.abs(dg).max() / gmax)
        # the midplane (z = min |z|) line, sorted in x
        if film.dim == 2:
            zmin = np.abs(x[:, 1]).min()
            line = np.abs(np.abs(x[:, 1]) - zmin) < 1e-9
        else:
            line = np.ones(h.size, dtype=bool)
        o = np.argsort(x[line, 0])
        hl, pl = h[line][o], p[line][o]
        q = ph.flux / (film.span if film.span else 1.0)  # flux per unit width, mm^2/s
        rho = density(ph.rho)
        Re = rho * q / ph.mu
        out = {}
        # inertia: first correction of lubrication theory, dp/dx += (54/35) rho q^2 h'/h^3 (no slip)
        p1 = -27.0 / 35.0 * rho * q**2 * (1.0 / hl**2 - 1.0 / hl[-1] ** 2)
        dg = (hl / H - 1.0) * p1 / np.where(np.abs(pl) > 0, pl, np.inf)
        out["inertia"] = dict(Re=Re, reduced_Re=Re * hl.max() / L, pressure_change_Pa=float(np.abs(p1).max()),
                              pressure_change_rel=float(np.abs(p1).max() / max(abs(film.p_in - ph.p0), 1e-300)),
                              gap_change_rel=rel(dg), note="first inertial correction -(27/35) rho q^2 "
                              "(1/h^2 - 1/h_out^2) along the midplane (no-slip formula); gap change "
                              "(gap - 1) p1/p (the deformation follows the local pressure)")
        # film slope and curvature: O(|grad h|^2) and O((H/L)^2) corrections to k
        grad = _nodal_gradient(film.h, film.V)
        slope2 = float((grad**2).sum(axis=1).max())
        out["film_curvature"] = dict(H_over_L_squared=(H / L) ** 2, max_grad_h_squared=slope2,
                                     gap_change_rel=float(max(slope2, (H / L) ** 2) * (gmax - 1.0) / gmax),
                                     note="order estimate: the next lubrication terms change the "
                                     "conductance by O(|grad h|^2, h |grad grad h|)")
        # in-plane motion of the interface: the film follows it (or not)
        ush = (film.inplane * grad).sum(axis=1) if self.in_plane else \
            sum(self.gather_component(c) * grad[:, j] for j, c in enumerate(self.components[1:]))
        out["interface_in_plane_motion"] = dict(included=bool(self.in_plane), shift_gap_rel=rel(ush / H),
                                                note="the film on the deformed interface (x + u_x, z + u_z); "
                                                "shift_gap_rel: max |(u_x, u_z) . grad h| / max gap")
        # tangential traction of the film on the layer
        tx = _nodal_tangential(film)
        out["tangential_load"] = dict(included=film.tangential_load,
                                      max_over_max_pressure=float(tx / np.abs(p).max()))
        if film.dim == 2:
            w = film.wall_dofs
            hw = h[w]
            c = np.full(hw.size, C_NO_SLIP) if film.b is None else side_wall_coefficient(film.b.x.array[w] / hw)
            size = c * hw / ph.W
            # the film without (or with) the correction on the same gap: its effect on the pressure
            other = "neglected" if film.side_walls == "corrected" else "corrected"
            p_other = _film_pressure_with(film, other)
            dp = p - p_other if film.side_walls == "corrected" else p_other - p
            dgs = (h / H - 1.0) * dp / np.where(np.abs(p) > 0, p, np.inf)
            out["side_walls"] = dict(treatment=film.side_walls, c_min=float(c.min()), c_max=float(c.max()),
                                     flux_deficit_max=float(size.max()),
                                     flux_deficit_mean=float(size.mean()),
                                     pressure_change_rel=float(np.abs(dp).max() / max(abs(film.p_in - ph.p0), 1e-300)),
                                     gap_change_rel=rel(dgs),
                                     note="the wall layer's flux deficit c(b/h) h / W per side wall; "
                                     "'pressure_change' is what the correction changes (the film solved "
                                     "with and without it on the converged gap)")
        return out


def _nodal_gradient(f, V):
    """grad f at the dofs of V (the largest magnitude over the cells that share a node)."""
    msh = V.mesh
    dim = msh.geometry.dim
    D = fem.functionspace(msh, ("DG", 2, (dim,)))
    g = fem.Function(D)
    g.interpolate(fem.Expression(ufl.grad(f), D.element.interpolation_points()))
    xd = D.tabulate_dof_coordinates()[:, :dim]
    vals = g.x.array.reshape(-1, dim)
    k = itf.keys(xd, tuple(range(dim)))
    rows = itf.lookup(itf.keys(V.tabulate_dof_coordinates()[:, :dim], tuple(range(dim))), k, "gradient")
    out = np.zeros((V.dofmap.index_map.size_local, dim))
    mag = np.full(out.shape[0], -1.0)
    m = (vals**2).sum(axis=1)
    for i in np.argsort(m):  # the largest value per node wins
        out[rows[i]] = vals[i]
        mag[rows[i]] = m[i]
    return out


def _nodal_tangential(film) -> float:
    """max |tangential traction| of the film on the layer (Pa), at the Q2 nodes."""
    gp = _nodal_gradient(film.p, film.V)
    gh = _nodal_gradient(film.h, film.V)
    h = film.h.x.array
    s = h / 2 if film.b is None else h / 2 * (h + 2 * film.b.x.array) / (h + film.b.x.array)
    t = -s[:, None] * gp - film.p.x.array[:, None] * gh
    return float(np.sqrt((t**2).sum(axis=1)).max())


def _film_pressure_with(film, side_walls):
    """The film's pressure on its current gap and position with the other side-wall
    treatment (a throw-away film on the same nodes), for the estimate of the side walls' effect."""
    other = Film(film.facet_coords, film.phys, side_walls=side_walls, tangential_load=False, comm=MPI.COMM_SELF)
    rows = itf.lookup(other.keys, film.keys, "film copy")
    uy = np.zeros(other.keys.shape[0])
    uy[rows] = film.h.x.array - film.phys.H
    u = np.zeros((other.keys.shape[0], film.dim))
    u[rows] = film.inplane
    other.solve(uy, inplane=u)
    return other.p.x.array[rows]
