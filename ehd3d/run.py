"""Scene runner: scene file -> geo mesh -> coupled solve -> outputs in DIR.

Outputs (only what the scene asks for):

* ``gap_midplane.csv``: columns ``x`` (the reduced model's x = x*/(kappa L), in
  [-1/kappa, 1/kappa]), ``gap_3d`` (at z = 0 in 3D), ``gap_reduced`` (ehd_reduced
  on the same xi, b and p0_bar: the paper's Winkler layer) and ``gap_extended`` (the
  extended layer of ehd_reduced.extended with the run's nu, layer ends and sides; absent
  at nu = 1/2) and, in 3D with free or clamped layer sides, ``gap_extended_span`` (the same
  with the film across the span, ``film="span"``); run.json ``gap_difference``,
  ``gap_difference_extended`` and ``gap_difference_extended_span`` hold their max and L2
  differences from the reference, ``extended_model`` and ``extended_model_span`` their
  settings and time; ``reduced_auto`` is the model ``ehd_reduced.layer_models`` picks for
  the run's layer (the cheapest the layer map expects within 1 % of the max gap: its
  reason, expected error and ``column``, the CSV column that holds its gap; where it picks the
  3D layer, that column is ``gap_extended_3d``, solved for this record), and
  ``gap_difference_auto`` its actual difference from the reference;
* ``gap_spanwise.csv`` (3D, ``[output] spanwise``): ``z`` (z*/L), ``gap_3d`` at x = 0,
  ``z_deformed`` (where the point is after the deformation, (z* + u_z)/L); gap_midplane.csv
  likewise ends with ``x_deformed`` (the gaps are read at the undeformed positions: at a
  bulged free edge the points move sideways, and a comparison on a grid fixed in space
  must read these);
* ``run.json``: the resolved scene, versions, git commit, ranks, dofs, cells,
  coupling history, time per phase, wall time, peak memory, converged;
* ``fields/fluid.bp``, ``fields/solid.bp`` (``[output] fields``): VTX files of
  velocity, pressure and the layer's displacement on the deformed configuration;
* ``gap.png`` and ``layer.png`` (``[output] png``).

The inputs (scene, level, options, memory estimate, the reduced design) and
the output directory are checked on every rank before anything is built: a
bad one is an error naming the file, key or option (exit 2), and nothing is
written. The outputs are built in a hidden directory beside DIR and swapped
in whole (``ehd_reduced._io.OutputDir``, on rank 0, through
:func:`geo.parallel.output_dir`): DIR is always either the previous
complete result or the new one, never a mixture; a directory that this
project did not make is never replaced; a second run into the same DIR
while one is running is refused. A run that fails to converge exits 1 and
leaves a previous result as it was (or, if DIR held none, only its
``run.json`` with ``"converged": false`` and the reason).
"""
from __future__ import annotations

import json
import math
import os
import resource
import sys
import time
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from ehd_reduced._io import atomic_path, git_commit, save_figure, write_json, write_text
from geo.scene import LAYER_SOLVERS  # the one list of the layer solvers

from . import units


def _versions():
    import dolfinx
    import ehd_reduced
    from petsc4py import PETSc
    v = dict(dolfinx=dolfinx.__version__, petsc=".".join(map(str, PETSc.Sys.getVersion())),
             ehd=ehd_reduced.__version__, python=sys.version.split()[0])
    try:
        import gmsh
        v["gmsh"] = gmsh.__version__
    except Exception:
        v["gmsh"] = None
    return v


def _csv(path: Path, header, cols):
    lines = [",".join(header)] + [",".join(f"{v:.12g}" for v in row) for row in zip(*cols)]
    write_text(path, "\n".join(lines) + "\n")


