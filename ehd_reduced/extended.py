"""The forward problem with the extended layer: plane-strain elasticity of the whole layer
(its thickness, compressibility and end conditions) and, at finite width, its cross-section.

``solve(..., layer="extended", nu=..., beta=...)`` lands here (see :func:`solve_extended`);
the mechanics are in :mod:`ehd_reduced.layer`. The film is the paper's (lubrication with
Navier slip); the layer replaces Winkler's u = Delta p / (lambda + 2 G) by the layer's
elastic response to the whole pressure field p(x):

* 2D (``width=inf``): the layer as plane-strain elasticity on its own domain, bonded to the
  platform, ends on rollers (the scenes' default), free or clamped;
* finite half-width W (``width`` = W / L): in addition the surface moves by w(x) s(z) across
  the span, s the cross-section's shape under a uniform load (sides free, clamped or on
  rollers), and the film's flux is the conductance averaged across the width, less the
  no-slip side walls' deficit; the gap reported is the midplane's, z = 0.

* ``film="span"`` (finite width): the film's Reynolds equation over the channel's plane
  instead of the pressure uniform across the span: the flow between the bulged side strips
  and the middle (:func:`ehd_reduced.layer.span_coupled`).

The inverse problems: :func:`inverse_b_extended` (the layer for a target gap, iterated from
the paper's design) and :func:`inverse_a_extended` (the slip for a target gap on a given
layer: direct, the layer being linear). Inverse C has nothing of the layer in it (the bottom
shear of a slip on a known gap), so it is the paper's for either layer model.

What it leaves out (and what that is worth, measured against the 2D and 3D references in
``validation/report.md``): the fluid's shear on the layer (~1e-4 of the gap); the coupling of
the cross-section's and the length-wise responses beyond their product, which matters where
the layer is thick against x_c and free at its sides (fig6a's layer, up to 9.2 mm = 0.9 x_c
thick, at W = L: the product's midplane compliance under a uniform load is 9.5 % below a 3D
elasticity solve of the same layer at x = 0, ``ehd3d layer-check``; ``layer_3d=True`` solves
the layer as one 3D body instead, :mod:`ehd_reduced.layer3d`); and, with the default averaged film, the film's span-wise pressure variation.
"""
from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field

import numpy as np

from . import _validate as v
from . import layer as ly
from . import memory, model
from ._coef import coefficient
from .errors import ChannelClosedError, ConvergenceError
from .forward import ForwardResult

LAYER_MODELS = ("winkler", "extended")
FILMS = ("averaged", "span")  # at finite width: p uniform across the span, or the film's Reynolds equation over (x, z)


@dataclass(frozen=True)
class ExtendedResult(ForwardResult):
    """A :class:`ForwardResult` of the extended layer model; ``gap`` and ``h`` are the
    midplane's (z = 0), ``layer_model`` its settings (nu, ends, width, sides, degree, nodes).
    ``error_estimate`` is the largest change of p against the same solve on a mesh of half
    the resolution (x and thickness): an upper estimate of the discretisation error."""

    layer_model: dict = field(default_factory=dict)
    gap_fn: object = field(default=None, repr=False, compare=False)

    def gap_at(self, x) -> np.ndarray:
        return self.gap_fn(np.asarray(x, dtype=float))


@functools.lru_cache(maxsize=32)
def cross_section(r_lo, r_hi, nu, sides, degree):
    return ly.CrossSection((r_lo, r_hi), nu=nu, sides=sides, degree=degree)


_LAYERS: dict = {}


def discrete_layer(delta, kappa, nu, ends, degree, h_max, end_fraction):
    """The discretised layer, reused while the same layer is solved again (flow sweeps, designs):
    keyed by its settings and its thickness at the mesh's nodes."""
    half = 1.0 / kappa
    ends_d = np.asarray(delta(np.array([-half, half])), float)
    edges = ly.element_edges(kappa, float(ends_d[0]), float(ends_d[1]), h_max=h_max, end_fraction=end_fraction)
    nodes = ly.p2_nodes(edges)
    d = np.asarray(delta(nodes), float)
    key = (kappa, nu, ends, degree, h_max, end_fraction, d.tobytes())
    lay = _LAYERS.get(key)
    if lay is None:
        lay = ly.Layer(lambda z: d if np.shape(z) == nodes.shape and np.array_equal(z, nodes) else delta(z),
                       kappa=kappa, nu=nu, ends=ends, degree=degree, edges=edges)
        if len(_LAYERS) >= 4:
            _LAYERS.pop(next(iter(_LAYERS)))
        _LAYERS[key] = lay
    return lay


def default_mesh(ends):
    """(degree, h_max, end_fraction) that hold the layer to ~3e-4 of the max gap (measured against
    meshes 8x finer on the paper's cases): rollers need little; free and clamped ends have a
    stress singularity at the platform corner and need a graded, higher-order mesh."""
    return (4, 0.1, 0.25) if ends == "rollers" else (8, 0.05, 0.05)


_LAYERS_3D: dict = {}


def clear_caches():
    """Forget the discretised layers, 3D layers and cross-sections kept for reuse (a cold start)."""
    _LAYERS.clear()
    _LAYERS_3D.clear()
    cross_section.cache_clear()
    ly.clear_caches()


def _check_degree(degree):
    if isinstance(degree, bool) or not (isinstance(degree, (int, np.integer)) and 2 <= degree <= 16):
        raise ValueError(f"degree must be an integer in [2, 16]; got {degree!r}")
    return int(degree)


def _check_layer_3d(layer_3d, width):
    """None (off) or the 3D layer's (nx, ny, nz); its memory is checked by the solve against
    max_memory (:func:`ehd_reduced.memory.estimate_layer_3d`: about 0.75 GB at the default
    40 x 2 x 14 cells, growing as cells x (ny nz)^2), the range [1, 400] only bounds the counts."""
    if layer_3d is None or layer_3d is False:
        return None
    if not math.isfinite(float(width)):
        raise ValueError("layer_3d needs a finite width (W / L): the 2D slit's layer is the plane-strain one already")
    m = (40, 2, 14) if layer_3d is True else tuple(layer_3d)
    if len(m) != 3 or not all(isinstance(n, (int, np.integer)) and not isinstance(n, bool) and 1 <= n <= 400
                              for n in m):
        raise ValueError(f"layer_3d must be True or three cell counts (nx, ny, nz) in [1, 400]; got {layer_3d!r}")
    return tuple(int(n) for n in m)


