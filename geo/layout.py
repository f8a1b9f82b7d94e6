"""Where the nodes go: x and z distributions, the sampled layer profile, thin spots, exact measures.

Pure numpy (no gmsh, no dolfinx), so every rule here is testable on its own.
Lengths are in the mesh unit (mm, see :mod:`geo.mesh`) unless said otherwise.

Grading as fixed maps
---------------------
Nodes are images of uniform parameters under a *fixed* monotone map:
x_i = X(i / nx), z_k = Z(k / nz). The map does not depend on the cell count,
so a level with twice the cells contains every node of the coarser one
(nested meshes) and each cell is split in two: the refinement ratio is
exactly 2 in every direction, which is what an observed-order convergence
study needs. (A gmsh "Progression" per level would instead change the
grading with the count.)

* x: equidistribution of the monitor
  w(x) = 1 + a max(|xi'(x)| / max|xi'|, |gap'(x)| / max|gap'|),
  a = ``x_grading``. Where the layer profile or the designed gap change
  fastest, cells are 1 + a times shorter than where both are flat; a = 0 gives
  uniform cells. The monitor is evaluated on a fine grid of the design and
  lightly smoothed (a running mean over 1% of the length) so that the map is
  smooth and cell sizes change gradually. Arc length
  sqrt(1 + (c xi')^2) was the alternative; its peak-to-floor ratio depends on
  the arbitrary scale c, whereas ``a`` states the ratio directly.
* z: two length scales beside the side wall z = W (s = W - z the distance
  from it). Nodes equidistribute the cell density
  w(s) = 1 / (s + s_b) + 0.15 / (s + s_w), s_b = 2 zone, s_w = W / (z_grading - 1),
  where ``zone`` is the side-edge zone's length (geo.mesh.edge_zone: the
  layer's largest thickness Delta_max). The first part spreads the cells over
  the zone of a few Delta_max in which the layer's free side face bulges and
  the flow crowds into the bulged edge (cells ~ (s + s_b): nearly uniform
  across the zone, growing toward the centre, where the span-wise variation is
  slow); the second adds geometric cells next to the wall (cells ~ s + s_w)
  for the fluid's side-wall layer (as thin as the edge gap) and the corners of
  the free face. A fixed map, so levels stay nested. Without a zone the map is
  the single geometric one, Z(t) = W (1 - exp(-c t)) / (1 - exp(-c)),
  c = ln(z_grading) (first-to-last cell ratio tending to ``z_grading``): the
  scenes used it until the mesh study of docs/mesh-study.md showed that it
  leaves the edge zone unresolved at the coarse and medium levels. A full
  domain mirrors the half about z = 0, which is a node plane (the midplane
  gap is read there).

Thin spots
----------
The platform is a polyline through (x_i, H + Delta_i). Where Delta(x_i) is
below ``floor`` x max Delta the node is lifted to the floor and reported, so
no cell has zero or negative thickness.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["x_map", "uniform_nodes", "z_nodes", "Profile", "sample_profile", "validate_samples",
           "between_node_deviation", "trapezoid"]


def _smooth(w: np.ndarray, n: int) -> np.ndarray:
    if n <= 1:
        return w
    kernel = np.ones(n) / n
    pad = n // 2
    wp = np.pad(w, pad, mode="edge")
    return np.convolve(wp, kernel, mode="same")[pad:pad + w.size]


def x_map(functions, lo: float, hi: float, grading: float, n_fine: int = 4001):
    """The fixed map t in [0, 1] -> x in [lo, hi] that equidistributes the monitor.

    Parameters
    ----------
    functions : iterable of callables of x (in [lo, hi]) whose variation calls for shorter cells.
    grading : a >= 0 in w = 1 + a max_k |f_k'| / max |f_k'|.

    Returns
    -------
    callable t -> x (vectorised; monotone; exact ends).
    """
    if not (math.isfinite(grading) and grading >= 0):
        raise ValueError(f"x_grading must be a finite number >= 0; got {grading!r}")
    xf = np.linspace(lo, hi, n_fine)
    rel = np.zeros_like(xf)
    for f in functions:
        d = np.abs(np.gradient(np.asarray(f(xf), dtype=float), xf))
        if not np.all(np.isfinite(d)):
            raise ValueError("the grading monitor is not finite (a NaN or inf in the layer profile or gap)")
        if d.max() > 0:
            rel = np.maximum(rel, d / d.max())
    w = _smooth(1.0 + grading * rel, max(1, n_fine // 100))
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(xf))])
    cum /= cum[-1]

    def X(t):
        t = np.asarray(t, dtype=float)
        out = np.interp(t, cum, xf)
        return np.where(t <= 0, lo, np.where(t >= 1, hi, out))

    return X


def uniform_nodes(mapping, n: int) -> np.ndarray:
    """n + 1 nodes mapping(i / n), i = 0..n (n >= 1)."""
    n = _count("nx", n)
    return np.asarray(mapping(np.arange(n + 1) / n), dtype=float)


def z_nodes(W: float, nz: int, grading: float, symmetry: bool, zone: float | None = None) -> np.ndarray:
    """Node positions across the span: [0, W] (symmetry) or [-W, W] (2 nz cells), graded toward +-W.

    ``zone`` None: the geometric map Z(t) = W (1 - exp(-c t)) / (1 - exp(-c)), c = ln(grading).
    ``zone`` a length (the side-edge zone's scale, > 0): the two-scale map of :func:`z_density`."""
    nz = _count("nz", nz)
    if not (math.isfinite(W) and W > 0):
        raise ValueError(f"W must be a finite number > 0; got {W!r}")
    if not (math.isfinite(grading) and grading >= 1):
        raise ValueError(f"z_grading must be a finite number >= 1; got {grading!r}")
    t = np.arange(nz + 1) / nz
    if zone is not None:
        if not (math.isfinite(zone) and zone > 0):
            raise ValueError(f"the side-edge zone must be a finite length > 0; got {zone!r}")
        half = W - _edge_map(W, grading, zone)(t)[::-1]
    else:
        c = math.log(grading)
        half = W * t if c == 0 else W * (1.0 - np.exp(-c * t)) / (1.0 - math.exp(-c))
    half[0], half[-1] = 0.0, W
    return half if symmetry else np.concatenate([-half[:0:-1], half])


EDGE_BULK = 2.0    # s_b = 2 zone: the bulk part's length scale (cells ~ (s + s_b) across the edge zone)
EDGE_WALL = 0.15   # weight of the geometric wall part (cells ~ (s + s_w) / EDGE_WALL next to the wall)


def z_density(s, W: float, grading: float, zone: float):
    """Cells per unit length at distance s from the side wall (unnormalised), two scales:
    w(s) = 1 / (s + s_b) + EDGE_WALL / (s + s_w), s_b = EDGE_BULK zone, s_w = W / (grading - 1)."""
    sw = W / (grading - 1.0) if grading > 1 else math.inf
    sb = EDGE_BULK * zone
    s = np.asarray(s, dtype=float)
    return 1.0 / (s + sb) + EDGE_WALL / (s + sw)


def _edge_map(W, grading, zone, n_fine=20001):
    """t in [0, 1] -> distance s from the side wall, equidistributing z_density (fixed: nested levels)."""
    s0 = W / (grading - 1.0) if grading > 1 else W
    s = np.concatenate([[0.0], np.geomspace(min(1e-4 * s0, 1e-6 * W), W, n_fine)])
    w = z_density(s, W, grading, zone)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(s))])
    cum /= cum[-1]
    return lambda t: np.interp(t, cum, s)


