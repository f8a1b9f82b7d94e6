"""Robustness of a device's design: how the channel height moves when the layer's E and nu, the
flow rate and the layer's thickness are off by stated amounts, and the height at other flow
rates (a design holds at one).

:func:`sensitivity` takes a :class:`~ehd_reduced.device_design.DeviceResult` (a design or a
prediction) and solves the forward problem again with the layer *as designed* (its thickness
profile held, in metres) and the outlet pressure *as designed* (held in Pa), each parameter
perturbed alone, + and -:

* ``E``: Young's modulus times (1 -+ E) (a fraction, in [0, 1));
* ``nu``: Poisson's ratio -+ nu (absolute), clipped to [0, :data:`NU_MAX`] (the clip is recorded);
* ``flow_rate``: the flow rate times (1 -+ flow_rate) (a fraction, in [0, 1));
* ``thickness_m``: the layer's thickness -+ thickness_m everywhere (a uniform offset, m); an
  offset that leaves the layer thinner than :data:`THICKNESS_FLOOR_M` anywhere is refused.

and all four together at the corners of that box (2^4 = 16 solves), plus ``samples`` points drawn
uniformly inside it (seeded: the same numbers every run), whose pointwise min and max are the
combined envelope. For each: the largest |h - h_design| / max h_design and where (x in mm from
the inlet), signed. Then the height at the other flow rates ``flow_rates`` (multiples of the
device's flow rate), with the outlet pressure held at the designed value in Pa (not rescaled with
the flow: a device's outlet is what it is; at another flow rate the designed outlet pressure is
not the one the design would choose).

The solve is the design's own: the model the design used (``result.layer_model["model"]``, its
3D cells where it has them) through :func:`ehd_reduced.front.solve`, on the design's grid, with
each perturbed device rebuilt as :mod:`ehd_reduced.device` builds one (the
:class:`~ehd_reduced.params.System` of the perturbed E, nu, q and its groups; E and nu enter
through the confined modulus M = lambda + 2 G in phi0 = beta P / M, nu also through the extended
models' layer; the flow rate through the pressure scale P, and so through phi0 and p0_bar =
p0 / P; the thickness through beta and xi). Every height is reported as the design's height plus
the change between the perturbed solve and the nominal one (same solver, same grid), so a zero
perturbation gives the design's height exactly and the inverse's own residual (the nominal
solve against the design's height, ``nominal_residual``, ~1e-9) does not enter the changes.
Identical inputs are solved once (a zero amount, a clipped nu, a multiple of 1).

:func:`plot` draws the panel: the design height, each parameter's band (min to max of its - and
+ solves), the combined envelope, and the other flow rates' curves, in um along x in mm.

Uses numpy; matplotlib for :func:`plot` only.
"""
from __future__ import annotations

import dataclasses
import itertools
import math
import time

import numpy as np

from . import front

__all__ = ["sensitivity", "plot", "PARAMETERS", "NU_MAX", "THICKNESS_FLOOR_M", "DEFAULTS"]

#: the perturbed parameters, in the order of the corners
PARAMETERS = ("E", "nu", "flow_rate", "thickness_m")
#: nu is clipped to [0, NU_MAX]
NU_MAX = 0.4999
#: the thinnest layer a thickness offset may leave (m): below it the offset is refused
THICKNESS_FLOOR_M = 1e-9
#: the default amounts
DEFAULTS = dict(E=0.2, nu=0.005, flow_rate=0.1, thickness_m=20e-6, flow_rates=(0.5, 0.75, 1.25, 1.5), samples=0)
_LABEL = {"E": "E", "nu": "nu", "flow_rate": "Q", "thickness_m": "thickness"}


# ----------------------------------------------------------------------------- refusals
def _number(name, value, lo, hi, *, hi_open, what):
    """value as a float in [lo, hi) or [lo, hi], else a ValueError naming the argument and the range."""
    rng = f"[{lo:g}, {hi:g}{')' if hi_open else ']'}"
    try:
        ok = not isinstance(value, bool) and math.isfinite(float(value))
    except (TypeError, ValueError):
        ok = False
    if ok:
        v = float(value)
        ok = lo <= v and (v < hi if hi_open else v <= hi)
    if not ok:
        raise ValueError(f"{name} ({what}) must be a finite number in {rng}; got {value!r}")
    return float(value)


