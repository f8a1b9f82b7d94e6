"""The layer beyond Winkler (ehd_reduced.layer, ehd_reduced.extended): the exact plane-strain
kernel against an independent solution of Navier's equations, its long-wave expansion and
incompressible limit, the discretised layer against the kernel and the expansion (orders),
the end and side conditions, and the coupled model against the committed 2D and 3D
references (dolfinx, validation/runs: an independent method)."""
import csv
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sl

from ehd_reduced import cases, layer as ly, params
from ehd_reduced.extended import solve_extended

RUNS = Path(__file__).resolve().parent.parent / "validation" / "runs"


def _kernel_by_expm(kd, nu):
    """Surface displacement of a bonded layer (d = 1, lambda + 2G = 1) under cos(k x), from the
    first-order system of Navier's equations for u = U(y) sin kx, v = V(y) cos kx, integrated
    exactly by the matrix exponential; shear-free loaded surface at y = 0, bonded at y = 1."""
    lam, G = nu / (1 - nu), (1 - 2 * nu) / (2 * (1 - nu))
    M, k = lam + 2 * G, kd
    A = np.zeros((4, 4))
    A[0, 1] = 1
    A[1, 0] = M * k ** 2 / G
    A[1, 3] = (lam + G) * k / G
    A[2, 3] = 1
    A[3, 2] = G * k ** 2 / M
    A[3, 1] = -(lam + G) * k / M
    E = sl.expm(A)

    def y0(U0, V0):
        return np.array([U0, k * V0, V0, (-1 - lam * k * U0) / M])

    c = E @ y0(0, 0)
    a, b = E @ y0(1, 0) - c, E @ y0(0, 1) - c
    U0, V0 = np.linalg.solve([[a[0], b[0]], [a[2], b[2]]], [-c[0], -c[2]])
    return V0


@pytest.mark.parametrize("nu", [0.0, 0.25, 0.3, 0.46, 0.49, 0.499])
def test_compliance_closed_form_matches_navier_solution(nu):
    for kd in (1e-3, 0.1, 0.5, 1.0, 3.0, 10.0):
        assert ly.compliance(kd, nu) == pytest.approx(_kernel_by_expm(kd, nu), rel=1e-9), kd


def test_compliance_long_wave_coefficient_and_order():
    """C = 1 + c2 (k d)^2 + O((k d)^4): the remainder over (k d)^4 settles as k d -> 0."""
    for nu in (0.1, 0.3, 0.46, 0.49):
        r = [(ly.compliance(t, nu) - 1 - ly.c2(nu) * t * t) / t ** 4 for t in (0.02, 0.01, 0.005)]
        assert abs(r[1] - r[2]) < 0.01 * abs(r[2]) + 1e-3, (nu, r)
    assert ly.c2(0.25) == 0.0  # Winkler is exact to second order at nu = 1/4 (lambda = G)
    assert ly.compliance(1e-5, 0.3) == pytest.approx(1 + ly.c2(0.3) * 1e-10, abs=1e-15)
    # thick layers: the half-space, C -> (1 - nu) / (G' k d) = 2 (1 - nu)^2 / ((1 - 2 nu) k d)
    for nu in (0.3, 0.49):
        assert ly.compliance(40.0, nu) * 40.0 * (1 - 2 * nu) / (2 * (1 - nu) ** 2) == pytest.approx(1, rel=1e-12)


