"""Device files: a channel, its soft layer, the fluid, the outlet and the target in physical
units, one schema (:data:`SCHEMA`) and one loader (:func:`load`) into a frozen, validated
:class:`Device` that holds what ``ehd_reduced`` needs.

A device file (TOML; every dimensional value is a string with its unit, any consistent unit)::

    [channel]
    length = "20 mm"            # inlet to outlet
    height = "50 um"            # undeformed
    width = "1 mm"              # full span; "inf" for the 2D slit

    [layer]                     # the soft layer on the wall, bonded to a rigid platform
    E = "120 kPa"               # or any two of E, nu, G (shear modulus), K (bulk modulus)
    nu = 0.49
    sides = "clamped"           # free | clamped | rollers (finite width only)
    ends = "rollers"            # rollers | free | clamped
    max_thickness = "5 mm"      # optional manufacturing bounds
    min_thickness = "50 um"
    # thickness = "1 mm"        # a given layer (formula of x) or thickness_csv = "layer.csv": predict

    [fluid]
    viscosity = "1 mPa s"
    density = "1000 kg/m^3"
    flow_rate = "20 uL/min"     # total volumetric flow; per unit width ("m^2/s") for the slit
    slip_length = "0 um"        # a value or a formula of x; or slip_csv = "slip.csv"

    [outlet]
    pressure = "auto"           # designed with the layer (inverse B), or a value, e.g. "2 kPa"

    [target]
    height = "50 um * (2 - 0.95 * tanh((x - 10 mm) / 2 mm))"   # x from the inlet
    # csv = "target.csv"        # or points: x_mm,height_um

Every key, its dimension, default, range and meaning: :data:`SCHEMA`, :func:`schema` (rows for
the documentation's key reference). A device with a ``[target]`` is designed (the layer, or with
``[target] bottom_shear_rate`` the slip and then the layer, for that height); a device with a
given layer (``[layer] thickness`` or ``thickness_csv``) and no target is predicted (the height
it gives); a device may hold both (a given layer compared with the target).

Values. A value is a number followed by its unit (``"120 kPa"``, ``"1 mPa s"``,
``"1000 kg/m^3"``, ``"20 uL/min"``, ``"0.75 1/s"``, ``"3.7 * 6.25e-10 m^2/s"``): the unit is
read by pint and must have the key's dimension; ``^`` is a power like ``**``. Formulas of x
(the target height, a given thickness, the slip length, the bottom shear rate) are written the
same way, with ``x`` the distance from the inlet (a length: ``x / mm`` is a number), ``+ - * /
**``, parentheses, ``pi``, ``e`` and the functions :data:`FUNCTIONS`. A number followed by a
unit is one quantity, so ``(x - 10 mm) / 2 mm`` divides by 2 mm. Parsing is a whitelist over
Python's syntax tree of the text with each quantity replaced by a placeholder; nothing is ever
``eval``'d. The names ``x``, ``pi``, ``e`` and the function names (before a parenthesis) are never
units; any other name must be a pint unit (``s`` is the second, ``t`` the tonne).

Refusals (a :class:`DeviceError`, a ValueError) happen before anything runs; the message names
the file, ``[section] key``, the value as written, the expected dimension and range: a wrong
dimension (``E = "5 mm"``), a number without a unit for a dimensional key, a value that is zero,
negative, NaN or infinite where that is not allowed, nu outside [0, 0.5), an unknown section or
key (with the allowed ones), a formula with a name that is neither x nor a unit, a formula whose
value is not the key's dimension or leaves its range somewhere on the channel (checked on
:data:`N_GRID` points from inlet to outlet), a CSV with bad columns, a non-increasing x, or x
not covering the channel from 0 to the length, and combinations that do not go together (two
Young's moduli, sides in the slit, a given layer with ``pressure = "auto"``).

The nondimensionalisation (from the device to exactly what ``ehd_reduced`` uses; the model's
notation, :mod:`ehd_reduced.params`). With x^ the distance from the inlet (the file's x), l the
length, w the full width, Q the total flow rate:

* L = l / 2, the model's *half* length: the model's x* = x^ - L runs over [-L, L];
* W = w / 2, the *half* width, as ``geo.scene`` (z* in [-W, W]) and
  :mod:`ehd_reduced.layer_models` (``width`` = W / L) take it; the slit has W = inf;
* q = Q / w = Q / (2 W), the flow rate per unit width (``System.Q``; the 3D inlet carries
  q 2W = Q); in the slit the file gives q itself (m^2/s);
* kappa = :data:`KAPPA` = 0.2, the paper's and the project's axial scale x_c = kappa L = l / 10
  (``cases.KAPPA``; the layer map's Delta_max / x_c axis is measured with it); the model's
  x = x* / (kappa L) = (x^ - L) / (kappa L) runs over [-1/kappa, 1/kappa] = [-5, 5], and
  x^ = L (1 + kappa x);
* gamma = H / L; the layer's lambda = E nu / ((1 + nu)(1 - 2 nu)), G = E / (2 (1 + nu)),
  M = lambda + 2 G (:func:`ehd_reduced.params.lame`; from G, K: E = 9 K G / (3 K + G),
  nu = (3 K - 2 G) / (2 (3 K + G)));
* Delta_ref, the thickness that sets beta = Delta_ref / L (``System.Delta_max``): for a given
  layer its maximum thickness (so xi = Delta / Delta_ref, max xi = 1, as the paper defines xi);
  for a design, the layer's thickness at the outlet, because inverse B puts xi(1/kappa) = 1 before
  it rescales (the rescaling keeps beta xi, so the outlet thickness Delta_ref is kept): with
  ``pressure = "auto"`` it is ``[layer] outlet_thickness``, default :data:`BETA_REF` L = 0.02 L
  (the paper's Tables I and II start from 1 mm at L = 5 cm, beta = 0.02), within the
  manufacturing bounds; with a given outlet pressure p0 the Winkler layer at the outlet fixes it,
  Delta_ref = M H (g_out - 1) / p0 (then inverse B returns p0_bar = p0 / P exactly);
* P = (kappa / gamma^3) mu q / L^2, the pressure scale (Pa); p0_bar = p0 / P;
* phi0 = (beta kappa / gamma^3) mu q / (M L^2) = beta P / M, the deflection scale (phi0 L in m);
* the target gap g(x) = h(L (1 + kappa x)) / H (the file's height over H, at the model's x); the
  slip b/H(x) = b(L (1 + kappa x)) / H; the given layer xi(x) = Delta(L (1 + kappa x)) /
  Delta_ref; the bottom shear (inverse C) tau(x) = gamma_dot(L (1 + kappa x)) H^2 / q (the shear
  rate's scale is the mean velocity q / H over H);
* Re = rho q / mu (= rho U H / mu, U = q / H), and the reduced (lubrication) Reynolds number
  (gamma / kappa) Re = (H / x_c) Re (``System.reynolds``).

Checks before solving (:attr:`Device.checks`, each a :class:`Check` with its value, limit,
severity and what to change; :data:`CHECKS` lists them): the reduced Reynolds number (inertia),
the slenderness H / x_c (lubrication), the width rule W >= 10 H (the finite-width models:
:func:`ehd_reduced.layer_models.check_width`), the target's slope, a target below the undeformed
height (a layer pushed by the flow bulges outward: a lower gap needs suction), the outlet
thickness that a given outlet pressure implies against the bounds, slip beyond 10 H, and a given
layer against the manufacturing bounds. What makes the model invalid is an error: :func:`load`
refuses it (:class:`DeviceCheckError`) unless the check is named in ``accept=``, and the accepted
error and every warning stay in the record. Checks that need a solution (the deflection against
H and against the layer's thickness, the designed layer against the bounds) belong to the design.

Uses tomllib, numpy, scipy and pint (the one module of ``ehd_reduced`` that imports pint).
"""
from __future__ import annotations

import ast
import functools
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pint

from .names import ENDS, SIDES
from .params import Dimensionless, System, lame

__all__ = ["Device", "Check", "Key", "DeviceError", "DeviceCheckError", "SCHEMA", "CHECKS", "FUNCTIONS",
           "KAPPA", "BETA_REF", "N_GRID", "load", "loads", "from_dict", "schema", "schema_markdown", "registry"]

#: the model's axial scale x_c / L (the paper's and ehd_reduced.cases' kappa)
KAPPA = 0.2
#: a design's default outlet thickness over L (the paper's starting beta)
BETA_REF = 0.02
#: points from inlet to outlet on which formulas are checked (range, finite) and checks evaluated
N_GRID = 4001
_MAX_TEXT = 500


class DeviceError(ValueError):
    """A device file refused: the message names the file, ``[section] key``, the value as
    written, and the expected dimension and range."""


class DeviceCheckError(DeviceError):
    """A device outside the model's validity (a check with severity "error" not accepted);
    ``checks`` holds every check, ``errors`` the names of the failing ones."""

    def __init__(self, message, checks=(), errors=()):
        super().__init__(message)
        self.checks = tuple(checks)
        self.errors = tuple(errors)


# ------------------------------------------------------------------------------ dimensions
LENGTH = "[length]"
PRESSURE = "[mass] / [length] / [time] ** 2"
VISCOSITY = "[mass] / [length] / [time]"
DENSITY = "[mass] / [length] ** 3"
FLOW = "[length] ** 3 / [time]"
FLOW_SLIT = "[length] ** 2 / [time]"
RATE = "1 / [time]"
NUMBER = "dimensionless"
#: each dimension's SI unit (the record's unit) and what it is, in words
_SI_UNIT = {LENGTH: "m", PRESSURE: "Pa", VISCOSITY: "Pa s", DENSITY: "kg/m^3", FLOW: "m^3/s",
            FLOW_SLIT: "m^2/s", RATE: "1/s", NUMBER: ""}
