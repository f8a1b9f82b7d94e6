"""Forward problem: the pressure ODE g^3 (g + 4 bb) p' + 12 (g + bb) = 0 with
g = 1 + a xi p and p(1/kappa) = p0_bar, integrated from the outlet to the inlet.

Methods (``method=``):

``"chebyshev"``
    Spectral collocation on Chebyshev-Lobatto points with Newton's method; the
    number of points doubles until the Chebyshev coefficients of p fall below
    the tolerance, and an interval that does not resolve at ``n_max`` points is
    split in two (solved outlet side first). Optional ``breakpoints`` (interior
    x where the input has a kink or step) start new intervals there. Exponential
    convergence for smooth (number or callable) inputs.
``"hermite-simpson"``
    Fourth-order Hermite-Simpson (Lobatto IIIA) collocation on a grid with
    Newton's method and a banded (bidiagonal) Jacobian. The grid is the samples'
    grid, each interval split into ``refine`` parts; ``refine`` doubles until
    the Richardson estimate of the error is below the tolerance. Sampled inputs
    are smooth inside each interval (pchip or linear), so steps and kinks at the
    samples do not reduce the order. Handles grids of 10^6 points.
``"fd-newton"``
    The paper's scheme (its appendix): ``n`` uniform nodes, second-order central
    differences, a second-order forward difference at the inlet, the outlet
    condition at the last node, residual g^3 (g + 4 bb) Dp + 12 (g + bb),
    Newton-Raphson to ``tol`` on max|R|. Kept as the baseline. Its error
    estimate is the linearised effect of the scheme's truncation error,
    e = -J^-1 (A tau), tau = (h^2/6) p^(3) (-(h^2/3) p^(3) at the inlet), p^(3)
    from second differences of the computed p' (one more banded solve).
``"ivp"``
    scipy.integrate.solve_ivp (DOP853) from outlet to inlet; an independent check.
    Its error estimate is the difference from a second integration at ten times
    the tolerance (measured on the closed forms: 0.5 to 30 times the true error).
``"auto"``
    ``"hermite-simpson"`` on the output grid with its Richardson error control,
    for every kind of input: measured with ``python -m ehd_reduced bench``, it
    reaches 1e-12 in about the time the paper's scheme needs for 1e-6 at
    n = 1001, where the dense Chebyshev Newton solves cost more. If it fails
    to converge (a front too steep for the grid), ``"ivp"`` is tried and the
    message says so.

The result is a frozen :class:`ForwardResult`; a solve that fails raises (see
:func:`solve`), so a result is always a converged solution with a finite error
estimate.

Ranges (checked before solving): kappa in [1e-12, 1e12]; b/H in [0, 1e12];
gamma, phi0 > 0 with the estimated largest gap (g_out^4 + 96 (phi0/gamma)
max(xi) / kappa)^(1/4), g_out = 1 + (phi0/gamma) xi(1/kappa) p0_bar, at most
1e12 (so that g^3 (g + 4 bb) stays far from overflow). Memory: see
:mod:`ehd_reduced.memory` (``max_memory=``, ``EHD_REDUCED_MAX_MEMORY``).
"""
from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicHermiteSpline
from scipy.linalg import LinAlgError, get_lapack_funcs

from . import _cheb as cheb
from . import _validate as v
from . import memory, model
from ._coef import Coefficient, coefficient
from .errors import ChannelClosedError, ConvergenceError, MemoryLimitError

METHODS = ("auto", "chebyshev", "hermite-simpson", "fd-newton", "ivp")
_G_CLOSED = 1e-9  # gap below which the channel counts as closed


@dataclass(frozen=True)
class ForwardResult:
    """Solution of the forward problem on the grid ``x``.

    Arrays (all on ``x``, dimensionless): ``p`` pressure, ``dpdx``, ``h``
    deflection (h = -xi p, positive downward, units of phi0 L), ``gap``
    = 1 - phi0 h / gamma, ``shear_bottom`` = dv_x/dy at y = 0, ``xi``,
    ``b_over_H``. Scalars: the dimensionless groups, ``pressure_drop``
    p(-1/kappa) - p(1/kappa). Diagnostics: ``method`` (the one that produced
    the answer), ``message``, ``n_nodes`` (collocation nodes used),
    ``newton_iterations``, ``error_estimate`` (estimated max abs error in p,
    finite, at least one rounding unit of max |p|), ``wall_time_s``. There is
    no success flag: a solve that fails raises instead of returning.
    """

    x: np.ndarray
    p: np.ndarray
    dpdx: np.ndarray
    h: np.ndarray
    gap: np.ndarray
    shear_bottom: np.ndarray
    xi: np.ndarray
    b_over_H: np.ndarray
    gamma: float
    kappa: float
    phi0: float
    p0_bar: float
    method: str
    message: str
    n_nodes: int
    newton_iterations: int
    error_estimate: float
    wall_time_s: float
    pressure_at: Callable = field(repr=False, compare=False)
    xi_at: Callable = field(repr=False, compare=False)
    b_over_H_at: Callable = field(repr=False, compare=False)
    #: the layer model's record where the layer's physics was given (ehd_reduced.front), else None
    layer_model: dict | None = field(default=None, compare=False)

    @property
    def pressure_drop(self) -> float:
        """p(-1/kappa) - p(1/kappa) (units of the pressure scale)."""
        return float(self.pressure_at(np.array([-1.0 / self.kappa]))[0] - self.p0_bar)

    @property
    def a(self) -> float:
        return self.phi0 / self.gamma

    def gap_at(self, x) -> np.ndarray:
        """The gap anywhere in the domain (interpolated to the solver's accuracy)."""
        x = np.asarray(x, dtype=float)
        return model.gap(self.pressure_at(x), self.xi_at(x), self.a)


