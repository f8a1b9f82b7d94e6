"""Design and prediction for a device file (:mod:`ehd_reduced.device`), in its physical units.

:func:`design` is inverse B through the front (:func:`ehd_reduced.front.inverse_b`) with the
device's layer (auto: the model the layer map expects to hold for it), the layer given back in
millimetres from the inlet; :func:`predict` is the forward problem of a given layer (a CSV of
x_mm, thickness_mm, e.g. a layer as fabricated and measured, or the device's own ``[layer]
thickness``). Both return a :class:`DeviceResult`, which :func:`write` puts in an output
directory (swapped in whole): ``design.json`` (every input as written and in SI, the groups, the
model and why, its expected error, the outlet and inlet pressures and the pressure drop in Pa,
the Reynolds number, the checks and warnings, the profiles), ``layer.csv`` (x_mm, thickness_mm)
and ``design.png`` (target and predicted height in um along x in mm, and the layer in mm).

Checks after the solve (:attr:`DeviceResult.checks`, as the device's before it):

* ``layer_bounds``: the designed layer against the device's ``min_thickness``,
  ``max_thickness`` and ``max_slope`` (|dDelta/dx| between grid points). A layer outside them is
  an error that says where (mm from the inlet) and by how much (the thickness, or the slope).
  With ``accept=("layer_bounds",)`` the design is the best layer within them
  (:func:`_bounded_design`: least squares of the height against the target with the design's
  own model, mesh and outlet pressure, over layers that respect the bounds exactly, started
  from the inverse-B layer cut to them and slope-limited), and the result says where its height
  misses the target, by how much, and which bound binds there (:attr:`DeviceResult.misses`, and
  ``bounded`` in design.json: the misfit of the cut start and of the result, the solves, the
  time). The outlet pressure is the design's (not freed).
* ``strain``: the deflection against the local layer thickness, max |h - H| / Delta. Above 0.1
  it is a warning, above 0.3 an error: linear elasticity is a small-strain model.
* ``aspect``: the deformed channel's slenderness, max height / x_c. Above 0.1 it is a warning,
  above 0.3 an error: lubrication needs a slender channel.

Uses numpy and matplotlib (for the figure), and the device module's pint.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import front
from .device import Check, Device, DeviceCheckError
from .errors import InfeasibleTargetError

__all__ = ["DeviceResult", "design", "feasible_layer", "predict", "read_layer_csv", "write", "POST_CHECKS"]

#: the checks after the solve: warning and error limits
POST_CHECKS = {"strain": (0.1, 0.3), "aspect": (0.02, 0.3), "load": (0.23, 1.8)}
#: the aspect check: the thin-film (lubrication) model's own error grows with max h / x_c; the layer
#: map's references are at about 0.003, where it is negligible; measured beyond (2026-12-18, ehd3d
#: design --check of a slit device, plane-strain layer, 2D Navier-Stokes at the fine level, the same
#: with E x 5: the load does not change it)
ASPECT_MEASURED = ("0.17 % of the max height at 0.026 and 0.43 % at 0.053 (a slit device, 2D Navier-Stokes "
                   "at the fine level, against 0.039 % expected from the layer model)")
#: the load check (Lambda = (max p / G) x (max deflection / max height)): the layer map's references
#: reach Lambda 0.23 (its warning limit: beyond it the models' expected errors are extrapolated in
#: the load); what was measured beyond it, 3D reference against the reduced design (2026-12-18,
#: ehd3d design --check and a helper session's runs; the 3D layer is linear, its load on the deformed
#: surface, so the difference grows with the load)
LOAD_MEASURED = ("at nu 0.49 (clamped sides, a layer half as thick as the half-width) the 3D reference "
                 "differed from the 3D-layer model by 0.17 % at Lambda 0.04 and 3.0 % at Lambda 0.51 (0.83 % "
                 "expected); at nu 0.45 by 0.19-0.51 % at Lambda 0.07-0.77 (six devices from the slit to W = L, "
                 "at the 3D coarse level), the slit's 0.43 % at Lambda 0.33 on the 2D fine level where 0.039 % "
                 "was expected")
#: points of the model's grid (x in [-1/kappa, 1/kappa])
N_POINTS = 1001


@dataclass(frozen=True)
class DeviceResult:
    """A device's design or prediction in physical units (SI inside, mm/um in the files)."""

    kind: str  # "design" | "predict"
    device: Device
    x_m: np.ndarray = field(repr=False)  # from the inlet
    thickness_m: np.ndarray = field(repr=False)
    height_m: np.ndarray = field(repr=False)
    target_m: np.ndarray | None = field(repr=False)
    outlet_pressure_Pa: float
    inlet_pressure_Pa: float
    layer_model: dict
    checks: tuple
    misses: tuple = ()
    solve_time_s: float = 0.0
    notes: tuple = ()
    bounded: dict | None = None  # the best layer within the bounds: how it was found, its misfit and misses
    robustness: dict | None = field(default=None, repr=False)  # ehd_reduced.robustness.sensitivity (with_robustness)

    @property
    def pressure_drop_Pa(self) -> float:
        return self.inlet_pressure_Pa - self.outlet_pressure_Pa

    @property
    def target_error(self) -> float | None:
        """max |height - target| / max target, or None without a target."""
        if self.target_m is None:
            return None
        return float(np.abs(self.height_m - self.target_m).max() / np.abs(self.target_m).max())

    def record(self) -> dict:
        dev = self.device
        d = dict(kind=self.kind, device=dev.record(), layer_model=self.layer_model,
                 outlet_pressure_Pa=self.outlet_pressure_Pa, inlet_pressure_Pa=self.inlet_pressure_Pa,
                 pressure_drop_Pa=self.pressure_drop_Pa, reynolds=dev.reynolds, reduced_reynolds=dev.reduced_reynolds,
                 target_error=self.target_error, checks=[c.to_dict() for c in self.checks],
                 warnings=[c.message for c in tuple(dev.checks) + tuple(self.checks) if c.severity == "warning"],
                 misses=list(self.misses), notes=list(self.notes), bounded=self.bounded,
                 robustness=_thinned(self.robustness),
                 solve_time_s=self.solve_time_s,
                 layer=dict(max_thickness_mm=1e3 * float(self.thickness_m.max()),
                            min_thickness_mm=1e3 * float(self.thickness_m.min())),
                 profile=dict(x_mm=(1e3 * self.x_m).tolist(), thickness_mm=(1e3 * self.thickness_m).tolist(),
                              height_um=(1e6 * self.height_m).tolist(),
                              target_um=None if self.target_m is None else (1e6 * self.target_m).tolist()))
        return d