_PINT_SI = {LENGTH: "m", PRESSURE: "Pa", VISCOSITY: "Pa*s", DENSITY: "kg/m**3", FLOW: "m**3/s",
            FLOW_SLIT: "m**2/s", RATE: "1/s", NUMBER: "dimensionless"}
_WHAT = {LENGTH: "a length", PRESSURE: "a pressure", VISCOSITY: "a viscosity", DENSITY: "a density",
         FLOW: "a volumetric flow rate", FLOW_SLIT: "a flow rate per unit width", RATE: "a rate (per time)",
         NUMBER: "a number"}


@functools.lru_cache(maxsize=1)
def registry() -> pint.UnitRegistry:
    """The module's pint unit registry (built once, on first use)."""
    return pint.UnitRegistry()


def _dims(dimension: str):
    return registry().Quantity(1.0, _PINT_SI[dimension]).dimensionality


def _dim_text(value) -> str:
    """The dimension of a pint quantity or plain number, in words and brackets."""
    d = value.dimensionality if isinstance(value, pint.Quantity) else None
    if d is None or not d:
        return "a number (dimensionless)"
    for key, what in _WHAT.items():
        if key != NUMBER and d == _dims(key):
            return f"{what} ({key})"
    return f"a quantity of dimension {d}"


# ------------------------------------------------------------------------------ the schema
@dataclass(frozen=True)
class Key:
    """One key of the device file.

    ``kind``: "quantity" (a value with a unit), "number" (dimensionless), "choice", "formula" (a
    value or a formula of x with a unit) or "csv" (a path: columns ``columns``).
    ``dimension``: pint's dimensionality text ("[length]", ...), "dimensionless", or None.
    ``default``: as it would be written (None: required if ``required``, else optional, absent).
    ``lo``, ``hi`` (SI) with open or closed ends: the allowed range; ``special``: words allowed
    besides a value ("inf", "auto"); ``choices`` for a choice."""

    section: str
    name: str
    kind: str
    dimension: str | None
    meaning: str
    example: str = ""
    default: str | None = None
    required: bool = False
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = True
    hi_open: bool = True
    choices: tuple = ()
    special: tuple = ()
    columns: tuple = ()

    @property
    def where(self) -> str:
        return f"[{self.section}] {self.name}"

    def range_text(self) -> str:
        """The allowed range in words, SI units."""
        if self.kind == "choice":
            return "one of " + ", ".join(map(repr, self.choices))
        if self.kind == "csv":
            return f"a CSV file with header {','.join(self.columns)}, x from 0 to the length"
        unit = _SI_UNIT.get(self.dimension, "")
        u = f" {unit}" if unit else ""
        lo, hi = self.lo, self.hi
        if lo is None and hi is None:
            text = "finite"
        elif hi is None:
            text = f"{'>' if self.lo_open else '>='} {lo:g}{u}"
        elif lo is None:
            text = f"{'<' if self.hi_open else '<='} {hi:g}{u}"
        else:
            text = f"in {'(' if self.lo_open else '['}{lo:g}, {hi:g}{')' if self.hi_open else ']'}{u}"
        if self.kind == "formula":
            text += " everywhere on the channel"
        if self.special:
            text += " or " + " or ".join(f'"{s}"' for s in self.special)
        return text

    def row(self) -> dict:
        """This key as a row of the key reference."""
        return dict(section=self.section, key=self.name, kind=self.kind, dimension=self.dimension,
                    si_unit=_SI_UNIT.get(self.dimension) if self.dimension else None,
                    default=self.default, required=self.required, range=self.range_text(),
                    meaning=self.meaning, example=self.example)


_LEN_POS = dict(lo=0.0)
#: every key of a device file, in order; :func:`schema` gives them as rows
SCHEMA: tuple[Key, ...] = (
    Key("channel", "length", "quantity", LENGTH, "length from inlet to outlet (2L: the model's L is half of it)",
        "20 mm", required=True, **_LEN_POS),
    Key("channel", "height", "quantity", LENGTH, "undeformed height H, from the rigid wall to the layer's surface",
        "50 um", required=True, **_LEN_POS),
    Key("channel", "width", "quantity", LENGTH, "full span between the side walls (2W: the model's W is half of "
        "it); \"inf\" for the 2D slit", "1 mm", required=True, special=("inf",), **_LEN_POS),
    Key("layer", "E", "quantity", PRESSURE, "Young's modulus of the layer (give two of E, nu, G, K)", "120 kPa",
        **_LEN_POS),
    Key("layer", "nu", "number", NUMBER, "Poisson's ratio of the layer (give two of E, nu, G, K)", "0.49",
        lo=0.0, hi=0.5, lo_open=False, hi_open=True),
    Key("layer", "G", "quantity", PRESSURE, "shear modulus of the layer (give two of E, nu, G, K)", "40 kPa",
        **_LEN_POS),
    Key("layer", "K", "quantity", PRESSURE, "bulk modulus of the layer (give two of E, nu, G, K)", "2 MPa",
        **_LEN_POS),
    Key("layer", "sides", "choice", None, "the layer's side faces at finite width: free, clamped (bonded to the "
        "side walls) or on rollers (no span-wise displacement); not in the slit", "clamped", default="free",
        choices=SIDES),
    Key("layer", "ends", "choice", None, "the layer's end faces at the inlet and outlet: on rollers (no axial "
        "displacement), free or clamped", "rollers", default="rollers", choices=ENDS),
    Key("layer", "thickness", "formula", LENGTH, "a given layer: its undeformed thickness, a value or a formula "
        "of x (predict)", "1 mm", **_LEN_POS),
    Key("layer", "thickness_csv", "csv", None, "a given layer as points (predict), path relative to the device "
        "file", "layer.csv", columns=("x_mm", "thickness_mm")),
    Key("layer", "outlet_thickness", "quantity", LENGTH, "a design's layer thickness at the outlet, which fixes "
        "the design with pressure = \"auto\" (inverse B sets xi = 1 there)", "1 mm", default="0.02 L", **_LEN_POS),
    Key("layer", "min_thickness", "quantity", LENGTH, "thinnest layer that can be made (manufacturing bound)",
        "50 um", **_LEN_POS),
    Key("layer", "max_thickness", "quantity", LENGTH, "thickest layer that can be made (manufacturing bound)",
        "5 mm", **_LEN_POS),
    Key("layer", "max_slope", "number", NUMBER, "steepest thickness slope |dDelta/dx| that can be made "
        "(manufacturing bound)", "1", **_LEN_POS),
    Key("fluid", "viscosity", "quantity", VISCOSITY, "dynamic viscosity mu", "1 mPa s", required=True,
        **_LEN_POS),
    Key("fluid", "density", "quantity", DENSITY, "density rho (enters the Reynolds number)", "1000 kg/m^3",
        default="1000 kg/m^3", **_LEN_POS),
    Key("fluid", "flow_rate", "quantity", FLOW, "total volumetric flow rate Q; in the slit (width = \"inf\") the "
        "flow rate per unit width, [length] ** 2 / [time] (m^2/s)", "20 uL/min", required=True, **_LEN_POS),
    Key("fluid", "slip_length", "formula", LENGTH, "Navier slip length b of the rigid wall, a value or a formula "
        "of x", "0 um", default="0 m", lo=0.0, lo_open=False),
    Key("fluid", "slip_csv", "csv", None, "the slip length as points, path relative to the device file",
        "slip.csv", columns=("x_mm", "slip_um")),
    Key("outlet", "pressure", "quantity", PRESSURE, "outlet (gauge) pressure p0: \"auto\" designs it with the "
        "layer (inverse B); a given layer needs a value", "2 kPa", default="auto", special=("auto",)),
    Key("target", "height", "formula", LENGTH, "target channel height under flow, a value or a formula of x "
        "(x from the inlet)", "50 um * (2 - 0.95 * tanh((x - 10 mm) / 2 mm))", **_LEN_POS),
    Key("target", "csv", "csv", None, "target height as points, path relative to the device file",
        "target.csv", columns=("x_mm", "height_um")),
    Key("target", "bottom_shear_rate", "formula", RATE, "target shear rate on the rigid wall, a value or a formula "
        "of x: the slip is designed for it (inverse C) before the layer", "0.75 1/s", **_LEN_POS),
)
_KEYS = {(k.section, k.name): k for k in SCHEMA}
SECTIONS = tuple(dict.fromkeys(k.section for k in SCHEMA))


def schema() -> tuple[dict, ...]:
    """Every key of the device file as a row: section, key, kind, dimension (pint's), SI unit,
    default, required, range (SI), meaning, example."""
    return tuple(k.row() for k in SCHEMA)


def schema_markdown() -> str:
    """The key reference as a Markdown table (from :func:`schema`)."""
    out = ["| key | dimension | default | range | meaning |", "|---|---|---|---|---|"]
    for r in schema():
        default = "required" if r["required"] else ("-" if r["default"] is None else f'`"{r["default"]}"`')
        dim = r["dimension"] or ("choice" if r["kind"] == "choice" else "path")
        out.append(f"| `[{r['section']}] {r['key']}` | {dim} | {default} | {r['range']} | {r['meaning']} |")
    return "\n".join(out) + "\n"


