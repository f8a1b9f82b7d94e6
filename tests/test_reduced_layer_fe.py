"""The extended layer's cross-section shapes (ehd_reduced.layer.CrossSection) against a fresh
finite-element solve with dolfinx: a plane-strain section of half-width 1 and thickness r,
bonded at the top, free or clamped at its sides, under a uniform pressure on its bottom face
(Q2 quadrilaterals, displacement form, MUMPS), written here with no code shared with
ehd_reduced or ehd3d."""
import numpy as np
import pytest

pytestmark = pytest.mark.dolfinx
dolfinx = pytest.importorskip("dolfinx")
import ufl  # noqa: E402
from dolfinx import fem, mesh  # noqa: E402
from dolfinx.fem.petsc import LinearProblem  # noqa: E402
from mpi4py import MPI  # noqa: E402

from ehd_reduced import layer as ly  # noqa: E402


def _section_fe(r, nu, sides, nz=240, ny=24):
    msh = mesh.create_rectangle(MPI.COMM_SELF, [[-1.0, 0.0], [1.0, r]], [nz, ny], mesh.CellType.quadrilateral)
    V = fem.functionspace(msh, ("Lagrange", 2, (2,)))
    lam, G = nu / (1 - nu), (1 - 2 * nu) / (2 * (1 - nu))  # lambda + 2 G = 1
    u, w = ufl.TrialFunction(V), ufl.TestFunction(V)

    def eps(a):
        return ufl.sym(ufl.grad(a))

    def sigma(a):
        return 2 * G * eps(a) + lam * ufl.tr(eps(a)) * ufl.Identity(2)

    fdim = 1
    top = mesh.locate_entities_boundary(msh, fdim, lambda x: np.isclose(x[1], r))
    bcs = [fem.dirichletbc(np.zeros(2), fem.locate_dofs_topological(V, fdim, top), V)]
    if sides == "clamped":
        side = mesh.locate_entities_boundary(msh, fdim, lambda x: np.isclose(np.abs(x[0]), 1.0))
        bcs.append(fem.dirichletbc(np.zeros(2), fem.locate_dofs_topological(V, fdim, side), V))
    bottom = mesh.locate_entities_boundary(msh, fdim, lambda x: np.isclose(x[1], 0.0))
    tags = mesh.meshtags(msh, fdim, np.sort(bottom), np.ones(len(bottom), np.int32))
    ds = ufl.Measure("ds", domain=msh, subdomain_data=tags)
    a = ufl.inner(sigma(u), eps(w)) * ufl.dx
    L = ufl.inner(ufl.as_vector((0.0, 1.0)), w) * ds(1)  # the pressure pushes into the layer (+y)
    uh = LinearProblem(a, L, bcs=bcs, petsc_options={"ksp_type": "preonly", "pc_type": "lu",
                                                     "pc_factor_mat_solver_type": "mumps"}).solve()
    from dolfinx import geometry
    z = np.array([0.0, 0.5, 0.9, 0.99, 1.0 - 1e-12])
    pts = np.stack([z, np.zeros_like(z), np.zeros_like(z)], 1)
    tree = geometry.bb_tree(msh, 2)
    cells = geometry.compute_colliding_cells(msh, geometry.compute_collisions_points(tree, pts), pts)
    vals = np.array([uh.eval(pts[i], cells.links(i)[:1])[1] for i in range(len(z))])
    return z, vals / r  # over the plane-strain (Winkler) value r


@pytest.mark.parametrize("r,nu,sides", [(0.3, 0.46, "free"), (0.6, 0.49, "free"), (0.3, 0.46, "clamped")])
def test_cross_section_against_dolfinx(r, nu, sides):
    z, fe = _section_fe(r, nu, sides)
    sec = ly.CrossSection((r, r * 1.01), nu=nu, sides=sides)
    ours = sec.shape_at(r, z)
    # both converge slowly at the corner where a free side meets the bonded platform (a stress
    # singularity): Q2 on 240 x 24 cells and degree 8 here differ by < 0.2 % of the centre value
    assert ours[0] == pytest.approx(fe[0], rel=3e-3), (ours, fe)
    np.testing.assert_allclose(ours, fe, rtol=0, atol=4e-3 * np.abs(fe).max())