def _amounts(E, nu, flow_rate, thickness_m, flow_rates, samples):
    E = _number("E", E, 0.0, 1.0, hi_open=True, what="the fraction Young's modulus may be off by, E (1 -+ E)")
    nu = _number("nu", nu, 0.0, 0.5, hi_open=True, what="the amount Poisson's ratio may be off by, nu -+ nu")
    flow_rate = _number("flow_rate", flow_rate, 0.0, 1.0, hi_open=True,
                        what="the fraction the flow rate may be off by, Q (1 -+ flow_rate)")
    thickness_m = _number("thickness_m", thickness_m, 0.0, math.inf, hi_open=True,
                          what="the uniform offset of the layer's thickness, in m")
    try:
        mults = [float(m) if not isinstance(m, bool) else math.nan for m in np.atleast_1d(flow_rates).tolist()]
    except (TypeError, ValueError):
        mults = [math.nan]
    if not all(math.isfinite(m) and m > 0 for m in mults):
        raise ValueError(f"flow_rates (multiples of the device's flow rate) must be finite numbers > 0, in (0, inf); "
                         f"got {flow_rates!r}")
    if samples is None:
        samples = 0
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 0:
        raise ValueError(f"samples (points drawn inside the box besides its 16 corners) must be an integer >= 0, "
                         f"in [0, inf); got {samples!r}")
    return dict(E=E, nu=nu, flow_rate=flow_rate, thickness_m=thickness_m), mults, int(samples)


# ----------------------------------------------------------------------------- the solves
def _device(dev, *, E, nu, flow_factor):
    """The device with E, nu and the flow rate changed, rebuilt as device.from_dict builds it:
    the Lame moduli, M, q, the System and its groups (the pre-solve checks are the nominal's)."""
    from .params import lame
    if E == dev.E and nu == dev.nu and flow_factor == 1.0:
        return dev
    lam, G = lame(E, nu)
    q = dev.q * flow_factor
    system = dev.system.with_(E=E, nu=nu, Q=q)
    return dataclasses.replace(dev, E=E, nu=nu, lam=lam, G=G, M=lam + 2.0 * G, flow_rate=dev.flow_rate * flow_factor,
                               q=q, system=system, groups=system.dimensionless())


class _Solver:
    """The forward solve of a result's layer and outlet pressure with E, nu, the flow rate and a
    thickness offset changed (each distinct input solved once)."""

    def __init__(self, result):
        self.result = result
        self.dev = dev = result.device
        k = dev.groups.kappa  # the design's grid (x in [-1/kappa, 1/kappa], as many points as the result's)
        x = np.linspace(-1.0 / k, 1.0 / k, np.size(result.x_m))
        if x.shape != np.shape(result.x_m) or not np.allclose(dev.x_inlet(x), result.x_m, rtol=0, atol=1e-12 * dev.L):
            x = dev.x_model(result.x_m)
        self.x = x
        self.thickness = np.asarray(result.thickness_m, dtype=float)
        self.p0 = float(result.outlet_pressure_Pa)
        rec = dict(result.layer_model or {})
        self.model = rec.get("model") or "auto"
        self.cells = tuple(rec["cells"]) if self.model == "layer-3d" and rec.get("cells") else None
        self.cache = {}
        self.solves = 0

    @staticmethod
    def key(E, nu, flow_factor, offset):
        return float(E), float(nu), float(flow_factor), float(offset)

    def run(self, keys):
        """Solve the distinct keys grouped by the layer they discretise (nu, thickness offset), the
        nominal layer first: the extended models keep only the last few layers
        (:mod:`ehd_reduced.extended`'s caches), and E and the flow rate change only phi0 and p0_bar."""
        nominal = (self.dev.nu, 0.0)
        todo = sorted(dict.fromkeys(k for k in keys if k not in self.cache),
                      key=lambda k: ((k[1], k[3]) != nominal, k[1], k[3], k[0], k[2]))
        for k in todo:
            self.height(*k)

    def height(self, E, nu, flow_factor, offset):
        key = self.key(E, nu, flow_factor, offset)
        if key not in self.cache:
            dev = _device(self.dev, E=key[0], nu=key[1], flow_factor=key[2])
            t = self.thickness + key[3]
            b = float(t.max()) / dev.L
            P = dev.pressure_scale
            layer = dev.layer(self.model)
            if self.cells is not None:
                layer = dataclasses.replace(layer, cells=self.cells)
            g = dev.groups
            r = front.solve(t / t.max(), dev.slip_input, gamma=g.gamma, kappa=g.kappa, phi0=b * P / dev.M,
                            p0_bar=self.p0 / P, x=self.x, beta=b, layer=layer)
            used = (getattr(r, "layer_model", None) or {}).get("model", "winkler")
            if self.model != "auto" and used != self.model:
                raise RuntimeError(f"the robustness solve used the {used!r} layer model, not the design's "
                                   f"{self.model!r}")
            self.cache[key] = np.asarray(r.gap, dtype=float) * dev.H
            self.solves += 1
        return self.cache[key]


