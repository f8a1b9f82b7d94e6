"""Scene files: one TOML file per case, validated into a frozen dataclass tree.

A scene names a case of the reduced model (the layer profile comes from its
inverse-B design, never from copied numbers), the geometry (2D, or 3D with a
width and an optional symmetry half), the boundary conditions that the paper
leaves open, the mesh, and the settings that ``ehd3d`` reads (solver,
output). The schema lives here, in one place, for both packages.

Sections and keys (defaults in brackets; "3D only" keys are an error in a 2D
scene, so a scene holds only what its case needs)::

    [case]
    name = "fig3b"             # an ehd_reduced case (cases.NAMES), required (or device)
    system = "table1"          # "table1" | "table2", required (or device)
    # device = "my-device.toml"  # instead of name and system: a device file (ehd_reduced.device)
    #                          # in physical units: its channel, layer, fluid, slip and target; then
    #                          # width, layer_ends and layer_sides default to the device's (and must
    #                          # agree with it); the layer is [layer]'s, else the device target's
    #                          # inverse-B design with the Winkler layer
    target = "2 - tanh(x)"     # optional: custom target gap(x), x in [-1/kappa, 1/kappa]
    slip = "10*exp(-x**2)"     # optional: custom slip b/H(x) for the inverse-B design

    [geometry]
    dimension = 3              # 2 (plane strain, x-y) or 3 (x, y, z = span), required
    width = 1.0                # 3D only, required there: W / L (the span is 2W)
    symmetry = true            # 3D only [false]: half domain z >= 0, symmetry plane z = 0

    [boundary]
    layer_ends = "rollers"     # ["rollers"] | "free" | "clamped": solid faces x = -L, +L
    layer_sides = "free"       # 3D only ["free"] | "clamped" | "rollers": solid faces z = +-W
    fluid_sides = "no-slip"    # 3D only ["no-slip"]: fluid walls z = +-W

    [mesh]
    level = "coarse"           # default level: coarse | medium | fine | finer | finest
    thin_floor = 0.01          # [0.01] thinnest layer kept, fraction of max Delta (0 < f < 1)
    x_grading = 3.0            # [3] cells along x are up to 1 + x_grading times shorter where xi, gap vary fastest
    z_grading = 4.0            # 3D only [4]: largest / smallest cell across z, smallest at z = +-W
    [mesh.coarse]              # cell counts of the coarse level; each further level doubles all of them
    nx = 40                    # along x (whole length 2L)
    ny_fluid = 2               # across the fluid gap H
    ny_solid = 3               # through the layer thickness Delta(x)
    nz = 4                     # 3D only: across the half width [0, W] (a full domain has 2 nz)

    [fluid]                    # read by ehd3d
    model = "navier-stokes"    # ["navier-stokes"] | "stokes" (no inertia) | "lubrication" (Reynolds film)

    [solver]                   # read by ehd3d
    coupling = "iqn-ils"       # ["iqn-ils"] | "aitken"
    tolerance = 1e-8           # [1e-8] relative interface residual, in (0, 1)
    max_iterations = 30        # [30] >= 1
    layer_solver = "auto"      # ["auto"] | "ldlt" (MUMPS LDL^T) | "direct" (MUMPS LU) | "iterative" (Krylov + AMG);
                               # auto: ldlt where it fits in memory, else iterative
    layer_rtol = 1e-10         # [1e-10] relative residual of the iterative layer solve, in (0, 1e-4]
    flow_steps = 0             # [0] continuation in the flow rate (Q/n, 2Q/n, ..., Q, each from the last
                               # state): 0 = auto (one step; if the coupling fails, 4, then 16 steps); n in [1, 1000]

    [layer]                    # optional: a given layer instead of the case's inverse-B design
    profile = "layer.csv"      # the platform profile: CSV with header x_mm,delta_mm, x from -L to L
                               # (mm, strictly increasing), Delta > 0 (mm); a relative path is read
                               # from the scene file's directory. `ehd3d design` writes these.
    p0_Pa = 123.4              # the outlet pressure p0* (Pa) that goes with the layer

    [output]                   # read by ehd3d
    fields = true              # [true] write velocity, pressure, displacement
    spanwise = true            # 3D only [true] the gap across z at x = 0
    png = true                 # [true] figures

Formulas (``target``, ``slip``) are parsed by the whitelisted syntax-tree
walker of :class:`ehd_reduced.formula.Formula` (numbers, ``x``, ``+ - * / **``,
``pi``, ``e``, sin cos tan sinh cosh tanh exp log sqrt arctanh arctan abs);
nothing is ever ``eval``'d.

Every error is a :class:`ValueError` whose message starts with the file and
names the section and key. This module imports only the standard library,
numpy and ``ehd_reduced`` (no dolfinx, no gmsh).
"""
from __future__ import annotations

