"""ehd3d verification: exact solutions of the parts, the coupled 2D solver against
the reduced model, and 1 vs 2 MPI ranks."""
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.dolfinx
dolfinx = pytest.importorskip("dolfinx")  # the marker keeps this file out of the host run
import ufl  # noqa: E402
from dolfinx import fem  # noqa: E402
from dolfinx.fem.petsc import assemble_vector  # noqa: E402
from mpi4py import MPI  # noqa: E402
from petsc4py import PETSc  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from fsi_meshes import slab  # noqa: E402

import ehd_reduced as er  # noqa: E402
from ehd3d import units  # noqa: E402
from ehd3d.problem import FSIProblem, Physics  # noqa: E402
from ehd3d.regions import boundary_facets  # noqa: E402
from ehd3d.solid import Solid  # noqa: E402

L, H = 50.0, 0.01  # mm
MU, Q = 1e-3, units.flow_per_width(6.25e-10)


def _uniform_pressure_load(solid, facets, p):
    msh = solid.msh
    from ehd3d.regions import facet_tags
    ft = facet_tags(msh, {"interface": facets["interface"]}, {"interface": 1})
    ds = ufl.Measure("ds", domain=msh, subdomain_data=ft)
    v = ufl.TestFunctions(solid.S)[0] if solid.formulation == "mixed" else ufl.TestFunction(solid.S)
    n = ufl.FacetNormal(msh)  # outward from the layer: -y on the interface
    b = assemble_vector(fem.form(-p * ufl.inner(n, v) * ds(1)))  # the fluid pushes the layer up
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    arr = b.array.copy()
    b.destroy()
    return np.arange(arr.size), arr


@pytest.mark.mpi
@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("formulation", ["mixed", "displacement"])
@pytest.mark.parametrize("nu", [0.3, 0.49, 0.499])
def test_confined_layer_is_exact(dim, formulation, nu):
    """Uniform layer, uniform pressure, rollers on its ends (and sides): the interface
    moves toward the platform by p Delta / (lambda + 2G), exactly, and u_x = 0."""
    delta, E, p = 1.0, 9.5e3, 100.0
    W = 5.0 if dim == 3 else None
    msh, ct = slab(L, H, lambda x: delta + 0 * x, 6, 1, 3, W=W, nz=2)
    smesh, *_ = dolfinx.mesh.create_submesh(msh, msh.topology.dim, ct.find(2))
    sym = dim == 3  # the box spans 0 <= z <= W: z = 0 is a symmetry plane
    facets = boundary_facets(smesh, L=L, H=H, W=W, symmetric=sym, part="solid")
    solid = Solid(smesh, facets, E=E, nu=nu, ends="rollers", sides="rollers", symmetric=sym,
                  formulation=formulation)
    dofs, f = _uniform_pressure_load(solid, facets, p)
    sol = solid.solve(dofs, f)
    u = sol.sub(0).collapse() if formulation == "mixed" else sol
    V = u.function_space
    x = V.tabulate_dof_coordinates()
    vals = u.x.array.reshape(-1, msh.geometry.dim)
    lam, G = er.lame(E, nu)
    exact_y = p * (H + delta - x[:, 1]) / (lam + 2 * G)  # linear through the layer, upward
    assert np.abs(vals[:, 1] - exact_y).max() < 1e-10 * exact_y.max()
    assert np.abs(vals[:, 0]).max() < 1e-10 * exact_y.max()


@pytest.mark.mpi
@pytest.mark.parametrize("bb", [0.0, 0.5, 10.0])
def test_rigid_slit_poiseuille_with_slip(bb):
    """Rigid slit: flux exactly Q and the pressure drop 12 mu Q 2L / H^3 (1 + bb)/(1 + 4 bb)."""
    msh, ct = slab(L, H, lambda x: 1.0 + 0 * x, 20, 2, 2)
    ph = Physics(L=L, H=H, mu=MU, rho=1e3, E=9.5e3, nu=0.3, p0=20.0, flux=Q,
                 slip=None if bb == 0 else (lambda x: bb * H + 0 * x))
    pb = FSIProblem(msh, ct, ph).setup()
    pb.fluid.solve(0.0)
    dp = float(pb.fluid.p_in.value) - 20.0
    assert dp == pytest.approx(12 * MU * Q * 2 * L / H**3 * (1 + bb) / (1 + 4 * bb), rel=1e-10)
    assert pb.fluid.flux(pb.fluid.w.x.petsc_vec) == pytest.approx(Q, rel=1e-12)
    # the profile is the exact one with slip, u = 6 Q/H (eta (1 - eta) + bb (1 - eta^2)) / (1 + 4 bb), at the dofs
    u = pb.fluid.w.sub(0).collapse()
    xy = u.function_space.tabulate_dof_coordinates()
    ux = u.x.array.reshape(-1, 2)[:, 0]
    eta = xy[:, 1] / H
    exact = Q / H * 6 * (eta * (1 - eta) + bb * (1 - eta**2)) / (1 + 4 * bb)
    assert np.abs(ux - exact).max() < 1e-9 * exact.max()


