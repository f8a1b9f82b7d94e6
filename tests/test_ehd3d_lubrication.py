"""The lubrication fluid model (ehd3d.lubrication): the film against the rigid slit's and
the rectangular duct's exact answers, its order of accuracy on a prescribed gap, the
coupled film + layer against the Navier-Stokes model on the same meshes (2D, and 3D with
the side walls), and 1 against 2 MPI ranks."""
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.dolfinx
dolfinx = pytest.importorskip("dolfinx")  # the marker keeps this file out of the host run
from mpi4py import MPI  # noqa: E402
from scipy.integrate import quad  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from fsi_meshes import slab  # noqa: E402
from ranks import assert_same_solve, serial_on_root, summary  # noqa: E402

import ehd_reduced as er  # noqa: E402
from ehd3d import units  # noqa: E402
from ehd3d.lubrication import C_NO_SLIP, Film, LubricationProblem, side_wall_coefficient  # noqa: E402
from ehd3d.fsi import coupled_problem  # noqa: E402
from ehd3d.problem import FSIProblem, Physics  # noqa: E402

L, H = 50.0, 0.01  # mm
MU, Q = 1e-3, units.flow_per_width(6.25e-10)
P0 = 20.0


def _physics(bb=None, W=None, **kw):
    slip = None if bb is None else (lambda x: bb * H + 0 * np.asarray(x))
    return Physics(L=L, H=H, mu=MU, rho=1e3, E=9.5e3, nu=0.3, p0=P0, flux=Q if W is None else Q * W, W=W,
                   symmetric=W is not None, slip=slip, fluid_model="lubrication", **kw)


def _film_1d(nx, bb=None):
    x = np.linspace(-L, L, nx + 1)
    return Film(np.stack([x[:-1], x[1:]], axis=1)[:, :, None], _physics(bb))


def _film_2d(nx, z_nodes, bb=None, **kw):
    x = np.linspace(-L, L, nx + 1)
    quads = [[(x[i], z_nodes[j]), (x[i + 1], z_nodes[j]), (x[i], z_nodes[j + 1]), (x[i + 1], z_nodes[j + 1])]
             for i in range(nx) for j in range(len(z_nodes) - 1)]
    return Film(np.array(quads), _physics(bb, W=float(z_nodes[-1])), **kw)


@pytest.mark.parametrize("bb", [0.0, 0.5, 10.0])
def test_rigid_slit_with_slip(bb):
    """Uniform gap H: the pressure drop is 12 mu Q 2L / H^3 (1 + b/H)/(1 + 4 b/H) to round-off
    (Q2 holds the linear pressure), the flux through the inlet (its reaction) is Q, and
    without slip the film has no slip factor at all (b is None)."""
    film = _film_1d(20, None if bb == 0 else bb)
    assert (film.b is None) == (bb == 0)
    p_in = film.solve(np.zeros(film.dofs))
    assert p_in - P0 == pytest.approx(12 * MU * Q * 2 * L / H**3 * (1 + bb) / (1 + 4 * bb), rel=1e-12)
    assert film.inlet_flux() == pytest.approx(Q, rel=1e-10)
    assert np.abs(film.p.x.array - (p_in + (P0 - p_in) * (film.x[:, 0] + L) / (2 * L))).max() < 1e-10 * p_in


def test_rigid_duct_with_side_walls():
    """3D, half domain 0 < z < W with a no-slip side wall at z = W, uniform gap H: the exact
    flux of the duct (Fourier series, Cornish 1928), Q = (w H^3 / 12 mu)(-p')
    [1 - (192/pi^5)(H/w) sum_odd tanh(n pi w / 2H)/n^5], w = 2W, against the film with
    the side-wall line term (exact up to exp(-pi W/H)); neglected, the film misses it
    by 0.315 H/W = 6.3e-4 here."""
    W = 5.0
    w = 2 * W
    series = sum(np.tanh(n * np.pi * w / (2 * H)) / n**5 for n in range(1, 4001, 2))
    factor = 1 - 192 / np.pi**5 * H / w * series
    exact = 12 * MU * Q * 2 * L / H**3 / factor  # flux Q W through the half width W
    z = np.array([0.0, 2.5, 4.5, W - 10 * H, W - H, W])
    for walls, rel in (("corrected", 1e-12), ("neglected", None)):
        film = _film_2d(10, z, side_walls=walls)
        dp = film.solve(np.zeros(film.dofs)) - P0
        if rel is None:
            assert dp == pytest.approx(exact * factor, rel=1e-12)  # the plain slit
            assert abs(dp / exact - 1) > 0.9 * C_NO_SLIP * H / W
        else:
            assert dp == pytest.approx(exact, rel=rel)
            assert film.inlet_flux() == pytest.approx(Q * W, rel=1e-10)