import functools
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ehd_reduced import cases as _cases
from ehd_reduced import inverse_b as _inverse_b
from ehd_reduced import system as _system
from ehd_reduced.formula import Formula
from ehd_reduced.params import Dimensionless

__all__ = ["Scene", "CaseSpec", "GeometrySpec", "BoundarySpec", "MeshSpec", "Counts", "SolverSpec",
           "OutputSpec", "FluidSpec", "LayerSpec", "load", "loads", "from_dict", "dumps", "read_profile", "write_profile",
           "LEVELS", "SYSTEMS"]

# the named choices, spelled once (ehd_reduced.names); the mesh levels refine by RATIO
from ehd_reduced.names import COUPLINGS, FLUID_MODELS, FLUID_SIDES, LAYER_SOLVERS, LEVELS, SYSTEMS  # noqa: E402
from ehd_reduced.names import ENDS as LAYER_ENDS  # noqa: E402
from ehd_reduced.names import SIDES as LAYER_SIDES  # noqa: E402

RATIO = 2


# ------------------------------------------------------------------ the tree
@dataclass(frozen=True)
class CaseSpec:
    """``[case]``: the reduced-model case whose inverse-B design gives the layer."""

    name: str
    system: str
    target: Formula | None = field(default=None, compare=False)
    slip: Formula | None = field(default=None, compare=False)
    device: Any = field(default=None, compare=False, repr=False)  # an ehd_reduced.device.Device


@dataclass(frozen=True)
class GeometrySpec:
    """``[geometry]``: dimension 2 or 3; width = W/L and symmetry (half domain z >= 0) in 3D."""

    dimension: int
    width: float | None = None
    symmetry: bool = False


@dataclass(frozen=True)
class BoundarySpec:
    """``[boundary]``: the conditions the paper leaves open (see DESIGN.md section 4)."""

    layer_ends: str = "rollers"
    layer_sides: str | None = None
    fluid_sides: str | None = None


@dataclass(frozen=True)
class Counts:
    """Cell counts: along x, across the fluid gap, through the layer, across the half width (3D)."""

    nx: int
    ny_fluid: int
    ny_solid: int
    nz: int | None = None

    def refined(self, factor: int) -> "Counts":
        return Counts(self.nx * factor, self.ny_fluid * factor, self.ny_solid * factor,
                      None if self.nz is None else self.nz * factor)


@dataclass(frozen=True)
class MeshSpec:
    """``[mesh]``: default level, thin-spot floor, grading and the coarse level's counts."""

    level: str = "coarse"
    thin_floor: float = 0.01
    x_grading: float = 3.0
    z_grading: float | None = None
    coarse: Counts = Counts(40, 2, 3, None)

    def counts(self, level: str | None = None) -> Counts:
        """Cell counts at ``level`` (default: this scene's level): coarse counts times RATIO**index."""
        level = self.level if level is None else level
        if level not in LEVELS:
            raise ValueError(f"mesh level must be one of {', '.join(LEVELS)}; got {level!r}")
        return self.coarse.refined(RATIO ** LEVELS.index(level))


@dataclass(frozen=True)
class FluidSpec:
    """``[fluid]`` (read by ehd3d): the fluid model."""

    model: str = "navier-stokes"

    @property
    def inertia(self) -> bool:
        return self.model == "navier-stokes"


@dataclass(frozen=True)
class SolverSpec:
    """``[solver]`` (read by ehd3d): interface coupling, nonlinear iteration, the layer's linear solver."""

    coupling: str = "iqn-ils"
    tolerance: float = 1e-8
    max_iterations: int = 30
    layer_solver: str = "auto"
    layer_rtol: float = 1e-10
    flow_steps: int = 0  # continuation in the flow rate: 0 = auto (one step; on failure 4, then 16), n = n steps


