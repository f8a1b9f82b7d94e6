"""``python -m ehd3d design``: a layer whose 3D (or 2D) midplane gap meets a target, checked by
the reference itself, and the files to make it.

    mpirun -n 2 python3 -m ehd3d design scenes/fig3b-table1-wL.toml --level medium --out results/design

The loop (output space mapping, with the reduced model as the approximate sensitivity):

1. The reduced model is the one ehd_reduced.layer_models' auto rule picks for the scene's layer
   (nu, layer ends and, in 3D, W/L and the layer's side faces, at the design's thickness): the
   cheapest model expected within 1 % of the max gap (Winkler, the plane-strain slit, the product
   layer with the averaged or the span film, the 3D layer), its reason and expected error printed
   and kept in design.json. A layer the rule cannot take (nu = 1/2, a channel narrower than the
   finite-width film's W >= 10 H) is refused (exit 2); a model that fails raises and says so:
   no other model is tried. Start from that model's layer for the scene's case and target
   (inverse B, then the model's least-squares fit of the target).
2. Solve the layer with ehd3d (a whole ``ehd3d run`` of a scene file that holds the layer, at the
   loop's level) and measure its midplane gap g against the target T:
   error = max |g - T| / max T over the interface nodes.
3. Correct: the reduced model R of the current layer plus the 3D defect is the next reduced
   target, T' = R + omega (T - g), and the reduced model's fit, started from the current layer,
   gives the next layer and outlet pressure (omega = 1, halved from the best layer when the error
   grows; the defect mapped through the level's earlier solves, :func:`_mapped`). The system's
   data (E, nu, mu, Q, L, H, W, boundary conditions) stay fixed; the layer is floored at the
   scene's thin_floor, as the mesh would.
4. When the error at the loop's level is within the tolerance, solve the same layer on the next
   finer level (the confirmation); when it is within LOOP_BAND (10) x the tolerance, solve the
   corrected layer there; if that misses, correct with the confirmation level's defect and solve
   there again. The design is done when a confirmation-level solve meets the tolerance; its
   error is the design's. Every 3D solve counts as an iteration; past
   ``--max-iterations`` the design fails (exit 1) with its history.

A target the reduced model cannot reach (a negative thickness, or suction) is refused before
any 3D solve (exit 2) with where and why; a correction the reduced inverse cannot meet ends the
loop with the same kind of message (exit 1).

Output (built beside --out and swapped in whole): design.json (``converged``, ``iterations``,
``final_error``, the history, the errors at both levels, ``reduced_model``: the model, reason,
expected error, solve keywords and its own error in 3D, the system, ``p0_Pa``), layer.csv
(``x_mm,delta_mm``), scene.toml (``ehd3d run DIR/scene.toml`` gives the confirmed gap; its
run.json has ``gap_difference_target``), gap.png, layer.step and layer.stl (the full-width solid
in mm, geo.cad), and iterations/ (each solve's scene, layer and run.json).
"""
from __future__ import annotations

import argparse
import functools
import math
import os
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from ehd_reduced import cmdline

DEFAULT_TOLERANCE = 0.005
DEFAULT_MAX_ITERATIONS = 8


@dataclass(frozen=True)
class Plan:
    """What a design checks before anything is built: the base scene (with the custom target),
    its TOML tables, the target, the levels, the tolerance and the reduced model."""

    scene: Any = field(repr=False)
    tables: dict = field(repr=False)
    scene_file: str
    target: Any = field(repr=False)  # callable of the reduced x
    target_text: str | None
    loop_level: str
    confirm_level: str
    tolerance: float
    max_iterations: int
    fluid_model: str
    reduced: "ReducedModel"  # the reduced model of the fit: the auto choice of ehd_reduced.layer_models
    width_mm: float  # the CAD layer's full width
    memory_limit_gb: float | None
    x: np.ndarray = field(repr=False)  # the reduced grid
    controls: dict = field(repr=False)  # level -> its x nodes, reduced x: the fit's control points there
    level_note: str | None = None  # why these levels (a device design's, from its tolerance: device_level)

    @property
    def L_mm(self) -> float:
        return 1e3 * self.scene.L

    @property
    def target_x(self) -> np.ndarray:
        """The target gap on the reduced grid."""
        return np.asarray(self.target(self.x), dtype=float) * np.ones_like(self.x)

    @property
    def outlet_pressure_given(self) -> bool:
        """True when the scene's device file gives the outlet pressure ([outlet] pressure = a
        value): the fit then holds it (:data:`FIT_P0` moves only a designed outlet pressure)."""
        dev = self.scene.case.device
        return dev is not None and dev.p0 is not None

    @property
    def model(self) -> str:
        """The name (ehd_reduced.layer_models.MODELS) of the reduced model the fit solves with."""
        return self.reduced.model

    @property
    def model_note(self) -> str:
        return self.reduced.note

    @property
    def layer_args(self) -> dict:
        """The layer's settings of the scene: nu, ends, width W/L (inf in 2D), sides (None in 2D)."""
        lyr = self.reduced.layer
        return dict(nu=lyr.nu, ends=lyr.ends, width=lyr.width, sides=lyr.sides)


#: the model whose finite differences give the fit's Jacobian where the chosen model's own solve is
#: dear (a fit takes about 10 Jacobians of one solve per control point): the product layer with the
#: averaged film (16-18 ms a solve) for the span film (60-80 ms) and the 3D layer (0.8 s); on side
#: rollers, where the product layer does not apply, the plane-strain layer. The residual, and so the
#: fitted layer, is always the chosen model's.
JACOBIAN_MODEL = {"product-span": "product", "layer-3d": "product"}