@pytest.mark.parametrize("bb", [None, 0.5])
def test_film_is_fourth_order_on_a_prescribed_gap(bb):
    """A rigid channel with a prescribed gap h(x) = H (1.5 + 0.5 sin(pi x / 20)) and slip
    b = 0.5 H: the pressure drop 12 mu Q int (h + b)/(h^3 (h + 4b)) dx (quadrature), and the
    film's errors on nx = 20, 40, 80 fall at order 4 (measured 3.9, 4.0: the Q2 gap's
    Simpson-like error; the pressure itself is Q2)."""
    hf = lambda x: H * (1.5 + 0.5 * np.sin(np.pi * np.asarray(x) / 20))
    b = 0.0 if bb is None else bb * H
    exact = 12 * MU * Q * quad(lambda x: (hf(x) + b) / (hf(x) ** 3 * (hf(x) + 4 * b)), -L, L, epsabs=0,
                               epsrel=1e-13, limit=500)[0]
    err = []
    for nx in (20, 40, 80):
        film = _film_1d(nx, bb)
        err.append(abs(film.solve(hf(film.x[:, 0]) - H) - P0 - exact) / exact)
    order = np.log2(np.array(err[:-1]) / err[1:])
    assert err[-1] < 5e-6 and np.all(order > 3.5), (err, order)


# ------------------------------------------------------------------ coupled, against Navier-Stokes
def _xi(s):
    return 0.75 + 0.25 * np.cos(np.pi * np.asarray(s))


def _coupled(model, nx, *, W=None, bb=None, comm=MPI.COMM_WORLD, tol=1e-10, **attrs):
    """The coupled solve of the physics tests' 2D case (a 1 mm layer, nu = 0.3, the reduced
    model's x = x / 10 mm), or its 3D half domain of width W with roller sides (plane
    strain: only the fluid's side wall is 3D). Returns (midplane x, gap, result, problem)."""
    sysm = er.System(L=0.05, H=10e-6, Delta_max=1e-3, E=9.5e3, nu=0.3, mu=MU, rho=1e3, Q=6.25e-10, kappa=0.2)
    d = sysm.dimensionless()
    red = er.solve(_xi, 0.0 if bb is None else bb, gamma=d.gamma, kappa=0.2, phi0=d.phi0, p0_bar=35.0)
    if W is None:
        msh, ct = slab(L, H, lambda x: _xi(x / 10.0), nx, 2, 4, comm=comm)
    else:
        z = np.array([0.0, W - 30 * H, W - 10 * H, W - 3 * H, W - H, W - 0.3 * H, W])  # graded to the wall
        msh, ct = slab(L, H, lambda x: _xi(x / 10.0), nx, 1, 2, W=W, nz=z.size - 1, z_nodes=z, comm=comm)
    ph = Physics(L=L, H=H, mu=MU, rho=1e3, E=9.5e3, nu=0.3, p0=35.0 * sysm.pressure_scale,
                 flux=Q if W is None else Q * W, W=W, symmetric=W is not None, layer_sides="rollers",
                 slip=None if bb is None else (lambda x: H * bb(x / 10.0)), fluid_model=model)
    pb = coupled_problem(msh, ct, ph, log=lambda *a: None)
    for k, v in attrs.items():
        setattr(pb, k, v)
    pb.setup()
    d0 = np.zeros_like(pb.x_if)
    d0[:, 1] = (red.gap_at(pb.x_if[:, 0] / 10.0) - 1) * H
    res = pb.solve(d0, red.p[0] * sysm.pressure_scale, tolerance=tol)
    mid = np.ones(len(pb.x_if), dtype=bool) if W is None else np.abs(pb.x_if[:, 2]) < 1e-12
    o = np.argsort(pb.x_if[mid, 0])
    return pb.x_if[mid, 0][o], 1 + res.d_if[mid, 1][o] / H, res, pb