def solve(xi=1.0, b_over_H=0.0, *, gamma, kappa, phi0, p0_bar, x=None, method="auto",
          interp="pchip", rtol=1e-11, max_memory=None, **options) -> ForwardResult:
    """Solve the forward problem for the pressure p(x).

    The paper's Winkler layer, u = Delta p / (lambda + 2G): the method module of
    :func:`ehd_reduced.solve` (:mod:`ehd_reduced.front`), which also takes the layer's physics
    and the extended models.

    Parameters
    ----------
    xi : number, callable of x, or samples on ``x``
        Layer thickness over its maximum, Delta / max Delta; > 0.
    b_over_H : number, callable of x, or samples on ``x``
        Navier slip length over the channel height, b / H; in [0, 1e12] (0 = no
        slip; 1e12 is perfect slip to double precision).
    gamma, phi0 : float
        H / L and the deflection scale (> 0); with ``p0_bar``, ``xi`` and
        ``kappa`` they must keep the estimated largest gap below 1e12 (see the
        module docstring).
    kappa : float
        x_c / L, in [1e-12, 1e12].
    p0_bar : float
        Dimensionless outlet pressure (may be negative: suction).
    x : array, optional
        Output grid (strictly increasing, from -1/kappa to 1/kappa); required
        when ``xi`` or ``b_over_H`` are samples (they are given on it). Default:
        1001 uniform points.
    method : str
        One of ``"auto"``, ``"chebyshev"``, ``"hermite-simpson"``,
        ``"fd-newton"``, ``"ivp"`` (see the module docstring).
    interp : str
        How samples are interpolated: ``"pchip"`` or ``"linear"``.
    rtol : float
        Target error relative to max |p| (auto, chebyshev, hermite-simpson, ivp).
    max_memory : int, float or str, optional
        Memory limit in bytes (or ``"16G"``, ``"inf"``); default from the
        environment variable ``EHD_REDUCED_MAX_MEMORY``, else half the RAM. The
        solve's estimated peak memory (:func:`ehd_reduced.memory.estimate_solve`)
        is checked against it before allocating, and again before each
        refinement of hermite-simpson.
    **options
        chebyshev: ``n`` (fixed size, no adaptivity), ``n_max`` (default 513),
        ``breakpoints``; auto and hermite-simpson (on the output grid x):
        ``refine`` (fixed subdivision, no error control), ``max_points``
        (default 4e6);
        fd-newton: ``n`` (default 1001), ``tol`` (default 1e-10), ``max_iter``.

    Returns
    -------
    ForwardResult

    Raises
    ------
    ValueError
        A parameter out of range (the message names it and the range).
    MemoryLimitError
        The estimated memory is above the limit (a MemoryError and a ValueError;
        the message gives the estimate, the limit and how to raise it).
    ChannelClosedError
        The gap reaches zero: the layer closes the channel (says where).
    ConvergenceError
        No method converged (says which and why).
    """
    t0 = time.perf_counter()
    gamma = v.positive("gamma", gamma)
    kappa = v.kappa(kappa)
    phi0 = v.positive("phi0", phi0)
    p0_bar = v.finite("p0_bar", p0_bar)
    rtol = v.in_range("rtol", rtol, 1e-15, 1e-2)
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}; got {method!r}")
    chosen = "hermite-simpson" if method == "auto" else method
    runners = {"chebyshev": _solve_chebyshev, "hermite-simpson": _solve_hs,
               "fd-newton": _solve_fd, "ivp": _solve_ivp}
    _check_options(method, chosen, runners[chosen], options)
    lo, hi = -1.0 / kappa, 1.0 / kappa
    sampled = any(np.ndim(c) > 0 and not callable(c) for c in (xi, b_over_H))
    if x is None:
        if sampled:
            raise ValueError("x is required when xi or b_over_H are given as samples")
        n_out = 1001
    else:
        n_out = int(np.size(x))
    lim = memory.check(f"solve(method={method!r}) on {n_out} points",
                       memory.estimate_solve(n_out, chosen, **options), max_memory)
    xg = _default_grid(lo, hi) if x is None else v.grid("x", x, lo=lo, hi=hi)
    xi_c = coefficient("xi", xi, lo=lo, hi=hi, x=xg, interp=interp)
    bb_c = coefficient("b_over_H", b_over_H, lo=lo, hi=hi, x=xg, interp=interp, allow_zero=True,
                       upper=v.SLIP_MAX)
    a = phi0 / gamma
    # the coefficients on the output grid, evaluated once: the solvers and the result reuse them
    xi_grid = xi_c(xg)
    xi_out = float(xi_grid[-1] if xg[-1] == hi else xi_c(np.array([hi]))[0])
    g_out = 1.0 + a * xi_out * p0_bar
    if g_out <= _G_CLOSED:
        raise ChannelClosedError(hi, f"at the outlet 1 + a xi p0_bar = {g_out:.3g} with p0_bar = {p0_bar:g}")
    _check_gap_range(a, xi_grid, xi_out, g_out, kappa, phi0, gamma, p0_bar)
    prob = _Problem(lo, hi, a, p0_bar, xi_c, bb_c, rtol, lim, xi_grid, bb_c(xg))

    try:
        sol = runners[chosen](prob, xg, **options) if chosen in ("hermite-simpson", "ivp") else \
            runners[chosen](prob, **options)
    except _NotConverged as exc:
        if method != "auto":
            if isinstance(exc, _TooBig):
                raise exc.error from None
            _raise_failure(prob, chosen, exc)
        first = f"{chosen}: {exc}"
        try:
            sol = _solve_ivp(prob, xg)
            chosen = "ivp"
            sol.message = f"{first}; fell back to ivp: {sol.message}"
        except _NotConverged as exc2:
            _raise_failure(prob, "ivp", exc2, first)
    return _result(prob, xg, sol, chosen, gamma, kappa, phi0, time.perf_counter() - t0, xi_grid)