@dataclass(frozen=True)
class ReducedModel:
    """The reduced model of the design's fit: ``choice``, the ehd_reduced.layer_models Choice for
    the scene's layer (model, reason, expected error); ``model``, its name; ``keywords``, its
    ehd_reduced solve keywords (layer_models.solve_keywords; ``layer`` says which solver);
    ``sensitivity``, the model of the fit's Jacobian where it is another (:data:`JACOBIAN_MODEL`)."""

    layer: Any
    choice: Any
    note: str
    keywords: dict
    sensitivity: "ReducedModel | None" = None

    @property
    def model(self) -> str:
        return self.choice.model

    @property
    def winkler(self) -> bool:
        return self.keywords["layer"] == "winkler"

    @property
    def extended_keywords(self) -> dict:
        """The keywords of solve_extended / inverse_b_extended (all but ``layer``)."""
        return {k: v for k, v in self.keywords.items() if k != "layer"}

    def record(self) -> dict:
        """design.json's ``reduced_model`` entries (besides the times and 3D errors): the model,
        the reason and expected error of the choice, its solve keywords, the Jacobian's model."""
        c = self.choice
        return dict(model=c.model, reason=c.reason, expected_error=c.expected_error, holds=c.holds,
                    extrapolated=c.extrapolated, cells=None if c.cells is None else list(c.cells),
                    keywords={k: (list(v) if isinstance(v, tuple) else v) for k, v in self.keywords.items()},
                    jacobian_model=c.model if self.sensitivity is None else self.sensitivity.model, note=self.note)


def reduced_model(nu, ends, width, sides, beta_over_kappa, kappa, gamma, *, source="the scene",
                  model="auto", jacobian="auto") -> ReducedModel:
    """The reduced model of a design's fit for the layer (nu, ends, width W/L or inf, sides or
    None in 2D) of a design Delta_max / x_c = beta_over_kappa thick: the model
    ehd_reduced.layer_models.choose picks (``model="auto"``; a name is taken as given), with the
    finite-width models' width rule (layer_models.check_width). ``jacobian``: the model of the
    fit's Jacobian ("auto": :data:`JACOBIAN_MODEL`; None: the model's own). A layer the rule
    cannot take (nu = 1/2, a channel too narrow for the finite-width film) raises ValueError
    naming ``source`` and the reason: there is no fallback to another model."""
    from ehd_reduced import layer_models as lm
    try:
        layer = lm.Layer(nu=nu, ends=ends, width=width, sides=sides, model=model)
        choice = lm.choose(layer, beta_over_kappa, kappa)
        if choice.model != "winkler":
            lm.check_width(layer.width, gamma)
        keywords = lm.solve_keywords(choice, layer)
    except ValueError as exc:
        raise ValueError(f"{source}: the design's reduced model (ehd_reduced.layer_models, model={model!r}) "
                         f"cannot take this layer: {exc}") from None
    expected = "not estimated" if choice.expected_error is None else f"{100 * choice.expected_error:.2g} %"
    note = (f"{choice.model} (ehd_reduced.layer_models, model={model!r}; expected error {expected}): "
            f"{choice.reason}")
    jm = JACOBIAN_MODEL.get(choice.model) if jacobian == "auto" else jacobian
    if jm is not None and layer.layer_class not in lm.MODELS[jm].applies:
        jm = "plane-strain" if layer.layer_class in lm.MODELS["plane-strain"].applies else None
    sens = None
    if jm is not None and jm != choice.model:
        jc = lm.choose(lm.Layer(nu=nu, ends=ends, width=width, sides=sides, model=jm), beta_over_kappa, kappa)
        sens = ReducedModel(layer=layer, choice=jc, note=f"the fit's Jacobian: {jm}",
                            keywords=lm.solve_keywords(jc, layer))
        note += f"; the fit's Jacobian by finite differences of the {jm} model, its residual the {choice.model}'s"
    return ReducedModel(layer=layer, choice=choice, note=note, keywords=keywords, sensitivity=sens)


def _infeasible(exc, target_text, scene_file) -> ValueError:
    """An infeasible target named as the user gave it (``--target`` or the scene's key), with
    the reason and the miss, without the library's ``accept=`` advice (no option here)."""
    src = f"--target {target_text!r}" if target_text is not None else f"{scene_file}: [case] target"
    miss = "" if exc.miss is None else f"; the nearest layer misses it by {exc.miss:.3g} at x = {exc.x:.4g}"
    why = exc.reason or str(exc)
    return ValueError(f"{src}: no layer gives this gap under the flow: {why}{miss}")


#: the loop's mesh level of a device file's design (confirmed on the next finer level)
DEVICE_LEVEL = "medium"


def device_tables(device_path) -> dict:
    """The scene of a device file's design, from the device's own proportions: [case] device (its
    absolute path: the iterations' scenes sit elsewhere), the 2D slit or the 3D half channel
    (symmetry), the mesh of ehd_reduced.device_design.device_mesh (the coarse counts, each level
    doubling them; the side-wall cell from H; the x grading and the end boundary layers as the
    paper's scenes), the scene's level :data:`DEVICE_LEVEL`."""
    from ehd_reduced import device as dv
    from ehd_reduced.device_design import device_mesh
    path = Path(device_path).resolve()
    dev = dv.load(path)
    geometry = dict(dimension=2) if dev.slit else dict(dimension=3, symmetry=True)
    return dict(case=dict(device=str(path)), geometry=geometry, mesh=dict(level=DEVICE_LEVEL, **device_mesh(dev)))


def device_tolerance(scene) -> float:
    """A device design's default tolerance: 0.5 % of the max target where W >= L (and the slit),
    where the 3D reference's levels hold it, else 1 % (the appendix's W = L/10 scenes)."""
    return 0.005 if scene.dimension == 2 or scene.geometry.width >= 1.0 else 0.01