def _layer_3d(delta, kappa, nu, W, ends, sides, mesh):
    """The 3D layer (its factorisation), reused while the same layer is solved again."""
    from . import layer3d
    xs = np.linspace(-1.0 / kappa, 1.0 / kappa, 2 * mesh[0] + 1)
    key = (kappa, nu, W, ends, sides, mesh, np.asarray(delta(xs), float).tobytes())
    lay = _LAYERS_3D.get(key)
    if lay is None:
        lay = layer3d.Layer3D(delta, kappa=kappa, nu=nu, W=W, ends=ends, sides=sides, nx=mesh[0], ny=mesh[1],
                              nz=mesh[2])
        if len(_LAYERS_3D) >= 2:
            _LAYERS_3D.pop(next(iter(_LAYERS_3D)))
        _LAYERS_3D[key] = lay
    return lay


def check_film(film):
    if film not in FILMS:
        raise ValueError(f"film must be one of {', '.join(map(repr, FILMS))}; got {film!r}")
    return film


def check_layer_args(nu, ends, width, sides):
    """Validate the extended model's settings; returns (nu, ends, width, sides)."""
    if nu is None:
        raise ValueError("nu (Poisson's ratio of the layer) is required for layer='extended'")
    nu = v.in_range("nu", nu, 0.0, 0.5, hi_open=True)
    if ends not in ly.ENDS:
        raise ValueError(f"ends must be one of {', '.join(map(repr, ly.ENDS))}; got {ends!r}")
    width = float(width) if width is not None else math.inf
    if not (width > 0) or math.isnan(width):
        raise ValueError(f"width (W / L, the channel's half-width over L) must be > 0 or inf; got {width!r}")
    if math.isfinite(width) and sides not in ly.SIDES:
        raise ValueError(f"sides must be one of {', '.join(map(repr, ly.SIDES))}; got {sides!r}")
    return nu, ends, width, sides


def _check_mesh(ends, degree, h_max, end_fraction):
    """The layer's mesh (degree, h_max, end_fraction): each given one checked, the others
    :func:`default_mesh`'s for ``ends``."""
    dq, dh, de = default_mesh(ends)
    degree = dq if degree is None else _check_degree(degree)
    h_max = dh if h_max is None else v.in_range("h_max", h_max, 1e-4, 1.0)
    end_fraction = de if end_fraction is None else v.in_range("end_fraction", end_fraction, 1e-3, 1.0)
    return degree, h_max, end_fraction


def _check_width_over_gamma(width, gamma, detail=True):
    """A finite width must be a wide channel's, W >= 10 H."""
    if math.isfinite(width) and width / gamma < 10.0:
        more = (f" (W >= 10 H: the film of a wide channel, side walls corrected); got {width!r} "
                f"(W = {width / gamma:.3g} H)") if detail else f"; got {width!r}"
        raise ValueError(f"width (W / L) must be at least 10 gamma = {10 * gamma:.3g}{more}")


def _section(delta_over_W, nodes, nu, sides, degree, finite):
    """The layer's cross-section at finite width (None in the slit): the elastic section of
    free or clamped sides over the range of Delta / W at the layer's nodes, a flat one on side
    rollers."""
    if finite and sides != "rollers":
        r = delta_over_W(nodes)
        return cross_section(float(r.min()), float(r.max()), nu, sides, max(8, degree + 2))
    return _Flat() if finite else None


@dataclass(frozen=True)
class _Forward:
    """A forward problem's validated settings (:func:`_forward_setup`), its grid, coefficients
    and memory limit."""

    gamma: float
    kappa: float
    phi0: float
    p0_bar: float
    beta: float
    nu: float
    ends: str
    width: float
    sides: str
    film: str
    mesh3d: tuple | None
    degree: int
    h_max: float
    end_fraction: float
    xg: np.ndarray
    xi_c: object
    bb_c: object
    lim: object

    @property
    def a(self):
        return self.phi0 / self.gamma

    @property
    def finite(self):
        return math.isfinite(self.width)

    @property
    def W(self):
        return self.width / self.kappa  # the half-width in units of x_c

    @property
    def span(self):
        """The film across the span: asked for at finite width (free or clamped sides), or the 3D layer's."""
        return self.film == "span" and self.finite and (self.sides != "rollers" or self.mesh3d is not None)

    def delta(self, z):
        return (self.beta / self.kappa) * self.xi_c(z)


def _forward_setup(xi, b_over_H, gamma, kappa, phi0, p0_bar, beta, nu, ends, width, sides, x, interp, degree, h_max,
                   end_fraction, estimate, film, layer_3d, max_memory):
    """Validate :func:`solve_extended`'s arguments (in the order its messages have always come),
    check the memory from the sizes alone, then with the layer's thickness, and evaluate the
    coefficients on the output grid."""
    gamma = v.positive("gamma", gamma)
    kappa = v.kappa(kappa)
    phi0 = v.positive("phi0", phi0)
    beta = v.positive("beta", beta)
    p0_bar = v.finite("p0_bar", p0_bar)
    nu, ends, width, sides = check_layer_args(nu, ends, width, sides)
    film = check_film(film)
    mesh3d = _check_layer_3d(layer_3d, width)
    if mesh3d is not None:
        film = "span"
    degree, h_max, end_fraction = _check_mesh(ends, degree, h_max, end_fraction)
    lo, hi = -1.0 / kappa, 1.0 / kappa
    sampled = any(np.ndim(c) > 0 and not callable(c) for c in (xi, b_over_H))
    if x is None and sampled:
        raise ValueError("x is required when xi or b_over_H are given as samples")
    n_out = 1001 if x is None else int(np.size(x))
    what = f"solve(layer='extended'{'' if mesh3d is None else f', layer_3d={mesh3d!r}'}) on {n_out} points"
    mem = dict(kappa=kappa, beta=beta, width=width, ends=ends, sides=sides, degree=degree, h_max=h_max,
               end_fraction=end_fraction, estimate=bool(estimate), film=film, layer_3d=mesh3d)
    memory.check_extended(what, n_out, max_memory, sizes_only=True, **mem)  # before anything is allocated
    xg = np.linspace(lo, hi, 1001) if x is None else v.grid("x", x, lo=lo, hi=hi)
    xi_c = coefficient("xi", xi, lo=lo, hi=hi, x=xg, interp=interp)
    bb_c = coefficient("b_over_H", b_over_H, lo=lo, hi=hi, x=xg, interp=interp, allow_zero=True,
                       upper=v.SLIP_MAX)
    g_out = 1.0 + phi0 / gamma * float(xi_c(np.array([hi]))[0]) * p0_bar
    if g_out <= 1e-9:
        raise ChannelClosedError(hi, f"at the outlet 1 + a xi p0_bar = {g_out:.3g} with p0_bar = {p0_bar:g}")
    _check_width_over_gamma(width, gamma)
    # the full estimate: the layer's thickness grades its mesh at the ends and sets the sections
    lim = memory.check_extended(what, n_out, max_memory, xi_ends=tuple(xi_c(np.array([lo, hi]))),
                                xi_min=float(np.min(xi_c(xg))), **mem)
    return _Forward(gamma, kappa, phi0, p0_bar, beta, nu, ends, width, sides, film, mesh3d, degree, h_max,
                    end_fraction, xg, xi_c, bb_c, lim)