@functools.lru_cache(maxsize=16)
def _default_grid(lo, hi):
    """The default output grid, 1001 uniform points (read-only; shared by the solves on it)."""
    xg = np.linspace(lo, hi, 1001)
    xg.setflags(write=False)
    return xg


def _check_gap_range(a, xi_grid, xi_out, g_out, kappa, phi0, gamma, p0_bar):
    """Refuse parameters whose gap leaves double precision's comfortable range: the
    estimate is the uniform layer's closed form with the thickest xi, no slip."""
    xi_max = max(float(np.max(xi_grid)), xi_out)
    with np.errstate(over="ignore"):
        g_est = (max(g_out, 1.0) ** 4 + 96.0 * a * xi_max / kappa) ** 0.25 if g_out <= v.GAP_MAX else g_out
    if not g_est <= v.GAP_MAX:
        culprit = ("p0_bar (the outlet gap 1 + (phi0/gamma) xi p0_bar)" if g_out > v.GAP_MAX else
                   "kappa (the channel length 2/kappa)")
        raise ValueError(
            f"phi0/gamma = {a:.3g} (phi0 = {phi0!r}, gamma = {gamma!r}) with p0_bar = {p0_bar!r}, kappa = {kappa!r} "
            f"and xi up to {xi_max:.3g} give a gap of about {g_est:.3g}: the gap must stay below {v.GAP_MAX:g} "
            f"(estimate (g_out^4 + 96 (phi0/gamma) max xi / kappa)^(1/4)); the largest contribution is {culprit}")


_OPTIONS = {}  # runner -> the names of its options (read from its signature once)


def option_names() -> tuple:
    """The keywords :func:`solve` takes beyond the problem's own: ``method``, ``rtol`` and every
    method's options (read from the methods' signatures, as :func:`solve` checks them)."""
    import inspect
    names = ["method", "rtol"]
    for runner in (_solve_chebyshev, _solve_hs, _solve_fd, _solve_ivp):
        names += [n for n in inspect.signature(runner).parameters if n not in ("prob", "xg") and n not in names]
    return tuple(names)


def _check_options(method, chosen, runner, options):
    allowed = _OPTIONS.get(runner)
    if allowed is None:
        import inspect
        allowed = _OPTIONS[runner] = [n for n in inspect.signature(runner).parameters if n not in ("prob", "xg")]
    if not options:
        return
    extra = set(options) - set(allowed)
    if extra:
        via = f" (auto chose {chosen!r})" if method == "auto" else ""
        raise ValueError(f"unknown option(s) for method {chosen!r}{via}: {sorted(extra)}; allowed: {allowed}")


@dataclass
class _Problem:
    lo: float
    hi: float
    a: float
    p0_bar: float
    xi: Coefficient
    bb: Coefficient
    rtol: float
    mem_limit: float = np.inf
    xi_grid: np.ndarray | None = None  # xi and bb on the output grid xg (solve evaluates them once)
    bb_grid: np.ndarray | None = None

    def values(self, x, idx=None):
        """(xi, bb) at x; taken from the output grid's values when x is xg[idx]."""
        if idx is None or self.xi_grid is None:
            return self.xi(x), self.bb(x)
        return self.xi_grid[idx], self.bb_grid[idx]

    def f(self, x, p, XI=None, BB=None):
        XI = self.xi(x) if XI is None else XI
        BB = self.bb(x) if BB is None else BB
        return model.rhs(p, XI, BB, self.a)

    def guess(self, x, idx=None):
        XI, BB = self.values(x, idx)
        return model.frozen_guess(x, XI, BB, a=self.a, p0_bar=self.p0_bar, x_out=self.hi)