#: a design's tolerance on its own reduced model: max |height - target| / max target (the layer
#: models' expected errors are 0.03-1 %: a design 1 % off its target would hide them); where the
#: layer cannot meet it (a roller end's bulge of a nearly incompressible layer), the extended
#: inverse's default (1e-2), and the notes say how far the design is from its target
DESIGN_TOL = 1e-3

#: the robustness curves' points in design.json (every n-th of the model's grid, and the last)
ROBUSTNESS_EVERY = 10


def _thinned(rob, every=ROBUSTNESS_EVERY):
    """The robustness record with its curves (lists as long as x_mm) on every ``every``-th point."""
    if rob is None:
        return None
    n = len(rob["x_mm"])
    keep = sorted(set(range(0, n, every)) | {n - 1})

    def thin(v):
        if isinstance(v, dict):
            return {k: thin(w) for k, w in v.items()}
        if isinstance(v, list) and len(v) == n and all(isinstance(a, (int, float)) for a in v):
            return [v[i] for i in keep]
        if isinstance(v, list):
            return [thin(w) for w in v]
        return v
    return thin(rob)


def with_robustness(res: DeviceResult, **amounts) -> DeviceResult:
    """The result with its robustness (:func:`ehd_reduced.robustness.sensitivity`: the height with
    the layer held when E, nu, the flow rate and the thickness are off by the stated amounts,
    and at other flow rates), which design.json and design.png then show."""
    import dataclasses

    from . import robustness
    return dataclasses.replace(res, robustness=robustness.sensitivity(res, **amounts))


def _grid(dev, n=None):
    k = dev.groups.kappa
    return np.linspace(-1.0 / k, 1.0 / k, N_POINTS if n is None else n)


def _post_checks(dev, x, thickness_m, height_m, pressure_Pa=None):
    out = []
    strain = np.abs(height_m - dev.H) / thickness_m
    i = int(np.argmax(strain))
    out.append(_check("strain", float(strain[i]), dev.x_inlet(x[i]),
                      "deflection over the local layer thickness max |h - H| / Delta",
                      "linear elasticity (small strain) is the model's: thicken the layer where it is thin, or lower "
                      "the flow rate"))
    aspect = height_m / (dev.kappa * dev.L)
    j = int(np.argmax(aspect))
    out.append(_check("aspect", float(aspect[j]), dev.x_inlet(x[j]),
                      "deformed height over x_c (length / 10) max h / x_c",
                      "lubrication needs a slender channel; its own error, which the layer models' expected errors "
                      f"leave out, grows with this ratio: {ASPECT_MEASURED}; a lower target height or a longer "
                      "channel lowers it, or check the design in 3D (ehd3d design --check) and correct it there "
                      "(ehd3d design)"))
    if pressure_Pa is not None:
        p = np.asarray(pressure_Pa, dtype=float) * np.ones_like(height_m)
        k = int(np.argmax(p))
        lam = float(p[k] / dev.G * np.abs(height_m - dev.H).max() / np.abs(height_m).max())
        out.append(_check("load", lam, dev.x_inlet(x[k]),
                          f"load level (max p / G = {p[k] / dev.G:.3g}) x (max deflection / max height)",
                          "beyond the layer map's references (up to 0.23): the layer is linear elastic under a load "
                          "of the order of its shear modulus, and the model's expected error is extrapolated in the "
                          f"load ({LOAD_MEASURED}); a stiffer material (the design then thickens the layer) or a "
                          "lower flow rate lowers it; check the design in 3D (ehd3d design --check)"))
    return out


#: the post-solve checks whose warning means the device lies beyond the layer map's references in a
#: group the map does not span (its expected error is then extrapolated in it)
BEYOND_MAP = ("aspect", "load")


def _beyond_map(layer_model, checks) -> dict:
    """The layer model's record, with ``extrapolated`` set and ``extrapolated_in`` naming the groups
    (:data:`BEYOND_MAP`) in which the device lies beyond the layer map's references."""
    rec = dict(layer_model or {})
    beyond = [c.name for c in checks if c.name in BEYOND_MAP and c.severity != "ok"]
    if beyond:
        rec["extrapolated"] = True
        rec["extrapolated_in"] = beyond
        rec["reason"] = (rec.get("reason", "") + f"; beyond the layer map's references in {', '.join(beyond)} "
                         "(see the checks): the expected error is extrapolated there")
    return rec


def _check(name, value, where_m, what, change):
    warn, err = POST_CHECKS[name]
    sev = "error" if value > err else ("warning" if value > warn else "ok")
    lim = err if sev == "error" else warn
    msg = f"{what} = {value:.3g} at x = {1e3 * where_m:.4g} mm" + (
        f" (> {lim:g}): {change}" if sev != "ok" else f" (<= {warn:g})")
    return Check(name, value, lim, sev, msg, where_mm=1e3 * float(where_m))


def _slopes(x_m, thickness_m):
    """The layer's slope dDelta/dx on each interval of the grid, and the intervals' midpoints (m)."""
    return np.diff(thickness_m) / np.diff(x_m), 0.5 * (x_m[1:] + x_m[:-1])