def _section_keywords(st, nodes, degree):
    """The cross-section keywords of the coupled solve at finite width (none in the slit)."""
    if not st.finite:
        return {}
    if st.sides != "rollers":
        return dict(section=_section(lambda z: st.delta(z) / st.W, nodes, st.nu, st.sides, degree, True),
                    delta=lambda z: st.delta(z) / st.W, width_over_H=st.width / st.gamma)
    # rollers: plane strain across, s = 1; only the side walls' deficit remains
    return dict(section=_Flat(), delta=lambda z: 0 * np.asarray(z, float), width_over_H=st.width / st.gamma)


def _couple(st, q, hm, ef, m3=None):
    """The layer (degree q, h_max hm, end_fraction ef; the 3D layer of cells m3) coupled to the
    film: returns ((layer, its interpolation), (the plane layer's solution, p and w at the layer's
    nodes, the span film's steps), the section keywords)."""
    lay = discrete_layer(st.delta, st.kappa, st.nu, st.ends, q, hm, ef)
    nodes = lay.mesh.nodes
    from .forward import solve as winkler
    guess = winkler(st.xi_c, st.bb_c, gamma=st.gamma, kappa=st.kappa, phi0=st.phi0, p0_bar=st.p0_bar, x=nodes,
                    rtol=1e-8, max_memory=st.lim).p
    kw = _section_keywords(st, nodes, q)
    a_w = st.a * st.kappa / st.beta
    sol = ly.coupled(lay, st.bb_c, a_w=a_w, p0_bar=st.p0_bar, p_guess=guess, **kw)
    p_n, w_n, steps = sol.p, sol.w, None
    if m3 is not None:
        from . import layer3d
        L3 = _layer_3d(st.delta, st.kappa, st.nu, st.W, st.ends, st.sides, m3)
        P, steps = layer3d.coupled(L3, st.bb_c, a_w=a_w, p0_bar=st.p0_bar, width_over_H=st.width / st.gamma,
                                   p_start=lay.interpolate(sol.p, L3.x))
        return (L3, functools.partial(ly.p2_interpolate, L3.edges)), (sol, P[:, 0], L3.response(P)[:, 0], steps), kw
    if st.span:
        P, _, steps, _ = ly.span_coupled(lay, st.bb_c, a_w=a_w, p0_bar=st.p0_bar, W=st.W, p_start=sol.p, **kw)
        p_n = P[:, 0]
        w_n = lay.solve(p_n)
    return (lay, lay.interpolate), (sol, p_n, w_n, steps), kw


def _midplane(st, interp, p_nodes, w_nodes, kw):
    """The output grid's fields of a coupled solve: (the fields, the pressure and gap as callables)."""
    a, kappa, beta, xg = st.a, st.kappa, st.beta, st.xg
    sec = kw.get("section")
    p_at = functools.partial(interp, p_nodes)
    w_at = functools.partial(interp, w_nodes)

    def mid(z):
        if st.mesh3d is not None:
            return 1.0  # the 3D layer's midplane displacement is its own, the section's effect in it
        return 1.0 if sec is None else sec.mid_shape(kw["delta"](z))

    def gap_fn(z):
        return 1.0 + a * (kappa / beta) * w_at(z) * mid(z)

    p = p_at(xg)
    g = gap_fn(xg)
    BB = st.bb_c(xg)
    if sec is None:
        dpdx = model.dpdx_of_gap(g, BB)
        q_mid = np.ones_like(g)
    elif st.span:  # the midplane's own flux: its pressure gradient times its conductance
        dpdx = np.gradient(p, xg)
        q_mid = dpdx / model.dpdx_of_gap(g, BB)
    else:
        G = 1.0 + a * (kappa / beta) * w_at(xg)[:, None] * sec.shape(kw["delta"](xg))
        cond, _, _ = ly.width_conductance(G, BB[:, None], sec.weights, ly.C_SIDE_WALL / kw["width_over_H"])
        dpdx = -12.0 / cond
        q_mid = dpdx / model.dpdx_of_gap(g, BB)  # the midplane's flux (1 where the film is one slit)
    shear = model.bottom_shear(g, BB) * q_mid
    arrays = dict(x=xg.copy(), p=p, dpdx=dpdx, h=-(g - 1.0) / a, gap=g, shear_bottom=shear, xi=st.xi_c(xg), b_over_H=BB)
    return arrays, p_at, gap_fn


