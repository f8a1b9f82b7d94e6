"""ehd3d verification against independent values: exact solutions of the parts, the
coupled 2D solver against the reduced model (with and without a slip b(x)), the 3D
solver with roller sides against the 2D (plane-strain) one and the side-wall
correction of a wide duct, the convective term against the first-order inertial
correction of lubrication theory, the layer's load against the fluid's momentum
balance, a 2-rank solve against a 1-rank one, and geo's facet tags carried onto the
fluid and solid parts (ehd3d.regions) as the regions the coupled problem uses."""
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
from ranks import assert_same_solve, serial_on_root, summary  # noqa: E402

import ehd_reduced as er  # noqa: E402
from ehd3d import units  # noqa: E402
from geo import tags  # noqa: E402
from ehd3d.problem import FSIProblem, Physics  # noqa: E402
from ehd3d.regions import boundary_facets  # noqa: E402
from ehd3d.solid import Solid  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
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
    M = E * (1 - nu) / ((1 + nu) * (1 - 2 * nu))  # confined (P-wave) modulus lambda + 2G
    exact_y = p * (H + delta - x[:, 1]) / M  # linear through the layer, upward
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


def _reduced_case(nu, delta_mm, xi, bb=0.0):
    sysm = er.System(L=0.05, H=10e-6, Delta_max=delta_mm * 1e-3, E=9.5e3, nu=nu, mu=MU, rho=1e3, Q=6.25e-10,
                     kappa=0.2)
    d = sysm.dimensionless()
    red = er.solve(xi, bb, gamma=d.gamma, kappa=0.2, phi0=d.phi0, p0_bar=35.0)
    return sysm, red


def _coupled_2d(nx, xi, delta_mm=1.0, nu=0.3, comm=MPI.COMM_WORLD, tol=1e-10, bb=None, split=False, lag=True):
    """The 2D coupled solve of a layer delta_mm xi(x / 10) (x in mm; the reduced model's
    x = x*/(kappa L) = x / 10) with an optional slip b/H = bb(x / 10); returns
    (interface x, gap, reduced result, coupling result, problem)."""
    sysm, red = _reduced_case(nu, delta_mm, xi, 0.0 if bb is None else bb)
    msh, ct = slab(L, H, lambda x: delta_mm * xi(x / 10.0), nx, 2, 4, comm=comm, split=split)
    ph = Physics(L=L, H=H, mu=MU, rho=1e3, E=9.5e3, nu=nu, p0=35.0 * sysm.pressure_scale, flux=Q,
                 slip=None if bb is None else (lambda x: H * bb(x / 10.0)))
    pb = FSIProblem(msh, ct, ph, log=lambda *a: None).setup()
    pb.fluid.lag_jacobian = lag
    xs = pb.x_if[:, 0]
    gred = np.interp(xs / 10.0, red.x, red.gap)
    d0 = np.zeros_like(pb.x_if)
    d0[:, 1] = (gred - 1) * H
    res = pb.solve(d0, red.p[0] * sysm.pressure_scale, tolerance=tol)
    return xs, 1 + res.d_if[:, 1] / H, red, res, pb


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
        xs, g3, red, res, _ = _coupled_2d(400, _xi, delta_mm=delta)
        gred = red.gap_at(xs / 10.0)
        assert res.converged and res.iterations <= 8
        rel.append(np.abs(g3 - gred).max() / np.abs(gred - 1).max())
        bk.append(delta / 50.0 / 0.2)
        assert rel[-1] < bk[-1] ** 2
    order = np.log(rel[0] / rel[1]) / np.log(bk[0] / bk[1])
    assert 1.5 < order < 2.5, (rel, order)