def _bounds_violation(dev, x_m, thickness_m):
    """(messages, worst grid index) of a layer against the device's bounds (min_thickness,
    max_thickness, max_slope): where (mm) and by how much; ([], None) within them."""
    msgs, worst, excess = [], None, 0.0
    for bound, bad, word in ((dev.max_thickness, thickness_m > (dev.max_thickness or math.inf) * (1 + 1e-9), "above"),
                             (dev.min_thickness, thickness_m < (dev.min_thickness or 0.0) * (1 - 1e-9), "below")):
        if bound is None or not np.any(bad):
            continue
        idx = np.flatnonzero(bad)
        w = idx[np.argmax(thickness_m[idx])] if word == "above" else idx[np.argmin(thickness_m[idx])]
        msgs.append(f"the layer would have to be {1e3 * thickness_m[w]:.3g} mm thick at x = "
                    f"{1e3 * x_m[w]:.4g} mm, {word} the {'max' if word == 'above' else 'min'}_thickness "
                    f"{1e3 * bound:.3g} mm, over x = {1e3 * x_m[idx[0]]:.4g}-{1e3 * x_m[idx[-1]]:.4g} mm")
        e = abs(thickness_m[w] - bound) / bound
        if e > excess:
            worst, excess = int(w), e
    if dev.max_slope is not None:
        sl, xm = _slopes(x_m, thickness_m)
        bad = np.abs(sl) > dev.max_slope * (1 + 1e-9)
        if np.any(bad):
            idx = np.flatnonzero(bad)
            w = idx[np.argmax(np.abs(sl[idx]))]
            msgs.append(f"the layer would have to be as steep as |dDelta/dx| = {abs(sl[w]):.3g} at x = "
                        f"{1e3 * xm[w]:.4g} mm, above the max_slope {dev.max_slope:g}, over x = "
                        f"{1e3 * x_m[idx[0]]:.4g}-{1e3 * x_m[idx[-1] + 1]:.4g} mm")
            if worst is None or abs(sl[w]) / dev.max_slope - 1 > excess:
                worst = int(w)
    return msgs, worst


def _misses(x_m, height_m, target_m, tol):
    """Where the height misses the target by more than tol x max target: 'x = a-b mm: up to c %'."""
    scale = float(np.abs(target_m).max())
    rel = (height_m - target_m) / scale
    bad = np.abs(rel) > tol
    out = []
    if not np.any(bad):
        return out
    edges = np.flatnonzero(np.diff(np.concatenate([[0], bad.astype(int), [0]])))
    for a, b in zip(edges[::2], edges[1::2]):
        seg = rel[a:b]
        k = int(np.argmax(np.abs(seg)))
        out.append(f"x = {1e3 * x_m[a]:.4g}-{1e3 * x_m[b - 1]:.4g} mm: the height is up to "
                   f"{100 * abs(seg[k]):.2g} % of the max target {'above' if seg[k] > 0 else 'below'} it")
    return out


# -- the best layer within the bounds ----------------------------------------------------------

#: the bounded design's correction: hats on this many nodes across the channel, and
#: BOUNDED_LOCAL more over each region where a bound binds (and as wide again on either side)
BOUNDED_NODES = 24
BOUNDED_LOCAL = 8
#: the most forward solves of the bounded least squares (its Jacobian's calibration included)
BOUNDED_MAX_SOLVES = 80
#: the smallest miss a bounded design reports, relative to the max target (and at least the design's tol)
MISS_REPORTED = 1e-3
#: the bounded least squares' time limit (s): past it the best layer found so far (a 3D-layer model's
#: solve takes about a second)
BOUNDED_TIME_S = 10.0
#: the bounded least squares' largest correction factor e^5 of the starting layer
BOUNDED_LOG_RANGE = 5.0


def _limits(dev, thickness_m):
    """(lo, hi, max_slope) of the feasible layers: the device's bounds; without min_thickness the
    floor inverse B keeps (1e-3 of the largest thickness) so that the layer stays positive."""
    hi = dev.max_thickness if dev.max_thickness is not None else math.inf
    lo = dev.min_thickness if dev.min_thickness is not None else 1e-3 * float(min(hi, thickness_m.max()))
    return lo, hi, dev.max_slope


def feasible_layer(thickness, x, lo=0.0, hi=math.inf, max_slope=None) -> np.ndarray:
    """The layer within the manufacturing bounds: ``thickness`` (any length unit, on the
    increasing grid ``x`` in the same unit) cut to [lo, hi] and, with ``max_slope``, lowered to the
    largest layer below it whose |d thickness / dx| is at most max_slope (:func:`_project`)."""
    return _project(np.asarray(thickness, dtype=float), np.asarray(x, dtype=float), lo, hi, max_slope)[0]


def _project(u, x_m, lo, hi, slope):
    """The feasible layer of a layer u (m): cut to [lo, hi], then, with a max_slope s, the largest
    layer below it whose slope is at most s, min_j (u_j + s |x - x_j|) (two passes; it stays
    within [lo, hi]). Returns (layer, src, free): layer_i = cut(u)_src_i + s |x_i - x_src_i|, and
    free (u_src strictly inside [lo, hi]) where layer_i moves with u_src_i (d layer_i / d u_src_i = 1)."""
    t = np.clip(u, lo, hi)
    free = (u > lo) & (u < hi)
    src = np.arange(len(u))
    if slope is not None:
        step = slope * np.diff(x_m)
        for i in range(1, len(t)):
            v = t[i - 1] + step[i - 1]
            if v < t[i]:
                t[i], src[i] = v, src[i - 1]
        for i in range(len(t) - 2, -1, -1):
            v = t[i + 1] + step[i]
            if v < t[i]:
                t[i], src[i] = v, src[i + 1]
    return t, src, free[src]


def _hats(x, nodes):
    """(len(x), len(nodes)): the piecewise-linear hat functions on the nodes, at x."""
    eye = np.eye(len(nodes))
    return np.column_stack([np.interp(x, nodes, eye[k]) for k in range(len(nodes))])