def test_lubrication_against_navier_stokes_2d():
    """The coupled 2D case with both fluid models on the same mesh (nx = 160) and layer.
    The film leaves out terms of relative size (H/L)^2 = 4e-8, |h'|^2 = 3e-6 (reported in
    the estimates) and Re H/L = 4e-7; what remains is the discretisation's difference
    (the Navier-Stokes wall is linear between the vertices, the film's gap is the layer's
    Q2 trace: O(dx^2)): max |gap_lub - gap_NS| / max gap measured 4.9e-4, 8.2e-5 at
    nx = 40, 160; the inlet pressures 1.3e-4 apart. The film follows the interface's
    in-plane motion and loads the layer with its tangential traction: without the first
    the difference is 3.6e-4, without the second 1.4e-4."""
    x_ns, g_ns, r_ns, _ = _coupled("navier-stokes", 160)
    x_lb, g_lb, r_lb, pb = _coupled("lubrication", 160)
    assert isinstance(pb, LubricationProblem) and r_lb.converged
    np.testing.assert_allclose(x_lb, x_ns, atol=1e-12)
    assert np.abs(g_lb - g_ns).max() < 1.2e-4 * g_ns.max()
    assert r_lb.p_in == pytest.approx(r_ns.p_in, rel=3e-4)
    assert r_lb.iterations <= r_ns.iterations + 1
    est = pb.fluid.stats["estimates"]
    assert "side_walls" not in est  # 2D: nothing span-wise
    assert est["inertia"]["Re"] == pytest.approx(units.density(1e3) * Q / MU, rel=1e-12)
    assert est["film_curvature"]["H_over_L_squared"] == pytest.approx((H / L) ** 2)
    assert est["film_curvature"]["gap_change_rel"] < 1e-5
    # a film on the reference position (no in-plane motion) is measurably further off
    _, g_fixed, _, _ = _coupled("lubrication", 160, in_plane=False)
    assert np.abs(g_fixed - g_ns).max() > 2e-4 * g_ns.max()


def test_lubrication_side_walls_against_navier_stokes_3d():
    """The 3D half domain W = 5 mm with roller sides against the 2D case, both models: the
    layer is in plane strain, so 3D differs from 2D only by the fluid's no-slip side
    wall. Navier-Stokes resolves its layer (cells 0.3 H to 20 H toward the wall); the film
    applies the wall's flux deficit c h / W. The pressure drop's 3D/2D excess agrees to
    3 % (measured at nx = 20: lubrication 1.243e-3, Navier-Stokes 1.263e-3, and 1.261e-3
    with 10 cells; with the 3 cells H, 9 H, W - 10 H of the physics test 1.312e-3, its
    under-resolved wall layer); with the correction neglected the film's excess is 7e-9.
    The midplane gaps of the two models differ by 1.65e-3 of the max gap, in 3D as in 2D
    (the x-discretisation difference of the 2D test at nx = 20); the 3D-specific part of
    the difference, (3D - 2D) of lubrication minus (3D - 2D) of Navier-Stokes, is 9e-7,
    a hundredth of what the side wall does to the gap (3D - 2D, 1.6e-4)."""
    W = 5.0
    _, g2n, r2n, _ = _coupled("navier-stokes", 20)
    _, g3n, r3n, _ = _coupled("navier-stokes", 20, W=W)
    _, g2l, r2l, _ = _coupled("lubrication", 20)
    _, g3l, r3l, pb = _coupled("lubrication", 20, W=W)
    _, g3x, r3x, _ = _coupled("lubrication", 20, W=W, side_walls="neglected")
    p0 = pb.phys.p0
    excess = lambda r3, r2: (r3.p_in - p0) / (r2.p_in - p0) - 1
    assert excess(r3l, r2l) == pytest.approx(excess(r3n, r2n), rel=0.03)
    assert abs(excess(r3x, r2l)) < 0.1 * excess(r3n, r2n)
    assert np.abs(g3l - g3n).max() < 1.7e-3 * g3n.max()
    wall_effect = np.abs(g3n - g2n).max()
    assert wall_effect > 5e-5 * g3n.max()
    assert np.abs((g3l - g3n) - (g2l - g2n)).max() < 0.05 * wall_effect
    assert np.abs((g3x - g3n) - (g2l - g2n)).max() > 0.5 * wall_effect  # neglected: the film misses it
    sw = pb.fluid.stats["estimates"]["side_walls"]
    assert sw["treatment"] == "corrected" and sw["c_max"] == pytest.approx(C_NO_SLIP)
    assert sw["flux_deficit_max"] == pytest.approx(C_NO_SLIP * H * g3l.max() / W, rel=0.05)


