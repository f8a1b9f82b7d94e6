"""The layer's iterative solver (ehd3d.solid, ``solver="iterative"``) and its LDL^T
factorisation (``"ldlt"``) against the direct one (MUMPS LU),
its failure modes, the incompressible layer (nu = 1/2, mixed form) and the multigrid's
mesh independence.

* coupled 2D and 3D solves with both layer formulations give the direct solver's gap to
  the solvers' tolerances;
* a solve that cannot reach its tolerance (max_it 2, or a tolerance below round-off) is a
  RuntimeError on every rank, never a returned answer;
* nu = 1/2: a confined incompressible layer does not move and carries the load as its
  pressure (closed form); the mixed solutions at nu = 1/2 - eps converge to the nu = 1/2
  one linearly in eps, as 1/lambda is linear in eps there; the displacement form refuses
  nu = 1/2;
* iterations stay bounded as the mesh is refined (the multigrid is doing its job: the
  same test with a one-level preconditioner fails)."""
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.dolfinx
dolfinx = pytest.importorskip("dolfinx")  # the marker keeps this file out of the host run
import ufl  # noqa: E402
from dolfinx import fem  # noqa: E402
from dolfinx.fem.petsc import assemble_vector  # noqa: E402
from petsc4py import PETSc  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from fsi_meshes import slab  # noqa: E402

import ehd_reduced as er  # noqa: E402
from ehd3d import units  # noqa: E402
from ehd3d.problem import FSIProblem, Physics  # noqa: E402
from ehd3d.regions import boundary_facets, facet_tags  # noqa: E402
from ehd3d.solid import Solid  # noqa: E402

L, H = 50.0, 0.01  # mm
MU, Q = 1e-3, units.flow_per_width(6.25e-10)


def _xi(s):
    return 0.75 + 0.25 * np.cos(np.pi * np.asarray(s))


def _coupled(solver, formulation, dim, nu=0.45):
    """A small coupled solve (2D, or a 3D half domain W = 5 mm with free layer sides) started
    from the reduced model; returns (interface points, gap, problem)."""
    sysm = er.System(L=0.05, H=10e-6, Delta_max=1e-3, E=9.5e3, nu=nu, mu=MU, rho=1e3, Q=6.25e-10, kappa=0.2)
    red = er.solve(_xi, 0.0, gamma=sysm.dimensionless().gamma, kappa=0.2, phi0=sysm.dimensionless().phi0,
                   p0_bar=35.0)
    W = 5.0 if dim == 3 else None
    z = None if W is None else np.array([0.0, 2.5, W - 10 * H, W])
    msh, ct = slab(L, H, lambda x: _xi(x / 10.0), 16 if dim == 3 else 30, 1, 2, W=W, nz=3, z_nodes=z)
    ph = Physics(L=L, H=H, mu=MU, rho=1e3, E=9.5e3, nu=nu, p0=35.0 * sysm.pressure_scale,
                 flux=Q if W is None else Q * W, W=W, symmetric=W is not None, formulation=formulation,
                 layer_solver=solver, layer_rtol=1e-11)
    pb = FSIProblem(msh, ct, ph, log=lambda *a: None).setup()
    d0 = np.zeros_like(pb.x_if)
    d0[:, 1] = (red.gap_at(pb.x_if[:, 0] / 10.0) - 1) * H
    res = pb.solve(d0, red.p[0] * sysm.pressure_scale, tolerance=1e-10)
    assert res.converged
    return pb.x_if, 1 + res.d_if[:, 1] / H, pb