# ------------------------------------------------------------------------------ expressions
_FUNCS1 = {name: getattr(np, name) for name in
           ("sin", "cos", "tan", "sinh", "cosh", "tanh", "exp", "log", "sqrt", "arctanh", "arctan", "abs")}
_FUNCS2 = {"min": np.minimum, "max": np.maximum}
#: the functions a formula may call (min and max take two arguments of the same dimension)
FUNCTIONS = tuple(_FUNCS1) + tuple(_FUNCS2)
_KEEP_UNITS = ("sqrt", "abs")
_CONSTS = {"pi": math.pi, "e": math.e}
_NONFINITE = ("inf", "infinity", "nan")
_TOKEN = re.compile(r"(?P<space>\s+)|(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)|(?P<name>[^\W\d]\w*)"
                    r"|(?P<op>\*\*|[-+*/^(),])")
_OPS = {ast.Add: "add", ast.Sub: "subtract", ast.Mult: "multiply", ast.Div: "divide", ast.Pow: "raise"}


class _ExprError(ValueError):
    pass


class _Expr:
    """A value or formula of x with units: quantities (a number and its unit, or a unit alone)
    become placeholders, the rest is checked against a whitelist of Python's syntax tree."""

    def __init__(self, text: str, allow_x: bool):
        if len(text) > _MAX_TEXT:
            raise _ExprError(f"longer than {_MAX_TEXT} characters")
        if not text.strip():
            raise _ExprError("empty")
        self.text = text
        self.allow_x = allow_x
        self.quantities: list = []  # pint quantities of the placeholders _q0, _q1, ...
        self.unit_names: dict = {}  # name as written -> pint's name, for messages
        toks = self._tokens(text)
        body = self._group(toks)
        try:
            tree = ast.parse(body, mode="eval")
        except SyntaxError:
            raise _ExprError("cannot be parsed: write * between factors (e.g. 2 * x), and a number before its "
                             "unit (e.g. 10 mm)") from None
        except (RecursionError, MemoryError):
            raise _ExprError("is nested too deeply") from None
        self.tree = tree.body
        self.uses_x = False
        self._check(self.tree)
        si = []
        for q in self.quantities:
            si.append(float(q.to_base_units().magnitude))
        self._si = si

    # -- tokens
    @staticmethod
    def _tokens(text):
        toks, pos = [], 0
        while pos < len(text):
            m = _TOKEN.match(text, pos)
            if m is None:
                raise _ExprError(f"unexpected character {text[pos]!r} at position {pos + 1}")
            if m.lastgroup != "space":
                toks.append((m.lastgroup, m.group()))
            pos = m.end()
        return toks

    def _is_unit(self, toks, i) -> bool:
        if i >= len(toks) or toks[i][0] != "name":
            return False
        name = toks[i][1]
        if name == "x" or name in _CONSTS or name.lower() in _NONFINITE:
            return False
        if (name in _FUNCS1 or name in _FUNCS2) and i + 1 < len(toks) and toks[i + 1][1] == "(":
            return False
        return True

    def _unit(self, name):
        ureg = registry()
        try:
            unit = ureg.Unit(name)
        except (pint.UndefinedUnitError, ValueError, TypeError, AttributeError):
            allowed = "the variable x" if self.allow_x else "no variable (a value, not a formula of x)"
            raise _ExprError(f"unknown name {name!r}: it is not a unit; allowed are {allowed}, pi, e, the functions "
                             f"{', '.join(FUNCTIONS)} and units such as mm, um, kPa, mPa, s, uL, min") from None
        if "[temperature]" in unit.dimensionality:
            raise _ExprError(f"{name!r} is a temperature unit; no key of a device file takes a temperature")
        self.unit_names[name] = str(unit)
        return unit

    @staticmethod
    def _power(toks, j):
        """An exponent after a unit: ** or ^, an optional sign, a number (or one in parentheses)."""
        if j >= len(toks) or toks[j][1] not in ("**", "^"):
            return j, None
        k, sign, paren = j + 1, 1.0, False
        if k < len(toks) and toks[k][1] == "(":
            paren, k = True, k + 1
        if k < len(toks) and toks[k][1] in ("-", "+"):
            sign, k = (-1.0 if toks[k][1] == "-" else 1.0), k + 1
        if k >= len(toks) or toks[k][0] != "num":
            raise _ExprError("a unit's exponent must be a number, e.g. m^3 or s^-1")
        p = sign * float(toks[k][1])
        k += 1
        if paren:
            if k >= len(toks) or toks[k][1] != ")":
                raise _ExprError("unbalanced parentheses in a unit's exponent")
            k += 1
        return k, p

    def _unit_expr(self, toks, i):
        """The unit expression starting at token i: units joined by juxtaposition, * or /, each
        with an optional exponent; "1/s" after a number too. Returns (next index, unit or None)."""
        unit = None
        if (i + 2 < len(toks) and toks[i][0] == "num" and float(toks[i][1]) == 1.0 and toks[i + 1][1] == "/"
                and self._is_unit(toks, i + 2)):
            i, u = self._one_unit(toks, i + 2)
            unit = 1 / u
        elif self._is_unit(toks, i):
            i, unit = self._one_unit(toks, i)
        else:
            return i, None
        while True:
            if self._is_unit(toks, i):
                i, u = self._one_unit(toks, i)
                unit = unit * u
            elif i + 1 < len(toks) and toks[i][1] in ("*", "/") and self._is_unit(toks, i + 1):
                op = toks[i][1]
                i, u = self._one_unit(toks, i + 1)
                unit = unit * u if op == "*" else unit / u
            else:
                return i, unit

    def _one_unit(self, toks, i):
        unit = self._unit(toks[i][1])
        j, p = self._power(toks, i + 1)
        return j, (unit if p is None else unit ** p)

    def _placeholder(self, value, unit):
        ureg = registry()
        self.quantities.append(ureg.Quantity(value, unit))
        return f"_q{len(self.quantities) - 1}"

    def _group(self, toks) -> str:
        out, i = [], 0
        while i < len(toks):
            kind, text = toks[i]
            if kind == "num":
                value = float(text)
                if not math.isfinite(value):
                    raise _ExprError(f"the number {text} is not finite")
                j, unit = self._unit_expr(toks, i + 1)
                out.append(self._placeholder(value, unit) if unit is not None else repr(value))
                i = j
            elif kind == "name":
                if text.lower() in _NONFINITE:
                    raise _ExprError(f"{text!r} is not a finite number")
                if text == "x":
                    if not self.allow_x:
                        raise _ExprError("x is allowed only in a formula (the target height, the thickness, the "
                                         "slip length, the bottom shear rate); this key takes one value")
                    out.append("x")
                    i += 1
                elif text in _CONSTS or not self._is_unit(toks, i):
                    if text not in _CONSTS and text not in _FUNCS1 and text not in _FUNCS2:
                        self._unit(text)  # raises: unknown name
                    out.append(text)
                    i += 1
                else:
                    j, unit = self._unit_expr(toks, i)
                    out.append(self._placeholder(1.0, unit))
                    i = j
            else:
                out.append("**" if text == "^" else text)
                i += 1
        return " ".join(out)

    # -- the whitelist
    def _check(self, node):
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
                raise _ExprError(f"only real numbers are allowed; got {node.value!r}")
        elif isinstance(node, ast.Name):
            if node.id == "x":
                self.uses_x = True
            elif node.id not in _CONSTS and not re.fullmatch(r"_q\d+", node.id):
                raise _ExprError(f"unknown name {node.id!r}")
        elif isinstance(node, ast.BinOp):
            if type(node.op) not in _OPS:
                raise _ExprError(f"operator {type(node.op).__name__} is not allowed; use + - * / **")
            self._check(node.left)
            self._check(node.right)
        elif isinstance(node, ast.UnaryOp):
            if not isinstance(node.op, (ast.UAdd, ast.USub)):
                raise _ExprError(f"operator {type(node.op).__name__} is not allowed")
            self._check(node.operand)
        elif isinstance(node, ast.Call):
            if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
                raise _ExprError(f"only the functions {', '.join(FUNCTIONS)} may be called")
            n = 2 if node.func.id in _FUNCS2 else 1
            if len(node.args) != n or node.keywords or any(isinstance(a, ast.Starred) for a in node.args):
                raise _ExprError(f"{node.func.id} takes exactly {'two arguments' if n == 2 else 'one argument'}")
            for a in node.args:
                self._check(a)
        elif isinstance(node, ast.Tuple):
            raise _ExprError("a comma is allowed only between the two arguments of min or max")
        else:
            raise _ExprError(f"{type(node).__name__} is not allowed")

    def _hint(self) -> str:
        if not self.unit_names:
            return ""
        return " (names read as units here: " + ", ".join(f"{k} = {v}" for k, v in self.unit_names.items()) + ")"

    # -- evaluation with units (the dimension check)
    def eval_units(self, x_m=None):
        ureg = registry()
        env = dict(_CONSTS)
        env.update({f"_q{i}": q for i, q in enumerate(self.quantities)})
        if x_m is not None:
            env["x"] = ureg.Quantity(np.asarray(x_m, dtype=float), "m")
        with np.errstate(all="ignore"):
            return self._eval_q(self.tree, env)

    def _plain(self, v, what):
        if isinstance(v, pint.Quantity):
            if not v.dimensionless:
                raise _ExprError(f"{what} must be dimensionless; got {_dim_text(v)}{self._hint()}")
            return np.asarray(v.to("dimensionless").magnitude, dtype=float) if np.ndim(v.magnitude) else \
                float(v.to("dimensionless").magnitude)
        return v

    def _eval_q(self, node, env):
        if isinstance(node, ast.Constant):
            return float(node.value)
        if isinstance(node, ast.Name):
            return env[node.id]
        if isinstance(node, ast.UnaryOp):
            v = self._eval_q(node.operand, env)
            return -v if isinstance(node.op, ast.USub) else v
        if isinstance(node, ast.BinOp):
            a, b = self._eval_q(node.left, env), self._eval_q(node.right, env)
            if isinstance(node.op, ast.Pow):
                b = self._plain(b, "an exponent")
                if isinstance(a, pint.Quantity) and not a.dimensionless:
                    if np.ndim(b) and not np.all(b == np.ravel(b)[0]):
                        raise _ExprError(f"a quantity with units ({_dim_text(a)}) can only be raised to a "
                                         f"constant power{self._hint()}")
                    return a ** float(np.ravel(b)[0] if np.ndim(b) else b)
                return np.power(self._plain(a, "the base of a power"), b)
            try:
                if isinstance(node.op, ast.Add):
                    return a + b
                if isinstance(node.op, ast.Sub):
                    return a - b
                if isinstance(node.op, ast.Mult):
                    return a * b
                return a / b
            except pint.DimensionalityError:
                raise _ExprError(f"cannot {_OPS[type(node.op)]} {_dim_text(a)} and {_dim_text(b)}"
                                 f"{self._hint()}") from None
        name = node.func.id
        args = [self._eval_q(a, env) for a in node.args]
        if name in _FUNCS2:
            a, b = args
            qa, qb = isinstance(a, pint.Quantity), isinstance(b, pint.Quantity)
            if not qa and not qb:
                return _FUNCS2[name](a, b)
            ureg = registry()
            a = a if qa else ureg.Quantity(a, "dimensionless")
            b = b if qb else ureg.Quantity(b, "dimensionless")
            if a.dimensionality != b.dimensionality:
                raise _ExprError(f"{name} needs two arguments of the same dimension; got {_dim_text(a)} and "
                                 f"{_dim_text(b)}{self._hint()}")
            return ureg.Quantity(_FUNCS2[name](a.magnitude, b.to(a.units).magnitude), a.units)
        (a,) = args
        if name in _KEEP_UNITS and isinstance(a, pint.Quantity):
            return abs(a) if name == "abs" else a ** 0.5
        return _FUNCS1[name](self._plain(a, f"the argument of {name}"))

    # -- evaluation in SI magnitudes (the callables; exact for SI's coherent units)
    def eval_si(self, x_m=None):
        env = dict(_CONSTS)
        env.update({f"_q{i}": v for i, v in enumerate(self._si)})
        if x_m is not None:
            env["x"] = np.asarray(x_m, dtype=float)
        with np.errstate(all="ignore"):
            return self._eval_f(self.tree, env)

    def _eval_f(self, node, env):
        if isinstance(node, ast.Constant):
            return float(node.value)
        if isinstance(node, ast.Name):
            return env[node.id]
        if isinstance(node, ast.UnaryOp):
            v = self._eval_f(node.operand, env)
            return -v if isinstance(node.op, ast.USub) else v
        if isinstance(node, ast.BinOp):
            a, b = self._eval_f(node.left, env), self._eval_f(node.right, env)
            op = type(node.op)
            if op is ast.Add:
                return np.add(a, b)
            if op is ast.Sub:
                return np.subtract(a, b)
            if op is ast.Mult:
                return np.multiply(a, b)
            if op is ast.Div:
                return np.divide(a, b)
            return np.power(a, b)
        args = [self._eval_f(a, env) for a in node.args]
        f = _FUNCS2.get(node.func.id) or _FUNCS1[node.func.id]
        return f(*args)