def _basis_nodes(x, active):
    """The correction's nodes: BOUNDED_NODES across [x0, x1] and BOUNDED_LOCAL over each active
    region, widened by its own width on either side (at least 4 grid steps)."""
    nodes = [np.linspace(x[0], x[-1], BOUNDED_NODES)]
    dx = x[1] - x[0]
    edges = np.flatnonzero(np.diff(np.concatenate([[0], active.astype(int), [0]])))
    for a, b in zip(edges[::2], edges[1::2]):
        w = max(x[b - 1] - x[a], 4 * dx)
        nodes.append(np.linspace(max(x[0], x[a] - w), min(x[-1], x[b - 1] + w), BOUNDED_LOCAL))
    nodes = np.unique(np.concatenate(nodes))
    keep = np.r_[True, np.diff(nodes) > 1.5 * dx]  # nodes closer than the grid's 1.5 steps merged
    keep[-1] = True
    nodes = nodes[keep]
    if nodes.size > 2 and nodes[-1] - nodes[-2] <= 1.5 * dx:
        nodes = np.delete(nodes, -2)
    return nodes


def _film_sensitivity(r):
    """d(dp/dx)/dg of the solved film at its gap (the slit's, scaled to the solve's own dp/dx:
    the width's conductance and the side walls kept in proportion)."""
    from .model import dpdx_of_gap
    g = np.asarray(r.gap, float)
    bb = np.asarray(r.b_over_H, float) * np.ones_like(g)
    eps = 1e-6
    slit = dpdx_of_gap(g, bb)
    d = (dpdx_of_gap(g * (1 + eps), bb) - dpdx_of_gap(g * (1 - eps), bb)) / (2 * eps * g)
    return d * np.asarray(r.dpdx, float) / slit


def _tail_integral(x):
    """K (n, n), upper triangular: (K f)_i = the trapezoid integral of f from x_i to x_{n-1}."""
    n = len(x)
    h = np.diff(x)
    w = np.zeros(n)
    w[:-1] += h / 2
    w[1:] += h / 2
    K = np.triu(np.ones((n, n))) * w[None, :]
    K[np.arange(n - 1), np.arange(n - 1)] = h / 2
    K[-1, -1] = 0.0
    return K


class _OutOfTime(Exception):
    """The bounded least squares ran past BOUNDED_TIME_S."""


class _Bounded:
    """The bounded least squares of a design (:func:`_bounded_design`): the forward model of a
    layer (the design's own model, mesh and outlet pressure), its cached solves, the residual
    (height - target) / max target and its Jacobian's linearisation."""

    def __init__(self, dev, des, x, target_gap):
        from .layer_models import Layer
        rec = dict(des.forward.layer_model or {})
        model = rec.get("model", "winkler")
        cells = rec.get("cells")
        self.layer = Layer(nu=dev.nu, ends=dev.ends, width=dev.width_over_L, sides=dev.sides, model=model,
                           cells=None if model != "layer-3d" or cells is None else tuple(cells))
        self.opts = {} if model == "winkler" else dict(
            {k: rec[k] for k in ("degree", "h_max", "end_fraction") if rec.get(k) is not None}, estimate=False)
        self.dev, self.des, self.x = dev, des, x
        self.target = np.asarray(target_gap, float) * np.ones_like(x)
        self.scale = float(np.abs(self.target).max())
        self.K = _tail_integral(x)
        self.solves = 0
        self._cache = {}

    def solve(self, t_m):
        """The forward solve of a layer (m) at the design's outlet pressure (cached)."""
        key = t_m.tobytes()
        if key not in self._cache:
            dev, des, g = self.dev, self.des, self.dev.groups
            b = float(t_m.max()) / dev.L
            self.solves += 1
            self._cache = {key: front.solve(t_m / t_m.max(), dev.slip_input, gamma=g.gamma, kappa=g.kappa,
                                            phi0=des.phi0 / des.beta * b, p0_bar=des.p0_bar, x=self.x, beta=b,
                                            layer=self.layer, **self.opts), **dict(list(self._cache.items())[-3:])}
        return self._cache[key]

    def residual(self, r):
        return (np.asarray(r.gap, float) - self.target) / self.scale

    def gap_operator(self, r, t_m):
        """(M, D): the linearisation M dg = D dDelta / Delta of the gap's change with the layer's,
        at a solve r of the layer t_m: the film's pressure from the outlet, dp = -K (F_g dg), and
        the layer's deflection g - 1 = c(x) Delta^s p locally, its exponent s calibrated by one
        solve of the layer scaled by 1 + 1e-3 (exactly 1 for the Winkler layer; the extended
        layers' nonlocal response lumped into it)."""
        from .errors import ChannelClosedError, ConvergenceError
        g, p = np.asarray(r.gap, float), np.asarray(r.p, float)
        defl = g - 1.0
        with np.errstate(divide="ignore", invalid="ignore"):
            c = np.where(np.abs(p) > 1e-12 * np.abs(p).max(), defl / p, 0.0)
        M = np.eye(len(g)) + c[:, None] * self.K * _film_sensitivity(r)[None, :]
        s = np.ones_like(g)
        eps = 1e-3
        try:
            r2 = self.solve(t_m * (1 + eps))
            y = M @ (np.asarray(r2.gap, float) - g)
            with np.errstate(divide="ignore", invalid="ignore"):
                s = y / (defl * eps)
            ok = np.isfinite(s) & (np.abs(defl) > 1e-3 * np.abs(defl).max())
            s = np.where(ok, np.clip(s, 0.2, 5.0), 1.0)
        except (ChannelClosedError, ConvergenceError):
            pass
        return M, s * defl