@pytest.mark.mpi
@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("formulation", ["mixed", "displacement"])
@pytest.mark.parametrize("solver", ["iterative", "ldlt"])
def test_iterative_and_ldlt_layers_give_the_lu_gap(solver, dim, formulation):
    """The coupled solve with the iterative layer, or with MUMPS LDL^T (one factor of the
    symmetric matrix; symmetric-indefinite pivoting for the mixed form), against the same
    solve with MUMPS LU: the gaps agree to the solvers' tolerances (measured 1e-11 .. 1e-10
    of the deformation for the iterative one, round-off for LDL^T), while the layer moves
    the gap by order one; the iterative one records its iterations per solve."""
    x_d, g_d, pb_d = _coupled("direct", formulation, dim)
    x_i, g_i, pb_i = _coupled(solver, formulation, dim)
    np.testing.assert_array_equal(x_d, x_i)
    deformation = np.abs(g_d - 1).max()
    assert deformation > 0.3
    st = pb_i.solid.stats
    assert st["solver"] == solver and pb_d.solid.stats["iterations"] == []
    if solver == "ldlt":
        assert np.abs(g_i - g_d).max() < 1e-11 * deformation
        assert st["iterations"] == [] and pb_i.solid.ksp.getPC().getType() == "cholesky"
        assert pb_d.solid.ksp.getPC().getType() == "lu"
        return
    assert np.abs(g_i - g_d).max() < 1e-8 * deformation
    assert len(st["iterations"]) == len(st["solve_s"]) >= 3
    assert 0 < max(st["iterations"]) < 200 and min(st["iterations"]) >= 0, st["iterations"]


def _layer(nx, ny, *, nz=0, nu=0.45, formulation="mixed", solver="iterative", rollers=False, **kw):
    """The layer alone on a slab (Delta = 1 mm), loaded by a pressure varying along x
    (or uniform with rollers: the confined layer); returns (solid, facets, load)."""
    W = 5.0 if nz else None
    msh, ct = slab(L, H, lambda x: 1.0 + 0 * x, nx, 1, ny, W=W, nz=nz)
    smesh, *_ = dolfinx.mesh.create_submesh(msh, msh.topology.dim, ct.find(2))
    sym = nz > 0
    facets = boundary_facets(smesh, L=L, H=H, W=W, symmetric=sym, part="solid")
    solid = Solid(smesh, facets, E=9.5e3, nu=nu, ends="rollers", sides="rollers" if rollers else "free",
                  symmetric=sym, formulation=formulation, solver=solver, **kw)
    ft = facet_tags(smesh, {"interface": facets["interface"]}, {"interface": 1})
    ds = ufl.Measure("ds", domain=smesh, subdomain_data=ft)
    v = ufl.TestFunctions(solid.S)[0] if formulation == "mixed" else ufl.TestFunction(solid.S)
    x = ufl.SpatialCoordinate(smesh)
    p = 100.0 if rollers else 100.0 * (1.5 + ufl.cos(np.pi * x[0] / L))
    b = assemble_vector(fem.form(-p * ufl.inner(ufl.FacetNormal(smesh), v) * ds(1)))
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    load = b.array.copy()
    b.destroy()
    return solid, load


def _solve(solid, load):
    return solid.solve(np.arange(load.size), load)


@pytest.mark.mpi
@pytest.mark.parametrize("formulation", ["mixed", "displacement"])
@pytest.mark.parametrize("how", ["max_it 2", "rtol 1e-20"])
def test_a_solve_that_cannot_converge_is_an_error(formulation, how):
    """max_it 2, or a tolerance below round-off (max_it 60): RuntimeError naming the reason,
    on every rank (each rank's pytest checks its own), and no answer. Below round-off the
    Krylov recurrence's residual goes on falling (MINRES stops after ~30 iterations at
    1e-20 by it) while the true residual stalls near 1e-16: the true residual is checked."""
    kw = dict(max_it=2) if how == "max_it 2" else dict(rtol=1e-20, max_it=60)
    solid, load = _layer(12, 2, formulation=formulation, **kw)
    with pytest.raises(RuntimeError, match=r"layer solve .* did not converge: (DIVERGED_(MAX_IT|ITS) after 2 iterations|stagnated after)"):
        _solve(solid, load)
    its = solid.stats["iterations"]
    assert its == [2] if how == "max_it 2" else (len(its) == 1 and its[0] <= 60)


def _owned(f, gdim):
    """Owned values of a collapsed displacement (rows) or scalar pressure."""
    V = f.function_space
    n = V.dofmap.index_map.size_local
    return f.x.array.reshape(-1, V.dofmap.index_map_bs)[:n]


