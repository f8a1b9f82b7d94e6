"""The layer in 3D: linear elasticity of the whole layer (its length, thickness and width at once),
for finite channel widths where the product of its two plane responses does not hold.

The extended layer at finite width (:mod:`ehd_reduced.layer`) moves its surface by w(x) s(z): the
plane-strain layer along x times the cross-section's shape across. That is exact for a layer of
uniform thickness and for an infinitely wide one; where a nearly incompressible layer, free at its
sides, changes thickness within x_c, the two responses couple (``ehd3d layer-check``: up to 9.5 %
of the compliance on fig6a's layer). Here the layer is solved as one body:

* domain x in [-1/kappa, 1/kappa] (units of x_c), 0 <= y <= Delta(x), 0 <= z <= W (the half-width,
  symmetric about z = 0): the film's face y = 0 is flat and loaded by the film pressure p(x, z),
  the face on the platform, y = Delta(x), is bonded; ends x = +-1/kappa on rollers, free or
  clamped; side faces z = W free, clamped or on rollers; u_z = 0 on z = 0;
* isoparametric Q2 hexahedra (27 nodes) on the mapped grid x uniform, y = Delta(x) eta, z = W
  sin(pi zeta / 2) (graded to the side face, where a free side bulges), 27-point Gauss; the
  element matrices as one matrix product per cell over its Gauss points, their upper triangles
  summed straight into LAPACK's banded storage (no sparse matrix); the nodes numbered x-major,
  then z, then y (the thinnest direction fastest), so that the free dofs' half-bandwidth is two
  x-layers of nodes and the few one cell spans in y: (NY - 1)(6 NZ + 4) + c with NY = 2 ny + 1,
  NZ = 2 nz + 1 nodes, c = 8 (5 for ny = 1, 4 for nz = 1, 3 for both), exact with free sides and
  free ends (or nx >= 3) and an upper bound otherwise (checked on the 900 meshes nx <= 5, ny <= 4,
  nz <= 5 with every end and side condition); factorised once, in place, with LAPACK's banded
  Cholesky (the matrix is SPD);
* units as :class:`ehd_reduced.layer.Layer`: G = 1 and the surface displacement reported as
  w = (lambda + 2G) u_y, so that Winkler's layer would give w = Delta p.

:func:`coupled` solves the film across the span (:class:`ehd_reduced.layer.SpanFilm`) on it: the
fixed point p = F(p), each step one back-substitution of the layer and one film solve, by the
Anderson mixing of :func:`ehd_reduced.layer.film_fixed_point`.
"""
from __future__ import annotations

import math
import time

import numpy as np
import scipy.sparse as sp

from .layer import film_fixed_point
from .names import ENDS, SIDES
_G1, _W1 = np.polynomial.legendre.leggauss(3)


def _l2(t):
    return np.stack([0.5 * t * (t - 1), 1 - t * t, 0.5 * t * (t + 1)], -1)


def _dl2(t):
    return np.stack([t - 0.5, -2 * t, t + 0.5], -1)


_CHUNK = 32  # cells per chunk of the element matrices (their temporaries stay a few MB)