def _check_options(scene_path, target, level, tolerance, max_iterations, fluid_model, width_mm, ranks,
                   memory_limit_gb, layer_sides=None) -> Plan:
    import geo
    from geo import resources
    from geo.scene import FLUID_MODELS, LAYER_SIDES, LEVELS, from_dict
    from ehd_reduced.errors import InfeasibleTargetError

    if tolerance is not None and not (isinstance(tolerance, (int, float)) and math.isfinite(tolerance)
                                      and 1e-5 <= tolerance <= 0.5):
        raise ValueError(f"--tolerance must lie in [1e-05, 0.5] (max |gap - target| / max target); got {tolerance!r}")
    if not (isinstance(max_iterations, int) and 1 <= max_iterations <= 50):
        raise ValueError(f"--max-iterations must be an integer in [1, 50]; got {max_iterations!r}")
    if fluid_model is not None and fluid_model not in FLUID_MODELS:
        raise ValueError(f"--fluid-model must be one of {', '.join(FLUID_MODELS)}; got {fluid_model!r}")
    if layer_sides is not None and layer_sides not in LAYER_SIDES:
        raise ValueError(f"--layer-sides must be one of {', '.join(LAYER_SIDES)}; got {layer_sides!r}")
    text = Path(scene_path).read_text(encoding="utf-8")
    device = "channel" in tomllib.loads(text)  # a device file (ehd_reduced.device), not a scene
    if device:
        for opt, val in (("--target", target), ("--layer-sides", layer_sides)):
            if val is not None:
                raise ValueError(f"{opt} is a scene's; {scene_path} is a device file, which gives it ([target], "
                                 "[layer] sides): change it there")
        tables = device_tables(scene_path)
        base = from_dict(tables, str(scene_path))
    else:
        base = geo.load(scene_path)  # the file's own errors first, named by file, section and key
    if layer_sides is not None and base.dimension != 3:
        raise ValueError(f"--layer-sides is the 3D layer's side faces; {scene_path} is a 2D scene (plane strain)")
    if base.layer is not None:
        raise ValueError(f"{scene_path}: [layer] is given: a design starts from the case and its target; use the "
                         f"scene the layer was designed from, or remove [layer]")
    if not device:
        tables = tomllib.loads(text)
    if tolerance is None:
        tolerance = device_tolerance(base) if device else DEFAULT_TOLERANCE
    if target is not None:
        tables.setdefault("case", {})["target"] = target
    if fluid_model is not None:
        tables.setdefault("fluid", {})["model"] = fluid_model
    if layer_sides is not None:  # a system's data, fixed through the loop: written into every scene file
        tables.setdefault("boundary", {})["layer_sides"] = layer_sides
    scene = from_dict(tables, str(scene_path))
    try:
        scene.design()  # the target's reduced design (cached): an infeasible target is named here
    except InfeasibleTargetError as exc:
        raise _infeasible(exc, target, scene_path) from None
    if scene.target() is None and device:
        raise ValueError(f"{scene_path}: the device has no [target]: a design needs the channel height it is to give")
    if scene.target() is None:
        raise ValueError(f"{scene_path}: [case] target: case {scene.case.name!r} is a forward case without a target "
                         f"gap; give one with --target FORMULA")
    level_note = None
    if level is None and device:  # the level from the requested accuracy (the tolerance)
        level, level_note = device_level(scene.dimension, tolerance)
    level = level or scene.mesh.level
    if level not in LEVELS:
        raise ValueError(f"--level must be one of {', '.join(LEVELS)}; got {level!r}")
    if level == LEVELS[-1]:
        raise ValueError(f"--level {level} has no finer level to confirm the design on; the loop's level must be one "
                         f"of {', '.join(LEVELS[:-1])}")
    confirm = LEVELS[LEVELS.index(level) + 1]
    resources.check(scene, confirm, ranks=ranks, what="solve", limit_gb=memory_limit_gb)
    if scene.dimension == 3:
        full = 2e3 * scene.W
        if width_mm is not None and abs(width_mm - full) > 1e-9 * full:
            raise ValueError(f"--width-mm is the 3D scene's own full width 2W = {full:g} mm; got {width_mm!r}")
        width_mm = full
    elif width_mm is None:
        width_mm = 2e3 * scene.L
    elif not (math.isfinite(width_mm) and width_mm > 0):
        raise ValueError(f"--width-mm (the 2D layer's full width for its CAD files, mm) must be > 0; got {width_mm!r}")
    d = scene.system.dimensionless()
    reduced = reduced_model(scene.nu, scene.boundary.layer_ends,
                            math.inf if scene.dimension == 2 else scene.geometry.width,
                            None if scene.dimension == 2 else (scene.boundary.layer_sides or "free"),
                            scene.beta / scene.kappa, scene.kappa, d.gamma, source=str(scene_path))
    from geo.mesh import x_nodes
    controls = {}
    for lv in (level, confirm):  # the base scene's nodes of each level (a designed layer's mesh grades alike)
        xc = x_nodes(scene, scene.mesh.counts(lv)) / (scene.kappa * 1e3 * scene.L)
        xc[0], xc[-1] = -1.0 / scene.kappa, 1.0 / scene.kappa
        controls[lv] = xc
    return Plan(scene=scene, tables=tables, scene_file=str(scene_path), target=scene.target(),
                target_text=target, loop_level=level, confirm_level=confirm, tolerance=float(tolerance),
                max_iterations=max_iterations, fluid_model=scene.fluid.model, reduced=reduced,
                width_mm=float(width_mm), memory_limit_gb=memory_limit_gb,
                x=np.linspace(-1.0 / scene.kappa, 1.0 / scene.kappa, 1001), controls=controls, level_note=level_note)


# ------------------------------------------------------------------ the reduced model
@dataclass
class Layer:
    """A layer of the loop: thickness Delta / L on the reduced grid, its outlet pressure, and the
    reduced model's gap of it (on the grid) and the correction that made it."""

    thick: np.ndarray
    p0_bar: float
    reduced_gap: np.ndarray
    note: str = ""


def _forward(plan: Plan, thick: np.ndarray, p0_bar: float, reduced: "ReducedModel | None" = None):
    """The reduced model's forward solve of the layer Delta / L = ``thick`` (on the grid) at the
    outlet pressure p0_bar: an ehd_reduced ForwardResult (the plan's model: ehd_reduced.solve for
    Winkler, else solve_extended with the model's keywords)."""
    import ehd_reduced as er
    from ehd_reduced.extended import solve_extended
    sc = plan.scene
    d = sc.system.dimensionless()
    b = float(thick.max())
    kw = dict(gamma=d.gamma, kappa=d.kappa, phi0=d.phi0 / d.beta * b, p0_bar=p0_bar, x=plan.x)
    reduced = plan.reduced if reduced is None else reduced
    if reduced.winkler:
        return er.solve(thick / b, sc.design().b_over_H_at, **kw)
    return solve_extended(thick / b, sc.design().b_over_H_at, beta=b, estimate=False,
                          **reduced.extended_keywords, **kw)