@dataclass(frozen=True)
class RunConfig:
    """One run's settings: the scene with the command-line overrides, resolved once (in
    :func:`prepare`, before anything is built) and frozen. The ehd3d physics
    (:meth:`physics`) and the reduced model on the same layer, slip, material and flow
    (:meth:`reduced_inputs`, :meth:`reduced`) are both derived from it; run.json records it
    (``config``, :meth:`to_dict`). Units: SI, except where a name says otherwise."""

    scene: Any = field(repr=False, compare=False)  # the geo Scene, [output]/[mesh]/[fluid]/[solver] overrides applied
    design: Any = field(repr=False, compare=False)  # the scene's inverse-B design (ehd_reduced)
    scene_file: str
    level: str
    dimension: int
    symmetric: bool  # a half domain z >= 0 (3D)
    L: float  # half length (m)
    H: float  # channel height (m)
    W: float | None  # half width (m), 3D
    E: float
    nu: float  # the layer's (the scene's, or --nu)
    mu: float
    rho: float
    p0_Pa: float  # outlet pressure, held when the flow changes
    Q: float  # flow rate per unit width (m^2/s): the design's times flow_factor
    flow_factor: float | None
    bottom: str  # "navier-slip" | "no-slip"
    layer_ends: str
    layer_sides: str | None  # 3D
    fluid_model: str
    inertia: bool
    formulation: str
    layer_solver: str  # "ldlt" | "direct" | "iterative": the scene's or --layer-solver, "auto" resolved
    layer_solver_setting: str  # as asked ("auto", "ldlt", "direct", "iterative")
    layer_rtol: float
    coupling: str
    tolerance: float
    max_iterations: int
    flow_steps: int
    thin_floor: float
    fields: bool
    png: bool
    spanwise: bool
    memory_limit_gb: float | None
    memory_estimate_mb: float
    overrides: tuple  # (option, value) pairs, as given (validated)
    # the reduced model's inputs on the same layer (xi and b of the design)
    gamma: float
    kappa: float
    beta: float
    phi0: float  # the design's phi0 rescaled by nu and the flow factor (the layer's compliance, the flow)
    p0_bar: float  # the design's p0_bar over the flow factor (p0* held)
    pressure_scale_Pa: float

    @classmethod
    def resolve(cls, scene, design, *, scene_file, level, overrides, layer_solver, memory_limit_gb=None,
                memory_estimate_mb=float("nan")):
        """The configuration of ``scene`` (overrides already applied by apply_overrides to its
        sections) with the physical overrides ``overrides`` (nu, flow_factor, layer_ends,
        layer_sides) and the resolved ``layer_solver``."""
        ov = dict(overrides or {})
        nu = scene.nu if ov.get("nu") is None else float(ov["nu"])
        ff = None if ov.get("flow_factor") is None else float(ov["flow_factor"])
        phi0, p0_bar, pscale = _reduced_scales(scene, design, ov.get("nu"), ff)
        b, sv = scene.boundary, scene.solver
        return cls(scene=scene, design=design, scene_file=str(scene_file), level=level, dimension=scene.dimension,
                   symmetric=bool(scene.symmetry) if scene.dimension == 3 else False, L=scene.L, H=scene.H,
                   W=scene.W, E=scene.E, nu=nu, mu=scene.mu, rho=scene.rho, p0_Pa=scene.p0,
                   Q=scene.Q * (1.0 if ff is None else ff), flow_factor=ff,
                   bottom="navier-slip" if scene.has_slip else "no-slip",
                   layer_ends=ov.get("layer_ends") or b.layer_ends,
                   layer_sides=(ov.get("layer_sides") or b.layer_sides or "free") if scene.dimension == 3 else None,
                   fluid_model=scene.fluid.model, inertia=scene.fluid.inertia, formulation="mixed",
                   layer_solver=layer_solver, layer_solver_setting=sv.layer_solver, layer_rtol=sv.layer_rtol,
                   coupling=sv.coupling, tolerance=sv.tolerance, max_iterations=sv.max_iterations,
                   flow_steps=sv.flow_steps, thin_floor=scene.mesh.thin_floor, fields=scene.output.fields,
                   png=scene.output.png, spanwise=bool(scene.output.spanwise) if scene.dimension == 3 else False,
                   memory_limit_gb=memory_limit_gb, memory_estimate_mb=memory_estimate_mb,
                   overrides=tuple(ov.items()), gamma=design.gamma, kappa=design.kappa, beta=scene.beta,
                   phi0=phi0, p0_bar=p0_bar, pressure_scale_Pa=pscale)

    def physics(self):
        """ehd3d.problem.Physics (mm, Pa, s): a new one each call (the continuation changes
        its flux)."""
        from .problem import Physics
        scene = self.scene
        H = units.length(scene.H)
        L = units.length(scene.L)
        W = None if scene.W is None else units.length(scene.W)
        if scene.dimension == 2:
            flux = units.flow_per_width(scene.Q)
        else:
            span = W if scene.symmetry else 2 * W
            flux = units.flow_per_width(scene.Q) * span
        if self.flow_factor is not None:
            flux *= self.flow_factor
        slip = None
        if scene.has_slip:
            slip = lambda x_mm: scene.b_over_H(np.asarray(x_mm) * units.MM) * H
        return Physics(L=L, H=H, mu=self.mu, rho=self.rho, E=self.E, nu=self.nu, p0=self.p0_Pa, flux=flux, W=W,
                       symmetric=self.symmetric, slip=slip, inertia=self.inertia, fluid_model=self.fluid_model,
                       layer_ends=self.layer_ends, layer_sides=self.layer_sides or "free",
                       formulation=self.formulation, layer_solver=self.layer_solver, layer_rtol=self.layer_rtol)

    @property
    def reduced_changed(self) -> bool:
        """Whether the run's material or flow differ from the design's (then the reduced model
        is solved again on the design's layer)."""
        return dict(self.overrides).get("nu") is not None or self.flow_factor is not None

    def reduced_inputs(self) -> dict:
        """Keyword arguments of ``ehd_reduced.solve`` for the run's reduced model: the design's
        layer xi and slip b/H, its gamma and kappa, the run's phi0 and p0_bar."""
        d = self.design
        return dict(xi=d.xi_at, b_over_H=d.b_over_H_at, gamma=self.gamma, kappa=self.kappa, phi0=self.phi0,
                    p0_bar=self.p0_bar, x=d.x)

    def reduced(self):
        """(ehd_reduced ForwardResult, pressure scale in Pa) of the run's reduced model: the
        design's own solution when the material and flow are the design's."""
        if not self.reduced_changed:
            return self.design.forward, self.pressure_scale_Pa
        import ehd_reduced as er
        kw = self.reduced_inputs()
        return er.solve(kw.pop("xi"), kw.pop("b_over_H"), **kw), self.pressure_scale_Pa

    def extended(self, film="averaged", layer_3d=None):
        """The extended layer model (ehd_reduced.extended: the layer's plane-strain elasticity with
        its end conditions and, in 3D, its cross-section with the side condition) on the run's
        layer, slip, material, flow, ends and sides: an ExtendedResult; None at nu = 1/2 (the
        extended layer is a displacement form, nu < 1/2). ``film``: the film across the width
        in 3D ("averaged" or "span", :func:`ehd_reduced.extended.solve_extended`); ``layer_3d``:
        the layer as one 3D body (``solve_extended``'s option, 3D runs only)."""
        if self.nu >= 0.5:
            return None
        from ehd_reduced.extended import solve_extended
        kw = self.reduced_inputs()
        width = float("inf") if self.dimension == 2 else self.W / self.L
        return solve_extended(kw.pop("xi"), kw.pop("b_over_H"), beta=self.beta, nu=self.nu, ends=self.layer_ends,
                              width=width, sides=self.layer_sides if self.dimension == 3 else None,
                              estimate=False, film=film, layer_3d=layer_3d if self.dimension == 3 else None, **kw)

    def to_dict(self) -> dict:
        """The JSON-able record (every field but the scene and design objects, which run.json
        holds as ``scene``, ``phi0``, ``p0_bar``)."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("scene", "design")}
        out["overrides"] = dict(self.overrides)
        return out


OVERRIDES = ("fields", "png", "nu", "flow_factor", "thin_floor", "layer_ends", "layer_sides", "fluid_model",
             "layer_solver")
from ehd_reduced.names import FLUID_MODELS  # noqa: E402  (spelled once)


def _finite(name, value, lo, hi, lo_open=False, hi_open=False):
    """float(value) or ValueError naming the override and its range."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number; got {value!r}") from None
    ok = np.isfinite(v) and (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
    if not ok:
        rng = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
        raise ValueError(f"{name} must lie in {rng}; got {value!r}")
    return v


def apply_overrides(scene, overrides):
    """A scene with [output] and [mesh] settings replaced (the scene dataclasses are frozen)."""
    import dataclasses

    from geo.scene import LAYER_ENDS, LAYER_SIDES
    o = dict(overrides or {})
    unknown = set(o) - set(OVERRIDES)
    if unknown:
        raise ValueError(f"unknown override(s) {sorted(unknown)}; allowed: {OVERRIDES}")
    if o.get("nu") is not None:
        # nu = 0.5 is the incompressible layer: the mixed form (ehd3d's) with 1/lambda = 0
        o["nu"] = _finite("--nu", o["nu"], 0.0, 0.5)
    if o.get("flow_factor") is not None:
        o["flow_factor"] = _finite("--flow-factor", o["flow_factor"], 0.0, 1e6, lo_open=True)
    if o.get("thin_floor") is not None:
        o["thin_floor"] = _finite("--thin-floor", o["thin_floor"], 0.0, 1.0, lo_open=True, hi_open=True)
    if o.get("layer_ends") is not None and o["layer_ends"] not in LAYER_ENDS:
        raise ValueError(f"--layer-ends must be one of {', '.join(LAYER_ENDS)}; got {o['layer_ends']!r}")
    if o.get("layer_sides") is not None:
        if scene.dimension == 2:
            raise ValueError(f"--layer-sides applies to 3D scenes only; {scene.source} is 2D")
        if o["layer_sides"] not in LAYER_SIDES:
            raise ValueError(f"--layer-sides must be one of {', '.join(LAYER_SIDES)}; got {o['layer_sides']!r}")
    if o.get("fluid_model") is not None and o["fluid_model"] not in FLUID_MODELS:
        raise ValueError(f"--fluid-model must be one of {', '.join(FLUID_MODELS)}; got {o['fluid_model']!r}")
    if o.get("layer_solver") is not None and o["layer_solver"] not in LAYER_SOLVERS:
        raise ValueError(f"--layer-solver must be one of {', '.join(LAYER_SOLVERS)}; got {o['layer_solver']!r}")
    out = {k: o[k] for k in ("fields", "png") if o.get(k) is not None}
    if out:
        scene = dataclasses.replace(scene, output=dataclasses.replace(scene.output, **out))
    if o.get("thin_floor") is not None:
        scene = dataclasses.replace(scene, mesh=dataclasses.replace(scene.mesh, thin_floor=float(o["thin_floor"])))
    if o.get("fluid_model") is not None:
        scene = dataclasses.replace(scene, fluid=dataclasses.replace(scene.fluid, model=o["fluid_model"]))
    if o.get("layer_solver") is not None:
        scene = dataclasses.replace(scene, solver=dataclasses.replace(scene.solver, layer_solver=o["layer_solver"]))
    return scene, o


def _reduced_scales(scene, design, nu=None, flow_factor=None):
    """The reduced model's (phi0, p0_bar, pressure scale in Pa) on the design's layer and slip,
    with the run's material and flow.

    A different nu changes lambda + 2G and so phi0; a flow rate q Q changes phi0 by q
    and, with p0* held, p0_bar by 1/q. At nu = 1/2, lambda + 2G is infinite and phi0 = 0:
    the reduced model's limit is the rigid channel (ehd_reduced.System refuses nu = 1/2,
    and solve() phi0 = 0, so phi0 is computed here and the rigid channel solved with
    phi0 = 1e-30 gamma: a deflection 30 orders below the gap, zero in double precision).
    With the design's material and flow: the design's own phi0, p0_bar and scale."""
    sysm = scene.system
    if nu is None and flow_factor is None:
        return design.phi0, design.p0_bar, sysm.pressure_scale
    q = 1.0 if flow_factor is None else float(flow_factor)
    nu2 = sysm.nu if nu is None else float(nu)
    sys2 = sysm.with_(Q=sysm.Q * q)  # the pressure scale does not depend on nu

    def confined_modulus(n):  # lambda + 2G = E (1 - nu) / ((1 + nu)(1 - 2 nu)); infinite at 1/2
        return sysm.E * (1 - n) / ((1 + n) * (1 - 2 * n)) if n < 0.5 else float("inf")

    phi0 = design.phi0 * (confined_modulus(sysm.nu) / confined_modulus(nu2)) * q
    p0_bar = design.p0_bar / q
    phi0 = max(phi0, 1e-30 * design.gamma)
    return phi0, p0_bar, sys2.pressure_scale


def prepare(scene_path, level=None, overrides=None, ranks=1, memory_limit_gb=None) -> RunConfig:
    """Everything a run checks before it builds anything: the scene, the level, the
    overrides, the memory estimate and the reduced design. ValueError (naming the
    file, key or option) if any is wrong. Returns the run's :class:`RunConfig`, with the
    layer solver's "auto" resolved here, once, by the same memory limit as the estimate's
    check (``memory_limit_gb``, EHD_MEMORY_LIMIT_GB or 90 % of the machine)."""
    import geo
    from geo import resources
    from geo.scene import LEVELS
    scene, ov = apply_overrides(geo.load(scene_path), overrides)
    level = level or scene.mesh.level
    if level not in LEVELS:
        raise ValueError(f"--level must be one of {', '.join(LEVELS)}; got {level!r}")
    est = resources.check(scene, level, ranks=ranks, what="solve", limit_gb=memory_limit_gb)
    layer_solver = resources.layer_solver_for(scene, level, limit_gb=memory_limit_gb)
    try:
        design = scene.design()
    except ValueError as exc:
        msg = str(exc)
        raise ValueError(msg if msg.startswith(str(scene.source)) else f"{scene.source}: [case]: {msg}") from None
    return RunConfig.resolve(scene, design, scene_file=scene_path, level=level, overrides=ov,
                             layer_solver=layer_solver, memory_limit_gb=memory_limit_gb, memory_estimate_mb=est)


def run(scene_path, out_dir, level=None, comm=None, overrides=None, memory_limit_gb=None):
    """Run one scene; returns the run.json dictionary (on every rank).

    ``overrides`` (for validation sweeps): ``fields``, ``png`` (bool), ``thin_floor``
    (the mesh's thin-spot floor), ``nu`` (the layer's Poisson ratio), ``flow_factor``
    (flow rate over the design's, with the outlet pressure p0* held), ``layer_ends``,
    ``layer_sides``.

    Checked on every rank before anything is built or written (a
    :class:`geo.parallel.RunError` with exit code 2 on every rank): the scene,
    level, overrides, memory estimate, the reduced design and the output
    directory (see :class:`ehd_reduced._io.OutputDir`). The outputs are built in
    a directory beside ``out_dir`` and swapped in whole when the run has
    converged. A run that fails to converge (RunError with code 1 is not raised:
    the returned dict has ``converged`` false) leaves a previous output in
    ``out_dir`` as it was; if there was none, ``out_dir`` receives the failed
    run's ``run.json`` (the record of why), and nothing else."""
    from mpi4py import MPI

    from geo.parallel import agreed, on_root, output_dir

    comm = MPI.COMM_WORLD if comm is None else comm
    rank = comm.rank
    log = (lambda *a: print(*a, flush=True)) if rank == 0 else (lambda *a: None)
    t_start = time.perf_counter()
    times = {}
    t0 = time.perf_counter()
    config = agreed(comm, prepare, scene_path, level, overrides, comm.size, memory_limit_gb, code=2)
    times["reduced_design_s"] = time.perf_counter() - t0
    with output_dir(comm, out_dir, "ehd3d run", code=2) as out:
        tmp, target = out.tmp, out.target
        info = _solve(config, tmp, comm, log, times, t_start)
        converged = info["converged"]
        on_root(comm, write_json, tmp / "run.json", info, indent=1, default=float)
        if converged or not out.previous:
            out.commit()
        if converged:
            log(f"ehd3d: converged in {info['wall_time_s']:.1f} s; wrote {target}")
        elif out.previous:
            log(f"ehd3d: FAILED in {info['wall_time_s']:.1f} s; the previous result in {target} is left as it was")
        else:
            log(f"ehd3d: FAILED in {info['wall_time_s']:.1f} s; the failed run's record is {target / 'run.json'}")
        return info


def _solve(config: RunConfig, out: Path, comm, log, times, t_start):
    """Mesh, set up and solve; write the result files into ``out``; the run.json dict."""
    scene, level, design, est_mb = config.scene, config.level, config.design, config.memory_estimate_mb
    from mpi4py import MPI

    import geo
    from .fsi import coupled_problem
    from .problem import CouplingError
    t0 = time.perf_counter()
    geom = geo.build(scene, level=level, comm=comm)
    times["mesh_s"] = time.perf_counter() - t0
    if abs(geom.length_scale - units.MM) > 1e-15:
        raise RuntimeError(f"ehd3d works in mm; the mesh's unit is {geom.unit!r}")
    phys = config.physics()
    log(f"ehd3d: {Path(config.scene_file).name} level {level}: {scene.dimension}D, ranks {comm.size}, "
        f"p0 = {phys.p0:.6g} Pa, flux = {phys.flux:.6g} mm^{scene.dimension}/s, "
        f"fluid {phys.fluid_model}, layer solver {phys.layer_solver}, memory estimate {est_mb / 1024:.2g} GB")
    t0 = time.perf_counter()
    pb = coupled_problem(geom.mesh, geom.cell_tags, phys, facet_tags=geom.facet_tags, fluid_id=geo.tags.FLUID,
                    solid_id=geo.tags.SOLID, log=log).setup()
    times["setup_s"] = time.perf_counter() - t0
    log(f"ehd3d: dofs fluid {pb.fluid.dofs}, solid {pb.solid.dofs}; interface points {pb.x_if.shape[0]}")
    _check_space(out, _output_bytes(pb, scene), comm)  # before the solve: the outputs must fit on the disk
    # start from the reduced model (same xi, b, p0_bar)
    t0 = time.perf_counter()
    red, pscale = config.reduced()
    times["reduced_solve_s"] = red.wall_time_s
    kL = scene.kappa * phys.L
    xr = pb.x_if[:, 0] / kL
    g_red_if = red.gap_at(np.clip(xr, red.x[0], red.x[-1]))
    d0 = np.zeros_like(pb.x_if)
    d0[:, 1] = (g_red_if - 1.0) * phys.H
    p_in0 = float(red.p[0]) * pscale
    sv = scene.solver
    result, error = None, None
    try:
        result = pb.solve_continued(d0, p_in0, flow_steps=sv.flow_steps, tolerance=sv.tolerance,
                                    max_iterations=sv.max_iterations, coupling=sv.coupling)
        history = result.history
    except (CouplingError, RuntimeError) as exc:  # both raised on every rank (global norms)
        error = str(exc)
        history = getattr(exc, "history", [])
        log(f"ehd3d: FAILED: {error}")
    times["coupling_s"] = time.perf_counter() - t0
    times.update({f"phase_{k}": v for k, v in pb.times.items()})
    strain = _layer_strain(pb, comm)
    if strain.get("beyond_linear"):
        msg = (f"the layer's largest strain is {100 * strain['interior_max']:.3g} % (> {100 * STRAIN_LIMIT:g} %): beyond "
               f"linear elasticity's validity, so the linear model is not the physics here")
        if error is not None:  # a converged run keeps converged; the warning is in layer_strain
            error = f"{error}; {msg}"
        strain["message"] = msg
        log(f"ehd3d: WARNING: {msg}")
    info = dict(scene=scene.to_dict(), scene_file=config.scene_file, level=level, versions=_versions(),
                git_commit=git_commit(), ranks=comm.size,
                dofs=dict(fluid=pb.fluid.dofs, solid=pb.solid.dofs),
                cells=geom.info.get("cells"), unit="mm (solver), SI in this file unless stated",
                p0_Pa=phys.p0, flux=phys.flux, beta=scene.beta, phi0=design.phi0, p0_bar=design.p0_bar,
                boundary=dict(layer_ends=phys.layer_ends, bottom="navier-slip" if phys.slip else "no-slip",
                              **(dict(layer_sides=phys.layer_sides, fluid_sides="no-slip")
                                 if scene.dimension == 3 else {})),
                coupling=dict(method=sv.coupling, tolerance=sv.tolerance, iterations=len(history),
                              flow_steps_setting=sv.flow_steps,
                              flow_steps=None if result is None else result.times.get("flow_steps"),
                              attempts=None if result is None else result.times.get("flow_attempts"),
                              history=history),
                layer_strain=strain, thin_spots=geom.info.get("clamped"),
                fluid_model=phys.fluid_model, layer_solver=phys.layer_solver,
                left_out_terms=(pb.fluid.stats or {}).get("estimates"),
                layer_stats=getattr(pb.solid, "stats", None),
                fluid_stats=pb.fluid.stats, overrides=dict(config.overrides), material=dict(E=phys.E, nu=phys.nu),
                memory_estimate_mb=est_mb, config=config.to_dict(), converged=error is None, error=error)
    if result is not None:
        info["p_in_Pa"] = result.p_in
        info["pressure_drop_Pa"] = result.p_in - phys.p0
        info["pressure_drop_reduced_Pa"] = float(red.pressure_drop) * pscale
        t0 = time.perf_counter()
        _write_outputs(scene, pb, result, red, out, info, comm, _extended(config, info))
        times["output_s"] = time.perf_counter() - t0
    pb.destroy()  # collective; frees the factorisations before a next run in this process (ehd3d design)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    info["peak_rss_mb"] = dict(max_rank=comm.allreduce(rss, op=MPI.MAX), sum=comm.allreduce(rss, op=MPI.SUM))
    info["times_s"] = times
    info["wall_time_s"] = time.perf_counter() - t_start
    return info


STRAIN_LIMIT = 0.1  # beyond ~10 % strain linear elasticity (small strain, Hooke) is not the physics


def _layer_strain(pb, comm):
    """The largest principal strain magnitude of the layer's last displacement (at the Q2
    nodes of each cell: a DG2 interpolant of eps(u)), where it sits, and whether it is beyond
    linear elasticity's validity (> STRAIN_LIMIT). For a failed run: the last iterate's."""
    import ufl
    from dolfinx import fem
    from mpi4py import MPI
    try:
        u = pb.solid.displacement
        msh = pb.smesh
        g = msh.geometry.dim
        T = fem.functionspace(msh, ("DG", 2, (g, g)))
        e = fem.Function(T)
        e.interpolate(fem.Expression(ufl.sym(ufl.grad(u)), T.element.interpolation_points()))
        E = e.x.array.reshape(-1, g, g)
        lam = np.abs(np.linalg.eigvalsh(E)).max(axis=1) if E.shape[0] else np.zeros(0)
        xs = T.tabulate_dof_coordinates()[:, :g]
        ph = pb.phys
        inner = np.abs(xs[:, 0]) < 0.98 * ph.L  # away from the layer's ends (and, in 3D, its sides)
        if g == 3:
            inner &= (np.abs(xs[:, 2]) < 0.98 * ph.W)

        def top(mask):
            loc = float(lam[mask].max()) if mask.any() else -1.0
            where = xs[mask][int(np.argmax(lam[mask]))].tolist() if mask.any() else None
            m = comm.allreduce(loc, op=MPI.MAX)
            owner = comm.allreduce(comm.rank if loc == m else comm.size, op=MPI.MIN)
            return m, comm.bcast(where, root=owner)

        m, where = top(np.ones(lam.size, dtype=bool))
        mi, where_i = top(inner)
        return dict(max=m, at_mm=where, interior_max=mi, interior_at_mm=where_i,
                    beyond_linear=bool(mi > STRAIN_LIMIT),
                    note="largest |principal strain| of the layer (max: anywhere, with the corners where the "
                    "ends and sides meet the clamped platform, singular and mesh-dependent; interior_max: "
                    "|x| < 0.98 L and |z| < 0.98 W); above {STRAIN_LIMIT:g} (interior) linear elasticity "
                    "(small strain) is not the physics: the answer is then the linear model's, not the layer's")
    except Exception as exc:  # a diagnostic: never the reason a run fails
        return dict(max=None, error=f"{type(exc).__name__}: {exc}")


def _extended(config, info):
    """The extended layer model's solutions for the run, (averaged film, span film), each None
    where it does not apply or failed (its reason in info): a comparison, never the reason a
    run fails. The span film only in 3D with free or clamped layer sides."""
    out = []
    for film, key in (("averaged", "extended_model"), ("span", "extended_model_span")):
        if film == "span" and (config.dimension != 3 or config.layer_sides in (None, "rollers")):
            out.append(None)
            continue
        try:
            ext = config.extended(film=film)
        except Exception as exc:
            info[key] = dict(error=f"{type(exc).__name__}: {exc}")
            out.append(None)
            continue
        info[key] = dict(error="nu = 1/2: the extended layer needs nu < 1/2") if ext is None else \
            dict(ext.layer_model, solve_time_s=ext.wall_time_s)
        out.append(ext)
    out.append(_auto(config, info))
    return tuple(out)


def _auto(config, info):
    """Record in info["reduced_auto"] the model ehd_reduced.layer_models picks for the run's layer
    (and its CSV column); return its solution if no other column holds it (the 3D layer), else
    None. A layer the rule cannot take (nu = 1/2) is recorded with the reason."""
    from ehd_reduced import layer_models as lm
    try:
        width = math.inf if config.dimension == 2 else config.W / config.L
        layer = lm.Layer(nu=config.nu, ends=config.layer_ends, width=width,
                         sides=None if config.dimension == 2 else config.layer_sides)
        choice = lm.choose(layer, config.beta / config.kappa, config.kappa)
    except ValueError as exc:
        info["reduced_auto"] = dict(error=str(exc))
        return None
    info["reduced_auto"] = dict(choice.record(), column=lm.MODELS[choice.model].gap_column)
    if choice.model != "layer-3d":
        return None
    try:
        ext = config.extended(film="span", layer_3d=tuple(choice.cells))
    except Exception as exc:  # a comparison, never the reason a run fails
        info["reduced_auto"]["error"] = f"{type(exc).__name__}: {exc}"
        return None
    info["reduced_auto"]["solve_time_s"] = ext.wall_time_s
    return ext


def _write_outputs(scene, pb, result, red, out: Path, info, comm, exts=(None, None, None)):
    from geo.parallel import agreed, on_root
    ext, ext_span, ext_3d = exts
    H = pb.phys.H
    kL = scene.kappa * pb.phys.L
    x_if, d_if = result.x_if, result.d_if
    gap = 1.0 + d_if[:, 1] / H
    if pb.tdim == 3:
        zmin = np.abs(x_if[:, 2]).min()
        mid = np.abs(np.abs(x_if[:, 2]) - zmin) < 1e-9
        if not scene.symmetry and zmin > 1e-9:
            raise RuntimeError("full-width mesh has no interface nodes at z = 0; use an even nz")
    else:
        mid = np.ones(x_if.shape[0], dtype=bool)
    xm = x_if[mid, 0] / kL
    order = np.argsort(xm)
    xm, gm = xm[order], gap[mid][order]
    cols, vals = ["x", "gap_3d"], [xm, gm]

    def model(res, name, record):  # a reduced model's gap on the run's x: its CSV column, its differences
        if res is None:
            return None
        g = res.gap_at(np.clip(xm, res.x[0], res.x[-1]))
        info[record] = dict(max=float(np.abs(gm - g).max()),
                            l2=float(np.sqrt(np.trapezoid((gm - g) ** 2, xm) / (xm[-1] - xm[0]))))
        cols.append(name)
        vals.append(g)
        return g
    gr = model(red, "gap_reduced", "gap_difference")
    info["gap_max_3d"] = float(gm.max())
    ge = model(ext, "gap_extended", "gap_difference_extended")
    gs = model(ext_span, "gap_extended_span", "gap_difference_extended_span")
    g3 = model(ext_3d, "gap_extended_3d", "gap_difference_extended_3d")
    auto = info.get("reduced_auto") or {}
    if auto.get("column") in cols:  # the auto pick's actual difference from this reference
        g = vals[cols.index(auto["column"])]
        info["gap_difference_auto"] = dict(max=float(np.abs(gm - g).max()),
                                           relative=float(np.abs(gm - g).max() / np.abs(gm).max()))
    target = scene.target() if scene.layer is not None else None
    if target is not None:  # a given layer (ehd3d design's scene.toml): how far from the target it is
        gt = np.asarray(target(xm), dtype=float) * np.ones_like(xm)
        info["gap_difference_target"] = dict(
            max=float(np.abs(gm - gt).max()), relative=float(np.abs(gm - gt).max() / np.abs(gt).max()),
            at_x=float(xm[np.argmax(np.abs(gm - gt))]))
        cols.append("gap_target")
        vals.append(gt)
    # where the interface points are after the deformation (the gaps above are read at their
    # undeformed positions): comparisons on a grid fixed in space read these
    cols.append("x_deformed")
    vals.append(((x_if[mid, 0] + d_if[mid, 0]) / kL)[order])
    on_root(comm, _csv, out / "gap_midplane.csv", cols, vals)
    if pb.tdim == 3 and scene.output.spanwise:
        xs0 = x_if[np.argmin(np.abs(x_if[:, 0])), 0]
        col = np.abs(x_if[:, 0] - xs0) < 1e-9
        zs = x_if[col, 2] / pb.phys.L
        o = np.argsort(zs)
        zd = (x_if[col, 2] + d_if[col, 2]) / pb.phys.L
        on_root(comm, _csv, out / "gap_spanwise.csv", ["z", "gap_3d", "z_deformed"], [zs[o], gap[col][o], zd[o]])
        info["spanwise_at_x_mm"] = float(xs0)
    if scene.output.fields:
        _write_fields(pb, out, comm)
    if scene.output.png:
        on_root(comm, _writing, out / "gap.png", _gap_png, out / "gap.png", xm, gm, gr, scene, info, ge,
                None if target is None else gt, gs, g3)
        agreed(comm, _writing, out / "layer.png", _layer_png, pb, out / "layer.png", comm)  # gathers; rank 0 draws


def _writing(path, fn, *args):
    """``fn(*args)``, an OSError from it naming ``path`` if it names no file (PIL's, VTK's)."""
    try:
        return fn(*args)
    except OSError as exc:
        if not exc.filename:
            exc.filename = str(path)
        raise


#: bytes per unknown of the VTX field files (measured 7.2 on fig3b-table1-wL coarse, lubrication film
#: and layer; twice that for margin) and the pictures, CSVs and run.json together (about 0.2 MB)
FIELD_BYTES_PER_DOF, OTHER_OUTPUT_BYTES = 16, 2 * 2**20


def _output_bytes(pb, scene) -> int:
    """The size of a run's outputs, estimated from its unknowns (an upper bound)."""
    fields = FIELD_BYTES_PER_DOF * (pb.fluid.dofs + pb.solid.dofs) if scene.output.fields else 0
    return int(fields + OTHER_OUTPUT_BYTES)


def _check_space(out: Path, need: int, comm):
    """RunError (exit 1, on every rank) if the file system of the build directory ``out`` has less
    free space than ``need`` bytes: a full disk inside ADIOS2's writer ends the process in C++
    (std::terminate, exit 134) with no message, so it is checked before the solve."""
    from geo.parallel import on_root

    def free():
        st = os.statvfs(out)
        return st.f_bavail * st.f_frsize
    have = on_root(comm, free)
    if have < need:
        from geo.parallel import RunError
        from ehd_reduced._io import build_target
        target = build_target(out) or out
        raise RunError(f"{target}: not enough free space for this run's outputs: about {need / 2**20:.3g} MB needed, "
                       f"{have / 2**20:.3g} MB free on its file system; free some space, choose another --out, or "
                       f"leave the field files out (--no-fields); nothing was written, {target} is as it was", code=1)


def _write_fields(pb, out: Path, comm):
    from geo.parallel import on_root
    fields = out / "fields"
    on_root(comm, fields.mkdir)
    gdim = pb.gdim
    fl = pb.fluid
    if pb.phys.fluid_model == "lubrication":
        fl.write_fields(fields / "fluid.bp")  # the film: pressure and gap on the interface plane
    else:
        _write_flow(fl, fields / "fluid.bp", gdim, comm)
    _write_layer(pb, fields / "solid.bp", gdim, comm)


def _write_flow(fl, path: Path, gdim, comm):
    """VTX file of the velocity and pressure on the deformed fluid mesh."""
    from dolfinx import fem
    from dolfinx.io import VTXWriter
    V1 = fem.functionspace(fl.msh, ("Lagrange", 1, (gdim,)))
    Q1 = fem.functionspace(fl.msh, ("Lagrange", 1))
    u = fem.Function(V1, name="velocity_mm_per_s")
    p = fem.Function(Q1, name="pressure_Pa")
    u.interpolate(fl.w.sub(0))
    p.interpolate(fl.w.sub(1))
    with VTXWriter(comm, str(path), [u, p], engine="BP4") as w:
        w.write(0.0)


def _write_layer(pb, path: Path, gdim, comm):
    """VTX file of the layer's displacement on its deformed configuration."""
    from dolfinx import fem
    from dolfinx.io import VTXWriter
    S1 = pb.S1
    d = fem.Function(S1, name="displacement_mm")
    d.interpolate(pb.solid.displacement)
    # the layer on its deformed configuration: move a copy of its geometry
    X = pb.smesh.geometry.x
    X0 = X.copy()
    dv = fem.Function(fem.functionspace(pb.smesh, ("Lagrange", 1, (gdim,))))
    dv.interpolate(d)
    X[:, :gdim] += _nodal(pb.smesh, dv)
    with VTXWriter(comm, str(path), [d], engine="BP4") as w:
        w.write(0.0)
    X[:] = X0
    comm.barrier()


def _nodal(msh, f):
    """Values of a P1 vector function at the mesh's geometry nodes."""
    V = f.function_space
    bs = V.dofmap.index_map_bs
    gd = msh.geometry.dofmap
    fd = V.dofmap.list
    vals = np.zeros((msh.geometry.x.shape[0], bs))
    arr = f.x.array.reshape(-1, bs)
    vals[gd.ravel()] = arr[fd.ravel()]
    return vals


def _model_label(scene, column, info) -> str:
    """A reduced curve's name in the plots: the ehd_reduced.layer_models model of its column for
    this scene's layer (plane-strain or product for gap_extended), and auto's pick marked."""
    from ehd_reduced import layer_models as lm
    cls = "slit" if scene.dimension == 2 else (scene.boundary.layer_sides or "free")
    names = [n for n, m in lm.MODELS.items() if m.gap_column == column and cls in m.applies] or [column]
    auto = info.get("reduced_auto") or {}
    text = "reduced model: " + " / ".join(names) + (" (the paper's)" if names == ["winkler"] else "")
    if auto.get("model") in names and auto.get("expected_error") is not None:
        text += f", auto's pick (expected {100 * auto['expected_error']:.2g} %)"
    return text


def _gap_png(path: Path, xm, gm, gr, scene, info, ge=None, gt=None, gs=None, g3=None):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(7.0, 4.8))
    FigureCanvasAgg(fig)
    ax, ax2 = fig.subplots(2, 1, sharex=True, gridspec_kw=dict(height_ratios=[3, 1]))
    label3 = ("2D reference" if scene.dimension == 2 else "3D reference (z = 0)") + f", {info['fluid_model']}"
    ax.plot(xm, gm, "o-", ms=3, label=label3)
    curves = [(gr, "gap_reduced", "k", "--"), (ge, "gap_extended", "C2", "-"), (gs, "gap_extended_span", "C1", "-"),
              (g3, "gap_extended_3d", "C4", "-")]
    curves = [(g, _model_label(scene, c, info), col, ls) for g, c, col, ls in curves if g is not None]
    for g, label, col, ls in curves:
        ax.plot(xm, g, color=col, ls=ls, lw=1.2, label=label)
    if gt is not None:
        ax.plot(xm, gt, "-", color="0.5", lw=3, alpha=0.4, label="target (the layer's design)")
    ax.axhline(1.0, color="0.7", lw=0.8)
    ax.set_ylabel("gap  $1 - \\phi_0 h/\\gamma$")
    ax.legend(fontsize=7)
    sf = Path(info["scene_file"])
    name = sf.parent.name if sf.stem == "scene" and sf.parent.name else sf.stem  # ehd3d design's DIR/scene.toml
    ax.set_title(f"{name}, level {info['level']}: max |difference| "
                 f"{info['gap_difference']['max']:.2e}")
    for g, label, col, _ in curves:
        ax2.plot(xm, gm - g, ".-", color=col, ms=3, label="reference - " + label.split(": ", 1)[1].split(",")[0])
    if gt is not None:
        ax2.plot(xm, gm - gt, ".-", color="0.5", ms=3, label="reference - target")
    if len(curves) > 1 or gt is not None:
        ax2.legend(fontsize=6)
    ax2.set_ylabel("difference")
    ax2.set_xlabel("x = x*/(kappa L)")
    ax2.axhline(0.0, color="0.7", lw=0.8)
    fig.tight_layout()
    save_figure(fig, path)