# ------------------------------------------------------------------------------ checks
@dataclass(frozen=True)
class Check:
    """A physical check before solving: ``value`` against ``limit`` (the limit crossed, else the
    first one that would be); ``severity`` "ok", "warning" or "error" (the model invalid);
    ``accepted``: an error that the caller accepted (``accept=``); ``where_mm``: the position from
    the inlet (mm) where it is worst, if it depends on x; ``message`` says what it means and what
    to change."""

    name: str
    value: float
    limit: float
    severity: str
    message: str
    accepted: bool = False
    where_mm: float | None = None

    def to_dict(self) -> dict:
        return dict(name=self.name, value=_json_float(self.value), limit=_json_float(self.limit),
                    severity=self.severity, accepted=self.accepted, where_mm=self.where_mm, message=self.message)


#: the checks, with their warning and error limits (None: that level does not exist)
CHECKS = {
    "reynolds": dict(warn=0.1, error=1.0, text="reduced Reynolds number (H / x_c) rho q / mu: inertia, which the "
                     "lubrication model neglects"),
    "slenderness": dict(warn=0.1, error=0.3, text="slenderness H / x_c (x_c = length / 10): lubrication needs a "
                        "channel long against its height"),
    "width": dict(warn=None, error=10.0, text="W / H >= 10 (W the half width): the finite-width models' rule"),
    "target_slope": dict(warn=0.05, error=0.2, text="steepest slope |dh/dx| of the target height: lubrication "
                         "needs a slowly varying channel"),
    "target_below_height": dict(warn=None, error=1.0, text="smallest target height over H: a layer pushed by the "
                                "flow bulges outward, a height below H needs suction"),
    "outlet_thickness": dict(warn=None, error=None, text="the outlet thickness that a given outlet pressure implies "
                             "(M H (g_out - 1) / p0), against the manufacturing bounds"),
    "slip": dict(warn=10.0, error=None, text="largest slip length over H: the paper caps slip near 10 H"),
    "layer_bounds": dict(warn=None, error=None, text="a given layer against the manufacturing bounds"),
}


def _json_float(v):
    if v is None:
        return None
    v = float(v)
    if math.isfinite(v):
        return v
    return "inf" if v > 0 else ("-inf" if v < 0 else "nan")


def _level(name, value, *, above=True):
    """(severity, limit) of a value against a check's limits (``above``: large values are bad)."""
    c = CHECKS[name]
    bad = (lambda lim: value > lim) if above else (lambda lim: value < lim * (1 - 1e-12))
    if c["error"] is not None and bad(c["error"]):
        return "error", c["error"]
    if c["warn"] is not None and bad(c["warn"]):
        return "warning", c["warn"]
    return "ok", c["warn"] if c["warn"] is not None else c["error"]


