"""Size and memory of a scene's mesh and solve, known before anything is built.

A mesh level's cell counts fix the number of unknowns exactly (structured
blocks; Taylor-Hood Q2/Q1 in the fluid, mixed Q2/Q1 in the layer, each field
on its own submesh), and the peak memory of a run follows from them, the
fluid model and the layer solver. The model below is fitted to measured peak
resident memory (sum over 2 MPI ranks, fig3b W = L, ``--no-fields --no-png``;
the validation's run.json records for MUMPS LU in both fields, and
``ehd3d bench`` runs of the other combinations):

* about 200 MB per rank for Python, dolfinx and PETSc;
* 3D Navier-Stokes or Stokes fluid, MUMPS LU of its Jacobian: the factors grow
  as n^(4/3) for n unknowns (nested dissection on a 3D grid):
  1650 MB x (n_fluid / 1e5)^(4/3) (fine: 2.9 GB; measured 2.85, the difference
  between the two fluid models with the iterative layer);
* 3D lubrication film: its unknowns are the interface's, nothing to count;
* 3D layer, direct (MUMPS LU): 2000 MB x (n_solid / 1e5)^(4/3) (fine: 8.0 GB;
  measured 7.9 with the film); ldlt (MUMPS LDL^T, one factor of the symmetric
  matrix): LDLT3D_SOLID_MB x (n_solid / 1e5)^(4/3) (measured on the fine level
  of 223 128 layer unknowns with the film: 3.36 GB in all against 5.60 GB with
  LU). Both LU terms with the base give 0.47, 1.19 and
  11.3 GB for the coarse, medium and fine levels (validation: 0.46, 1.21, 11.2);
* 3D layer, iterative (MINRES/CG with BoomerAMG): linear in the unknowns,
  ITER3D_KB_PER_DOF kB per unknown (the Q2 matrix, BoomerAMG's copy and
  hierarchy: about 60 bytes per matrix entry, 170 entries per row, most of it
  BoomerAMG's conversion of the matrix), measured 9.2, 10.5 and 10.45 kB on the
  medium and fine levels and on a 671 000-unknown layer (on one rank 10.0 kB on
  the fine level). The finer level of fig3b-table1-wL (1.66 million layer
  unknowns) with the lubrication film: estimated 17.4 GB, measured 17.37 GB;
  with Navier-Stokes its fluid LU alone would need about 41 GB;
* 2D: n log n: 2 kB x n x max(1, log2(n) / 15) for all unknowns (fine: 61 MB,
  measured 58); an iterative 2D layer is counted as LU too (an upper bound).

Meshing alone (``python -m geo mesh``, one rank) took 204, 222 and 352 MB for
1920, 15360 and 122880 cells (fig3b W = L medium, fine, finer): 1.2 kB per
cell over the base; the estimate uses 2 kB.

:func:`check` refuses a level whose estimate exceeds the limit, before any
mesh is built, with the estimate in the message. The limit is 90 % of this
machine's memory (or of the cgroup's limit); ``EHD_MEMORY_LIMIT_GB`` or an
explicit ``limit_gb`` overrides it.

``ehd3d layer-check`` (the layer alone, Q2 displacement, MUMPS LU, one rank):
LAYER_CHECK_MB x (n / 1e5)^(4/3) over the base for n = 3 (2 nx + 1)(2 ny + 1)(2 nz + 1)
unknowns (measured peaks 1.08 GB at 40 x 4 x 14 cells, 63 423 unknowns, and 4.49 GB at the
default 80 x 4 x 28, 247 779; the estimate gives 1.07 and 5.4 GB): :func:`layer_check_estimate_mb`.

:func:`auto_layer_solver` is the rule behind ``[solver] layer_solver = "auto"``.
"""
from __future__ import annotations

import math
import os

from .scene import LAYER_SOLVERS  # ("auto", "ldlt", "direct", "iterative")

BASE_MB_PER_RANK = 200.0
LU3D_MB = 1522.0  # both fields' LU on their total unknowns (the model before the solvers were told apart)
LU3D_FLUID_MB = 1650.0
LU3D_SOLID_MB = 2000.0
LDLT3D_SOLID_MB = 1000.0
ITER3D_KB_PER_DOF = 10.5
LU2D_KB_PER_DOF = 2.0
MESH_KB_PER_CELL = 2.0
LAYER_CHECK_MB = 1600.0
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


def auto_layer_solver(ldlt_estimate_mb: float, limit: float, dimension: int = 3) -> str:
    """The layer solver that ``"auto"`` stands for: MUMPS LDL^T (exact, and on the fine level
    of fig3b W = L 3-6 times faster than the iterative one, faster on every smaller or 2D
    case; LU's answer at about half its memory) when a run with it is estimated to fit in
    ``limit`` (MB), else the iterative one (Krylov + BoomerAMG: memory linear in the
    unknowns, a third of LU's on the fine level)."""
    if dimension == 2 or ldlt_estimate_mb <= limit:
        return "ldlt"
    return "iterative"


