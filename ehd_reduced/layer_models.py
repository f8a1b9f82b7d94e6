"""One front for the reduced layer models: a layer described once, validated in one place, and
the model that holds chosen for it from the layer map's data.

The models (:data:`MODELS`, cheapest first; ``solve`` keywords of today's
:func:`ehd_reduced.solve` in :attr:`Model.solve`):

* ``winkler``: the paper's layer, u = Delta p / (lambda + 2 G) (``layer="winkler"``);
* ``plane-strain``: the layer as plane-strain elasticity with its ends: the 2D slit
  (``width=inf``), or a finite width with the layer's sides on rollers, where the layer is plane
  strain across the span (``layer="extended"``);
* ``product``: finite width, free or clamped sides: the plane-strain response along x times the
  cross-section's shape across, the film averaged across the width (``film="averaged"``);
* ``product-span``: the same layer with the film's Reynolds equation across the span
  (``film="span"``);
* ``layer-3d``: the layer as one 3D body with the span film (``layer_3d=(nx, ny, nz)``, default
  40 x 2 x 14 cells).

A :class:`Layer` holds the physics (nu, ends, width, sides) and the model choice (``"auto"``, the
default, or a model's name); :meth:`Layer.__post_init__` is the one validation: every message
names the option and its range or choices, and a combination that does not apply is refused
(sides in the slit, a finite-width model in the slit, the plane-strain model at finite width
unless the sides are on rollers, the product layer on side rollers, cells for any model but the
3D layer, end conditions for the Winkler layer, which has none). :func:`check_width` is the
width rule (W >= 10 H), which needs the channel's gamma.

The rule (:func:`choose`). The expected error of a model for a layer is taken from the layer map
(docs/layer-map.csv, ``ehd3d layer-map``; shipped as ``ehd_reduced/data/layer_map.json`` by
:func:`build_table`, with provenance): max |gap - gap_3D| / max gap_3D on the midplane against
the map's references (2D fine level; 3D medium level with the Reynolds film, whose own
discretisation error is about 0.3-1 % of the max gap and is not in the number). The map's points
fall in classes that do not mix: the slit (axes nu and Delta_max / x_c) and each side condition at
finite width (axes nu, Delta_max / x_c and Delta_max / W). On each axis the coordinate is
-ln(1 - 2 nu) (the incompressibility that sets Pi = (Delta_max / x_c)^2 / (1 - 2 nu)),
ln(Delta_max / x_c) and ln(Delta_max / W). The map is a nested grid: nu levels; for each, its
Delta_max / x_c levels; for each of those, a row of Delta_max / W values. The envelope at a query
is the max of the model's errors over the points that bracket it, level by level (the levels at
or just below and above it in nu, in each of those the thickness levels bracketing it, in each
of those rows the two Delta_max / W points bracketing it): never below any of them, and the
point itself where the query is a map point. Where a coordinate lies outside the map's range on
an axis, the nearest edge's points are taken and multiplied by the margin for that axis and
direction: the largest factor by which the model's error changes in one step of the map along
that axis, in that direction, over the class (at least 1), raised to the number of map steps
(the class's median step along the axis) the query lies beyond the edge; the reason says
"extrapolated" and names the axis. The layer on side rollers at finite width has no map points:
its layer is the slit's plane-strain layer across the span, so the Winkler and plane-strain
models take the slit's envelope and the 3D layer the larger of the free and clamped sides'
envelopes, times the largest margin of the class they come from, marked extrapolated. Ends other
than rollers have no map points at all and no neighbouring class: the model is chosen as for
ends on rollers among the models that have end conditions, and its expected error is not
estimated (None); the reason says so.

``auto`` picks the cheapest model (cost rank from the map's measured solve times) whose expected
error is at most :data:`THRESHOLD` (1 % of the max gap); where none is, the one with the
smallest expected error, and the reason says that no model is expected within 1 % and by how
much the chosen one may miss. A named model gets its expected error and reason too (and which
model auto would pick).

The 3D layer's cells. The map measured the 3D layer at its default mesh, 40 x 2 x 14 cells, and
only there: its expected error is that mesh's (a measured error, its own mesh error included),
and auto keeps that mesh. A Layer may name other cells for model "layer-3d"; the expected error
stated is still the default mesh's, and the reason says it was not measured at those cells.
Where the free side faces are tall against the width, two cells through the thickness are
coarse: the cell study (``python3 -m ehd3d.layer_map_cells``, docs/layer-3d-cells.csv, shipped
in the table) re-solved the reduced 3D layer alone on the map's free-sides points with 2, 4 and 8
cells through the thickness; a choice of the 3D layer at the nearest studied point (same sides
and nu, Delta_max / W within a factor 1.5) carries that point's gap change from 2 to 8 cells
(``Choice.mesh_change``, and in the reason) as an estimate of the 3D layer's own mesh error,
never as an error against a 3D reference. (On the map, where that change is largest,
Delta_max / W >= 1.8 with free sides, the product layer has the smaller measured error and auto
picks it or the span film, never the 3D layer.)

Command line: ``python3 -m ehd_reduced.layer_models build docs/layer-map.csv
ehd_reduced/data/layer_map.json [--cells docs/layer-3d-cells.csv]`` (regenerate the data),
``... table`` (the table of the README and of the user guide's layer models section),
``... choose --nu 0.49 --width 0.1 --sides free --beta-over-kappa 0.9 --kappa 0.2``.

numpy only; no import of the solvers (they import this module).
"""
from __future__ import annotations

import argparse
import csv
import datetime
import hashlib
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import _validate as v
from . import cmdline

__all__ = ["THRESHOLD", "DEFAULT_CELLS", "MODELS", "MODEL_NAMES", "CHOICES", "ENDS", "SIDES", "Model", "Layer",
           "Choice", "SERIES_KEYS", "check_width", "choose", "expected_error", "solve_keywords", "build_table", "load_table",
           "check_table", "markdown_table", "map_choices", "without", "DATA_PATH", "LEVEL_TOL"]

