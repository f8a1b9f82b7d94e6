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

* ``layer_bounds``: the designed layer against the device's ``min_thickness`` and
  ``max_thickness``. A layer outside them is an error that says where (mm from the inlet) and by
  how much. With ``accept=("layer_bounds",)`` the layer is cut to the bounds, solved again with
  the same model, and the result says where the height then misses the target and by how much.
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

__all__ = ["DeviceResult", "design", "predict", "read_layer_csv", "write", "POST_CHECKS"]

#: the checks after the solve: warning and error limits
POST_CHECKS = {"strain": (0.1, 0.3), "aspect": (0.1, 0.3)}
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
                 misses=list(self.misses), notes=list(self.notes), solve_time_s=self.solve_time_s,
                 layer=dict(max_thickness_mm=1e3 * float(self.thickness_m.max()),
                            min_thickness_mm=1e3 * float(self.thickness_m.min())),
                 profile=dict(x_mm=(1e3 * self.x_m).tolist(), thickness_mm=(1e3 * self.thickness_m).tolist(),
                              height_um=(1e6 * self.height_m).tolist(),
                              target_um=None if self.target_m is None else (1e6 * self.target_m).tolist()))
        return d


def _grid(dev):
    k = dev.groups.kappa
    return np.linspace(-1.0 / k, 1.0 / k, N_POINTS)


def _post_checks(dev, x, thickness_m, height_m):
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
                      "lubrication needs a slender channel: a lower target height or a longer channel"))
    return out


def _check(name, value, where_m, what, change):
    warn, err = POST_CHECKS[name]
    sev = "error" if value > err else ("warning" if value > warn else "ok")
    lim = err if sev == "error" else warn
    msg = f"{what} = {value:.3g} at x = {1e3 * where_m:.4g} mm" + (
        f" (> {lim:g}): {change}" if sev != "ok" else f" (<= {warn:g})")
    return Check(name, value, lim, sev, msg, where_mm=1e3 * float(where_m))


def _bounds_violation(dev, x_m, thickness_m):
    """(messages, violated) of a layer against the device's bounds: where (mm) and by how much."""
    msgs = []
    for bound, bad, word in ((dev.max_thickness, thickness_m > (dev.max_thickness or math.inf) * (1 + 1e-9), "above"),
                             (dev.min_thickness, thickness_m < (dev.min_thickness or 0.0) * (1 - 1e-9), "below")):
        if bound is None or not np.any(bad):
            continue
        idx = np.flatnonzero(bad)
        worst = idx[np.argmax(thickness_m[idx])] if word == "above" else idx[np.argmin(thickness_m[idx])]
        msgs.append(f"the layer would have to be {1e3 * thickness_m[worst]:.3g} mm thick at x = "
                    f"{1e3 * x_m[worst]:.4g} mm, {word} the {'max' if word == 'above' else 'min'}_thickness "
                    f"{1e3 * bound:.3g} mm, over x = {1e3 * x_m[idx[0]]:.4g}-{1e3 * x_m[idx[-1]]:.4g} mm")
    return msgs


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