def _layer_png(pb, path: Path, comm):
    """pyvista picture of the deformed layer coloured by the vertical displacement (rank 0 gathers)."""
    from dolfinx import plot
    from dolfinx import fem
    S1 = pb.S1
    d = fem.Function(S1)
    d.interpolate(pb.solid.displacement)
    topo, ctypes, geom = plot.vtk_mesh(S1)
    vals = d.x.array.reshape(-1, pb.gdim)
    n_owned = S1.dofmap.index_map.size_local
    parts = comm.gather((topo, ctypes, geom, vals, n_owned), root=0)
    if comm.rank != 0:
        return
    import pyvista as pv
    pv.OFF_SCREEN = True
    blocks = []
    for topo, ctypes, geom, vals, _ in parts:
        g = pv.UnstructuredGrid(topo, ctypes, geom.copy())
        pts = g.points
        pts[:, :2] += 0.0
        g.point_data["u_y (mm)"] = vals[:, 1]
        # exaggerate y so the mm-thick layer is visible next to the 50 mm length
        g.points[:, 1] = (geom[:, 1] + vals[:, 1]) * 10.0
        if geom.shape[1] > 2 and pb.tdim == 2:
            g.points[:, 2] = 0.0
        blocks.append(g)
    grid = blocks[0].merge(blocks[1:]) if len(blocks) > 1 else blocks[0]
    pl = pv.Plotter(off_screen=True, window_size=(1200, 500))
    pl.add_mesh(grid, scalars="u_y (mm)", cmap="viridis", show_edges=False)
    pl.add_text("layer, deformed (y x 10), seen from the channel side; colour: u_y (mm)", font_size=10)
    if pb.tdim == 2:
        pl.view_xy()
    else:
        pl.view_vector((0.35, -1.0, 0.9), viewup=(0.0, 1.0, 0.0))  # from below: the interface face
        pl.camera.zoom(1.3)
    with atomic_path(path) as tmp:
        pl.screenshot(tmp)
    pl.close()
