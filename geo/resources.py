"""Size and memory of a scene's mesh and solve, known before anything is built.

A mesh level's cell counts fix the number of unknowns exactly (structured
blocks; Taylor-Hood Q2/Q1 in the fluid, mixed Q2/Q1 in the layer, each field
on its own submesh), and the peak memory of a run follows from them. The
model below is fitted to the validation's measured peak resident memory
(sum over 2 MPI ranks, MUMPS LU for both fields; validation/runs/*/run.json):

* about 200 MB per rank for Python, dolfinx and PETSc;
* 3D: the LU factors grow as n^(4/3) for n unknowns (nested dissection on a
  3D grid): 1522 MB x (n / 1e5)^(4/3), which with the base gives 0.47, 1.18 and
  11.2 GB for the W = L coarse, medium and fine levels (measured 0.46, 1.21
  and 11.2);
* 2D: n log n: 2 kB x n x max(1, log2(n) / 15) (fine: 61 MB, measured 58).

Meshing alone (``python -m geo mesh``, one rank) took 204, 222 and 352 MB for
1920, 15360 and 122880 cells (fig3b W = L medium, fine, finer): 1.2 kB per
cell over the base; the estimate uses 2 kB.

:func:`check` refuses a level whose estimate exceeds the limit, before any
mesh is built, with the estimate in the message. The limit is 90 % of this
machine's memory (or of the cgroup's limit); ``EHD_MEMORY_LIMIT_GB`` or an
explicit ``limit_gb`` overrides it.
"""
from __future__ import annotations

import math
import os

BASE_MB_PER_RANK = 200.0
LU3D_MB = 1522.0
LU2D_KB_PER_DOF = 2.0
MESH_KB_PER_CELL = 2.0
ENV_LIMIT = "EHD_MEMORY_LIMIT_GB"


def dofs(scene, level=None) -> dict:
    """Exact numbers of cells and unknowns of ``scene`` at ``level`` (fluid and solid)."""
    c = scene.mesh.counts(level)
    if scene.dimension == 2:
        nz = None
        ncomp = 2
    else:
        nz = c.nz if scene.symmetry else 2 * c.nz
        ncomp = 3
    def q2q1(ny):
        dims = [c.nx, ny] + ([] if nz is None else [nz])
        q2 = math.prod(2 * d + 1 for d in dims)
        q1 = math.prod(d + 1 for d in dims)
        return ncomp * q2 + q1, math.prod(dims)
    fl, cf = q2q1(c.ny_fluid)
    so, cs = q2q1(c.ny_solid)
    return dict(fluid=fl, solid=so, cells_fluid=cf, cells_solid=cs)


AUTO_ITERATIVE_SOLID_DOFS = 100_000
LAYER_SOLVERS = ("direct", "iterative", "auto")


def auto_layer_solver(dimension: int, solid_dofs: int) -> str:
    """The layer solver that ``"auto"`` stands for: ``"iterative"`` (MINRES/CG with
    multigrid, memory linear in the unknowns) for a 3D layer of at least
    AUTO_ITERATIVE_SOLID_DOFS unknowns, else ``"direct"`` (MUMPS LU: faster on
    small layers and on every 2D one)."""
    return "iterative" if dimension == 3 and solid_dofs >= AUTO_ITERATIVE_SOLID_DOFS else "direct"


def layer_solver_for(scene, level=None, choice: str | None = None) -> str:
    """``choice`` (default: the scene's ``[solver] layer_solver``, else "auto") with
    "auto" resolved by :func:`auto_layer_solver` on the level's unknowns."""
    if choice is None:
        choice = getattr(scene.solver, "layer_solver", None) or "auto"
    if choice not in LAYER_SOLVERS:
        raise ValueError(f"layer solver must be one of {', '.join(LAYER_SOLVERS)}; got {choice!r}")
    if choice == "auto":
        return auto_layer_solver(scene.dimension, dofs(scene, level)["solid"])
    return choice


def solve_estimate_mb(scene, level=None, ranks: int = 1) -> float:
    """Peak resident memory (MB, summed over ranks) of ``ehd3d run`` at ``level``."""
    d = dofs(scene, level)
    n = d["fluid"] + d["solid"]
    if scene.dimension == 3:
        lu = LU3D_MB * (n / 1e5) ** (4.0 / 3.0)
    else:
        lu = LU2D_KB_PER_DOF * n * max(1.0, math.log2(max(n, 2)) / 15.0) / 1024.0
    return BASE_MB_PER_RANK * ranks + lu


def mesh_estimate_mb(scene, level=None, ranks: int = 1) -> float:
    """Peak resident memory (MB, summed over ranks) of ``geo mesh`` at ``level``."""
    d = dofs(scene, level)
    return BASE_MB_PER_RANK * ranks + MESH_KB_PER_CELL * (d["cells_fluid"] + d["cells_solid"]) / 1024.0


def machine_memory_mb() -> float:
    """This machine's memory (MB), or the cgroup's limit if that is lower."""
    total = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemTotal:"):
                    total = float(line.split()[1]) / 1024.0
                    break
    except OSError:
        pass
    for p in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            v = open(p).read().strip()
            if v.isdigit():
                mb = int(v) / 2**20
                if total is None or mb < total:
                    total = mb
        except OSError:
            pass
    return total if total is not None else 8192.0


def limit_mb(limit_gb: float | None = None) -> tuple[float, str]:
    """The memory limit (MB) and where it comes from."""
    if limit_gb is not None:
        return float(limit_gb) * 1024.0, "the --memory-limit option"
    env = os.environ.get(ENV_LIMIT)
    if env:
        try:
            v = float(env)
        except ValueError:
            raise ValueError(f"{ENV_LIMIT}={env!r} is not a number of GB") from None
        if not (v > 0 and math.isfinite(v)):
            raise ValueError(f"{ENV_LIMIT}={env!r} must be a positive number of GB")
        return v * 1024.0, ENV_LIMIT
    return 0.9 * machine_memory_mb(), "90 % of this machine's memory"


def check(scene, level=None, ranks: int = 1, what: str = "solve", limit_gb: float | None = None) -> float:
    """The estimate (MB); ValueError if it exceeds the limit, saying both and how to raise it."""
    if limit_gb is not None and not (limit_gb > 0 and math.isfinite(limit_gb)):
        raise ValueError(f"--memory-limit must be a positive number of GB; got {limit_gb!r}")
    est = (solve_estimate_mb if what == "solve" else mesh_estimate_mb)(scene, level, ranks)
    lim, src = limit_mb(limit_gb)
    if est > lim:
        d = dofs(scene, level)
        c = scene.mesh.counts(level)
        counts = f"nx {c.nx}, ny_fluid {c.ny_fluid}, ny_solid {c.ny_solid}" + ("" if c.nz is None else f", nz {c.nz}")
        raise ValueError(
            f"{scene.source}: [mesh] level {level or scene.mesh.level} ({counts}: "
            f"{d['cells_fluid'] + d['cells_solid']:.3g} cells, {d['fluid'] + d['solid']:.3g} unknowns) needs about "
            f"{est / 1024:.3g} GB to {'mesh' if what == 'mesh' else 'solve'} on {ranks} rank(s), above the limit "
            f"of {lim / 1024:.3g} GB ({src}); use a coarser level or smaller [mesh.coarse] counts, or raise the "
            f"limit with --memory-limit GB or {ENV_LIMIT}")
    return est
