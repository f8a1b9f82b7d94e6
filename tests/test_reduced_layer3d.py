"""The layer as one 3D body (ehd_reduced.layer3d; solve(..., layer_3d=...)): the exact kernel of a
uniform layer, the plane-strain layer of ehd_reduced on side rollers, the cross-section with free
sides, the 3D reference where the product of the plane responses misses, and the refusals."""
import csv
from pathlib import Path

import numpy as np
import pytest

import ehd_reduced as er
from ehd_reduced import cases
from ehd_reduced import extended as ex
from ehd_reduced import layer as ly
from ehd_reduced.layer3d import Layer3D

ROOT = Path(__file__).resolve().parents[1]


def test_uniform_layer_under_a_cosine_is_the_exact_kernel():
    """p = cos(k x) on a uniform layer on side rollers (plane strain): the surface moves by
    Delta C(k Delta, nu) cos(k x), C the closed-form bonded-layer kernel (ehd_reduced.layer.compliance)."""
    nu, D, k = 0.46, 0.8, 2 * np.pi / 5.0
    lay = Layer3D(lambda x: D + 0 * np.asarray(x, float), kappa=0.2, nu=nu, W=1.0, sides="rollers", nx=40, ny=3, nz=2)
    w = lay.response(np.repeat(np.cos(k * lay.x)[:, None], lay.shape[1], 1))
    C = ly.compliance(k * D, nu)
    assert np.abs(w - D * C * np.cos(k * lay.x)[:, None]).max() < 1e-3 * D * C
    assert abs(C - 1) > 0.5  # a real departure from Winkler


def test_profiled_layer_on_side_rollers_is_the_plane_strain_layer():
    """fig6a's profiled layer (0.92 x_c thick, thinning 20-fold) on side rollers, under the fig6a
    pressure: the 3D body (Q2 hexahedra) and ehd_reduced's plane-strain layer (P2 x degree 4)
    agree within 0.5 % of the largest displacement."""
    c = cases.run("fig6a", "table2")
    delta = lambda x: (c.beta / c.kappa) * c.xi_at(np.asarray(x, float))  # noqa: E731
    lay3 = Layer3D(delta, kappa=c.kappa, nu=0.49, W=5.0, sides="rollers", nx=40, ny=2, nz=1)
    p = np.interp(lay3.x, c.x, c.forward.p)
    w3 = lay3.response(np.repeat(p[:, None], lay3.shape[1], 1))
    lay2 = ex.discrete_layer(delta, c.kappa, 0.49, "rollers", 4, 0.1, 0.25)
    w2 = lay2.interpolate(lay2.solve(np.interp(lay2.mesh.nodes, c.x, c.forward.p)), lay3.x)
    assert np.ptp(w3, axis=1).max() < 1e-9 * np.abs(w3).max()  # plane strain: flat across
    assert np.abs(w3[:, 0] - w2).max() < 5e-3 * np.abs(w2).max()