@dataclass
class _Solution:
    p_at: Callable
    n_nodes: int
    iterations: int
    error_estimate: float
    message: str
    at_output: np.ndarray | None = None  # values at the output grid, when the solver has them exactly


class _NotConverged(Exception):
    def __init__(self, msg, x=None):
        super().__init__(msg)
        self.x = x


class _TooBig(_NotConverged):
    """A refinement that would exceed the memory limit (auto falls back to ivp)."""

    def __init__(self, error: MemoryLimitError):
        super().__init__(str(error))
        self.error = error


def _raise_failure(prob, method, exc, earlier=""):
    """Turn a failure into ChannelClosedError when the gap closes, else ConvergenceError."""
    xc = _closure_point(prob)
    if xc is not None:
        raise ChannelClosedError(xc, f"found by integrating from the outlet after {method} failed") from None
    where = f" near x = {exc.x:.6g}" if exc.x is not None else ""
    pre = f"{earlier}; " if earlier else ""
    raise ConvergenceError(f"{pre}{method} did not converge{where}: {exc}") from None


def _integrate_from_outlet(prob, **kw):
    """scipy's solve_ivp from the outlet to the inlet, stopping where the gap falls to 1e-6."""
    def fun(x, p):
        return prob.f(np.array([x]), p)

    def closing(x, p):
        return float(model.gap(p[0], prob.xi(np.array([x]))[0], prob.a)) - 1e-6
    closing.terminal = True
    return solve_ivp(fun, (prob.hi, prob.lo), [prob.p0_bar], events=closing, **kw)


def _closure_point(prob):
    """Integrate from the outlet; return x where the gap falls to ~0, or None."""
    try:
        s = _integrate_from_outlet(prob, method="LSODA", rtol=1e-8, atol=1e-10)
    except Exception:
        return None
    if s.t_events and len(s.t_events[0]):
        return float(s.t_events[0][0])
    return None


_GBSV = get_lapack_funcs(("gbsv",), (np.zeros((1, 1)),))[0]


def _solve_banded(l_and_u, ab, b):
    """``scipy.linalg.solve_banded(l_and_u, ab, b, check_finite=False)`` for float arrays
    without its per-call checks: the same LAPACK routine (gbsv) on the same arrays, so the
    same result to the last bit. ``b`` is overwritten (callers pass a temporary)."""
    nl, nu = l_and_u
    a2 = np.zeros((2 * nl + nu + 1, ab.shape[1]))
    a2[nl:, :] = ab
    _, _, x, info = _GBSV(nl, nu, a2, b, overwrite_ab=True, overwrite_b=True)
    if info > 0:
        raise LinAlgError("singular matrix")
    if info < 0:
        raise ValueError(f"illegal value in {-info}-th argument of internal gbsv")
    return x


class _Hermite:
    """The cubic Hermite interpolant of p (slopes f) on X, built on its first call: a
    solve whose caller never asks for p between the nodes does not pay for it."""

    def __init__(self, X, p, slopes: Callable):
        self._args, self._spline = (X, p, slopes), None

    def __call__(self, x):
        if self._spline is None:
            X, p, slopes = self._args
            self._spline = CubicHermiteSpline(X, p, slopes())
        return self._spline(x)


def _damped_update(p, dp, XI, a, X):
    """The damped Newton update of all three Newton solvers: ``(p + s dp, s)`` with the
    largest s of 1, 1/2, 1/4, ... that keeps the gap 1 + a XI p above ``_G_CLOSED`` and
    p finite at every node. Below s = 1e-8 it gives up (_NotConverged at the node
    where the current gap is smallest)."""
    step = 1.0
    while True:
        trial = p + step * dp
        if model.gap(trial, XI, a).min() > _G_CLOSED and np.isfinite(trial).all():
            return trial, step
        step *= 0.5
        if step < 1e-8:
            raise _NotConverged("Newton step cannot keep the gap positive", X[int(np.argmin(model.gap(p, XI, a)))])


# ---------------------------------------------------------------- Chebyshev
def _newton_dense(prob, X, XI, BB, D, p, pb, max_iter=60):
    n = X.size
    scale = max(1.0, np.abs(p).max())
    last = np.inf
    for it in range(1, max_iter + 1):
        f = model.rhs(p, XI, BB, prob.a)
        R = D @ p - f
        R[-1] = p[-1] - pb
        J = D - np.diag(model.drhs_dp(p, XI, BB, prob.a))
        J[-1, :] = 0.0
        J[-1, -1] = 1.0
        try:
            dp = np.linalg.solve(J, -R)
        except np.linalg.LinAlgError:
            raise _NotConverged("singular Newton matrix", X[int(np.argmax(np.abs(R)))]) from None
        p, step = _damped_update(p, dp, XI, prob.a, X)
        size = np.abs(step * dp).max()
        scale = max(1.0, np.abs(p).max())
        if size <= 1e-14 * scale * n or (step == 1.0 and size <= 1e-12 * scale and size >= 0.5 * last):
            return p, it
        last = size
    raise _NotConverged(f"Newton stalled after {max_iter} iterations (last step {size:.2e})",
                        X[int(np.argmax(np.abs(dp)))])


