"""Inverse problems A, B and C (paper section III.C), derived from the flux
condition p' g^3 (g + 4 bb) + 12 (g + bb) = 0 and the Winkler relation
p = (g - 1) / (a xi), a = phi0 / gamma (see :mod:`ehd_reduced.model`).

- A, slip for a target gap, layer given. With p = (g - 1)/(a xi) known and
  t = g^3 p', the flux condition is linear in bb::

      bb = -(g / 4) (12 + t) / (3 + t),

  so bb >= 0 needs -12 <= t < -3; p0_bar = (g_out - 1) / (a xi_out).
- B, layer for a target gap, slip given. The flux condition fixes p' from the
  target alone, so p is a quadrature::

      p(x) = p0_bar + int_x^{1/kappa} 12 (g + bb) / (g^3 (g + 4 bb)) dx',

  with xi(1/kappa) = 1, i.e. p0_bar = (g_out - 1) / a, and then
  xi = (g - 1) / (a p).
- C, slip for a target bottom shear tau with the gap known. The bottom shear is
  tau = 6 / (g (g + 4 bb)), so::

      bb = (g / 4) (6 / (g^2 tau) - 1),

  and bb >= 0 needs tau <= 6 / g^2. (The paper's printed formula for C has
  the bracket inverted; this one returns bb = 0 for the no-slip shear 6/g^2.)

Regularisation, as in the paper: a negative xi or bb is shifted up by its most
negative value (xi additionally by a floor, since a layer needs a positive
thickness); xi is scaled to a maximum of 1 with beta and phi0 scaled by the
same factor (exact: a xi is unchanged); slip above ``b_cap`` H is scaled down
to ``b_cap``. Each step that fires is listed in ``regularisation``; with
``regularize=False`` a target that needs an unphysical input raises
:class:`InfeasibleTargetError` saying where and why.

The scale step leaves the achieved gap unchanged; the shift and the cap change
it (or the shear). So every design is verified after regularisation: the
forward solve of the design (for C, the bottom shear of the slip) is compared
with the target, and a miss by more than ``tol`` (relative; default 1e-6)
raises :class:`InfeasibleTargetError` saying where, by how much, which step
made it miss and why the target is infeasible, unless that step is named in
``accept`` (e.g. ``inverse_c(..., accept=("cap",))``, as the paper's figure 6
does with its slip cap at 10 H): then the miss is listed in ``accepted``.
Never silently: a result either meets its target within ``tol`` or says in
``accepted`` by how much it does not.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.interpolate import make_interp_spline
from scipy.optimize import minimize_scalar

from . import _cheb as cheb
from . import _validate as v
from . import memory, model
from ._coef import coefficient
from .errors import ConvergenceError, InfeasibleTargetError, UnresolvedError
from .forward import ForwardResult, solve

__all__ = ["inverse_a", "inverse_b", "inverse_c", "DesignResult", "SlipDesign"]

_FINE = 8001  # grid on which minima/maxima of designed functions are located


@dataclass(frozen=True)
class DesignResult:
    """A designed system and its verification by a forward solve.

    ``x``: grid; ``xi``, ``b_over_H``: the design (or the given input) on it;
    ``gap_target``; ``gap``: the gap that the forward solve of the design
    gives; ``target_error``: max |gap - gap_target|; ``beta``, ``phi0``
    (after any rescaling), ``p0_bar``, ``gamma``, ``kappa``;
    ``regularisation``: tuple of the steps that fired (empty when none was
    needed); ``tol``: the tolerance the design was verified to, relative to
    the largest target gap; ``accepted``: the misses beyond ``tol`` that the
    caller accepted (``accept=``), empty when the target is met within
    ``tol``; ``forward``: the verifying :class:`ForwardResult`; ``xi_at`` and
    ``b_over_H_at``: the design as callables of x.
    """

    problem: str
    x: np.ndarray
    xi: np.ndarray
    b_over_H: np.ndarray
    gap_target: np.ndarray
    gap: np.ndarray
    target_error: float
    gamma: float
    kappa: float
    beta: float | None
    phi0: float
    p0_bar: float
    regularisation: tuple
    tol: float
    accepted: tuple
    forward: ForwardResult = field(repr=False)
    xi_at: Callable = field(repr=False, compare=False)
    b_over_H_at: Callable = field(repr=False, compare=False)
    layer_model: dict | None = field(default=None, compare=False)

    @property
    def regularised(self) -> bool:
        return bool(self.regularisation)


@dataclass(frozen=True)
class SlipDesign:
    """Result of inverse problem C: slip for a target bottom shear.

    ``shear``: the bottom shear 6/(g (g + 4 bb)) of the designed slip on the
    given gap; ``target_error``: max |shear - shear_target| / shear_target;
    ``regularisation``, ``tol``, ``accepted`` as in :class:`DesignResult`.
    """

    x: np.ndarray
    b_over_H: np.ndarray
    shear_target: np.ndarray
    shear: np.ndarray
    regularisation: tuple
    target_error: float
    tol: float
    accepted: tuple
    b_over_H_at: Callable = field(repr=False, compare=False)


def design_grid(x, kappa):
    lo, hi = -1.0 / kappa, 1.0 / kappa
    if x is None:
        return np.linspace(lo, hi, 1001)
    return v.grid("x", x, lo=lo, hi=hi)


SPLINE_POINTS = 8001


def fast_spline(fn, lo, hi, floor=None):
    """A quintic spline through ``fn`` on a fine uniform grid: the designed function as a
    cheap callable (evaluation O(1) per point; error of order h^6, below 1e-10 for the
    paper's cases, checked by the round-trip tests)."""
    xs = np.linspace(lo, hi, SPLINE_POINTS)
    spl = make_interp_spline(xs, fn(xs), k=5)

    def out(z):
        v = spl(np.clip(np.asarray(z, dtype=float), lo, hi))
        return v if floor is None else np.maximum(v, floor)  # a spline may undershoot a bound by round-off
    return out


def _extremum(fn, lo, hi, x):
    """(min, x of min, max, x of max) of fn on [lo, hi]: located on a fine grid, then
    refined by a bounded scalar search between the neighbouring grid points."""
    xs = np.union1d(np.linspace(lo, hi, _FINE), x)
    vals = fn(xs)
    out = []
    for k, sign in ((int(np.argmin(vals)), 1.0), (int(np.argmax(vals)), -1.0)):
        best_v, best_x = float(vals[k]), float(xs[k])
        a, b = xs[max(k - 1, 0)], xs[min(k + 1, xs.size - 1)]
        r = minimize_scalar(lambda z: sign * float(fn(np.array([z]))[0]), bounds=(a, b), method="bounded",
                            options=dict(xatol=1e-12))
        if r.success and r.fun < sign * best_v:
            best_v, best_x = sign * float(r.fun), float(r.x)
        out += [best_v, best_x]
    return tuple(out)


def regularise_slip(bb_fn, lo, hi, x, b_cap, regularize, problem, why):
    """Shift a negative slip up and cap a large one (the paper's regularisation).

    Returns (callable, steps, changing): ``steps`` describe every step that fired,
    ``changing`` maps the steps that change the achieved output ("shift", "cap") to
    the reason the target needs them; ``why(kind, x)`` gives that reason."""
    steps, changing = [], {}
    bmin, xmin, bmax, xmax = _extremum(bb_fn, lo, hi, x)
    if not (np.isfinite(bmin) and np.isfinite(bmax)):
        xb = xmin if not np.isfinite(bmin) else xmax
        raise InfeasibleTargetError(f"needs an unbounded slip in inverse {problem}", xb, reason=why("negative", xb))
    shift = 0.0
    if bmin < 0.0 and bmin > -1e-12 * max(1.0, bmax):
        bmin = 0.0  # round-off in a zero slip, not a target that needs negative slip
    if bmin < 0.0:
        if not regularize:
            raise InfeasibleTargetError(f"needs negative slip (b/H = {bmin:.4g}) in inverse {problem}", xmin,
                                        reason=why("negative", xmin))
        shift = -bmin
        steps.append(f"shift: slip raised by {shift:.6g} H (most negative b/H = {bmin:.6g} at x = {xmin:.6g})")
        changing["shift"] = why("negative", xmin)
        bmax += shift
    scale = 1.0
    if bmax > b_cap:
        if not regularize:
            raise InfeasibleTargetError(f"needs slip b/H = {bmax:.4g} > b_cap = {b_cap:g} in inverse {problem}", xmax,
                                        reason=why("cap", xmax))
        scale = b_cap / bmax
        steps.append(f"cap: slip scaled by {scale:.6g} so that max b/H = {b_cap:g} (was {bmax:.6g} at x = {xmax:.6g})")
        changing["cap"] = why("cap", xmax)

    def exact(z):
        return np.maximum((bb_fn(z) + shift) * scale, 0.0)
    return fast_spline(exact, lo, hi, floor=0.0), steps, changing


def accept_arg(accept, problem, allowed):
    if isinstance(accept, str):
        accept = (accept,)
    try:
        acc = tuple(accept)
    except TypeError:
        raise ValueError(f"accept must be a tuple of step names from {allowed}; got {accept!r}") from None
    bad = [a for a in acc if a not in allowed]
    if bad:
        raise ValueError(f"accept must name steps of inverse {problem} from {allowed}; got {bad}")
    return frozenset(acc)


def _verify(problem, what, x, got, target, scale, tol, changing, accept, hint):
    """Check the achieved output against the target after regularisation.

    The miss |got - target| / scale is compared with ``tol`` (``hint`` says what
    ``scale`` is). Within tol: nothing to say. Beyond tol: if the steps that change
    the output are all in ``accept``, return the accepted misses for the result; if
    some are not, raise InfeasibleTargetError saying where, by how much, which step
    and why; if no such step fired, the design is not resolved (ConvergenceError)."""
    err = np.abs(got - target)
    rel = err / scale
    i = int(np.argmax(rel))
    if rel[i] <= tol:
        return ()
    xw, gw, tw = float(x[i]), float(got[i]), float(target[i])
    miss = float(err[i])
    by = f"{miss:.4g} ({float(rel[i]):.3g} {hint})"
    fired = [k for k in ("shift", "cap") if k in changing]
    step = " and ".join(fired) if fired else None
    if step is None:
        raise ConvergenceError(f"inverse {problem}: the verifying forward solve misses the target {what} by "
                               f"{by}, tol {tol:g}, at x = {xw:.6g} ({what} {gw:.6g} against {tw:.6g}) "
                               f"although no regularisation changed the design: the design is not resolved "
                               f"(a target varying too fast for the grid?)")
    if all(k in accept for k in fired):
        return (f"{step}: {what} misses its target by up to {by} at x = {xw:.6g} "
                f"({gw:.6g} against {tw:.6g}), accepted",)
    reason = "; ".join(f"{k}: {changing[k]}" for k in fired)
    raise InfeasibleTargetError(
        f"{what} missed by {by}", xw,
        f"inverse {problem}: the regularised design gives {gw:.6g} against the target {tw:.6g}, tol {tol:g}; "
        f"the {step} step made it miss; pass accept=({', '.join(repr(k) for k in fired)},) to take the "
        f"regularised design anyway", miss=miss, step=step, reason=f"the target is infeasible: {reason}")


def _slip_reason_c(g, tau, b_cap):
    def why(kind, xw):
        z = np.array([xw])
        gz, tz = float(g(z)[0]), float(tau(z)[0])
        if kind == "negative":
            return (f"the target shear {tz:.4g} at x = {xw:.6g} is above the no-slip shear 6/gap^2 = "
                    f"{6.0 / gz**2:.4g} (gap {gz:.4g}): slip can only lower the bottom shear")
        b = 0.25 * gz * (6.0 / (gz**2 * tz) - 1.0)
        return (f"the target shear {tz:.4g} at x = {xw:.6g} (gap {gz:.4g}) needs b/H = (gap/4)(6/(gap^2 tau) - 1) "
                f"= {b:.4g} > b_cap = {b_cap:g}: a shear far below the no-slip value 6/gap^2 = {6.0 / gz**2:.4g} "
                f"needs a long slip length")
    return why


def inverse_c(shear, gap, *, kappa, x=None, b_cap=10.0, regularize=True, accept=(), tol=1e-6, interp="pchip",
              max_memory=None) -> SlipDesign:
    """Inverse problem C: slip b/H that gives a target bottom-wall shear rate.

    Parameters
    ----------
    shear : number, callable or samples on x
        Target dv_x/dy at y = 0 (units of the shear scale Q/(gamma L)/(gamma L)); > 0.
    gap : number, callable or samples on x
        The (known) gap, > 0.
    kappa : float
        x_c / L, in [1e-12, 1e12].
    x : output grid (default 1001 points on [-1/kappa, 1/kappa]).
    b_cap : float
        Largest slip allowed, in units of H (the paper caps near 10 H).
    regularize : bool
        Shift/cap as the paper does; if False, a target that needs it raises at once.
    accept : tuple of "shift", "cap"
        Regularisation steps whose miss of the target is accepted (reported in
        ``accepted``). By default none: a regularised slip whose shear misses the
        target by more than ``tol`` raises InfeasibleTargetError.
    tol : float
        Largest accepted max |shear - target| / target (default 1e-6).
    max_memory : memory limit (see :mod:`ehd_reduced.memory`).
    """
    kappa = v.kappa(kappa)
    b_cap = v.positive("b_cap", b_cap)
    tol = v.in_range("tol", tol, 0.0, 1.0, lo_open=True)
    acc = accept_arg(accept, "C", ("shift", "cap"))
    lo, hi = -1.0 / kappa, 1.0 / kappa
    memory.check(f"inverse_c on {1001 if x is None else np.size(x)} points",
                 memory.estimate_inverse("C", 1001 if x is None else int(np.size(x))), max_memory)
    xg = design_grid(x, kappa)
    tau = coefficient("shear", shear, lo=lo, hi=hi, x=xg, interp=interp)
    g = coefficient("gap", gap, lo=lo, hi=hi, x=xg, interp=interp)

    def raw(z):
        gz = g(z)
        return 0.25 * gz * (6.0 / (gz**2 * tau(z)) - 1.0)
    bb_fn, steps, changing = regularise_slip(raw, lo, hi, xg, b_cap, regularize, "C", _slip_reason_c(g, tau, b_cap))
    b = bb_fn(xg)
    target = tau(xg)
    got = model.bottom_shear(g(xg), b)
    rel = np.abs(got - target) / target
    accepted = _verify("C", "bottom shear", xg, got, target, target, tol, changing, acc, "relative")
    for arr in (b, target, got):
        arr.setflags(write=False)
    return SlipDesign(x=xg, b_over_H=b, shear_target=target, shear=got, regularisation=tuple(steps),
                      target_error=float(rel.max()), tol=tol, accepted=accepted, b_over_H_at=bb_fn)


def _slip_reason_a(g, P, dP, b_cap):
    def why(kind, xw):
        z = np.array([xw])
        gz, pz, dpz = float(g(z)[0]), float(P(z)[0]), float(dP(z)[0])
        t = gz**3 * dpz
        head = (f"at x = {xw:.6g} the target gap {gz:.4g} fixes p = (gap - 1)/(a xi) = {pz:.4g} and "
                f"dp/dx = {dpz:.4g}")
        if kind == "cap":
            bb = -0.25 * gz * (12.0 + t) / (3.0 + t)
            return (f"{head}, close to the perfect-slip gradient -3/gap^3 = {-3.0 / gz**3:.4g}: it needs "
                    f"b/H = {bb:.4g} > b_cap = {b_cap:g}")
        if dpz >= 0.0:
            return f"{head} >= 0: the pressure would rise along the flow, which no slip can make (p' < 0 always)"
        if t < -12.0:
            return (f"{head}, steeper than flow without slip allows (-12/gap^3 = {-12.0 / gz**3:.4g}): only a "
                    f"negative slip length steepens the gradient")
        return (f"{head}, shallower than even perfect slip allows (-3/gap^3 = {-3.0 / gz**3:.4g}): no positive "
                f"slip length gives it")
    return why


def inverse_a(gap, xi=1.0, *, gamma, kappa, phi0, beta=None, x=None, b_cap=10.0, regularize=True, accept=(),
              tol=None, interp="pchip", max_memory=None) -> DesignResult:
    """Inverse problem A: slip b/H (and p0_bar) that give a target gap for a given layer xi.

    The paper's Winkler layer: the method module of the front (:mod:`ehd_reduced.front`),
    which also takes the layer's physics and the extended models.

    Parameters
    ----------
    gap : number, callable or samples on x
        Target gap (deformed height over H), > 0, not equal to 1 at the outlet.
    xi : number, callable or samples on x
        The layer profile Delta / max Delta, > 0.
    gamma, kappa, phi0 : float
        Dimensionless groups (see :mod:`ehd_reduced.params`); ``beta`` is carried along.
    b_cap : float
        Largest slip allowed (units of H).
    regularize : bool
        Shift a negative slip up and cap a large one as the paper does; if False, a
        target that needs either raises at once.
    accept : tuple of "shift", "cap"
        Regularisation steps whose miss of the target is accepted (reported in
        ``accepted``). By default none: a regularised design whose verifying forward
        solve misses the target gap by more than ``tol`` raises InfeasibleTargetError.
    tol : float
        Largest accepted max |gap - target| / max target (default 1e-6).
    max_memory : memory limit (see :mod:`ehd_reduced.memory`).
    """
    tol = 1e-6 if tol is None else tol
    gamma = v.positive("gamma", gamma)
    kappa = v.kappa(kappa)
    phi0 = v.positive("phi0", phi0)
    b_cap = v.positive("b_cap", b_cap)
    tol = v.in_range("tol", tol, 0.0, 1.0, lo_open=True)
    acc = accept_arg(accept, "A", ("shift", "cap"))
    lo, hi = -1.0 / kappa, 1.0 / kappa
    n = 1001 if x is None else int(np.size(x))
    memory.check(f"inverse_a on {n} points", memory.estimate_inverse("A", n), max_memory)
    xg = design_grid(x, kappa)
    g = coefficient("gap", gap, lo=lo, hi=hi, x=xg, interp=interp)
    xi_c = coefficient("xi", xi, lo=lo, hi=hi, x=xg, interp=interp)
    a = phi0 / gamma
    P = _adapt_target(lambda z: (g(z) - 1.0) / (a * xi_c(z)), lo, hi, (("gap", g), ("xi", xi_c)),
                      None if beta is None else beta / kappa)
    dP = P.derivative()
    p0_bar = float(P(np.array([hi]))[0])

    def raw(z):
        gz = g(z)
        t = gz**3 * dP(z)
        with np.errstate(divide="ignore", invalid="ignore"):
            return -0.25 * gz * (12.0 + t) / (3.0 + t)
    bb_fn, steps, changing = regularise_slip(raw, lo, hi, xg, b_cap, regularize, "A", _slip_reason_a(g, P, dP, b_cap))
    fwd = solve(xi_c, bb_fn, gamma=gamma, kappa=kappa, phi0=phi0, p0_bar=p0_bar, x=xg, interp=interp,
                max_memory=max_memory)
    return design_result("A", xg, g, fwd, gamma, kappa, beta, phi0, p0_bar, steps, changing, acc, tol, xi_c, bb_fn)


def _adapt_target(fn, lo, hi, inputs, thickness):
    """cheb.adapt of a function of the target gap and the other inputs; one it cannot resolve
    (a step or a kink) raises a ValueError naming the input that is not smooth and where.
    ``inputs`` ((name, callable), ...), the target gap's first; ``thickness`` beta / kappa
    (the layer's thickness in units of x) or None."""
    try:
        return cheb.adapt(fn, lo, hi)
    except UnresolvedError as exc:
        a, b = exc.a, exc.b
    name = None
    for nm, f in inputs:  # which input is not smooth there: unresolved on [a, b] by the finest interpolant
        vals = np.asarray(f(cheb.points(1025, a, b)), dtype=float)
        if not (np.all(np.isfinite(vals)) and cheb.tail(vals) < 1e-14):
            name = nm
            break
    where = (f"near x = {0.5 * (a + b):.4g} (adaptive Chebyshev interpolation does not resolve it on "
             f"[{a:.6g}, {b:.6g}], {b - a:.2g} wide)")
    scale = "" if thickness is None else f" (its thickness: beta / kappa = {thickness:.3g} in units of x)"
    if name in (None, "gap"):
        what = "target gap" if name else f"target gap with this {inputs[1][0]}"
        raise ValueError(f"{what} not smooth {where}: the target gap must be smooth on the scale of the layer"
                         f"{scale}; a step or a kink is not a gap a layer can make: smooth it over at least that "
                         "width (e.g. a tanh((x - x0) / w) step)") from None
    raise ValueError(f"{name} not smooth {where}: the inverse problem needs a smooth {name}; smooth its step or "
                     "kink") from None


def _layer_reason_b(g, p_of, a0, p0_raw, g_out):
    def why(xw):
        z = np.array([xw])
        gz, pz = float(g(z)[0]), float(p_of(z)[0])
        head = (f"xi = (gap - 1)/(a p) must be > 0, so the gap must be above 1 where p > 0 and below 1 (suction) "
                f"where p < 0; the flux condition makes p fall along the channel to the outlet value "
                f"p0_bar = {p0_raw:.4g} (outlet gap {g_out:.4g} with xi(1/kappa) = 1)")
        if abs(gz - 1.0) < 1e-12:
            return f"{head}, and a gap of exactly 1 at x = {xw:.6g}, where p = {pz:.4g}, needs zero thickness"
        if gz < 1.0:
            return (f"{head}: at x = {xw:.6g} the target gap {gz:.4g} < 1 needs suction (p < 0) but p = {pz:.4g}; "
                    f"a gap below 1 can lie only downstream of where p changes sign, elsewhere it needs a "
                    f"negative layer")
        return (f"{head}: at x = {xw:.6g} the target gap {gz:.4g} > 1 needs p > 0 but p = {pz:.4g}; a gap above 1 "
                f"can lie only upstream of where p changes sign, elsewhere it needs a negative layer")
    return why


def inverse_b(gap, b_over_H=0.0, *, gamma, kappa, phi0, beta, x=None, xi_floor=1e-3, regularize=True, accept=(),
              tol=None, interp="pchip", max_memory=None) -> DesignResult:
    """Inverse problem B: the layer profile xi (with beta, phi0, p0_bar) that gives a target gap.

    The paper's Winkler layer: the method module of the front (:mod:`ehd_reduced.front`),
    which also takes the layer's physics and the extended models.

    Parameters
    ----------
    gap : number, callable or samples on x
        Target gap (deformed height over H), > 0, not equal to 1 at the outlet.
    b_over_H : number, callable or samples on x
        Slip on the bottom wall (b / H >= 0).
    gamma, kappa : float
        H / L and x_c / L.
    phi0, beta : float
        The starting deflection scale and thickness ratio (before rescaling).
    xi_floor : float
        After a shift, the thinnest layer as a fraction of the thickest (must be > 0).
    regularize : bool
        Shift a negative xi up (the paper's regularisation); if False, a target that
        needs a non-positive thickness raises at once. The scale step (max xi = 1
        with beta and phi0 rescaled) is exact and always applied.
    accept : tuple of "shift"
        ``("shift",)`` accepts a shifted design that misses the target (reported in
        ``accepted``). By default a shifted design whose verifying forward solve
        misses the target gap by more than ``tol`` raises InfeasibleTargetError.
    tol : float
        Largest accepted max |gap - target| / max target (default 1e-6).
    max_memory : memory limit (see :mod:`ehd_reduced.memory`).

    Returns
    -------
    DesignResult with ``beta`` and ``phi0`` rescaled so that max xi = 1.
    """
    tol = 1e-6 if tol is None else tol
    gamma = v.positive("gamma", gamma)
    kappa = v.kappa(kappa)
    phi0 = v.positive("phi0", phi0)
    beta = v.positive("beta", beta)
    xi_floor = v.in_range("xi_floor", xi_floor, 0.0, 1.0, lo_open=True, hi_open=True)
    tol = v.in_range("tol", tol, 0.0, 1.0, lo_open=True)
    acc = accept_arg(accept, "B", ("shift",))
    lo, hi = -1.0 / kappa, 1.0 / kappa
    n = 1001 if x is None else int(np.size(x))
    memory.check(f"inverse_b on {n} points", memory.estimate_inverse("B", n), max_memory)
    xg = design_grid(x, kappa)
    g = coefficient("gap", gap, lo=lo, hi=hi, x=xg, interp=interp)
    bb = coefficient("b_over_H", b_over_H, lo=lo, hi=hi, x=xg, interp=interp, allow_zero=True, upper=v.SLIP_MAX)
    a0 = phi0 / gamma
    g_out = float(g(np.array([hi]))[0])
    if abs(g_out - 1.0) < 1e-12:
        raise ValueError("gap at the outlet must differ from 1 for inverse B (xi(1/kappa) = 1 "
                         f"needs a non-zero outlet pressure); got gap(1/kappa) = {g_out!r}")
    p0_raw = (g_out - 1.0) / a0
    F = _adapt_target(lambda z: -model.dpdx_of_gap(g(z), bb(z)), lo, hi, (("gap", g), ("b_over_H", bb)),
                      beta / kappa)
    I = F.integral_from_right()

    def p_of(z):
        return p0_raw + I(z)

    why = _layer_reason_b(g, p_of, a0, p0_raw, g_out)
    zs = np.union1d(np.linspace(lo, hi, _FINE), xg)
    pz = p_of(zs)
    if np.any(pz == 0.0):
        xz = float(zs[np.flatnonzero(pz == 0.0)[0]])
        raise InfeasibleTargetError("needs zero pressure where the gap is not 1", xz, reason=why(xz))

    def xi_raw(z):
        return (g(z) - 1.0) / (a0 * p_of(z))

    steps, changing = [], {}
    xmin_v, xmin_x, xmax_v, xmax_x = _extremum(xi_raw, lo, hi, xg)
    shift = 0.0
    if xmin_v <= 0.0:
        if not regularize:
            raise InfeasibleTargetError(f"needs a non-positive layer thickness (xi = {xmin_v:.4g}) in inverse B",
                                        xmin_x, reason=why(xmin_x))
        shift = -xmin_v + xi_floor * (xmax_v - xmin_v)
        steps.append(f"shift: xi raised by {shift:.6g} (most negative xi = {xmin_v:.6g} at x = {xmin_x:.6g})")
        changing["shift"] = why(xmin_x)
        xmax_v += shift
    scale = xmax_v
    if abs(scale - 1.0) > 1e-12:
        steps.append(f"scale: xi divided by max xi = {scale:.6g} (at x = {xmax_x:.6g}); beta and phi0 "
                     f"multiplied by it")

    def xi_exact(z):
        return (xi_raw(z) + shift) / scale
    xi_fn = fast_spline(xi_exact, lo, hi)

    beta_f, phi0_f = beta * scale, phi0 * scale
    a_f = phi0_f / gamma
    p0_bar = (g_out - 1.0) / (a_f * float(xi_fn(np.array([hi]))[0]))
    fwd = solve(xi_fn, bb, gamma=gamma, kappa=kappa, phi0=phi0_f, p0_bar=p0_bar, x=xg, interp=interp,
                max_memory=max_memory)
    return design_result("B", xg, g, fwd, gamma, kappa, beta_f, phi0_f, p0_bar, steps, changing, acc, tol, xi_fn, bb)


def design_result(problem, xg, g, fwd, gamma, kappa, beta, phi0, p0_bar, steps, changing, accept, tol, xi_fn, bb_fn):
    target = g(xg)
    err = np.abs(fwd.gap - target)
    accepted = _verify(problem, "gap", xg, fwd.gap, target, np.abs(target).max(), tol, changing, accept,
                       "times the largest target gap")
    target.setflags(write=False)
    return DesignResult(problem=problem, x=fwd.x, xi=fwd.xi, b_over_H=fwd.b_over_H, gap_target=target,
                        gap=fwd.gap, target_error=float(err.max()), gamma=gamma, kappa=kappa, beta=beta, phi0=phi0,
                        p0_bar=p0_bar, regularisation=tuple(steps), tol=tol, accepted=accepted, forward=fwd,
                        xi_at=xi_fn, b_over_H_at=bb_fn)