def test_incompressible_limit_is_the_thin_layer_law():
    """As nu -> 1/2 the response in units of 1/G tends to (k d)^2 / 3 (u = -Delta^3 p'' / 3G),
    in the kernel and in the variable-thickness expansion."""
    G_over_M = lambda nu: (1 - 2 * nu) / (2 * (1 - nu))  # noqa: E731
    dev = []
    for kd in (1e-2, 2e-2):
        vals = [ly.compliance(kd, 0.5 - e) * G_over_M(0.5 - e) / kd ** 2 for e in (1e-6, 1e-12)]
        # what remains: Winkler's share G'/(k d)^2 (-> 0 with 1 - 2 nu) and O((k d)^2)
        assert vals[0] - vals[1] == pytest.approx(G_over_M(0.5 - 1e-6) / kd ** 2, rel=0.05), vals
        dev.append(vals[1] - 1 / 3)
    assert 3.5 < dev[1] / dev[0] < 4.5, dev  # the incompressible kernel's own (k d)^2 term
    x = np.linspace(-1, 1, 20001)
    d = 0.05 * (1 + 0.4 * np.sin(2 * x))
    p = np.cos(3 * x)
    dp = -3 * np.sin(3 * x)
    dd = 0.05 * 0.8 * np.cos(2 * x)
    law = -(3 * d ** 2 * dd * dp + d ** 3 * (-9 * np.cos(3 * x))) / 3  # -(Delta^3 p')' / 3, by hand
    nu = 0.5 - 1e-9
    got = ly.long_wave(x, p, d, nu) * (1 - 2 * nu) / (2 * (1 - nu))
    inner = slice(100, -100)
    assert np.abs(got - law)[inner].max() < 1e-6 * np.abs(law).max()


@pytest.mark.parametrize("nu", [0.3, 0.49])
def test_layer_converges_to_the_exact_kernel(nu):
    """Uniform layer, rollers at x = +-L with k L = n pi (the exact solution meets them): the
    discretised layer's surface displacement against C(k d, nu), refining across and along."""
    L, d = 10.0, 1.0
    k = 10 * np.pi / L  # k d = 3.14
    errs = []
    for q, hm in ((4, 0.1), (6, 0.05), (8, 0.025)):
        lay = ly.Layer(lambda x: d + 0 * x, kappa=1 / L, nu=nu, ends="rollers", degree=q, h_max=hm)
        u = lay.solve(np.cos(k * lay.mesh.nodes))
        exact = ly.compliance(k * d, nu) * d * np.cos(k * lay.mesh.nodes)
        errs.append(np.abs(u - exact).max() / abs(ly.compliance(k * d, nu)))
    assert errs[0] > 3 * errs[1] > 9 * errs[2], errs
    assert errs[-1] < 1e-5, errs


@pytest.mark.parametrize("nu", [0.3, 0.46])
def test_layer_against_the_long_wave_expansion(nu):
    """A slender layer of varying thickness: layer - expansion is O(eps^5) (the expansion's
    neglected term) while layer - Winkler is O(eps^3): the ratio of errors at eps and eps/2
    lies near 32."""
    err = []
    for eps in (0.05, 0.025):
        def d(x, eps=eps):
            return eps * (1 + 0.3 * np.cos(np.pi * x))
        lay = ly.Layer(d, kappa=1.0, nu=nu, ends="rollers", degree=6, h_max=0.01, end_fraction=0.25)
        x = lay.mesh.nodes
        u = lay.solve(np.cos(np.pi * x) + 0.5)
        xf = np.linspace(-1, 1, 4001)
        lw = np.interp(x, xf, ly.long_wave(xf, np.cos(np.pi * xf) + 0.5, d(xf), nu))
        err.append(np.abs(u - lw).max())
        assert np.abs(u - lw).max() < 0.2 * np.abs(u - d(x) * (np.cos(np.pi * x) + 0.5)).max()
    assert 20 < err[0] / err[1] < 45, err