@dataclass(frozen=True)
class LayerSpec:
    """``[layer]``: a given platform profile (x_mm, delta_mm samples, read from ``path``) and its
    outlet pressure ``p0_Pa``, in place of the case's inverse-B design."""

    profile: str  # as written in the scene file
    path: str  # where it was read
    x_mm: tuple = field(repr=False)
    delta_mm: tuple = field(repr=False)
    p0_Pa: float = 0.0


@dataclass(frozen=True)
class OutputSpec:
    """``[output]`` (read by ehd3d)."""

    fields: bool = True
    spanwise: bool | None = None
    png: bool = True


@dataclass(frozen=True)
class Scene:
    """A validated scene. Physical quantities are resolved in SI units.

    Attributes ``L``, ``H`` (m), ``W`` (m, None in 2D), ``E`` (Pa), ``nu``,
    ``mu`` (Pa s), ``rho`` (kg/m^3), ``Q`` (m^2/s, per unit width) come from
    the named system; ``p0`` (Pa) and ``Delta_max`` (m) from the design.
    """

    source: str
    case: CaseSpec
    geometry: GeometrySpec
    boundary: BoundarySpec
    mesh: MeshSpec
    solver: SolverSpec
    output: OutputSpec
    fluid: FluidSpec = FluidSpec()
    layer: LayerSpec | None = None

    # -- the system
    @property
    def system(self):
        """The ehd_reduced System (Table I or II, or the device's) before inverse-B rescaling."""
        if self.case.device is not None:
            return self.case.device.system
        return _system(self.case.system)

    @property
    def dimension(self) -> int:
        return self.geometry.dimension

    @property
    def symmetry(self) -> bool:
        return self.geometry.symmetry

    @property
    def L(self) -> float:
        """Half length (m): x* in [-L, L]."""
        return self.system.L

    @property
    def H(self) -> float:
        """Undeformed gap (m)."""
        return self.system.H

    @property
    def W(self) -> float | None:
        """Half width (m): z* in [-W, W] (None in 2D)."""
        return None if self.geometry.width is None else self.geometry.width * self.system.L

    @property
    def E(self) -> float:
        return self.system.E

    @property
    def nu(self) -> float:
        return self.system.nu

    @property
    def mu(self) -> float:
        return self.system.mu

    @property
    def rho(self) -> float:
        return self.system.rho

    @property
    def Q(self) -> float:
        """Flow rate per unit width (m^2/s); the 3D inlet carries Q x 2W (Q x W in a half domain)."""
        return self.system.Q

    # -- the design
    def design(self):
        """The ehd_reduced CaseResult of this case and system (inverse B; cached); with a
        ``[layer]`` section, the forward solve of that layer (the paper's model, with the case's
        slip) at its outlet pressure instead (:func:`_profile_design`).

        A custom ``target`` or ``slip`` that cannot be met or used (an infeasible
        target: InfeasibleTargetError; a value that is not finite or out of range:
        ValueError) raises the same exception with a message that starts with the
        scene file and names the key, e.g. ``scenes/x.toml: [case] target: ...``."""
        c = self.case
        if c.device is not None:
            return _device_design(self.source, c.device, self.layer)
        try:
            if self.layer is not None:
                return _profile_design(c.name, c.system, None if c.slip is None else c.slip.text,
                                       self.layer.x_mm, self.layer.delta_mm, self.layer.p0_Pa, self.layer.path)
            return _design(c.name, c.system, None if c.target is None else c.target.text,
                           None if c.slip is None else c.slip.text)
        except ValueError as exc:
            key = _design_key(c, str(exc))
            exc.args = (f"{self.source}: [case] {key}: {exc}",) + exc.args[1:]
            raise

    def target(self):
        """The target gap of the case as a callable of the reduced x (the scene's custom
        ``target``, else the case's own; None for the forward-only cases fig2a and fig3a)."""
        if self.case.device is not None:
            return self.case.device.target_gap if self.case.device.has_target else None
        if self.case.target is not None:
            return self.case.target
        return _cases.TARGETS.get(self.case.name)

    @property
    def kappa(self) -> float:
        return self.design().kappa

    @property
    def beta(self) -> float:
        """max Delta / L after the inverse-B rescaling."""
        return self.design().beta

    @property
    def Delta_max(self) -> float:
        """Maximum layer thickness beta L (m)."""
        return self.beta * self.L

    @property
    def p0(self) -> float:
        """Dimensional outlet pressure p0* = p0_bar x (kappa / gamma^3) mu Q / L^2 (Pa)."""
        return self.design().p0_bar * self.system.pressure_scale

    def reduced_x(self, x_star):
        """The reduced model's x = x* / (kappa L) for x* in metres (x* in [-L, L] -> x in [-1/kappa, 1/kappa])."""
        return np.asarray(x_star, dtype=float) / (self.kappa * self.L)

    def delta(self, x_star):
        """Layer thickness Delta(x*) = beta L xi(x* / (kappa L)) in metres, x* in metres (no floor)."""
        d = self.design()
        return d.beta * self.L * np.asarray(d.xi_at(self.reduced_x(x_star)), dtype=float)

    def b_over_H(self, x_star):
        """Bottom slip length over H at x* (metres)."""
        return np.asarray(self.design().b_over_H_at(self.reduced_x(x_star)), dtype=float)

    @property
    def has_slip(self) -> bool:
        """True when the bottom wall has a nonzero slip length somewhere."""
        return bool(np.max(self.design().b_over_H) > 0.0)

    def to_dict(self) -> dict:
        """The resolved scene as plain JSON-ready data (for mesh.json and results)."""
        g = self.geometry
        d = dict(source=self.source,
                 case=(dict(name=self.case.name, system=self.case.system) if self.case.device is None else
                       dict(device=self.case.device.source)),
                 geometry=dict(dimension=g.dimension),
                 boundary=dict(layer_ends=self.boundary.layer_ends),
                 mesh=dict(level=self.mesh.level, thin_floor=self.mesh.thin_floor, x_grading=self.mesh.x_grading,
                           coarse={k: v for k, v in vars(self.mesh.coarse).items() if v is not None}),
                 fluid=dict(vars(self.fluid)),
                 solver=dict(vars(self.solver)),
                 output={k: v for k, v in vars(self.output).items() if v is not None})
        for k in ("target", "slip"):
            if getattr(self.case, k) is not None:
                d["case"][k] = getattr(self.case, k).text
        if self.layer is not None:
            d["layer"] = dict(profile=self.layer.path, p0_Pa=self.layer.p0_Pa, points=len(self.layer.x_mm),
                              max_thickness_mm=max(self.layer.delta_mm), min_thickness_mm=min(self.layer.delta_mm))
        if g.dimension == 3:
            d["geometry"].update(width=g.width, symmetry=g.symmetry)
            d["boundary"].update(layer_sides=self.boundary.layer_sides, fluid_sides=self.boundary.fluid_sides)
            d["mesh"]["z_grading"] = self.mesh.z_grading
        return d