def _start(plan: Plan) -> Layer:
    """The reduced model's layer for the target: the paper's inverse B (smooth; its outlet
    pressure the fit's start), for a finite width divided by the cross-section's midplane
    deflection factor (ehd_reduced.extended's narrow-section start), refined by :func:`_fit`
    (layer and outlet pressure) with the plan's model. The extended inverse's own thickness
    corrections are not used: they make end features finer than the 3D mesh holds. An infeasible
    target raises here, before any 3D solve; so does a model that fails (RuntimeError,
    ValueError: named, no other model tried)."""
    import ehd_reduced as er
    from ehd_reduced.errors import InfeasibleTargetError
    from ehd_reduced.extended import inverse_b_extended
    sc = plan.scene
    d = sc.system.dimensionless()
    common = dict(gamma=d.gamma, kappa=d.kappa, phi0=d.phi0, beta=d.beta, x=plan.x)
    try:
        try:
            if plan.reduced.winkler:
                des = er.inverse_b(plan.target, sc.design().b_over_H_at, **common)
            else:
                des = inverse_b_extended(plan.target, sc.design().b_over_H_at, max_iter=1, accept=("miss",),
                                         **plan.reduced.extended_keywords, **common)
        except InfeasibleTargetError as exc:
            raise _infeasible(exc, plan.target_text, plan.scene_file) from None
        thick = _floored(plan, des.beta * np.asarray(des.xi, dtype=float))
        layer = Layer(thick=thick, p0_bar=float(des.p0_bar), reduced_gap=np.asarray(des.gap, dtype=float))
        return _fit(plan, plan.target_x, layer)
    except (ValueError, RuntimeError) as exc:
        if str(exc).startswith(("--target", plan.scene_file)):
            raise
        raise (ValueError if isinstance(exc, ValueError) else RuntimeError)(
            f"the reduced model {plan.model} failed on the design's start ({type(exc).__name__}): {exc}") from None


def _floored(plan: Plan, thick: np.ndarray) -> np.ndarray:
    """The layer with the mesh's thin-spot floor applied (what the 3D solve meshes) and, for a
    device file, within its manufacturing bounds (min_thickness, max_thickness, max_slope:
    ehd_reduced.device_design.feasible_layer): every layer the loop tries and the design it gives
    are within them."""
    thick = np.maximum(thick, plan.scene.mesh.thin_floor * thick.max())
    dev = plan.scene.case.device
    if dev is not None and (dev.min_thickness is not None or dev.max_thickness is not None
                            or dev.max_slope is not None):
        from ehd_reduced.device_design import feasible_layer
        L = plan.scene.L  # thick is Delta / L on the grid x* / L = x kappa
        thick = feasible_layer(thick, plan.x * plan.scene.kappa, (dev.min_thickness or 0.0) / L,
                               (dev.max_thickness or math.inf) / L, dev.max_slope)
    return thick


#: the fit's smoothness weight and its largest factor (e^4)
SMOOTHING, MAX_LOG_FACTOR = 1e-3, 4.0
#: the fit also moves the outlet pressure (one parameter more: its log factor, at most +-P0_LOG_FACTOR),
#: which is the design's (inverse B's p0 is a design variable, written to scene.toml and design.json's
#: p0_Pa) unless a device file gives it (Plan.outlet_pressure_given: then it is held).
#: A nearly incompressible layer barely deflects at a roller end, whatever its thickness there: the
#: target's gap at the outlet end is met by the outlet pressure, not by a lip (fig3b-table2-wL: with
#: the pressure held, the fine level's corrections stalled at 0.55 % at x = L over 5 solves; with
#: it, one correction went from 0.9 % to 0.21 %)
FIT_P0 = True
P0_LOG_FACTOR = 1.0


def _fit(plan: Plan, target: np.ndarray, base: Layer, level: str | None = None) -> Layer:
    """The layer base x exp(s(x)) and outlet pressure base's x exp(q) (:data:`FIT_P0`; q within
    +-:data:`P0_LOG_FACTOR`), s a PCHIP through values at the x nodes of ``level`` (default
    the loop's; the level whose 3D defect is being corrected: the correction has the resolution
    of the mesh that judges it: a finer feature that mesh could not hold, the reduced model
    would trust; and on the confirmation level it can hold the finer level's features, such as
    the lip at a roller end of a nearly incompressible layer), whose reduced-model gap
    is nearest ``target`` (samples on the grid) in least squares (scipy.optimize.least_squares,
    trust-region reflective, finite-difference Jacobian, of plan.reduced.sensitivity where the
    chosen model is dear to solve; a small penalty on the second differences of s keeps the
    correction smooth). The reduced model's own miss of ``target`` is in ``note`` (the 3D loop
    judges the layer)."""
    from scipy.interpolate import PchipInterpolator
    from scipy.optimize import least_squares

    from ehd_reduced.errors import ChannelClosedError, ConvergenceError
    x = plan.x
    xc = plan.controls[level or plan.loop_level]
    scale = float(np.abs(target).max())
    cache = {}

    n = xc.size
    fit_p0 = FIT_P0 and base.p0_bar > 0 and not plan.outlet_pressure_given  # the outlet pressure's log factor is the last parameter

    def layer(c):
        return _floored(plan, base.thick * np.exp(PchipInterpolator(xc, c[:n])(x)))

    def p0(c):
        return base.p0_bar * math.exp(c[n]) if fit_p0 else base.p0_bar

    smooth = SMOOTHING * np.diff(np.eye(n), 2, axis=0)
    if fit_p0:
        smooth = np.hstack([smooth, np.zeros((n - 2, 1))])

    def gap_residual(c, reduced=None):
        try:
            return (_forward(plan, layer(c), p0(c), reduced).gap - target) / scale
        except (ChannelClosedError, ConvergenceError):  # a trial that closes the channel: far off
            return np.full_like(x, 1.0)

    def residual(c):
        key = c.tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = gap_residual(c)
        r = cache[key]
        return np.concatenate([r, smooth @ c])

    jac = "2-point"
    sens = plan.reduced.sensitivity
    if sens is not None:  # forward differences of the cheaper model, steps as least_squares' own
        def jac(c):
            r = gap_residual(c, sens)
            cols = []
            for j in range(c.size):
                h = 1e-3 * max(1.0, abs(c[j]))
                h = h if c[j] + h <= hi[j] else -h
                cj = c.copy()
                cj[j] += h
                cols.append((gap_residual(cj, sens) - r) / h)
            J = np.stack(cols, axis=1)
            return np.vstack([J, smooth])

    c0 = np.zeros(n + fit_p0)
    hi = np.r_[np.full(n, MAX_LOG_FACTOR), [P0_LOG_FACTOR] * fit_p0]
    r0 = float(np.abs(residual(c0)[: x.size]).max())
    res = least_squares(residual, c0, jac=jac, method="trf", diff_step=1e-3, bounds=(-hi, hi), xtol=1e-8, ftol=1e-8,
                        gtol=1e-8, max_nfev=60)
    c = res.x if float(np.abs(res.fun[: x.size]).max()) < r0 else c0
    thick = layer(c)
    f = _forward(plan, thick, p0(c))
    miss = float(np.abs(f.gap - target).max()) / scale
    i = int(np.argmax(np.abs(f.gap - target)))
    at_nodes = float(np.abs(np.interp(xc, x, f.gap - target)).max()) / scale
    note = (f"reduced-model fit: max |gap - target| = {miss:.2g} x max target at x = {x[i]:.3g}, {at_nodes:.2g} at "
            f"the {level or plan.loop_level} level's nodes (from {r0:.2g}; "
            f"{res.nfev} evaluations, largest factor {math.exp(float(np.abs(c[:n]).max())):.3g}"
            + (f", outlet pressure x {math.exp(c[n]):.4g}" if fit_p0 else "") + ")")
    return Layer(thick=thick, p0_bar=p0(c), reduced_gap=np.asarray(f.gap, dtype=float),
                 note=(base.note + "; " if base.note else "") + note)