def test_end_conditions_of_the_layer():
    """Uniform pressure: on rollers the layer is in uniform compression (Winkler exactly, to
    rounding); clamped ends hold the surface at 0; free ends let it bulge beyond Winkler."""
    d = lambda x: 0.3 + 0 * x  # noqa: E731
    out = {}
    for ends in ly.ENDS:
        lay = ly.Layer(d, kappa=0.2, nu=0.46, ends=ends, degree=6)
        out[ends] = lay.solve(np.ones(len(lay.mesh.nodes)))
    np.testing.assert_allclose(out["rollers"], 0.3, rtol=1e-10)
    assert out["clamped"][0] == out["clamped"][-1] == 0.0
    assert out["free"][0] > 1.5 * 0.3 and abs(out["free"][len(out["free"]) // 2] - 0.3) < 1e-4 * 0.3  # decays in ~Delta


def test_cross_section_shapes():
    """Side rollers: plane strain across (s = 1); free sides: 1 in the middle of a wide
    section and a bulge at the edge; a narrow free section is softer than plane strain."""
    roll = ly.CrossSection((0.05, 0.1), nu=0.46, sides="rollers")
    np.testing.assert_allclose(roll.shapes, 1.0, rtol=1e-10)
    free = ly.CrossSection((0.02, 1.0), nu=0.46, sides="free")
    s = free.shape([0.02, 1.0])
    assert abs(s[0, free.mid] - 1) < 1e-4 and s[0, -1] > 1.5
    assert s[1, free.mid] > 1.5
    clamped = ly.CrossSection((0.5, 0.6), nu=0.46, sides="clamped")
    assert clamped.shape([0.5])[0, -1] == 0.0


def _ref(name):
    rows = list(csv.DictReader(open(RUNS / name / "gap_midplane.csv")))
    return np.array([[float(r["x"]), float(r["gap_3d"]), float(r["gap_reduced"])] for r in rows])


@pytest.mark.parametrize("run,case,system,width,sides,ends,bound", [
    ("fig3b-table2-2d-fine", "fig3b", "table2", math.inf, None, "rollers", 0.005),
    ("fig6a-table2-2d-fine", "fig6a", "table2", math.inf, None, "rollers", 0.005),
    ("sensitivity-fig3b-table1-2d-layer-ends-free", "fig3b", "table1", math.inf, None, "free", 0.01),
    ("fig3b-table1-wL10-fine", "fig3b", "table1", 0.1, "free", "rollers", 0.015),
    ("sensitivity-fig3b-table2-wL10-layer-sides-clamped", "fig3b", "table2", 0.1, "clamped", "rollers", 0.015),
])
def test_extended_model_against_the_references(run, case, system, width, sides, ends, bound):
    """Max |gap - reference| / max reference gap, the extended model against the dolfinx 2D/3D
    references committed in validation/runs; the paper's Winkler model misses each by more."""
    c = cases.run(case, system)
    nu = (params.TABLE1 if system == "table1" else params.TABLE2).nu
    ref = _ref(run)
    r = solve_extended(c.xi_at, c.b_over_H_at, gamma=c.gamma, kappa=c.kappa, phi0=c.phi0, p0_bar=c.p0_bar,
                       beta=c.beta, nu=nu, ends=ends, width=width, sides=sides, estimate=False)
    scale = ref[:, 1].max()
    err = np.abs(r.gap_at(ref[:, 0]) - ref[:, 1]).max() / scale
    winkler = np.abs(c.forward.gap_at(ref[:, 0]) - ref[:, 1]).max() / scale
    assert err < bound and err < winkler / 3, (err, winkler)


def test_finite_width_on_side_rollers_tends_to_the_slit():
    """Side rollers = plane strain across; with the side walls far away (W / H huge) the
    finite-width model is the 2D one."""
    c = cases.run("fig3b", "table1")
    kw = dict(gamma=c.gamma, kappa=c.kappa, phi0=c.phi0, p0_bar=c.p0_bar, beta=c.beta, nu=0.46, estimate=False)
    slit = solve_extended(c.xi_at, 0.0, **kw)
    wide = solve_extended(c.xi_at, 0.0, width=1e9, sides="rollers", **kw)
    np.testing.assert_allclose(wide.gap, slit.gap, rtol=1e-8)
    near = solve_extended(c.xi_at, 0.0, width=0.1, sides="rollers", **kw)
    assert np.all(near.p >= slit.p - 1e-9) and near.p[0] > slit.p[0]  # the side walls take flux


def test_extended_result_is_consistent():
    """Its arrays obey the film equation: p' = -12 (g + b) / (g^3 (g + 4 b)) in 2D (integrated
    by the trapezoidal rule on the output grid), the error estimate bounds the change
    under refinement, and the gap at the outlet equals 1 + a u with the layer's response."""
    c = cases.run("fig3b", "table2")
    kw = dict(gamma=c.gamma, kappa=c.kappa, phi0=c.phi0, p0_bar=c.p0_bar, beta=c.beta, nu=0.49)
    r = solve_extended(c.xi_at, 0.0, **kw)
    x, p, g = r.x, r.p, r.gap
    f = 12 / g ** 3
    drop = np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(x))])
    assert np.abs((p[0] - p) - drop).max() < 1e-3 * p[0]
    np.testing.assert_allclose(r.dpdx, -f, rtol=1e-12)
    fine = solve_extended(c.xi_at, 0.0, degree=8, h_max=0.025, end_fraction=0.05, estimate=False, **kw)
    assert np.abs(fine.p - r.p).max() <= r.error_estimate
    assert r.layer_model["nu"] == 0.49 and r.layer_model["ends"] == "rollers"