def _cheb_piece(prob, xa, xb, pb, n_fixed, n_max, depth, pieces, counters):
    n = n_fixed or 33
    X = cheb.points(n, xa, xb)
    p = prob.guess(X) + (pb - prob.guess(np.array([xb]))[0])
    while True:
        X = cheb.points(n, xa, xb)
        XI, BB = prob.xi(X), prob.bb(X)
        p, it = _newton_dense(prob, X, XI, BB, cheb.diffmat(n, xa, xb), p, pb)
        counters["it"] += it
        tl = cheb.tail(p)
        if n_fixed or tl < 0.1 * prob.rtol:
            counters["n"] += n
            counters["tail"] = max(counters["tail"], tl * np.abs(p).max())
            pieces.append((xa, xb, p))
            return p[0]
        if 2 * n - 1 > n_max:
            break
        p = cheb.interp(p, xa, xb, cheb.points(2 * n - 1, xa, xb))
        n = 2 * n - 1
    if depth >= 14:
        raise _NotConverged(f"not resolved with {n} points on an interval of width {xb - xa:.3g}", 0.5 * (xa + xb))
    xm = 0.5 * (xa + xb)
    pm = _cheb_piece(prob, xm, xb, pb, n_fixed, n_max, depth + 1, pieces, counters)
    return _cheb_piece(prob, xa, xm, pm, n_fixed, n_max, depth + 1, pieces, counters)


def _solve_chebyshev(prob, n=None, n_max=513, breakpoints=()):
    if n is not None:
        n = v.integer("n", n, 3, 4097)
    n_max = v.integer("n_max", n_max, 9, 4097)
    bps = sorted(float(b) for b in breakpoints)
    for b in bps:
        if not prob.lo < b < prob.hi:
            raise ValueError(f"breakpoints must lie inside ({prob.lo:g}, {prob.hi:g}); got {b!r}")
    edges = [prob.lo, *bps, prob.hi]
    pieces, counters = [], {"it": 0, "n": 0, "tail": 0.0}
    pb = prob.p0_bar
    for xa, xb in reversed(list(zip(edges[:-1], edges[1:]))):
        pb = _cheb_piece(prob, xa, xb, pb, n, n_max, 0, pieces, counters)
    pieces.sort(key=lambda t: t[0])
    starts = np.array([pc[0] for pc in pieces])

    def p_at(x):
        x = np.asarray(x, dtype=float)
        out = np.empty_like(x)
        k = np.clip(np.searchsorted(starts, x, side="right") - 1, 0, len(pieces) - 1)
        for j in np.unique(k):
            m = k == j
            xa, xb, vals = pieces[j]
            out[m] = cheb.interp(vals, xa, xb, x[m])
        return out

    msg = f"converged: {len(pieces)} interval(s), {counters['n']} Chebyshev points"
    return _Solution(p_at, counters["n"], counters["it"], max(counters["tail"], 1e-16), msg)


# ---------------------------------------------------------- Hermite-Simpson
def _hs_newton(prob, X, p, max_iter=60, loose=False, idx=None):
    """Newton on the grid X (``idx``: X is the output grid's xg[idx], whose coefficient
    values are known)."""
    XL, XR = X[:-1], X[1:]
    h = XR - XL
    XM = 0.5 * (XL + XR)
    XI, BB = prob.values(X, idx)
    XIM, BBM = prob.xi(XM), prob.bb(XM)
    a = prob.a
    n = X.size
    last = np.inf
    ab = np.zeros((2, n))
    ab[1, -1] = 1.0
    R = np.empty(n)
    h6, h8 = h / 6.0, h / 8.0
    for it in range(1, max_iter + 1):
        f, df = model.rhs_and_derivative(p, XI, BB, a)
        pl, pr, fl, fr, dfl, dfr = p[:-1], p[1:], f[:-1], f[1:], df[:-1], df[1:]
        pm = 0.5 * (pl + pr) + h8 * (fl - fr)
        gm = model.gap(pm, XIM, a)
        if gm.min() <= _G_CLOSED:
            raise _NotConverged("midpoint gap not positive", XM[int(np.argmin(gm))])
        fm, dfm = model.rhs_and_derivative(pm, XIM, BBM, a)
        R[:-1] = pr - pl - h6 * (fl + 4.0 * fm + fr)
        R[-1] = p[-1] - prob.p0_bar
        ab[1, :-1] = -1.0 - h6 * (dfl + 4.0 * dfm * (0.5 + h8 * dfl))
        ab[0, 1:] = 1.0 - h6 * (4.0 * dfm * (0.5 - h8 * dfr) + dfr)
        dp = _solve_banded((0, 1), ab, -R)
        p, step = _damped_update(p, dp, XI, a, X)
        size = np.abs(step * dp).max()
        scale = max(1.0, np.abs(p).max())
        # quadratic convergence: a step of 1e-7 leaves an error of order 1e-14
        if size <= 1e-14 * scale or (step == 1.0 and size <= 1e-7 * scale and size <= 1e-3 * last) or \
                (loose and step == 1.0 and size <= 1e-9 * scale):
            # f from before the last (tiny) update: good enough to prolongate a guess
            return p, it, f
        last = size
    raise _NotConverged(f"Newton stalled after {max_iter} iterations", X[int(np.argmax(np.abs(dp)))])