def test_uniform_layer_with_free_sides_is_the_cross_section():
    """A uniform layer with free sides under a uniform pressure: the 3D surface is the
    cross-section's shape s(z; Delta / W) times Winkler's (an independent FE) within 1.5 % on the
    midplane; and a real bulge (s(0) = 1.49 at Delta / W = 0.2, nu = 0.49)."""
    lay = Layer3D(lambda x: 1.0 + 0 * np.asarray(x, float), kappa=0.2, nu=0.49, W=5.0, sides="free", nx=2, ny=6, nz=16)
    w = lay.response(np.ones(lay.shape))
    sec = ex.cross_section(0.2, 0.2, 0.49, "free", 8)
    s0 = float(sec.shape_at(0.2, np.array([0.0]))[0])
    assert s0 > 1.4
    assert abs(w[lay.shape[0] // 2, 0] / s0 - 1) < 0.015


def test_3d_layer_meets_the_3d_reference_where_the_product_misses():
    """fig6a Table II at W = L, free sides (validation/runs, dolfinx Navier-Stokes, fine level):
    the product layer misses by 3.3 % of the max gap with the averaged film and 7.0 % with the
    span film; the 3D layer with the span film is within 1 % (0.73 % at 40 x 2 x 14 cells)."""
    rows = list(csv.DictReader(open(ROOT / "validation/runs/fig6a-table2-wL-fine/gap_midplane.csv")))
    x = np.array([float(r["x"]) for r in rows])
    g3 = np.array([float(r["gap_3d"]) for r in rows])
    c = cases.run("fig6a", "table2")
    kw = dict(gamma=c.gamma, kappa=c.kappa, phi0=c.phi0, p0_bar=c.p0_bar, x=c.x, layer="extended", beta=c.beta,
              nu=0.49, width=1.0, sides="free", estimate=False)
    r3 = er.solve(c.xi_at, c.b_over_H_at, layer_3d=True, **kw)
    avg = er.solve(c.xi_at, c.b_over_H_at, **kw)
    err = lambda r: float(np.abs(r.gap_at(x) - g3).max() / g3.max())  # noqa: E731
    assert err(r3) < 0.01 and err(avg) > 0.025
    assert r3.layer_model["film"] == "span" and r3.layer_model["layer_3d"]["cells"] == [40, 2, 14]
    assert "3D layer" in r3.message and r3.layer_model["holds"] is True  # where the map holds it within 1 %


def test_refusals():
    c = cases.run("fig3b", "table1")
    kw = dict(gamma=c.gamma, kappa=c.kappa, phi0=c.phi0, p0_bar=c.p0_bar, layer="extended", beta=c.beta, nu=0.46)
    with pytest.raises(ValueError, match=r"model='layer-3d' does not apply to the 2D slit \(width=inf\)"):
        er.solve(c.xi_at, 0.0, layer_3d=True, **kw)
    with pytest.raises(ValueError, match=r"must be three integers \(nx, ny, nz\) in \[1, 400\]; got \(40, 2\)"):
        er.solve(c.xi_at, 0.0, width=1.0, layer_3d=(40, 2), **kw)
    with pytest.raises(ValueError, match="nz"):
        Layer3D(lambda x: 1.0 + 0 * x, kappa=0.2, nu=0.3, W=1.0, nz=0)
    with pytest.raises(ValueError, match="sides must be one of"):
        Layer3D(lambda x: 1.0 + 0 * x, kappa=0.2, nu=0.3, W=1.0, sides="glued")
    with pytest.raises(ValueError, match="nu must lie in"):
        Layer3D(lambda x: 1.0 + 0 * x, kappa=0.2, nu=0.5, W=1.0)


# ------------------------------------------------------------------ the faster assembly (issue 19): the
# same matrix as the einsum and sparse-matrix assembly it replaces
def _reference_stiffness(delta, kappa, nu, W, ends, sides, nx, ny, nz):
    """K on the free dofs by the former assembly (einsum, a sparse matrix, nodes numbered x, y, z),
    with the free dofs' (x, y, z, component) and the loaded face's u_y index per face node."""
    import scipy.sparse as sp
    from ehd_reduced.layer3d import _G1, _W1, _dl2, _l2
    G, lam = 1.0, 2.0 * nu / (1.0 - 2.0 * nu)
    xs = np.linspace(-1 / kappa, 1 / kappa, 2 * nx + 1)
    es = np.linspace(0.0, 1.0, 2 * ny + 1)
    zs = W * np.sin(0.5 * np.pi * np.linspace(0.0, 1.0, 2 * nz + 1))
    zs[-1] = W
    d = delta(xs)
    NX, NY, NZ = len(xs), len(es), len(zs)
    gid = np.arange(NX * NY * NZ).reshape(NX, NY, NZ)
    X = np.stack(np.meshgrid(xs, es, zs, indexing="ij"), -1)
    X[..., 1] *= d[:, None, None]
    ei, ej, ek = (a.ravel() for a in np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"))
    loc = np.array([(a, b, c) for a in range(3) for b in range(3) for c in range(3)])
    conn = gid[2 * ei[:, None] + loc[None, :, 0], 2 * ej[:, None] + loc[None, :, 1], 2 * ek[:, None] + loc[None, :, 2]]
    L, dL = _l2(_G1), _dl2(_G1)
    wg = _W1[loc[:, 0]] * _W1[loc[:, 1]] * _W1[loc[:, 2]]
    dN = np.stack([dL[loc[:, 0]][:, loc[:, 0]] * L[loc[:, 1]][:, loc[:, 1]] * L[loc[:, 2]][:, loc[:, 2]],
                   L[loc[:, 0]][:, loc[:, 0]] * dL[loc[:, 1]][:, loc[:, 1]] * L[loc[:, 2]][:, loc[:, 2]],
                   L[loc[:, 0]][:, loc[:, 0]] * L[loc[:, 1]][:, loc[:, 1]] * dL[loc[:, 2]][:, loc[:, 2]]], -1)
    J = np.einsum("ena,gnb->egab", X.reshape(-1, 3)[conn], dN)
    dNx = np.einsum("gnb,egba->egna", dN, np.linalg.inv(J))
    wd = np.linalg.det(J) * wg[None, :]
    A1 = np.einsum("eg,egai,egbj->eaibj", wd, dNx, dNx)
    Ke = lam * A1 + G * np.transpose(A1, (0, 1, 4, 3, 2))
    Ke += G * np.einsum("eg,egak,egbk->eab", wd, dNx, dNx)[:, :, None, :, None] * np.eye(3)[None, None, :, None, :]
    n = 3 * NX * NY * NZ
    dof = (3 * conn[:, :, None] + np.arange(3)[None, None, :]).reshape(len(conn), 81)
    K = sp.csr_matrix((Ke.reshape(len(conn), 81, 81).ravel(), (np.repeat(dof, 81, 1).ravel(),
                                                               np.tile(dof, (1, 81)).ravel())), shape=(n, n))
    fixed = np.zeros(n, bool)
    fixed[(3 * gid[:, -1, :].ravel()[:, None] + np.arange(3)).ravel()] = True
    for c in {"rollers": (0,), "clamped": (0, 1, 2), "free": ()}[ends]:
        fixed[3 * gid[[0, -1], :, :].ravel() + c] = True
    fixed[3 * gid[:, :, 0].ravel() + 2] = True
    for c in {"rollers": (2,), "clamped": (0, 1, 2), "free": ()}[sides]:
        fixed[3 * gid[:, :, -1].ravel() + c] = True
    free = np.flatnonzero(~fixed)
    ix, rest = np.divmod(free // 3, NY * NZ)
    jy, kz = np.divmod(rest, NZ)
    return K[free][:, free].toarray(), np.stack([ix, jy, kz, free % 3], 1)


@pytest.mark.parametrize("cells,ends,sides,nu", [((3, 2, 2), "rollers", "free", 0.49), ((2, 1, 3), "free", "free", 0.3),
                                                 ((2, 2, 2), "clamped", "rollers", 0.45),
                                                 ((3, 1, 2), "rollers", "clamped", 0.0)])
def test_3d_stiffness_is_the_former_assembly(cells, ends, sides, nu):
    """The stiffness the layer factorises (U^T U from its banded Cholesky factor) is the former
    assembly's (einsum, sparse matrix) to rounding, its free dofs renumbered (x, z, y); the
    half-bandwidth is the one stated in the module docstring (exact with free ends and sides)."""
    delta = lambda x: 0.4 * (1 + 0.3 * np.cos(np.asarray(x, float)))  # noqa: E731
    nx, ny, nz = cells
    lay = Layer3D(delta, kappa=0.5, nu=nu, W=1.3, ends=ends, sides=sides, nx=nx, ny=ny, nz=nz)
    Kref, key = _reference_stiffness(delta, 0.5, nu, 1.3, ends, sides, nx, ny, nz)
    n, bw = lay.dofs, lay.bandwidth
    U = np.zeros((n, n))
    for k in range(bw + 1):  # LAPACK's upper band: cb[bw + i - j, j] = U[i, j]
        j = np.arange(bw - k, n)
        U[j - (bw - k), j] = lay._cb[k, bw - k:]
    K = U.T @ U
    # the layer's free dofs in their order: x-major, then z, then y, then the component
    order = np.lexsort((key[:, 3], key[:, 1], key[:, 2], key[:, 0]))
    Kr = Kref[np.ix_(order, order)]
    assert np.abs(K - Kr).max() <= 1e-11 * np.abs(Kr).max()
    NY, NZ = 2 * ny + 1, 2 * nz + 1
    c = {(True, True): 8, (False, True): 5, (True, False): 4, (False, False): 3}[(ny >= 2, nz >= 2)]
    assert bw <= (NY - 1) * (6 * NZ + 4) + c
    if sides == "free" and ends == "free":
        assert bw == (NY - 1) * (6 * NZ + 4) + c