@pytest.mark.parametrize("kw,match", [
    (dict(nu=0.5), "nu must lie in"), (dict(nu=None), "nu .* is required"), (dict(ends="glued"), "ends must be"),
    (dict(width=-1.0), "width"), (dict(width=0.1, sides="x"), "sides must be"), (dict(beta=0.0), "beta must be > 0"),
])
def test_bad_arguments_name_the_parameter(kw, match):
    args = dict(gamma=2e-4, kappa=0.2, phi0=3e-6, p0_bar=30.0, beta=0.05, nu=0.46)
    args.update(kw)
    with pytest.raises(ValueError, match=match):
        solve_extended(1.0, 0.0, **args)


@pytest.mark.parametrize("case,system,width,sides", [("fig3b", "table2", math.inf, None),
                                                     ("fig3b", "table1", 0.1, "free")])
def test_extended_inverse_b_round_trip(case, system, width, sides):
    """The extended design's layer, solved afresh by the extended forward model on a finer layer
    mesh, gives the target within the design's tolerance (plus that mesh's change); and it is
    not the Winkler design (which misses by more)."""
    from ehd_reduced.extended import inverse_b_extended
    c = cases.run(case, system)
    sysm = params.TABLE1 if system == "table1" else params.TABLE2
    start_beta = 0.02
    kw = dict(gamma=c.gamma, kappa=c.kappa, phi0=c.phi0 * start_beta / c.beta, beta=start_beta, nu=sysm.nu,
              width=width, sides=sides)
    d = inverse_b_extended(c.gap_target, 0.0, x=c.x, **kw)
    scale = np.abs(d.gap_target).max()
    assert d.target_error <= d.tol * scale
    fwd = solve_extended(d.xi_at, 0.0, gamma=d.gamma, kappa=d.kappa, phi0=d.phi0, p0_bar=d.p0_bar, beta=d.beta,
                         nu=sysm.nu, width=width, sides=sides, x=c.x, degree=10, h_max=0.025, end_fraction=0.02)
    assert np.abs(fwd.gap - d.gap_target).max() <= (d.tol + 2e-3) * scale
    wink = solve_extended(c.xi_at, 0.0, gamma=c.gamma, kappa=c.kappa, phi0=c.phi0, p0_bar=c.p0_bar, beta=c.beta,
                          nu=sysm.nu, width=width, sides=sides, x=c.x, estimate=False)
    assert np.abs(wink.gap - d.gap_target).max() > 2 * d.tol * scale
    assert d.regularisation[0].startswith("extended layer")


def test_extended_inverse_b_refuses_what_the_layer_cannot_make():
    """A step in the target narrower than the layer is thick: the layer smooths it away, so the
    thickness correction cannot meet it and the design raises, saying where and by how much."""
    from ehd_reduced import InfeasibleTargetError
    from ehd_reduced.extended import inverse_b_extended
    c = cases.run("fig3b", "table2")

    def target(x):
        return 2.0 - 0.95 * np.tanh(np.asarray(x) / 0.02)  # a front 0.02 x_c wide, the layer ~0.3 thick
    with pytest.raises(InfeasibleTargetError, match="missed by the extended-layer design") as err:
        inverse_b_extended(target, 0.0, gamma=c.gamma, kappa=c.kappa, phi0=c.phi0 * 0.02 / c.beta, beta=0.02,
                           nu=0.49, tol=1e-3, max_iter=6)
    assert abs(err.value.x) < 1.0 and err.value.miss > 1e-3