@pytest.mark.mpi
@pytest.mark.parametrize("solver", ["direct", "ldlt", "iterative"])
@pytest.mark.parametrize("dim", [2, 3])
def test_incompressible_confined_layer_does_not_move_and_carries_the_load_as_pressure(solver, dim):
    """nu = 1/2 (1/lambda = 0), rollers on every side, uniform pressure p: div u = 0 and the
    confinement leave u = 0, and the layer's pressure pi = p everywhere (sigma = -pi I
    balances the load), exactly."""
    solid, load = _layer(6, 2, nz=2 if dim == 3 else 0, nu=0.5, solver=solver, rollers=True)
    sol = _solve(solid, load)
    u = _owned(sol.sub(0).collapse(), dim)
    pi = _owned(sol.sub(1).collapse(), dim)
    assert np.abs(u).max() < 1e-8 * 100.0 * 1.0 / (2 * solid.G)  # p Delta / 2G would be a soft layer's motion
    np.testing.assert_allclose(pi, 100.0, rtol=1e-8)


def _interface_uy(solid, sol):
    u = sol.sub(0).collapse()
    V = u.function_space
    x = V.tabulate_dof_coordinates()
    on = np.abs(x[:, 1] - H) < 1e-9
    P = np.concatenate(solid.comm.allgather(np.c_[x[on, 0], x[on, 2], u.x.array.reshape(-1, V.dofmap.index_map_bs)[on, 1]]))
    P = P[np.lexsort((P[:, 1], P[:, 0]))]
    _, keep = np.unique(P[:, :2].round(9), axis=0, return_index=True)
    return P[keep, 2]


@pytest.mark.mpi
def test_mixed_form_converges_to_the_incompressible_layer_linearly_in_one_half_minus_nu():
    """A profiled load on a free-sided 2D layer: the interface displacement at nu = 1/2 - eps
    differs from the nu = 1/2 one by c eps (1/lambda = (1 + nu)(1 - 2 nu)/(E nu) is linear
    in eps): the differences fall by 10 per decade of eps (measured ratios 10.0) and the
    incompressible answer differs from the compressible ones (nu = 0.45: 14 %)."""
    s, b = _layer(24, 3, nu=0.5)
    ref = _interface_uy(s, _solve(s, b))
    diffs = []
    for eps in (1e-2, 1e-3, 1e-4):
        s, b = _layer(24, 3, nu=0.5 - eps)
        diffs.append(np.abs(_interface_uy(s, _solve(s, b)) - ref).max() / np.abs(ref).max())
    assert diffs[0] > 1e-3
    np.testing.assert_allclose(np.array(diffs[:-1]) / np.array(diffs[1:]), 10.0, rtol=0.05)
    s, b = _layer(24, 3, nu=0.45)
    assert np.abs(_interface_uy(s, _solve(s, b)) - ref).max() / np.abs(ref).max() > 0.05


def test_the_displacement_form_refuses_nu_one_half():
    with pytest.raises(ValueError, match=r"nu = 0.5 .* needs the mixed formulation"):
        _layer(4, 1, nu=0.5, formulation="displacement")
    with pytest.raises(ValueError, match=r"nu must lie in \[0, 0.5\]"):
        _layer(4, 1, nu=0.51)


@pytest.mark.parametrize("formulation", ["mixed", "displacement"])
def test_iterations_stay_bounded_as_the_mesh_is_refined(formulation):
    """3D layer, cells refined 2x in every direction: the multigrid-preconditioned solve
    needs about as many iterations on the fine mesh as on the coarse one (rtol 1e-10;
    measured 28 -> 31 mixed, 13 -> 14 displacement), where a one-level preconditioner
    (Jacobi) needs about twice as many."""
    its = []
    for n in (1, 2):
        s, b = _layer(8 * n, 2 * n, nz=2 * n, formulation=formulation)
        _solve(s, b)
        its.append(s.stats["iterations"][0])
    assert its[1] <= 1.25 * its[0] + 2, its