# ------------------------------------------------------------------ files
def _profile(plan: Plan, layer: Layer):
    """(x_mm, delta_mm, p0_Pa) of a layer."""
    x_mm = plan.x * plan.scene.kappa * plan.L_mm
    x_mm[0], x_mm[-1] = -plan.L_mm, plan.L_mm
    return x_mm, layer.thick * plan.L_mm, layer.p0_bar * plan.scene.system.pressure_scale


def _scene_text(plan: Plan, p0_Pa: float, level: str, quiet: bool) -> str:
    """The TOML of a scene holding the layer (layer.csv beside it) at ``level``."""
    from geo.scene import dumps
    t = {k: dict(v) if isinstance(v, dict) else v for k, v in plan.tables.items()}
    t["mesh"] = dict(t.get("mesh", {}), level=level)
    t["fluid"] = dict(t.get("fluid", {}), model=plan.fluid_model)
    if quiet:
        t["output"] = dict(t.get("output", {}), fields=False, png=False)
    t["layer"] = dict(profile="layer.csv", p0_Pa=float(p0_Pa))
    header = (f"Written by `python3 -m ehd3d design {plan.scene_file}`: the scene with the designed layer\n"
              f"(layer.csv beside this file: x_mm,delta_mm) and its outlet pressure. The target gap is\n"
              f"[case]'s; `python3 -m ehd3d run` of this file reports gap_difference_target in run.json.")
    return dumps(t, header)


def _write_scene(plan: Plan, where: Path, layer: Layer, level: str, quiet: bool) -> Path:
    from ehd_reduced._io import write_text
    from geo.scene import write_profile
    where.mkdir(parents=True, exist_ok=True)
    x_mm, d_mm, p0 = _profile(plan, layer)
    write_profile(where / "layer.csv", x_mm, d_mm)
    write_text(where / "scene.toml", _scene_text(plan, p0, level, quiet))
    return where / "scene.toml"


def _read_gap(path: Path):
    data = np.genfromtxt(path, delimiter=",", names=True)
    return data["x"], data["gap_3d"]