def test_stokes_model_is_navier_stokes_without_the_convective_term():
    """fluid_model = "stokes" drops the convective term (inertia stays its switch);
    an unknown model is refused."""
    from ehd3d.problem import FSIProblem as F
    msh, ct = slab(1.0, 0.01, lambda x: 0.1 + 0 * x, 10, 2, 1)
    out = {}
    for model, inertia in (("navier-stokes", True), ("navier-stokes", False), ("stokes", True)):
        ph = Physics(L=1.0, H=0.01, mu=MU, rho=1e3, E=1e4, nu=0.3, p0=0.0, flux=5.0, inertia=inertia,
                     fluid_model=model)
        pb = F(msh, ct, ph, log=lambda *a: None).setup()
        d = np.zeros_like(pb.x_if)
        d[:, 1] = 0.005 * (1 + pb.x_if[:, 0])  # an expanding channel: inertia recovers pressure
        pb.move_fluid(d)
        pb.fluid.solve(0.0)
        out[(model, inertia)] = float(pb.fluid.p_in.value)
    assert out[("stokes", True)] == pytest.approx(out[("navier-stokes", False)], rel=1e-12)
    assert abs(out[("stokes", True)] - out[("navier-stokes", True)]) > 1e-3 * out[("stokes", True)]
    with pytest.raises(ValueError, match="fluid_model"):
        F(msh, ct, Physics(L=1.0, H=0.01, mu=MU, rho=1e3, E=1e4, nu=0.3, p0=0.0, flux=5.0, fluid_model="euler"))


# ------------------------------------------------------------------ ranks
def _bb(s):
    return 0.5 + 0.4 * np.sin(np.pi * np.asarray(s) / 5.0)


def _cases():
    return {"2d-slip": dict(nx=40, bb=_bb), "3d": dict(nx=10, W=5.0)}


@pytest.mark.mpi
@pytest.mark.parametrize("name", ["2d-slip", "3d"])
def test_one_and_two_ranks_agree(name):
    """Under mpirun -n 2: the film + layer solve (with slip b(x) in 2D; the side walls in 3D)
    on both ranks against the same solve on rank 0 alone: the film is replicated, the
    layer distributed, so the loads and displacements cross ranks every iteration."""
    world = MPI.COMM_WORLD
    if world.size != 2:
        pytest.skip("compares a 2-rank solve with a 1-rank one: runs under mpirun -n 2 (make test's mpi pass)")
    xs, g, res, pb = _coupled("lubrication", comm=world, tol=1e-11, **_cases()[name])
    owned = world.allgather(len(pb.lub_transfer[1][0]))
    assert min(owned) > 0, owned  # each rank owns interface dofs of the layer
    serial = serial_on_root(world, ("lubrication", name), lambda comm: summary(
        *_coupled("lubrication", comm=comm, tol=1e-11, **_cases()[name])[:3]))
    assert_same_solve(summary(xs, g, res), serial)


def test_the_base_class_refuses_the_film_and_the_factory_builds_each_model():
    """ehd3d.fsi.coupled_problem builds the subclass for the film (FSIProblem no longer swaps its
    own class in __new__, which made problem and lubrication import each other)."""
    msh, ct = slab(1.0, 0.01, lambda x: 0.1 + 0 * x, 10, 2, 1)
    for model, cls in (("lubrication", LubricationProblem), ("stokes", FSIProblem), ("navier-stokes", FSIProblem)):
        ph = Physics(L=1.0, H=0.01, mu=MU, rho=1e3, E=1e4, nu=0.3, p0=0.0, flux=5.0, fluid_model=model)
        assert type(coupled_problem(msh, ct, ph, log=lambda *a: None)) is cls
    ph = Physics(L=1.0, H=0.01, mu=MU, rho=1e3, E=1e4, nu=0.3, p0=0.0, flux=5.0, fluid_model="lubrication")
    with pytest.raises(ValueError, match="coupled_problem"):
        FSIProblem(msh, ct, ph)
