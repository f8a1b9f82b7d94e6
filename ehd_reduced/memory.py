"""Memory estimates and the memory limit of the reduced model's solvers.

Every :func:`~ehd_reduced.solve` and inverse problem estimates, from the sizes
of its grids, the peak memory it will need, before it allocates anything, and
refuses with :class:`~ehd_reduced.errors.MemoryLimitError` (a MemoryError and
a ValueError) when the estimate is above the limit. The message gives the
estimate, the limit and how to raise it.

The limit, first that is set:

1. the keyword ``max_memory=`` of the call (bytes as a number, or a string
   such as ``"16G"``, ``"512M"``, ``"2.5e9"``; ``"inf"`` or ``math.inf``
   switches the check off);
2. the environment variable ``EHD_REDUCED_MAX_MEMORY`` (same syntax);
3. half of the machine's physical memory (8 GiB if it cannot be read).

The estimates are linear in the grid sizes (quadratic in the Chebyshev
interval size), with per-point costs measured as the peak resident set size
of a fresh process over sizes 1e5 to 1e7 points (:func:`measure`; the user
guide's memory table, docs/user-guide.md, gives the numbers). They are upper
estimates: 1.1 to 1.8 times the measured peak from 1e6 points on; on small
grids a fixed allowance of 16 MiB dominates them.

The extended layer (``layer="extended"``: :func:`ehd_reduced.extended.solve_extended`,
``inverse_a_extended``, ``inverse_b_extended``) is checked the same way, with the same keyword,
limit and error (:func:`check_extended`, its message naming the largest part: the 3D layer
with ``layer_3d`` and its cells, dofs and band, or the plane-strain mesh): its estimate
(:func:`estimate_extended`) follows the solve's steps with their sizes counted from the options
as the code builds them (:func:`element_count`, :func:`layer_sizes`, :func:`layer_3d_sizes`),
each with a cost measured per size (tracemalloc, and the RSS for C allocations):

* the plane-strain layer on ne elements of degree q (2 ne + 1 nodes, nf <= 2 q nodes free dofs,
  nnz <= 8 q nf): its assembly 11.5 x ne (6 (q + 1))^2 doubles, K 16 bytes and its factors 16
  bytes per nonzero, the coupled system's band (12 q + 3) x (nodes + nf) doubles with 88 bytes
  per nonzero to build it and 4.5 bands in Newton;
* at finite width the cross-sections (one section's layer at a time) and the width-averaged film
  (8 doubles per quadrature point x section point, 4.5 per output point x section point);
* the film across the span: 14 + max(2 (nz + 1) + 8, 30) doubles per film point, and the
  layer's dense surface compliance (2.5 doubles per free dof x node; inverse A's, 8);
* the 3D layer of nx x ny x nz Q2 cells (:func:`estimate_layer_3d`): its banded Cholesky in
  place, (bandwidth + 1) dofs doubles with the half-bandwidth (NY - 1)(6 NZ + 4) + 8 of the
  x, z, y numbering (NY, NZ = 2 ny + 1, 2 nz + 1), beside its element matrices' upper
  triangles; 0.24 GB at the default 40 x 2 x 14 cells, 1.3 PB at 400 x 64 x 400, refused before
  anything is allocated;
* the output grid (150 bytes per point), the Winkler start on the layer's nodes, and with the
  error estimate everything again on the half-resolution mesh.

Measured against the peak RSS (:func:`measure_extended`, its table): 1.04 to 1.13 times for
the 3D layer, 1.0 to 1.5 for the plane-strain meshes and the films from 50 MB up; the 16 MiB
allowance dominates the default slit solve (7 MB measured, estimate 27 MB).
"""
from __future__ import annotations

import math
import os
import re

__all__ = ["ENV", "limit", "check", "fmt_bytes", "parse_bytes", "estimate_solve", "estimate_inverse",
           "element_count", "layer_sizes", "layer_3d_sizes", "estimate_layer_3d", "estimate_extended",
           "check_extended", "measure_extended"]

# ENV (the environment variable of the limit) and fmt_bytes live in ehd_reduced.errors, whose
# MemoryLimitError words its message with them (errors imports nothing of this module)
from .errors import ENV, fmt_bytes  # noqa: E402,F401  (re-exported: memory.ENV, memory.fmt_bytes)

#: bytes per output-grid point common to every method (the ForwardResult's eight
#: arrays, the coefficients evaluated on the grid, the temporaries of the result);
#: measured 73.
PER_OUTPUT_POINT = 80
#: bytes per Hermite-Simpson node (Newton's work arrays, the banded matrix, the
#: coarser grid of the Richardson estimate, the final cubic Hermite spline); measured 240.
PER_HS_NODE = 260
#: bytes per fd-newton node; measured 281.
PER_FD_NODE = 320
#: bytes per output point of the ivp method beyond the common ones (dense-output
#: evaluation, the second, looser integration of its error estimate); measured 0 to 17.
PER_IVP_POINT = 24
#: bytes per output point of an inverse problem beyond its verifying solve (the target,
#: the design and their extrema on the grid); inverse C alone: measured 48.
PER_INVERSE_POINT = 64
#: bytes per entry of a dense Chebyshev matrix (the differentiation matrix, the
#: Jacobian, its LU factors); measured 32.
PER_CHEB_ENTRY = 40
#: fixed allowance (bytes) for small work arrays and the Chebyshev interpolation's chunks.
FIXED = 16 * 2**20