def layer_solver_for(scene, level=None, choice: str | None = None, limit_gb: float | None = None) -> str:
    """``choice`` (default: the scene's ``[solver] layer_solver``, else "auto") with "auto"
    resolved by :func:`auto_layer_solver`: ldlt if the run's estimate with it on one rank
    (the rule does not depend on the rank count) is within the memory limit
    (:func:`limit_mb`: ``limit_gb``, EHD_MEMORY_LIMIT_GB or 90 % of this machine)."""
    if choice is None:
        choice = getattr(scene.solver, "layer_solver", None) or "auto"
    if choice not in LAYER_SOLVERS:
        raise ValueError(f"layer solver must be one of {', '.join(LAYER_SOLVERS)}; got {choice!r}")
    if choice == "auto":
        ldlt = solve_estimate_mb(scene, level, 1, layer_solver="ldlt")
        return auto_layer_solver(ldlt, limit_mb(limit_gb)[0], scene.dimension)
    return choice


def solve_estimate_mb(scene, level=None, ranks: int = 1, layer_solver: str | None = None,
                      fluid_model: str | None = None, limit_gb: float | None = None) -> float:
    """Peak resident memory (MB, summed over ranks) of ``ehd3d run`` at ``level``, with
    ``layer_solver`` ("ldlt", "direct", "iterative" or "auto"; default: the scene's) and
    ``fluid_model`` (default: the scene's ``[fluid] model``); ``limit_gb`` resolves "auto"."""
    d = dofs(scene, level)
    solver = layer_solver if layer_solver in ("ldlt", "direct") else layer_solver_for(scene, level, layer_solver, limit_gb)
    model = fluid_model or getattr(getattr(scene, "fluid", None), "model", None) or "navier-stokes"
    if scene.dimension == 3:
        fluid = 0.0 if model == "lubrication" else LU3D_FLUID_MB * (d["fluid"] / 1e5) ** (4.0 / 3.0)
        if solver == "iterative":
            layer = ITER3D_KB_PER_DOF * d["solid"] / 1024.0
        else:
            coef = LDLT3D_SOLID_MB if solver == "ldlt" else LU3D_SOLID_MB
            layer = coef * (d["solid"] / 1e5) ** (4.0 / 3.0)
        work = fluid + layer
    else:
        n = d["solid"] + (0 if model == "lubrication" else d["fluid"])
        work = LU2D_KB_PER_DOF * n * max(1.0, math.log2(max(n, 2)) / 15.0) / 1024.0
    return BASE_MB_PER_RANK * ranks + work


def mesh_estimate_mb(scene, level=None, ranks: int = 1) -> float:
    """Peak resident memory (MB, summed over ranks) of ``geo mesh`` at ``level``."""
    d = dofs(scene, level)
    return BASE_MB_PER_RANK * ranks + MESH_KB_PER_CELL * (d["cells_fluid"] + d["cells_solid"]) / 1024.0


def layer_check_estimate_mb(nx: int, ny: int, nz: int) -> float:
    """Peak resident memory (MB) of ``ehd3d layer-check`` with ``nx x ny x nz`` Q2 cells."""
    n = 3.0 * (2 * nx + 1) * (2 * ny + 1) * (2 * nz + 1)
    return BASE_MB_PER_RANK + LAYER_CHECK_MB * (n / 1e5) ** (4.0 / 3.0)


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
    if what == "solve":
        est = solve_estimate_mb(scene, level, ranks, limit_gb=limit_gb)
    else:
        est = mesh_estimate_mb(scene, level, ranks)
    lim, src = limit_mb(limit_gb)
    how = ""
    if what == "solve" and scene.dimension == 3:
        model = getattr(getattr(scene, "fluid", None), "model", None) or "navier-stokes"
        how = f" with the {layer_solver_for(scene, level, limit_gb=limit_gb)} layer solver and the {model} fluid"
    if est > lim:
        d = dofs(scene, level)
        c = scene.mesh.counts(level)
        counts = f"nx {c.nx}, ny_fluid {c.ny_fluid}, ny_solid {c.ny_solid}" + ("" if c.nz is None else f", nz {c.nz}")
        raise ValueError(
            f"{scene.source}: [mesh] level {level or scene.mesh.level} ({counts}: "
            f"{d['cells_fluid'] + d['cells_solid']:.3g} cells, {d['fluid'] + d['solid']:.3g} unknowns) needs about "
            f"{est / 1024:.3g} GB to {'mesh' if what == 'mesh' else 'solve'} on {ranks} rank(s){how}, above the limit "
            f"of {lim / 1024:.3g} GB ({src}); use a coarser level or smaller [mesh.coarse] counts, or raise the "
            f"limit with --memory-limit GB or {ENV_LIMIT}")
    return est