def test_layer_argument_of_solve_and_inverse_b():
    """layer="winkler" is the default path to the last digit; layer="extended" is the extended
    model; the Winkler path refuses the extended model's options and vice versa, by name."""
    import ehd_reduced as er
    c = cases.run("fig3b", "table2")
    kw = dict(gamma=c.gamma, kappa=c.kappa, phi0=c.phi0, p0_bar=c.p0_bar)
    default = er.solve(c.xi_at, 0.0, **kw)
    winkler = er.solve(c.xi_at, 0.0, layer="winkler", **kw)
    assert np.array_equal(default.p, winkler.p) and np.array_equal(default.gap, winkler.gap)
    ext = er.solve(c.xi_at, 0.0, layer="extended", nu=0.49, beta=c.beta, **kw)
    assert isinstance(ext, er.ExtendedResult) and ext.layer_model["nu"] == 0.49
    direct = solve_extended(c.xi_at, 0.0, nu=0.49, beta=c.beta, **kw)
    np.testing.assert_array_equal(ext.gap, direct.gap)
    # (the refusals in the words of the front, ehd_reduced.front; a layer's physics without a model
    # name is the auto model there, no longer a refusal)
    with pytest.raises(ValueError, match="layer must be a Layer, one of"):
        er.solve(c.xi_at, 0.0, layer="pasternak", nu=0.49, beta=c.beta, **kw)
    with pytest.raises(ValueError, match=r"nu \(the layer's Poisson ratio, in \[0, 0.5\)\) is required for "
                                         r"layer='extended'"):
        er.solve(c.xi_at, 0.0, layer="extended", beta=c.beta, **kw)
    with pytest.raises(ValueError, match="method: not an option of solve with model 'plane-strain'"):
        er.solve(c.xi_at, 0.0, layer="extended", nu=0.49, beta=c.beta, method="chebyshev", **kw)
    with pytest.raises(ValueError, match=r"beta \(max Delta / L, the layer's thickness, > 0\) is required"):
        er.solve(c.xi_at, 0.0, nu=0.49, **kw)
    dkw = dict(gamma=c.gamma, kappa=c.kappa, phi0=c.phi0 * 0.02 / c.beta, beta=0.02, x=c.x)
    d0 = er.inverse_b(c.gap_target, 0.0, **dkw)
    d1 = er.inverse_b(c.gap_target, 0.0, layer="winkler", **dkw)
    assert np.array_equal(d0.xi, d1.xi) and d0.beta == d1.beta and d0.p0_bar == d1.p0_bar
    de = er.inverse_b(c.gap_target, 0.0, layer="extended", nu=0.49, **dkw)
    assert de.tol == 1e-2 and de.target_error <= 1e-2 * np.abs(de.gap_target).max()


def test_fields_follow_the_extended_solution():
    """fields on an extended solution use its gap and p' (the profile's flux is 1 in the slit,
    its bottom shear the result's), and refuse Winkler's closed-form solid field."""
    from ehd_reduced import fields
    c = cases.run("fig3b", "table2")
    r = solve_extended(c.xi_at, 0.0, gamma=c.gamma, kappa=c.kappa, phi0=c.phi0, p0_bar=c.p0_bar, beta=c.beta, nu=0.49)
    cl = fields.centreline(r)
    np.testing.assert_allclose(cl["y"], 0.5 * r.gap, rtol=1e-12)
    np.testing.assert_allclose(cl["shear_bottom"], r.shear_bottom, rtol=1e-9)
    ff = fields.flow_field(r, nx=51, ny=201)
    flux = np.trapezoid(ff["vx"], ff["Y"], axis=0)  # no slip: the flux per width is 1 in the slit
    np.testing.assert_allclose(flux, 1.0, rtol=1e-4)
    with pytest.raises(ValueError, match="solid_field is the Winkler layer's closed form"):
        fields.solid_field(r, c.beta)
    w = fields.centreline(c.forward)  # the Winkler path is the closed form as before
    np.testing.assert_allclose(w["shear_bottom"], c.forward.shear_bottom, rtol=1e-12)