_UNITS = {"": 1, "b": 1, "k": 2**10, "m": 2**20, "g": 2**30, "t": 2**40}


def parse_bytes(value) -> float:
    """Bytes from a number or a string like ``"16G"``, ``"512m"``, ``"2.5e9"``, ``"inf"``."""
    if isinstance(value, bool):
        raise ValueError(f"max_memory must be a number of bytes or a size like '16G'; got {value!r}")
    if isinstance(value, (int, float)):
        v = float(value)
    elif isinstance(value, str):
        text = value.strip().lower()
        if text in ("inf", "none", "off", "unlimited"):
            return math.inf
        m = re.fullmatch(r"([0-9]*\.?[0-9]+(?:e[+-]?[0-9]+)?)\s*([kmgt]?)(?:i?b)?", text)
        if m is None:
            raise ValueError(f"max_memory must be a number of bytes or a size like '16G', '512M', 'inf'; "
                             f"got {value!r}")
        v = float(m.group(1)) * _UNITS[m.group(2)]
    else:
        raise ValueError(f"max_memory must be a number of bytes or a size like '16G'; got {value!r}")
    if math.isnan(v) or v <= 0:
        raise ValueError(f"max_memory must be > 0 bytes; got {value!r}")
    return v


def _physical_memory() -> float:
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return 16.0 * 2**30


def limit(max_memory=None) -> float:
    """The memory limit in bytes: ``max_memory``, else ``$EHD_REDUCED_MAX_MEMORY``, else half the RAM."""
    if max_memory is not None:
        return parse_bytes(max_memory)
    env = os.environ.get(ENV)
    if env is not None and env.strip():
        try:
            return parse_bytes(env)
        except ValueError as exc:
            raise ValueError(f"environment variable {ENV}: {exc}") from None
    return 0.5 * _physical_memory()


def check(what: str, estimate: float, max_memory=None, hint: str = "") -> float:
    """Raise MemoryLimitError if ``estimate`` (bytes) is above the limit; return the limit."""
    from .errors import MemoryLimitError
    lim = limit(max_memory)
    if estimate > lim:
        raise MemoryLimitError(what, estimate, lim, hint)
    return lim


def _int(options, key, default):
    """An integer option, or ``default`` when absent or invalid (the solver then reports it)."""
    value = options.get(key)
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        return default
    return value


def _hs_nodes(n, refine=None):
    r = 2 if n < 5 else (1 if refine is None else refine)
    return r * (n - 1) + 1


def estimate_solve(points: int, method: str = "auto", **options) -> float:
    """Estimated peak memory (bytes) of ``solve`` on an output grid of ``points`` points.

    For ``auto`` and ``hermite-simpson`` this is the first grid (the output grid,
    or ``refine`` times it); each refinement is checked again before it is
    allocated. For ``chebyshev`` it is the largest dense interval matrix
    (``n_max`` or ``n`` points); for ``fd-newton`` its ``n`` nodes (default 1001).
    ``options`` are the solver's options.
    """
    out = PER_OUTPUT_POINT * points + FIXED
    if method in ("auto", "hermite-simpson"):
        return out + PER_HS_NODE * _hs_nodes(points, _int(options, "refine", None))
    if method == "chebyshev":
        m = _int(options, "n", None) or _int(options, "n_max", 513)
        return out + PER_CHEB_ENTRY * float(m) ** 2
    if method == "fd-newton":
        return out + PER_FD_NODE * _int(options, "n", 1001)
    if method == "ivp":
        return out + PER_IVP_POINT * points
    raise ValueError(f"unknown method {method!r}")


def estimate_inverse(problem: str, points: int) -> float:
    """Estimated peak memory (bytes) of inverse problem ``problem`` ("A", "B", "C") on ``points`` points."""
    if problem == "C":
        return PER_INVERSE_POINT * (points + 8001) + FIXED
    return PER_INVERSE_POINT / 2 * (points + 8001) + estimate_solve(points, "auto")



#: what the two measuring subprocesses share: the process's memory from /proc and the test layer
_MEASURE_PRELUDE = """def status(key):
    with open('/proc/self/status') as f:
        for line in f:
            if line.startswith(key + ':'):
                return int(line.split()[1]) * 1024
xi = lambda z: 0.6 + 0.4 * np.cos(0.5 * z)
"""