@pytest.mark.parametrize("bb", [None, _xi])
def test_a_lagged_fluid_jacobian_gives_the_same_gap_with_fewer_factorisations(bb):
    """The fluid's chord Newton keeping an earlier coupling iteration's factorisation (the
    default) against a fresh Jacobian at every coupling iteration: the same coupled gap to
    the Newton tolerance, far fewer factorisations (measured 2 against 8 on fig3b Table II 2D
    fine), also with slip (the Nitsche terms move with the mesh)."""
    xs, g_lag, _, res_lag, pb_lag = _coupled_2d(60, _xi, delta_mm=1.0, bb=bb)
    xs2, g_new, _, res_new, pb_new = _coupled_2d(60, _xi, delta_mm=1.0, bb=bb, lag=False)
    np.testing.assert_array_equal(xs, xs2)
    assert res_lag.converged and res_new.converged
    assert np.abs(g_lag - g_new).max() < 1e-8 * np.abs(g_new - 1).max()
    f_lag, f_new = pb_lag.fluid.stats["factorisations"], pb_new.fluid.stats["factorisations"]
    assert f_new >= res_new.iterations  # a fresh Jacobian: at least one factorisation per fluid solve
    assert f_lag <= f_new // 2, (f_lag, f_new)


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
@pytest.mark.parametrize("split", [False, True], ids=["partitioner", "fluid|layer"])
def test_one_and_two_ranks_agree(split):
    """Under mpirun -n 2: the coupled solve on both ranks against the same solve on rank 0
    alone. Partitions: dolfinx's (each rank owns fluid, layer and interface points), and
    all fluid on rank 0 with all of the layer on rank 1 (every interface value, load and
    displacement, crosses ranks)."""
    world = MPI.COMM_WORLD
    if world.size != 2:
        pytest.skip("compares a 2-rank solve with a 1-rank one: runs under mpirun -n 2 (make test's mpi pass)")
    xs_w, g_w, _, res_w, pb = _coupled_2d(40, _xi, comm=world, tol=1e-11, split=split)
    owned = world.allgather((pb.fmesh.topology.index_map(2).size_local, pb.smesh.topology.index_map(2).size_local,
                             len(pb.s1_owned)))
    if split:
        assert owned[0][1] == owned[1][0] == 0 and owned[0][0] > 0 and owned[1][1] > 0, owned
    else:
        assert all(min(o) > 0 for o in owned), owned  # each rank owns fluid, layer and interface points
    def serial(comm):
        xs_s, g_s, _, res_s, _ = _coupled_2d(40, _xi, comm=comm, tol=1e-11)
        return summary(xs_s, g_s, res_s)
    assert_same_solve(summary(xs_w, g_w, res_w), serial_on_root(world, "navier-stokes", serial))


def _bb(s):
    """A slip length varying along the channel, b/H from 0.1 to 0.9 (reduced x in [-5, 5])."""
    return 0.5 + 0.4 * np.sin(np.pi * np.asarray(s) / 5.0)


@pytest.mark.slow
def test_coupled_2d_with_slip_varying_in_x_converges_to_the_reduced_model():
    """Navier slip b(x) on the bottom wall (Nitsche-Robin) against the reduced model with
    the same b(x): at beta/kappa = 0.1 and 0.05 the relative gap difference is below the
    Winkler model's (beta/kappa)^2 and falls at order ~2 (measured 5.3e-3 and 1.6e-3,
    order 1.76, on nx = 400 where the discretisation error is ~1e-4). The slip itself
    changes the gap by 5.9e-2 and 1.2e-1 relative (the reduced model with and without
    it), ten times more than these differences: a solver that ignored b(x) would fail."""
    rel, bk = [], []
    for delta in (1.0, 0.5):
        xs, g3, red, res, _ = _coupled_2d(400, _xi, delta_mm=delta, bb=_bb)
        assert res.converged
        gred = red.gap_at(xs / 10.0)
        rel.append(np.abs(g3 - gred).max() / np.abs(gred - 1).max())
        bk.append(delta / 50.0 / 0.2)
        assert rel[-1] < bk[-1] ** 2, (rel, bk)
        no_slip = _reduced_case(0.3, delta, _xi)[1].gap_at(xs / 10.0)
        assert np.abs(no_slip - gred).max() / np.abs(gred - 1).max() > 5 * bk[-1] ** 2
    order = np.log(rel[0] / rel[1]) / np.log(bk[0] / bk[1])
    assert 1.5 < order < 2.5, (rel, order)