@functools.lru_cache(maxsize=32)
def _design(name, system_name, target_text, slip_text):
    base = _cases.run(name, system_name)
    if target_text is None and slip_text is None:
        return base
    target = Formula(target_text) if target_text is not None else _cases.TARGETS.get(name)
    if target is None:
        raise ValueError(f"is missing: case {name!r} is a forward case without an inverse-B target, so a custom "
                         f"slip needs a custom target gap too")
    slip = Formula(slip_text) if slip_text is not None else base.b_over_H_at
    d = _system(system_name).dimensionless()
    # an infeasible target raises InfeasibleTargetError (where, by how much, which step, why);
    # Scene.design() puts the file and the key in front
    des = _inverse_b(target, slip, gamma=d.gamma, kappa=_cases.KAPPA, phi0=d.phi0, beta=d.beta, x=base.x)
    custom = [k for k, t in (("target", target_text), ("slip", slip_text)) if t is not None]
    steps = tuple(base.steps) + (f"inverse B again with the scene's custom {' and '.join(custom)}",)
    # the case's own slip keeps its inverse-C regularisation (and the miss the case accepts)
    return _cases.CaseResult(name=name, title=f"{base.title} (custom {' and '.join(custom)})", system=system_name,
                             steps=steps, forward=des.forward, groups=d, design=des,
                             slip_design=base.slip_design if slip_text is None else None)


