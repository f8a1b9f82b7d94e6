"""Tag ids of the profiled-layer meshes: one module, imported by ``geo`` and ``ehd3d``.

Cells (dimension 2 in 2D, 3 in 3D):

=================  ==  =============================================
FLUID               1  0 <= y <= H
SOLID               2  H <= y <= H + Delta(x)
=================  ==  =============================================

Facets (dimension 1 in 2D, 2 in 3D):

=================  ==  =============================================
INLET              11  fluid, x = -L
OUTLET             12  fluid, x = +L
BOTTOM             13  fluid, y = 0 (rigid wall, Navier slip)
INTERFACE          14  y = H, shared by fluid and solid (interior facets)
PLATFORM           15  solid top, y = H + Delta(x) (glued to the rigid platform)
LAYER_INLET_END    16  solid, x = -L
LAYER_OUTLET_END   17  solid, x = +L
FLUID_SIDE         18  fluid, z = +W (and z = -W in a full domain); 3D only
SOLID_SIDE         19  solid, z = +W (and z = -W in a full domain); 3D only
FLUID_SYMMETRY     20  fluid, z = 0 in a half domain; 3D only
SOLID_SYMMETRY     21  solid, z = 0 in a half domain; 3D only
=================  ==  =============================================

The names of these regions (:data:`FACETS`) are the names of the boundary
conditions and of the coupling interface everywhere: ``ehd3d`` carries the
tags onto its fluid and solid parts (:mod:`ehd3d.regions`) and asks for each
region by name; :func:`part_facets` lists each part's regions. The conditions
a scene can choose for them (:data:`LAYER_ENDS` on layer_inlet_end and
layer_outlet_end, :data:`LAYER_SIDES` on solid_side, :data:`FLUID_SIDES` on
fluid_side) and the interface coupling schemes (:data:`COUPLINGS`) are named
here too.
"""
from __future__ import annotations

FLUID = 1
SOLID = 2

INLET = 11
OUTLET = 12
BOTTOM = 13
INTERFACE = 14
PLATFORM = 15
LAYER_INLET_END = 16
LAYER_OUTLET_END = 17
FLUID_SIDE = 18
SOLID_SIDE = 19
FLUID_SYMMETRY = 20
SOLID_SYMMETRY = 21

CELLS: dict[str, int] = {"fluid": FLUID, "solid": SOLID}
FACETS: dict[str, int] = {
    "inlet": INLET,
    "outlet": OUTLET,
    "bottom": BOTTOM,
    "interface": INTERFACE,
    "platform": PLATFORM,
    "layer_inlet_end": LAYER_INLET_END,
    "layer_outlet_end": LAYER_OUTLET_END,
    "fluid_side": FLUID_SIDE,
    "solid_side": SOLID_SIDE,
    "fluid_symmetry": FLUID_SYMMETRY,
    "solid_symmetry": SOLID_SYMMETRY,
}
#: Every region name to its id (cells and facets; the ids are distinct).
NAMES: dict[str, int] = {**CELLS, **FACETS}

_BY_ID = {v: k for k, v in NAMES.items()}


def name_of(tag_id: int) -> str:
    """The region name of a tag id; ValueError for an unknown id."""
    try:
        return _BY_ID[int(tag_id)]
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"unknown tag id {tag_id!r}; known ids: {sorted(_BY_ID)}") from None


def id_of(name: str) -> int:
    """The tag id of a region name; ValueError naming the unknown name."""
    try:
        return NAMES[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown region name {name!r}; known names: {', '.join(NAMES)}") from None


def facet_names(dimension: int, symmetry: bool) -> tuple[str, ...]:
    """The facet regions a mesh of this dimension (2 or 3) and symmetry has."""
    names = ["inlet", "outlet", "bottom", "interface", "platform", "layer_inlet_end", "layer_outlet_end"]
    if dimension == 3:
        names += ["fluid_side", "solid_side"]
        if symmetry:
            names += ["fluid_symmetry", "solid_symmetry"]
    return tuple(names)


def part_facets(part: str, dimension: int, symmetry: bool) -> tuple[str, ...]:
    """The facet regions of the fluid or the solid part ("fluid" | "solid") of a mesh of
    this dimension and symmetry (the interface belongs to both)."""
    if part == "fluid":
        names = ["inlet", "outlet", "bottom", "interface"]
    elif part == "solid":
        names = ["layer_inlet_end", "layer_outlet_end", "interface", "platform"]
    else:
        raise ValueError(f"part must be 'fluid' or 'solid'; got {part!r}")
    if dimension == 3:
        names.append(f"{part}_side")
        if symmetry:
            names.append(f"{part}_symmetry")
    return tuple(names)


# Conditions on the layer's end faces (layer_inlet_end, layer_outlet_end; rollers u_x = 0) and side
# faces (solid_side, 3D; rollers u_z = 0), on the fluid's side walls (fluid_side, 3D), and the
# coupling schemes on the interface (ehd3d.coupling): ehd_reduced.names, spelled once.
from ehd_reduced.names import COUPLINGS, FLUID_SIDES  # noqa: E402
from ehd_reduced.names import ENDS as LAYER_ENDS  # noqa: E402
from ehd_reduced.names import SIDES as LAYER_SIDES  # noqa: E402