# ------------------------------------------------------------------ the loop
def design(scene_path, out_dir, *, target=None, level=None, tolerance=None,
           max_iterations=DEFAULT_MAX_ITERATIONS, fluid_model=None, width_mm=None, memory_limit_gb=None,
           layer_sides=None, check=False, comm=None) -> dict:
    """Design a layer (module docstring); returns the design.json dictionary on every rank.
    ``scene_path`` is a scene file or a device file (:func:`device_tables`); ``tolerance`` None
    is :data:`DEFAULT_TOLERANCE` for a scene and :func:`device_tolerance` for a device.
    ``check``: one 3D solve of the reduced model's layer on the loop's level, no correction;
    design.json's ``check`` compares its error with the bound the reduced model states
    (layer_models' expected error plus the map's own reference error), and the design counts
    as converged when the 3D error is within that bound."""
    from mpi4py import MPI

    from geo.parallel import RunError, agreed, on_root, output_dir

    from .run import run as run_scene

    comm = MPI.COMM_WORLD if comm is None else comm
    log = (lambda *a: print(*a, flush=True)) if comm.rank == 0 else (lambda *a: None)
    t_start = time.perf_counter()
    plan = agreed(comm, _check_options, scene_path, target, level, tolerance, max_iterations, fluid_model,
                  width_mm, comm.size, memory_limit_gb, layer_sides, code=2)
    # the output directory first: a second design into the same --out is refused at once, not
    # after the reduced model's fit; a start that fails (an infeasible target, exit 2) leaves
    # the directory as it was (the build directory beside it is removed)
    with output_dir(comm, out_dir, "ehd3d design", code=2) as out:
        log(f"ehd3d design: {Path(plan.scene_file).name}: reduced model {plan.model_note}")
        if plan.level_note:
            log(f"ehd3d design: levels: loop {plan.loop_level}, {plan.level_note}")
        t0 = time.perf_counter()
        layer = on_root(comm, _start, plan, code=2, catch=(ValueError, RuntimeError))
        t_reduced = time.perf_counter() - t0
        T = plan.target_x
        log(f"ehd3d design: reduced fit {t_reduced:.2f} s ({layer.note}); loop at {plan.loop_level}, confirmation "
            f"at {plan.confirm_level}, tolerance {plan.tolerance:g}")
        tmp = Path(out.tmp)
        history, states = [], []
        lvl, omega, error, first = plan.loop_level, 1.0, None, {}
        def errors():
            return ", ".join(f"{h['error']:.3g} ({h['level']})" for h in history)
        while True:
            k = len(history)
            if k >= plan.max_iterations:
                error = (f"the design did not meet the tolerance {plan.tolerance:g} on the {plan.confirm_level} "
                         f"level within {plan.max_iterations} iterations (errors: {errors()})")
                break
            same_layer = [s for s in states if s["level"] == lvl and np.array_equal(s["layer"].thick, layer.thick)
                          and s["layer"].p0_bar == layer.p0_bar]
            if same_layer:
                error = (f"the design stalled after {k} iterations: the reduced model's fit returned a layer already "
                         f"solved on the {lvl} level (error {same_layer[0]['err']:.3g}; errors: {errors()}); the "
                         "target is out of the layer's reach where it misses (see at_x in the history)")
                break
            t_it = time.perf_counter()
            where = tmp / "iterations" / f"{k:02d}-{lvl}"
            scene_k = on_root(comm, _write_scene, plan, where, layer, lvl, True)
            log(f"ehd3d design: iteration {k}: {lvl} level, p0 = {layer.p0_bar * plan.scene.system.pressure_scale:.6g}"
                f" Pa, max Delta = {layer.thick.max() * plan.L_mm:.6g} mm")
            info = run_scene(scene_k, where / "run", level=lvl, comm=comm, memory_limit_gb=plan.memory_limit_gb)
            rss_mb = _release(comm)
            if not info["converged"]:
                error = f"iteration {k}: the {lvl}-level solve failed: {info.get('error')}"
                history.append(dict(iteration=k, level=lvl, error=None, converged=False,
                                    wall_time_s=time.perf_counter() - t_it))
                break
            xs, gs = on_root(comm, _read_gap, where / "run" / "gap_midplane.csv")
            err = float(info["gap_difference_target"]["relative"])  # the run's max |gap - target| / max target
            g_on_x = np.interp(plan.x, xs, gs)
            states.append(dict(layer=layer, g=g_on_x, err=err, level=lvl, x3d=xs, g3d=gs))
            first.setdefault(lvl, states[-1])
            x_mm, d_mm, p0 = _profile(plan, layer)
            history.append(dict(iteration=k, level=lvl, error=err, at_x=info["gap_difference_target"]["at_x"],
                                converged=True, wall_time_s=time.perf_counter() - t_it,
                                solve_time_s=info["wall_time_s"], p0_Pa=p0, max_thickness_mm=float(d_mm.max()),
                                min_thickness_mm=float(d_mm.min()), omega=omega, reduced_note=layer.note,
                                rss_after_mb=rss_mb,
                                run=str(Path("iterations") / where.name / "run")))
            log(f"ehd3d design: iteration {k}: max |gap - target| / max target = {err:.3g} ({lvl})")
            if check:
                bound, level_error = _check_bound(plan, lvl)
                if bound is None or not err <= bound:
                    error = (f"--check: the reduced design misses the target by {err:.3g} x max target in 3D "
                             f"({lvl} level), " + ("and the reduced model states no bound" if bound is None else
                                                   f"more than its model's stated bound {bound:.3g} (expected "
                                                   f"{plan.reduced.choice.expected_error:.3g}, the {lvl} level's own "
                                                   f"error up to {level_error:.3g})")
                             + ": design without --check to correct it against the 3D reference")
                break
            if err <= plan.tolerance:
                if lvl == plan.confirm_level:
                    break
                lvl = plan.confirm_level  # confirm the same layer on the finer level
                continue
            if len(history) >= plan.max_iterations:
                continue
            # the base of the correction: this layer, or the best one of this level when the error grew
            same = [s for s in states if s["level"] == lvl]
            best = min(same, key=lambda s: s["err"])
            if best is not states[-1]:
                omega = max(0.25, 0.5 * omega)
            base = best
            others = [s for s in same if s is not base][-MAPPING_HISTORY:]
            shifted = base["layer"].reduced_gap + _mapped(omega * (T - base["g"]), base, others)
            try:
                layer = on_root(comm, _correct, plan, shifted, base["layer"], lvl, catch=(Exception,))
            except RunError as exc:  # on every rank: the reduced inverse refused the corrected target
                error = f"iteration {k}: the reduced model cannot make the corrected layer: {exc}"
                break
            if lvl == plan.loop_level and err <= LOOP_BAND * plan.tolerance:
                lvl = plan.confirm_level  # near enough: the corrected layer is solved on the confirmation level

        converged = error is None
        final = states[-1] if states else None
        record = dict(converged=converged, error=error, iterations=len(history),
                      final_error=final["err"] if converged else None,
                      tolerance=plan.tolerance, loop_level=plan.loop_level, confirm_level=plan.confirm_level,
                      level_note=plan.level_note,
                      errors_by_level={lv: min((s["err"] for s in states if s["level"] == lv), default=None)
                                       for lv in (plan.loop_level, plan.confirm_level)},
                      reduced_model=dict(plan.reduced.record(), design_time_s=t_reduced,
                                         error_3d={lv: s["err"] for lv, s in first.items()}),
                      history=history, scene_file=plan.scene_file, case=plan.scene.case.name, mode=(
                          "check" if check else "design"),
                      git_commit=_git_commit(), ranks=comm.size,
                      target=plan.target_text or getattr(plan.target, "text", None) or f"the {plan.scene.case.name} "
                      "case's target", fluid_model=plan.fluid_model, system=_system_record(plan.scene))
        if check and states:
            c = plan.reduced.choice
            bound, level_error = _check_bound(plan, states[0]["level"])
            record["check"] = dict(level=states[0]["level"], error_3d=states[0]["err"], expected_error=c.expected_error,
                                   level_error=level_error, bound=bound, within_bound=converged,
                                   note="bound: the model's expected error against the map's references plus the "
                                        "level's own discretisation error (validation/summary.json: the largest "
                                        "max |gap_level - gap_ext| / max gap_ext of the validation's scenes of "
                                        "this dimension)")
        if converged:
            _, d_mm, p0 = _profile(plan, final["layer"])
            record.update(p0_Pa=p0, beta=float(final["layer"].thick.max()), max_thickness_mm=float(d_mm.max()),
                          min_thickness_mm=float(d_mm.min()))
            cad = on_root(comm, _write_final, plan, tmp, final, first.get(plan.loop_level), T)
            record["cad"] = cad
        record["wall_time_s"] = time.perf_counter() - t_start
        on_root(comm, _write_record, tmp / "design.json", record)
        if converged or not out.previous:
            out.commit()
        if converged and check:
            log(f"ehd3d design --check: the reduced design's 3D error {final['err']:.3g} ({final['level']} level) is "
                f"within its model's stated bound {record['check']['bound']:.3g}; wrote {out.target}")
        elif converged:
            log(f"ehd3d design: met {plan.tolerance:g} on the {plan.confirm_level} level (error "
                f"{record['final_error']:.3g}) in {len(history)} iterations, {record['wall_time_s']:.0f} s; wrote "
                f"{out.target}")
        else:
            log(f"ehd3d design: FAILED: {error}")
            log("ehd3d design: " + (f"the previous result in {out.target} is left as it was" if out.previous else
                                    f"the failed design's record is {Path(out.target) / 'design.json'}"))
        return record