# ------------------------------------------------------------------------------ the device
@dataclass(frozen=True)
class Device:
    """A validated device in SI units, with its model groups and callables.

    Attributes (SI): ``length`` (m, inlet to outlet), ``L`` = length / 2 (the model's half length),
    ``H``, ``width`` (full span, m; inf for the slit), ``W`` = width / 2 (half width; inf),
    ``E``, ``nu``, ``lam``, ``G``, ``M`` = lam + 2 G (Pa), ``mu`` (Pa s), ``rho`` (kg/m^3),
    ``flow_rate`` (m^3/s; m^2/s in the slit, as given), ``q`` (per unit width, m^2/s), ``p0``
    (Pa; None for "auto"), ``sides`` (None in the slit), ``ends``, ``thickness_ref`` (Delta_ref, m:
    the thickness that sets beta; see the module docstring), ``min_thickness``,
    ``max_thickness`` (m or None), ``max_slope`` (or None), ``kappa``; ``system`` (a
    :class:`~ehd_reduced.params.System`) and ``groups`` (its
    :class:`~ehd_reduced.params.Dimensionless`, with p0_bar when p0 is given); ``checks``;
    ``accepted`` (names of the error checks accepted); ``inputs`` (every key that applies, as
    written and in SI: the record); ``written`` (the file's tables as read, overrides applied).

    Callables of the model's x (in [-1/kappa, 1/kappa]): :meth:`target_gap`, :meth:`slip`,
    :meth:`xi`, :meth:`shear_target`; of the distance from the inlet in metres:
    :meth:`target_height`, :meth:`slip_length`, :meth:`thickness`, :meth:`bottom_shear_rate`."""

    source: str
    length: float
    L: float
    H: float
    width: float
    W: float
    E: float
    nu: float
    lam: float
    G: float
    M: float
    mu: float
    rho: float
    flow_rate: float
    q: float
    p0: float | None
    sides: str | None
    ends: str
    thickness_ref: float
    min_thickness: float | None
    max_thickness: float | None
    max_slope: float | None
    kappa: float
    system: System
    groups: Dimensionless
    checks: tuple
    accepted: tuple
    inputs: tuple = field(repr=False, compare=False)
    written: dict = field(repr=False, compare=False)
    _height: Callable | None = field(repr=False, compare=False, default=None)
    _slip: Callable | None = field(repr=False, compare=False, default=None)
    _thickness: Callable | None = field(repr=False, compare=False, default=None)
    _shear: Callable | None = field(repr=False, compare=False, default=None)

    # -- what the device is
    @property
    def dimensionless(self) -> Dimensionless:
        """The dimensionless groups (same as ``groups``)."""
        return self.groups

    @property
    def slit(self) -> bool:
        """True for the 2D slit (width = "inf")."""
        return not math.isfinite(self.width)

    @property
    def width_over_L(self) -> float:
        """W / L (half width over half length): ehd_reduced's ``width`` (inf for the slit)."""
        return self.W / self.L

    @property
    def has_target(self) -> bool:
        return self._height is not None

    @property
    def has_layer(self) -> bool:
        return self._thickness is not None

    @property
    def kind(self) -> str:
        """"design" (a target, no given layer), "predict" (a given layer, no target) or "layer and
        target" (both: the given layer compared with the target)."""
        if self.has_target and not self.has_layer:
            return "design"
        return "predict" if not self.has_target else "layer and target"

    @property
    def has_shear_target(self) -> bool:
        return self._shear is not None

    @property
    def x_c(self) -> float:
        """The model's axial scale kappa L (m)."""
        return self.kappa * self.L

    @property
    def pressure_scale(self) -> float:
        """(kappa / gamma^3) mu q / L^2 (Pa)."""
        return self.system.pressure_scale

    @property
    def shear_scale(self) -> float:
        """q / H^2 (1/s): the model's shear rate unit."""
        return self.q / self.H**2

    @property
    def reynolds(self) -> float:
        """rho q / mu."""
        return self.rho * self.q / self.mu

    @property
    def reduced_reynolds(self) -> float:
        """(gamma / kappa) rho q / mu = (H / x_c) Re."""
        return self.system.reynolds

    @property
    def warnings(self) -> tuple:
        """The checks that are warnings, and the errors accepted."""
        return tuple(c for c in self.checks if c.severity == "warning" or c.accepted)

    # -- coordinates
    def x_model(self, x_inlet_m):
        """The model's x for a distance from the inlet in metres: (x^ - L) / (kappa L)."""
        return (np.asarray(x_inlet_m, dtype=float) - self.L) / (self.kappa * self.L)

    def x_inlet(self, x):
        """The distance from the inlet (m) of the model's x: L (1 + kappa x)."""
        return self.L * (1.0 + self.kappa * np.asarray(x, dtype=float))

    # -- physical callables (x from the inlet, m)
    def target_height(self, x_m):
        """Target height (m) at x from the inlet (m); None without a target."""
        return None if self._height is None else _as_array(self._height(x_m), x_m)

    def slip_length(self, x_m):
        """Slip length b (m) at x from the inlet (m)."""
        return _as_array(self._slip(x_m), x_m)

    def thickness(self, x_m):
        """A given layer's thickness (m) at x from the inlet (m); None without a given layer."""
        return None if self._thickness is None else _as_array(self._thickness(x_m), x_m)

    def bottom_shear_rate(self, x_m):
        """Target shear rate on the rigid wall (1/s); None without one."""
        return None if self._shear is None else _as_array(self._shear(x_m), x_m)

    # -- the model's callables (the model's x)
    def target_gap(self, x):
        """The target gap h / H at the model's x (the ``gap`` of inverse B); None without a target."""
        return None if self._height is None else self.target_height(self.x_inlet(x)) / self.H

    def slip(self, x):
        """b / H at the model's x (the ``b_over_H`` of the solvers)."""
        return self.slip_length(self.x_inlet(x)) / self.H

    def xi(self, x):
        """A given layer's xi = Delta / Delta_ref at the model's x (max 1); None without one."""
        return None if self._thickness is None else self.thickness(self.x_inlet(x)) / self.thickness_ref

    def shear_target(self, x):
        """The bottom-shear target of inverse C, gamma_dot H^2 / q, at the model's x; None without one."""
        return None if self._shear is None else self.bottom_shear_rate(self.x_inlet(x)) / self.shear_scale

    @property
    def slip_input(self):
        """b / H for the solvers: a number where the slip length is one value, else :meth:`slip`."""
        c = getattr(self._slip, "value", None)
        return self.slip if c is None else c / self.H

    @property
    def xi_input(self):
        """A given layer's xi for the solvers: 1.0 for a uniform layer (one value), else :meth:`xi`;
        None without a given layer."""
        if self._thickness is None:
            return None
        c = getattr(self._thickness, "value", None)
        return self.xi if c is None else c / self.thickness_ref

    def layer(self, model: str = "auto"):
        """The layer as :class:`ehd_reduced.layer_models.Layer` (nu, ends, width = W / L, sides)."""
        from .layer_models import Layer
        return Layer(nu=self.nu, ends=self.ends, width=self.width_over_L, sides=self.sides, model=model)

    # -- the record
    def record(self) -> dict:
        """JSON-ready: every input as written and in SI, what follows from them, the
        dimensionless groups and the checks (for design.json)."""
        inputs: dict = {}
        for e in self.inputs:
            inputs.setdefault(e["section"], {})[e["key"]] = {k: v for k, v in e.items() if k not in ("section", "key")}
        g = self.groups
        return dict(
            source=self.source,
            kind=self.kind,
            inputs=inputs,
            derived=dict(E_Pa=self.E, nu=self.nu, L_m=self.L, W_m=_json_float(self.W),
                         width_over_L=_json_float(self.width_over_L),
                         x_c_m=self.x_c, q_m2_per_s=self.q, lambda_Pa=self.lam, G_Pa=self.G, M_Pa=self.M,
                         thickness_ref_m=self.thickness_ref, pressure_scale_Pa=self.pressure_scale,
                         deflection_scale_m=g.phi0 * self.L, shear_scale_per_s=self.shear_scale,
                         outlet_pressure_Pa=self.p0, reynolds=self.reynolds, reduced_reynolds=self.reduced_reynolds),
            groups=dict(gamma=g.gamma, kappa=g.kappa, beta=g.beta, phi0=g.phi0, p0_bar=g.p0_bar,
                        width=_json_float(self.width_over_L)),
            checks=[c.to_dict() for c in self.checks],
            accepted=list(self.accepted),
            warnings=[c.name for c in self.warnings],
        )


class _Constant:
    """A formula without x: its value everywhere (``value``, SI)."""

    def __init__(self, value):
        self.value = value

    def __call__(self, x):
        return np.full(np.shape(x), self.value)


def _as_array(v, x):
    return np.broadcast_to(np.asarray(v, dtype=float), np.shape(x)).copy()