def _upper_stiffness(Xe, dN, dNt, wg, lam, G, i_up, i_sw, dia, i_tr):
    """The upper triangles of the cells' stiffness matrices (cells, 3321) from their nodes Xe
    (cells, 27, 3): the Jacobians at the 27 Gauss points, J[e, g, a, b] = sum_n X[e, n, a] dN[g, n, b],
    their determinants and inverses (3 x 3 cofactors), the physical derivatives dN/dx, and
    A1[a i, b j] = int N_a,i N_b,j as one matrix product per cell over the Gauss points;
    K = lam A1 + G A1[a j, b i] + G delta_ij sum_k A1[a k, b k]."""
    ne = len(Xe)
    J = np.transpose(np.matmul(np.transpose(Xe, (0, 2, 1)), dNt).reshape(ne, 3, 27, 3), (0, 2, 1, 3))
    cof = np.empty_like(J)
    for i in range(3):
        for j in range(3):
            i1, i2, j1, j2 = (i + 1) % 3, (i + 2) % 3, (j + 1) % 3, (j + 2) % 3
            cof[..., j, i] = J[..., i1, j1] * J[..., i2, j2] - J[..., i1, j2] * J[..., i2, j1]
    det = np.einsum("egb,egb->eg", J[..., 0, :], cof[..., :, 0])
    if det.min() <= 0:
        raise ValueError("the 3D layer's mesh is inverted somewhere (a thickness that changes too fast for nx)")
    cof /= det[..., None, None]  # J^-1
    dNx = np.matmul(dN[None], cof)  # (e, g, n, a) = sum_b dN[g, n, b] Jinv[e, g, b, a]
    del J, cof
    Gm = dNx.reshape(ne, 27, 81)
    Gm *= np.sqrt(det * wg[None, :])[:, :, None]  # the Gauss weights, split between the two factors
    A1 = np.matmul(np.transpose(Gm, (0, 2, 1)), Gm).reshape(ne, 6561)
    del dNx, Gm
    A5 = A1.reshape(ne, 27, 3, 27, 3)
    tr = (A5[:, :, 0, :, 0] + A5[:, :, 1, :, 1] + A5[:, :, 2, :, 2]).reshape(ne, 729)  # sum_k N_a,k N_b,k
    Ku = A1.take(i_up, axis=1)
    Ku *= lam
    sw = A1.take(i_sw, axis=1)
    sw *= G
    Ku += sw
    Ku[:, dia] += G * tr.take(i_tr, axis=1)
    return Ku