#: a model "holds" where its expected error is at most this fraction of the max gap
THRESHOLD = 0.01
#: a query within this distance of a map level on an axis's coordinate (ln of Delta_max / x_c or
#: Delta_max / W, -ln(1 - 2 nu)) is taken at that level: 1 % in the ratios, so that a thickness
#: rounded in its third digit (0.919 for the map's 0.9194) is the map's point, not a bracket
#: reaching to the next level
LEVEL_TOL = 0.01
#: the 3D layer's cells (nx, ny, nz) as the layer map measured it (ehd_reduced.extended's default)
DEFAULT_CELLS = (40, 2, 14)
from .names import ENDS, SIDES  # noqa: E402  (spelled once)
DATA_PATH = Path(__file__).resolve().parent / "data" / "layer_map.json"
FORMAT = 1
#: the map's classes: the slit and the side conditions at finite width with points in the map
MAP_CLASSES = ("slit", "free", "clamped")
_AXES = {"slit": ("nu", "thickness"), "free": ("nu", "thickness", "delta_over_W"),
         "clamped": ("nu", "thickness", "delta_over_W")}
_AXIS_TEXT = {"nu": "nu", "thickness": "Delta_max / x_c", "delta_over_W": "Delta_max / W"}


@dataclass(frozen=True)
class Model:
    """One reduced layer model: its name, cost rank (0 = cheapest: the order of the layer map's
    median solve times, set from the shipped table at import; Winkler, not timed there, first),
    where it applies (the layer classes: "slit", and the side conditions "free", "clamped",
    "rollers" at finite width), the layer map's error column, and the method keywords it stands
    for (``layer_3d`` with the default cells). Where the tools keep its results: ``gap_column``,
    the column of its midplane gap in ``ehd3d run``'s gap_midplane.csv, and ``series``, the key
    its numbers have in ``ehd3d validate``'s summary.json (``diff_max<suffix>``,
    ``<series>_time_s``); the plane-strain and product layers share the extended model's
    (``ehd3d run`` solves the one that applies)."""

    name: str
    rank: int
    applies: tuple
    column: str
    solve: dict
    text: str
    gap_column: str
    series: str
    has_ends: bool = True

    @property
    def film(self) -> str | None:
        """The film at finite width ("averaged" or "span"), None for the Winkler layer."""
        return self.solve.get("film")


#: the summary keys of each series in ehd3d validate's summary.json: (error, solve time)
SERIES_KEYS = {"reduced": ("diff_max", "reduced_time_s"), "extended": ("diff_max_extended", "extended_time_s"),
               "span": ("diff_max_span", "span_time_s"), "layer_3d": ("diff_max_3d", "layer_3d_time_s")}


MODELS = {m.name: m for m in (
    Model("winkler", 0, ("slit", "free", "clamped", "rollers"), "error_winkler", dict(layer="winkler"),
          "the paper's layer, u = Delta p / (lambda + 2 G)", "gap_reduced", "reduced", has_ends=False),
    Model("plane-strain", 1, ("slit", "rollers"), "error_extended", dict(layer="extended", film="averaged"),
          "plane-strain elasticity of the layer with its ends (the slit, or side rollers)", "gap_extended",
          "extended"),
    Model("product", 2, ("free", "clamped"), "error_extended", dict(layer="extended", film="averaged"),
          "the plane-strain layer times the cross-section's shape, the film averaged across the width",
          "gap_extended", "extended"),
    Model("product-span", 3, ("free", "clamped"), "error_extended_span", dict(layer="extended", film="span"),
          "the product layer with the film's Reynolds equation across the span", "gap_extended_span", "span"),
    Model("layer-3d", 4, ("free", "clamped", "rollers"), "error_extended_3d",
          dict(layer="extended", film="span", layer_3d=DEFAULT_CELLS),
          "the layer as one 3D elastic body with the span film", "gap_extended_3d", "layer_3d"),
)}
MODEL_NAMES = tuple(MODELS)
CHOICES = ("auto",) + MODEL_NAMES
_TIME_COLUMN = {"plane-strain": ("extended_ms",), "product": ("extended_ms",),
                "product-span": ("extended_ms", "extended_span_ms"), "layer-3d": ("extended_3d_ms",)}


def _choices(names):
    return ", ".join(map(repr, names))


def _cls(width, sides):
    return "slit" if not math.isfinite(width) else sides


# ------------------------------------------------------------------------------- validation
def check_width(width, gamma):
    """The width rule of the finite-width models: W >= 10 H (width / gamma >= 10), the film of a
    wide channel with its side walls corrected; the slit (inf) passes. Returns width."""
    width = float(width)
    gamma = v.positive("gamma", gamma)
    if math.isfinite(width) and width / gamma < 10.0:
        raise ValueError(f"width (W / L) must be at least 10 gamma = {10 * gamma:.3g} (W >= 10 H: the film of a "
                         f"wide channel, side walls corrected); got {width!r} (W = {width / gamma:.3g} H)")
    return width


def _check_cells(cells):
    bad = (isinstance(cells, (str, bytes)) or not hasattr(cells, "__len__") or len(cells) != 3
           or not all(isinstance(n, (int, np.integer)) and not isinstance(n, bool) and 1 <= n <= 400 for n in cells))
    if bad:
        raise ValueError(f"cells (the 3D layer's cells along x, through the thickness, across the half-width) must "
                         f"be three integers (nx, ny, nz) in [1, 400]; got {cells!r}")
    return tuple(int(n) for n in cells)


