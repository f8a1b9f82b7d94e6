"""The paper's cases (figures 2-6), sweeps (figure 7) and pressure-drop curves (figure 9).

Each case is built from a named system (``"table1"`` or ``"table2"``, see
:mod:`ehd_reduced.params`) with kappa = 0.2 and s = kappa x in [-1, 1]:

========  ================================================================
fig2a     forward, xi = 1, b/H = 10 [0.5 (1 + cos(2 pi x / 10))]^10, p0_bar = 35
fig2b     inverse B, b = 0, gap = 2 - 0.5 artanh(0.95 s)
fig3a     forward, xi = 1, two slip patches (fig2a's, centred at x = -3.8, 3.8), p0_bar = 35
fig3b     inverse B, b = 0, gap = 2 - 0.95 tanh(s / 0.2)
fig4a     inverse B for a linear gap 1.62 -> 1.5, then slip b/H = 5 (1 + tanh(s / 0.2)), forward
fig4b     inverse B, b = 0, gap = 2 - 0.95 cos(pi s)
fig5a     inverse B for a linear gap 1.5 -> 1.45, then fig3a's slip patches, forward
fig5b     inverse B, b = 0, gap = 2 - 0.95 sin(pi s)
fig6a     inverse C for bottom shear 0.12 on gap 2 - 0.95 tanh(s / 0.25), then inverse B with that slip
fig6b     as fig6a with gap 2 - 0.95 cos(pi s)
========  ================================================================

Regularisation (listed in each result's ``regularisation``): the inverse-B
cases fig2b, fig3b, fig5b and fig6a are scaled to max xi = 1 (exact: the gap
is unchanged, beta and phi0 grow); no case needs the shift. Figure 6's
inverse C needs b/H up to 11.6 for the shear 0.12, and the paper caps slip
"to a value on the order of 10 H": the cap scales the slip by 0.86, so the
bottom shear misses 0.12 by up to 16 % (at the slip's maximum). That miss is
accepted explicitly (``inverse_c(..., accept=("cap",))``) and reported in
``accepted``; the inverse B that follows meets its gap target.

``CAPTIONS`` holds the values printed in the paper's captions (Table I
system) for comparison; fig6b's printed phi0 (2.85e-5) is a typo for 2.85e-6,
since its beta is 0.02 like fig4b's.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from . import _validate as v
from .forward import ForwardResult, solve
from .inverse import DesignResult, SlipDesign, inverse_b, inverse_c
from .params import Dimensionless, System, system as _system

KAPPA = 0.2
P0_BAR_SLIP = 35.0  # outlet pressure of the paper's slip-patterning (a) cases
SHEAR_TARGET = 0.12  # bottom-shear target of figure 6

CAPTIONS = {
    "fig2a": dict(beta=0.02, phi0=2.85e-6, p0_bar=35.0),
    "fig2b": dict(beta=0.11, phi0=1.53e-5, p0_bar=5.9),
    "fig3a": dict(beta=0.02, phi0=2.85e-6, p0_bar=35.0),
    "fig3b": dict(beta=0.06, phi0=8.24e-6, p0_bar=3.5),
    "fig4a": dict(beta=0.02, phi0=2.85e-6, p0_bar=35.0),
    "fig4b": dict(beta=0.02, phi0=2.85e-6, p0_bar=137.0),
    "fig5a": dict(beta=0.02, phi0=2.85e-6, p0_bar=31.6),
    "fig5b": dict(beta=0.03, phi0=3.90e-6, p0_bar=70.3),
    "fig6a": dict(beta=0.18, phi0=2.60e-5, p0_bar=3.56),
    "fig6b": dict(beta=0.02, phi0=2.85e-6, p0_bar=137.0),
}

TITLES = {
    "fig2a": "slow-converging, slip patterning",
    "fig2b": "slow-converging, layer profiling",
    "fig3a": "fast-converging, slip patterning",
    "fig3b": "fast-converging, layer profiling",
    "fig4a": "converging-diverging, slip patterning on a profiled layer",
    "fig4b": "converging-diverging, layer profiling",
    "fig5a": "diverging-converging-diverging, slip patterning on a profiled layer",
    "fig5b": "diverging-converging-diverging, layer profiling",
    "fig6a": "fast-converging, layer profiling with low bottom shear",
    "fig6b": "converging-diverging, layer profiling with low bottom shear",
}

NAMES = tuple(CAPTIONS)


def _patch(x, centre=0.0):
    return (0.5 * (1.0 + np.cos(2.0 * np.pi * (np.asarray(x) - centre) / 10.0))) ** 10


def slip_fig2a(x):
    """b/H of figure 2a: one patch at the centre."""
    return 10.0 * _patch(x)


def slip_fig3a(x):
    """b/H of figures 3a and 5a: patches at x = -3.8 and 3.8."""
    return 10.0 * (_patch(x, 3.8) + _patch(x, -3.8))


def slip_fig4a(x, b0=10.0):
    """b/H of figure 4a: b0 * 0.5 (1 + tanh(s / 0.2)), s = kappa x."""
    return b0 * 0.5 * (1.0 + np.tanh(KAPPA * np.asarray(x) / 0.2))


def _linear(g_in, g_out):
    return lambda x: g_in + (g_out - g_in) * (np.asarray(x) + 1.0 / KAPPA) * KAPPA / 2.0


TARGETS = {
    "fig2b": lambda x: 2.0 - 0.5 * np.arctanh(0.95 * KAPPA * np.asarray(x)),
    "fig3b": lambda x: 2.0 - 0.95 * np.tanh(KAPPA * np.asarray(x) / 0.2),
    "fig4a": _linear(1.62, 1.5),
    "fig4b": lambda x: 2.0 - 0.95 * np.cos(np.pi * KAPPA * np.asarray(x)),
    "fig5a": _linear(1.5, 1.45),
    "fig5b": lambda x: 2.0 - 0.95 * np.sin(np.pi * KAPPA * np.asarray(x)),
    "fig6a": lambda x: 2.0 - 0.95 * np.tanh(KAPPA * np.asarray(x) / 0.25),
    "fig6b": lambda x: 2.0 - 0.95 * np.cos(np.pi * KAPPA * np.asarray(x)),
}


@dataclass(frozen=True)
class CaseResult:
    """A paper case solved: its design and its forward solution.

    ``design`` is the inverse-B :class:`~ehd_reduced.inverse.DesignResult` (None
    for the forward-only cases fig2a and fig3a); ``slip_design`` the inverse-C
    :class:`~ehd_reduced.inverse.SlipDesign` that gave the slip (fig6a, fig6b;
    else None); ``forward`` the case's :class:`~ehd_reduced.forward.ForwardResult`:
    the design's own verifying solve, except for fig4a and fig5a, where it is the
    forward solve of the designed layer with the slip added afterwards (and for
    fig2a and fig3a). ``groups``: the system's dimensionless groups (before any
    rescaling by the design). ``steps`` says how the case was built.

    The rest are read-only views: ``x``, ``xi``, ``b_over_H``, ``gap``, ``gamma``,
    ``kappa``, ``phi0``, ``p0_bar``, ``xi_at`` and ``b_over_H_at`` are the forward
    solution's; ``gap_target`` the design's target (None without a design; for
    fig4a and fig5a the linear gap that the layer was designed for before the slip
    was added); ``beta`` the design's (rescaled) beta, else the system's;
    ``regularisation`` lists the regularisation steps that fired (inverse C's
    first, prefixed "inverse C") and ``accepted`` the misses of a target that the
    case accepts (figure 6's slip cap).
    """

    name: str
    title: str
    system: str
    steps: tuple
    forward: ForwardResult = field(repr=False)
    groups: Dimensionless
    design: DesignResult | None = field(default=None, repr=False)
    slip_design: SlipDesign | None = field(default=None, repr=False)

    # the forward solution
    x = property(lambda self: self.forward.x)
    xi = property(lambda self: self.forward.xi)
    b_over_H = property(lambda self: self.forward.b_over_H)
    gap = property(lambda self: self.forward.gap)
    gamma = property(lambda self: self.forward.gamma)
    kappa = property(lambda self: self.forward.kappa)
    phi0 = property(lambda self: self.forward.phi0)
    p0_bar = property(lambda self: self.forward.p0_bar)
    xi_at = property(lambda self: self.forward.xi_at, doc="the layer xi(x) of the forward solve, a callable")
    b_over_H_at = property(lambda self: self.forward.b_over_H_at, doc="the slip b/H(x) of the forward solve")

    @property
    def gap_target(self) -> np.ndarray | None:
        return None if self.design is None else self.design.gap_target

    @property
    def beta(self) -> float:
        return self.groups.beta if self.design is None else self.design.beta

    @property
    def regularisation(self) -> tuple:
        return self._from_designs("regularisation")

    @property
    def accepted(self) -> tuple:
        return self._from_designs("accepted")

    def _from_designs(self, what) -> tuple:
        c = () if self.slip_design is None else tuple(f"inverse C {s}" for s in getattr(self.slip_design, what))
        return c + (() if self.design is None else tuple(getattr(self.design, what)))

    def to_dict(self) -> dict:
        """JSON-ready summary: groups and arrays on x."""
        d = dict(case=self.name, title=self.title, system=self.system, steps=list(self.steps),
                 gamma=self.gamma, kappa=self.kappa, beta=self.beta, phi0=self.phi0, p0_bar=self.p0_bar,
                 regularisation=list(self.regularisation), accepted=list(self.accepted),
                 pressure_drop=self.forward.pressure_drop,
                 x=self.x.tolist(), xi=self.xi.tolist(), gap=self.gap.tolist(),
                 b_over_H=self.b_over_H.tolist(), shear_bottom=self.forward.shear_bottom.tolist(),
                 p=self.forward.p.tolist())
        d["gap_target"] = None if self.gap_target is None else self.gap_target.tolist()
        return d


def _resolve_system(system) -> tuple[str, System]:
    if isinstance(system, System):
        return "custom", system
    return system, _system(system)


def run(name: str, system="table1", x=None) -> CaseResult:
    """Build and solve a paper case by name (see the module docstring); results for a named
    system on the default grid are cached (they are immutable).

    Parameters
    ----------
    name : one of :data:`NAMES`.
    system : ``"table1"``, ``"table2"`` or a :class:`~ehd_reduced.params.System`
        whose kappa is 0.2.
    x : output grid on [-5, 5] (default 1001 points).
    """
    if x is None and isinstance(system, str):
        return _run_cached(name, system)
    return _run(name, system, x)


@functools.lru_cache(maxsize=64)
def _run_cached(name, system):
    return _run(name, system, None)


def _run(name, system, x) -> CaseResult:
    """:func:`run` without the cache."""
    if name not in CAPTIONS:
        raise ValueError(f"case must be one of {list(NAMES)}; got {name!r}")
    sname, sysm = _resolve_system(system)
    if abs(sysm.kappa - KAPPA) > 1e-12:
        raise ValueError(f"system kappa must be {KAPPA} for the paper's cases; got {sysm.kappa!r}")
    d = sysm.dimensionless()
    xg = np.linspace(-1.0 / KAPPA, 1.0 / KAPPA, 1001) if x is None else v.grid("x", x, lo=-5.0, hi=5.0)
    common = dict(gamma=d.gamma, kappa=KAPPA, x=xg)
    case = functools.partial(CaseResult, name=name, title=TITLES[name], system=sname, groups=d)
    if name in ("fig2a", "fig3a"):
        slip = slip_fig2a if name == "fig2a" else slip_fig3a
        fwd = solve(1.0, slip, phi0=d.phi0, p0_bar=P0_BAR_SLIP, **common)
        return case(steps=("forward: uniform layer, patterned slip",), forward=fwd)
    if name in ("fig4a", "fig5a"):
        des = inverse_b(TARGETS[name], 0.0, phi0=d.phi0, beta=d.beta, **common)
        slip = (lambda z: slip_fig4a(z)) if name == "fig4a" else slip_fig3a
        fwd = solve(des.xi_at, slip, phi0=des.phi0, p0_bar=des.p0_bar, **common)
        return case(steps=("inverse B without slip for the linear gap", "forward with patterned slip"),
                    forward=fwd, design=des)
    steps, slip, c = ("inverse B",), 0.0, None
    if name in ("fig6a", "fig6b"):
        # the paper caps the slip near 10 H and accepts the shear that gives (section III.C)
        c = inverse_c(SHEAR_TARGET, TARGETS[name], kappa=KAPPA, x=xg, accept=("cap",))
        slip = c.b_over_H_at
        steps = (f"inverse C for bottom shear {SHEAR_TARGET}", "inverse B with that slip")
    des = inverse_b(TARGETS[name], slip, phi0=d.phi0, beta=d.beta, **common)
    return case(steps=steps, forward=des.forward, design=des, slip_design=c)


# ------------------------------------------------------------- figure 7
def sweep_slip(b0_values=(0.01, 0.1, 1.0, 10.0, 100.0), system="table1", x=None):
    """Figure 7a: fig4a's layer with its slip pattern scaled to b0/H = each value.

    Returns a list of (b0, ForwardResult)."""
    base = run("fig4a", system, x)
    out = []
    for b0 in b0_values:
        b0 = v.nonnegative("b0", b0)
        out.append((b0, solve(base.xi_at, (lambda z, b0=b0: slip_fig4a(z, b0)), gamma=base.gamma,
                              kappa=KAPPA, phi0=base.phi0, p0_bar=base.p0_bar, x=base.x)))
    return out


def sweep_profiling(m_values=(0.01, 0.03, 0.1, 0.3, 1.0), system="table1", x=None):
    """Figure 7b: xi = 1 + m (xi_B - 1) with xi_B fig4b's layer, m from 0.01 to 1.

    Returns a list of (m, ForwardResult)."""
    base = run("fig4b", system, x)
    out = []
    for m in m_values:
        m = v.in_range("m", m, 0.0, 1.0)
        out.append((m, solve(lambda z, m=m: 1.0 + m * (base.xi_at(z) - 1.0), 0.0, gamma=base.gamma, kappa=KAPPA,
                             phi0=base.phi0, p0_bar=base.p0_bar, x=base.x)))
    return out


# ------------------------------------------------------------- figure 9
def pressure_drop_curve(name: str, system="table1", q=None, variant="profiled", n_grid=257):
    """Figure 9: normalised pressure drop dp*/dp*_des against q = Q/Q_des.

    The outlet pressure p0* is held fixed, so at flow rate q Q_des the groups are
    phi0 q and p0_bar / q, and dp*/dp*_des = q dp(q) (dp*_des = pressure scale at
    Q_des). ``variant``: ``"profiled"`` (the case's layer and slip),
    ``"constant"`` (the layer replaced by its mean thickness, same slip) or
    ``"rigid"`` (dp = 24/kappa without slip; with slip the rigid channel's drop
    int 12 (1 + bb) / (1 + 4 bb) dx).

    Returns (q, dp_normalised) arrays.
    """
    if variant not in ("profiled", "constant", "rigid"):
        raise ValueError(f"variant must be 'profiled', 'constant' or 'rigid'; got {variant!r}")
    q = np.geomspace(0.01, 1.0, 100) if q is None else np.asarray(q, dtype=float)
    if q.ndim != 1 or q.size == 0 or np.any(~np.isfinite(q)) or np.any(q <= 0):
        raise ValueError("q must be a non-empty 1-D array of flow-rate ratios > 0")
    base = run(name, system)
    xg = np.linspace(-1.0 / KAPPA, 1.0 / KAPPA, v.integer("n_grid", n_grid, 5))
    if variant == "rigid":
        from scipy.integrate import quad
        drop = quad(lambda z: 12.0 * (1.0 + base.b_over_H_at(np.array([z]))[0]) /
                    (1.0 + 4.0 * base.b_over_H_at(np.array([z]))[0]), -1.0 / KAPPA, 1.0 / KAPPA,
                    epsabs=1e-13, epsrel=1e-13, limit=200)[0]
        return q, q * drop
    if variant == "constant":
        xf = np.linspace(-1.0 / KAPPA, 1.0 / KAPPA, 4001)
        from scipy.integrate import simpson
        mean = simpson(base.xi_at(xf), x=xf) * KAPPA / 2.0
        xi = mean
    else:
        xi = base.xi_at
    out = np.empty_like(q)
    for i, qi in enumerate(q):
        r = solve(xi, base.b_over_H_at, gamma=base.gamma, kappa=KAPPA, phi0=base.phi0 * qi,
                  p0_bar=base.p0_bar / qi, x=xg)
        out[i] = qi * r.pressure_drop
    return q, out