def test_width_below_the_film_range_is_refused():
    """W must be a wide channel's (>= 10 H): a narrower one is refused naming width and the bound."""
    c = cases.run("fig3b", "table1")
    with pytest.raises(ValueError, match=r"width \(W / L\) must be at least 10 gamma = 0.002"):
        solve_extended(c.xi_at, 0.0, gamma=c.gamma, kappa=c.kappa, phi0=c.phi0, p0_bar=c.p0_bar, beta=c.beta,
                       nu=0.46, width=1e-4, sides="free")


def test_a_film_beyond_its_range_says_so():
    """Free ends at W = L/10 (Table II): the inlet's side-wall gap grows to ~430 H in a 500 H
    half-width, where the film of a wide channel no longer holds; the solve says that, where."""
    from ehd_reduced.layer import FilmRangeError
    c = cases.run("fig3b", "table2")
    with pytest.raises(FilmRangeError, match="not small against the half-width") as err:
        solve_extended(c.xi_at, 0.0, gamma=c.gamma, kappa=c.kappa, phi0=c.phi0, p0_bar=c.p0_bar, beta=c.beta,
                       nu=0.49, ends="free", width=0.1, sides="free", estimate=False)
    assert err.value.x < -4.9


def test_extended_inverse_reports_a_miss_only_when_asked_to_accept_it():
    import ehd_reduced as er
    from ehd_reduced.errors import InfeasibleTargetError
    from ehd_reduced.extended import inverse_b_extended, solve_extended
    d = er.TABLE2.dimensionless()
    target = er.cases.TARGETS["fig3b"]
    kw = dict(gamma=d.gamma, kappa=d.kappa, phi0=d.phi0, beta=d.beta, nu=0.49, tol=1e-9, max_iter=2)
    with pytest.raises(InfeasibleTargetError, match="gap missed by the extended-layer design"):
        inverse_b_extended(target, 0.0, **kw)
    des = inverse_b_extended(target, 0.0, accept=("miss",), **kw)
    assert any(a.startswith("extended-layer correction: max |gap - target|") for a in des.accepted)
    from ehd_reduced.extended import default_mesh
    q, h, e = default_mesh("free")  # the inverse's own layer mesh
    again = solve_extended(des.xi, 0.0, gamma=d.gamma, kappa=d.kappa, phi0=des.phi0, p0_bar=des.p0_bar,
                           beta=des.beta, nu=0.49, x=des.x, estimate=False, degree=q, h_max=h, end_fraction=e)
    np.testing.assert_allclose(again.gap, des.gap, atol=1e-12)
    assert des.target_error == pytest.approx(np.abs(again.gap - des.gap_target).max(), rel=1e-9)