def _count(name, n):
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
        raise ValueError(f"{name} must be an integer number of cells; got {n!r}")
    if n < 1:
        raise ValueError(f"{name} must be at least 1 cell; got {n!r}")
    return int(n)


def validate_samples(x, delta):
    """Finite, strictly increasing x and finite, non-negative delta of the same length (>= 2)."""
    x = np.asarray(x, dtype=float)
    delta = np.asarray(delta, dtype=float)
    if x.ndim != 1 or x.size < 2:
        raise ValueError(f"x samples must be a 1-D array of at least 2 points; got shape {x.shape}")
    if delta.shape != x.shape:
        raise ValueError(f"thickness samples must match x: shape {delta.shape} vs {x.shape}")
    bad = np.flatnonzero(~np.isfinite(x))
    if bad.size:
        raise ValueError(f"x samples must be finite; x[{bad[0]}] = {x[bad[0]]!r}")
    d = np.diff(x)
    if np.any(d <= 0):
        i = int(np.flatnonzero(d <= 0)[0])
        raise ValueError(f"x samples must be strictly increasing; x[{i}] = {x[i]!r} >= x[{i + 1}] = {x[i + 1]!r}")
    bad = np.flatnonzero(~np.isfinite(delta))
    if bad.size:
        i = bad[0]
        raise ValueError(f"layer thickness must be finite; Delta = {delta[i]!r} at x[{i}] = {x[i]!r}")
    bad = np.flatnonzero(delta < 0)
    if bad.size:
        i = bad[np.argmin(delta[bad])]
        raise ValueError(f"layer thickness must be >= 0; Delta = {delta[i]!r} at x[{i}] = {x[i]!r} "
                         f"({bad.size} negative samples)")
    return x, delta