@functools.lru_cache(maxsize=2)
def level_errors(dimension: int) -> dict:
    """Per mesh level, the largest max |gap_level - gap_ext| / max gap_ext of the validation's
    scenes of this dimension (ehd_reduced.layer_models.level_errors of validation/summary.json);
    {} without the validation."""
    from ehd_reduced import layer_models as lm
    path = Path(__file__).resolve().parents[1] / "validation" / "summary.json"
    if not path.exists():
        return {}
    errs = lm.level_errors(path).get("slit" if dimension == 2 else "finite", {})
    return {lv: e for lv, (e, _, _) in errs.items()}


#: the confirmation level's discretisation error a device design accepts, as a fraction of its tolerance
LEVEL_SHARE = 0.5


def device_level(dimension: int, tolerance: float):
    """(loop level, why) of a device design: the coarsest confirmation level whose discretisation
    error (:func:`level_errors`) is at most LEVEL_SHARE x the tolerance, the loop one level
    coarser; where none is, the finest (and the why says the tolerance is below what it holds)."""
    from geo.scene import LEVELS
    errs = level_errors(dimension)
    for confirm in LEVELS[1:]:
        if confirm in errs and errs[confirm] <= LEVEL_SHARE * tolerance:
            return LEVELS[LEVELS.index(confirm) - 1], (
                f"confirmed on the {confirm} level, whose error is up to {100 * errs[confirm]:.2g} % in the "
                f"validation's {dimension}D scenes (at most {LEVEL_SHARE:g} x the tolerance {100 * tolerance:g} %)")
    known = [lv for lv in LEVELS[1:] if lv in errs]
    if not known:  # no validation to go by: the device scenes' own level
        return DEVICE_LEVEL, f"confirmed on the level after {DEVICE_LEVEL} (no validation/summary.json to choose by)"
    confirm = known[-1]  # the finest the validation measured (a finer one is beyond its reach and its memory)
    return LEVELS[LEVELS.index(confirm) - 1], (
        f"confirmed on the {confirm} level, the finest the validation measured: its error, up to "
        f"{100 * errs[confirm]:.2g} % in the validation's {dimension}D scenes, is more than {LEVEL_SHARE:g} x the "
        f"tolerance {100 * tolerance:g} %")


def _check_bound(plan: Plan, level: str):
    """(bound, level error) of ``--check`` on ``level``: the reduced model's expected error plus
    the level's own discretisation error, the largest max |gap_level - gap_ext| / max gap_ext
    over the validation's scenes of this dimension (validation/summary.json, Richardson
    extrapolation of three levels); (None, None) where the model states no error or the
    validation is missing."""
    c = plan.reduced.choice
    e = level_errors(plan.scene.dimension).get(level)
    if c.expected_error is None or e is None:
        return None, None
    return c.expected_error + e, e


#: the earlier solves of a level that the manifold mapping uses
MAPPING_HISTORY = 4
#: a loop-level error within LOOP_BAND x the tolerance: the corrected layer is solved on the
#: confirmation level (the levels differ by about the tolerance at a roller end, so a layer
#: polished on the loop level misses there anyway, and solving it on both levels is one solve more)
LOOP_BAND = 10.0


def _mapped(defect: np.ndarray, base: dict, others: list) -> np.ndarray:
    """The change of the reduced model's gap that should give the 3D change ``defect``: the
    inverse of the manifold mapping S between the two models' output changes (Echeverria and
    Hemker 2005), S^-1 d = dR dF^+ d + (I - U U^T) d, where the columns of dF and dR are the 3D
    and reduced gaps of the earlier solves of this level minus the base's, and U spans dF
    (singular values below 1e-3 of the largest dropped). Without earlier solves it is the
    identity: the plain output space mapping (T' = R + T - g)."""
    if not others:
        return defect
    dF = np.stack([o["g"] - base["g"] for o in others], axis=1)
    dR = np.stack([o["layer"].reduced_gap - base["layer"].reduced_gap for o in others], axis=1)
    U, sv, Vt = np.linalg.svd(dF, full_matrices=False)
    keep = sv > 1e-3 * sv[0]
    if not np.any(keep):
        return defect
    U, sv, Vt = U[:, keep], sv[keep], Vt[keep]
    a = U.T @ defect
    return dR @ (Vt.T @ (a / sv)) + defect - U @ a


def _correct(plan: Plan, shifted: np.ndarray, base: Layer, level: str | None = None) -> Layer:
    """The next layer: the reduced model's fit of the shifted target, from the base layer, with
    the control points of ``level`` (the level whose defect is corrected)."""
    return _fit(plan, shifted, Layer(thick=base.thick, p0_bar=base.p0_bar, reduced_gap=base.reduced_gap), level)


def _release(comm) -> float:
    """Free the finished solve's meshes, matrices and factorisations before the next one (an
    earlier solve's PETSc objects that Python collects in parallel wait for a collective
    cleanup: two fine 3D solves in one process otherwise hold twice the memory, and the second
    was killed for it); returns the largest resident memory of the ranks now, in MB."""
    import gc

    from mpi4py import MPI
    from petsc4py import PETSc
    gc.collect()
    PETSc.garbage_cleanup(comm)
    with open("/proc/self/statm") as f:
        rss = int(f.read().split()[1]) * (os.sysconf("SC_PAGE_SIZE") / 2 ** 20)
    return comm.allreduce(rss, op=MPI.MAX)


def _git_commit():
    from ehd_reduced._io import git_commit
    return git_commit()


def _system_record(scene) -> dict:
    s = scene.system
    b = scene.boundary
    return dict(name=scene.case.system, E_Pa=s.E, nu=s.nu, mu_Pa_s=s.mu, rho_kg_m3=s.rho, Q_m2_s=s.Q, L_m=s.L,
                H_m=s.H, W_m=scene.W, dimension=scene.dimension, symmetry=scene.symmetry if scene.dimension == 3 else None,
                layer_ends=b.layer_ends, layer_sides=b.layer_sides, fluid_sides=b.fluid_sides,
                bottom="navier-slip" if scene.has_slip else "no-slip")