# ------------------------------------------------------------------------------ reading
class _Reader:
    """Reads one section's keys by the schema and records each input for the record."""

    def __init__(self, source, section, table, overridden, base_dir, entries):
        self.source, self.section, self.table = source, section, dict(table)
        self.overridden, self.base_dir, self.entries = overridden, base_dir, entries

    def where(self, name) -> str:
        extra = " (given as an override)" if (self.section, name) in self.overridden else ""
        return f"{self.source}: [{self.section}] {name}{extra}"

    def fail(self, name, msg):
        raise DeviceError(f"{self.where(name)}{' ' if msg.startswith('= ') else ': '}{msg}")

    def bad(self, key: Key, raw, problem, dimension=None):
        dim = dimension or key.dimension
        example = "1e-7 m^2/s" if dim == FLOW_SLIT else key.example
        ex = f', e.g. "{example}"' if example else ""
        what = _WHAT.get(dim, "a value")
        dims = f" ({dim})" if dim and dim != NUMBER else ""
        self.fail(key.name, f"= {raw!r}: {problem}; expected {what}{dims}{ex}, {_range(key, dim)}")

    def has(self, name) -> bool:
        return name in self.table

    def record(self, key: Key, written, default: bool, **info):
        self.entries.append(dict(section=key.section, key=key.name, as_written=written, default=default, **info))

    def raw(self, key: Key):
        if key.name in self.table:
            return self.table.pop(key.name), False
        if key.required:
            self.fail(key.name, f"is required: {_WHAT.get(key.dimension, 'a value')}"
                      f"{f' ({key.dimension})' if key.dimension and key.dimension != NUMBER else ''}"
                      f"{f', e.g. {key.example!r}' if key.example else ''}")
        return key.default, True

    # -- kinds
    def quantity(self, name, dimension=None, *, default_si=None):
        """A value with a unit (or the key's special words); returns float SI, a special word,
        or None (absent, no default)."""
        key = _KEYS[(self.section, name)]
        dim = dimension or key.dimension
        raw, defaulted = self.raw(key)
        if raw is None:
            return None
        if defaulted and default_si is not None:
            self.record(key, raw, True, si=default_si, unit=_SI_UNIT[dim])
            return default_si
        if isinstance(raw, str) and raw.strip() in key.special:
            self.record(key, raw, defaulted, si=raw.strip(), unit=_SI_UNIT[dim])
            return raw.strip()
        value = self._scalar(key, raw, dim)
        self.record(key, raw, defaulted, si=value, unit=_SI_UNIT[dim])
        return value

    def number(self, name):
        key = _KEYS[(self.section, name)]
        raw, defaulted = self.raw(key)
        if raw is None:
            return None
        value = self._scalar(key, raw, NUMBER)
        self.record(key, raw, defaulted, si=value, unit="")
        return value

    def choice(self, name, *, forbid=None):
        key = _KEYS[(self.section, name)]
        if forbid and key.name in self.table:
            self.fail(name, f"= {self.table[key.name]!r}: {forbid}")
        raw, defaulted = self.raw(key)
        if raw is None or forbid:
            return None
        if not isinstance(raw, str) or raw not in key.choices:
            self.fail(name, f"= {raw!r}: must be one of {', '.join(map(repr, key.choices))}")
        self.record(key, raw, defaulted, si=raw, unit=None)
        return raw

    def _scalar(self, key, raw, dim):
        if isinstance(raw, bool) or not isinstance(raw, (str, int, float)):
            self.bad(key, raw, "must be a string with a number and its unit", dim)
        if isinstance(raw, (int, float)):
            if dim != NUMBER:
                self.bad(key, raw, "a number without a unit", dim)
            value = float(raw)
        else:
            try:
                e = _Expr(raw, allow_x=False)
                res = e.eval_units()
            except _ExprError as exc:
                self.bad(key, raw, str(exc), dim)
            if np.ndim(getattr(res, "magnitude", res)):
                self.bad(key, raw, "must be one value", dim)
            if dim == NUMBER:
                if isinstance(res, pint.Quantity) and not res.dimensionless:
                    self.bad(key, raw, f"has a unit: it is {_dim_text(res)}{e._hint()}", dim)
                value = float(res.to("dimensionless").magnitude if isinstance(res, pint.Quantity) else res)
            else:
                if not isinstance(res, pint.Quantity) or res.dimensionless:
                    self.bad(key, raw, "a number without a unit", dim)
                if res.dimensionality != _dims(dim):
                    self.bad(key, raw, f"wrong dimension: it is {_dim_text(res)}{e._hint()}", dim)
                value = float(res.to_base_units().magnitude)
        if not math.isfinite(value):
            self.bad(key, raw, "not a finite number", dim)
        if not _in_range(key, value):
            self.bad(key, raw, f"out of range: {value:g}{(' ' + _SI_UNIT[dim]) if _SI_UNIT[dim] else ''}", dim)
        return value

    def formula(self, name, grid_m):
        """A value or formula of x with the key's dimension, in range on the grid; returns a
        callable of x from the inlet (m) giving SI values, or None (absent)."""
        key = _KEYS[(self.section, name)]
        raw, defaulted = self.raw(key)
        if raw is None:
            return None
        if isinstance(raw, bool) or not isinstance(raw, str):
            if isinstance(raw, (int, float)) and not isinstance(raw, bool):
                self.bad(key, raw, "a number without a unit")
            self.bad(key, raw, "must be a string: a value with its unit or a formula of x")
        try:
            e = _Expr(raw, allow_x=True)
            res = e.eval_units(grid_m)
        except _ExprError as exc:
            self.bad(key, raw, str(exc))
        if not isinstance(res, pint.Quantity) or res.dimensionless:
            self.bad(key, raw, "a number without a unit" if not e.uses_x else
                     f"not {_WHAT[key.dimension]}: it is dimensionless{e._hint()}")
        if res.dimensionality != _dims(key.dimension):
            self.bad(key, raw, f"wrong dimension: it is {_dim_text(res)}{e._hint()}")
        vals = np.broadcast_to(np.asarray(res.to_base_units().magnitude, dtype=float), np.shape(grid_m))
        self._range_on_grid(key, raw, vals, grid_m)
        func = e.eval_si if e.uses_x else _Constant(float(np.ravel(vals)[0]))
        unit = _SI_UNIT[key.dimension]
        self.record(key, raw, defaulted, unit=unit, formula=e.uses_x,
                    si=None if e.uses_x else float(np.ravel(vals)[0]),
                    min=float(vals.min()), max=float(vals.max()), at_inlet=float(vals[0]), at_outlet=float(vals[-1]))
        return func

    def _range_on_grid(self, key, raw, vals, grid_m):
        unit = _SI_UNIT[key.dimension]
        bad = ~np.isfinite(vals)
        if np.any(bad):
            i = int(np.flatnonzero(bad)[0])
            self.bad(key, raw, f"not finite at x = {1e3 * grid_m[i]:.6g} mm ({vals[i]!r})")
        ok = _in_range_array(key, vals)
        if not np.all(ok):
            i = int(np.flatnonzero(~ok)[0])
            self.bad(key, raw, f"out of range at x = {1e3 * grid_m[i]:.6g} mm: {vals[i]:.4g} {unit}")

    def csv(self, name, length_m, value_dim=LENGTH):
        """A CSV of points (x from the inlet, value): checked; returns a PCHIP callable of x (m) in SI."""
        key = _KEYS[(self.section, name)]
        raw, defaulted = self.raw(key)
        if raw is None:
            return None
        if not isinstance(raw, str) or not raw.strip():
            self.fail(name, f"= {raw!r}: must be a path to a CSV file with header {','.join(key.columns)}")
        path = Path(raw)
        if not path.is_absolute():
            path = (Path.cwd() if (self.section, name) in self.overridden else self.base_dir) / path
        where = f"{self.where(name)} = {raw!r}: {path}"
        from ._io import read_points
        factors, rows = read_points(path, where, value=key.columns[1].rsplit("_", 1)[0],
                                    zero_ok=name == "slip_csv", error=DeviceError,
                                    check_header=lambda h: self._columns(where, key, h, value_dim))
        xs = [a * factors[0] for _, a, _ in rows]
        vs = [b * factors[1] for _, _, b in rows]
        tol = 1e-6 * length_m
        if xs[0] > tol or xs[-1] < length_m - tol:
            raise DeviceError(f"{where}: x must cover the channel from the inlet, 0, to the outlet, "
                              f"{1e3 * length_m:g} mm (x is measured from the inlet); got {1e3 * xs[0]:g} to "
                              f"{1e3 * xs[-1]:g} mm")
        from scipy.interpolate import PchipInterpolator
        xa, va = np.array(xs), np.array(vs)
        interp = PchipInterpolator(xa, va, extrapolate=True)
        self.record(key, raw, defaulted, unit=_SI_UNIT[value_dim], path=str(path), points=len(xs),
                    min=float(va.min()), max=float(va.max()))
        return lambda x: interp(np.asarray(x, dtype=float))

    @staticmethod
    def _columns(where, key, header, value_dim):
        want = key.columns
        names = [c.rsplit("_", 1) for c in header]
        if len(header) != 2 or any(len(p) != 2 for p in names) or (names[0][0], names[1][0]) != (
                want[0].rsplit("_", 1)[0], want[1].rsplit("_", 1)[0]):
            raise DeviceError(f"{where}: the first line must be the header {','.join(want)} (any length unit after "
                              f"the underscore, e.g. x_um); got {','.join(header)!r}")
        ureg = registry()
        factors = []
        for (qname, unit), dim in zip(names, (LENGTH, value_dim)):
            try:
                u = ureg.Quantity(1.0, unit)
            except Exception:
                raise DeviceError(f"{where}: header {','.join(header)!r}: {unit!r} is not a unit") from None
            if u.dimensionality != _dims(dim):
                raise DeviceError(f"{where}: header {','.join(header)!r}: {qname} needs {_WHAT[dim]} unit ({dim}); "
                                  f"{unit!r} is {_dim_text(u)}")
            factors.append(float(u.to_base_units().magnitude))
        return factors

    def done(self):
        for name in self.table:
            allowed = [k.name for k in SCHEMA if k.section == self.section]
            self.fail(name, f"unknown key {name!r}; the keys of [{self.section}] are {', '.join(allowed)}")


def _in_range(key: Key, v: float) -> bool:
    if key.lo is not None and (v <= key.lo if key.lo_open else v < key.lo):
        return False
    if key.hi is not None and (v >= key.hi if key.hi_open else v > key.hi):
        return False
    return True


def _in_range_array(key: Key, v):
    ok = np.ones(v.shape, dtype=bool)
    if key.lo is not None:
        ok &= (v > key.lo) if key.lo_open else (v >= key.lo)
    if key.hi is not None:
        ok &= (v < key.hi) if key.hi_open else (v <= key.hi)
    return ok


def _range(key: Key, dim) -> str:
    if dim != key.dimension:
        key = Key(key.section, key.name, key.kind, dim, "", lo=key.lo, hi=key.hi, lo_open=key.lo_open,
                  hi_open=key.hi_open, special=key.special)
    return key.range_text()


# ------------------------------------------------------------------------------ loading
def load(path, accept=(), overrides=None) -> Device:
    """Read and validate a device file (TOML). ``accept``: names of checks (:data:`CHECKS`) whose
    errors are accepted (recorded, not raised). ``overrides``: {"section.key": value as it would
    be written, or None to remove it}, applied before validation (e.g. a command line's
    ``--layer layer.csv`` as {"layer.thickness_csv": "layer.csv", "outlet.pressure": "2 kPa"}; an
    override's relative path is taken from the current directory). Raises DeviceError (a
    ValueError) naming the file and key, DeviceCheckError for a check that fails."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise DeviceError(f"{path}: cannot read device file: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise DeviceError(f"{path}: not a UTF-8 text file (byte {exc.start}): a device file is TOML") from None
    return loads(text, source=str(path), base_dir=path.parent, accept=accept, overrides=overrides)


def loads(text: str, source: str = "<string>", base_dir=None, accept=(), overrides=None) -> Device:
    """Validate a device given as TOML text; ``source`` names it in messages, ``base_dir`` is where
    its relative CSV paths are read from (default: the current directory)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DeviceError(f"{source}: not valid TOML: {exc}") from None
    return from_dict(data, source=source, base_dir=base_dir, accept=accept, overrides=overrides)


def _apply_overrides(data, overrides, source):
    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in data.items()}
    done = set()
    for dotted, value in (overrides or {}).items():
        if not isinstance(dotted, str) or dotted.count(".") != 1:
            raise DeviceError(f"{source}: override {dotted!r}: must be 'section.key'")
        section, name = dotted.split(".")
        if (section, name) not in _KEYS:
            raise DeviceError(f"{source}: override {dotted!r}: unknown key; the keys are "
                              f"{', '.join(f'{k.section}.{k.name}' for k in SCHEMA)}")
        table = data.setdefault(section, {})
        if not isinstance(table, dict):
            raise DeviceError(f"{source}: {section} must be a section [{section}]")
        if value is None:
            table.pop(name, None)
        else:
            table[name] = str(value) if isinstance(value, Path) else value
        done.add((section, name))
    return data, done