def _channel_pressure_drop(h_of, *, L_ch, H_ch, q, rho, nx=20, ny_f=4):
    """A rigid 2D channel 0 <= y <= h(x) (the ALE mesh motion of the coupled solver with a
    prescribed interface displacement), flux q: returns p_in - p_out (Pa)."""
    msh, ct = slab(L_ch, H_ch, lambda x: 0.1 + 0 * x, nx, ny_f, 1)
    ph = Physics(L=L_ch, H=H_ch, mu=MU, rho=rho or 1.0, E=1e4, nu=0.3, p0=0.0, flux=q, inertia=rho > 0)
    pb = FSIProblem(msh, ct, ph, log=lambda *a: None).setup()
    d = np.zeros_like(pb.x_if)
    d[:, 1] = h_of(pb.x_if[:, 0]) - H_ch
    pb.move_fluid(d)
    pb.fluid.solve(0.0)
    return float(pb.fluid.p_in.value)


@pytest.mark.parametrize("expanding", [True, False])
def test_convective_term_gives_the_inertial_correction_of_lubrication_theory(expanding):
    """Steady flow, flux q per unit width, in a slowly varying channel 0 < y < h(x).
    At first order in rho, u = u0 + rho u1 with u0 = (6 q / h) eta (1 - eta) (eta = y / h)
    and, from the stream function q (3 eta^2 - 2 eta^3),
        u0 u0_x + v0 u0_y = -(q^2 h' / h^3) s'(eta)^2,  s' = 6 eta (1 - eta);
    mu u1_yy = P1 + that, u1 = 0 at the walls and zero net flux give
        P1 = (6 / h^3) int (q^2 h' / h^3) s'^2 y (h - y) dy = (54/35) q^2 h' / h^3,
    so dp/dx = -12 mu q / h^3 + (54/35) rho q^2 h' / h^3 and
        p_in - p_out = 12 mu q int h^-3 dx - (27/35) rho q^2 (1/h_in^2 - 1/h_out^2):
    an expanding channel recovers pressure (a smaller drop), a contracting one loses more.
    (A parabolic-profile momentum integral, (6/5) rho d/dx(q^2/h), gives 6/5 instead of
    54/35: 22 % less, which this test tells apart.) Here Re delta ~ 0.05: the correction
    is 0.29 % of the drop; measured against the formula to 5e-4 of itself."""
    from scipy.integrate import quad
    Lc, Hc, q, rho = 1.0, 0.01, 5.0, 1e3  # mm, mm, mm^2/s, kg/m^3: Re = rho q / mu = 5, delta = H / L = 0.01

    def h_of(x):  # from Hc to 2 Hc (or back), h' = 0 at both ends (fully developed there)
        c = np.cos(np.pi * (np.asarray(x) + Lc) / (2 * Lc))
        return Hc * (1.5 - 0.5 * c) if expanding else Hc * (1.5 + 0.5 * c)

    stokes = _channel_pressure_drop(h_of, L_ch=Lc, H_ch=Hc, q=q, rho=0.0)
    inertial = _channel_pressure_drop(h_of, L_ch=Lc, H_ch=Hc, q=q, rho=rho)
    viscous = 12 * MU * q * quad(lambda x: h_of(x) ** -3, -Lc, Lc, epsabs=0, epsrel=1e-12)[0]
    correction = -27 / 35 * units.density(rho) * q**2 * (1 / h_of(-Lc) ** 2 - 1 / h_of(Lc) ** 2)
    assert (correction < 0) == expanding
    # the Stokes run is lubrication theory up to the polyline wall (second order in nx) and delta^2
    assert stokes == pytest.approx(viscous, rel=2e-3)
    assert abs(inertial - stokes) > 0.002 * stokes  # inertia changes the answer measurably
    assert (inertial - stokes) == pytest.approx(correction, rel=5e-3)


def _layer_force(pb):
    """Sum over the layer's interface dofs of its load, per component (all ranks)."""
    dofs, f = pb.layer_load()
    out, start = np.zeros(pb.gdim), 0
    for c, (_, _, _, sd, _) in enumerate(pb.transfer):
        out[c] = f[start:start + len(sd)].sum()
        start += len(sd)
    return pb.comm.allreduce(out)