def _change(x_mm, h, h_design, scale):
    """max |h - h_design| / scale, where (x in mm) and signed there."""
    d = (h - h_design) / scale
    i = int(np.argmax(np.abs(d)))
    return dict(max_change=float(abs(d[i])), signed_change=float(d[i]), x_mm=float(x_mm[i]),
                change_um=float(1e6 * (h[i] - h_design[i])))


def _pct(f):
    return f"{100 * f:.3g} %"


def sensitivity(result, *, E=DEFAULTS["E"], nu=DEFAULTS["nu"], flow_rate=DEFAULTS["flow_rate"],
                thickness_m=DEFAULTS["thickness_m"], flow_rates=DEFAULTS["flow_rates"], samples=DEFAULTS["samples"],
                seed=0) -> dict:
    """The robustness of a DeviceResult's height (module docstring): a JSON-ready dict with

    * ``amounts``, ``method`` (what is held and how), ``model``, ``outlet_pressure_Pa`` (held);
    * ``x_mm``, ``height_um`` (the design's);
    * ``parameters``: per parameter its ``minus`` and ``plus`` (``value`` in SI, ``height_um``,
      ``max_change`` = max |h - h_design| / max h_design, ``signed_change`` and ``change_um`` at
      ``x_mm``), its ``max_change`` and ``x_mm`` over both, and a ``note`` where nu was clipped;
    * ``combined``: the corners' (and samples') ``lower_um``, ``upper_um``, ``max_change``,
      ``x_mm`` and the ``worst`` point (each parameter's value);
    * ``flow_rates``: per multiple its ``flow_rate`` (SI), ``height_um`` and change;
    * ``summary`` (sentences), ``solves``, ``time_s``, ``nominal_residual``.

    Amounts: ``E`` and ``flow_rate`` fractions in [0, 1), ``nu`` in [0, 0.5) (absolute),
    ``thickness_m`` >= 0 (m; refused where it would leave the layer below
    :data:`THICKNESS_FLOOR_M`), ``flow_rates`` multiples > 0, ``samples`` an integer >= 0 (points
    drawn uniformly in the box with ``seed``, besides its 16 corners)."""
    amounts, mults, samples = _amounts(E, nu, flow_rate, thickness_m, flow_rates, samples)
    t0 = time.perf_counter()
    s = _Solver(result)
    dev = s.dev
    t_min = float(s.thickness.min())
    if t_min - amounts["thickness_m"] < THICKNESS_FLOOR_M:
        i = int(np.argmin(s.thickness))
        raise ValueError(f"thickness_m (the uniform offset of the layer's thickness) = {amounts['thickness_m']:g} m "
                         f"would leave the layer {1e6 * (t_min - amounts['thickness_m']):.4g} um thick at x = "
                         f"{1e3 * result.x_m[i]:.4g} mm (its thinnest, {1e6 * t_min:.4g} um): it must be in "
                         f"[0, {t_min - THICKNESS_FLOOR_M:.4g}) m, below the layer's thinnest")

    x_mm = 1e3 * np.asarray(result.x_m, dtype=float)
    h_design = np.asarray(result.height_m, dtype=float)
    scale = float(np.abs(h_design).max())
    nominal = dict(E=dev.E, nu=dev.nu, flow_rate=1.0, thickness_m=0.0)

    def values(name, sign):
        a = amounts[name]
        if name == "E":
            return dev.E * (1.0 + sign * a)
        if name == "nu":
            return float(np.clip(dev.nu + sign * a, 0.0, NU_MAX))
        if name == "flow_rate":
            return 1.0 + sign * a
        return sign * a

    def key(p):
        return s.key(p["E"], p["nu"], p["flow_rate"], p["thickness_m"])

    def heights(p):
        return h_design + (s.height(*key(p)) - h_nom)

    # every point first, solved in the order that reuses the discretised layers
    lo = {n: values(n, -1.0) for n in PARAMETERS}
    hi = {n: values(n, 1.0) for n in PARAMETERS}
    alone = [dict(nominal, **{n: v}) for n in PARAMETERS for v in (lo[n], hi[n])]
    points = [dict(zip(PARAMETERS, c)) for c in itertools.product(*[(lo[n], hi[n]) for n in PARAMETERS])]
    rng = np.random.default_rng(seed)
    for u in rng.random((samples, len(PARAMETERS))):
        points.append({n: lo[n] + ui * (hi[n] - lo[n]) for n, ui in zip(PARAMETERS, u)})
    flow_points = [dict(nominal, flow_rate=m) for m in mults]
    s.run([key(p) for p in [nominal] + alone + points + flow_points])
    h_nom = s.height(*key(nominal))
    residual = float(np.abs(h_nom - h_design).max() / scale)

    def si(name, v):
        return dev.flow_rate * v if name == "flow_rate" else v

    params = {}
    summary = []
    for name in PARAMETERS:
        entry = dict(amount=amounts[name], kind={"E": "fraction", "nu": "absolute", "flow_rate": "fraction",
                                                 "thickness_m": "offset (m)"}[name],
                     nominal=si(name, nominal[name]))
        for side, v in (("minus", lo[name]), ("plus", hi[name])):
            h = heights(dict(nominal, **{name: v}))
            entry[side] = dict(value=si(name, v), height_um=(1e6 * h).tolist(), **_change(x_mm, h, h_design, scale))
        best = max(("minus", "plus"), key=lambda k: entry[k]["max_change"])
        entry.update(max_change=entry[best]["max_change"], x_mm=entry[best]["x_mm"], worst=best)
        if name == "nu":
            want = (dev.nu - amounts["nu"], dev.nu + amounts["nu"])
            if want[0] < 0.0 or want[1] > NU_MAX:
                entry["note"] = (f"nu {dev.nu:g} -+ {amounts['nu']:g} clipped to [0, {NU_MAX:g}]: "
                                 f"{entry['minus']['value']:g} .. {entry['plus']['value']:g}")
        params[name] = entry
        for side, word in (("minus", "-"), ("plus", "+")):
            e = entry[side]
            amt = {"E": f"{100 * amounts['E']:.3g} %", "nu": f"{amounts['nu']:g}",
                   "flow_rate": f"{100 * amounts['flow_rate']:.3g} %",
                   "thickness_m": f"{1e6 * amounts['thickness_m']:.3g} um"}[name]
            summary.append(f"{_LABEL[name]} {word}{amt} moves the height by up to {_pct(e['max_change'])} of the max "
                           f"design height ({e['change_um']:+.3g} um) at x = {e['x_mm']:.4g} mm")

    # the combined box: its corners and samples
    lower = upper = h_design
    worst = (-1.0, None, None)
    for p in points:
        h = heights(p)
        lower, upper = np.minimum(lower, h), np.maximum(upper, h)
        c = _change(x_mm, h, h_design, scale)
        if c["max_change"] > worst[0]:
            worst = (c["max_change"], p, c)
    combined = dict(corners=2 ** len(PARAMETERS), samples=samples, seed=seed, lower_um=(1e6 * lower).tolist(),
                    upper_um=(1e6 * upper).tolist(), max_change=worst[2]["max_change"], x_mm=worst[2]["x_mm"],
                    signed_change=worst[2]["signed_change"], change_um=worst[2]["change_um"],
                    worst={n: si(n, v) for n, v in worst[1].items()})
    summary.append(f"all four off together (the box's {combined['corners']} corners"
                   + (f" and {samples} samples" if samples else "") + f"): up to {_pct(combined['max_change'])} "
                   f"({combined['change_um']:+.3g} um) at x = {combined['x_mm']:.4g} mm")

    flows = []
    for m, p in zip(mults, flow_points):
        h = heights(p)
        c = _change(x_mm, h, h_design, scale)
        flows.append(dict(multiple=m, flow_rate=dev.flow_rate * m, height_um=(1e6 * h).tolist(), **c))
        summary.append(f"at {m:g} x the flow rate (outlet pressure held at {result.outlet_pressure_Pa:.4g} Pa) the "
                       f"height differs from the design's by up to {_pct(c['max_change'])} ({c['change_um']:+.3g} um) "
                       f"at x = {c['x_mm']:.4g} mm")

    method = ("the forward solve of the designed layer (thickness held as designed, in m) with the model the design "
              f"used ({s.model}), each parameter perturbed alone (- and +) and all together at the box's corners"
              + (" and samples" if samples else "") + "; the outlet pressure held at the designed "
              f"{result.outlet_pressure_Pa:.6g} Pa, also at the other flow rates; E and the flow rate by fractions, "
              f"nu by an absolute amount clipped to [0, {NU_MAX:g}], the thickness by a uniform offset; every height "
              "is the design's plus the change of its solve from the nominal solve; changes are |h - h_design| / max "
              "h_design")
    return dict(amounts=dict(amounts, flow_rates=mults, samples=samples), method=method, model=s.model,
                outlet_pressure_Pa=float(result.outlet_pressure_Pa), x_mm=x_mm.tolist(),
                height_um=(1e6 * h_design).tolist(), H_um=1e6 * dev.H, parameters=params, combined=combined,
                flow_rates=flows,
                summary=summary, solves=s.solves, time_s=time.perf_counter() - t0, nominal_residual=residual)