@functools.lru_cache(maxsize=32)
def _profile_design(name, system_name, slip_text, x_mm, delta_mm, p0_Pa, path):
    """A CaseResult for a given layer: the forward solve (the paper's Winkler layer) of the
    profile Delta(x*) (mm samples) with the case's slip (or the custom one) at the outlet
    pressure p0_Pa. beta = max Delta / L and phi0 = the system's phi0 x beta / the system's beta
    (phi0 grows with the layer); p0_bar = p0_Pa / the pressure scale."""
    from scipy.interpolate import PchipInterpolator

    from ehd_reduced import solve
    sysm = _system(system_name)
    d = sysm.dimensionless()
    L_mm = 1e3 * sysm.L
    x = np.asarray(x_mm, dtype=float)
    delta = np.asarray(delta_mm, dtype=float)
    beta = float(delta.max()) / L_mm
    xr = x / (d.kappa * L_mm)
    xr[0], xr[-1] = -1.0 / d.kappa, 1.0 / d.kappa  # the ends are checked to 1e-6 L on reading
    xi_at = PchipInterpolator(xr, delta / delta.max())
    slip = Formula(slip_text) if slip_text is not None else _cases.run(name, system_name).b_over_H_at
    groups = Dimensionless(gamma=d.gamma, kappa=d.kappa, beta=beta, phi0=d.phi0 * beta / d.beta,
                           p0_bar=p0_Pa / sysm.pressure_scale)
    fwd = solve(xi_at, slip, gamma=groups.gamma, kappa=groups.kappa, phi0=groups.phi0, p0_bar=groups.p0_bar)
    return _cases.CaseResult(name=name, title=f"{_cases.TITLES[name]} (layer from {path})", system=system_name,
                             steps=(f"the layer profile of {path} ({len(x)} points) at p0 = {p0_Pa:.9g} Pa",
                                    "forward solve (Winkler) of that layer with the case's slip"),
                             forward=fwd, groups=groups)


#: the device scenes' designs, the newest DEVICE_CACHE of them (as the cases' lru_cache(32))
_DEVICE_DESIGNS: dict = {}
DEVICE_CACHE = 32


def _device_design(source, dev, layer):
    """A CaseResult for a device scene: the forward solve (Winkler) of the [layer] profile at its
    p0_Pa with the device's slip, or the device target's inverse-B design (the paper's inverse B,
    Winkler layer, at the device's outlet pressure or outlet thickness); cached per scene."""
    key = (source, None if layer is None else (layer.path, layer.x_mm, layer.delta_mm, layer.p0_Pa))
    if key in _DEVICE_DESIGNS:
        return _DEVICE_DESIGNS[key]
    from scipy.interpolate import PchipInterpolator

    from ehd_reduced import solve
    d = dev.groups
    name = Path(dev.source).name
    if layer is not None:
        L_mm = 1e3 * dev.L
        x = np.asarray(layer.x_mm, dtype=float)
        delta = np.asarray(layer.delta_mm, dtype=float)
        beta = float(delta.max()) / L_mm
        xr = x / (d.kappa * L_mm)
        xr[0], xr[-1] = -1.0 / d.kappa, 1.0 / d.kappa
        groups = Dimensionless(gamma=d.gamma, kappa=d.kappa, beta=beta, phi0=beta * dev.pressure_scale / dev.M,
                               p0_bar=layer.p0_Pa / dev.pressure_scale)
        fwd = solve(PchipInterpolator(xr, delta / delta.max()), dev.slip_input, gamma=groups.gamma,
                    kappa=groups.kappa, phi0=groups.phi0, p0_bar=groups.p0_bar)
        res = _cases.CaseResult(name="device", title=f"{name} (layer from {layer.path})", system=name,
                                steps=(f"the layer profile of {layer.path} ({len(x)} points) at p0 = "
                                       f"{layer.p0_Pa:.9g} Pa", "forward solve (Winkler) with the device's slip"),
                                forward=fwd, groups=groups)
    else:
        if not dev.has_target:
            raise ValueError(f"{source}: [case] device {dev.source}: it has no [target], so the scene needs a "
                             "[layer] (profile and p0_Pa)")
        des = _inverse_b(dev.target_gap, dev.slip_input, gamma=d.gamma, kappa=d.kappa, phi0=d.phi0, beta=d.beta,
                         x=np.linspace(-1.0 / d.kappa, 1.0 / d.kappa, 1001))
        res = _cases.CaseResult(name="device", title=f"{name} (inverse B, Winkler layer)", system=name,
                                steps=("inverse B (the paper's, Winkler layer) of the device's target",),
                                forward=des.forward, groups=d, design=des)
    _DEVICE_DESIGNS[key] = res
    while len(_DEVICE_DESIGNS) > DEVICE_CACHE:
        del _DEVICE_DESIGNS[next(iter(_DEVICE_DESIGNS))]
    return res