def _subdivide(xb, r):
    if r == 1:
        return xb
    t = np.arange(r) / r
    inner = (xb[:-1, None] + (xb[1:] - xb[:-1])[:, None] * t).ravel()
    return np.append(inner, xb[-1])


def _coarsen(xb):
    """Every other node of xb, keeping both ends."""
    idx = np.arange(0, xb.size, 2)
    if idx[-1] != xb.size - 1:
        idx = np.append(idx, xb.size - 1)
    return idx


def _prolong(Xn, Xk, pk, fk):
    """Cubic Hermite interpolation of (pk, fk) on Xk at the nodes Xn, where Xk is
    ``Xn[_coarsen(Xn)]``: copies at shared nodes, the Hermite cubic in between."""
    idx = _coarsen(Xn)
    out = np.empty(Xn.size)
    out[idx] = pk
    i = np.arange(1, Xn.size - 1, 2)  # the fine nodes between coarse ones: every odd one but the last node
    j = np.arange(i.size)  # the coarse interval holding fine node i = 2 j + 1
    x0, x1 = Xk[j], Xk[j + 1]
    h = x1 - x0
    t = (Xn[i] - x0) / h
    h00 = (1 + 2 * t) * (1 - t) ** 2
    h10 = t * (1 - t) ** 2
    h01 = t * t * (3 - 2 * t)
    h11 = t * t * (t - 1)
    out[i] = h00 * pk[j] + h10 * h * fk[j] + h01 * pk[j + 1] + h11 * h * fk[j + 1]
    return out


def _solve_hs(prob, xg, refine=None, max_points=4_000_000):
    """Hermite-Simpson on the output grid (refined by ``refine``), with a Richardson
    error estimate against the grid of every other node, refining the output grid's
    intervals by 2 until the estimate meets the tolerance. The answer is read at the
    output nodes themselves, so no interpolation error enters it."""
    max_points = v.integer("max_points", max_points, 10)
    iters = 0

    last_f = {}
    ALL = slice(None)  # "the grid is xg itself"

    def sub(on, k):
        """The indices into xg of the grid xg[on][k] (None: not a subset of xg)."""
        return None if on is None else (k if on is ALL else on[k])

    def run(X, guess, loose=False, on=None):
        nonlocal iters
        p, it, f = _hs_newton(prob, X, guess, loose=loose, idx=on)
        iters += it
        last_f[X.size] = f
        return p

    def hermite(X, p):
        f = prob.f(X, p) if X.size not in last_f else last_f[X.size]
        return lambda Xn: _prolong(Xn, X, p, f)

    def nested(X, on=None):
        """Newton on X (= xg[on], if on is not None); on large grids (> 4097 points) started
        from coarser subsets of X (nested iteration), which leaves one or two Newton steps on
        the fine grid. On smaller grids the frozen-coefficient guess is cheaper (measured
        with ``bench``)."""
        chain = [np.arange(X.size)]
        while chain[-1].size > 4097:
            chain.append(chain[-1][_coarsen(X[chain[-1]])])
        Xk = X[chain[-1]]
        onk = sub(on, chain[-1])
        pk = run(Xk, prob.guess(Xk, onk), loose=len(chain) > 1, on=onk)
        for level, idx in enumerate(reversed(chain[:-1])):
            Xn = X[idx]
            pk = run(Xn, hermite(Xk, pk)(Xn), loose=level < len(chain) - 2, on=sub(on, idx))
            Xk = Xn
        return pk

    if refine is not None:
        r = v.integer("refine", refine, 1)
        X = _subdivide(xg, r)
        on = ALL if r == 1 else None
        p = nested(X, on)
        # Richardson estimate against every other node (one more solve, started from p)
        idx = _coarsen(X)
        est = float(np.abs(p[idx] - run(X[idx], p[idx].copy(), on=sub(on, idx))).max()) / 15.0 \
            if X.size >= 5 else 0.0
        msg = f"converged on {X.size} points (refine = {r}, no error control), Richardson error estimate {est:.2e}"
    else:
        if xg.size >= 5:
            ic = _coarsen(xg)
            Xc = xg[ic]
            pc = nested(Xc, ic)
            r, X, on = 1, xg, ALL
            p = run(X, hermite(Xc, pc)(X), on=on)
        else:
            Xc, r, on = xg, 2, None
            pc = run(Xc, prob.guess(Xc, ALL), on=ALL)
            X = _subdivide(xg, 2)
            p = run(X, hermite(Xc, pc)(X))
        while True:
            est = float(np.abs(p[_coarsen(X)] - pc).max()) / 15.0 if Xc.size != X.size else np.inf
            goal = prob.rtol * max(1.0, np.abs(p).max())
            if est <= goal:
                break
            n_next = 2 * r * (xg.size - 1) + 1
            if n_next > max_points:
                raise _NotConverged(f"error estimate {est:.2e} above tolerance on the largest grid "
                                    f"({X.size} points; max_points = {max_points})", None)
            # at fourth order each doubling divides the error by 16 at best: if even that cannot
            # reach the goal within max_points, stop now instead of refining in vain
            doublings = int(np.ceil(np.log(est / goal) / np.log(16.0))) if np.isfinite(est) else 0
            if doublings > 1 and r * 2 ** doublings * (xg.size - 1) + 1 > max_points:
                raise _NotConverged(f"error estimate {est:.2e} on {X.size} points would need about {doublings} more "
                                    f"doublings at fourth order, beyond max_points = {max_points}", None)
            need = memory.estimate_solve(xg.size, "hermite-simpson", refine=2 * r)
            if need > prob.mem_limit:
                raise _TooBig(MemoryLimitError(
                    f"hermite-simpson refining to {n_next} points (error estimate {est:.2e} above tolerance on "
                    f"{X.size} points)", need, prob.mem_limit))
            Xc, pc = X, p
            r *= 2
            X, on = _subdivide(xg, r), None
            p = run(X, hermite(Xc, pc)(X))
        msg = f"converged on {X.size} points (output grid x {r}), Richardson error estimate {est:.2e}"
    spline = _Hermite(X, p, lambda: prob.f(X, p, *prob.values(X, on)))
    exact = p[::r] if X.size == r * (xg.size - 1) + 1 else None
    return _Solution(spline, X.size, iters, est, msg, exact)