# ------------------------------------------------------------------ the faster layer (issue 19): the same
# matrices and solves as the quadrature assembly and sparse LU they replace
def _reference_element_matrices(lay):
    """The element matrices by direct quadrature (the assembly before the reference tensors)."""
    m, q = lay.mesh, lay.mesh.degree
    ne = len(m.edges) - 1
    lam, g = ly.moduli(lay.nu)
    tx, wx = ly._gauss01(4)
    ty, wy = ly._gauss01(q + 2)
    Nx, dNx = ly._lagrange(np.array([0.0, 0.5, 1.0]), tx)
    Ny, dNy = ly._lagrange(ly._gll(q), ty)
    h = np.diff(m.edges)
    dl = lay.delta_nodes[np.stack([2 * np.arange(ne), 2 * np.arange(ne) + 1, 2 * np.arange(ne) + 2], 1)]
    D, dD = dl @ Nx.T, (dl @ dNx.T) / h[:, None]
    ax = dNx[None, :, None, :, None] / h[:, None, None, None, None] * Ny[None, None, :, None, :]
    ay = np.broadcast_to(Nx[None, :, None, :, None] * dNy[None, None, :, None, :], (ne, 4, len(ty), 3, q + 1))
    gx = (ax - (dD / D)[:, :, None, None, None] * ty[None, None, :, None, None] * ay).reshape(ne, -1, 3 * (q + 1))
    gy = (ay / D[:, :, None, None, None]).reshape(ne, -1, 3 * (q + 1))
    w = ((wx[None, :, None] * wy[None, None, :]) * (h[:, None, None] * D[:, :, None])).reshape(ne, -1, 1)
    xx, yy, xy = (np.einsum("eqa,eqb->eab", w * a, b) for a, b in ((gx, gx), (gy, gy), (gx, gy)))
    return np.block([[(lam + 2 * g) * xx + g * yy, lam * xy + g * np.transpose(xy, (0, 2, 1))],
                     [lam * np.transpose(xy, (0, 2, 1)) + g * xy, (lam + 2 * g) * yy + g * xx]])


@pytest.mark.parametrize("nu,ends,q", [(0.0, "rollers", 2), (0.3, "free", 4), (0.46, "clamped", 8),
                                       (0.49, "rollers", 4), (0.499, "free", 8)])
def test_layer_matrices_and_solves_are_the_quadrature_and_the_sparse_lu(nu, ends, q):
    """The element matrices from the reference tensors are the direct quadrature's (to rounding);
    the condensed banded Cholesky solves K U = B p as a sparse LU of K does, one pressure or many,
    and the surface compliance is those solves' matrix."""
    from scipy.sparse.linalg import splu
    d = lambda x: 0.3 * (1 + 0.5 * np.cos(0.7 * np.asarray(x, float))) + 0.01 * np.asarray(x, float)  # noqa: E731
    lay = ly.Layer(d, kappa=0.2, nu=nu, ends=ends, degree=q, h_max=0.1 if q < 8 else 0.05,
                   end_fraction=0.25 if q < 8 else 0.05)
    ref = _reference_element_matrices(lay)
    assert np.abs(lay._ke - ref).max() <= 1e-12 * np.abs(ref).max()
    x = lay.mesh.nodes
    P = np.stack([np.cos(k * x) + 1.0 for k in range(12)], 1)
    U = splu(lay.K.tocsc()).solve(lay.B @ P)
    scale = np.abs(U).max()
    assert np.abs(lay.displacement(P) - U).max() <= 1e-9 * scale
    assert np.abs(lay.displacement(P[:, 3]) - U[:, 3]).max() <= 1e-9 * scale
    w = lay.S @ U
    assert np.abs(lay.solve(P) - w).max() <= 1e-9 * np.abs(w).max()  # 12 columns: the compliance's product
    assert np.abs(lay.compliance() @ P[:, 5] - w[:, 5]).max() <= 1e-9 * np.abs(w).max()


def test_indefinite_layer_falls_back_to_the_sparse_lu():
    """A thickness that goes negative inside an element (a design's iterate with a step narrower than
    the elements) makes K indefinite: the layer solves it by K's sparse LU, as before."""
    e = ly.element_edges(0.2, 0.4, 0.4, h_max=0.1, end_fraction=0.25)
    nodes = ly.p2_nodes(e)
    dn = np.where(nodes < 0.3, 0.4, 0.007)
    dn[np.searchsorted(nodes, 0.3)] = 0.05  # the midpoint of the element over the step
    lay = ly.Layer(lambda z: dn if np.shape(z) == nodes.shape else np.interp(z, nodes, dn), kappa=0.2, nu=0.49,
                   ends="rollers", degree=8, edges=e)
    assert np.linalg.eigvalsh(lay._ke).min() < 0
    from scipy.sparse.linalg import splu
    u = lay.solve(np.ones(len(nodes)))
    assert "lu" in lay._factor()
    np.testing.assert_allclose(u, lay.S @ splu(lay.K.tocsc()).solve(lay.B @ np.ones(len(nodes))), rtol=0, atol=1e-12)