@dataclass(frozen=True)
class Layer:
    """A layer, described once: its physics and the model choice.

    Every check is here (:meth:`__post_init__`); a ValueError names the option.

    Parameters
    ----------
    nu : Poisson's ratio, in [0, 0.5) (required).
    ends : the layer's ends x = +-L: "rollers" (default), "free" or "clamped".
    width : W / L, the channel's half-width over L, > 0; math.inf (default) is the 2D slit.
    sides : at finite width, the layer's side faces: "free" (the default there), "clamped" or
        "rollers"; not given in the slit (None).
    model : "auto" (default: :func:`choose` picks), or one of :data:`MODEL_NAMES`.
    cells : the 3D layer's (nx, ny, nz), model "layer-3d" only (default: :data:`DEFAULT_CELLS`).
    beta : max Delta / L, the layer's largest thickness over L, > 0; optional here (the front's
        calls take it as a keyword too, inverse B as the design's thickness).
    """

    nu: float
    ends: str = "rollers"
    width: float = math.inf
    sides: str | None = None
    model: str = "auto"
    cells: tuple | None = None
    beta: float | None = None

    def __post_init__(self):
        if self.nu is None:
            raise ValueError("nu (the layer's Poisson ratio) is required: a number in [0, 0.5)")
        nu = v.in_range("nu", self.nu, 0.0, 0.5, hi_open=True)
        if not isinstance(self.ends, str) or self.ends not in ENDS:
            raise ValueError(f"ends must be one of {_choices(ENDS)}; got {self.ends!r}")
        try:
            width = float(self.width)
        except (TypeError, ValueError):
            width = math.nan
        if isinstance(self.width, bool) or not width > 0:
            raise ValueError(f"width (W / L, the channel's half-width over L) must be > 0, or inf for the 2D slit; "
                             f"got {self.width!r}")
        finite = math.isfinite(width)
        sides = self.sides
        if not finite and sides is not None:
            raise ValueError(f"sides does not apply to the 2D slit (width=inf has no side faces); got "
                             f"sides={sides!r}: give a finite width or leave sides out")
        if finite:
            sides = "free" if sides is None else sides
            if not isinstance(sides, str) or sides not in SIDES:
                raise ValueError(f"sides must be one of {_choices(SIDES)}; got {sides!r}")
        if not isinstance(self.model, str) or self.model not in CHOICES:
            raise ValueError(f"model must be one of {_choices(CHOICES)}; got {self.model!r}")
        cls = _cls(width, sides)
        if self.model != "auto":
            m = MODELS[self.model]
            if cls not in m.applies:
                raise ValueError(_not_applicable(m, cls, sides))
            if not m.has_ends and self.ends != "rollers":
                raise ValueError(f"ends={self.ends!r} does not apply to model={m.name!r}: the Winkler layer has no "
                                 "end condition (it is the local limit of a layer on end rollers); use 'auto' or an "
                                 "extended model")
        cells = self.cells
        if cells is not None:
            if self.model != "layer-3d":
                raise ValueError(f"cells (the 3D layer's mesh) apply only to model='layer-3d'; got "
                                 f"model={self.model!r} (auto chooses the 3D layer's cells itself)")
            cells = _check_cells(cells)
        object.__setattr__(self, "nu", nu)
        object.__setattr__(self, "width", width)
        object.__setattr__(self, "sides", sides)
        object.__setattr__(self, "cells", cells)
        if self.beta is not None:
            object.__setattr__(self, "beta", v.positive("beta", self.beta))

    @property
    def layer_class(self) -> str:
        """"slit" or the side condition at finite width."""
        return _cls(self.width, self.sides)


def _not_applicable(m, cls, sides):
    if cls == "slit":
        return (f"model={m.name!r} does not apply to the 2D slit (width=inf): it is a finite-width model; in the "
                f"slit use 'plane-strain', 'winkler' or 'auto'")
    if m.name == "plane-strain":
        return (f"model='plane-strain' does not apply at finite width with sides={sides!r}: the plane-strain layer "
                f"is the slit's, or the finite-width layer on side rollers; use 'product', 'product-span', "
                f"'layer-3d' or 'auto' (or sides='rollers')")
    return (f"model={m.name!r} does not apply with sides='rollers': on side rollers the finite-width layer is plane "
            f"strain across the span (model='plane-strain'), with nothing for the cross-section or the span film "
            f"to resolve; use 'plane-strain', 'layer-3d' or 'auto'")