def _bounded_design(dev, des, x, thickness_m, target_gap):
    """The best layer within the bounds: min sum((h - target) / max target)^2 over the grid,
    with the design's own reduced model (its layer model and mesh) at the design's outlet
    pressure (kept: with ``[outlet] pressure = "auto"`` the one inverse B chose, else the given
    one; it is not freed here), over layers Delta = Pi(Delta_B exp(sum_k c_k phi_k)), Delta_B
    the inverse-B layer.

    Pi is the cut to [min_thickness, max_thickness] and, with max_slope, the slope limit (the
    largest layer below the cut one whose |dDelta/dx| is at most max_slope); the start, c = 0,
    is Pi(Delta_B), the inverse-B layer cut and slope-limited; phi_k are hats on
    :data:`BOUNDED_NODES` nodes across the channel and :data:`BOUNDED_LOCAL` over each region
    where the bounds changed the layer. Every layer tried is feasible exactly (the thickness within the
    bounds by the cut, the slope at most max_slope between grid points; to rounding). c is
    solved by scipy.optimize.least_squares (trust-region reflective, |c_k| <= 5) with the true
    residual (the forward solves) and a Jacobian from the linearised model: the film's pressure
    integrated from the outlet and the layer's local deflection, whose exponent in the
    thickness is calibrated by one solve each step (exact for the Winkler layer; an
    approximation of the extended layers' nonlocal response, so that there the result is the
    best layer the trust region finds, its misfit never above the start's). At most
    :data:`BOUNDED_MAX_SOLVES` forward solves, and :data:`BOUNDED_TIME_S` seconds (then the best
    layer found so far; ``status`` says so).

    The misfit's loss is soft L1 (scipy's ``soft_l1``, f_scale :data:`MISS_REPORTED`): quadratic
    for misses below 0.1 % of the max target, linear above, so that the layer holds the target
    wherever the bounds allow and misses where a bound binds (a plain least squares gave up
    1.8 % of the target over the last 6.7 mm of tests/data/bounds-bump.toml, where no bound
    binds, to gain 0.2 points under the bound); a miss where no bound binds is still reported as
    such.

    Returns (layer, the forward solve, info)."""
    import time

    from scipy.linalg import solve_triangular
    from scipy.optimize import least_squares

    t0 = time.perf_counter()
    x_m = dev.x_inlet(x)
    lo, hi, slope = _limits(dev, thickness_m)
    start, _, _ = _project(thickness_m, x_m, lo, hi, slope)
    changed = np.abs(start - thickness_m) > 1e-9 * thickness_m.max()
    nodes = _basis_nodes(x, changed)
    P = _hats(x, nodes)
    prob = _Bounded(dev, des, x, target_gap)
    r_start = prob.solve(start)
    res_start = prob.residual(r_start)

    def layer(c):  # of the inverse-B layer: where it is cut, a small change of c leaves the cut as it is
        return _project(thickness_m * np.exp(P @ c), x_m, lo, hi, slope)

    seen = dict(cost=float(res_start @ res_start), c=np.zeros(P.shape[1]), out_of_time=False)

    def fun(c):
        from .errors import ChannelClosedError, ConvergenceError
        if time.perf_counter() - t0 > BOUNDED_TIME_S:
            seen["out_of_time"] = True
            raise _OutOfTime
        try:
            res = prob.residual(prob.solve(layer(c)[0]))
        except (ChannelClosedError, ConvergenceError):
            return np.full_like(res_start, 10.0)  # a layer that closes the channel: far off
        if float(res @ res) < seen["cost"]:
            seen.update(cost=float(res @ res), c=np.array(c, dtype=float))
        return res

    def jac(c):
        u = thickness_m * np.exp(P @ c)
        t, src, free = layer(c)
        r = prob.solve(t)
        M, D = prob.gap_operator(r, t)
        dt = (free * u[src] / t)[:, None] * P[src, :]  # d Delta / Delta per c_k
        return solve_triangular(M, D[:, None] * dt, lower=False, check_finite=False) / prob.scale

    budget = max(4, (BOUNDED_MAX_SOLVES - 1) // 2)  # a step's solve and its Jacobian's calibration
    try:
        sol = least_squares(fun, np.zeros(P.shape[1]), jac=jac, method="trf", loss="soft_l1", f_scale=MISS_REPORTED,
                            bounds=(-BOUNDED_LOG_RANGE, BOUNDED_LOG_RANGE), x_scale="jac", max_nfev=budget,
                            ftol=1e-8, xtol=1e-8, gtol=1e-10)
        steps, status = int(sol.nfev), str(sol.message)
    except _OutOfTime:
        steps, status = -1, f"stopped after {BOUNDED_TIME_S:g} s (BOUNDED_TIME_S): the best layer found so far"
    best, _, _ = layer(seen["c"])
    r_best = prob.solve(best)
    res_best = prob.residual(r_best)
    if float(res_best @ res_best) > float(res_start @ res_start):  # never worse than the start
        best, r_best, res_best = start, r_start, res_start
    info = dict(
        method="scipy.optimize.least_squares (trf, soft_l1 loss) on Delta = Pi(Delta_B exp(sum c_k hat_k)), Delta_B the "
               "inverse-B layer, Pi the cut to "
               "[min_thickness, max_thickness] and the slope limit; the Jacobian linearised (film from the "
               "outlet, local deflection calibrated by a solve)",
        outlet_pressure="kept: the design's (inverse B's with [outlet] pressure = \"auto\", else the given value)",
        start="the inverse-B layer cut to the thickness bounds" + (" and lowered to max_slope" if slope else ""),
        rms_start=float(np.sqrt(np.mean(res_start ** 2))), rms=float(np.sqrt(np.mean(res_best ** 2))),
        max_start=float(np.abs(res_start).max()), max=float(np.abs(res_best).max()),
        nodes=int(len(nodes)), solves=int(prob.solves), steps=steps, status=status,
        time_s=time.perf_counter() - t0)
    return best, r_best, info


def _active(dev, x_m, t, lo, hi, slope):
    """Per grid point, the bound that binds there (None, "max_thickness", "min_thickness", "max_slope", or
    "floor": the positive floor where the device gives no min_thickness)."""
    out = np.full(len(t), None, dtype=object)
    if slope is not None:
        sl, _ = _slopes(x_m, t)
        steep = np.abs(sl) >= slope * (1 - 1e-6)
        on = np.zeros(len(t), bool)
        on[:-1] |= steep
        on[1:] |= steep
        out[on] = "max_slope"
    out[t <= lo * (1 + 1e-9)] = "min_thickness" if dev.min_thickness is not None else "floor"
    if dev.max_thickness is not None:
        out[t >= hi * (1 - 1e-9)] = "max_thickness"
    return out


def _bound_misses(dev, x_m, t, height, target, tol):
    """Where the bounded layer's height misses the target by more than tol x max target, as text
    and records: the stretch (from the inlet, or within how much of the outlet or inlet), the
    worst miss in % of the target there and above or below it, and the bound that binds there
    (what the layer would have to do to hold the target)."""
    lo, hi, slope = _limits(dev, t)
    act = _active(dev, x_m, t, lo, hi, slope)
    scale = float(np.abs(target).max())
    rel = (height - target) / scale
    bad = np.abs(rel) > tol
    texts, records = [], []
    if not np.any(bad):
        return texts, records
    mm = 1e3 * x_m
    n = len(t)
    # each point's bound: the one that binds there or within two grid steps
    label = act.copy()
    for shift in (1, 2):
        label[shift:] = np.where(label[shift:] == None, act[:-shift], label[shift:])  # noqa: E711
        label[:-shift] = np.where(label[:-shift] == None, act[shift:], label[:-shift])  # noqa: E711
    edges = np.flatnonzero(np.diff(np.concatenate([[0], bad.astype(int), [0]])))
    runs = []
    for a, b in zip(edges[::2], edges[1::2]):  # the stretches of misses, split where the bound changes
        cut = [a] + [i for i in range(a + 1, b) if label[i] != label[i - 1]] + [b]
        for u, w in zip(cut[:-1], cut[1:]):
            if runs and runs[-1][1] == u and (w - u < 3 or runs[-1][1] - runs[-1][0] < 3):
                runs[-1] = (runs[-1][0], w, runs[-1][2] if runs[-1][1] - runs[-1][0] >= w - u else label[u])
            else:
                runs.append((u, w, label[u]))
    for a, b, name in runs:
        k = a + int(np.argmax(np.abs(rel[a:b])))
        local = (height[k] - target[k]) / target[k]
        where = f"x = {mm[a]:.4g}-{mm[b - 1]:.4g} mm"
        if b == n and a > 0:
            where += f" (within {mm[-1] - mm[a]:.3g} mm of the outlet)"
        elif a == 0 and b < n:
            where += f" (within {mm[b - 1] - mm[0]:.3g} mm of the inlet)"
        why = {"max_thickness": lambda: f"the layer would have to exceed the max_thickness {1e3 * hi:.3g} mm",
               "min_thickness": lambda: f"the layer would have to be thinner than the min_thickness {1e3 * lo:.3g} mm",
               "max_slope": lambda: f"the layer would have to be steeper than the max_slope {slope:g}",
               "floor": lambda: f"the layer is at the floor {1e3 * lo:.3g} mm (1e-3 of its largest thickness; the "
                                "device gives no min_thickness)",
               None: lambda: "no bound binds here: the least squares gives this up for the misfit where one "
                             "does"}[name]()
        texts.append(f"{where}: the gap is up to {100 * abs(local):.2g} % {'above' if local > 0 else 'below'} "
                     f"target ({100 * abs(rel[k]):.2g} % of the max target, at x = {mm[k]:.4g} mm): {why}")
        records.append(dict(x_from_mm=float(mm[a]), x_to_mm=float(mm[b - 1]), worst_x_mm=float(mm[k]),
                            error_of_target=float(local), error_of_max_target=float(rel[k]), bound=name))
    return texts, records


def design(dev: Device, *, accept=(), tol=None, layer_model="auto", n_points=None) -> DeviceResult:
    """The layer (and, with ``[outlet] pressure = "auto"``, the outlet pressure) that gives the
    device's target height (module docstring). ``accept``: names of post-solve checks whose
    errors are accepted (``layer_bounds``, ``strain``, ``aspect``); ``layer_model``: "auto" or a
    model's name (:data:`ehd_reduced.layer_models.MODEL_NAMES`); ``n_points``: the model's grid
    (default :data:`N_POINTS`). Raises InfeasibleTargetError (a target no layer within the
    bounds meets, unless accepted: then the best layer within them, :func:`_bounded_design`) or
    DeviceCheckError (a check's error)."""
    import time
    if not dev.has_target:
        raise ValueError(f"{dev.source}: [target] is missing: a design needs a target height (height = a formula "
                         "of x, or csv = points x_mm,height_um)")
    n = N_POINTS if n_points is None else n_points
    if not (isinstance(n, int) and not isinstance(n, bool) and 21 <= n <= 100_001):
        raise ValueError(f"n_points (the model's grid) must be an integer in [21, 100001]; got {n_points!r}")
    t0 = time.perf_counter()
    g = dev.groups
    x = _grid(dev, n)
    kw = dict(gamma=g.gamma, kappa=g.kappa, phi0=g.phi0, beta=g.beta, x=x, layer=dev.layer(layer_model))
    design_notes = ()
    if tol is not None:
        des = front.inverse_b(dev.target_gap, dev.slip_input, **kw, tol=tol)
    else:  # DESIGN_TOL where the layer can meet it, else the extended inverse's own default, said in the notes
        try:
            des = front.inverse_b(dev.target_gap, dev.slip_input, **kw, tol=DESIGN_TOL)
        except InfeasibleTargetError as first:
            des = front.inverse_b(dev.target_gap, dev.slip_input, **kw)
            miss = des.target_error / float(np.abs(des.gap_target).max())
            design_notes = (f"the reduced design meets the target to {100 * miss:.2g} % of the max target, not "
                            f"{100 * DESIGN_TOL:g} % ({first}); the height's expected error adds this miss to the "
                            f"model's",)
    x_m = dev.x_inlet(x)
    thickness = des.beta * np.asarray(des.xi) * dev.L
    target = dev.target_gap(x) * dev.H * np.ones_like(x)
    fwd = des.forward
    height = np.asarray(des.gap) * dev.H
    P = dev.pressure_scale
    p0, p_in = des.p0_bar * P, (fwd.pressure_drop + des.p0_bar) * P
    misses, notes, bounded = (), (), None
    bounds, worst = _bounds_violation(dev, x_m, thickness)
    checks = []
    if bounds:
        text = "; ".join(bounds)
        if "layer_bounds" not in accept:
            exc = InfeasibleTargetError("height needs a layer outside the manufacturing bounds", float(x[worst]),
                                        reason=text)
            exc.args = (f"{dev.source}: the target height needs a layer outside the manufacturing bounds: {text}; "
                        "accept it (--accept layer_bounds) to get the best layer within the bounds and where its "
                        "height then misses the target",)
            raise exc
        thickness, r, bounded = _bounded_design(dev, des, x, thickness, dev.target_gap(x))
        height = np.asarray(r.gap) * dev.H
        p_in = (r.pressure_drop + des.p0_bar) * P
        misses, bounded["misses"] = _bound_misses(dev, x_m, thickness, height, target, max(des.tol, MISS_REPORTED))
        misses = tuple(misses)
        notes = (f"the best layer within the bounds (accepted; misfit rms {100 * bounded['rms']:.2g} % of the max "
                 f"target, the layer cut to the bounds {100 * bounded['rms_start']:.2g} %): {text}",)
        checks.append(Check("layer_bounds", float(np.abs(height - target).max() / np.abs(target).max()), des.tol,
                            "error", notes[0] + ("; " + "; ".join(misses) if misses else ""), accepted=True))
    p_grid = (np.asarray((r if bounded is not None else fwd).p, dtype=float)) * P
    checks += _post_checks(dev, x, thickness, height, p_grid)
    errors = [c for c in checks if c.severity == "error" and not c.accepted and c.name not in accept]
    if errors:
        raise DeviceCheckError("; ".join(f"{dev.source}: {c.message}" for c in errors))
    checks = [Check(c.name, c.value, c.limit, c.severity, c.message, accepted=c.severity == "error", where_mm=c.where_mm)
              if c.severity == "error" else c for c in checks]
    return DeviceResult(kind="design", device=dev, x_m=x_m, thickness_m=thickness, height_m=height, target_m=target,
                        outlet_pressure_Pa=p0, inlet_pressure_Pa=p_in, layer_model=_beyond_map(des.layer_model, checks),
                        checks=tuple(checks), misses=misses, solve_time_s=time.perf_counter() - t0, notes=design_notes + notes,
                        bounded=bounded)


def read_layer_csv(path):
    """(x_m from the inlet, thickness_m) of a layer CSV with columns x_mm, thickness_mm (the
    design's layer.csv), checked (ehd_reduced._io.read_points): numbers, x strictly increasing,
    thickness > 0."""
    from ._io import read_points

    def header(h):
        if h != ["x_mm", "thickness_mm"]:
            raise ValueError(f"{path}: a layer CSV's first line must be 'x_mm,thickness_mm'; got {','.join(h)!r}")
    _, rows = read_points(path, str(path), value="thickness_mm", check_header=header)
    return 1e-3 * np.array([a for _, a, _ in rows]), 1e-3 * np.array([b for _, _, b in rows])


def predict(dev: Device, layer_csv=None, *, accept=(), layer_model="auto") -> DeviceResult:
    """The height that a given layer gives in the device: ``layer_csv`` (x_mm, thickness_mm from
    the inlet, covering the channel), else the device's ``[layer] thickness``; at the device's
    outlet pressure (``[outlet] pressure`` must be a value; with "auto" it is the design's and
    the given layer carries none)."""
    import time
    t0 = time.perf_counter()
    if dev.p0 is None:
        raise ValueError(f"{dev.source}: [outlet] pressure = \"auto\" is a design's; predicting a given layer needs "
                         "the outlet pressure as a value (e.g. pressure = \"2 kPa\", or the design.json's "
                         "outlet_pressure_Pa)")
    x = _grid(dev)
    x_m = dev.x_inlet(x)
    if layer_csv is not None:
        xs, ts = read_layer_csv(layer_csv)
        span = (xs[0], xs[-1])
        tol_m = 1e-6 * dev.length
        if span[0] > tol_m or span[1] < dev.length - tol_m:
            raise ValueError(f"{layer_csv}: x_mm covers {1e3 * span[0]:g}-{1e3 * span[1]:g} mm; it must cover the "
                             f"channel, 0-{1e3 * dev.length:g} mm")
        thickness = np.interp(x_m, xs, ts)
    elif dev.has_layer:
        thickness = np.asarray(dev.thickness(x_m), dtype=float) * np.ones_like(x_m)
    else:
        raise ValueError(f"{dev.source}: no layer to predict: give --layer layer.csv (x_mm,thickness_mm) or "
                         "[layer] thickness in the device file")
    g = dev.groups
    b = float(thickness.max()) / dev.L
    P = dev.pressure_scale
    phi0 = b * P / dev.M
    r = front.solve(thickness / thickness.max(), dev.slip_input, gamma=g.gamma, kappa=g.kappa, phi0=phi0,
                    p0_bar=dev.p0 / P, x=x, beta=b, layer=dev.layer(layer_model))
    height = np.asarray(r.gap) * dev.H
    target = dev.target_gap(x) * dev.H * np.ones_like(x) if dev.has_target else None
    checks = _post_checks(dev, x, thickness, height, np.asarray(r.p, dtype=float) * P)
    bounds, _ = _bounds_violation(dev, x_m, thickness)
    if bounds:
        checks.append(Check("layer_bounds", float(thickness.max()), dev.max_thickness or math.inf, "warning",
                            "the given layer is outside the manufacturing bounds: " + "; ".join(bounds)))
    errors = [c for c in checks if c.severity == "error" and c.name not in accept]
    if errors:
        raise DeviceCheckError("; ".join(f"{dev.source}: {c.message}" for c in errors))
    return DeviceResult(kind="predict", device=dev, x_m=x_m, thickness_m=thickness, height_m=height, target_m=target,
                        outlet_pressure_Pa=dev.p0, inlet_pressure_Pa=(r.pressure_drop + r.p0_bar) * P,
                        layer_model=_beyond_map(r.layer_model, checks), checks=tuple(checks),
                        misses=tuple(_misses(x_m, height, target, 0.01)) if target is not None else (),
                        solve_time_s=time.perf_counter() - t0)


def _figure(res: DeviceResult):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    if res.robustness is None:
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True, gridspec_kw=dict(height_ratios=(3, 2)))
    else:
        fig, (a1, a3, a2) = plt.subplots(3, 1, figsize=(7, 9), sharex=True, gridspec_kw=dict(height_ratios=(3, 3, 2)))
        from . import robustness
        robustness.plot(a3, res.robustness)
    x = 1e3 * res.x_m
    if res.target_m is not None:
        a1.plot(x, 1e6 * res.target_m, "k--", lw=1.5, label="target")
    m = res.layer_model
    exp = m.get("expected_error")
    exp = "" if exp is None else f", expected within {100 * exp:.2g} %"
    a1.plot(x, 1e6 * res.height_m, "C0", lw=1.5, label=f"predicted ({m.get('model')} layer model{exp})")
    a1.axhline(1e6 * res.device.H, color="0.6", lw=0.8, ls=":", label="undeformed height H")
    a1.set_ylabel("channel height (um)")
    a1.legend(fontsize=8)
    a1.grid(alpha=0.3)
    title = (f"{Path(res.device.source).name}: {res.kind}; outlet {res.outlet_pressure_Pa:.4g} Pa, pressure drop "
             f"{res.pressure_drop_Pa:.4g} Pa")
    a1.set_title(title, fontsize=9)
    a2.fill_between(x, 0, 1e3 * res.thickness_m, color="C1", alpha=0.5, lw=0)
    a2.plot(x, 1e3 * res.thickness_m, "C1", lw=1.2, label="layer thickness")
    for bound, name in ((res.device.max_thickness, "max_thickness"), (res.device.min_thickness, "min_thickness")):
        if bound is not None:
            a2.axhline(1e3 * bound, color="C3", lw=0.8, ls="--", label=name)
    a2.set_ylabel("layer (mm)")
    a2.set_xlabel("x from the inlet (mm)")
    a2.legend(fontsize=8)
    a2.grid(alpha=0.3)
    fig.tight_layout()
    return fig