def from_dict(data: dict[str, Any], source: str = "<dict>", base_dir=None, accept=(), overrides=None) -> Device:
    """Validate a device given as a dict of sections (as tomllib returns); see :func:`load`."""
    accept = _accept(accept)
    data, overridden = _apply_overrides(data, overrides, source)
    base_dir = Path.cwd() if base_dir is None else Path(base_dir)
    for name, table in data.items():
        if name not in SECTIONS:
            raise DeviceError(f"{source}: unknown section [{name}]; the sections are "
                              f"{', '.join(f'[{s}]' for s in SECTIONS)}")
        if not isinstance(table, dict):
            raise DeviceError(f"{source}: {name} must be a section [{name}]; got {table!r}")
    for name in ("channel", "layer", "fluid"):
        if name not in data:
            raise DeviceError(f"{source}: section [{name}] is required")
    entries: list = []
    sect = {s: _Reader(source, s, data.get(s, {}), overridden, base_dir, entries) for s in SECTIONS}

    # [channel]
    r = sect["channel"]
    length = r.quantity("length")
    H = r.quantity("height")
    width = r.quantity("width")
    r.done()
    L = length / 2.0
    slit = width == "inf"
    width = math.inf if slit else width
    W = width / 2.0
    if H >= L:
        r.fail("height", f"= {data['channel']['height']!r}: must be less than half the length ({L:g} m, the "
               "model's L) for a slender channel")
    grid = np.linspace(0.0, length, N_GRID)

    # [fluid]
    r = sect["fluid"]
    mu = r.quantity("viscosity")
    rho = r.quantity("density")
    fkey = _KEYS[("fluid", "flow_rate")]
    if r.has("flow_rate") and slit:
        raw = r.table["flow_rate"]
        if isinstance(raw, str) and _dim_of(raw) == _dims(FLOW):
            r.bad(fkey, raw, "a total flow rate ([length] ** 3 / [time]) for the slit (width = \"inf\"), which has "
                  "no width to divide it by: give the flow rate per unit width, or a finite width", FLOW_SLIT)
    elif r.has("flow_rate"):
        raw = r.table["flow_rate"]
        if isinstance(raw, str) and _dim_of(raw) == _dims(FLOW_SLIT):
            r.bad(fkey, raw, "a flow rate per unit width ([length] ** 2 / [time]) for a channel of finite width: "
                  "give the total flow rate (e.g. \"20 uL/min\"), or width = \"inf\" for the slit", FLOW)
    flow_rate = r.quantity("flow_rate", FLOW_SLIT if slit else FLOW)
    q = flow_rate if slit else flow_rate / width
    if r.has("slip_length") and r.has("slip_csv"):
        r.fail("slip_csv", "give the slip as slip_length or slip_csv, not both")
    slip_csv = r.csv("slip_csv", length) if r.has("slip_csv") else None
    slip = slip_csv if slip_csv is not None else r.formula("slip_length", grid)
    r.done()

    # [layer]
    r = sect["layer"]
    E, nu = _moduli(r)
    lam, G = lame(E, nu)
    M = lam + 2.0 * G
    sides = r.choice("sides", forbid="the 2D slit (width = \"inf\") has no side faces: give a finite width or "
                     "leave sides out" if slit else None)
    ends = r.choice("ends")
    lo_t = r.quantity("min_thickness")
    hi_t = r.quantity("max_thickness")
    if lo_t is not None and hi_t is not None and lo_t >= hi_t:
        r.fail("min_thickness", f"= {data['layer']['min_thickness']!r}: must be below max_thickness = "
               f"{data['layer']['max_thickness']!r}")
    max_slope = r.number("max_slope")
    if r.has("thickness") and r.has("thickness_csv"):
        r.fail("thickness_csv", "give the layer as thickness or thickness_csv, not both")
    thickness = r.csv("thickness_csv", length) if r.has("thickness_csv") else r.formula("thickness", grid)
    if thickness is not None and r.has("outlet_thickness"):
        r.fail("outlet_thickness", "applies to a design; a given layer (thickness) has its own outlet thickness")
    outlet_given = r.has("outlet_thickness")
    default_out = float(np.clip(BETA_REF * L, lo_t if lo_t is not None else -np.inf,
                                hi_t if hi_t is not None else np.inf))
    t_out = r.quantity("outlet_thickness", default_si=default_out) if thickness is None else None
    if outlet_given:
        for bound, name, bad in ((lo_t, "min_thickness", lambda a, b: a < b), (hi_t, "max_thickness",
                                                                              lambda a, b: a > b)):
            if bound is not None and bad(t_out, bound):
                r.fail("outlet_thickness", f"= {data['layer']['outlet_thickness']!r}: outside the manufacturing "
                       f"bounds ({name} = {data['layer'][name]!r})")
    r.done()

    # [outlet]
    r = sect["outlet"]
    p0 = r.quantity("pressure")
    p0 = None if p0 == "auto" else p0
    r.done()
    if outlet_given and p0 is not None:
        raise DeviceError(f"{source}: [layer] outlet_thickness goes with [outlet] pressure = \"auto\": a given "
                          f"outlet pressure ({data['outlet']['pressure']!r}) fixes the outlet thickness itself "
                          "(M H (g_out - 1) / p0); give one of the two")

    # [target]
    r = sect["target"]
    has_target_section = "target" in data
    if r.has("height") and r.has("csv"):
        r.fail("csv", "give the target as height or csv, not both")
    height = r.csv("csv", length) if r.has("csv") else r.formula("height", grid)
    shear = r.formula("bottom_shear_rate", grid)
    r.done()
    if has_target_section and height is None:
        raise DeviceError(f"{source}: [target]: give the target height: height (a value or a formula of x) or csv")
    if height is None and thickness is None:
        raise DeviceError(f"{source}: nothing to do: give a [target] height or csv (to design the layer), or a given "
                          f"layer, [layer] thickness or thickness_csv (to predict the height it gives)")
    if shear is not None:
        if thickness is not None:
            raise DeviceError(f"{source}: [target] bottom_shear_rate: designs the slip and then the layer; it does "
                              "not go with a given layer ([layer] thickness)")
        if slip_csv is not None or getattr(slip, "value", None) != 0.0:
            raise DeviceError(f"{source}: [target] bottom_shear_rate: the slip is designed for the shear rate; leave "
                              "[fluid] slip_length and slip_csv out")
    if thickness is not None and p0 is None:
        raise DeviceError(f"{source}: [outlet] pressure = \"auto\" designs the outlet pressure with the layer; a "
                          "given layer ([layer] thickness) needs the outlet pressure's value, e.g. \"2 kPa\"")

    # the reference thickness
    if thickness is not None:
        t_grid = np.asarray(thickness(grid), dtype=float)
        t_ref = float(t_grid.max())
    elif p0 is not None:
        g_out = float(height(np.array([length]))[0]) / H
        if abs(g_out - 1.0) < 1e-12 or p0 == 0.0:
            raise DeviceError(f"{source}: [outlet] pressure = {data['outlet']['pressure']!r} with a target height "
                              f"at the outlet of {g_out:g} H: the layer at the outlet would need Delta = M H (g_out "
                              "- 1) / p0, which is 0 or undefined; change the pressure or the target, or use \"auto\"")
        t_ref = M * H * (g_out - 1.0) / p0
        if t_ref <= 0:
            raise DeviceError(f"{source}: [outlet] pressure = {data['outlet']['pressure']!r}: with the target "
                              f"height at the outlet {g_out:g} H the outlet layer would be negative (Delta = M H "
                              f"(g_out - 1) / p0 = {t_ref:g} m): a height {'above' if g_out > 1 else 'below'} H needs "
                              f"a {'positive' if g_out > 1 else 'negative'} outlet pressure; or use \"auto\"")
    else:
        g_out = float(height(np.array([length]))[0]) / H
        if abs(g_out - 1.0) < 1e-12:
            raise DeviceError(f"{source}: [target]: the target height at the outlet equals the undeformed height H: "
                              "inverse B needs the layer deflected at the outlet (a height other than H there)")
        t_ref = t_out

    system = System(L=L, H=H, Delta_max=t_ref, E=E, nu=nu, mu=mu, rho=rho, Q=q, kappa=KAPPA, p0=p0)
    groups = system.dimensionless()

    checks = _checks(grid=grid, L=L, H=H, W=W, slit=slit, q=q, mu=mu, rho=rho, height=height, slip=slip,
                     thickness=thickness, p0=p0, t_ref=t_ref, lo_t=lo_t, hi_t=hi_t, max_slope=max_slope)
    checks, accepted = _apply_accept(checks, accept, source)
    return Device(source=source, length=length, L=L, H=H, width=width, W=W, E=E, nu=nu, lam=lam, G=G, M=M, mu=mu,
                  rho=rho, flow_rate=flow_rate, q=q, p0=p0, sides=sides if not slit else None, ends=ends,
                  thickness_ref=t_ref, min_thickness=lo_t, max_thickness=hi_t, max_slope=max_slope, kappa=KAPPA,
                  system=system, groups=groups, checks=checks, accepted=accepted, inputs=tuple(entries),
                  written={k: dict(v) for k, v in data.items()}, _height=height, _slip=slip,
                  _thickness=thickness, _shear=shear)


def _dim_of(raw):
    try:
        res = _Expr(raw, allow_x=False).eval_units()
    except _ExprError:
        return None
    return res.dimensionality if isinstance(res, pint.Quantity) else None