# ----------------------------------------------------------------------------- the figure
def plot(ax_or_fig, rob):
    """Draw :func:`sensitivity`'s ``rob`` in an Axes (or a new one filling a Figure): the design
    height, each parameter's band (min to max of its - and + heights), the combined envelope
    and the other flow rates' curves, in um along x in mm. Returns the Axes."""
    ax = ax_or_fig.add_subplot(1, 1, 1) if hasattr(ax_or_fig, "add_subplot") else ax_or_fig
    x = np.asarray(rob["x_mm"])
    h = np.asarray(rob["height_um"])
    c = rob["combined"]
    ax.fill_between(x, c["lower_um"], c["upper_um"], color="0.85", lw=0,
                    label=f"all together (up to {_pct(c['max_change'])})")
    a = rob["amounts"]
    amt = {"E": f"E $\\pm$ {100 * a['E']:.3g} %", "nu": f"nu $\\pm$ {a['nu']:g}",
           "flow_rate": f"Q $\\pm$ {100 * a['flow_rate']:.3g} %",
           "thickness_m": f"thickness $\\pm$ {1e6 * a['thickness_m']:.3g} um"}
    order = sorted(range(len(PARAMETERS)), key=lambda k: -rob["parameters"][PARAMETERS[k]]["max_change"])
    for k in order:  # the widest band first, the narrower ones on top of it
        name = PARAMETERS[k]
        e = rob["parameters"][name]
        lo = np.minimum(np.minimum(e["minus"]["height_um"], e["plus"]["height_um"]), h)
        hi = np.maximum(np.maximum(e["minus"]["height_um"], e["plus"]["height_um"]), h)
        ax.fill_between(x, lo, hi, color=f"C{k}", alpha=0.5, lw=0,
                        label=f"{amt[name]} (up to {_pct(e['max_change'])})")
    import matplotlib
    cmap = matplotlib.colormaps["viridis"]
    n = max(len(rob["flow_rates"]) - 1, 1)
    for j, f in enumerate(rob["flow_rates"]):
        ax.plot(x, f["height_um"], color=cmap(0.9 * j / n), lw=1.0, ls="--",
                label=f"{f['multiple']:g} Q")
    ax.plot(x, h, "k", lw=1.5, label="design")
    if rob.get("H_um") is not None:
        ax.axhline(rob["H_um"], color="0.6", lw=0.8, ls=":", label="undeformed height H")
    ax.set_xlabel("x from the inlet (mm)")
    ax.set_ylabel("height (um)")
    ax.set_title(f"robustness: the designed layer held, outlet at {rob['outlet_pressure_Pa']:.4g} Pa", fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    return ax
