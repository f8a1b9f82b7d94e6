"""The soft layer beyond Winkler: plane-strain elasticity of the whole layer.

The paper's layer is a Winkler foundation: the interface moves by
u = Delta p / (lambda + 2 G), point by point. That is the first term of a
long-wave expansion in the slenderness Delta / x_c, and its next term grows
like 1 / (1 - 2 nu): for near-incompressible layers (PDMS, hydrogels) and
thick ones it fails, and the layer's end conditions, which Winkler cannot
see, move the gap near the ends.

This module holds

* :func:`compliance`: the exact plane-strain response of a layer of uniform
  thickness d, bonded to a rigid platform and loaded on its free surface by
  p = cos(k x) (no shear): u = C(k d, nu) d cos(k x) / (lambda + 2 G), with
  C -> 1 (Winkler) as k d -> 0;
* :func:`long_wave`: its expansion for a layer of varying thickness,
  u (lambda + 2 G) = Delta p + lambda Delta^3 p'' / 6 + lambda m' / (lambda + 2 G)... (see
  the function), which for uniform thickness is C = 1 + c2(nu) (k d)^2 + O((k d)^4),
  c2 = nu (4 nu - 1) / (3 (1 - nu) (1 - 2 nu)), and tends to the incompressible
  thin-layer law u = -(Delta^3 p')' / (3 G) as nu -> 1/2;
* :class:`Layer`: the layer itself, discretised: 2D plane-strain elasticity
  on the layer's own domain (x from -1/kappa to 1/kappa, 0 <= y <= Delta(x)),
  Lagrange elements of degree 2 in x (graded toward the ends, where the end
  conditions make boundary layers of width ~ Delta) times one element of
  degree ``degree`` across the thickness, bonded at the platform y = Delta,
  loaded by the film pressure at y = 0, with rollers, free or clamped ends.
  It converges to the exact layer (checked against :func:`compliance`), holds
  every order of the expansion, and takes the end conditions as what they are:
  boundary conditions of the layer.

Units: x and y in units of x_c = kappa L (so the layer is Delta = (beta / kappa)
xi(x) thick), stresses in units of lambda + 2 G, so that only nu and the
layer's shape enter. The gap is g = 1 + (phi0 / gamma) w with
w = (kappa / beta) u(x, 0): w = xi p for the Winkler layer.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.polynomial import legendre

from . import model
from .errors import ChannelClosedError
from .names import ENDS, SIDES
from .side_wall import C_NO_SLIP


# ------------------------------------------------------------------ exact kernel and expansion
def moduli(nu: float) -> tuple[float, float]:
    """(lambda, G) in units of lambda + 2 G."""
    return nu / (1.0 - nu), (1.0 - 2.0 * nu) / (2.0 * (1.0 - nu))


def compliance(kd, nu: float):
    """Exact C(k d, nu): the surface displacement of a bonded plane-strain layer of
    thickness d under the pressure cos(k x), in units of the Winkler value
    d / (lambda + 2 G).

    Derived from the general solution (A + B y) e^{k y} + (C + D y) e^{-k y} of
    Navier's equations with the surface free of shear and the platform bonded:
    C = (1 - nu) / (G' t) (k0 sinh 2t - 2t) / (k0 cosh 2t + 2 t^2 + (1 + k0^2)/2),
    t = k d, k0 = 3 - 4 nu, G' = G / (lambda + 2 G) = (1 - 2 nu) / (2 (1 - nu)).
    Below t = 1e-4 the series 1 + c2 t^2 is used (the closed form loses digits there).
    """
    t = np.asarray(kd, dtype=float)
    if not 0.0 <= nu < 0.5:
        raise ValueError(f"nu must lie in [0, 0.5); got {nu!r}")
    _, g = moduli(nu)
    k0 = 3.0 - 4.0 * nu
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        big = t > 15.0  # sinh/cosh -> e^{2t}/2: the ratio -> 1
        tt = np.where(big, 1.0, np.where(t < 1e-4, 1.0, t))
        exact = (1.0 - nu) / (g * tt) * (k0 * np.sinh(2 * tt) - 2 * tt) / (
            k0 * np.cosh(2 * tt) + 2 * tt ** 2 + (1 + k0 ** 2) / 2)
        tb = np.where(big, t, 1.0)
        e = np.exp(-2 * tb)
        far = (1.0 - nu) / (g * tb) * (k0 - 4 * tb * e) / (k0 + (4 * tb ** 2 + 1 + k0 ** 2) * e)
    series = 1.0 + c2(nu) * t ** 2
    out = np.where(t < 1e-4, series, np.where(big, far, exact))
    return out if out.ndim else float(out)


def c2(nu: float) -> float:
    """The long-wave coefficient: C(k d, nu) = 1 + c2 (k d)^2 + O((k d)^4)."""
    return nu * (4.0 * nu - 1.0) / (3.0 * (1.0 - nu) * (1.0 - 2.0 * nu))


def long_wave(x, p, delta, nu: float):
    """Surface displacement (units: stress / (lambda + 2 G)) of a slender bonded layer of
    thickness delta(x) under the pressure p(x), to second order in the slenderness:

        u = Delta p + lambda Delta^3 p'' / 6 + lambda m',
        m = int_0^Delta u_x dy = -(2 lambda - G) Delta^3 p' / (6 G) + Delta^2 Delta' p / 2,

    (lambda, G in units of lambda + 2 G; m is the layer's horizontal volume flux),
    from the thin-layer expansion with the surface free of shear and the platform
    bonded: the shear stress is lambda p' y across the layer, the normal stress
    -p - lambda p'' y^2 / 2. Uniform Delta: u = Delta p - lambda (lambda - G) Delta^3 p'' / (3 G),
    i.e. C = 1 + c2 (k d)^2. As nu -> 1/2 (lambda -> infinity, G -> 0 in these
    units, lambda G -> 1/4... in physical units): u (lambda + 2 G) -> -(Delta^3 p')' / (3 G).
    The expansion holds away from the layer's ends (it cannot meet end conditions):
    samples on a fine uniform-enough grid, derivatives by second-order differences.
    """
    x = np.asarray(x, float)
    p = np.asarray(p, float)
    d = np.asarray(delta, float)
    lam, g = moduli(nu)
    dp = np.gradient(p, x, edge_order=2)
    d2p = np.gradient(dp, x, edge_order=2)
    dd = np.gradient(d, x, edge_order=2)
    m = -(2 * lam - g) * d ** 3 * dp / (6 * g) + d ** 2 * dd * p / 2
    return d * p + lam * d ** 3 * d2p / 6 + lam * np.gradient(m, x, edge_order=2)


# ------------------------------------------------------------------ the discretised layer
def _gll(q: int) -> np.ndarray:
    """Gauss-Lobatto-Legendre points on [0, 1] (q + 1 of them)."""
    if q == 1:
        return np.array([0.0, 1.0])
    c = np.zeros(q + 1)
    c[-1] = 1.0
    inner = legendre.legroots(legendre.legder(c))
    return (np.concatenate([[-1.0], np.sort(inner), [1.0]]) + 1.0) / 2.0


def _lagrange_eval(nodes, t):
    n = len(nodes)
    t = np.asarray(t, float)[:, None]
    val = np.ones((t.shape[0], n))
    der = np.zeros((t.shape[0], n))
    for a in range(n):
        others = [b for b in range(n) if b != a]
        den = np.prod([nodes[a] - nodes[b] for b in others])
        num = np.ones(t.shape[0])
        for b in others:
            num = num * (t[:, 0] - nodes[b])
        val[:, a] = num / den
        s = np.zeros(t.shape[0])
        for c in others:
            prod = np.ones(t.shape[0])
            for b in others:
                if b != c:
                    prod = prod * (t[:, 0] - nodes[b])
            s += prod
        der[:, a] = s / den
    return val, der


_BASIS: dict = {}  # (nodes, t) -> (values, derivatives): the few reference bases the layers use


def _lagrange(nodes, t):
    """Values and derivatives of the Lagrange basis on ``nodes`` at points t: (n_t, n) (kept per
    (nodes, t): a layer evaluates the same reference bases every time; copies are returned)."""
    nodes = np.asarray(nodes, float)
    t = np.asarray(t, float)
    key = (nodes.tobytes(), t.tobytes())
    hit = _BASIS.get(key)
    if hit is None:
        if len(_BASIS) > 64:
            _BASIS.clear()
        hit = _BASIS[key] = _lagrange_eval(nodes, t)
    return hit[0].copy(), hit[1].copy()


_GAUSS: dict = {}


def _gauss01(n):
    if n not in _GAUSS:
        z, w = legendre.leggauss(n)
        _GAUSS[n] = ((z + 1) / 2, w / 2)
    z, w = _GAUSS[n]
    return z.copy(), w.copy()


def element_edges(kappa: float, delta_left: float, delta_right: float, *, h_max=0.05, end_fraction=0.25,
                  growth=1.2) -> np.ndarray:
    """Element edges on [-1/kappa, 1/kappa]: size end_fraction x Delta at each end, growing by
    ``growth`` per element up to h_max (the end boundary layers are ~Delta wide)."""
    half = 1.0 / kappa

    def ramp(h0):
        sizes = [min(h0, h_max)]
        total = sizes[0]  # = sum(sizes), accumulated in the same order
        while total < half and sizes[-1] < h_max:
            sizes.append(min(h_max, sizes[-1] * growth))
            total += sizes[-1]
        return np.array(sizes)

    a = ramp(max(end_fraction * delta_left, 1e-6))
    b = ramp(max(end_fraction * delta_right, 1e-6))
    length = 2 * half
    rest = length - a.sum() - b.sum()
    if rest <= 0:  # the ramps alone fill the domain: scale them to fit
        sizes = np.concatenate([a, b[::-1]]) * (length / (a.sum() + b.sum()))
    else:
        n_mid = max(1, int(math.ceil(rest / h_max)))
        sizes = np.concatenate([a, np.full(n_mid, rest / n_mid), b[::-1]])
    edges = -half + np.concatenate([[0.0], np.cumsum(sizes)])
    edges[-1] = half
    return edges


def p2_nodes(edges) -> np.ndarray:
    """The P2 nodes of the elements with these edges: the edges and the midpoints, in order."""
    edges = np.asarray(edges, float)
    nodes = np.empty(2 * len(edges) - 1)
    nodes[0::2] = edges
    nodes[1::2] = 0.5 * (edges[:-1] + edges[1:])
    return nodes


_REFERENCE: dict = {}


def _reference(q):
    """The reference element of degree q across (P2 along): 4 Gauss points in x, q + 2 across,
    and the tensors of :meth:`Layer._assemble` at each x point i, flattened (local dof
    l = column * (q + 1) + level): XX = [PP_i; PQ_i + QP_i; QQ_i] (12, nl^2), RR (4, nl^2),
    XY = [PR_i; QR_i] (8, nl^2), each the integral over yhat (weights wy) of the product of
    P = N_a' L_b, Q = yhat N_a L_b', R = N_a L_b'."""
    if q in _REFERENCE:
        return _REFERENCE[q]
    yn = _gll(q)  # 0 = surface, 1 = platform
    tx, wx = _gauss01(4)
    ty, wy = _gauss01(q + 2)
    Nx, dNx = _lagrange(np.array([0.0, 0.5, 1.0]), tx)  # (4, 3) on the reference [0, 1]
    Ny, dNy = _lagrange(yn, ty)  # (nq_y, q + 1)
    nl = 3 * (q + 1)
    P = (dNx[:, None, :, None] * Ny[None, :, None, :]).reshape(4, len(ty), nl)  # (i, j, l)
    R = (Nx[:, None, :, None] * dNy[None, :, None, :]).reshape(4, len(ty), nl)
    Q = ty[None, :, None] * R

    def tens(A, B):
        return np.einsum("j,ija,ijb->iab", wy, A, B).reshape(4, nl * nl)
    PQ = tens(P, Q).reshape(4, nl, nl)
    out = dict(wx=wx, Nx=Nx, dNx=dNx,
               XX=np.concatenate([tens(P, P), (PQ + np.transpose(PQ, (0, 2, 1))).reshape(4, -1), tens(Q, Q)]),
               RR=tens(R, R), XY=np.concatenate([tens(P, R), tens(Q, R)]))
    for v in out.values():
        v.setflags(write=False)
    _REFERENCE[q] = out
    return out


@dataclass(frozen=True)
class LayerMesh:
    edges: np.ndarray  # element edges in x
    nodes: np.ndarray  # P2 nodes in x (2 n_el + 1)
    degree: int  # across the thickness


class Layer:
    """The discretised layer (see the module docstring): ``K U = B p`` with U the
    displacements at the free nodes, p the film pressure at the x nodes; ``surface(U)``
    the displacement of the surface y = 0 at the x nodes.

    Parameters
    ----------
    delta : callable x -> thickness (units of x_c), > 0 on [-1/kappa, 1/kappa]
    kappa, nu : as in the reduced model; nu in [0, 0.5)
    ends : "rollers" (u_x = 0, u_y free: the scenes' default), "free" or "clamped"
    degree : polynomial degree across the thickness (one element)
    h_max, end_fraction, growth : the x mesh (:func:`element_edges`)

    The element matrices are sums of reference tensors (:func:`_reference`) with each
    element's thickness coefficients; K (sparse, ``K``) is built only when asked for. Solves
    (:meth:`displacement`, :meth:`solve`) use a factorisation by static condensation of the
    elements' midpoint columns and LAPACK's banded Cholesky of the rest (made once, kept);
    :meth:`compliance` is the dense surface compliance, for many pressures at once.
    """

    def __init__(self, delta, *, kappa, nu, ends="rollers", degree=6, h_max=0.05, end_fraction=0.25,
                 growth=1.2, edges=None):
        if ends not in ENDS:
            raise ValueError(f"ends must be one of {', '.join(map(repr, ENDS))}; got {ends!r}")
        if not (isinstance(nu, (int, float)) and 0.0 <= nu < 0.5):
            raise ValueError(f"nu must lie in [0, 0.5) for the extended layer (its displacement form); got {nu!r}")
        if not (isinstance(degree, int) and 2 <= degree <= 16):
            raise ValueError(f"degree must be an integer in [2, 16]; got {degree!r}")
        half = 1.0 / kappa
        if edges is None:
            dl, dr = float(delta(np.array([-half]))[0]), float(delta(np.array([half]))[0])
            edges = element_edges(kappa, dl, dr, h_max=h_max, end_fraction=end_fraction, growth=growth)
        edges = np.asarray(edges, float)
        nodes = p2_nodes(edges)
        self.mesh = LayerMesh(edges, nodes, degree)
        self.kappa, self.nu, self.ends = float(kappa), float(nu), ends
        self.delta_nodes = np.asarray(delta(nodes), float)
        if not np.all(np.isfinite(self.delta_nodes)) or self.delta_nodes.min() <= 0:
            i = int(np.argmin(np.where(np.isfinite(self.delta_nodes), self.delta_nodes, -np.inf)))
            raise ValueError(f"the layer thickness must be finite and > 0; got {self.delta_nodes[i]!r} "
                             f"at x = {nodes[i]:.6g}")
        self._assemble()

    # ---------------------------------------------------------- assembly
    def _assemble(self):
        m = self.mesh
        q = m.degree
        ne = len(m.edges) - 1
        nxn = len(m.nodes)
        lam, g = moduli(self.nu)
        ref = _reference(q)
        wx, Nx, dNx = ref["wx"], ref["Nx"], ref["dNx"]
        h = np.diff(m.edges)  # (ne,)
        dl = self.delta_nodes[np.stack([2 * np.arange(ne), 2 * np.arange(ne) + 1, 2 * np.arange(ne) + 2], 1)]
        D = dl @ Nx.T  # (ne, 4): thickness at the x quadrature points
        dD = (dl @ dNx.T) / h[:, None]  # d Delta / dx
        # the shape function N_a(x) L_b(yhat), physical derivatives at (x_i, yhat_j):
        # d/dx = d/dx|_yhat - (Delta' yhat / Delta) d/dyhat, d/dy = (1 / Delta) d/dyhat, i.e.
        # gx = P / h - (Delta' / Delta) Q, gy = R / Delta with P = N_a' L_b, Q = yhat N_a L_b',
        # R = N_a L_b' on the reference element; the integrals over yhat of their products at each
        # x quadrature point are the reference tensors (:func:`_reference`), so that the element
        # matrices are their sums with the coefficients of each element's thickness:
        # xx = sum_i wx_i [(D / h) PP - D' (PQ + QP) + (h D'^2 / D) QQ], yy = sum_i wx_i (h / D) RR,
        # xy = sum_i wx_i [PR - (h D' / D) QR]  (at the x quadrature points i)
        nl = 3 * (q + 1)
        cx = np.concatenate([wx * D / h[:, None], -wx * dD, wx * h[:, None] * dD ** 2 / D], 1)  # (ne, 12)
        xx = (cx @ ref["XX"]).reshape(ne, nl, nl)
        yy = ((wx * h[:, None] / D) @ ref["RR"]).reshape(ne, nl, nl)
        cxy = np.concatenate([np.broadcast_to(wx, (ne, 4)), -wx * h[:, None] * dD / D], 1)  # (ne, 8)
        xy = (cxy @ ref["XY"]).reshape(ne, nl, nl)
        # strain of the local dofs: u dofs first (nl), then v dofs (nl)
        # eps_xx = u_x, eps_yy = v_y, gamma_xy = u_y + v_x
        ke = np.empty((ne, 2 * nl, 2 * nl))
        c11 = lam + 2 * g
        ke[:, :nl, :nl] = c11 * xx + g * yy
        ke[:, nl:, nl:] = c11 * yy + g * xx
        uv = lam * xy + g * np.transpose(xy, (0, 2, 1))
        ke[:, :nl, nl:] = uv
        ke[:, nl:, :nl] = np.transpose(uv, (0, 2, 1))
        # global numbering: node (ix, jy, comp) -> (ix * (q + 1) + jy) * 2 + comp
        ix = 2 * np.arange(ne)[:, None] + np.arange(3)[None, :]  # (ne, 3)
        loc = (ix[:, :, None] * (q + 1) + np.arange(q + 1)[None, None, :]).reshape(ne, -1)  # (ne, nl)
        dofs = np.concatenate([2 * loc, 2 * loc + 1], axis=1)  # (ne, 2 nl)
        n_all = 2 * nxn * (q + 1)
        # which dofs are fixed: the platform (yhat = 1), and the end conditions
        fixed = np.zeros(n_all, bool)
        plat = np.arange(nxn) * (q + 1) + q
        fixed[2 * plat] = fixed[2 * plat + 1] = True
        for end in (0, nxn - 1):
            col = end * (q + 1) + np.arange(q + 1)
            if self.ends in ("rollers", "clamped"):
                fixed[2 * col] = True
            if self.ends == "clamped":
                fixed[2 * col + 1] = True
        free = np.flatnonzero(~fixed)
        self.free = free
        self.n_all = n_all
        pos = -np.ones(n_all, int)
        pos[free] = np.arange(len(free))
        # the element matrices and their free dofs (-1: fixed) are kept: K (sparse), the coupled
        # system's band and the condensed factorisation are built from them when first needed
        self._ke, self._edofs = ke, pos[dofs]
        self._K = None
        # load: the pressure p (P2 in x, nodal) on the surface yhat = 0, pushing into the layer (+y)
        Mx = np.einsum("i,e,ia,ib->eab", wx, h, Nx, Nx)  # (ne, 3, 3) 1D mass
        surf = 2 * (np.arange(nxn) * (q + 1)) + 1  # v dof of the surface node above each x node
        r = np.repeat(ix, 3, axis=1).ravel()
        c = np.tile(ix, (1, 3)).ravel()
        Bx = sp.csr_matrix((Mx.ravel(), (r, c)), shape=(nxn, nxn))
        rows_free = pos[surf]
        keep = rows_free >= 0
        P = sp.csr_matrix((np.ones(keep.sum()), (rows_free[keep], np.flatnonzero(keep))), shape=(len(free), nxn))
        self.B = (P @ Bx).tocsc()  # free dofs <- nodal p
        self.S = P.T.tocsr()  # nodal surface displacement <- free dofs
        self.surface_dofs = rows_free

    def _triplets(self):
        """(rows, cols, values) of K on the free dofs, duplicates not summed."""
        e, ke = self._edofs, self._ke
        keep = (e[:, :, None] >= 0) & (e[:, None, :] >= 0)
        rows = np.broadcast_to(e[:, :, None], ke.shape)[keep]
        cols = np.broadcast_to(e[:, None, :], ke.shape)[keep]
        return rows, cols, ke[keep]

    @property
    def K(self):
        """The stiffness on the free dofs (sparse, CSC; built on first use)."""
        if self._K is None:
            n = len(self.free)
            rows, cols, vals = self._triplets()
            self._K = sp.csc_matrix((vals, (rows, cols)), shape=(n, n))
        return self._K

    # ---------------------------------------------------------- the coupled system's structure
    def band(self):
        """Ordering and banded pattern of the film + layer system (cached): unknowns node by node
        along x (the node's pressure, then its free layer dofs)."""
        if getattr(self, "_band", None) is not None:
            return self._band
        nxn, q, nf = len(self.mesh.nodes), self.mesh.degree, len(self.free)
        ne = len(self.mesh.edges) - 1
        node_of = self.free // (2 * (q + 1))
        key = np.concatenate([np.arange(nxn) * (nf + 1.0) - 0.5, node_of * (nf + 1.0) + np.arange(nf) / (nf + 1.0)])
        order = np.argsort(key, kind="stable")
        pos = np.empty_like(order)
        pos[order] = np.arange(order.size)
        ip, iu = pos[:nxn], pos[nxn:]
        ii = np.arange(nxn - 1)
        kr, kc, kv = self._triplets()
        Bc = self.B.tocoo()
        lay_r = np.concatenate([iu[kr], iu[Bc.row]])
        lay_c = np.concatenate([iu[kc], ip[Bc.col]])
        lay_v = np.concatenate([kv, -Bc.data])
        rows0 = np.concatenate([ip[ii], ip[ii], [ip[-1]], lay_r])
        cols0 = np.concatenate([ip[ii], ip[ii + 1], [ip[-1]], lay_c])
        vals0 = np.concatenate([-np.ones(nxn - 1), np.ones(nxn - 1), [1.0], lay_v])
        el = 2 * np.arange(ne)[:, None] + np.arange(3)[None, :]
        sub = np.arange(2 * ne).reshape(ne, 2)
        fr = np.repeat(sub[:, :, None], 3, axis=2)
        fc = np.broadcast_to(el[:, None, :], (ne, 2, 3))
        surf = self.surface_dofs
        has = surf[fc] >= 0
        rows1, cols1 = ip[fr[has]], iu[surf[fc[has]]]
        lo = int(max(0, np.max(np.concatenate([rows0 - cols0, rows1 - cols1]))))
        up = int(max(0, np.max(np.concatenate([cols0 - rows0, cols1 - rows1]))))
        n = nxn + nf
        shape = (lo + up + 1, n)

        def dense(r, c, v):
            flat = (up + r - c) * n + c
            return np.bincount(flat, weights=v, minlength=shape[0] * n).reshape(shape)
        self._band = dict(pos=pos, ip=ip, iu=iu, lo=lo, up=up, n=n, ab0=dense(rows0, cols0, vals0),
                          flat1=(up + rows1 - cols1) * n + cols1, has=has, el=el)
        return self._band

    # ---------------------------------------------------------- the condensed factorisation
    def _factor(self):
        """K's factorisation by static condensation (made once, kept): the dofs of each element's
        midpoint column couple only within their element, so they are eliminated element by
        element (dense, batched), and the Schur complement on the element edges' columns, banded
        with half-bandwidth two columns, is factorised by LAPACK's banded Cholesky (K is SPD)."""
        if getattr(self, "_cf", None) is not None:
            return self._cf
        from numpy.linalg import LinAlgError
        from scipy.linalg import cholesky_banded
        q = self.mesh.degree
        nl = 3 * (q + 1)
        ke, e = self._ke, self._edofs
        col = (np.arange(2 * nl) % nl) // (q + 1)  # the local dof's column in the element: 0, 1 (midpoint), 2
        mid = np.flatnonzero((col == 1) & (e[0] >= 0))  # the midpoint column's free dofs (the same in every element)
        edg = np.flatnonzero(col != 1)
        em = e[:, mid]  # (ne, m) free indices
        ee = e[:, edg]  # (ne, 4 (q + 1)) free indices, -1 fixed
        live = ee >= 0
        Kmm = ke[:, mid[:, None], mid[None, :]]
        Kme = ke[:, mid[:, None], edg[None, :]] * live[:, None, :]
        Kee = ke[:, edg[:, None], edg[None, :]]
        # the condensed unknowns: the free dofs on the edge columns, in free order
        nf = len(self.free)
        is_edge = np.ones(nf, bool)
        is_edge[em.ravel()] = False
        cidx = np.flatnonzero(is_edge)
        cpos = -np.ones(nf + 1, int)  # (index -1 -> the padding entry: fixed)
        cpos[cidx] = np.arange(len(cidx))
        ce = np.where(live, cpos[np.maximum(ee, 0)], -1)  # (ne, n_e) condensed index or -1
        nc = len(cidx)
        pair = live[:, :, None] & live[:, None, :] & (ce[:, None, :] >= ce[:, :, None])
        r = np.broadcast_to(ce[:, :, None], Kee.shape)[pair]
        c = np.broadcast_to(ce[:, None, :], Kee.shape)[pair]
        kd = int((c - r).max()) if r.size else 0
        try:
            Kinv = np.linalg.inv(Kmm)
            X = Kinv @ Kme  # (ne, m, n_e)
            Sch = Kee - np.transpose(Kme, (0, 2, 1)) @ X
            ab = np.bincount((kd + r - c) * nc + c, weights=Sch[pair], minlength=(kd + 1) * nc).reshape(kd + 1, nc)
            cb = cholesky_banded(ab, lower=False, check_finite=False)
        except LinAlgError:
            # K is not positive definite: a thickness that goes negative inside an element (P2 through
            # a step narrower than the elements, as a design's iterate can make); K's sparse LU then
            from scipy.sparse.linalg import splu
            self._cf = dict(lu=splu(self.K.tocsc()))
            return self._cf
        ecol = col[edg]
        # the place of the midpoint column's surface dof (v at the level 0) among its free dofs
        j0 = int(np.flatnonzero(mid == nl + (q + 1))[0])
        self._cf = dict(cb=cb, cidx=cidx, ce=ce, em=em, X=X, Kinv=Kinv, nc=nc, cpos=cpos, j0=j0,
                        sides=(np.flatnonzero(ecol == 0), np.flatnonzero(ecol == 2)))
        return self._cf

    def _solve_K(self, F):
        """K U = F for F on the free dofs, (nf,) or (nf, k)."""
        from scipy.linalg import cho_solve_banded
        f = self._factor()
        F = np.asarray(F, float)
        if "lu" in f:
            return f["lu"].solve(F)
        one = F.ndim == 1
        F2 = F[:, None] if one else F
        k = F2.shape[1]
        Fm = F2[f["em"]]  # (ne, m, k)
        ce = f["ce"]
        # the condensed right-hand side: F_e - X^T F_m, summed over the elements
        red = np.transpose(f["X"], (0, 2, 1)) @ Fm  # (ne, n_e, k)
        rhs = F2[f["cidx"]].copy()
        for part in f["sides"]:  # an element's left, then its right column: each condensed dof once
            cp = ce[:, part]
            ok = cp >= 0
            rhs[cp[ok]] -= red[:, part][ok]
        Uc = cho_solve_banded((f["cb"], False), rhs, check_finite=False)
        Ucp = np.concatenate([Uc, np.zeros((1, k))])  # index -1: a fixed dof, 0
        Um = f["Kinv"] @ Fm - f["X"] @ Ucp[ce]
        U = np.empty_like(F2)
        U[f["cidx"]] = Uc
        U[f["em"].ravel()] = Um.reshape(-1, k)
        return U[:, 0] if one else U

    # ---------------------------------------------------------- use
    def displacement(self, p_nodes):
        """The free displacement dofs under the nodal pressure p (nodes,) or (nodes, k): K U = B p
        (the condensed factorisation, made at the first call and kept)."""
        return self._solve_K(self.B @ np.asarray(p_nodes, float))

    def compliance(self):
        """The layer's surface compliance, (nodes, nodes): solve(p) = compliance() @ p (computed at
        the first call from the kept factorisation and kept): the loads of the nodal pressures sit
        on the surface dofs only, so the condensed right-hand sides are the mass matrix's rows less
        the midpoint columns' share, and of the solution only the condensed system's and the
        midpoint columns' surface values are formed."""
        if getattr(self, "_M", None) is None:
            self._M = self._compliance()
            self._M.setflags(write=False)
        return self._M

    def _compliance(self):
        from scipy.linalg import cho_solve_banded
        f = self._factor()
        nxn = len(self.mesh.nodes)
        if "lu" in f:
            return self.S @ f["lu"].solve(self.B.toarray())
        Bx = (self.S @ self.B).toarray()  # (nodes, nodes): the nodal mass of the free surface dofs
        sd = self.surface_dofs  # (a midpoint column's surface dof is never fixed: only the end columns are)
        j0, ce, nc = f["j0"], f["ce"], f["nc"]
        ne = ce.shape[0]
        rhs = np.zeros((nc, nxn))
        ok = sd[0::2] >= 0
        rhs[f["cpos"][sd[0::2][ok]]] = Bx[0::2][ok]
        bm = Bx[1::2]  # (ne, nodes): the midpoint nodes' loads
        # the midpoint surface rows of Kmm^-1 Kme, (ne, condensed) sparse: the midpoints' share of
        # the condensed loads (X^T F_m) and the midpoints' surface values from the condensed solution
        live = ce >= 0
        xs = sp.csr_matrix((f["X"][:, j0, :][live], (np.nonzero(live)[0], ce[live])), shape=(ne, nc))
        rhs -= xs.T @ bm
        Uc = cho_solve_banded((f["cb"], False), rhs, check_finite=False)
        M = np.zeros((nxn, nxn))
        M[0::2][ok] = Uc[f["cpos"][sd[0::2][ok]]]
        M[1::2] = f["Kinv"][:, j0, j0][:, None] * bm - xs @ Uc
        return M

    def solve(self, p_nodes):
        """Surface displacement at the x nodes under the nodal pressure p (one linear solve); for
        many pressures at once, p (nodes, k) with k >= 8 columns, the surface compliance's product."""
        p = np.asarray(p_nodes, float)
        if p.ndim == 2 and p.shape[1] >= 8:
            return self.compliance() @ p
        return self.S @ self.displacement(p)

    def interpolate(self, values, x):
        """P2 interpolation of nodal values (on self.mesh.nodes) at points x."""
        return p2_interpolate(self.mesh.edges, values, x)


def p2_interpolate(e, values, x):
    """P2 interpolation of values at the nodes of the elements with edges e (edges and
    midpoints, in order) at points x."""
    x = np.asarray(x, float)
    k = np.clip(np.searchsorted(e, x, side="right") - 1, 0, len(e) - 2)
    t = (x - e[k]) / (e[k + 1] - e[k])
    n0, n1, n2 = 2 * (1 - t) * (0.5 - t), 4 * t * (1 - t), 2 * t * (t - 0.5)
    v = np.asarray(values)
    return n0 * v[2 * k] + n1 * v[2 * k + 1] + n2 * v[2 * k + 2]


# ------------------------------------------------------------------ finite width: the cross-section
#: a no-slip side wall's flux deficit, a strip c h wide: ehd_reduced.side_wall's C_NO_SLIP, c(0), the
#: 3D film's own (under this name for ehd_reduced.extended)
C_SIDE_WALL = C_NO_SLIP


_SECTIONS: dict = {}  # (nu, sides, degree, end_fraction, h_max, k) -> the shape (_Shape) of r = R_STEP**k
R_STEP = 10.0 ** (1.0 / 24.0)  # the thickness ratios at which sections are solved (24 per decade)
SECTION_END_FRACTION = 0.05  # the sections' meshes (CrossSection's defaults)
SECTION_H_MAX = 0.05


class _Shape:
    """A solved section kept for reuse: its mesh's edges and its shape at the P2 nodes (the
    layer itself, with its matrices and factorisation, is dropped: a few MB each)."""

    def __init__(self, edges, values):
        self.edges, self.values = edges, values

    def at(self, z):
        return p2_interpolate(self.edges, self.values, z)


def section_shape(k, nu, sides, degree, end_fraction=SECTION_END_FRACTION, h_max=SECTION_H_MAX):
    """The section of thickness ratio r = R_STEP**k solved directly: (edges, shape at the P2 nodes)."""
    r = R_STEP ** k
    lay = Layer(lambda z: r + 0 * z, kappa=1.0, nu=nu, ends=sides, degree=degree, h_max=h_max,
                end_fraction=end_fraction)
    return lay.mesh.edges, lay.solve(np.ones(len(lay.mesh.nodes))) / r


def _section_entries(ks, nu, sides, degree, end_fraction, h_max):
    """The sections r = R_STEP**k for k in ks (kept in _SECTIONS); the missing ones solved together
    (:func:`section_shapes`)."""
    keys = {k: (nu, sides, degree, end_fraction, h_max, k) for k in ks}
    missing = [k for k in ks if keys[k] not in _SECTIONS]
    if missing:
        if sides == "rollers":  # plane strain across (s = 1): the layer itself
            got = [section_shape(k, nu, sides, degree, end_fraction, h_max) for k in missing]
        else:
            got = section_shapes(missing, nu, sides, degree, end_fraction, h_max)
        for k, (edges, values) in zip(missing, got):
            _SECTIONS[keys[k]] = _Shape(edges, values)
    return [_SECTIONS[keys[k]] for k in ks]


def section_shapes(ks, nu, sides, degree, end_fraction=SECTION_END_FRACTION, h_max=SECTION_H_MAX):
    """The sections r = R_STEP**k, k in ks, with free or clamped sides, solved together: the
    discretisation of :func:`section_shape` (the :class:`Layer` of uniform thickness r on
    [-1, 1], ``degree`` across, the mesh of :func:`element_edges`), solved by static condensation
    of each element's midpoint column and a block-tridiagonal (Thomas) elimination over the
    element edges' columns, vectorised over the elements of all the sections and over the
    sections: the same shapes to rounding (tests/test_reduced_layer.py: within 1e-9 of their max,
    1e-8 for tall free sections at nu = 0.499), 1.4 ms a section (61 at once, this 2-core
    machine under load) against 6.4 ms with :func:`section_shape` and 30 ms with the former Layer.
    Returns [(edges, shape at the P2 nodes)] in the order of ks."""
    if sides not in ("free", "clamped"):
        raise ValueError(f"section_shapes takes free or clamped sides; got {sides!r}")
    if not (isinstance(degree, int) and 2 <= degree <= 16):  # the Layer's own range (section_shape)
        raise ValueError(f"degree must be an integer in [2, 16]; got {degree!r}")
    q = degree
    lam, g = moduli(nu)
    c11 = lam + 2 * g
    ref = _reference(q)
    nl = 3 * (q + 1)
    wx = ref["wx"]
    X0 = np.tensordot(wx, ref["XX"][:4], 1).reshape(nl, nl)  # sum_i wx_i PP_i
    Y0 = np.tensordot(wx, ref["RR"], 1).reshape(nl, nl)
    C0 = np.tensordot(wx, ref["XY"][:4], 1).reshape(nl, nl)
    Z = np.zeros((nl, nl))
    # ke(rho) = E1 / rho + rho E2 + E3 for an element h = rho r wide (uniform thickness r)
    E = np.stack([np.block([[c11 * X0, Z], [Z, g * X0]]), np.block([[g * Y0, Z], [Z, c11 * Y0]]),
                  np.block([[Z, lam * C0 + g * C0.T], [lam * C0.T + g * C0, Z]])])
    # the free dofs of a column (the platform's level q fixed): (comp, level) -> local index
    cols = [np.array([cp * nl + c * (q + 1) + j for cp in (0, 1) for j in range(q)]) for c in range(3)]
    mid, edg = cols[1], np.concatenate([cols[0], cols[2]])
    b = 2 * q  # dofs per column
    v0 = q  # the surface v dof's place in a column
    Emm = E[:, mid[:, None], mid[None, :]].reshape(3, -1)
    Eme = E[:, mid[:, None], edg[None, :]].reshape(3, -1)
    Eee = E[:, edg[:, None], edg[None, :]].reshape(3, -1)
    Tm = np.concatenate([-np.ones(q), np.ones(q)])  # the mirror z -> -z on a column's dofs: u -> -u
    meshes, rs, ne, nh = [], [], [], []
    for k in ks:
        r = R_STEP ** k
        e = element_edges(1.0, r, r, h_max=h_max, end_fraction=end_fraction)
        meshes.append(e)
        rs.append(r)
        ne.append(len(e) - 1)
        nh.append((len(e) - 1 + 1) // 2)  # the left half's elements (with the middle one when ne is odd)
    # the sections are symmetric about z = 0 (their meshes to rounding): the left half is solved, folded
    # at the middle column (ne even: u = 0 there, half its stiffness and load) or the middle element
    # (ne odd: its right column is its left one mirrored)
    ne, nh = np.array(ne), np.array(nh)
    h = np.concatenate([np.diff(e)[:n] for e, n in zip(meshes, nh)])
    rho = h / np.repeat(rs, nh)
    # an element's matrices depend on rho = h / r alone, and the ramps' elements have the same rho in
    # every section (0.05 x 1.2^j, end_fraction x growth^j): each distinct rho (to 1e-12) once
    _, first, inv = np.unique(np.round(np.log(rho) * 1e12), return_index=True, return_inverse=True)
    ru = rho[first]
    coef = np.stack([1.0 / ru, ru, np.ones_like(ru)], 1)  # (n_distinct, 3)
    nu_ = len(ru)
    Kmm = (coef @ Emm).reshape(nu_, b, b)
    Kme = (coef @ Eme).reshape(nu_, b, 2 * b)
    Kee = (coef @ Eee).reshape(nu_, 2 * b, 2 * b)
    Kinv = np.linalg.inv(Kmm)
    X = Kinv @ Kme
    Sch = Kee - np.transpose(Kme, (0, 2, 1)) @ X
    inv = inv.ravel()
    fm = 2.0 * h / 3.0  # the uniform pressure's load on the midpoint column's surface dof
    xv = X[inv, v0, :]  # (n_el, 2 b): the surface row of X = Kmm^-1 Kme
    red = xv * fm[:, None]  # X^T f_m
    # block-tridiagonal systems over the half's edge columns 0 .. ne // 2, padded to the longest
    ns = len(ks)
    cm = ne // 2  # the last column of the half
    nc = int(cm.max()) + 1
    sec = np.repeat(np.arange(ns), nh)
    el = np.arange(len(h)) - np.repeat(np.concatenate([[0], np.cumsum(nh)[:-1]]), nh)  # element in its section
    odd = (ne % 2 == 1)
    midel = odd[sec] & (el == cm[sec])  # the middle element of an odd section
    # the column blocks, gathered per column from the distinct elements' Schur complements: D_c =
    # left[c] + right[c] (the element to the column's right, its left block; the element to its left,
    # its right block), O_c the coupling to column c + 1; extra entries: 0, the identity, and the
    # middle columns' folded blocks
    nd = len(ru)
    ll, rr, lr = Sch[:, :b, :b], Sch[:, b:, b:], Sch[:, :b, b:]
    eye = np.eye(b)
    ZERO, EYE = nd, nd + 1
    se = np.flatnonzero(~odd)  # sections whose middle column is an edge column: u = 0 there
    sm = np.flatnonzero(odd)  # sections whose middle element is folded
    pu, pv = np.zeros(b), np.ones(b)
    pu[:q], pv[:q] = 1.0, 0.0
    first_el = np.concatenate([[0], np.cumsum(nh)[:-1]])
    mid_u = inv[first_el[sm] + cm[sm]]  # the middle elements' distinct ids
    last_u = inv[first_el[se] + cm[se] - 1]  # the element left of an even section's middle column
    Lb = np.concatenate([ll, np.zeros((1, b, b)), eye[None], ll[mid_u] + lr[mid_u] * Tm, np.zeros((len(se), b, b))])
    Rb = np.concatenate([rr, np.zeros((1, b, b)), np.zeros((1, b, b)), np.zeros((len(sm), b, b)),
                         rr[last_u] * pv[:, None] * pv[None, :] + np.diag(pu)[None]])
    Ob = np.concatenate([lr, np.zeros((1, b, b)), np.zeros((1, b, b)), np.zeros((len(sm), b, b)),
                         lr[last_u] * pv[None, :]])
    iL = np.full((ns, nc), EYE)  # padding and fixed columns: D = I
    iR = np.full((ns, nc), ZERO)
    iO = np.full((ns, nc), ZERO)
    F = np.zeros((ns, nc, b))
    for i in range(ns):
        c, n = int(cm[i]), int(nh[i])
        ids = inv[first_el[i]:first_el[i] + n]
        hh = h[first_el[i]:first_el[i] + n]
        rd = red[first_el[i]:first_el[i] + n]
        iL[i, :c] = ids[:c]
        iR[i, 1:c + 1] = ids[:c]
        iO[i, :c] = ids[:c]
        F[i, :c, v0] += hh[:c] / 6.0
        F[i, 1:c + 1, v0] += hh[:c] / 6.0
        F[i, :c] -= rd[:c, :b]
        F[i, 1:c + 1] -= rd[:c, b:]
        if odd[i]:  # the middle element: its right column is the mirror of its left one
            iL[i, c] = EYE + 1 + int(np.searchsorted(sm, i))
            F[i, c, v0] += hh[c] / 6.0
            F[i, c] -= rd[c, :b]
        else:  # the middle column: u = 0 there (its right block carries the identity on u)
            j = EYE + 1 + len(sm) + int(np.searchsorted(se, i))
            iL[i, c], iR[i, c], iO[i, c - 1] = ZERO, j, j
            F[i, c, :q] = 0.0
        if sides == "clamped":
            iL[i, 0], iR[i, 0], iO[i, 0] = EYE, ZERO, ZERO
            F[i, 0] = 0.0
    W = np.empty((ns, nc, b, b))
    y = np.empty_like(F)
    for c in range(nc):
        Dc = Lb[iL[:, c]] + Rb[iR[:, c]]
        Fc = F[:, c]
        if c > 0:
            Op = Ob[iO[:, c - 1]]
            Dc -= np.transpose(Op, (0, 2, 1)) @ W[:, c - 1]
            Fc = Fc - np.einsum("sba,sb->sa", Op, y[:, c - 1])
        Wy = np.linalg.solve(Dc, np.concatenate([Ob[iO[:, c]], Fc[:, :, None]], axis=2))
        W[:, c], y[:, c] = Wy[:, :, :b], Wy[:, :, b]
    U = np.empty_like(F)
    U[:, -1] = y[:, -1]
    for c in range(nc - 2, -1, -1):
        U[:, c] = y[:, c] - np.einsum("sab,sb->sa", W[:, c], U[:, c + 1])
    right = U[sec, np.minimum(el + 1, nc - 1)]
    right[midel] = Tm * U[sm, cm[sm]]
    Ue = np.concatenate([U[sec, el], right], 1)  # (n_el, 2 b): each element's edge columns
    um_v = fm * Kinv[inv, v0, v0] - np.einsum("ea,ea->e", xv, Ue)  # the midpoint column's surface dof
    starts = np.concatenate([[0], np.cumsum(nh)])
    out = []
    for i in range(ns):
        w = np.empty(ne[i] + 1)  # nodes 0 .. ne (the middle node)
        w[0::2] = U[i, :len(w[0::2]), v0]
        w[1::2] = um_v[starts[i]:starts[i + 1]][:len(w[1::2])]
        out.append((meshes[i], np.concatenate([w, w[-2::-1]]) / rs[i]))
    return out


class CrossSection:
    """The layer's cross-section at finite half-width W: the span-wise shape of its surface
    displacement under a uniform pressure, s(z; r) = u(z) / u_plane-strain, r = Delta / W,
    for side faces z = +-W free, clamped (bonded) or on rollers (u_z = 0: plane strain, s = 1).

    Each shape is the plane-strain layer of :class:`Layer` turned through a right angle
    (the cross-section of a layer that is slender in x deforms in plane strain in (y, z)),
    solved for r on the fixed geometric grid R_STEP^k that covers ``r_range`` (solved once per
    material and kept, so that other layers reuse them) and interpolated linearly in log r;
    the span-wise points ``z`` (on [-1, 1], units of W) and their quadrature weights for the
    average over the width are those of the thinnest section's mesh.

    The missing sections are solved together (:func:`section_shapes`: the same
    discretisation, condensed and vectorised over the sections, with free or clamped sides),
    the same shapes to rounding.
    """

    def __init__(self, r_range, *, nu, sides="free", degree=8, end_fraction=SECTION_END_FRACTION, h_max=SECTION_H_MAX,
                 quad_fraction=0.25, quad_h=0.1):
        if sides not in SIDES:
            raise ValueError(f"sides must be one of {', '.join(map(repr, SIDES))}; got {sides!r}")
        lo, hi = float(min(r_range)), float(max(r_range))
        if not (lo > 0 and np.isfinite(hi)):
            raise ValueError(f"the section's thickness ratios must be finite and > 0; got {r_range!r}")
        k0 = int(math.floor(math.log(lo) / math.log(R_STEP) + 1e-9))
        k1 = max(k0 + 1, int(math.ceil(math.log(hi) / math.log(R_STEP) - 1e-9)))
        ks = range(k0, k1 + 1)
        self.r = R_STEP ** np.arange(k0, k1 + 1, dtype=float)
        self.nu, self.sides = nu, sides
        entries = _section_entries(list(ks), nu, sides, degree, end_fraction, h_max)
        # the span-wise quadrature of the width average: P2 (Simpson) on a mesh graded to the
        # sides at ``quad_fraction`` of the thinnest section's thickness
        e = element_edges(1.0, self.r[0], self.r[0], h_max=quad_h, end_fraction=quad_fraction)
        z = p2_nodes(e)
        self.z = 0.5 * (z - z[::-1])  # exactly symmetric
        wts = np.zeros(len(z))
        h = np.diff(e)
        wts[0:-1:2] += h / 6
        wts[1::2] += 4 * h / 6
        wts[2::2] += h / 6
        self.weights = wts / 2.0  # the average over [-1, 1]
        self.mid = int(np.argmin(np.abs(self.z)))
        self._entries = entries
        self.shapes = np.array([e.at(self.z) for e in entries])  # (n_r, n_z)

    def shape_at(self, r, z):
        """s at arbitrary span-wise points z (in [-1, 1]) for one thickness ratio r (each solved
        section's own P2 interpolation, linear in log r between them)."""
        z = np.asarray(z, float)
        lr = math.log(min(max(float(r), self.r[0]), self.r[-1]))
        g = np.log(self.r)
        k = int(np.clip(np.searchsorted(g, lr) - 1, 0, len(g) - 2))
        t = (lr - g[k]) / (g[k + 1] - g[k])
        return (1 - t) * self._entries[k].at(z) + t * self._entries[k + 1].at(z)

    def mid_shape(self, r):
        """s(0) for each thickness ratio in r (the midplane column of :meth:`shape`, alone)."""
        lr = np.log(np.clip(np.asarray(r, float), self.r[0], self.r[-1]))
        g = np.log(self.r)
        k = np.clip(np.searchsorted(g, lr) - 1, 0, len(g) - 2)
        t = (lr - g[k]) / (g[k + 1] - g[k])
        col = self.shapes[:, self.mid]
        return (1 - t) * col[k] + t * col[k + 1]

    def shape(self, r):
        """s(z) at the section points for each thickness ratio in r: (len(r), len(z))."""
        lr = np.log(np.clip(np.asarray(r, float), self.r[0], self.r[-1]))
        g = np.log(self.r)
        k = np.clip(np.searchsorted(g, lr) - 1, 0, len(g) - 2)
        t = ((lr - g[k]) / (g[k + 1] - g[k]))[:, None]
        return (1 - t) * self.shapes[k] + t * self.shapes[k + 1]


# ------------------------------------------------------------------ the film on the layer
def _film_f(g, bb):
    """-dp/dx of the film (lubrication with Navier slip bb = b/H) and its derivative in g."""
    f = -model.dpdx_of_gap(g, bb)
    fg = f * (1.0 / (g + bb) - 3.0 / g - 1.0 / (g + 4.0 * bb))
    return f, fg


def width_conductance(g, bb, weights, side_wall):
    """The film's conductance averaged over the width, less the no-slip side walls' deficit:
    sum_k w_k c(g_k) - side_wall g_e c(g_e), c(g) = g^3 (g + 4 bb) / (g + bb), g of shape
    (points, span) with the side wall last, ``side_wall`` = C_NO_SLIP / (W / H). Returns
    (conductance, c, dc/dg)."""
    g2 = g * g
    if not np.any(bb):  # no slip: c = g^3 (the general form below costs three times more)
        c = g2 * g
        dc = 3.0 * g2
    else:
        c = g2 * g * (g + 4 * bb) / (g + bb)
        dc = c * (3 / g + 1 / (g + 4 * bb) - 1 / (g + bb))
    return c @ weights - side_wall * g[:, -1] * c[:, -1], c, dc


class FilmRangeError(ChannelClosedError):
    """The film leaves its model's range at x (a gap at the side wall comparable with the width):
    a ChannelClosedError for the Newton line search, which steps back from it, with its own message."""

    def __init__(self, x, detail):
        self.x = float(x)
        ValueError.__init__(self, f"at x = {self.x:.6g}: {detail}")


@dataclass(frozen=True)
class CoupledSolution:
    """The film + layer solution at the layer's x nodes (see :func:`coupled`)."""

    nodes: np.ndarray
    p: np.ndarray
    w: np.ndarray  # (kappa / beta) x surface displacement: Winkler's xi p
    gap: np.ndarray
    newton_iterations: int
    residual: float
    layer: "Layer"


def coupled(layer: Layer, bb, *, a_w: float, p0_bar: float, p_guess=None, tol=1e-11, max_iter=50,
            section: CrossSection | None = None, delta=None, width_over_H=None):
    """Solve the film on the layer: p' = -12 (g + bb) / (g^3 (g + 4 bb)), p(1/kappa) = p0_bar,
    g = 1 + a_w u(x, 0) with u the layer's surface displacement under p (``layer``).

    One system for the nodal pressures and the layer's displacements, solved by Newton's
    method with backtracking; its unknowns are ordered node by node along x, so that the
    Jacobian is banded (LAPACK's banded LU). The film equation is integrated exactly
    between neighbouring nodes (4-point Gauss on each half element, on the P2 surface
    displacement), so that p is the film's pressure for the discrete gap;
    ``a_w`` = (phi0 / gamma) (kappa / beta). ``tol``: on max |residual| of the film rows
    relative to max(1, max |p|).

    Finite width (``section``, with ``delta`` the thickness callable over the half-width and
    ``width_over_H`` = W / H): the surface moves by w(x) s(z; Delta(x) / W) across the span,
    and the film's flux is its conductance g^3 (g + 4 bb) / (g + bb) averaged over the
    width, less the no-slip side walls' deficit (a strip C_NO_SLIP g H wide at each wall).
    """
    from scipy.linalg import solve_banded

    from .errors import ConvergenceError

    nodes = layer.mesh.nodes
    e = layer.mesh.edges
    ne = len(e) - 1
    nxn = len(nodes)
    nf = len(layer.free)
    bd = layer.band()
    pos, lo, up = bd["pos"], bd["lo"], bd["up"]
    surf = layer.surface_dofs  # free index of the surface v dof above each node (-1: fixed)
    # quadrature on the 2 ne sub-intervals [x_i, x_{i+1}]
    tq, wq = _gauss01(4)
    t = np.concatenate([0.5 * tq, 0.5 + 0.5 * tq])
    N = _lagrange(np.array([0.0, 0.5, 1.0]), t)[0]  # (8, 3): the P2 shape functions at them
    h = np.diff(e)
    xq = e[:-1, None] + h[:, None] * t[None, :]
    bq = np.broadcast_to(np.asarray(bb(xq.ravel()), float).reshape(ne, 8) if callable(bb) else float(bb), (ne, 8))
    wts = 0.5 * h[:, None] * np.concatenate([wq, wq])[None, :]
    el = bd["el"]

    def surface(U):
        w = np.zeros(nxn)
        ok = surf >= 0
        w[ok] = U[surf[ok]]
        return w

    if section is not None:
        sq = section.shape(np.asarray(delta(xq.ravel()), float))  # (ne * 8, nz)
        om = section.weights
        edge = C_NO_SLIP / float(width_over_H)

    def flux(wq):
        """-dp/dx at the quadrature points and its derivative in the surface displacement w."""
        if section is None:
            g = 1.0 + a_w * wq
            if not np.all(g > 0):
                k = np.unravel_index(np.argmin(g), g.shape)
                raise ChannelClosedError(float(xq[k]), "extended layer model")
            f, fg = _film_f(g, bq)
            return f, fg * a_w
        g = 1.0 + a_w * wq.reshape(-1, 1) * sq
        if not np.all(g > 0):
            k = np.unravel_index(np.argmin(g), g.shape)
            raise ChannelClosedError(float(xq.ravel()[k[0]]), "extended layer model (across the width)")
        cond, c, dc = width_conductance(g, bq.reshape(-1, 1), om, edge)
        ge, ce, dce = g[:, -1], c[:, -1], dc[:, -1]
        if not np.all(cond > 0):
            k = int(np.argmin(cond))
            raise FilmRangeError(float(xq.ravel()[k]), (
                f"the gap at the side wall, {ge[k]:.4g} H, is not small against the half-width "
                f"({float(width_over_H):.4g} H): the side walls' strip {C_NO_SLIP:.3g} g H takes the whole flux; "
                "the layer deforms beyond the film model's range (a thin film in a wide channel)"))
        dcond = a_w * ((dc * sq) @ om - edge * (ce + ge * dce) * sq[:, -1])
        f = 12.0 / cond
        return f.reshape(ne, 8), (-f / cond * dcond).reshape(ne, 8)

    def film(w_nodes):
        f, fw_ = flux(w_nodes[el] @ N.T)
        fw = f * wts
        I = np.stack([fw[:, :4].sum(1), fw[:, 4:].sum(1)], 1).ravel()
        dI = np.stack([(fw_[:, :4, None] * wts[:, :4, None] * N[None, :4, :]).sum(1),
                       (fw_[:, 4:, None] * wts[:, 4:, None] * N[None, 4:, :]).sum(1)], 1)
        return I, dI

    def residual(p, U):
        I, dI = film(surface(U))
        R = np.empty(nxn + nf)
        R[:nxn - 1] = p[1:] - p[:-1] + I
        R[nxn - 1] = p[-1] - p0_bar
        R[nxn:] = layer.K @ U - layer.B @ p
        return R, dI

    has, flat1, ab0 = bd["has"], bd["flat1"], bd["ab0"]
    p = np.full(nxn, float(p0_bar)) if p_guess is None else np.asarray(p_guess, float).copy()
    # the layer under the guessed pressure, K U = B p, with the layer's own factorisation (made once)
    U = layer.displacement(p)
    R, dI = residual(p, U)
    res = np.inf
    for it in range(1, max_iter + 1):
        if float(np.abs(R[:nxn]).max()) <= tol * max(1.0, float(np.abs(p).max())):
            it -= 1  # converged by the last step (or the guess): round-off leaves a line search nothing to gain
            res = float(np.abs(R[:nxn]).max())
            break
        ab = ab0.copy()
        ab.ravel()[:] += np.bincount(flat1, weights=dI[has], minlength=ab.size)
        dz = solve_banded((lo, up), ab, -_to_pos(R, pos), check_finite=False)
        dz = dz[pos]  # back to unknown order
        dp, dU = dz[:nxn], dz[nxn:]
        res0 = float(np.abs(R[:nxn]).max())
        step = 1.0
        for _ in range(40):
            try:
                Rt, dIt = residual(p + step * dp, U + step * dU)
            except ChannelClosedError:
                step *= 0.5
                continue
            if np.abs(Rt[:nxn]).max() < (1 - 1e-4 * step) * res0 or step < 1e-4:
                break
            step *= 0.5
        else:
            raise ConvergenceError("extended layer model: the Newton step closes the channel at every length")
        p, U, R, dI = p + step * dp, U + step * dU, Rt, dIt
        res = float(np.abs(R[:nxn]).max())
        if not np.isfinite(res):
            raise ConvergenceError("extended layer model: the residual is not finite")
        if res <= tol * max(1.0, float(np.abs(p).max())) and step == 1.0:
            break
    else:
        raise ConvergenceError(f"extended layer model: Newton did not converge in {max_iter} iterations "
                               f"(film residual {res:.3g})")
    w = surface(U)
    mid = 1.0 if section is None else section.mid_shape(np.asarray(delta(nodes), float))
    return CoupledSolution(nodes, p, w, 1.0 + a_w * w * mid, it, res, layer)


def _to_pos(R, pos):
    out = np.empty_like(R)
    out[pos] = R
    return out


# ------------------------------------------------------------------ the film across the span
class SpanFilm:
    """The film's Reynolds equation over the channel's plane (x, z), on a frozen gap:

        d/dx (c dp/dx) + (1 / W^2) d/dzeta (c dp/dzeta) = 0,   c = g^3 (g + 4 bb) / (g + bb),

    zeta = z / W in [0, 1] (the half-width, symmetric about the midplane), x in units of x_c
    and W = W / x_c; p uniform at the inlet (the reference's inlet traction) and at the outlet,
    no flux through the side wall zeta = 1 or the midplane. The width-averaged film
    (:func:`coupled`) is its limit of a span-wise conductance that is infinite: the pressure
    uniform across the span. The side walls' no-slip deficit (a strip C_NO_SLIP g_e H wide)
    is taken from the outermost columns' x conductance.

    Finite volumes on the tensor grid of the x nodes and the span-wise points ``zeta``
    (cell faces half-way between points; two-point fluxes with the mean conductance of the
    face's points): second order on a smooth grid. ``pressure(c)`` returns p - p_out with unit
    mean flux, -mean_zeta(c dp/dx) / 12 = 1 (the film's scaling; the flux taken from the film's
    dissipation, sum of k (dp)^2 over the faces, which equals it for the discrete solution and is
    insensitive to a solve's rounding to first order).
    """

    def __init__(self, x, zeta, W, side_wall=0.0):
        self.x, self.zeta = np.asarray(x, float), np.asarray(zeta, float)
        if not (np.all(np.diff(self.x) > 0) and np.all(np.diff(self.zeta) > 0)):
            raise ValueError("SpanFilm needs increasing x and zeta points")
        self.W, self.side_wall = float(W), float(side_wall)
        nx, nz = len(self.x), len(self.zeta)
        dx, dz = np.diff(self.x), np.diff(self.zeta)
        self.wz = np.zeros(nz)
        self.wz[:-1] += dz / 2
        self.wz[1:] += dz / 2
        self.wz[0] += self.zeta[0]
        self.wz[-1] += 1.0 - self.zeta[-1]
        self.wx = np.zeros(nx)
        self.wx[:-1] += dx / 2
        self.wx[1:] += dx / 2
        self.dx, self.dz = dx, dz
        self.shape = (nx, nz)

    def column_widths(self, g_edge):
        """The columns' widths in the x flux, (nx, nz): the control widths less the side walls'
        strip side_wall g_e, taken from the outermost columns inwards."""
        wz = np.broadcast_to(self.wz, self.shape).copy()
        strip = self.side_wall * np.asarray(g_edge, float)
        for j in range(self.shape[1] - 1, -1, -1):
            if not np.any(strip > 0):
                break
            take = np.minimum(wz[:, j], strip)
            wz[:, j] -= take
            strip = strip - take
        return wz

    #: a solve by conjugate gradients preconditioned with the last factorisation stops at a residual
    #: of PCG_TOL of the right-hand side's (2-norm); one that needs more than REFACTOR_AFTER iterations
    #: makes the next solves factorise afresh
    PCG_TOL = 1e-13
    PCG_MAX = 30
    REFACTOR_AFTER = 8

    def pressure(self, c, g_edge):
        """p - p_out on the grid, (nx, nz), for the conductance c (nx, nz) and the gap at the
        side wall g_edge (nx): the linear film with unit mean flux. The interior unknowns,
        ordered span-wise fastest, make a symmetric positive definite matrix of half-bandwidth
        nz: the first solve factorises it (LAPACK's banded Cholesky) and the following ones
        (the fixed point's next conductances) solve by conjugate gradients preconditioned with
        that factorisation, scaled by the ratio of the diagonals (a few back-substitutions
        instead of a factorisation), to PCG_TOL; a solve that needs more than REFACTOR_AFTER
        iterations makes the next one factorise its own matrix."""
        from scipy.linalg.lapack import dpbtrf, dpbtrs
        nx, nz = self.shape
        wz = self.column_widths(g_edge)
        kx = 0.5 * (c[:-1] * wz[:-1] + c[1:] * wz[1:]) / self.dx[:, None]  # (nx - 1, nz): faces i | i + 1
        kz = 0.5 * (c[:, :-1] + c[:, 1:]) * self.wx[:, None] / self.dz[None, :] / self.W ** 2  # (nx, nz - 1)
        ni = nx - 2  # interior x rows 1 .. nx - 2; p = 1 at the inlet row, 0 at the outlet row
        diag = kx[:-1] + kx[1:]
        diag[:, 1:] += kz[1:-1]
        diag[:, :-1] += kz[1:-1]
        rhs = np.zeros((ni, nz))
        rhs[0] = kx[0]  # the inlet row's p = 1
        rhs = rhs.ravel()
        fac = getattr(self, "_fac", None)
        sol = None
        if fac is not None:
            sol, its = self._pcg(fac, diag, kx[1:-1], kz[1:-1], rhs)
            if sol is None or its > self.REFACTOR_AFTER:
                self._fac = None
        if sol is None:
            ab = np.zeros((nz + 1, ni * nz), order="F")  # LAPACK's column-major band, filled in place
            ab[nz] = diag.ravel()
            z1 = np.zeros((ni, nz))
            z1[:, 1:] = -kz[1:-1]  # (i, j - 1) -- (i, j), stored at the column of the later one
            ab[nz - 1] = z1.ravel()
            x1 = np.zeros((ni, nz))
            x1[1:] = -kx[1:-1]  # (i - 1, j) -- (i, j)
            ab[0] = x1.ravel()
            cb, info = dpbtrf(ab, lower=0, overwrite_ab=1)  # LAPACK's, as cholesky_banded (without its copies)
            if info != 0:
                raise np.linalg.LinAlgError(f"the span film's matrix is not positive definite (dpbtrf info {info})")
            sol, info = dpbtrs(cb, rhs, lower=0)
            if info != 0:
                raise np.linalg.LinAlgError(f"the span film's banded solve failed (dpbtrs info {info})")
            self._fac = (cb, diag.ravel().copy())
        self._last = sol
        p = np.zeros((nx, nz))
        p[0] = 1.0
        p[1:-1] = sol.reshape(ni, nz)
        # the mean flux by the dissipation, sum of k (dp)^2 over the faces = flux x (p_in - p_out): equal
        # to the mean of the faces' fluxes for the exact solution, and only second order in a solve's
        # error (the faces' fluxes are first order in it, amplified by the differences)
        dpx, dpz = p[:-1] - p[1:], p[:, :-1] - p[:, 1:]
        flux = (float(np.multiply(kx * dpx, dpx).sum()) + float(np.multiply(kz * dpz, dpz).sum())) / 12.0
        return p / flux

    def _pcg(self, fac, diag, kxi, kzi, rhs):
        """The interior system by conjugate gradients, preconditioned by the kept factorisation
        (scaled by sqrt(diag_kept / diag)), from the last solution: (solution, iterations), or
        (None, iterations) when its residual does not reach PCG_TOL of the right-hand side's in
        PCG_MAX iterations."""
        from scipy.linalg.lapack import dpbtrs
        cb, d0 = fac
        ni, nz = diag.shape
        dg = diag.ravel()
        sc = np.sqrt(d0 / dg)

        def A(u):
            u = u.reshape(ni, nz)
            out = diag * u
            out[:, 1:] -= kzi * u[:, :-1]
            out[:, :-1] -= kzi * u[:, 1:]
            out[1:] -= kxi * u[:-1]
            out[:-1] -= kxi * u[1:]
            return out.ravel()

        def M(r):  # LAPACK's banded Cholesky solve on the kept (column-major) factor, as cho_solve_banded
            return sc * dpbtrs(cb, sc * r, lower=0)[0]

        def dot(a, b):  # a ufunc reduction: BLAS's ddot runs threads on vectors this long (slow under load)
            return float(np.multiply(a, b).sum())

        x = self._last.copy()
        r = rhs - A(x)
        stop = (self.PCG_TOL ** 2) * dot(rhs, rhs)
        if dot(r, r) <= stop:
            return x, 0
        z = M(r)
        pdir = z.copy()
        rz = dot(r, z)
        for it in range(1, self.PCG_MAX + 1):
            Ap = A(pdir)
            alpha = rz / dot(pdir, Ap)
            x += alpha * pdir
            r -= alpha * Ap
            if dot(r, r) <= stop:
                return x, it
            z = M(r)
            rz1 = dot(r, z)
            pdir = z + (rz1 / rz) * pdir
            rz = rz1
        return None, self.PCG_MAX


def span_coupled(layer: Layer, bb, *, a_w: float, p0_bar: float, section: CrossSection, delta, width_over_H: float,
                 W: float, p_start, tol=1e-6, max_iter=60, memory=6):
    """The film across the span (:class:`SpanFilm`) on the layer: each span-wise column of the
    layer surface moves by s(z; Delta / W) times the length-wise layer's response to that
    column's pressure, w(x, z) = (M p(., z))(x) s(z), M the layer's surface compliance.

    The fixed point p = F(p) (F: the film on the gap that p makes) is solved by Anderson
    acceleration from ``p_start`` (the width-averaged film's pressure at the nodes):
    each step is one set of layer solves (the layer's kept LU) and one film solve; an
    extrapolated state that closes the channel is replaced by a shorter damped step from the
    last state that did not (and the mixing restarts there). ``tol``: max |F(p) - p| relative
    to max |p|. Returns (p (nodes, zeta), zeta, steps, first), ``first`` the first step's
    change: how far the averaged film's pressure was from the fixed point.
    """
    nodes = layer.mesh.nodes
    half = section.z >= -1e-12
    zeta = section.z[half]
    S = section.shape(np.asarray(delta(nodes), float))[:, half]
    P, steps, first = film_fixed_point(lambda P: 1.0 + a_w * layer.solve(P) * S, nodes, zeta, W, bb, p0_bar=p0_bar,
                                       width_over_H=width_over_H, p_start=p_start, tol=tol, max_iter=max_iter,
                                       memory=memory, what="extended layer model, film across the span")
    return P, zeta, steps, first


def film_fixed_point(gap, x, zeta, W, bb, *, p0_bar: float, width_over_H: float, p_start,
                     tol=1e-6, max_iter=60, memory=6, what="film across the span"):
    """The film across the span (:class:`SpanFilm` on the grid x times zeta, side walls' deficit
    included) on a layer whose gap is ``gap(P)`` (x, zeta) under the pressure P there: the fixed
    point P = p0_bar + film(gap(P)) by :func:`anderson`, from ``p_start`` at x, uniform across
    the span. Returns (P, steps, first change)."""
    BB = np.broadcast_to(np.asarray(bb(x), float) if callable(bb) else float(bb), np.shape(x))[:, None]
    film = SpanFilm(x, zeta, W, side_wall=C_NO_SLIP / float(width_over_H))

    def F(P):
        g = gap(P)
        if not np.all(g > 0):
            i, _ = np.unravel_index(np.argmin(g), g.shape)
            raise ChannelClosedError(float(x[i]), what)
        c = g * g * g * (g + 4 * BB) / (g + BB)
        return p0_bar + film.pressure(c, g[:, -1])

    P0 = np.repeat(np.asarray(p_start, float)[:, None], len(zeta), 1)
    return anderson(F, P0, tol=tol, max_iter=max_iter, memory=memory, what=what)


def anderson(F, P0, *, tol=1e-6, max_iter=60, memory=6, what="fixed point"):
    """The fixed point P = F(P) by Anderson mixing (Walker & Ni 2011, the "type II" form, mixing
    0.5, ``memory`` steps) from P0; a state whose F raises ChannelClosedError is replaced by a
    shorter damped step from the last state that did not (the mixing restarts there). ``tol``:
    max |F(P) - P| relative to max(1, max |P0|). Returns (P, steps, first change)."""
    from .errors import ConvergenceError
    scale = max(1.0, float(np.abs(P0).max()))
    X, R = [], []
    x = np.asarray(P0, float).ravel().copy()
    good = None  # (state, its residual) of the last state whose film was solved
    first = None
    change = np.inf
    for it in range(1, max_iter + 1):
        damping = 0.5
        while True:
            try:
                f = F(x.reshape(P0.shape)).ravel() - x
                break
            except ChannelClosedError:
                if good is None or damping < 1e-3:
                    raise
                damping *= 0.5
                X, R = [], []
                x = good[0] + damping * good[1]
        change = float(np.abs(f).max()) / scale
        first = change if first is None else first
        if change <= tol:
            return x.reshape(P0.shape), it - 1, first
        good = (x.copy(), f)
        X.append(x.copy())
        R.append(f)
        X, R = X[-memory - 1:], R[-memory - 1:]
        if len(R) > 1:
            dR = np.array([R[i + 1] - R[i] for i in range(len(R) - 1)]).T
            dX = np.array([X[i + 1] - X[i] for i in range(len(X) - 1)]).T
            gam = np.linalg.lstsq(dR, f, rcond=None)[0]
            x = x + 0.5 * f - (dX + 0.5 * dR) @ gam
        else:
            x = x + 0.5 * f
        if not np.all(np.isfinite(x)):
            raise ConvergenceError(f"{what}: a non-finite pressure after {it} fixed-point steps "
                                   f"(last change {change:.3g} of max p)")
    raise ConvergenceError(f"{what}: the fixed point did not converge in {max_iter} steps "
                           f"(last change {change:.3g} of max p)")


def clear_caches():
    """Forget the cross-sections' shapes kept for reuse (the layers' reference tensors and bases,
    independent of the material, are kept): a cold start for a benchmark."""
    _SECTIONS.clear()