def _moduli(r: _Reader):
    """E and nu from any two of E, nu, G, K."""
    given = [n for n in ("E", "nu", "G", "K") if r.has(n)]
    if len(given) != 2:
        r.fail("E" if "E" not in given else given[-1],
               f"give exactly two of E, nu, G, K (the layer's elastic constants, e.g. E and nu); got "
               f"{', '.join(given) if given else 'none'}")
    vals = {n: (r.number(n) if n == "nu" else r.quantity(n)) for n in given}
    a, b = given
    raw = {n: _written(r, n) for n in given}
    if "nu" in vals:
        nu = vals["nu"]
        other = a if b == "nu" else b
        E = {"E": lambda v: v, "G": lambda v: 2 * v * (1 + nu), "K": lambda v: 3 * v * (1 - 2 * nu)}[other](vals[other])
        if E <= 0:
            r.fail(other, f"with nu = {nu!r} gives a Young's modulus {E:g} Pa: not > 0")
        return E, nu
    if set(given) == {"E", "G"}:
        E, G = vals["E"], vals["G"]
        nu = E / (2 * G) - 1
    elif set(given) == {"E", "K"}:
        E, K = vals["E"], vals["K"]
        nu = (3 * K - E) / (6 * K)
    else:
        G, K = vals["G"], vals["K"]
        E = 9 * K * G / (3 * K + G)
        nu = (3 * K - 2 * G) / (2 * (3 * K + G))
    if not 0.0 <= nu < 0.5:
        r.fail(a, f"= {raw[a]!r} with {b} = {raw[b]!r}: gives Poisson's ratio nu = {nu:.6g}, outside [0, 0.5) "
               f"(the layer's elastic constants must be those of a stable, compressible solid)")
    return E, nu


def _written(r: _Reader, name):
    for e in r.entries:
        if e["section"] == r.section and e["key"] == name:
            return e["as_written"]
    return None


def _accept(accept):
    if isinstance(accept, str):
        accept = (accept,)
    accept = tuple(accept)
    for a in accept:
        if a not in CHECKS:
            raise DeviceError(f"accept: unknown check {a!r}; the checks are {', '.join(CHECKS)}")
    return accept


def _apply_accept(checks, accept, source):
    out, errors = [], []
    for c in checks:
        if c.severity == "error" and c.name in accept:
            c = Check(c.name, c.value, c.limit, c.severity, c.message + " (accepted)", True, c.where_mm)
        elif c.severity == "error":
            errors.append(c)
        out.append(c)
    if errors:
        raise DeviceCheckError(f"{source}: outside the model's validity: " + "; ".join(
            f"{c.name}: {c.message}" for c in errors) + "; to go on anyway, accept it by name (accept="
            f"{tuple(c.name for c in errors)!r})", out, tuple(c.name for c in errors))
    return tuple(out), tuple(c.name for c in out if c.accepted)


def _checks(*, grid, L, H, W, slit, q, mu, rho, height, slip, thickness, p0, t_ref, lo_t, hi_t, max_slope):
    x_c = KAPPA * L
    out = []
    mm = 1e3 * grid

    # inertia
    re_red = (H / x_c) * rho * q / mu
    sev, lim = _level("reynolds", re_red)
    out.append(Check("reynolds", re_red, lim, sev, {
        "ok": f"reduced Reynolds number (H / x_c) rho q / mu = {re_red:.3g} <= {lim:g}: inertia negligible",
        "warning": f"reduced Reynolds number {re_red:.3g} > {lim:g}: inertia, which the lubrication model neglects, "
                   "changes the pressure by about that fraction; lower the flow rate or the height",
        "error": f"reduced Reynolds number {re_red:.3g} > {lim:g}: inertia dominates and the lubrication model does "
                 "not hold; lower the flow rate or the height (the 3D reference, ehd3d, has inertia)"}[sev]))

    # lubrication: slenderness
    s = H / x_c
    sev, lim = _level("slenderness", s)
    out.append(Check("slenderness", s, lim, sev, {
        "ok": f"H / x_c = {s:.3g} <= {lim:g} (x_c = length / 10 = {1e3 * x_c:.4g} mm): slender",
        "warning": f"H / x_c = {s:.3g} > {lim:g} (x_c = length / 10 = {1e3 * x_c:.4g} mm): lubrication errors of "
                   f"order (H / x_c)^2 = {s * s:.2g}; a longer channel or a lower height makes them smaller",
        "error": f"H / x_c = {s:.3g} > {lim:g} (x_c = length / 10 = {1e3 * x_c:.4g} mm): the channel is not slender "
                 "and lubrication does not hold; lengthen the channel or lower the height"}[sev]))

    # width rule
    if slit:
        out.append(Check("width", math.inf, CHECKS["width"]["error"], "ok", "the 2D slit (width = \"inf\")"))
    else:
        wh = W / H
        sev, lim = _level("width", wh, above=False)
        out.append(Check("width", wh, lim, sev, (
            f"W / H = {wh:.4g} >= {lim:g} (W = width / 2 = {1e3 * W:.4g} mm)" if sev == "ok" else
            f"W / H = {wh:.4g} < {lim:g} (W = width / 2 = {1e3 * W:.4g} mm): the finite-width models (a film "
            f"between side walls, corrected at the walls) need W >= 10 H; widen the channel to at least "
            f"{1e3 * 20 * H:.4g} mm or lower the height")))

    if height is not None:
        h = np.asarray(height(grid), dtype=float)
        slope = np.abs(np.gradient(h, grid))
        i = int(np.argmax(slope))
        sv = float(slope[i])
        sev, lim = _level("target_slope", sv)
        out.append(Check("target_slope", sv, lim, sev, (
            f"target slope |dh/dx| <= {sv:.3g} (at x = {mm[i]:.4g} mm)" if sev == "ok" else
            f"target slope |dh/dx| = {sv:.3g} > {lim:g} at x = {mm[i]:.4g} mm: lubrication needs a slowly varying "
            "channel; spread the target's change over a longer distance"), where_mm=float(mm[i])))
        g = h / H
        j = int(np.argmin(g))
        gmin = float(g[j])
        sev = "ok" if gmin > 1.0 else "error"
        out.append(Check("target_below_height", gmin, 1.0, sev, (
            f"target height >= {gmin:.4g} H everywhere: above the undeformed height" if sev == "ok" else
            f"the target height is {gmin:.4g} H at x = {mm[j]:.4g} mm, at or below the undeformed height H = "
            f"{1e6 * H:.4g} um: a layer pushed by the flow only bulges outward, a height at or below H needs suction; "
            "raise the target above H (or make the channel lower)"), where_mm=float(mm[j])))
        if p0 is not None and thickness is None:
            sev, lim, msg = "ok", None, f"outlet thickness M H (g_out - 1) / p0 = {1e3 * t_ref:.4g} mm"
            if hi_t is not None and t_ref > hi_t:
                sev, lim = "error", hi_t
                msg = (f"the outlet pressure gives an outlet layer of {1e3 * t_ref:.4g} mm (M H (g_out - 1) / p0), "
                       f"above max_thickness = {1e3 * hi_t:.4g} mm by {1e3 * (t_ref - hi_t):.4g} mm; raise the outlet "
                       "pressure, or use \"auto\"")
            elif lo_t is not None and t_ref < lo_t:
                sev, lim = "error", lo_t
                msg = (f"the outlet pressure gives an outlet layer of {1e3 * t_ref:.4g} mm (M H (g_out - 1) / p0), "
                       f"below min_thickness = {1e3 * lo_t:.4g} mm by {1e3 * (lo_t - t_ref):.4g} mm; lower the outlet "
                       "pressure, or use \"auto\"")
            if lim is None:
                lim = hi_t if hi_t is not None else (lo_t if lo_t is not None else math.inf)
            out.append(Check("outlet_thickness", t_ref, lim, sev, msg, where_mm=float(mm[-1])))

    b = np.asarray(slip(grid), dtype=float) / H
    k = int(np.argmax(b))
    bmax = float(b[k])
    sev, lim = _level("slip", bmax)
    out.append(Check("slip", bmax, lim, sev, (
        f"slip length <= {bmax:.3g} H" if sev == "ok" else
        f"slip length {bmax:.3g} H at x = {mm[k]:.4g} mm, above 10 H (the paper caps slip near 10 H; patterned "
        "surfaces give less)"), where_mm=float(mm[k])))

    if thickness is not None and (lo_t is not None or hi_t is not None or max_slope is not None):
        t = np.asarray(thickness(grid), dtype=float)
        msgs = []
        if hi_t is not None and t.max() > hi_t:
            i = int(np.argmax(t))
            msgs.append(f"{1e3 * t[i]:.4g} mm at x = {mm[i]:.4g} mm, above max_thickness = {1e3 * hi_t:.4g} mm")
        if lo_t is not None and t.min() < lo_t:
            i = int(np.argmin(t))
            msgs.append(f"{1e3 * t[i]:.4g} mm at x = {mm[i]:.4g} mm, below min_thickness = {1e3 * lo_t:.4g} mm")
        if max_slope is not None:
            sl = np.abs(np.gradient(t, grid))
            i = int(np.argmax(sl))
            if sl[i] > max_slope:
                msgs.append(f"slope {sl[i]:.3g} at x = {mm[i]:.4g} mm, above max_slope = {max_slope:g}")
        out.append(Check("layer_bounds", float(len(msgs)), 0.0, "warning" if msgs else "ok",
                         ("the given layer is outside the manufacturing bounds: " + "; ".join(msgs)) if msgs else
                         "the given layer is within the manufacturing bounds"))
    return tuple(out)