def _fluid_momentum_balance(pb):
    """Force of the fluid on the layer from the fluid's global momentum balance, without the
    interface: the inlet and outlet tractions -p_in n and -p0 n (their weak conditions), the
    traction mu grad(u) n - p n of the bottom wall, and the momentum flux rho u (u.n)
    through inlet and outlet: F = sum of those tractions - flux (the interface takes the rest)."""
    fl = pb.fluid
    u, p = ufl.split(fl.w)
    n = ufl.FacetNormal(fl.msh)
    ds = ufl.Measure("ds", domain=fl.msh, subdomain_data=fl.ft)
    rho = units.density(pb.phys.rho) if pb.phys.inertia else 0.0
    p_in, p0, mu = float(fl.p_in.value), pb.phys.p0, pb.phys.mu
    out = np.zeros(pb.gdim)
    for i in range(pb.gdim):
        e = ufl.as_vector([1.0 if j == i else 0.0 for j in range(pb.gdim)])
        inlet, outlet, bottom = ds(tags.INLET), ds(tags.OUTLET), ds(tags.BOTTOM)  # geo's ids on the fluid part
        t = (-p_in * ufl.dot(n, e) * inlet - p0 * ufl.dot(n, e) * outlet
             + ufl.dot(mu * ufl.grad(u) * n - p * n, e) * bottom
             - rho * ufl.dot(u, e) * ufl.dot(u, n) * (inlet + outlet))
        out[i] = pb.comm.allreduce(fem.assemble_scalar(fem.form(t)))
    return out


@pytest.mark.mpi
def test_layer_load_balances_the_fluid_momentum():
    """The coupled 2D solution: the layer's load vector summed over its interface dofs
    (the fluid's residual there) equals the force from the fluid's momentum balance over
    the other boundaries, assembled independently; y: about the bottom pressure integral,
    which the reduced model gives to its (beta/kappa)^2 accuracy."""
    xs, g, red, res, pb = _coupled_2d(40, _xi)
    F = _layer_force(pb)
    B = _fluid_momentum_balance(pb)
    assert F[1] > 0  # the fluid pushes the layer up, toward its platform
    scale_x = res.p_in * H  # the inlet's pressure force, the largest term of the x balance
    assert abs(F[0] - B[0]) < 2e-5 * scale_x, (F, B)  # measured 2.2e-6 (nx = 40)
    assert F[1] == pytest.approx(B[1], rel=1e-9)  # measured 1e-15
    sysm = _reduced_case(0.3, 1.0, _xi)[0]
    lift_reduced = sysm.pressure_scale * np.trapezoid(red.p, red.x) * 10.0  # dx* = kappa L dx, kappa L = 10 mm
    assert F[1] == pytest.approx(lift_reduced, rel=0.1 ** 2)