@pytest.mark.parametrize("sides", ["free", "clamped"])
@pytest.mark.parametrize("degree", [8, 10])
def test_sections_solved_together_are_the_layer_solves(sides, degree):
    """section_shapes (condensed, folded at the midplane, vectorised over the sections) against a
    Layer per section (section_shape): the same meshes and the same shapes within 1e-9 of their
    maximum, for an odd and an even number of elements, thin and thick sections, nu up to 0.499
    (1e-8 for a free section ten times taller than wide at nu = 0.499: both solves' own rounding)."""
    ks = [-121, -100, -61, -48, -29, -1, 0, 1, 24, 40]
    for nu in (0.0, 0.46, 0.499):
        got = ly.section_shapes(ks, nu, sides, degree)
        parity = set()
        for k, (e, s) in zip(ks, got):
            e2, s2 = ly.section_shape(k, nu, sides, degree)
            assert np.array_equal(e, e2)
            assert np.abs(s - s2).max() <= (1e-8 if k > 24 else 1e-9) * np.abs(s2).max(), (k, nu)
            parity.add((len(e) - 1) % 2)
        assert parity == {0, 1}
    # the CrossSection takes them: its shapes are the batch's, interpolated as before
    sec = ly.CrossSection((0.003, 0.07), nu=0.49, sides=sides, degree=degree)
    e, s = ly.section_shape(-50, 0.49, sides, degree)
    k = -50 - int(round(np.log(sec.r[0]) / np.log(ly.R_STEP)))
    np.testing.assert_allclose(sec.shapes[k], ly.p2_interpolate(e, s, sec.z), rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match=r"degree must be an integer in \[2, 16\]; got 18"):  # as a Layer's
        ly.section_shapes([0], 0.49, sides, 18)


def test_span_film_reused_factorisation_is_the_direct_solve(monkeypatch):
    """The span film's solves after the first (conjugate gradients preconditioned with the kept
    factorisation) against a fresh banded Cholesky of each matrix: within 1e-11 of max p, through
    conductances that change 10-fold (and a refactorisation when the iterations run long)."""
    its = []
    pcg = ly.SpanFilm._pcg

    def counted(self, *a):
        out = pcg(self, *a)
        its.append(out[1])
        return out
    monkeypatch.setattr(ly.SpanFilm, "_pcg", counted)
    x = np.linspace(-5.0, 5.0, 121)
    z = 0.5 - 0.5 * np.cos(np.linspace(0.0, np.pi, 33))
    film = ly.SpanFilm(x, z, W=5.0, side_wall=3e-4)
    rng = np.random.default_rng(1)
    for step in range(8):
        amp = 2.0 / (1 + step) ** 2
        g = 1.0 + 0.5 * np.cos(x)[:, None] + amp * (0.5 + rng.random()) * z[None, :] ** 6
        c = g ** 3
        p = film.pressure(c, g[:, -1])
        fresh = ly.SpanFilm(x, z, W=5.0, side_wall=3e-4).pressure(c, g[:, -1])
        assert np.abs(p - fresh).max() <= 1e-11 * np.abs(fresh).max(), step
    assert len(its) >= 5 and max(its) > ly.SpanFilm.REFACTOR_AFTER  # reused, and refactorised once


def test_the_layer_spells_its_names_and_side_wall_once():
    """The end and side conditions are ehd_reduced.names' tuples, the side walls' coefficient is
    ehd_reduced.side_wall's c(0) (the literal 0.3151244381 before: 4e-11 less)."""
    from ehd_reduced import layer3d, names, side_wall
    assert ly.ENDS is names.ENDS and ly.SIDES is names.SIDES
    assert layer3d.ENDS is names.ENDS and layer3d.SIDES is names.SIDES
    assert ly.C_SIDE_WALL == side_wall.C_NO_SLIP and abs(side_wall.C_NO_SLIP - 0.3151244381) < 1e-10