#: the 3D check's coarse mesh (each level doubles every count): the paper's scenes' counts
CHECK_CELLS = dict(nx=40, ny_fluid=1, ny_solid=1, nz=6)
#: the 3D check's cell next to the fluid's side wall, in units of H (the paper's scenes: 5 H)
SIDE_WALL_CELL_H = 5.0


def device_mesh(dev: Device) -> dict:
    """The 3D reference's mesh from a device's proportions: ``coarse``, the coarse level's counts
    (CHECK_CELLS; no nz in the slit), and in 3D ``z_grading``, so that the cell next to the fluid's
    side wall is SIDE_WALL_CELL_H x H (the 3D check's scene and ``ehd3d design DEVICE.toml``)."""
    mesh = dict(coarse={k: v for k, v in CHECK_CELLS.items() if not (dev.slit and k == "nz")})
    if not dev.slit:
        mesh["z_grading"] = float(min(1e6, max(4.0, dev.W / (SIDE_WALL_CELL_H * dev.H) + 1.0)))
    return mesh


def layer_csv_text(x_m, thickness_m) -> str:
    """layer.csv: x_mm (from the inlet), thickness_mm, 9 significant digits (:func:`read_layer_csv`)."""
    return "x_mm,thickness_mm\n" + "".join(f"{1e3 * a:.9g},{1e3 * b:.9g}\n" for a, b in zip(x_m, thickness_m))