@pytest.mark.mpi
def test_3d_with_roller_sides_is_the_plane_strain_solve_with_the_duct_side_wall_correction():
    """A 3D half domain (W = 5 mm, symmetry plane z = 0) on the 2D mesh extruded in z, with
    the layer's side face on rollers: the layer is then in plane strain, so the 3D gap is
    the same at every z and equals the 2D coupled gap up to the fluid's no-slip side wall.
    That wall is the one 3D effect: for a wide duct of half-width W and height h the flux
    at a given pressure gradient is (h^3 W / 12 mu)(-p') (1 - c h / W), with
    c = (96 / pi^5) sum_{odd n} n^-5 = 0.315 (the classical 1 - 0.630 h / w of a duct of full
    width w = 2W), so the 3D pressure drop exceeds the 2D one by
    int h^-3 / (1 - c h / W) dx / int h^-3 dx - 1 (h the gap along the midplane),
    1.23e-3 here; measured 1.31e-3 (the wall layer, ~2 H wide, on two graded cells).
    The gaps differ by 2.5e-4 of the deformation, below the side-wall bound c max(g) H / W."""
    W, nu, delta = 5.0, 0.3, 1.0
    sysm, red = _reduced_case(nu, delta, _xi)
    p0 = 35.0 * sysm.pressure_scale

    def solve(W=None):
        z = None if W is None else np.array([0.0, W - 10 * H, W - H, W])  # cells H and 9 H at the side wall
        msh, ct = slab(L, H, lambda x: delta * _xi(x / 10.0), 20, 1, 2, W=W, nz=0 if W is None else 3, z_nodes=z)
        ph = Physics(L=L, H=H, mu=MU, rho=1e3, E=9.5e3, nu=nu, p0=p0, flux=Q if W is None else Q * W, W=W,
                     symmetric=W is not None, layer_sides="rollers")
        pb = FSIProblem(msh, ct, ph, log=lambda *a: None).setup()
        d0 = np.zeros_like(pb.x_if)
        d0[:, 1] = (red.gap_at(pb.x_if[:, 0] / 10.0) - 1) * H
        res = pb.solve(d0, red.p[0] * sysm.pressure_scale, tolerance=1e-10)
        return pb.x_if, 1 + res.d_if[:, 1] / H, res

    x2, g2, r2 = solve()
    x3, g3, r3 = solve(W)
    assert r3.converged and r3.iterations <= 8
    o2 = np.argsort(x2[:, 0])
    xs, g2 = x2[o2, 0], g2[o2]
    # every span-wise column of interface points has one gap (plane strain)
    cols = np.searchsorted(xs, x3[:, 0] - 1e-9)
    np.testing.assert_allclose(x3[:, 0], xs[cols], atol=1e-9)
    lo, hi = np.full(xs.size, np.inf), np.full(xs.size, -np.inf)
    np.minimum.at(lo, cols, g3)
    np.maximum.at(hi, cols, g3)
    assert (hi - lo).max() < 1e-5 * (g2 - 1).max()  # measured 1.5e-6
    mid = np.abs(x3[:, 2]) < 1e-12
    gm = g3[mid][np.argsort(x3[mid, 0])]
    c = 96 / np.pi**5 * sum(n**-5.0 for n in range(1, 200, 2))
    assert c == pytest.approx(0.315, abs=1e-3)
    assert np.abs(gm - g2).max() < c * g2.max() * H / W * np.abs(g2 - 1).max()
    # the pressure drop: 3D over 2D against the side-wall correction on the 3D midplane gap
    xf = np.linspace(-L, L, 20001)
    h3 = H * np.interp(xf, xs, gm)
    h2 = H * np.interp(xf, xs, g2)
    expected = np.trapezoid(h3**-3 / (1 - c * h3 / W), xf) / np.trapezoid(h2**-3, xf) - 1
    measured = (r3.p_in - p0) / (r2.p_in - p0) - 1
    assert expected == pytest.approx(1.23e-3, rel=0.05)
    assert measured == pytest.approx(expected, rel=0.15)


# ---------------------------------------------------------------- regions: geo's facet tags
def _geo_mesh(name, symmetry=None):
    import geo
    text = (ROOT / "scenes" / f"{name}.toml").read_text()
    if symmetry is False:
        assert "symmetry = true" in text
        text = text.replace("symmetry = true", "symmetry = false")
    return geo.build(geo.loads(text, source=f"{name}.toml"), level="coarse", comm=MPI.COMM_WORLD)


@pytest.mark.mpi
@pytest.mark.parametrize("name, symmetry", [("fig3b-table1-2d", None), ("fig3b-table1-wL10", True),
                                            ("fig3b-table1-wL10", False)])