def _write_record(path: Path, record: dict):
    from ehd_reduced._io import write_json
    write_json(path, record, indent=1, default=float)


def _write_final(plan: Plan, tmp: Path, final: dict, start: dict | None, T: np.ndarray) -> dict:
    """layer.csv, scene.toml, gap.png, layer.step, layer.stl of the final layer (rank 0)."""
    from ehd_reduced._io import write_text
    from geo import cad
    from geo.scene import write_profile
    x_mm, d_mm, p0 = _profile(plan, final["layer"])
    write_profile(tmp / "layer.csv", x_mm, d_mm)
    write_text(tmp / "scene.toml", _scene_text(plan, p0, plan.confirm_level, False))
    info = cad.export_layer(x_mm, d_mm, plan.width_mm, tmp / "layer.step", tmp / "layer.stl")
    _gap_png(tmp / "gap.png", plan, final, start, T)
    return dict(info, width_mm=plan.width_mm, length_mm=2 * plan.L_mm,
                note="y = 0 is the face that lines the channel, y = Delta(x) the face bonded to the platform (the "
                     "mould's profile); x from -L (inlet) to L (outlet), z across the full width"
                     + ("" if plan.scene.dimension == 3 else "; a 2D design is plane strain: the width is "
                        "--width-mm (default 2L)"))


def _gap_png(path: Path, plan: Plan, final: dict, start: dict | None, T: np.ndarray):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ehd_reduced._io import atomic_path
    dev = plan.scene.case.device
    if dev is None:  # a scene: the paper's variables
        X, G = (lambda x: np.asarray(x)), (lambda g: np.asarray(g))
        xlabel, glabel = "x = x* / (kappa L)", "midplane gap / H"
    else:  # a device file: its units, x from the inlet
        X = lambda x: (np.asarray(x) * plan.scene.kappa + 1.0) * plan.L_mm  # noqa: E731
        G = lambda g: np.asarray(g) * 1e6 * dev.H  # noqa: E731
        xlabel, glabel = "x from the inlet (mm)", "channel height at mid-span (um)"
    fig, (ax, ay) = plt.subplots(2, 1, figsize=(7.0, 6.0), sharex=True, height_ratios=(2, 1))
    ax.plot(X(plan.x), G(T), "k-", lw=2.5, alpha=0.35, label="target")
    if start is not None:
        ax.plot(X(start["x3d"]), G(start["g3d"]), "C1--", label=f"reduced-model design, 3D ({start['level']}): "
                                                               f"{100 * start['err']:.2g} %")
    ax.plot(X(final["x3d"]), G(final["g3d"]), "C0-",
            label=f"final design, 3D ({final['level']}): {100 * final['err']:.2g} %")
    ax.set_ylabel(glabel)
    label = Path(plan.scene_file).stem + ("" if plan.scene.dimension == 2 else
                                          f", layer sides {plan.scene.boundary.layer_sides}")
    ax.set_title(f"{label}: designed layer (max |gap - target| / max target)", fontsize=10)
    ax.legend(fontsize=8)
    ay.plot(X(plan.x), final["layer"].thick * plan.L_mm, "C0-", label="final layer")
    if start is not None:
        ay.plot(X(plan.x), start["layer"].thick * plan.L_mm, "C1--", label="reduced-model layer")
    ay.set_xlabel(xlabel)
    ay.set_ylabel("layer thickness Delta (mm)")
    ay.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as p:
        fig.savefig(p, dpi=110, format="png")
    plt.close(fig)


# ------------------------------------------------------------------ command line
def build_parser() -> argparse.ArgumentParser:
    from geo.scene import FLUID_MODELS, LAYER_SIDES, LEVELS
    ap = cmdline.ArgumentParser(prog="python -m ehd3d design", description=__doc__.split("\n\n")[0])
    ap.add_argument("scene", help="scene TOML file (its case and target; no [layer]) or a device file "
                                  "(ehd_reduced.device: [channel], [layer], [fluid], [target])")
    ap.add_argument("--check", action="store_true",
                    help="one 3D solve of the reduced design on the loop's level, against the error its model "
                         "states (exit 1 beyond it); no correction")
    ap.add_argument("--out", required=True, help="output directory (new, empty, or an earlier output of ehd3d)")
    ap.add_argument("--target", metavar="FORMULA", help="target gap(x), x in [-1/kappa, 1/kappa] (default: the case's)")
    ap.add_argument("--level", choices=LEVELS[:-1], help="the loop's mesh level (default: the scene's; for a device "
                                                        "file from the tolerance: device_level); the design is "
                                                        "confirmed on the next finer one")
    ap.add_argument("--tolerance", type=float,
                    help="max |gap - target| / max target to meet, in [1e-5, 0.5] (default: 0.005 for a scene; "
                         "for a device 0.005 where W >= L or the slit, else 0.01)")
    ap.add_argument("--max-iterations", type=int, default=DEFAULT_MAX_ITERATIONS,
                    help="3D solves at most, both levels together, in [1, 50] (default %(default)s)")
    ap.add_argument("--fluid-model", choices=FLUID_MODELS, help="override the scene's [fluid] model")
    ap.add_argument("--layer-sides", choices=LAYER_SIDES,
                    help="3D: override the scene's [boundary] layer_sides (free, clamped: bonded, rollers), held "
                         "through the loop and written into scene.toml")
    ap.add_argument("--width-mm", type=float, help="2D scenes: the layer's full width in the CAD files (default 2L)")
    ap.add_argument("--memory-limit", type=float, metavar="GB", help="as for ehd3d run")
    return ap


def main(argv=None) -> int:
    from geo.parallel import main as guarded
    args = build_parser().parse_args(argv)

    def go():
        rec = design(args.scene, args.out, target=args.target, level=args.level, tolerance=args.tolerance,
                     max_iterations=args.max_iterations, fluid_model=args.fluid_model, width_mm=args.width_mm,
                     memory_limit_gb=args.memory_limit, layer_sides=args.layer_sides, check=args.check)
        return 0 if rec["converged"] else 1
    return guarded(go, prog="ehd3d design")