def _reduced_case(nu, delta_mm, xi):
    sysm = er.System(L=0.05, H=10e-6, Delta_max=delta_mm * 1e-3, E=9.5e3, nu=nu, mu=MU, rho=1e3, Q=6.25e-10,
                     kappa=0.2)
    d = sysm.dimensionless()
    red = er.solve(xi, 0.0, gamma=d.gamma, kappa=0.2, phi0=d.phi0, p0_bar=35.0)
    return sysm, red


def _coupled_2d(nx, xi, delta_mm=1.0, nu=0.3, comm=MPI.COMM_WORLD, tol=1e-10):
    sysm, red = _reduced_case(nu, delta_mm, xi)
    msh, ct = slab(L, H, lambda x: delta_mm * xi(x / 10.0), nx, 2, 4, comm=comm)
    ph = Physics(L=L, H=H, mu=MU, rho=1e3, E=9.5e3, nu=nu, p0=35.0 * sysm.pressure_scale, flux=Q)
    pb = FSIProblem(msh, ct, ph, log=lambda *a: None).setup()
    xs = pb.x_if[:, 0]
    gred = np.interp(xs / 10.0, red.x, red.gap)
    d0 = np.zeros_like(pb.x_if)
    d0[:, 1] = (gred - 1) * H
    res = pb.solve(d0, red.p[0] * sysm.pressure_scale, tolerance=tol)
    return xs, 1 + res.d_if[:, 1] / H, red, res


def _xi(s):
    return 0.75 + 0.25 * np.cos(np.pi * np.asarray(s))


@pytest.mark.slow
def test_coupled_2d_converges_to_the_reduced_model_as_beta_over_kappa_squared():
    """A profiled, compressible (nu = 0.3) layer of thickness Delta = 1 and 0.5 mm
    (beta/kappa = 0.1, 0.05) on a mesh fine enough that the discretisation error is
    below the model error: the relative gap difference is below (beta/kappa)^2 and
    falls with it at order 2 (the Winkler model's asymptotic error)."""
    rel, bk = [], []
    for delta in (1.0, 0.5):
        xs, g3, red, res = _coupled_2d(400, _xi, delta_mm=delta)
        gred = red.gap_at(xs / 10.0)
        assert res.converged and res.iterations <= 8
        rel.append(np.abs(g3 - gred).max() / np.abs(gred - 1).max())
        bk.append(delta / 50.0 / 0.2)
        assert rel[-1] < bk[-1] ** 2
    order = np.log(rel[0] / rel[1]) / np.log(bk[0] / bk[1])
    assert 1.5 < order < 2.5, (rel, order)


@pytest.mark.slow
def test_coupled_2d_mesh_convergence_order():
    """Midplane gap at x = 0 on nx = 100, 200, 400 against nx = 800: fitted order ~ 2."""
    g = {}
    for nx in (100, 200, 400, 800):
        xs, g3, *_ = _coupled_2d(nx, _xi, delta_mm=0.5)
        g[nx] = np.interp(0.0, xs, g3)
    h = np.array([1 / 100, 1 / 200, 1 / 400])
    err = np.array([abs(g[n] - g[800]) for n in (100, 200, 400)])
    slope = np.polyfit(np.log(h), np.log(err), 1)[0]
    assert 1.6 < slope < 2.6, (err, slope)


@pytest.mark.mpi
def test_one_and_two_ranks_agree():
    xs_w, g_w, *_ = _coupled_2d(40, _xi, comm=MPI.COMM_WORLD, tol=1e-11)
    xs_s, g_s, *_ = _coupled_2d(40, _xi, comm=MPI.COMM_SELF, tol=1e-11)
    np.testing.assert_allclose(xs_w, xs_s, rtol=0, atol=1e-12)
    assert np.abs(g_w - g_s).max() < 1e-8