# ------------------------------------------------------------------------------- the data
def _sha256(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _num(text):
    text = (text or "").strip()
    return None if text == "" else float(text)


def _coords(nu, thickness, dw=None):
    """The axes' coordinates: -ln(1 - 2 nu), ln(Delta_max / x_c), ln(Delta_max / W)."""
    out = {"nu": -math.log(1.0 - 2.0 * nu), "thickness": math.log(thickness)}
    if dw is not None:
        out["delta_over_W"] = math.log(dw)
    return out


def _read_map(csv_path):
    points = []
    with open(csv_path, newline="") as fh:
        for r in csv.DictReader(fh):
            width = float(r["width"])
            finite = math.isfinite(width)
            cls = r["sides"] if finite else "slit"
            if cls not in MAP_CLASSES:
                raise ValueError(f"{csv_path}: point {r['point']}: sides {r['sides']!r} is not one of the map's classes")
            errors = {}
            for name, m in MODELS.items():
                if cls not in m.applies:
                    continue
                e = _num(r.get(m.column))
                if e is not None:
                    errors[name] = e
            ms = {}
            for name, cols in _TIME_COLUMN.items():
                if cls in MODELS[name].applies:
                    vals = [_num(r.get(c)) for c in cols]
                    if all(x is not None for x in vals):
                        ms[name] = sum(vals)
            points.append(dict(point=r["point"], cls=cls, level=r["level"], nu=float(r["nu"]),
                               width=width if finite else None,
                               thickness=float(r["beta_over_kappa"]),
                               delta_over_W=float(r["delta_over_W"]) if finite else None,
                               errors=errors, ms=ms))
    return points


def _read_cells(csv_path):
    """The 3D layer's thickness-cell study (ehd3d.layer_map_cells): per point, the max change of
    the midplane gap from each ny to the finest, relative to the max gap."""
    out = {}
    with open(csv_path, newline="") as fh:
        for r in csv.DictReader(fh):
            p = out.setdefault(r["point"], dict(point=r["point"], cls=r["sides"], nu=float(r["nu"]),
                                                width=float(r["width"]), thickness=float(r["beta_over_kappa"]),
                                                delta_over_W=float(r["delta_over_W"]),
                                                cells=[int(r["nx"]), None, int(r["nz"])],
                                                finest_ny=int(r["finest_ny"]), change={}))
            p["change"][str(int(r["ny"]))] = float(r["change_vs_finest"])
    return list(out.values())


def _rows(points, cls):
    """The nested grid of a class: {nu level: {thickness level: [points sorted by Delta_max / W]}}."""
    grid = {}
    for p in points:
        if p["cls"] != cls:
            continue
        c = _coords(p["nu"], p["thickness"], p["delta_over_W"])
        grid.setdefault(c["nu"], {}).setdefault(c["thickness"], []).append(p)
    for by_t in grid.values():
        for row in by_t.values():
            row.sort(key=lambda q: q["delta_over_W"] or 0.0)
    return grid


def _steps(points, cls, model):
    """One-step pairs of the map along each axis: {axis: [(lower point, upper point, step)]}."""
    grid = _rows(points, cls)
    out = {a: [] for a in _AXES[cls]}
    nus = sorted(grid)
    for nu in nus:
        ts = sorted(grid[nu])
        for t in ts:
            row = [p for p in grid[nu][t] if model in p["errors"]]
            if "delta_over_W" in out:
                for a, b in zip(row, row[1:]):
                    out["delta_over_W"].append((a, b, math.log(b["delta_over_W"] / a["delta_over_W"])))
        for t0, t1 in zip(ts, ts[1:]):  # along the thickness: the same nu and W / L
            for a in grid[nu][t0]:
                for b in grid[nu][t1]:
                    if a["width"] == b["width"] and model in a["errors"] and model in b["errors"]:
                        out["thickness"].append((a, b, t1 - t0))
    for n0, n1 in zip(nus, nus[1:]):  # along nu: the same thickness rank and W / L
        t0s, t1s = sorted(grid[n0]), sorted(grid[n1])
        for i in range(min(len(t0s), len(t1s))):
            for a in grid[n0][t0s[i]]:
                for b in grid[n1][t1s[i]]:
                    if a["width"] == b["width"] and model in a["errors"] and model in b["errors"]:
                        out["nu"].append((a, b, n1 - n0))
    return out


def _margins(points):
    """{class: {model: {axis: {"below": m, "above": m, "step": median step, "from": [points]}}}}:
    the largest factor of the model's error in one map step along the axis in that direction."""
    out = {}
    for cls in MAP_CLASSES:
        for name, m in MODELS.items():
            if cls not in m.applies:
                continue
            steps = _steps(points, cls, name)
            rec = {}
            for axis, pairs in steps.items():
                if not pairs:
                    continue
                below = max(pairs, key=lambda ab: ab[0]["errors"][name] / ab[1]["errors"][name])
                above = max(pairs, key=lambda ab: ab[1]["errors"][name] / ab[0]["errors"][name])
                rec[axis] = dict(
                    below=max(1.0, below[0]["errors"][name] / below[1]["errors"][name]),
                    below_from=[below[1]["point"], below[0]["point"]],
                    above=max(1.0, above[1]["errors"][name] / above[0]["errors"][name]),
                    above_from=[above[0]["point"], above[1]["point"]],
                    step=float(np.median([s for *_, s in pairs])))
            out.setdefault(cls, {})[name] = rec
    return out


def _costs(points):
    out = {}
    for name in MODELS:
        vals = [p["ms"][name] for p in points if name in p["ms"]]
        out[name] = dict(median_ms=float(np.median(vals)) if vals else None, n=len(vals),
                         columns=list(_TIME_COLUMN.get(name, ())))
    out["winkler"]["note"] = ("not timed in the map (the paper's ODE, about 1 ms: the bench in docs/verification.md); "
                              "the cheapest by construction")
    out["product-span"]["note"] = ("extended_ms + extended_span_ms: the span film starts from the product solve "
                                   "(the map's extended_span_ms alone reuses the cross-sections)")
    return out


def level_errors(summary_path) -> dict:
    """The 3D/2D reference's own discretisation error per class and level, from the validation's
    Richardson extrapolation (ehd3d validate's summary.json): {"slit" (its 2D scenes) or "finite"
    (its 3D scenes): {level: (error, scene, scenes)}}, error the largest max |gap_level - gap_ext|
    / max gap_ext over that class's scenes at that level, scene where it is, scenes how many."""
    summary = json.loads(Path(summary_path).read_text())
    vals = {}
    for r in summary["results"]:
        if "gap_ext" not in r or "level_errors" not in r:
            continue
        cls = "slit" if r["scene"].endswith("-2d") else "finite"
        scale = max(abs(g) for g in r["gap_ext"])
        for level, e in r["level_errors"].items():
            vals.setdefault(cls, {}).setdefault(level, []).append((e / scale, r["scene"]))
    return {cls: {lv: (*max(v), len(v)) for lv, v in levels.items()} for cls, levels in vals.items()}


def _read_reference_error(summary_path):
    """The map's references' own discretisation error, per class ("slit": the 2D references at the
    fine level; "finite": the 3D ones at the medium level): :func:`level_errors` at those levels."""
    errs = level_errors(summary_path)
    res = {}
    for cls, level in (("slit", "fine"), ("finite", "medium")):
        if level in errs.get(cls, {}):
            e, scene, n = errs[cls][level]
            res[cls] = dict(error=e, scene=scene, level=level, scenes=n)
    return res


def build_table(csv_path, cells_csv=None, validation=None) -> dict:
    """The rule's data from the layer map's CSV (and optionally the 3D layer's cell study):
    its points (class, coordinates, each model's error), the margins and the models' measured
    costs, with provenance (path, sha256, git commit, date, what the errors are measured
    against). Deterministic in the CSV's content but for ``provenance["date"]`` and
    ``["git_commit"]``."""
    csv_path = Path(csv_path)
    points = _read_map(csv_path)
    if not points:
        raise ValueError(f"{csv_path}: no points")
    try:
        from ._io import git_commit
        commit = git_commit()
    except Exception:  # provenance only
        commit = None
    prov = dict(csv=_rel(csv_path), sha256=_sha256(csv_path), git_commit=commit,
                date=datetime.datetime.now(datetime.timezone.utc).replace(microsecond=0).isoformat(),
                generated_by=(f"python3 -m ehd_reduced.layer_models build {_rel(csv_path)} ehd_reduced/data/layer_map.json"
                              + ("" if cells_csv is None else f" --cells {_rel(cells_csv)}")),
                made_by="python3 -m ehd3d layer-map (ehd3d/layer_map.py)",
                measured_against=("max |gap - gap_3D| / max gap_3D on the midplane z = 0, against the map's "
                                  "references: the 2D coupled solve at the fine level, the 3D coupled solve at the "
                                  "medium level with the Reynolds film (its own discretisation error about 0.3-1 % "
                                  "of the max gap, not included); the 3D layer at 40 x 2 x 14 cells"))
    table = dict(format=FORMAT, provenance=prov, points=points, margins=_margins(points), costs=_costs(points))
    if validation is not None:
        validation = Path(validation)
        prov["generated_by"] += f" --validation {_rel(validation)}"
        table["reference_error"] = dict(
            summary=_rel(validation), sha256=_sha256(validation), made_by="python3 -m ehd3d validate",
            what=("the map's references' own discretisation error: the largest max |gap_level - gap_ext| / max "
                  "gap_ext of the validation's scenes of the class at the references' level, gap_ext the Richardson "
                  "extrapolation of the coarse, medium and fine levels"),
            classes=_read_reference_error(validation))
    if cells_csv is not None:
        cells_csv = Path(cells_csv)
        table["layer_3d_cells"] = dict(
            csv=_rel(cells_csv), sha256=_sha256(cells_csv), made_by="python3 -m ehd3d.layer_map_cells",
            what=("max change of the reduced 3D layer's midplane gap from ny cells through the thickness to the "
                  "finest ny, relative to the max gap: the 3D layer's own mesh sensitivity, not an error against a "
                  "3D reference"),
            points=_read_cells(cells_csv))
    return table


def _rel(path):
    """``path`` relative to the checkout that holds it (the nearest directory above it with a
    pyproject.toml), so that the provenance does not depend on where the package is installed
    (a test in a virtual environment reads the checkout's CSV)."""
    path = Path(path).resolve()
    for root in path.parents:
        if (root / "pyproject.toml").is_file():
            return str(path.relative_to(root))
    return str(path)


_TABLE = None


def load_table() -> dict:
    """The shipped table (``ehd_reduced/data/layer_map.json``), read once."""
    global _TABLE
    if _TABLE is None:
        try:
            from importlib import resources
            text = resources.files(__package__).joinpath("data/layer_map.json").read_text()
        except (ModuleNotFoundError, FileNotFoundError, AttributeError, TypeError):
            text = DATA_PATH.read_text()
        table = json.loads(text)
        if table.get("format") != FORMAT:
            raise RuntimeError(f"ehd_reduced/data/layer_map.json: format {table.get('format')!r}, expected {FORMAT}")
        _TABLE = table
    return _TABLE


def check_table(csv_path, table=None):
    """Raise RuntimeError if the table was not generated from this CSV (its sha256 differs)."""
    table = load_table() if table is None else table
    sha = _sha256(csv_path)
    if table["provenance"]["sha256"] != sha:
        raise RuntimeError(f"{csv_path} (sha256 {sha[:12]}...) is not the CSV the layer models' table was built from "
                           f"({table['provenance']['sha256'][:12]}...): regenerate it with python3 -m "
                           f"ehd_reduced.layer_models build {csv_path} ehd_reduced/data/layer_map.json")


def without(table, point):
    """The table rebuilt without one map point (its margins too): for leave-one-out checks."""
    points = [p for p in table["points"] if p["point"] != point]
    if len(points) == len(table["points"]):
        raise KeyError(point)
    out = dict(table, points=points, margins=_margins(points))
    return out


# ------------------------------------------------------------------------------- the rule
@dataclass(frozen=True)
class Choice:
    """The model used and why: ``model`` (a name of :data:`MODELS`), ``reason`` (one sentence or
    two), ``expected_error`` (fraction of the max gap; None where the map gives no estimate),
    ``cells`` (the 3D layer's, else None), ``holds`` (expected within :data:`THRESHOLD`),
    ``extrapolated`` (outside the map's range), ``basis`` (the map points the estimate is the max
    of), ``alternatives`` (each applicable model's expected error), ``mesh_change`` (the 3D layer's
    gap change from 2 to the finest cells through the thickness at the nearest studied map point,
    an estimate, or None)."""

    model: str
    reason: str
    expected_error: float | None
    cells: tuple | None = None
    holds: bool = False
    extrapolated: bool = False
    basis: tuple = ()
    alternatives: dict = field(default_factory=dict)
    mesh_change: float | None = None
    reference_error: float | None = None

    @property
    def bound(self) -> float | None:
        """The expected error against the exact solution: ``expected_error`` (against the map's
        references) plus the references' own discretisation error; None where either is unknown."""
        if self.expected_error is None or self.reference_error is None:
            return None
        return self.expected_error + self.reference_error

    def record(self) -> dict:
        """The result's ``layer_model`` entries: model, reason, expected_error (and the rest)."""
        return dict(model=self.model, reason=self.reason, expected_error=self.expected_error,
                    reference_error=self.reference_error, bound=self.bound,
                    cells=None if self.cells is None else list(self.cells), holds=self.holds,
                    extrapolated=self.extrapolated, basis=list(self.basis), alternatives=dict(self.alternatives),
                    mesh_change=self.mesh_change)


def _bracket(levels, q, tol=LEVEL_TOL):
    """(the levels bracketing q, None or ("below"|"above", distance)) of sorted levels."""
    if q < levels[0] - tol:
        return [levels[0]], ("below", levels[0] - q)
    if q > levels[-1] + tol:
        return [levels[-1]], ("above", q - levels[-1])
    near = min(levels, key=lambda lv: abs(lv - q))
    if abs(near - q) <= tol:
        return [near], None
    i = int(np.searchsorted(levels, q))
    return [levels[i - 1], levels[i]], None


def _factor(margins, axis, ext):
    """(the margin factor, text) for an extrapolation ext = (direction, distance) along axis."""
    rec = margins.get(axis)
    direction, dist = ext
    if rec is None:
        return 1.0, ""
    n = max(1, math.ceil(dist / rec["step"] - 1e-9)) if rec["step"] > 0 else 1
    m = rec[direction]
    return m ** n, (f"{_AXIS_TEXT[axis]} {direction} the map's range, x {m:.3g}" + (f"^{n}" if n > 1 else "")
                    + f" (the largest change of the error in one map step that way, {n} step{'s' if n > 1 else ''})")


def _envelope(table, cls, model, q):
    """(value, basis point names, extrapolation notes) of a model in a map class at coordinates q."""
    grid = _rows([p for p in table["points"] if model in p["errors"]], cls)
    if not grid:
        return None, (), []
    margins = table["margins"].get(cls, {}).get(model, {})
    best, basis, notes = -1.0, [], []
    nus, ext_nu = _bracket(sorted(grid), q["nu"])
    f_nu, t_nu = (1.0, "") if ext_nu is None else _factor(margins, "nu", ext_nu)
    for nu in nus:
        ts, ext_t = _bracket(sorted(grid[nu]), q["thickness"])
        f_t, t_t = (1.0, "") if ext_t is None else _factor(margins, "thickness", ext_t)
        for t in ts:
            row = grid[nu][t]
            f_d, t_d = 1.0, ""
            if "delta_over_W" in q:
                ds = [math.log(p["delta_over_W"]) for p in row]
                sel, ext_d = _bracket(ds, q["delta_over_W"])
                pts = [p for p, d in zip(row, ds) if d in sel]
                if ext_d is not None:
                    f_d, t_d = _factor(margins, "delta_over_W", ext_d)
            else:
                pts = row
            for p in pts:
                val = p["errors"][model] * f_nu * f_t * f_d
                basis.append(p["point"])
                best = max(best, val)
            notes += [t for t in (t_nu, t_t, t_d) if t]
    return best, tuple(dict.fromkeys(basis)), list(dict.fromkeys(notes))


def _max_margin(table, cls, model):
    recs = table["margins"].get(cls, {}).get(model, {})
    return max([1.0] + [r[d] for r in recs.values() for d in ("below", "above")])


def _estimate(table, layer, model, q):
    """(value, basis, notes) for a model on a layer's coordinates q (ends taken as rollers)."""
    cls = layer.layer_class
    if cls in MAP_CLASSES:
        return _envelope(table, cls, model, q)
    # side rollers at finite width: no map points; the slit's plane-strain layer, or for the 3D
    # layer the larger of the free and clamped sides' envelopes, times the class's largest margin
    if model in ("winkler", "plane-strain"):
        qs = {k: q[k] for k in ("nu", "thickness")}
        val, basis, notes = _envelope(table, "slit", model, qs)
        m = _max_margin(table, "slit", model)
        return val * m, basis, notes + [f"side rollers have no map points: the slit's plane-strain layer, x {m:.3g}"]
    out = []
    for side in ("free", "clamped"):
        val, basis, notes = _envelope(table, side, model, q)
        m = _max_margin(table, side, model)
        out.append((val * m, basis, notes + [f"side rollers have no map points: the larger of the free and clamped "
                                             f"sides' estimates, x {m:.3g}"]))
    return max(out, key=lambda o: o[0])


def _query(layer, beta_over_kappa, kappa):
    t = v.positive("beta_over_kappa", beta_over_kappa)
    if math.isfinite(layer.width):
        if kappa is None:
            raise ValueError("kappa (x_c / L) is required at finite width: Delta_max / W = (beta / kappa) kappa / "
                             "width")
        kappa = v.kappa(kappa)
        dw = t * kappa / layer.width
        return _coords(layer.nu, t, dw), dw
    return _coords(layer.nu, t), None


def expected_error(model, layer, beta_over_kappa, kappa=None, *, table=None):
    """(expected error or None, basis, notes) of a named model on a layer (its ``model`` field
    aside): the rule of the module docstring."""
    table = load_table() if table is None else table
    m = MODELS[model]
    if layer.layer_class not in m.applies:
        raise ValueError(_not_applicable(m, layer.layer_class, layer.sides))
    q, _ = _query(layer, beta_over_kappa, kappa)
    val, basis, notes = _estimate(table, layer, model, q)
    if layer.ends != "rollers":
        return None, basis, notes
    return val, basis, notes


def _pct(x):
    if x is None:
        return "not estimated"
    return "more than 100 %" if x >= 1.0 else f"{100 * x:.2g} %"


def _mesh_change(table, layer, dw):
    """The 3D layer's gap change with its thickness cells at the nearest studied point (same
    class, nu, thickness within 10 %, Delta_max / W within a factor 1.5), or None."""
    study = table.get("layer_3d_cells")
    if not study or dw is None:
        return None, None
    best = None
    for p in study["points"]:
        if p["cls"] != layer.sides or abs(p["nu"] - layer.nu) > 1e-9:
            continue
        r = abs(math.log(p["delta_over_W"] / dw))
        if r <= math.log(1.5) and (best is None or r < best[0]):
            best = (r, p)
    if best is None:
        return None, None
    p = best[1]
    return p["change"].get("2"), p


def choose(layer: Layer, beta_over_kappa, kappa=None, *, table=None, models=None, problem=None) -> Choice:
    """The model for ``layer`` (its ``model``: "auto" picks, a name is taken as given) on a layer
    Delta_max / x_c = ``beta_over_kappa`` thick (beta / kappa); ``kappa`` (x_c / L) is needed at
    finite width for Delta_max / W. ``models``: the models auto may pick (default all; a caller
    whose problem has only some of them, as inverse A, names them and ``problem``, which the
    reason then names). Returns a :class:`Choice` (module docstring: the rule)."""
    if not isinstance(layer, Layer):
        raise TypeError(f"layer must be a Layer; got {type(layer).__name__}")
    if models is not None:
        bad = [m for m in models if m not in MODELS]
        if bad or not models:
            raise ValueError(f"models must name models of {_choices(MODEL_NAMES)}; got {models!r}")
        if layer.model != "auto" and layer.model not in models:
            raise ValueError(f"model {layer.model!r} is not one of {problem or 'the problem'}'s models "
                             f"({_choices(models)})")
    table = load_table() if table is None else table
    q, dw = _query(layer, beta_over_kappa, kappa)
    cls = layer.layer_class
    ends_known = layer.ends == "rollers"
    cands = [m for m in MODELS.values() if cls in m.applies and (ends_known or m.has_ends)]
    left_out = []
    if models is not None:
        left_out = [m.name for m in cands if m.name not in models]
        cands = [m for m in cands if m.name in models]
        if not cands:
            raise ValueError(f"no model of {_choices(models)} applies to this layer ({cls})"
                             + (f" in {problem}" if problem else ""))
    est = {m.name: _estimate(table, layer, m.name, q) for m in cands}
    where = _where(layer, beta_over_kappa, dw)
    alternatives = {n: (e[0] if ends_known else None) for n, e in est.items()}

    def pick():
        ok = [m for m in cands if est[m.name][0] <= THRESHOLD]
        if ok:
            return min(ok, key=lambda m: m.rank), True
        return min(cands, key=lambda m: (est[m.name][0], m.rank)), False

    auto_model, auto_holds = pick()
    if layer.model == "auto":
        model, holds = auto_model, auto_holds
    else:
        model = MODELS[layer.model]
        holds = est[model.name][0] <= THRESHOLD
    val, basis, notes = est[model.name]
    cells = None
    if model.name == "layer-3d":
        cells = layer.cells or DEFAULT_CELLS
    parts = []
    if layer.model == "auto":
        cheaper = [m for m in cands if m.rank < model.rank]
        if holds:
            parts.append(f"{model.name}: the cheapest model expected within {100 * THRESHOLD:g} % of the max gap "
                         f"{where} ({_pct(val)})")
        else:
            parts.append(f"no model is expected to hold within {100 * THRESHOLD:g} % of the max gap {where}: the best "
                         f"is {model.name}, which may miss by up to {_pct(val)} ({val / THRESHOLD:.2g} x the "
                         f"threshold)")
        if cheaper:
            parts.append("cheaper: " + ", ".join(f"{m.name} {_pct(est[m.name][0])}" for m in cheaper))
    else:
        parts.append(f"{model.name} as named: expected within {_pct(val)} of the max gap {where}"
                     + ("" if holds else f", above the {100 * THRESHOLD:g} % threshold"))
        if auto_model is not model:
            parts.append(f"auto would pick {auto_model.name} ({_pct(est[auto_model.name][0])})")
    if left_out and layer.model == "auto":
        parts.append(f"{', '.join(left_out)} left out: {problem or 'this problem'} does not have "
                     f"{'it' if len(left_out) == 1 else 'them'}")
    parts.append(f"the max of the layer map's errors ({_reference(table, cls)}) at " + ", ".join(basis))
    extrapolated = bool(notes)
    if extrapolated:
        parts.append("extrapolated: " + "; ".join(notes))
    if not ends_known:
        parts.append(f"the layer map has ends on rollers only: chosen as for them, the expected error with "
                     f"ends={layer.ends!r} is not estimated (the end boundary layer is not measured; "
                     f"the Winkler layer, with no ends, is left out)")
    mesh_change = None
    if model.name == "layer-3d":
        if cells != DEFAULT_CELLS:
            parts.append(f"the map measured the 3D layer at {_cells(DEFAULT_CELLS)} cells: the expected error is that "
                         f"mesh's, not measured at {_cells(cells)}")
        mc, p = _mesh_change(table, layer, dw)
        if mc is not None:
            mesh_change = mc
            parts.append(f"its gap changes by {_pct(mc)} of the max gap from 2 to {p['finest_ny']} cells through the "
                         f"thickness at {p['point']} (the reduced 3D layer alone: an estimate of its own mesh error, "
                         f"not an error against a 3D reference)")
    ref = (table.get("reference_error") or {}).get("classes", {}).get("slit" if cls == "slit" else "finite")
    ref_err = None if ref is None else float(ref["error"])
    if ref_err is not None and ends_known:
        parts.append(f"against the exact solution up to {_pct(val + ref_err)}: the references' own discretisation "
                     f"error adds up to {_pct(ref_err)} ({ref['scene']} at the {ref['level']} level, the largest of "
                     f"the validation's {ref['scenes']} scenes)")
    reason = "; ".join(parts)
    return Choice(model=model.name, reason=reason, expected_error=val if ends_known else None, cells=cells,
                  holds=bool(holds and ends_known), extrapolated=extrapolated or not ends_known, basis=basis,
                  alternatives=alternatives, mesh_change=mesh_change, reference_error=ref_err)


def _reference(table, cls):
    levels = sorted({p["level"] for p in table["points"] if p["cls"] == ("slit" if cls == "slit" else "free")})
    if cls == "slit":
        return f"against 2D references, {'/'.join(levels)} level"
    return f"against 3D references, {'/'.join(levels)} level, their own discretisation error not included"


def _cells(c):
    return " x ".join(map(str, c))


def _where(layer, t, dw):
    s = f"(nu {layer.nu:g}, Delta_max / x_c {t:.3g}"
    if dw is None:
        return s + ", the slit)"
    return s + f", Delta_max / W {dw:.3g}, W / L {layer.width:g}, {layer.sides} sides)"


def solve_keywords(choice: Choice, layer: Layer) -> dict:
    """Today's :func:`ehd_reduced.solve` keywords for a choice: ``layer`` and, for the extended
    models, ``nu``, ``ends``, ``width``, ``sides``, ``film``, ``layer_3d`` (beta, the channel
    and the flow are the caller's)."""
    m = MODELS[choice.model]
    if m.name == "winkler":
        return dict(layer="winkler")
    kw = dict(layer="extended", nu=layer.nu, ends=layer.ends, width=layer.width)
    if math.isfinite(layer.width):
        kw.update(sides=layer.sides, film=m.solve["film"],
                  layer_3d=tuple(choice.cells) if m.name == "layer-3d" else None)
    return kw


# ------------------------------------------------------ the models' table (README, user guide)
def _range(vals, fmt="{:.2g}"):
    vals = sorted(vals)
    if not vals:
        return "-"
    lo, hi = fmt.format(vals[0]), fmt.format(vals[-1])
    return lo if lo == hi else f"{lo}-{hi}"


def map_choices(table=None):
    """(point, Choice) of auto at every map point of the table (ends on rollers)."""
    table = load_table() if table is None else table
    out = []
    for p in table["points"]:
        layer = Layer(nu=p["nu"], width=math.inf if p["cls"] == "slit" else p["width"],
                      sides=None if p["cls"] == "slit" else p["cls"])
        kappa = None if p["cls"] == "slit" else p["delta_over_W"] * p["width"] / p["thickness"]
        out.append((p, choose(layer, p["thickness"], kappa, table=table)))
    return out


def markdown_table(table=None) -> str:
    """The "which model, where, expected error" table (five rows) of the README and of the user guide's
    layer models section, from the table."""
    table = load_table() if table is None else table
    picks = map_choices(table)
    lines = ["| model | applies to | solve time (median in the map) | auto picks it on the map's points | "
             "expected error there | error over the map (where it applies) |", "|---|---|---|---|---|---|"]
    for name, m in MODELS.items():
        cost = table["costs"][name]
        ms = "about 1 ms (not in the map)" if cost["median_ms"] is None else f"{cost['median_ms']:.0f} ms"
        applies = ", ".join({"slit": "the slit", "free": "free sides", "clamped": "clamped sides",
                             "rollers": "side rollers"}[c] for c in m.applies)
        mine = [(p, c) for p, c in picks if c.model == name]
        groups = []
        for cls in MAP_CLASSES:
            g = [(p, c) for p, c in mine if p["cls"] == cls]
            if not g:
                continue
            by = {}
            for p, c in g:
                key = (round(p["thickness"], 2),) if cls == "slit" else (p["nu"], round(p["thickness"], 2))
                by.setdefault(key, []).append((p, c))
            parts = []
            for key, pcs in sorted(by.items()):
                if cls == "slit":
                    nus = ", ".join(f"{p['nu']:g}" + ("*" if not c.holds else "")
                                    for p, c in sorted(pcs, key=lambda pc: pc[0]["nu"]))
                    parts.append(f"nu {nus} (Delta/x_c {key[0]:g})")
                else:
                    ws = ", ".join(f"{p['width']:g}" + ("*" if not c.holds else "")
                                   for p, c in sorted(pcs, key=lambda pc: -pc[0]["width"]))
                    parts.append(f"W/L {ws} (nu {key[0]:g}, Delta/x_c {key[1]:g})")
            label = {"slit": "slit", "free": "free sides", "clamped": "clamped sides"}[cls]
            groups.append(f"{label}: " + "; ".join(parts))
        expected = _range([100 * c.expected_error for _, c in mine]) + " %" if mine else "-"
        errs = {}
        for p in table["points"]:
            if name in p["errors"]:
                errs.setdefault(p["cls"], []).append(100 * p["errors"][name])
        over = "; ".join(f"{c}: {_range(e)} %" for c, e in errs.items())
        lines.append(f"| {name} | {applies} | {ms} | {'; '.join(groups) or 'nowhere'} | {expected} | {over} |")
    prov = table["provenance"]
    lines += ["", f"(Generated by `python3 -m ehd_reduced.layer_models table` from {prov['csv']}, sha256 "
                  f"{prov['sha256'][:12]}; errors: max |gap - gap_3D| / max gap_3D on the midplane against the map's "
                  f"references; auto: the cheapest model expected within {100 * THRESHOLD:g} %; * where no model is expected "
                  f"within it and auto takes the best.)"]
    return "\n".join(lines)


def _ranks(costs):
    """{model: rank} by the map's median solve times (an untimed model, Winkler, first)."""
    order = sorted(MODELS, key=lambda n: (costs[n]["median_ms"] is not None, costs[n]["median_ms"] or 0.0))
    return {n: i for i, n in enumerate(order)}


def _apply_ranks():
    from dataclasses import replace
    try:
        costs = load_table()["costs"]
    except FileNotFoundError:  # before the first build: the registry's own order
        return
    for n, r in _ranks(costs).items():
        MODELS[n] = replace(MODELS[n], rank=r)


_apply_ranks()


# ------------------------------------------------------------------------------- command line
def main(argv=None) -> int:
    ap = cmdline.ArgumentParser(prog="python3 -m ehd_reduced.layer_models",
                                 description="the layer models' table and choice rule (module docstring)")
    sub = ap.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("build", help="regenerate the JSON table from the layer map's CSV")
    b.add_argument("csv")
    b.add_argument("json")
    b.add_argument("--cells", default=None, help="the 3D layer's cell study (docs/layer-3d-cells.csv)")
    b.add_argument("--validation", default=None,
                   help="the validation's summary.json: the references' own discretisation error")
    sub.add_parser("table", help="print the models' table (the README's and the user guide's)")
    c = sub.add_parser("choose", help="print the choice for one layer")
    c.add_argument("--nu", type=float, required=True)
    c.add_argument("--ends", default="rollers")
    c.add_argument("--width", type=float, default=math.inf)
    c.add_argument("--sides", default=None)
    c.add_argument("--model", default="auto")
    c.add_argument("--beta-over-kappa", type=float, required=True)
    c.add_argument("--kappa", type=float, default=None)
    args = ap.parse_args(argv)
    try:
        if args.cmd == "build":
            table = build_table(args.csv, args.cells, args.validation)
            out = Path(args.json)
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_text(json.dumps(table, indent=1, sort_keys=True, allow_nan=False) + "\n")
            print(f"layer_models: wrote {out} ({len(table['points'])} points, sha256 of {args.csv} "
                  f"{table['provenance']['sha256'][:12]})")
        elif args.cmd == "table":
            print(markdown_table())
        else:
            ch = choose(Layer(nu=args.nu, ends=args.ends, width=args.width, sides=args.sides, model=args.model),
                        args.beta_over_kappa, args.kappa)
            print(json.dumps(ch.record(), indent=1))
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