# ------------------------------------------------------------- FD-Newton
def _fd_residual(prob, p, XI, BB, hstep):
    """The paper's residual R = A Dp + 12 (g + bb), A = g^3 (g + 4 bb), and its banded Jacobian."""
    n, a = p.size, prob.a
    g = model.gap(p, XI, a)
    Dp = np.empty(n)
    Dp[0] = (-3.0 * p[0] + 4.0 * p[1] - p[2]) / (2.0 * hstep)
    Dp[1:-1] = (p[2:] - p[:-2]) / (2.0 * hstep)
    Dp[-1] = 0.0
    A = g**3 * (g + 4.0 * BB)
    R = A * Dp + 12.0 * (g + BB)
    R[-1] = p[-1] - prob.p0_bar
    return g, Dp, A, R


def _fd_jacobian(prob, g, Dp, A, XI, BB, hstep):
    a, n = prob.a, g.size
    dA = (4.0 * g**3 + 12.0 * BB * g**2) * a * XI
    diag = dA * Dp + 12.0 * a * XI
    # banded storage, (l, u) = (1, 2): ab[u + i - j, j] = J[i, j]
    ab = np.zeros((4, n))
    ab[2, :] = diag
    ab[2, 0] += A[0] * (-3.0 / (2.0 * hstep))
    ab[1, 1] = A[0] * (4.0 / (2.0 * hstep))  # J[0, 1]
    ab[0, 2] = A[0] * (-1.0 / (2.0 * hstep))  # J[0, 2]
    ab[1, 2:] = A[1:-1] / (2.0 * hstep)  # J[i, i+1], i = 1..n-2
    ab[3, :-2] = -A[1:-1] / (2.0 * hstep)  # J[i, i-1], i = 1..n-2
    ab[2, -1] = 1.0
    ab[3, -2] = 0.0
    return ab


def _fd_error_estimate(prob, p, XI, BB, hstep):
    """Linearised global error of the scheme from its truncation error.

    The central difference is p' + (h^2/6) p^(3) + O(h^4), the inlet's one-sided one
    p' - (h^2/3) p^(3) + O(h^3); so the exact solution leaves the residual A tau, and
    the discrete solution differs from it by e = -J^-1 (A tau). p^(3) = (p')'' is
    taken from second differences of the computed p' = f(x, p)."""
    g, Dp, A, _ = _fd_residual(prob, p, XI, BB, hstep)
    f = model.dpdx_of_gap(g, BB)
    d3 = np.empty(p.size)
    d3[1:-1] = (f[2:] - 2.0 * f[1:-1] + f[:-2]) / hstep**2
    d3[0], d3[-1] = d3[1], d3[-2]
    tau = hstep**2 / 6.0 * d3
    tau[0] = -hstep**2 / 3.0 * d3[0]
    rhs = A * tau
    rhs[-1] = 0.0
    e = _solve_banded((1, 2), _fd_jacobian(prob, g, Dp, A, XI, BB, hstep), -rhs)
    return float(np.abs(e).max())