@dataclass(frozen=True)
class Profile:
    """The sampled platform: nodes x, thickness delta (after the floor), and what was clamped.

    ``raw`` holds the thickness before the floor; ``floor`` the thickness the
    thin spots were lifted to; ``clamped`` a boolean mask over the nodes;
    ``ranges`` the [x_start, x_end] of each run of clamped nodes.
    """

    x: np.ndarray
    delta: np.ndarray
    raw: np.ndarray
    floor: float
    clamped: np.ndarray
    ranges: tuple

    @property
    def count(self) -> int:
        return int(self.clamped.sum())

    def report(self, unit: str) -> dict:
        c = self.clamped
        return dict(count=self.count, floor=self.floor, unit=unit,
                    x_range=None if not c.any() else [float(self.x[c].min()), float(self.x[c].max())],
                    x_ranges=[list(r) for r in self.ranges],
                    min_raw_thickness=float(self.raw.min()))


def sample_profile(x, raw, floor_fraction: float, delta_max: float | None = None) -> Profile:
    """Validate samples and lift every thickness below floor_fraction x max to the floor.

    ``delta_max``: the layer's maximum thickness (default: the largest sample);
    the design's beta L, which a sampling may miss by a little.
    """
    x, raw = validate_samples(x, raw)
    if not (math.isfinite(floor_fraction) and 0 < floor_fraction < 1):
        raise ValueError(f"thin_floor must lie in (0, 1); got {floor_fraction!r}")
    top = float(raw.max()) if delta_max is None else float(delta_max)
    if not (math.isfinite(top) and top > 0):
        raise ValueError(f"layer thickness must be > 0 somewhere; max Delta = {top!r}")
    floor = floor_fraction * top
    clamped = raw < floor
    delta = np.where(clamped, floor, raw)
    ranges = []
    idx = np.flatnonzero(clamped)
    if idx.size:
        runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
        ranges = [(float(x[r[0]]), float(x[r[-1]])) for r in runs]
    return Profile(x=x, delta=delta, raw=raw, floor=floor, clamped=clamped, ranges=tuple(ranges))


def between_node_deviation(profile: Profile, exact, per_cell: int = 16) -> float:
    """Largest |polyline - max(exact, floor)| between the nodes, sampled per_cell points per segment."""
    x = profile.x
    t = (np.arange(1, per_cell) / per_cell)[None, :]
    xs = (x[:-1, None] * (1 - t) + x[1:, None] * t).ravel()
    poly = np.interp(xs, x, profile.delta)
    true = np.maximum(np.asarray(exact(xs), dtype=float), profile.floor)
    return float(np.max(np.abs(poly - true)))


def trapezoid(y, x) -> float:
    """Exact integral of the piecewise-linear interpolant of y on x."""
    y, x = np.asarray(y, dtype=float), np.asarray(x, dtype=float)
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(x)))