def test_geo_facet_tags_are_carried_onto_both_parts(name, symmetry):
    """ehd3d.regions.transfer puts geo's facet tags (geo.tags ids, as geo.mesh writes them)
    onto the fluid and solid submeshes: each region of each part has, on every rank, the
    facets that the position search (the fallback for meshes without tags) finds, and the
    number of facets geo counted for it (mesh.json's 'facets'); the interface, an interior
    facet set of the whole mesh, is a boundary of both parts with the same facets."""
    from dolfinx import mesh as dmesh

    from ehd3d import regions
    g = _geo_mesh(name, symmetry)
    msh, info = g.mesh, g.info
    sym = bool(info.get("symmetry"))
    tdim, comm = msh.topology.dim, msh.comm
    by_pos = regions.tag_by_position(msh, g.cell_tags, L=info["L"], H=info["H"], W=info["W"], symmetric=sym)
    n_owned = msh.topology.index_map(tdim - 1).size_local
    owned = lambda t: (t.indices[t.indices < n_owned], t.values[t.indices < n_owned])
    np.testing.assert_array_equal(owned(by_pos)[0], owned(g.facet_tags)[0])  # the same facets, the same ids
    np.testing.assert_array_equal(owned(by_pos)[1], owned(g.facet_tags)[1])
    midpoints = {}
    for part, cid in (("fluid", tags.FLUID), ("solid", tags.SOLID)):
        sub, _, vmap, _ = dmesh.create_submesh(msh, tdim, g.cell_tags.find(cid))
        names = tags.part_facets(part, tdim, sym)
        from_geo = regions.transfer(msh, g.facet_tags, sub, vmap, names, part)
        from_pos = regions.transfer(msh, by_pos, sub, vmap, names, part)
        np.testing.assert_array_equal(from_geo.indices, from_pos.indices)
        np.testing.assert_array_equal(from_geo.values, from_pos.values)
        for n in names:
            f = from_geo.find(tags.id_of(n))
            assert comm.allreduce(f.size) == info["facets"][n], (part, n)
        f = from_geo.find(tags.INTERFACE)
        mid = dmesh.compute_midpoints(sub, tdim - 1, f)
        assert np.abs(mid[:, 1] - info["H"]).max(initial=0.0) < 1e-9
        midpoints[part] = np.concatenate(comm.allgather(np.round(mid, 9)))
    key = lambda m: m[np.lexsort(m.T[::-1])]
    np.testing.assert_array_equal(key(midpoints["fluid"]), key(midpoints["solid"]))


@pytest.mark.mpi
def test_the_coupled_problem_takes_its_regions_from_the_mesh_tags():
    """FSIProblem uses the facet tags it is given, not positions: a mesh whose tags swap the
    inlet and the outlet gets its inlet (the flux constraint and p_in) at x = +L, so the flow
    in the rigid channel runs toward -x, the mirror image (the same pressure drop); without
    tags it is tagged by position, inlet at x = -L, and gives the geo-tagged solve."""
    from dolfinx import mesh as dmesh

    from ehd3d.run import prepare
    g = _geo_mesh("fig3b-table1-2d")
    ft = g.facet_tags
    swap = {tags.INLET: tags.OUTLET, tags.OUTLET: tags.INLET}
    swapped = dmesh.meshtags(g.mesh, ft.dim, ft.indices, np.array([swap.get(v, v) for v in ft.values], np.int32))
    ph = prepare(ROOT / "scenes" / "fig3b-table1-2d.toml", "coarse").physics()
    ph.fluid_model, ph.inertia = "stokes", False
    x_inlet, drops, flows = {}, {}, {}
    for how, tags_given in (("geo", ft), ("swapped", swapped), ("position", None)):
        pb = FSIProblem(g.mesh, g.cell_tags, ph, facet_tags=tags_given, log=lambda *a: None).setup()
        assert pb.facets_from == ("position" if tags_given is None else "mesh facet tags")
        fl = pb.fluid
        mid = dmesh.compute_midpoints(fl.msh, fl.fdim, fl.facets["inlet"])
        x_inlet[how] = pb.comm.allgather(mid[:, 0].tolist())
        fl.solve(ph.p0)  # the rigid channel
        drops[how] = float(fl.p_in.value) - ph.p0
        ux = fem.form(fl.w.sub(0)[0] * ufl.dx(domain=fl.msh))
        flows[how] = pb.comm.allreduce(fem.assemble_scalar(ux))
    xs = lambda how: {round(x, 9) for xl in x_inlet[how] for x in xl}
    assert xs("geo") == xs("position") == {-ph.L} and xs("swapped") == {ph.L}
    assert drops["geo"] > 0 and drops["swapped"] == pytest.approx(drops["geo"], rel=1e-9)
    assert flows["geo"] > 0 and flows["swapped"] == pytest.approx(-flows["geo"], rel=1e-9)
    assert (drops["position"], flows["position"]) == (pytest.approx(drops["geo"], rel=1e-12),
                                                      pytest.approx(flows["geo"], rel=1e-12))