def _solve_fd(prob, n=1001, tol=1e-10, max_iter=100):
    n = v.integer("n", n, 4)
    tol = v.positive("tol", tol)
    X = np.linspace(prob.lo, prob.hi, n)
    hstep = X[1] - X[0]
    XI, BB = prob.xi(X), prob.bb(X)
    a = prob.a
    p = prob.guess(X)
    for it in range(1, max_iter + 1):
        g, Dp, A, R = _fd_residual(prob, p, XI, BB, hstep)
        size = np.abs(R) / (np.abs(A * Dp) + 12.0 * np.abs(g + BB))
        size[-1] = abs(R[-1]) / max(1.0, abs(prob.p0_bar))
        if size.max() < tol:
            break
        ab = _fd_jacobian(prob, g, Dp, A, XI, BB, hstep)
        dp = _solve_banded((1, 2), ab, -R)
        p, step = _damped_update(p, dp, XI, a, X)
        if step == 1.0 and np.abs(dp).max() <= 1e-13 * max(1.0, np.abs(p).max()):
            break  # the update is at roundoff level: the residual cannot fall further at this n
    else:
        raise _NotConverged(f"relative residual {size.max():.2e} > tol = {tol:g} after {max_iter} Newton iterations",
                            X[int(np.argmax(size))])
    est = _fd_error_estimate(prob, p, XI, BB, hstep)
    return _Solution(_Hermite(X, p, lambda: prob.f(X, p)), n, it - 1, est,
                     f"converged: relative residual {size.max():.2e} after {it - 1} Newton iterations on {n} nodes, "
                     f"truncation error estimate {est:.2e}")


# ------------------------------------------------------------------ IVP
def _solve_ivp(prob, xg=None, integrator="DOP853"):
    def run(tol):
        s = _integrate_from_outlet(prob, method=integrator, rtol=tol, atol=tol * max(1.0, abs(prob.p0_bar)),
                                   dense_output=True)
        if s.status == 1:
            raise _NotConverged("gap reached zero", float(s.t_events[0][0]))
        if not s.success:
            raise _NotConverged(s.message, float(s.t[-1]))
        return s

    s = run(prob.rtol)
    # error estimate: the difference from a run at 10 x the tolerance (DOP853's global error
    # grows with its tolerance; measured on the closed forms: 0.5 to 30 times the true error)
    loose = run(min(10.0 * prob.rtol, 1e-1))
    pts = s.t if xg is None else np.union1d(s.t, xg)
    est = float(np.abs(s.sol(pts)[0] - loose.sol(pts)[0]).max())

    def p_at(x):
        x = np.asarray(x, dtype=float)
        return s.sol(x)[0]
    return _Solution(p_at, s.t.size, 0, est, f"{integrator}: {s.message} ({s.nfev} evaluations; error estimate "
                                              f"{est:.2e} from a run at 10 x rtol)")


def _result(prob, xg, sol, method, gamma, kappa, phi0, wall, XI):
    p = np.asarray(sol.p_at(xg) if sol.at_output is None else sol.at_output, dtype=float)
    BB = prob.bb_grid
    g = model.gap(p, XI, prob.a)
    bad = ~np.isfinite(p)
    if np.any(bad):
        raise ConvergenceError(f"{method} produced a non-finite pressure at x = {xg[np.flatnonzero(bad)[0]]:.6g}")
    if np.any(g <= _G_CLOSED):
        raise ChannelClosedError(float(xg[int(np.argmin(g))]), f"{method} solution has gap {g.min():.3g}")
    dpdx = model.dpdx_of_gap(g, BB)
    arrays = dict(x=xg.copy(), p=p, dpdx=dpdx, h=-XI * p, gap=g, shear_bottom=model.bottom_shear(g, BB),
                  xi=XI, b_over_H=BB)
    for name, arr in arrays.items():
        if not np.all(np.isfinite(arr)):
            i = int(np.flatnonzero(~np.isfinite(arr))[0])
            raise ConvergenceError(f"{method} produced a non-finite {name} at x = {xg[i]:.6g}")
        arr.setflags(write=False)
    # no estimate is below the rounding of p itself
    est = max(float(sol.error_estimate), np.finfo(float).eps * float(np.abs(p).max()))
    if not np.isfinite(est):
        raise ConvergenceError(f"{method} produced a non-finite error estimate ({sol.error_estimate!r})")
    return ForwardResult(**arrays, gamma=gamma, kappa=kappa, phi0=phi0, p0_bar=prob.p0_bar, method=method,
                         message=sol.message, n_nodes=sol.n_nodes,
                         newton_iterations=sol.iterations, error_estimate=est,
                         wall_time_s=wall, pressure_at=sol.p_at, xi_at=prob.xi, b_over_H_at=prob.bb)