def read_profile(path, L_mm: float, source: str = "") -> tuple[tuple, tuple]:
    """The x_mm, delta_mm columns of a layer profile CSV (header ``x_mm,delta_mm``), checked
    (ehd_reduced._io.read_points): at least 4 rows, x strictly increasing from -L to L (to
    1e-6 L), Delta finite and > 0. ValueError naming the file and line."""
    from ehd_reduced._io import read_points
    where = f"{source}: [layer] profile: {path}"

    def header(h):
        if h != ["x_mm", "delta_mm"]:
            raise ValueError(f"{where}: the first line must be the header x_mm,delta_mm; got {','.join(h)!r}")
    _, rows = read_points(path, where, value="Delta (mm)", min_points=4, check_header=header)
    x = tuple(a for _, a, _ in rows)
    d = tuple(b for _, _, b in rows)
    if abs(x[0] + L_mm) > 1e-6 * L_mm or abs(x[-1] - L_mm) > 1e-6 * L_mm:
        raise ValueError(f"{where}: x must run from -L to L = {L_mm:g} mm (the channel); got {x[0]!r} to {x[-1]!r}")
    return x, d


def write_profile(path, x_mm, delta_mm) -> Path:
    """Write a layer profile CSV (header ``x_mm,delta_mm``, 12 significant digits) that
    :func:`read_profile` reads; atomically (beside the target, then renamed)."""
    from ehd_reduced._io import write_text
    return write_text(path, "x_mm,delta_mm\n" + "".join(f"{a:.12g},{b:.12g}\n" for a, b in zip(x_mm, delta_mm)))


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"a scene value must be finite; got {v!r}")
        return repr(v)
    if isinstance(v, str):
        if any(ord(c) < 0x20 or ord(c) == 0x7F for c in v):
            raise ValueError(f"a scene string must not hold control characters; got {v!r}")
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    raise ValueError(f"a scene value must be a number, string or boolean; got {v!r}")


def dumps(data: dict, header: str = "") -> str:
    """TOML text of a scene given as a dict of sections (tables of numbers, strings, booleans
    and sub-tables, as :func:`from_dict` takes): what ``ehd3d design`` writes. ``header``: comment
    lines on top. ``from_dict(tomllib.loads(dumps(d)))`` equals ``from_dict(d)``."""
    out = [f"# {ln}" if ln else "#" for ln in header.splitlines()]

    def table(name, t):
        subs = []
        out.append(("\n" if out else "") + f"[{name}]")
        for k, v in t.items():
            if isinstance(v, dict):
                subs.append((f"{name}.{k}", v))
            else:
                out.append(f"{k} = {_toml_value(v)}")
        for n, sub in subs:
            table(n, sub)

    for name, t in data.items():
        if not isinstance(t, dict):
            raise ValueError(f"section {name!r} must be a table; got {t!r}")
        table(name, t)
    return "\n".join(out) + "\n"


def _design_key(case, msg: str) -> str:
    """The [case] key that a design error is about."""
    if msg.startswith("b_over_H"):
        return "slip"
    if case.target is not None or msg.startswith("is missing"):
        return "target"
    return "slip"


# ------------------------------------------------------------------ parsing
class _Reader:
    """Pops validated keys off one TOML table; whatever is left over is an error."""

    def __init__(self, source: str, section: str, table: dict):
        self.source, self.section, self.table = source, section, dict(table)

    def where(self, key: str) -> str:
        return f"{self.source}: [{self.section}] {key}"

    def fail(self, key: str, msg: str):
        raise ValueError(f"{self.where(key)}: {msg}")

    def take(self, key, kind, default=None, *, required=False, allowed=None, lo=None, hi=None,
             lo_open=False, hi_open=False):
        if key not in self.table:
            if required:
                self.fail(key, "is required")
            return default
        value = self.table.pop(key)
        if kind is bool:
            if not isinstance(value, bool):
                self.fail(key, f"must be true or false; got {value!r}")
            return value
        if kind is int:
            if isinstance(value, bool) or not isinstance(value, int):
                self.fail(key, f"must be an integer; got {value!r}")
        elif kind is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                self.fail(key, f"must be a number; got {value!r}")
            value = float(value)
            if not math.isfinite(value):
                self.fail(key, f"must be finite; got {value!r}")
        elif kind is str:
            if not isinstance(value, str):
                self.fail(key, f"must be a string; got {value!r}")
        elif kind is Formula:
            try:
                return Formula(value)
            except ValueError as exc:
                self.fail(key, str(exc))
        if allowed is not None and value not in allowed:
            self.fail(key, f"must be one of {', '.join(map(repr, allowed))}; got {value!r}")
        if lo is not None and (value <= lo if lo_open else value < lo):
            self.fail(key, f"must be {'>' if lo_open else '>='} {lo:g}; got {value!r}")
        if hi is not None and (value >= hi if hi_open else value > hi):
            self.fail(key, f"must be {'<' if hi_open else '<='} {hi:g}; got {value!r}")
        return value

    def forbid(self, key: str, why: str):
        if key in self.table:
            self.fail(key, f"is not allowed {why}")

    def sub(self, key: str) -> "_Reader | None":
        if key not in self.table:
            return None
        value = self.table.pop(key)
        if not isinstance(value, dict):
            self.fail(key, f"must be a table [{self.section}.{key}]; got {value!r}")
        return _Reader(self.source, f"{self.section}.{key}", value)

    def done(self):
        for key in self.table:
            self.fail(key, f"unknown key {key!r}")