def check_scene(res: DeviceResult, device_path: str) -> str:
    """The scene file of the 3D check of a result (``ehd3d run``): the device, the layer of
    layer-profile.csv (x_mm from -L to L, delta_mm) at the result's outlet pressure, a coarse mesh
    from the device's proportions (the side-wall cell SIDE_WALL_CELL_H x H)."""
    dev = res.device
    lines = ["# The 3D check of this layer (ehd3d: Navier-Stokes and elasticity, coupled):",
             "#   docker/run mpirun -n 2 python3 -m ehd3d run check-3d.toml --out ../check-3d",
             "# (--level medium or fine for a finer mesh; gap_midplane.csv compares it with the reduced model)",
             "[case]", f"device = {json.dumps(str(device_path))}", "", "[geometry]"]
    if dev.slit:
        lines += ["dimension = 2"]
    else:
        lines += ["dimension = 3", "symmetry = true"]
    lines += ["", "[mesh]", 'level = "coarse"']
    mesh = device_mesh(dev)
    if "z_grading" in mesh:
        zg = mesh["z_grading"]
        lines.append(f"z_grading = {zg:.6g}  # the cell next to the side wall: W / (z_grading - 1) = "
                     f"{1e3 * dev.W / (zg - 1):.3g} mm")
    lines += ["", "[mesh.coarse]"] + [f"{k} = {v}" for k, v in mesh["coarse"].items()]
    lines += ["", "[layer]", 'profile = "layer-profile.csv"', f"p0_Pa = {res.outlet_pressure_Pa!r}", ""]
    return "\n".join(lines)