def design(dev: Device, *, accept=(), tol=None, layer_model="auto") -> DeviceResult:
    """The layer (and, with ``[outlet] pressure = "auto"``, the outlet pressure) that gives the
    device's target height (module docstring). ``accept``: names of post-solve checks whose
    errors are accepted (``layer_bounds``, ``strain``, ``aspect``); ``layer_model``: "auto" or a
    model's name (:data:`ehd_reduced.layer_models.MODEL_NAMES`). Raises
    InfeasibleTargetError (a target no layer within the bounds meets, unless accepted) or
    DeviceCheckError (a check's error)."""
    import time
    if not dev.has_target:
        raise ValueError(f"{dev.source}: [target] is missing: a design needs a target height (height = a formula "
                         "of x, or csv = points x_mm,height_um)")
    t0 = time.perf_counter()
    g = dev.groups
    x = _grid(dev)
    des = front.inverse_b(dev.target_gap, dev.slip_input, gamma=g.gamma, kappa=g.kappa, phi0=g.phi0, beta=g.beta,
                          x=x, layer=dev.layer(layer_model), **({} if tol is None else {"tol": tol}))
    x_m = dev.x_inlet(x)
    thickness = des.beta * np.asarray(des.xi) * dev.L
    target = dev.target_gap(x) * dev.H * np.ones_like(x)
    fwd = des.forward
    height = np.asarray(des.gap) * dev.H
    P = dev.pressure_scale
    p0, p_in = des.p0_bar * P, (fwd.pressure_drop + des.p0_bar) * P
    misses, notes = (), ()
    bounds = _bounds_violation(dev, x_m, thickness)
    checks = []
    if bounds:
        text = "; ".join(bounds)
        if "layer_bounds" not in accept:
            worst = int(np.argmax(np.abs(thickness - np.clip(thickness, dev.min_thickness or 0.0,
                                                             dev.max_thickness or math.inf))))
            exc = InfeasibleTargetError("height needs a layer outside the manufacturing bounds", float(x[worst]),
                                        reason=text)
            exc.args = (f"{dev.source}: the target height needs a layer outside the manufacturing bounds: {text}; "
                        "accept it (--accept layer_bounds) to get the layer cut to the bounds and where its height "
                        "then misses the target",)
            raise exc
        lo = dev.min_thickness or 0.0
        hi = dev.max_thickness or math.inf
        cut = np.clip(thickness, lo, hi)
        b = float(cut.max()) / dev.L
        r = front.solve(cut / cut.max(), dev.slip_input, gamma=g.gamma, kappa=g.kappa, phi0=des.phi0 / des.beta * b,
                        p0_bar=des.p0_bar, x=x, beta=b, layer=dev.layer(fwd.layer_model["model"]))
        thickness, height = cut, np.asarray(r.gap) * dev.H
        p_in = (r.pressure_drop + des.p0_bar) * P
        misses = tuple(_misses(x_m, height, target, des.tol))
        notes = (f"layer cut to the bounds (accepted): {text}",)
        checks.append(Check("layer_bounds", float(np.abs(height - target).max() / np.abs(target).max()), des.tol,
                            "error", notes[0] + ("; " + "; ".join(misses) if misses else ""), accepted=True))
    checks += _post_checks(dev, x, thickness, height)
    errors = [c for c in checks if c.severity == "error" and not c.accepted and c.name not in accept]
    if errors:
        raise DeviceCheckError("; ".join(f"{dev.source}: {c.message}" for c in errors))
    checks = [Check(c.name, c.value, c.limit, c.severity, c.message, accepted=c.severity == "error", where_mm=c.where_mm)
              if c.severity == "error" else c for c in checks]
    return DeviceResult(kind="design", device=dev, x_m=x_m, thickness_m=thickness, height_m=height, target_m=target,
                        outlet_pressure_Pa=p0, inlet_pressure_Pa=p_in, layer_model=dict(des.layer_model),
                        checks=tuple(checks), misses=misses, solve_time_s=time.perf_counter() - t0, notes=notes)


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
    checks = _post_checks(dev, x, thickness, height)
    bounds = _bounds_violation(dev, x_m, thickness)
    if bounds:
        checks.append(Check("layer_bounds", float(thickness.max()), dev.max_thickness or math.inf, "warning",
                            "the given layer is outside the manufacturing bounds: " + "; ".join(bounds)))
    errors = [c for c in checks if c.severity == "error" and c.name not in accept]
    if errors:
        raise DeviceCheckError("; ".join(f"{dev.source}: {c.message}" for c in errors))
    return DeviceResult(kind="predict", device=dev, x_m=x_m, thickness_m=thickness, height_m=height, target_m=target,
                        outlet_pressure_Pa=dev.p0, inlet_pressure_Pa=(r.pressure_drop + r.p0_bar) * P,
                        layer_model=dict(r.layer_model), checks=tuple(checks),
                        misses=tuple(_misses(x_m, height, target, 0.01)) if target is not None else (),
                        solve_time_s=time.perf_counter() - t0)


def _figure(res: DeviceResult):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True, gridspec_kw=dict(height_ratios=(3, 2)))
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
    if not dev.slit:
        zg = min(1e6, max(4.0, dev.W / (SIDE_WALL_CELL_H * dev.H) + 1.0))
        lines.append(f"z_grading = {zg:.6g}  # the cell next to the side wall: W / (z_grading - 1) = "
                     f"{1e3 * dev.W / (zg - 1):.3g} mm")
    lines += ["", "[mesh.coarse]"] + [f"{k} = {v}" for k, v in CHECK_CELLS.items() if not (dev.slit and k == "nz")]
    lines += ["", "[layer]", 'profile = "layer-profile.csv"', f"p0_Pa = {res.outlet_pressure_Pa!r}", ""]
    return "\n".join(lines)


def write(res: DeviceResult, out, tool="ehd_reduced design") -> Path:
    """design.json, layer.csv, design.png, and the 3D check's scene (check-3d.toml with
    layer-profile.csv) in ``out``, built beside it and swapped in whole."""
    import os

    from ._io import OutputDir, save_figure, write_json, write_text
    with OutputDir(out, tool=tool) as od:
        write_json(od.tmp / "design.json", res.record())
        lines = ["x_mm,thickness_mm"] + [f"{1e3 * a:.9g},{1e3 * b:.9g}" for a, b in zip(res.x_m, res.thickness_m)]
        write_text(od.tmp / "layer.csv", "\n".join(lines) + "\n")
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