class Layer3D:
    """The layer as one 3D elastic body (module docstring): ``response(P)`` is the surface
    displacement w (nodes x, z) under the pressure P at the loaded face's nodes (``x``, ``z``).

    Parameters: ``delta`` thickness callable (x_c units), ``kappa``, ``nu`` in [0, 0.5), ``W``
    the half-width (x_c units), ``ends``, ``sides``; ``nx``, ``ny``, ``nz`` the Q2 cells along the
    length, through the thickness and across the half-width.
    """

    def __init__(self, delta, *, kappa, nu, W, ends="rollers", sides="free", nx=40, ny=2, nz=14):
        if ends not in ENDS:
            raise ValueError(f"ends must be one of {', '.join(map(repr, ENDS))}; got {ends!r}")
        if sides not in SIDES:
            raise ValueError(f"sides must be one of {', '.join(map(repr, SIDES))}; got {sides!r}")
        if not (isinstance(nu, (int, float)) and 0.0 <= nu < 0.5):
            raise ValueError(f"nu must lie in [0, 0.5) for the 3D layer (its displacement form); got {nu!r}")
        for name, n in (("nx", nx), ("ny", ny), ("nz", nz)):
            if not (isinstance(n, int) and 1 <= n <= 400):
                raise ValueError(f"{name} (3D layer cells) must be an integer in [1, 400]; got {n!r}")
        if not (W > 0 and math.isfinite(W)):
            raise ValueError(f"W (the half-width over x_c) must be finite and > 0; got {W!r}")
        t0 = time.perf_counter()
        half = 1.0 / kappa
        G, lam = 1.0, 2.0 * nu / (1.0 - 2.0 * nu)
        self.M = lam + 2 * G
        xs = np.linspace(-half, half, 2 * nx + 1)
        es = np.linspace(0.0, 1.0, 2 * ny + 1)
        zs = W * np.sin(0.5 * np.pi * np.linspace(0.0, 1.0, 2 * nz + 1))
        zs[-1] = W
        d = np.asarray(delta(xs), float)
        if not np.all(np.isfinite(d)) or d.min() <= 0:
            raise ValueError("the layer thickness must be finite and > 0 on the 3D layer's x nodes")
        self.x, self.z, self.W = xs, zs, float(W)
        self.edges = xs[::2]
        NX, NY, NZ = len(xs), len(es), len(zs)
        # node numbering x-major, then z, then y (the thinnest direction fastest): the half-bandwidth
        # of the free dofs is two x-layers of nodes and the few that one cell spans in y (not in z)
        gid = np.arange(NX * NY * NZ).reshape(NX, NZ, NY).transpose(0, 2, 1)
        X = np.stack(np.meshgrid(xs, es, zs, indexing="ij"), -1)
        X[..., 1] = X[..., 1] * d[:, None, None]
        ei, ej, ek = (a.ravel() for a in np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"))
        # a cell's 27 nodes (offsets in x, y, z), ordered as the numbering (x, then z, then y): a cell's
        # local dofs then run in the order of their global numbers, its matrix's upper triangle is the band's
        loc = np.array([(a, b, c) for a in range(3) for c in range(3) for b in range(3)])
        conn = gid[2 * ei[:, None] + loc[None, :, 0], 2 * ej[:, None] + loc[None, :, 1], 2 * ek[:, None] + loc[None, :, 2]]
        L, dL = _l2(_G1), _dl2(_G1)
        wg = _W1[loc[:, 0]] * _W1[loc[:, 1]] * _W1[loc[:, 2]]  # the 27 Gauss points in the same layout
        dN = np.stack([dL[loc[:, 0]][:, loc[:, 0]] * L[loc[:, 1]][:, loc[:, 1]] * L[loc[:, 2]][:, loc[:, 2]],
                       L[loc[:, 0]][:, loc[:, 0]] * dL[loc[:, 1]][:, loc[:, 1]] * L[loc[:, 2]][:, loc[:, 2]],
                       L[loc[:, 0]][:, loc[:, 0]] * L[loc[:, 1]][:, loc[:, 1]] * dL[loc[:, 2]][:, loc[:, 2]]], -1)
        Xn = np.empty((NX * NY * NZ, 3))
        Xn[gid.ravel()] = X.reshape(-1, 3)  # the nodes' coordinates by their numbers
        Xe = Xn[conn]  # (cells, 27, 3)
        ne = len(conn)
        # K_e[a i, b j] = int lam N_a,i N_b,j + G (N_a,j N_b,i + N_a,k N_b,k delta_ij), on its upper
        # triangle only (what the band takes): Ku (cells, 81 x 82 / 2), by chunks of cells
        up_p, up_q = np.triu_indices(81)
        ap, ip, bq, jq = up_p // 3, up_p % 3, up_q // 3, up_q % 3
        i_up, i_sw = up_p * 81 + up_q, (3 * ap + jq) * 81 + 3 * bq + ip  # A1's entries for K and its swap
        dia = np.flatnonzero(ip == jq)
        i_tr = ap[dia] * 27 + bq[dia]
        dNt = np.transpose(dN, (1, 0, 2)).reshape(27, 81)
        Ku = np.empty((ne, len(up_p)))
        for c0 in range(0, ne, _CHUNK):
            c1 = min(ne, c0 + _CHUNK)
            Ku[c0:c1] = _upper_stiffness(Xe[c0:c1], dN, dNt, wg, lam, G, i_up, i_sw, dia, i_tr)
        n = 3 * NX * NY * NZ
        dof = (3 * conn[:, :, None] + np.arange(3)[None, None, :]).reshape(ne, 81)
        # the loaded face y = 0: consistent load of a nodal pressure (Q2 on the face), traction -p n
        face = ej == 0
        fl = loc[:, 1] == 0
        g2 = np.array([(a, c) for a in range(3) for c in range(3)])
        w2 = _W1[g2[:, 0]] * _W1[g2[:, 1]]
        Lf = L[g2[:, 0]][:, loc[fl][:, 0]] * L[g2[:, 1]][:, loc[fl][:, 2]]
        d1 = dL[g2[:, 0]][:, loc[fl][:, 0]] * L[g2[:, 1]][:, loc[fl][:, 2]]
        d2 = L[g2[:, 0]][:, loc[fl][:, 0]] * dL[g2[:, 1]][:, loc[fl][:, 2]]
        Xf = Xe[face][:, fl]
        nA = np.cross(np.einsum("ena,gn->ega", Xf, d1), np.einsum("ena,gn->ega", Xf, d2))
        nA *= -np.sign(nA[..., 1:2])  # outward: -y
        Be = -np.einsum("ga,gb,egc,g->eacb", Lf, Lf, nA, w2)
        surf = np.arange(NX * NZ).reshape(NX, NZ)
        fn = conn[face][:, fl]
        fpos = surf[2 * ei[face][:, None] + loc[fl][None, :, 0], 2 * ek[face][:, None] + loc[fl][None, :, 2]]
        rows = np.broadcast_to((3 * fn[:, :, None, None] + np.arange(3)[None, None, :, None]), Be.shape)
        cols = np.broadcast_to(fpos[:, None, None, :], Be.shape)
        B = sp.csr_matrix((Be.ravel(), (rows.ravel(), cols.ravel())), shape=(n, NX * NZ))
        fixed = np.zeros(n, bool)
        fixed[(3 * gid[:, -1, :].ravel()[:, None] + np.arange(3)).ravel()] = True  # bonded to the platform
        endn = gid[[0, -1], :, :].ravel()
        comps = {"rollers": (0,), "clamped": (0, 1, 2), "free": ()}
        for c in comps[ends]:
            fixed[3 * endn + c] = True
        fixed[3 * gid[:, :, 0].ravel() + 2] = True  # symmetry z = 0
        siden = gid[:, :, -1].ravel()
        for c in {"rollers": (2,), "clamped": (0, 1, 2), "free": ()}[sides]:
            fixed[3 * siden + c] = True
        free = np.flatnonzero(~fixed)
        pos = -np.ones(n, int)
        pos[free] = np.arange(len(free))
        nf = len(free)
        # the free dofs' banded upper triangle (LAPACK's storage) straight from the element matrices:
        # ab[bw + r - c, c] = sum of the elements' K[r, c], r <= c
        ed = pos[dof]  # (cells, 81), -1 fixed; increasing along a row where >= 0
        bw = int((ed.max(axis=1) - np.where(ed >= 0, ed, n).min(axis=1)).max())
        size = (bw + 1) * nf
        # the entry (r, c) at c (bw + 1) + bw + r - c = c bw + r + bw (column-major: LAPACK factorises
        # it in place, no copy), built in place (two index arrays of Ku's size alive, not five)
        flat = ed.take(up_p, axis=1)  # r
        ec = ed.take(up_q, axis=1)  # c
        out = (flat < 0) | (ec < 0)  # a fixed dof's entries: into a bin left out
        ec *= bw
        flat += ec
        del ec
        flat += bw
        flat[out] = size
        del out
        ab = np.bincount(flat.ravel(), weights=Ku.ravel(), minlength=size + 1)[:size].reshape(nf, bw + 1).T
        del flat, Ku
        from scipy.linalg import cholesky_banded
        t1 = time.perf_counter()
        self._cb = cholesky_banded(ab, overwrite_ab=True, check_finite=False)
        del ab
        self.factor_s = time.perf_counter() - t1
        self._B = B[free].tocsc()
        self._uy = pos[3 * gid[:, 0, :].ravel() + 1]  # u_y of the loaded face's nodes (-1: fixed)
        self.shape = (NX, NZ)
        self.dofs, self.bandwidth = len(free), bw
        self.build_s = time.perf_counter() - t0

    def response(self, P):
        """w = (lambda + 2G) u_y on the loaded face's nodes, (len(x), len(z)), under the pressure P
        there (same shape): Winkler's layer would give Delta p."""
        from scipy.linalg import cho_solve_banded
        U = cho_solve_banded((self._cb, False), self._B @ np.asarray(P, float).ravel(), check_finite=False)
        w = np.zeros(self._uy.shape)
        ok = self._uy >= 0
        w[ok] = U[self._uy[ok]]
        return self.M * w.reshape(self.shape)


def coupled(layer: Layer3D, bb, *, a_w: float, p0_bar: float, width_over_H: float, p_start, tol=1e-6, max_iter=60):
    """The film across the span on the 3D layer: p = F(p), F the film (:class:`SpanFilm`, on the
    layer's face nodes, side walls' deficit included) on the gap 1 + a_w w(p). ``p_start`` the
    start at the x nodes (the width-averaged film's pressure). Returns (P (x, z), steps)."""
    P, steps, _ = film_fixed_point(lambda P: 1.0 + a_w * layer.response(P), layer.x, layer.z / layer.W, layer.W, bb,
                                   p0_bar=p0_bar,
                                   width_over_H=width_over_H, p_start=p_start, tol=tol, max_iter=max_iter,
                                   what="extended layer model, film on the 3D layer")
    return P, steps