def load(path) -> Scene:
    """Read and validate a scene file (TOML). ValueError names the file, section and key."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ValueError(f"{path}: cannot read scene file: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        line = path.read_bytes()[:exc.start].count(b"\n") + 1
        raise ValueError(f"{path}: not a UTF-8 text file (byte {exc.start}, line {line}): a scene file is "
                         f"TOML, which is UTF-8") from None
    return loads(text, source=str(path))


def loads(text: str, source: str = "<string>") -> Scene:
    """Validate a scene given as TOML text; ``source`` names it in messages."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{source}: not valid TOML: {exc}") from None
    return from_dict(data, source)


def from_dict(data: dict[str, Any], source: str = "<dict>") -> Scene:
    """Validate a scene given as a dict of sections (as tomllib returns)."""
    top = _Reader(source, "", data)
    known = ("case", "geometry", "boundary", "mesh", "fluid", "solver", "output", "layer")
    for key in list(top.table):
        if key not in known:
            raise ValueError(f"{source}: unknown section [{key}]; known sections: {', '.join(known)}")
        if not isinstance(top.table[key], dict):
            raise ValueError(f"{source}: {key} must be a section [{key}]; got {top.table[key]!r}")
    for key in ("case", "geometry"):
        if key not in top.table:
            raise ValueError(f"{source}: section [{key}] is required")
    sect = {k: _Reader(source, k, top.table.get(k, {})) for k in known}

    r = sect["case"]
    dev = None
    if "device" in r.table:
        for k in ("name", "system", "target", "slip"):
            r.forbid(k, "with [case] device (the device file gives the channel, layer, fluid, slip and target)")
        raw = r.take("device", str, required=True)
        dpath = Path(raw)
        if not dpath.is_absolute() and not source.startswith("<"):
            dpath = Path(source).parent / dpath
        from ehd_reduced import device as _device
        try:
            dev = _device.load(dpath)
        except OSError as exc:
            raise ValueError(f"{source}: [case] device = {raw!r}: cannot read {dpath} ({exc.strerror})") from None
        case = CaseSpec(name="device", system=Path(dev.source).name, device=dev)
    else:
        case = CaseSpec(name=r.take("name", str, required=True, allowed=_cases.NAMES),
                        system=r.take("system", str, required=True, allowed=SYSTEMS),
                        target=r.take("target", Formula), slip=r.take("slip", Formula))
    r.done()

    r = sect["geometry"]
    dim = r.take("dimension", int, required=True, allowed=(2, 3))
    if dim == 2:
        for k in ("width", "symmetry"):
            r.forbid(k, "in a 2D scene (dimension = 2)")
        geometry = GeometrySpec(2)
    else:
        if dev is not None and dev.slit:
            r.fail("dimension", f"is 3, but the device {dev.source} is the 2D slit (width = \"inf\"): use dimension = 2")
        width = r.take("width", float, None if dev is None else dev.width_over_L, required=dev is None, lo=0.0,
                       lo_open=True, hi=100.0)
        if dev is not None and abs(width - dev.width_over_L) > 1e-9 * dev.width_over_L:
            r.fail("width", f"= {width!r} is not the device's W / L = {dev.width_over_L!r} (leave it out: it is read "
                   "from the device)")
        geometry = GeometrySpec(3, width=width, symmetry=r.take("symmetry", bool, False))
    r.done()

    r = sect["boundary"]
    ends = r.take("layer_ends", str, "rollers" if dev is None else dev.ends, allowed=LAYER_ENDS)
    if dev is not None and ends != dev.ends:
        r.fail("layer_ends", f"= {ends!r} is not the device's [layer] ends = {dev.ends!r} (leave it out)")
    if dim == 2:
        for k in ("layer_sides", "fluid_sides"):
            r.forbid(k, "in a 2D scene (dimension = 2)")
        boundary = BoundarySpec(ends)
    else:
        sides = r.take("layer_sides", str, "free" if dev is None else dev.sides, allowed=LAYER_SIDES)
        if dev is not None and sides != dev.sides:
            r.fail("layer_sides", f"= {sides!r} is not the device's [layer] sides = {dev.sides!r} (leave it out)")
        boundary = BoundarySpec(ends, sides, r.take("fluid_sides", str, "no-slip", allowed=FLUID_SIDES))
    r.done()

    r = sect["mesh"]
    level = r.take("level", str, "coarse", allowed=LEVELS)
    floor = r.take("thin_floor", float, 0.01, lo=0.0, lo_open=True, hi=1.0, hi_open=True)
    xg = r.take("x_grading", float, 3.0, lo=0.0, hi=100.0)
    if dim == 2:
        r.forbid("z_grading", "in a 2D scene (dimension = 2)")
        zg = None
    else:
        zg = r.take("z_grading", float, 4.0, lo=1.0, hi=1e6)
    c = r.sub("coarse")
    default = Counts(40, 2, 3, 4 if dim == 3 else None)
    if c is None:
        coarse = default
    else:
        kw = {k: c.take(k, int, getattr(default, k), lo=1) for k in ("nx", "ny_fluid", "ny_solid")}
        if dim == 2:
            c.forbid("nz", "in a 2D scene (dimension = 2)")
            kw["nz"] = None
        else:
            kw["nz"] = c.take("nz", int, default.nz, lo=1)
        c.done()
        coarse = Counts(**kw)
    r.done()
    mesh = MeshSpec(level=level, thin_floor=floor, x_grading=xg, z_grading=zg, coarse=coarse)

    r = sect["fluid"]
    fluid = FluidSpec(model=r.take("model", str, "navier-stokes", allowed=FLUID_MODELS))
    r.done()

    r = sect["solver"]
    if "inertia" in r.table:
        r.fail("inertia", "is replaced by [fluid] model = \"navier-stokes\" (inertia) or \"stokes\" (none)")
    solver = SolverSpec(coupling=r.take("coupling", str, "iqn-ils", allowed=COUPLINGS),
                        tolerance=r.take("tolerance", float, 1e-8, lo=0.0, lo_open=True, hi=1.0, hi_open=True),
                        max_iterations=r.take("max_iterations", int, 30, lo=1),
                        layer_solver=r.take("layer_solver", str, "auto", allowed=LAYER_SOLVERS),
                        layer_rtol=r.take("layer_rtol", float, 1e-10, lo=0.0, lo_open=True, hi=1e-4),
                        flow_steps=r.take("flow_steps", int, 0, lo=0, hi=1000))
    r.done()

    r = sect["output"]
    if dim == 2:
        r.forbid("spanwise", "in a 2D scene (dimension = 2)")
        spanwise = None
    else:
        spanwise = r.take("spanwise", bool, True)
    output = OutputSpec(fields=r.take("fields", bool, True), spanwise=spanwise, png=r.take("png", bool, True))
    r.done()

    r = sect["layer"]
    layer = None
    if "layer" in top.table:
        prof = r.take("profile", str, required=True)
        p0 = r.take("p0_Pa", float, required=True)
        r.done()
        path = Path(prof)
        if not path.is_absolute() and not source.startswith("<"):
            path = Path(source).parent / path
        xs, ds = read_profile(path, 1e3 * (dev.L if dev is not None else _system(case.system).L), source)
        layer = LayerSpec(profile=prof, path=str(path), x_mm=xs, delta_mm=ds, p0_Pa=p0)

    return Scene(source=source, case=case, geometry=geometry, boundary=boundary, mesh=mesh, fluid=fluid, solver=solver,
                 output=output, layer=layer)