def measure(method: str, points: int, problem: str | None = None, **options) -> dict:
    """Peak RSS (bytes) of one solve (or inverse ``problem``) on ``points`` points in a fresh process,
    against the estimate: dict(method, n, estimate, measured, ratio). ``options``: the solver's.

    The peak is the kernel's high-water mark VmHWM, reset just before the solve (Linux
    ``/proc/self/clear_refs``), minus the resident size at that moment; ``x`` and the
    code paths (one solve on 11 points) are in place before, so only the solve counts."""
    import json
    import subprocess
    import sys
    code = f"""
import json, numpy as np
import ehd_reduced as er
from ehd_reduced import memory
n, method, problem, options = {points!r}, {method!r}, {problem!r}, {options!r}
x = np.linspace(-5, 5, n)
{_MEASURE_PRELUDE}b = lambda z: 3.0 * np.exp(-(z - 1.0) ** 2)
target = lambda z: 2 - 0.95 * np.tanh(z)
kw = dict(gamma=2e-4, kappa=0.2, max_memory='inf')
def run(xg):
    if problem is None:
        return er.solve(xi, b, x=xg, phi0=8e-6, p0_bar=30.0, method=method, **options, **kw)
    if problem == 'B':
        return er.inverse_b(target, b, x=xg, phi0=2.846e-6, beta=0.02, **kw)
    if problem == 'A':
        return er.inverse_a(target, xi, x=xg, phi0=2.846e-6, b_cap=1e6, accept=('shift', 'cap'), **kw)
    return er.inverse_c(0.12, target, x=xg, kappa=0.2, accept=('cap',), max_memory='inf')
run(np.linspace(-5, 5, 11))  # warm up the code paths, so that only the size-dependent memory counts
base = status('VmRSS')
with open('/proc/self/clear_refs', 'w') as f:
    f.write('5')  # reset the peak (VmHWM) to the current RSS
r = run(x)
peak = status('VmHWM')
est = memory.estimate_solve(n, method, **options) if problem is None else memory.estimate_inverse(problem, n)
print(json.dumps(dict(method=method if problem is None else 'inverse ' + problem, n=n, estimate=est,
                      measured=peak - base)))
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    d = json.loads(r.stdout)
    d["ratio"] = d["estimate"] / max(d["measured"], 1.0)
    return d


# ------------------------------------------------------------------ the extended layer and the 3D layer
# The solves of ehd_reduced.extended (layer="extended": solve_extended, inverse_a_extended,
# inverse_b_extended). Their sizes are counted as the code builds them, from the options alone
# (nothing is built); each part's bytes are a per-size cost measured with tracemalloc (numpy's
# allocations, the peak inside each phase) and, for SuperLU's factors (C), the peak RSS of a fresh
# process. Machine: 2 cores, 24 GB, Linux, Python 3.11, numpy 2.4, scipy 1.17. The plane-strain
# costs were measured on the former layer.py (assembled K, SuperLU); today's (the element matrices
# kept, a condensed banded Cholesky, the dense compliance for the span film) was measured within
# the same estimates: 1.1 to 1.25 times its peak RSS on the meshes of measure_extended's table below.

#: the plane-strain layer's assembly (ehd_reduced.layer.Layer): its peak over the bytes of its
#: element matrices, ne (6 (q + 1))^2 doubles (with their int64 row and column indices and the
#: COO -> CSR conversion); measured 9.57-9.76 for degree q = 2 to 16.
LAYER_ASSEMBLY = 11.5
#: bytes kept per nonzero of its stiffness K (CSC; K has at most 8 q nonzeros per free dof,
#: measured 7.98 q), with the load and surface maps; measured 12.3 (q = 8) to 14.2 (q = 2).
LAYER_PER_NNZ = 16
#: bytes of K's factors per nonzero of K (the former SuperLU's, peak RSS of splu: measured
#: 9.5-12.1; the condensed factorisation's within it, measure_extended's table).
LAYER_LU_PER_NNZ = 16
#: the coupled film + layer system's banded pattern (Layer.band): bytes per nonzero of K beside
#: the band itself (its int64 index arrays); measured 73-82.
LAYER_BAND_PER_NNZ = 88
#: Newton on that band: bands alive beside the kept pattern (its copy, the Jacobian's update,
#: LAPACK's banded LU with its extra rows); measured 4.02-4.25.
LAYER_NEWTON_BANDS = 4.5
#: the layer's dense surface compliance, doubles per (free dof x node) at its peak: inverse A's M,
#: the condensed solves of the identity (B densified, the solves on it), measured 6.3-7.3
#: (tracemalloc; the former SuperLU solves took 2) ...
LAYER_COMPLIANCE = 8.0
#: ... and Layer.compliance, the film across the span's layer solves (the condensed system's
#: solves on the surface loads alone), measured 1.7-2.3.
LAYER_SURFACE_COMPLIANCE = 2.5
#: the width-averaged film (finite width): doubles per (quadrature point x section point) at the
#: peak of its flux (the section's shape there, the gap, the conductance and its derivative with
#: their temporaries); measured 5.4 with tracemalloc, 7.5 in the RSS (the former layer.py: the heap
#: keeps what the flux's temporaries free). Beside Newton's bands only the shape is alive: 1.0.
WIDTH_FILM_QUAD = 8.0
WIDTH_FILM_BESIDE_BANDS = 1.5
#: ... on the output grid (the result's midplane flux): doubles per (output point x section
#: point); measured 3.6.
WIDTH_FILM_OUTPUT = 4.5
#: the film across the span (ehd_reduced.layer.SpanFilm and its Anderson mixing), doubles per film
#: grid point: the mixing's 7 states and 7 residuals, kept through the fixed point; beside the
#: film's band and its Cholesky copy (2 (nz + 1) doubles per point), the film's coefficients and
#: the gap; the mixing's differences and least squares.
SPAN_FILM_STATES = 14
SPAN_FILM_ARRAYS = 8
SPAN_FILM_MIXING = 30
#: bytes per output point of an extended solve (its eight result arrays, the P2 interpolation of
#: p and w onto the grid with its temporaries); measured 104 (tracemalloc), 123 (RSS).
PER_EXTENDED_POINT = 150
#: the 3D layer (ehd_reduced.layer3d.Layer3D), its steps in units of U = cells x 3321 doubles,
#: the element matrices' upper triangles (Ku, alive until the band is summed) and of the cells:
#: what stays beside Ku through the assembly, bytes per cell (the nodes' coordinates, the
#: connectivity, the dofs; measured 1.7-3.2 k from 1000 cells on) and a fixed part (the index
#: tables of the upper triangle, 0.26 MB) ...
LAYER3D_PER_CELL = 3000
LAYER3D_FIXED = 0.3e6
#: ... the temporaries of the element matrices, made by chunks of LAYER3D_CHUNK_CELLS cells
#: (layer3d._CHUNK): bytes per cell of a chunk (measured 134-141 k) ...
LAYER3D_CHUNK = 140e3
LAYER3D_CHUNK_CELLS = 32
#: ... the load B on the loaded face while it is assembled and kept, bytes per entry (243 per
#: face cell; measured 59-83 and 29-68) ...
LAYER3D_LOAD = 70
LAYER3D_LOAD_KEPT = 30
#: ... the band's index arrays, built before the band: U's (measured 2.27-2.44) ...
LAYER3D_INDEX = 2.4
#: ... and beside the band while it is summed (its positions, measured 1.02-1.07 U); the band,
#: (bandwidth + 1) dofs doubles, is factorised in place (no copy).
LAYER3D_BESIDE_BAND = 1.1
#: the 3D layer's estimate over its parts (the counted dofs are exact, the half-bandwidth an upper
#: bound, exact with free sides and free ends or nx >= 3).
LAYER3D_MARGIN = 1.05


def element_count(kappa, delta_left, delta_right, h_max, end_fraction, growth=1.2) -> int:
    """The number of elements of :func:`ehd_reduced.layer.element_edges` (the same arithmetic),
    without building the edges (a fine mesh on a long channel would allocate them)."""
    half = 1.0 / kappa

    def ramp(h0):
        sizes = [min(h0, h_max)]
        while sum(sizes) < half and sizes[-1] < h_max:
            sizes.append(min(h_max, sizes[-1] * growth))
        return sizes

    a = ramp(max(end_fraction * delta_left, 1e-6))
    b = ramp(max(end_fraction * delta_right, 1e-6))
    import numpy as np
    rest = 2 * half - float(np.array(a).sum()) - float(np.array(b).sum())  # as element_edges sums them
    if rest <= 0:
        return len(a) + len(b)
    return len(a) + len(b) + max(1, int(math.ceil(rest / h_max)))


def layer_sizes(n_elements: int, degree: int, ends: str = "rollers") -> dict:
    """Sizes of the plane-strain layer (:class:`ehd_reduced.layer.Layer`) on ``n_elements``
    elements of degree ``degree`` across the thickness:

    * ``nodes`` 2 n + 1 (P2 in x); ``free`` dofs 2 q per node (two per node of the thickness
      element, the platform's fixed), less 2 q for rollers ends and 4 q for clamped ones (exact);
    * ``nnz``: K's nonzeros, at most 8 q per free dof (measured 7.98 q);
    * ``band_rows``, ``unknowns``: the coupled film + layer system ordered node by node (the
      node's pressure, then its layer dofs): half-bandwidths 6 q + 1 each side (counted from the
      code's pattern for q = 2 to 16 and every end condition), so 12 q + 3 rows of LAPACK's
      banded storage over nodes + free unknowns.
    """
    q = int(degree)
    nodes = 2 * int(n_elements) + 1
    free = 2 * q * nodes - {"rollers": 2 * q, "clamped": 4 * q}.get(ends, 0)
    return dict(elements=int(n_elements), degree=q, nodes=nodes, free=free, nnz=8 * q * free,
                band_rows=12 * q + 3, unknowns=nodes + free)


def layer_3d_sizes(nx: int, ny: int, nz: int, ends: str = "rollers", sides: str = "free") -> dict:
    """Sizes of the 3D layer (:class:`ehd_reduced.layer3d.Layer3D`) of nx x ny x nz Q2 cells.

    Its nodes are the grid NX x NY x NZ = (2 nx + 1)(2 ny + 1)(2 nz + 1), numbered x-major, then
    z, then y: node (i, j, k) -> (i NZ + k) NY + j, dof 3 node + component:

    * ``dofs``: the free ones: 3 per node off the platform face (j = NY - 1, all fixed), less
      u_z on the symmetry plane z = 0 and the end and side conditions (inclusion-exclusion over
      the three components; exact);
    * ``bandwidth``: an element spans the nodes (i..i+2, j..j+2, k..k+2), so its dofs run from
      3 node(i, j, k) to 3 node(i + 2, j + 2, k + 2) + 2, 6 NZ NY + 6 NY + 8 apart (+ 5 instead
      of + 8 with one cell through the thickness, ny = 1, where the last node is the platform's);
      between them lie 2 NZ + 2 platform nodes (all three dofs fixed) and, for an element off the
      symmetry plane, two of its columns (NY - 1 nodes, u_z fixed); with nz = 1 every element
      starts on it, and the widest (the cells j = ny - 2 through the thickness, next to the
      platform's; j = 0 when ny = 1) has 4 (2) more of its nodes in its range: the half-bandwidth
      of the free dofs is (NY - 1)(6 NZ + 4) + c, c = 8 (5 for ny = 1, 4 for nz = 1, 3 for both),
      exact with free sides and free ends or nx >= 3, an upper bound otherwise (fixed dofs of
      the ends or sides between; checked against the layer on the 900 meshes nx <= 5, ny <= 4,
      nz <= 5 with every end and side condition, and tests/test_reduced_layer3d.py);
    * ``face``: the loaded face's load entries, 243 per face cell (B, nx nz cells);
    * ``film``: the film's grid on the loaded face, NX x NZ.
    """
    NX, NY, NZ = 2 * nx + 1, 2 * ny + 1, 2 * nz + 1
    off = NY - 1  # nodes per (i, k) column off the platform
    comps = {"rollers": (0,), "clamped": (0, 1, 2), "free": ()}
    side_comps = {"rollers": (2,), "clamped": (0, 1, 2), "free": ()}
    fixed = 0
    for c in range(3):
        sym, end, side = c == 2, c in comps.get(ends, ()), c in side_comps.get(sides, ())
        fixed += (sym * NX * off + end * 2 * off * NZ + side * NX * off
                  - (sym and end) * 2 * off - (end and side) * 2 * off)
    dofs = 3 * NX * off * NZ - fixed
    c = 8 - 3 * (ny == 1) - 4 * (nz == 1) + 2 * (ny == 1 and nz == 1)
    return dict(cells=nx * ny * nz, nodes=NX * NY * NZ, dofs=dofs, bandwidth=(NY - 1) * (6 * NZ + 4) + c,
                face=243 * nx * nz, film=(NX, NZ))


def estimate_layer_3d(nx: int, ny: int, nz: int, ends: str = "rollers", sides: str = "free") -> tuple:
    """(peak, kept) bytes of building the 3D layer of nx x ny x nz cells (:func:`layer_3d_sizes`).

    Its steps, each beside what the ones before keep (U = cells 3321 doubles, the element
    matrices' upper triangles; base = U + 3000 bytes a cell + 0.3 MB; L = 243 nx nz load entries;
    band = (bandwidth + 1) dofs doubles, LAPACK's banded storage):

    peak = 1.05 max(base + 140 kB min(cells, 32),     the element matrices, by chunks of 32 cells
                    base + 70 L,                      the load's assembly
                    base + 30 L + 2.4 U,              the band's positions
                    base + 30 L + 1.1 U + band)       the band summed (then factorised in place);

    kept = band + the load's 16 bytes per entry (what the cached layer holds).

    Measured on this machine (2 cores, 24 GB, Linux, numpy 2.4, scipy 1.17): tracemalloc's peak
    of numpy's allocations inside the constructor (rollers ends and free sides, where the counted
    dofs and bandwidth are exact, unless stated), and for the default mesh the peak RSS of a
    fresh process (:func:`measure_extended`: the whole solve_extended with the 3D layer, width 1,
    the error estimate's coarser 3D layer included):

    ==============================  ======  =========  ==============  ===========  =====  =========
    cells                           dofs    bandwidth  tracemalloc MB  estimate MB  ratio  peak in
    ==============================  ======  =========  ==============  ===========  =====  =========
    1 x 1 x 1 (free, free)          48      47         0.424           0.493        1.16   elements
    4 x 1 x 4                       432     121        2.93            3.16         1.08   elements
    5 x 1 x 8                       1032    217        5.67            6.26         1.10   elements
    6 x 2 x 5                       1576    288        7.48            8.07         1.08   band
    4 x 3 x 3 (free, free)          1080    284        5.55            6.14         1.11   elements
    3 x 2 x 2 (clamped, rollers)    260     133 (144)  2.28            2.45         1.07   elements
    8 x 8 x 2 (free, clamped)       2992    452 (552)  18.4            22.2         1.21   band
    10 x 4 x 4                      4224    472        25.5            27.3         1.07   band
    20 x 1 x 20                     9840    505        65.1            69.9         1.07   band
    12 x 3 x 12                     10800   932        106             113          1.06   band
    200 x 1 x 2                     11208   73         38.6            42.6         1.10   positions
    300 x 1 x 3 (free, free)        24040   97         86.5            95.4         1.10   positions
    60 x 2 x 8                      24064   432        141             151          1.07   band
    30 x 6 x 6                      27504   992        281             298          1.06   band
    40 x 1 x 30                     29240   745        250             267          1.07   band
    40 x 2 x 14                     27632   720        226             241          1.07   band
    20 x 2 x 14 (clamped, clamped)  12948   696 (720)  106             115          1.09   band
    80 x 4 x 20                     156480  2008       2885            3048         1.06   band
    ==============================  ======  =========  ==============  ===========  =====  =========

    (in brackets the counted half-bandwidth where it is an upper bound). The default mesh,
    40 x 2 x 14, in a real solve: peak RSS 231 MB, solve estimate 261 MB (1.13); 80 x 4 x 20 built
    in 14.4 s, 12.6 s of it the factorisation (tracemalloc on). The former assembly (a sparse K,
    its band copied by the factorisation) peaked at 685 MB (tracemalloc) for 40 x 2 x 14 and at
    7.29 GB for 80 x 4 x 20 (its factorisation 150 s). So the estimate is 1.06 to 1.21 times the measured peak
    (tests/test_reduced_memory.py holds the ratio to tracemalloc's peak within 1.0 to 1.25 on five
    small meshes, one for each step that can hold the peak).
    """
    s = layer_3d_sizes(nx, ny, nz, ends, sides)
    cells = s["cells"]
    U = 8.0 * 3321 * cells
    base = U + LAYER3D_FIXED + LAYER3D_PER_CELL * cells
    band = 8.0 * (s["bandwidth"] + 1) * s["dofs"]
    loaded = base + LAYER3D_LOAD_KEPT * s["face"]
    peak = LAYER3D_MARGIN * max(base + LAYER3D_CHUNK * min(cells, LAYER3D_CHUNK_CELLS), base + LAYER3D_LOAD * s["face"],
                                loaded + LAYER3D_INDEX * U, loaded + LAYER3D_BESIDE_BAND * U + band)
    return peak, band + 16.0 * s["face"]


class _Peak:
    """A solve's memory as a sequence of steps: each allocates ``transient`` bytes at its peak
    (what it keeps included) and keeps ``kept`` of them; the peak is the largest kept-before +
    transient. ``parts`` names each step's transient, for the message."""

    def __init__(self):
        self.kept = 0.0
        self.peak = 0.0
        self.parts = {}

    def add(self, name, transient, kept=0.0):
        self.peak = max(self.peak, self.kept + transient)
        self.kept += kept
        self.parts[name] = max(self.parts.get(name, 0.0), transient)
        return self


def _layer_steps(acc, name, s, width_points=0, newton=True, band=True):
    """The plane-strain layer ``s`` (:func:`layer_sizes`) built, factorised (its LU) and, with
    ``newton``, coupled to the film (its band and Newton's iterations on it); ``width_points``:
    the section's span-wise points of the width-averaged film (0 in the slit)."""
    q = s["degree"]
    ke = 8.0 * s["elements"] * (6 * (q + 1)) ** 2
    acc.add(name, LAYER_ASSEMBLY * ke, LAYER_PER_NNZ * s["nnz"])
    bnd = 8.0 * s["band_rows"] * s["unknowns"]
    if band:
        acc.add(name, bnd + LAYER_BAND_PER_NNZ * s["nnz"], bnd)
    acc.add(name, LAYER_LU_PER_NNZ * s["nnz"], LAYER_LU_PER_NNZ * s["nnz"])
    if newton:  # the width-averaged film on the 8 quadrature points of each element
        wq = 8.0 * 8 * s["elements"] * width_points
        acc.add(name, max(LAYER_NEWTON_BANDS * bnd + WIDTH_FILM_BESIDE_BANDS * wq, WIDTH_FILM_QUAD * wq))
    return acc


def _span_film(nx, nz, solve_doubles):
    """The film across the span on an nx x nz grid: the mixing's states, and at the peak of a
    step the film's band (nz + 1 rows over the grid) with its Cholesky copy and coefficients, the
    layer's solve (``solve_doubles``) or the mixing's least squares."""
    n = nx * nz
    return 8.0 * (SPAN_FILM_STATES * n + max(2 * (nz + 1) * n + SPAN_FILM_ARRAYS * n, solve_doubles + 4 * n,
                                              SPAN_FILM_MIXING * n))


def _section_points(r_min):
    """Span-wise points of ehd_reduced.layer.CrossSection for thickness ratios from r_min
    (its quadrature mesh, graded at 1/4 of the thinnest solved ratio R_STEP^k0 <= r_min)."""
    step = 10.0 ** (1.0 / 24.0)
    k0 = int(math.floor(math.log(r_min) / math.log(step) + 1e-9))
    r0 = step ** k0
    return 2 * element_count(1.0, r0, r0, 0.1, 0.25) + 1, r0


def _extended(points, *, kappa, beta, width, ends, sides, degree, h_max, end_fraction, estimate, film,
              layer_3d, xi_ends=None, xi_min=None, sizes_only=False, layers=1, layers_3d=1, problem=None):
    """The steps of an extended solve (:func:`estimate_extended`) in a :class:`_Peak`; ``problem``
    "A" or "B": of inverse_a_extended or inverse_b_extended (:func:`estimate_extended`)."""
    acc = _Peak()
    acc.add("fixed", FIXED, FIXED)
    acc.layer = None
    if problem == "B":  # the Winkler design first (its result kept), then the loop of forward solves
        acc.add("the Winkler design", estimate_inverse("B", points) - FIXED, PER_INVERSE_POINT * (points + 8001))
        estimate, layers, layers_3d = False, 5, 3
    finite = math.isfinite(width)
    sections = finite and sides != "rollers"
    span = film == "span" and finite and (sides != "rollers" or layer_3d is not None)
    if not sections:
        nzs, r0 = (3 if finite else 0), None
    elif xi_min is not None:
        nzs, r0 = _section_points(beta * xi_min / width)
    else:  # the thinnest layer unknown: the section's quadrature graded down to its finest, 1e-6
        nzs, r0 = 2 * element_count(1.0, 1e-6, 1e-6, 0.1, 0.25) + 1, 4e-6
    runs = [(degree, h_max, end_fraction, layer_3d)]
    if estimate:  # solve_extended's second solve at half the resolution, for the error estimate
        m3c = None if layer_3d is None else (max(4, layer_3d[0] // 2), layer_3d[1], max(4, layer_3d[2] // 2))
        runs.append((max(2, degree - 2), min(1.0, 2 * h_max), min(1.0, 2 * end_fraction), m3c))
    for i, (q, hm, ef, m3) in enumerate(runs):
        tag = "" if i == 0 else "coarse "
        if not sizes_only:
            if xi_ends is not None:
                dl, dr = ((beta / kappa) * float(xi) for xi in xi_ends)
            else:  # the end thickness unknown: the finest end elements, 1e-6
                dl = dr = 1e-6 / ef
            s = layer_sizes(element_count(kappa, dl, dr, hm, ef), q, ends)
            if i == 0:
                acc.layer = s
            if i == 0 and layers > 1:  # the layers a loop may find in the cache (extended._LAYERS)
                kept = _layer_steps(_Peak(), "", s).kept
                acc.add(f"{tag}plane-strain layer", (layers - 1) * kept, (layers - 1) * kept)
            _layer_steps(acc, f"{tag}plane-strain layer", s, width_points=nzs)
            acc.add("the Winkler start", estimate_solve(s["nodes"], "auto") - FIXED)
            if sections:
                sec = layer_sizes(element_count(1.0, r0, r0, 0.05, 0.05), max(8, q + 2), sides)
                acc.add("cross-sections", _layer_steps(_Peak(), "", sec, newton=False, band=False).peak)
        if m3 is not None:
            peak3, kept3 = estimate_layer_3d(*m3, ends=ends, sides=sides)
            if i == 0 and layers_3d > 1:  # the 3D layers a loop may find in the cache (extended._LAYERS_3D)
                acc.add(f"{tag}3D layer", (layers_3d - 1) * kept3, (layers_3d - 1) * kept3)
            acc.add(f"{tag}3D layer", peak3, kept3)
            s3 = layer_3d_sizes(*m3, ends=ends, sides=sides)
            acc.add(f"{tag}film on the 3D layer", _span_film(*s3["film"], 3 * s3["dofs"]))
        elif span and not sizes_only:
            nzh = (nzs + 1) // 2
            nn = s["nodes"]  # the span's columns solved at once: the layer's dense compliance, kept
            acc.add(f"{tag}surface compliance", 8.0 * (LAYER_SURFACE_COMPLIANCE * s["free"] * nn + nn * nn),
                    8.0 * nn * nn)
            acc.add(f"{tag}film across the span", _span_film(nn, nzh, 3 * s["free"] * nzh))
        if i == 0:  # the output grid: the result's arrays, and the width-averaged film on it
            width_out = 8.0 * WIDTH_FILM_OUTPUT * points * nzs if sections and not span else 0.0
            acc.add("output grid", PER_EXTENDED_POINT * points + width_out, PER_EXTENDED_POINT / 2 * points)
    if problem == "A" and acc.layer is not None:
        # the surface compliance M = S K^-1 B, dense: B times the identity and K^-1 of that (free
        # dofs x nodes), then M and its condition number, the spline's design matrix and the least
        # squares (nodes x nodes / 2 each); M and the design matrix stay through the verifying
        # solve; the slip on the inverse's fine grid (8001 points, x the section's)
        nn, nf = acc.layer["nodes"], acc.layer["free"]
        acc.add("inverse A's dense compliance", 8.0 * max(LAYER_COMPLIANCE * nf * nn + nn * nn, 4 * nn * nn),
                8.0 * 2 * nn * nn)
        acc.add("the slip on the fine grid", PER_INVERSE_POINT * (points + 8001)
                + 8.0 * WIDTH_FILM_QUAD * 8001 * (nzs if sections else 0))
    return acc


def estimate_extended(points: int, *, kappa, beta, width=math.inf, ends="rollers", sides="free", degree, h_max,
                      end_fraction, estimate=True, film="averaged", layer_3d=None, xi_ends=None, xi_min=None,
                      sizes_only=False, layers=1, layers_3d=1, problem=None) -> float:
    """Estimated peak memory (bytes) of :func:`ehd_reduced.extended.solve_extended` on ``points``
    output points with these options (resolved: ``degree``, ``h_max``, ``end_fraction`` the
    plane-strain layer's mesh, ``layer_3d`` None or the 3D layer's cells).

    The solve's steps, in order, each with its peak and what it keeps (:class:`_Peak`): the
    plane-strain layer (:func:`layer_sizes`: its assembly, its LU, the coupled system's band and
    Newton on it, the width-averaged film on its quadrature points), the Winkler start on its
    nodes, the cross-sections (one section's layer at a time), the 3D layer
    (:func:`estimate_layer_3d`) or the film across the span, the output grid; with ``estimate``
    all again on the half-resolution mesh (3D: max(4, nx // 2) x ny x max(4, nz // 2)) while the
    first is kept. ``xi_ends`` (xi at the two ends) and ``xi_min`` (its minimum) fix the mesh's
    end grading and the sections' span-wise points; None: the finest the meshes can have (an
    upper bound, for a design whose layer is not known yet). ``sizes_only``: only the parts the
    sizes fix alone (the output grid and the 3D layer; a lower bound of the full estimate, for
    the check before the coefficients are built). ``layers``, ``layers_3d``: how many layers of
    this mesh a loop may hold at once (solve_extended's caches keep 4 and 2, and build the next
    beside them).

    ``problem="B"``: inverse_b_extended: the Winkler design (:func:`estimate_inverse`), then its
    loop of forward solves without the error estimate, each with a new layer beside the 4
    plane-strain and 2 3D layers of the caches; the thickness is the design's, unknown here (the
    finest grading). ``problem="A"``: inverse_a_extended: the layer, its dense surface compliance
    (8 free x nodes doubles at its peak, 2 nodes^2 kept), the slip on the inverse's
    fine grid and the verifying forward solve (``estimate`` False)."""
    return _extended(points, kappa=kappa, beta=beta, width=width, ends=ends, sides=sides, degree=degree,
                     h_max=h_max, end_fraction=end_fraction, estimate=estimate, film=film, layer_3d=layer_3d,
                     xi_ends=xi_ends, xi_min=xi_min, sizes_only=sizes_only, layers=layers,
                     layers_3d=layers_3d, problem=problem).peak


def check_extended(what: str, points: int, max_memory=None, **options) -> float:
    """:func:`check` of :func:`estimate_extended` (``options`` its keywords) for ``what``: raise
    MemoryLimitError if the estimate is above the limit, naming the largest part (the 3D layer
    with ``layer_3d``, its cells, dofs and band; the plane-strain mesh; the film on the output
    grid) and what to change. Returns the limit."""
    acc = _extended(points, **options)
    total = acc.peak
    lim = limit(max_memory)
    if total <= lim:
        return lim
    part, size = max(acc.parts.items(), key=lambda kv: kv[1])
    m3 = options.get("layer_3d")
    if "3D layer" in part and m3 is not None:
        cells = m3 if not part.startswith("coarse") else (max(4, m3[0] // 2), m3[1], max(4, m3[2] // 2))
        s = layer_3d_sizes(*cells, ends=options.get("ends", "rollers"), sides=options.get("sides", "free"))
        hint = (f"the {part}, layer_3d={tuple(m3)!r} cells (nx, ny, nz) = {' x '.join(map(str, cells))}: "
                f"{s['dofs']:.3g} dofs, half-bandwidth {s['bandwidth']:.3g}, about {fmt_bytes(size)} with its "
                f"banded Cholesky; use fewer layer_3d cells")
    elif "plane-strain" in part or part == "cross-sections":
        hint = (f"the {part}: degree {options.get('degree')}, h_max {options.get('h_max'):g}, end_fraction "
                f"{options.get('end_fraction'):g}, about {fmt_bytes(size)}; use a coarser mesh (larger h_max, "
                f"lower degree)")
    elif part == "output grid":
        hint = f"the output grid and the film on it, about {fmt_bytes(size)}"
    else:
        hint = f"the {part}, about {fmt_bytes(size)}"
    from .errors import MemoryLimitError
    raise MemoryLimitError(what, total, lim, hint)


def measure_extended(points: int = 1001, **options) -> dict:
    """Peak RSS (bytes) of one :func:`ehd_reduced.extended.solve_extended` in a fresh process
    against :func:`estimate_extended`: dict(options, n, estimate, measured, ratio). ``options``:
    solve_extended's keywords beside the fixed case (gamma 2e-4, kappa 0.2, phi0 8e-6, p0_bar 30,
    beta 0.02, nu 0.45, xi = 0.6 + 0.4 cos(x / 2)), e.g. ``width=1.0, layer_3d=(80, 4, 20)``.

    Measured as :func:`measure`: the kernel's high-water mark reset just before the solve, less
    the resident size then; the code paths (one solve on a coarse mesh, the caches emptied after
    it) are in place before, so only the solve counts (sections included: their cache is
    emptied too).

    Measured on this machine (2 cores, 24 GB), with today's layer.py and layer3d.py (in brackets:
    the former layer.py, assembled K and SuperLU), peak RSS against the estimate:

    ===========================================  ===========  ===========  =====
    options                                      measured MB  estimate MB  ratio
    ===========================================  ===========  ===========  =====
    (defaults: the slit, rollers)                7.2          26.7         3.7
    ends="free"                                  57.4         78.5         1.37
    ends="free", h_max=0.005                     495          555          1.12
    h_max=0.002                                  348          431          1.24
    points=1e6                                   117          170          1.46
    width=1, points=2e5 (averaged film)          762          892          1.17
    width=1, ends="free", h_max=0.01             255 (244)    289          1.13 (1.18)
    width=1, degree=2, h_max=0.002               285 (309)    348          1.22 (1.12)
    width=1, film="span", h_max=0.01             523 (142)    714          1.36 (5.0)
    width=1, layer_3d=True (40 x 2 x 14)         231          261          1.13
    width=1, layer_3d=(80, 4, 20)                2963         3068         1.04
    inverse_a_extended, ends="free", h_max=0.01  3354 (1833)  4359         1.30 (2.4)
    ===========================================  ===========  ===========  =====

    The span film's and inverse A's rows are the dense surface compliance (2.5 and 8 doubles per
    free dof x node at its peak, LAYER_SURFACE_COMPLIANCE and LAYER_COMPLIANCE), which the former
    SuperLU solves did not need.
    """
    import json
    import subprocess
    import sys
    code = f"""
import json, numpy as np
from ehd_reduced import extended, memory
n, options = {points!r}, {options!r}
{_MEASURE_PRELUDE}kw = dict(gamma=2e-4, kappa=0.2, phi0=8e-6, p0_bar=30.0, beta=0.02, nu=0.45, max_memory='inf')
est = []
check = memory.check_extended
def record(what, points, max_memory=None, **o):
    if not o.get('sizes_only'):
        est.append(memory.estimate_extended(points, **o))
    return check(what, points, max_memory, **o)
memory.check_extended = record
warm = dict(options, layer_3d=(2, 1, 2) if options.get('layer_3d') else None)
warm.pop('h_max', None)
extended.solve_extended(xi, 0.0, x=np.linspace(-5, 5, 11), **warm, **kw)
extended.clear_caches()
est.clear()
base = status('VmRSS')
with open('/proc/self/clear_refs', 'w') as f:
    f.write('5')
extended.solve_extended(xi, 0.0, x=np.linspace(-5, 5, n), **options, **kw)
peak = status('VmHWM')
print(json.dumps(dict(options=repr(options), n=n, estimate=max(est), measured=peak - base)))
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    d = json.loads(r.stdout)
    d["ratio"] = d["estimate"] / max(d["measured"], 1.0)
    return d