def write(res: DeviceResult, out, tool="ehd_reduced design") -> Path:
    """design.json, layer.csv, design.png, and the 3D check's scene (check-3d.toml with
    layer-profile.csv) in ``out``, built beside it and swapped in whole."""
    import os

    from ._io import OutputDir, save_figure, write_json, write_text
    with OutputDir(out, tool=tool) as od:
        write_json(od.tmp / "design.json", res.record())
        write_text(od.tmp / "layer.csv", layer_csv_text(res.x_m, res.thickness_m))
        L = res.device.L
        prof = ["x_mm,delta_mm"] + [f"{1e3 * (a - L):.12g},{1e3 * b:.12g}" for a, b in zip(res.x_m, res.thickness_m)]
        prof[1] = f"{-1e3 * L:.12g},{1e3 * res.thickness_m[0]:.12g}"
        prof[-1] = f"{1e3 * L:.12g},{1e3 * res.thickness_m[-1]:.12g}"
        write_text(od.tmp / "layer-profile.csv", "\n".join(prof) + "\n")
        device_path = os.path.relpath(Path(res.device.source).resolve(), od.target.resolve())
        write_text(od.tmp / "check-3d.toml", check_scene(res, device_path))
        import matplotlib.pyplot as plt
        fig = _figure(res)
        save_figure(fig, od.tmp / "design.png")
        plt.close(fig)
        od.commit()
    return od.target