def _half_mesh_change(st, p):
    """The largest change of p on a mesh of half the resolution (x, thickness; the 3D layer's
    cells halved in x and through the thickness)."""
    m3 = st.mesh3d
    m3c = None if m3 is None else (max(4, m3[0] // 2), m3[1], max(4, m3[2] // 2))
    (_, interp2), sol2, _ = _couple(st, max(2, st.degree - 2), min(1.0, 2 * st.h_max), min(1.0, 2 * st.end_fraction),
                                    m3c)
    return float(np.abs(interp2(sol2[1], st.xg) - p).max())


def _extended_result(st, t0, lay, sol, span_steps, kw, arrays, p_at, gap_fn, est):
    sec = kw.get("section")
    m3 = st.mesh3d
    for name, arr in arrays.items():
        if not np.all(np.isfinite(arr)):
            i = int(np.flatnonzero(~np.isfinite(arr))[0])
            raise ConvergenceError(f"extended layer model produced a non-finite {name} at x = {st.xg[i]:.6g}")
        arr.setflags(write=False)
    settings = dict(layer="extended", nu=st.nu, ends=st.ends, width=st.width, sides=st.sides if st.finite else None,
                    beta=st.beta, degree=st.degree, h_max=st.h_max, end_fraction=st.end_fraction,
                    layer_nodes=len(lay.x) if m3 is not None else len(lay.mesh.nodes),
                    layer_3d=None if m3 is None else dict(cells=list(m3), dofs=lay.dofs, build_s=lay.build_s,
                                                          factor_s=lay.factor_s),
                    section_ratios=None if sec is None or isinstance(sec, _Flat) else len(sec.r),
                    film=("span" if st.span else "averaged") if st.finite else None,
                    span_steps=span_steps)
    return ExtendedResult(**arrays, gamma=st.gamma, kappa=st.kappa, phi0=st.phi0, p0_bar=st.p0_bar,
                          method="extended-layer",
                          message=f"Newton converged in {sol.newton_iterations} iterations (residual {sol.residual:.2g})"
                          + (f"; the film across the span in {span_steps} fixed-point steps" if st.span else "")
                          + ("" if m3 is None else f" on the 3D layer ({lay.dofs} dofs)"),
                          n_nodes=settings["layer_nodes"], newton_iterations=sol.newton_iterations, error_estimate=est,
                          wall_time_s=time.perf_counter() - t0, pressure_at=p_at, xi_at=st.xi_c, b_over_H_at=st.bb_c,
                          layer_model=settings, gap_fn=gap_fn)
def solve_extended(xi=1.0, b_over_H=0.0, *, gamma, kappa, phi0, p0_bar, beta, nu, ends="rollers",
                   width=math.inf, sides="free", x=None, interp="pchip", degree=None, h_max=None,
                   end_fraction=None, estimate=True, film="averaged", layer_3d=None,
                   max_memory=None) -> ExtendedResult:
    """The forward problem with the extended layer (module docstring).

    Parameters as :func:`ehd_reduced.solve`, and
    beta : max Delta / L (> 0): the layer's thickness enters beyond Winkler.
    nu : Poisson's ratio, in [0, 0.5).
    ends : the layer's ends x = +-L: "rollers" (default), "free" or "clamped".
    width : W / L, the channel's half-width over L (> 0); inf (default) is the 2D slit.
    sides : the layer's side faces z = +-W: "free" (default), "clamped" or "rollers";
        ignored when width is inf.
    degree, h_max, end_fraction : the layer's mesh (:class:`ehd_reduced.layer.Layer`); default
        :func:`default_mesh` for the ends.
    estimate : also solve on a mesh of half the resolution for ``error_estimate``.
    film : at finite width with free or clamped sides, "averaged" (default: the pressure uniform
        across the span, the conductance averaged over the width) or "span" (the film's Reynolds
        equation over the channel's plane, :func:`ehd_reduced.layer.span_coupled`: the flow
        between the bulged side strips and the middle; p and the gap are the midplane's).
        It matters where the channel is wide against x_c and the sides bulge (W = L, free
        sides, nu near 1/2); it costs a fixed point of film solves (0.1-0.9 s).
    layer_3d : at finite width, True or (nx, ny, nz): the layer solved as one 3D elastic body
        (:mod:`ehd_reduced.layer3d`, Q2 hexahedra, default 40 x 2 x 14 cells) instead of the
        product of its plane responses, with the film across the span (film="span" is implied):
        for a layer thick against x_c, free at its sides, where the product misses by percents
        (a few seconds: the layer's banded Cholesky, then a fixed point of film solves).
    max_memory : the memory limit, as :func:`ehd_reduced.solve`'s (:mod:`ehd_reduced.memory`): the
        solve's estimated peak (:func:`ehd_reduced.memory.estimate_extended`: the layer's meshes,
        the cross-sections, the film across the span, the 3D layer's banded Cholesky, the output
        grid) is checked against it before anything large is allocated, once from the sizes
        alone (the output grid, the 3D layer) and once with the layer's thickness (the mesh's
        grading); MemoryLimitError names the largest part (``layer_3d`` and its cells).

    The steps: validate (:func:`_forward_setup`), build the layer and couple it to the film
    (:func:`_couple`), the fields on the output grid (:func:`_midplane`), the estimate on the
    coarser mesh (:func:`_half_mesh_change`), the result (:func:`_extended_result`).
    """
    t0 = time.perf_counter()
    st = _forward_setup(xi, b_over_H, gamma, kappa, phi0, p0_bar, beta, nu, ends, width, sides, x, interp, degree,
                        h_max, end_fraction, estimate, film, layer_3d, max_memory)
    (lay, interp_n), (sol, p_nodes, w_nodes, span_steps), kw = _couple(st, st.degree, st.h_max, st.end_fraction,
                                                                       st.mesh3d)
    arrays, p_at, gap_fn = _midplane(st, interp_n, p_nodes, w_nodes, kw)
    est = np.finfo(float).eps * max(1.0, float(np.abs(arrays["p"]).max()))
    if estimate:
        est = max(est, _half_mesh_change(st, arrays["p"]))
    return _extended_result(st, t0, lay, sol, span_steps, kw, arrays, p_at, gap_fn, est)


class _Flat:
    """The cross-section of a layer on side rollers: plane strain across, s = 1."""

    def __init__(self):
        self.z = np.array([-1.0, 0.0, 1.0])
        self.weights = np.array([1 / 6, 2 / 3, 1 / 6])
        self.mid = 1
        self.r = np.array([1.0])

    def shape(self, r):
        return np.ones((np.size(r), 3))

    def mid_shape(self, r):
        return np.ones(np.size(r))


# ------------------------------------------------------------------ inverse B: the layer for a target gap

#: the thickness correction of :func:`inverse_b_extended`: Anderson's memory (the corrections it
#: combines) and the largest step of ln Delta at any point (a factor 2)
ANDERSON_MEMORY = 5
MAX_LOG_STEP = math.log(2.0)


def inverse_b_extended(gap, b_over_H=0.0, *, gamma, kappa, phi0, beta, nu, ends="rollers", width=math.inf,
                       sides="free", x=None, xi_floor=1e-3, regularize=True, accept=(), tol=1e-2, max_iter=30,
                       interp="pchip", degree=None, h_max=None, end_fraction=None, smooth=0.1, film="averaged",
                       layer_3d=None, max_memory=None):
    """Inverse problem B with the extended layer: the profile xi (with beta, phi0, p0_bar) whose
    extended-model midplane gap meets the target.

    Starts from the paper's inverse B (Winkler; its outlet pressure p0_bar is kept, so the
    design is the paper's where Winkler is right; at finite width divided by the cross-section's
    midplane factor) and corrects the thickness where the extended model's gap misses. The
    correction is a fixed point in u = ln Delta: r(u) = ln((T - 1) / (g - 1)), g the extended
    forward solve of the current layer (Winkler's step: the deflection g - 1 is proportional to
    the thickness there), clipped to a factor 2 and smoothed over ``smooth`` x the local
    thickness (the layer cannot make features narrower than it is thick, and a pointwise step
    oscillates in the end boundary layers), and accelerated by Anderson mixing of the last :data:`ANDERSON_MEMORY` corrections (a
    multisecant quasi-Newton step: the layer's response is nonlocal, up to ~3x Winkler's
    exponent where it is nearly incompressible, so the plain step converges only linearly, at
    0.5-0.9 per correction); a step is capped at a factor 2 in Delta, floored at
    ``xi_floor`` x its max, halved while it closes the channel (the mixing restarts), and a
    correction that doubles the best miss, or five without progress, restarts from the best
    layer (the latter toggling the smoothing); until max |g - T| <= tol x max T.

    ``tol`` (default 1e-2 of the max target; relative to max target): with the accelerated
    correction 1e-3 is met in 2-9 corrections where the layer can make the target (the device
    matrix's designs), which a caller should ask for where the design's own miss must be small
    against the models' expected errors (0.04-1 % of the max gap,
    :mod:`ehd_reduced.layer_models`). It is not the default because the paper's own designs
    cannot meet it: fig3b with Table II's layer (nu = 0.49, Delta / x_c ~ 0.2-0.3, roller ends)
    stalls at 2-4e-3 at the outlet end, and where 1e-3 is met there it is by an end feature
    narrower than the layer is thick, which a forward solve on another layer mesh misses by
    percents. Where a tol cannot be met, the layer cannot make the target: a feature narrower
    than the layer is thick, which the layer smooths away, or a roller end's bulge (the nearly
    incompressible layer's end, where the misfit narrows to the end's boundary layer: about
    3e-4 of the max target at nu = 0.49 on the device matrix's base device).

    The verifying solve is the returned ``forward``; the ``regularisation`` lists the
    corrections (their max error each) and the Winkler design's own steps. A target the
    iteration cannot meet in ``max_iter`` corrections (as above; a gap that needs suction)
    raises InfeasibleTargetError naming where it misses and by how much, unless ``accept``
    names "miss": then the best layer found is returned with its miss in ``accepted`` (for a
    caller that judges the layer itself, as ehd3d's design loop does by the 3D solve).
    Parameters as :func:`ehd_reduced.inverse_b` and :func:`solve_extended`; ``tol`` relative to
    max target. ``max_memory``: the memory limit (:func:`solve_extended`'s), checked before the
    design starts for its loop (the layers it keeps in the caches, the finest mesh grading a
    design can have) and by each forward solve.

    The steps: validate (:func:`_inverse_b_setup`), the Winkler design (:func:`_winkler_start`),
    the start layer (:func:`_first_layer`), the corrections (:func:`_correct_thickness`), the
    result or the refusal (:func:`_design_b_result`).
    """
    opts, tol, kappa, xg, accept, accept_miss = _inverse_b_setup(
        nu, ends, width, sides, film, degree, h_max, end_fraction, tol, max_iter, kappa, beta, layer_3d, x, interp,
        max_memory, accept)
    d0, target, scale = _winkler_start(gap, b_over_H, gamma, kappa, phi0, beta, xg, xi_floor, regularize, accept,
                                       interp, max_memory)
    forward = functools.partial(_design_forward, d0, gamma, kappa, xg, opts)
    start = _first_layer(forward, d0, xg, opts)
    best, history = _correct_thickness(forward, start, target, scale, xg, kappa, tol=tol, max_iter=max_iter,
                                       smooth=smooth, xi_floor=xi_floor)
    return _design_b_result(d0, best, history, target, scale, xg, gamma, kappa, tol, accept_miss, opts)


def _inverse_b_setup(nu, ends, width, sides, film, degree, h_max, end_fraction, tol, max_iter, kappa, beta, layer_3d,
                     x, interp, max_memory, accept):
    """Validate :func:`inverse_b_extended`'s arguments and check the design's memory: returns
    (the forward solve's keywords, tol, kappa, the grid, the Winkler design's accept, whether
    "miss" is accepted)."""
    nu, ends, width, sides = check_layer_args(nu, ends, width, sides)
    film = check_film(film)
    # the design shapes the layer within the end boundary layers: the finer mesh of the free and
    # clamped ends for every end condition, so that the design does not lean on the mesh
    degree, h_max, end_fraction = _check_mesh("free", degree, h_max, end_fraction)
    tol = v.in_range("tol", tol, 0.0, 1.0, lo_open=True)
    if not (isinstance(max_iter, int) and 1 <= max_iter <= 1000):
        raise ValueError(f"max_iter must be an integer in [1, 1000]; got {max_iter!r}")
    kappa = v.kappa(kappa)
    mesh3d = _check_layer_3d(layer_3d, width)
    n = 1001 if x is None else int(np.size(x))
    memory.check_extended(
        f"inverse_b(layer='extended'{'' if mesh3d is None else f', layer_3d={mesh3d!r}'}) on {n} points", n,
        max_memory, problem="B", kappa=kappa, beta=v.positive("beta", beta), width=width, ends=ends, sides=sides,
        degree=degree, h_max=h_max, end_fraction=end_fraction, estimate=False,
        film="span" if mesh3d is not None else film, layer_3d=mesh3d)
    lo, hi = -1.0 / kappa, 1.0 / kappa
    xg = np.linspace(lo, hi, 1001) if x is None else v.grid("x", x, lo=lo, hi=hi)
    accept = (accept,) if isinstance(accept, str) else tuple(accept)
    opts = dict(nu=nu, ends=ends, width=width, sides=sides, interp=interp, degree=degree, h_max=h_max,
                end_fraction=end_fraction, film=film, layer_3d=layer_3d, max_memory=max_memory)
    return opts, tol, kappa, xg, tuple(a for a in accept if a != "miss"), "miss" in accept


def _winkler_start(gap, b_over_H, gamma, kappa, phi0, beta, xg, xi_floor, regularize, accept, interp, max_memory):
    """The paper's inverse B of the target (its refusals: suction, a negative thickness), the
    target on the grid and its max; a target gap of exactly 1 is refused (the correction divides
    by the deflection)."""
    from . import inverse as inv
    from .errors import InfeasibleTargetError
    d0 = inv.inverse_b(gap, b_over_H, gamma=gamma, kappa=kappa, phi0=phi0, beta=beta, x=xg, xi_floor=xi_floor,
                       regularize=regularize, accept=accept, interp=interp, max_memory=max_memory)
    target = np.asarray(d0.gap_target, float)
    scale = float(np.abs(target).max())
    if np.any(np.abs(target - 1.0) < 1e-9):
        i = int(np.argmin(np.abs(target - 1.0)))
        raise InfeasibleTargetError("gap of 1 (no deflection) in the extended-layer design", float(xg[i]),
                                    "the thickness correction divides by the deflection g - 1",
                                    reason="a gap of exactly 1 needs no pressure or no layer there")
    return d0, target, scale


def _design_forward(d0, gamma, kappa, xg, opts, th):
    """The extended forward solve of the layer of thickness th (Delta / L on the grid), the
    system's phi0 / beta and the Winkler design's slip and outlet pressure kept: (beta, xi, the solve)."""
    b = float(th.max())
    per_beta = d0.phi0 / d0.beta  # phi0 / beta is the system's (phi0 grows with the layer)
    return b, th / b, solve_extended(th / b, d0.b_over_H_at, gamma=gamma, kappa=kappa, phi0=per_beta * b,
                                     p0_bar=d0.p0_bar, beta=b, x=xg, estimate=False, **opts)


def _first_layer(forward, d0, xg, opts):
    """The start (thickness, its forward solve): the Winkler design's layer, at finite width with
    free or clamped sides divided by the cross-section's midplane factor s(0; Delta / W) (a
    narrow section deflects that times the plane-strain value); Winkler's own where that start
    closes the channel or does not converge."""
    width, sides = opts["width"], opts["sides"]
    thick = d0.beta * d0.xi_at(xg)  # Delta / L on the grid
    if math.isfinite(width) and sides != "rollers":
        for _ in range(3):
            r = thick / width  # Delta / L over W / L
            sec = cross_section(float(r.min()), float(r.max()), opts["nu"], sides, max(8, opts["degree"] + 2))
            thick = d0.beta * d0.xi_at(xg) / sec.shape(r)[:, sec.mid]
    try:
        return thick, forward(thick)
    except (ChannelClosedError, ConvergenceError):  # the narrow-section start overshoots
        thick = d0.beta * d0.xi_at(xg)
        return thick, forward(thick)


class _Anderson:
    """Anderson mixing (Walker & Ni 2011, type II, mixing 1) of the fixed point u = u + r(u): the
    step from u that the last ``memory`` pairs (u, r) combine best in least squares (a
    multisecant quasi-Newton step; the plain step r while it has one pair)."""

    def __init__(self, memory):
        self.memory = memory
        self.reset()

    def reset(self):
        self.U, self.R = [], []

    def step(self, u, r):
        self.U = (self.U + [u.copy()])[-self.memory - 1:]
        self.R = (self.R + [r.copy()])[-self.memory - 1:]
        if len(self.R) == 1:
            return r
        dU = np.diff(np.array(self.U), axis=0).T
        dR = np.diff(np.array(self.R), axis=0).T
        gam = np.linalg.lstsq(dR, r, rcond=None)[0]
        return r - (dU + dR) @ gam


def _correction(xg, kappa, thick, gap, target, smoothing):
    """The correction's residual r(ln Delta): ln((T - 1) / (g - 1)) clipped to a factor 2 (1/2
    where the layer deflects the wrong way: at a roller end material pushed along the layer
    bulges, and its push falls as Delta^3), smoothed over ``smoothing`` x the local thickness."""
    ratio = np.where((gap - 1.0) * (target - 1.0) > 0, (target - 1.0) / (gap - 1.0), 0.5)
    r = np.log(np.clip(ratio, 0.5, 2.0))
    if smoothing:
        r = _smooth(xg, r, smoothing * thick / kappa)
    return r


def _correct_thickness(forward, start, target, scale, xg, kappa, *, tol, max_iter, smooth, xi_floor):
    """The thickness corrections (:func:`inverse_b_extended`): returns (the best (error, beta, xi,
    forward solve, thickness), the max error / max target of each layer solved)."""
    thick, (b_k, xi_k, f) = start
    history, best = [], None
    mix = _Anderson(ANDERSON_MEMORY)
    sm, since_best, damping = smooth, 0, 1.0
    for k in range(1, max_iter + 1):
        err = float(np.abs(f.gap - target).max()) / scale
        history.append(err)
        if best is None or err < best[0]:
            best = (err, b_k, xi_k, f, thick)
            since_best = 0
        else:
            since_best += 1
            if err > 2 * best[0] or since_best >= 5:  # restart from the best layer with a shorter step;
                _, b_k, xi_k, f, thick = best  # stalled: toggle the smoothing
                mix.reset()
                damping = 0.5
                if since_best >= 5:
                    sm, since_best = (0.0 if sm else smooth), 0
        if err <= tol or k == max_iter:
            break
        step = damping * mix.step(np.log(thick), _correction(xg, kappa, thick, f.gap, target, sm))
        damping = 1.0
        big = float(np.abs(step).max())
        if big > MAX_LOG_STEP:
            step = step * (MAX_LOG_STEP / big)
        lam = 1.0
        for _ in range(6):  # back off a step that closes the channel
            trial = thick * np.exp(lam * step)
            trial = np.maximum(trial, xi_floor * trial.max())
            try:
                b_k, xi_k, f = forward(trial)
                break
            except (ChannelClosedError, ConvergenceError):
                lam *= 0.5
                mix.reset()
        else:
            break
        thick = trial
    return best, history


def _design_b_result(d0, best, history, target, scale, xg, gamma, kappa, tol, accept_miss, opts):
    """The design of the best layer, its miss beyond tol accepted (``accept="miss"``) or refused
    (InfeasibleTargetError: where, by how much, the corrections' history)."""
    from . import inverse as inv
    from .errors import InfeasibleTargetError
    err, b_k, xi_k, f, _ = best
    missed = ()
    if err > tol and accept_miss:
        i = int(np.argmax(np.abs(f.gap - target)))
        missed = (f"extended-layer correction: max |gap - target| = {err:.3g} x max target (tol {tol:g}) at "
                  f"x = {xg[i]:.4g}, the best of {len(history)} corrections",)
    elif err > tol:
        i = int(np.argmax(np.abs(f.gap - target)))
        raise InfeasibleTargetError(
            "gap missed by the extended-layer design", float(xg[i]),
            f"max |gap - target| = {err:.3g} x max target after {len(history)} corrections "
            f"(history {', '.join(f'{e:.2g}' for e in history)}); tol = {tol:g}",
            miss=err * scale, reason="the thickness correction does not converge: a target feature narrower than "
            "the layer's thickness, or one that needs a thickness the layer cannot have (a roller end's bulge)")
    width = opts["width"]
    steps = (f"extended layer ({opts['ends']} ends" + (f", W/L = {width:g}, {opts['sides']} sides"
                                                       if math.isfinite(width) else "")
             + f", nu = {opts['nu']:g}): {len(history)} thickness corrections, max error / max target "
             + ", ".join(f"{e:.2g}" for e in history),) + tuple(d0.regularisation)
    target.setflags(write=False)
    per_beta = d0.phi0 / d0.beta
    return inv.DesignResult(problem="B", x=f.x, xi=f.xi, b_over_H=f.b_over_H, gap_target=target, gap=f.gap,
                            target_error=float(np.abs(f.gap - target).max()), gamma=gamma, kappa=kappa, beta=b_k,
                            phi0=per_beta * b_k, p0_bar=d0.p0_bar, regularisation=steps, tol=tol,
                            accepted=tuple(d0.accepted) + missed, forward=f, xi_at=f.xi_at,
                            b_over_H_at=d0.b_over_H_at)


def _smooth(x, y, width):
    """y smoothed by a Gaussian of local standard deviation ``width`` (array on x; near the ends
    the kernel is cut at the domain and renormalised)."""
    out = np.empty_like(y)
    for i in range(len(x)):
        w = max(float(width[i]), 1e-12)
        m = np.abs(x - x[i]) < 4 * w
        k = np.exp(-0.5 * ((x[m] - x[i]) / w) ** 2)
        out[i] = float((k * y[m]).sum() / k.sum())
    return out


# ------------------------------------------------------------------ inverse A: the slip for a target gap

def inverse_a_extended(gap, xi=1.0, *, gamma, kappa, phi0, beta, nu, ends="rollers", width=math.inf, sides="free",
                       x=None, b_cap=10.0, regularize=True, accept=(), tol=1e-3, interp="pchip", degree=None,
                       h_max=None, end_fraction=None, max_memory=None):
    """Inverse problem A with the extended layer: the slip b/H (and p0_bar) that give a target
    midplane gap on a given layer xi.

    The layer is linear, so the target fixes the pressure without iteration: the surface
    displacement w that the target needs at the layer's x nodes (the midplane's over its
    section shape s(0) at finite width) is M p, M the layer's surface compliance (one column
    per node from the layer's kept LU), so p solves M p = w: in least squares for a cubic
    spline on the layer's element edges (half as many coefficients as nodes: the inverse of
    the smoothing M would amplify whatever in w is not smooth, such as a sampled target's
    interpolation error), and p0_bar is p at the outlet. The
    film's flux condition then gives the slip pointwise: in the slit t = g^3 p',
    bb = -(g / 4) (12 + t) / (3 + t) (as the Winkler inverse A); at finite width the bb whose
    width-averaged conductance (side walls' deficit included) carries the unit flux,
    -p' cond(bb) / 12 = 1 (cond increases with bb, concavely: Newton from the left end).
    Regularisation (shift, cap), ``accept`` and the verification are :func:`ehd_reduced.inverse_a`'s, with the extended model's forward
    solve; ``tol`` (default 1e-3 of the max target) is the round trip's discretisation (the
    film between the layer's nodes), not the model's accuracy.

    Clamped ends are refused (the surface cannot move at a clamped end face: M is singular
    there). The width-averaged film only: the span film's midplane pressure depends on the
    slip across the whole span, not on the local slip alone.

    ``max_memory``: the memory limit (:func:`solve_extended`'s), checked before the layer is
    built: the layer, its dense surface compliance (nodes x free dofs, then nodes x nodes) and the
    verifying forward solve.

    The steps: validate (:func:`_inverse_a_setup`), build the layer and its section, the
    pressure the target needs (:func:`_target_pressure`), the slip that carries the flux at that
    pressure (:func:`_slip_of_pressure`), regularised and verified by a forward solve.
    """
    from . import inverse as inv
    st, g, acc, b_cap, tol = _inverse_a_setup(gap, xi, gamma, kappa, phi0, beta, nu, ends, width, sides, x, b_cap, tol,
                                              accept, interp, degree, h_max, end_fraction, max_memory)
    lay = discrete_layer(st.delta, st.kappa, st.nu, st.ends, st.degree, st.h_max, st.end_fraction)
    sec = _section(lambda z: st.delta(z) / st.W, lay.mesh.nodes, st.nu, st.sides, st.degree, st.finite)
    P, dP, w_at = _target_pressure(st, lay, sec, g)
    p0_bar = float(P(1.0 / st.kappa))
    raw_f, why = _slip_of_pressure(st, sec, g, P, dP, w_at, b_cap)
    lo, hi, xg = -1.0 / st.kappa, 1.0 / st.kappa, st.xg
    bb_fn, steps, changing = inv.regularise_slip(raw_f, lo, hi, xg, b_cap, regularize, "A", why)
    fwd = solve_extended(st.xi_c, bb_fn, gamma=st.gamma, kappa=st.kappa, phi0=st.phi0, p0_bar=p0_bar, beta=st.beta,
                         nu=st.nu, ends=st.ends, width=st.width, sides=st.sides, x=xg, interp=interp, degree=st.degree,
                         h_max=st.h_max, end_fraction=st.end_fraction, estimate=False, max_memory=max_memory)
    return inv.design_result("A", xg, g, fwd, st.gamma, st.kappa, st.beta, st.phi0, p0_bar, steps, changing, acc, tol,
                             st.xi_c, bb_fn)


def _inverse_a_setup(gap, xi, gamma, kappa, phi0, beta, nu, ends, width, sides, x, b_cap, tol, accept, interp, degree,
                     h_max, end_fraction, max_memory):
    """Validate :func:`inverse_a_extended`'s arguments (clamped ends refused), check the memory
    from the sizes alone, then with the layer's thickness: returns (the settings, the target
    gap's callable, accept, b_cap, tol)."""
    from . import inverse as inv
    nu, ends, width, sides = check_layer_args(nu, ends, width, sides)
    if ends == "clamped":
        raise ValueError("ends='clamped' has no inverse A: the layer's surface cannot move at a clamped end face, "
                         "so no pressure gives a target gap other than 1 there; use ends 'rollers' or 'free'")
    gamma = v.positive("gamma", gamma)
    kappa = v.kappa(kappa)
    phi0 = v.positive("phi0", phi0)
    beta = v.positive("beta", beta)
    b_cap = v.positive("b_cap", b_cap)
    tol = v.in_range("tol", tol, 0.0, 1.0, lo_open=True)
    acc = inv.accept_arg(accept, "A", ("shift", "cap"))
    degree, h_max, end_fraction = _check_mesh(ends, degree, h_max, end_fraction)
    lo, hi = -1.0 / kappa, 1.0 / kappa
    n = 1001 if x is None else int(np.size(x))
    what = f"inverse_a(layer='extended') on {n} points"
    mem = dict(problem="A", kappa=kappa, beta=beta, width=width, ends=ends, sides=sides, degree=degree, h_max=h_max,
               end_fraction=end_fraction, estimate=False, film="averaged", layer_3d=None)
    memory.check_extended(what, n, max_memory, sizes_only=True, **mem)
    xg = inv.design_grid(x, kappa)
    g = coefficient("gap", gap, lo=lo, hi=hi, x=xg, interp=interp)
    xi_c = coefficient("xi", xi, lo=lo, hi=hi, x=xg, interp=interp)
    _check_width_over_gamma(width, gamma, detail=False)
    memory.check_extended(what, n, max_memory, xi_ends=tuple(xi_c(np.array([lo, hi]))), xi_min=float(np.min(xi_c(xg))),
                          **mem)
    st = _Forward(gamma, kappa, phi0, math.nan, beta, nu, ends, width, sides, "averaged", None, degree, h_max,
                  end_fraction, xg, xi_c, None, None)
    return st, g, acc, b_cap, tol


def _s_mid(st, sec, z):
    """The section's midplane shape s(0) at x = z (1 in the slit)."""
    return np.ones(np.shape(z)) if sec is None else sec.mid_shape(st.delta(z) / st.W)


def _target_pressure(st, lay, sec, g):
    """The pressure (a cubic spline, its derivative; and the surface displacement between the
    nodes, as a callable) whose layer deflection gives the target
    gap: M p = w at the layer's nodes, M the surface compliance, in least squares for the
    spline's coefficients on the layer's element edges (the inverse of a smoothing operator
    amplifies whatever in w is not smooth, a sampled target's interpolation error; the spline
    does not). ConvergenceError where M is singular (a surface that cannot move)."""
    from scipy.interpolate import BSpline
    nodes = lay.mesh.nodes
    a_w = st.a * st.kappa / st.beta
    w_n = (g(nodes) - 1.0) / (a_w * _s_mid(st, sec, nodes))
    M = lay.S @ lay.displacement(np.eye(len(nodes)))
    cond_m = np.linalg.cond(M)
    if not np.isfinite(cond_m) or cond_m > 1e12:
        raise ConvergenceError(f"extended inverse A: the layer's surface compliance is singular (condition "
                               f"number {cond_m:.3g}); a surface that cannot move somewhere")
    edges = lay.mesh.edges
    knots = np.concatenate([[edges[0]] * 3, edges, [edges[-1]] * 3])
    B = BSpline.design_matrix(nodes, knots, 3).toarray()
    coef = np.linalg.lstsq(M @ B, w_n, rcond=None)[0]
    P = BSpline(knots, coef, 3)
    return P, P.derivative(), functools.partial(lay.interpolate, w_n)


def _slip_of_pressure(st, sec, g, P, dP, w_at, b_cap):
    """The slip that carries the unit flux at the target's pressure gradient, pointwise (the
    slit's closed form; at finite width Newton on the width-averaged conductance), as a
    callable of x (at finite width a quintic spline of it on a fine grid where it is finite
    everywhere), and the text of why a point has none (for the regularisation's messages)."""
    from . import inverse as inv
    a_w = st.a * st.kappa / st.beta
    width, gamma, W = st.width, st.gamma, st.W

    def raw(z):
        z = np.asarray(z, float)
        need = -12.0 / dP(z)  # the conductance that carries the unit flux
        if sec is None:
            gz = g(z)
            t = gz ** 3 * dP(z)
            with np.errstate(divide="ignore", invalid="ignore"):
                return -0.25 * gz * (12.0 + t) / (3.0 + t)
        # cond(bb) is increasing and concave in bb on (-g_min/4, inf), from 0 to its perfect-slip
        # limit: Newton from the left end climbs monotonically to the root
        G = 1.0 + a_w * w_at(z)[:, None] * sec.shape(st.delta(z) / W)
        gmin = G.min(axis=1)
        side = ly.C_SIDE_WALL / (width / gamma)
        om = sec.weights
        G3, G4 = G ** 3, G ** 4
        sup = 4.0 * (G3 @ om - side * G[:, -1] * G3[:, -1])
        bb = -0.25 * gmin * (1.0 - 1e-9)
        ok = need < sup
        for _ in range(100):
            bq = bb[:, None]
            c = G3 * (G + 4 * bq) / (G + bq)
            dc = 3.0 * G4 / (G + bq) ** 2
            with np.errstate(invalid="ignore", divide="ignore"):
                step = -(c @ om - side * G[:, -1] * c[:, -1] - need) / (dc @ om - side * G[:, -1] * dc[:, -1])
            bb = bb + np.where(ok, step, 0.0)
            if np.all(np.abs(step[ok]) <= 1e-13 * np.maximum(1.0, np.abs(bb[ok]))):
                break  # (a point that has not converged shows in the verifying forward solve)
        out = np.where(ok, bb, np.inf)
        return np.where(~(need > 0), -np.inf, out)  # a rising pressure: no slip gives it

    def why(kind, xw):
        z = np.array([float(xw)])
        gz, dpz = float(g(z)[0]), float(dP(z)[0])
        head = (f"at x = {xw:.6g} the target gap {gz:.4g} needs the layer pressure p = {float(P(z)[0]):.4g} "
                f"with dp/dx = {dpz:.4g}")
        if kind == "cap":
            return f"{head}: close to the perfect-slip gradient, it needs b/H > b_cap = {b_cap:g}"
        if dpz >= 0.0:
            return f"{head} >= 0: the pressure would rise along the flow, which no slip can make (p' < 0 always)"
        return f"{head}, steeper than the flow without slip allows: only a negative slip length steepens it"

    if sec is not None:  # the slip of the width-averaged film on a fine grid, once, as a quintic spline
        lo, hi = -1.0 / st.kappa, 1.0 / st.kappa
        xs = np.linspace(lo, hi, inv.SPLINE_POINTS)
        if np.all(np.isfinite(raw(xs))):
            return inv.fast_spline(raw, lo, hi), why
    return raw, why
