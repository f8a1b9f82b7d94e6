"""Benchmark of the 3D reference: cost and discretisation error per mesh level and
layer solver.

For one scene (default fig3b, Table I, W = L, half domain) each level, layer
solver and rank count runs in its own process (``mpirun -n RANKS python3 -m
ehd3d run --layer-solver S --no-fields --no-png``), so that peak memory is that
run's own. The table gives dofs, time per phase (mesh, layer setup: assembly
and, for the direct solver, its LU factorisation; layer solves; fluid assembly,
fluid factorisations and solves), coupling iterations, the iterative layer's
Krylov iterations (total and per solve), peak memory (sum over ranks and the
largest rank), the midplane gap's max difference from the same level's direct
run (solver error) and from the finest level's run (discretisation error;
levels are nested: every coarse node is a node of the finer meshes).

    python3 -m ehd3d bench [--scene FILE] [--levels coarse medium] [--ranks 2 [1 ...]]
                           [--layer-solvers direct iterative] [--fluid-model M] [--out DIR] [--json]

Runs of the fine level and above take gigabytes: on a shared machine run the
whole bench under ``flock /tmp/ehd-heavy.lock``.
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np
from ehd_reduced import cmdline, names

ROOT = Path(__file__).resolve().parents[1]


def _gap(path):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return np.array([float(r["x"]) for r in rows]), np.array([float(r["gap_3d"]) for r in rows])


def _row(info, level, solver, ranks, d):
    t = info["times_s"]
    fs = info["fluid_stats"]
    ls = info.get("layer_stats") or {}
    its = ls.get("iterations") or []
    return dict(level=level, solver=info.get("layer_solver", solver), ranks=ranks, failed=False,
                dofs_fluid=info["dofs"]["fluid"], dofs_solid=info["dofs"]["solid"],
                mesh_s=t["mesh_s"], setup_s=t["setup_s"],
                layer_setup_s=t.get("phase_solid_setup_factorise_s"),
                layer_solve_s=float(sum(ls.get("solve_s") or [])),
                layer_iterations=int(sum(its)), layer_iterations_per_solve=its,
                fluid_assembly_s=fs.get("assembly_s"), fluid_solve_s=fs.get("solve_s"),
                factorisations=fs.get("factorisations"), coupling_s=t["coupling_s"],
                wall_s=info["wall_time_s"], iterations=info["coupling"]["iterations"],
                peak_mb=info["peak_rss_mb"]["sum"], peak_rank_mb=info["peak_rss_mb"]["max_rank"],
                gap_vs_reduced=info["gap_difference"]["max"], dir=str(d))


def run_levels(scene, levels, ranks, out, layer_solvers=(None,), extra=()):
    """One run per (level, layer solver, ranks), in that order; returns the rows."""
    from .validate import launch
    rows = []
    ranks_list = [ranks] if isinstance(ranks, int) else list(ranks)
    for level in levels:
        for solver in layer_solvers:
            for n in ranks_list:
                name = level + ("" if solver is None else f"-{solver}") + ("" if len(ranks_list) == 1 else f"-{n}rank")
                d = out / name
                opts = list(extra) + ([] if solver is None else ["--layer-solver", solver])
                info = launch(scene, level, d, n, opts, tag="bench")
                if not info.get("converged"):
                    print(info.get("stderr_tail", ""), file=sys.stderr)
                    rows.append(dict(level=level, solver=solver or "scene", ranks=n, failed=True,
                                     error=info.get("error")))
                    continue
                rows.append(_row(info, level, solver, n, d))
    ok = [r for r in rows if not r["failed"]]
    if ok:
        finest = [r for r in ok if r["level"] == ok[-1]["level"]]
        ref = next((r for r in finest if r["solver"] == "direct"), finest[0])
        xf, gf = _gap(Path(ref["dir"]) / "gap_midplane.csv")
        for r in ok:
            x, g = _gap(Path(r["dir"]) / "gap_midplane.csv")
            r["gap_vs_finest"] = float(np.abs(g - np.interp(x, xf, gf)).max()) if r["level"] != ref["level"] else 0.0
            r["gap_vs_finest_rel"] = r["gap_vs_finest"] / float(np.abs(gf).max())
            direct = next((q for q in ok if q["level"] == r["level"] and q["solver"] == "direct"), None)
            if direct is not None:
                xd, gd = _gap(Path(direct["dir"]) / "gap_midplane.csv")
                r["gap_vs_direct"] = float(np.abs(g - gd).max()) if np.array_equal(x, xd) else float("nan")
    return rows


def _f(v, fmt):
    return "" if v is None else format(v, fmt)


def table(rows, scene, ranks=None):
    head = ("| level | layer solver | ranks | dofs fluid | dofs solid | mesh (s) | layer setup (s) | layer solves (s) | "
            "layer its (per solve) | fluid assembly (s) | fluid LU + solves (s) | coupling its | wall (s) | "
            "peak memory (MB, sum / max rank) | gap vs direct | gap vs finest | gap vs reduced |")
    lines = [f"scene {scene}", "", head, "|" + "---|" * 17]
    for r in rows:
        if r["failed"]:
            lines.append(f"| {r['level']} | {r['solver']} | {r['ranks']} | failed |" + " |" * 13)
            continue
        per = r["layer_iterations_per_solve"]
        its = f"{r['layer_iterations']} ({', '.join(map(str, per))})" if per else "-"
        lines.append(
            f"| {r['level']} | {r['solver']} | {r['ranks']} | {r['dofs_fluid']} | {r['dofs_solid']} | {r['mesh_s']:.1f} | "
            f"{_f(r['layer_setup_s'], '.1f')} | {r['layer_solve_s']:.1f} | {its} | {_f(r['fluid_assembly_s'], '.1f')} | "
            f"{_f(r['fluid_solve_s'], '.1f')} | {r['iterations']} | {r['wall_s']:.1f} | "
            f"{r['peak_mb']:.0f} / {r['peak_rank_mb']:.0f} | {_f(r.get('gap_vs_direct'), '.1e') or '-'} | "
            f"{r['gap_vs_finest']:.2e} ({100 * r['gap_vs_finest_rel']:.2f} %) | {r['gap_vs_reduced']:.2e} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = cmdline.ArgumentParser(prog="python3 -m ehd3d bench", description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default=str(ROOT / "scenes" / "fig3b-table1-wL.toml"))
    from geo.scene import LEVELS

    ap.add_argument("--levels", nargs="+", default=["coarse", "medium"], choices=LEVELS)
    ap.add_argument("--ranks", type=cmdline.int_in(1, 256), nargs="+", default=[2], help="MPI ranks, in [1, 256] (several: one run each)")
    from geo.scene import LAYER_SOLVERS
    ap.add_argument("--layer-solvers", nargs="+", choices=LAYER_SOLVERS, default=None,
                    help="one run per layer solver (default: the scene's [solver] layer_solver)")
    ap.add_argument("--fluid-model", choices=names.FLUID_MODELS, default=None,
                    help="override the scene's fluid model in every run")
    ap.add_argument("--out", default=str(ROOT / "results" / "bench3d"))
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--nu-sweep", action="store_true",
                    help="instead: the layer alone, displacement Q2 vs mixed Q2/Q1, nu = 0.3 ... 0.499 (2D)")
    args = ap.parse_args(argv)
    if args.nu_sweep:
        rows = nu_sweep(levels=tuple(args.levels))
        print(json.dumps(rows, indent=1) if args.json else nu_table(rows))
        return 0
    import geo
    try:
        geo.load(args.scene)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
    except (ValueError, OSError) as exc:
        cmdline.error(exc)
        return 2
    extra = [] if args.fluid_model is None else ["--fluid-model", args.fluid_model]
    rows = run_levels(args.scene, args.levels, args.ranks, out, tuple(args.layer_solvers or (None,)), extra)
    if args.json:
        print(json.dumps(rows, indent=1))
    else:
        print(table(rows, Path(args.scene).name))
    return 0 if all(not r["failed"] for r in rows) else 1


def nu_sweep(scene_path=None, levels=("coarse", "medium"), nus=(0.3, 0.45, 0.49, 0.499), comm=None):
    """Layer alone under the reduced model's pressure, pure-displacement Q2 against the
    mixed Q2/Q1 form, for several Poisson ratios: the interface displacement at x = 0
    and its max difference from the mixed form on the finest level. Returns rows."""
    import ufl
    from dolfinx import fem
    from dolfinx import mesh as dmesh
    from dolfinx.fem.petsc import assemble_vector
    from mpi4py import MPI
    from petsc4py import PETSc

    import geo
    from .regions import boundary_facets, facet_tags
    from .solid import Solid
    from .units import MM

    comm = MPI.COMM_WORLD if comm is None else comm
    scene = geo.load(scene_path or ROOT / "scenes" / "fig3b-table1-2d.toml")
    des = scene.design()
    pscale = scene.system.pressure_scale
    L, H = scene.L / MM, scene.H / MM
    kL = des.kappa * L
    rows = []
    for level in levels:
        g = geo.build(scene, level=level, comm=comm)
        smesh, *_ = dmesh.create_submesh(g.mesh, g.mesh.topology.dim, g.cell_tags.find(geo.tags.SOLID))
        facets = boundary_facets(smesh, L=L, H=H, W=None, part="solid")
        ft = facet_tags(smesh, {"interface": facets["interface"]}, {"interface": 1})
        Qs = fem.functionspace(smesh, ("Lagrange", 2))
        pfun = fem.Function(Qs)
        pfun.interpolate(lambda x: des.forward.pressure_at(np.clip(x[0] / kL, -1 / des.kappa, 1 / des.kappa)) * pscale)
        for nu in nus:
            for form in ("mixed", "displacement"):
                s = Solid(smesh, facets, E=scene.E, nu=nu, ends=scene.boundary.layer_ends, formulation=form)
                v = ufl.TestFunctions(s.S)[0] if form == "mixed" else ufl.TestFunction(s.S)
                n = ufl.FacetNormal(smesh)
                ds = ufl.Measure("ds", domain=smesh, subdomain_data=ft)
                b = assemble_vector(fem.form(-pfun * ufl.inner(n, v) * ds(1)))
                b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
                arr = b.array.copy()
                b.destroy()
                sol = s.solve(np.arange(arr.size), arr)
                u = sol.sub(0).collapse() if form == "mixed" else sol
                X = u.function_space.tabulate_dof_coordinates()
                on = np.abs(X[:, 1] - H) < 1e-9
                uy = u.x.array.reshape(-1, 2)[on, 1]
                xs = X[on, 0]
                pts = comm.allgather(np.c_[xs, uy])
                P = np.concatenate(pts)
                P = P[np.argsort(P[:, 0])]
                _, keep = np.unique(P[:, 0].round(9), return_index=True)
                P = P[keep]
                rows.append(dict(level=level, nu=nu, formulation=form, dofs=s.dofs, x=P[:, 0], uy=P[:, 1]))
                s.ksp.destroy()
    finest = levels[-1]
    out = []
    for r in rows:
        ref = next(q for q in rows if q["level"] == finest and q["nu"] == r["nu"] and q["formulation"] == "mixed")
        diff = np.abs(r["uy"] - np.interp(r["x"], ref["x"], ref["uy"])).max() / np.abs(ref["uy"]).max()
        out.append(dict(level=r["level"], nu=r["nu"], formulation=r["formulation"], dofs=r["dofs"],
                        uy_at_0_um=float(np.interp(0.0, r["x"], r["uy"]) * 1e3), rel_diff_vs_finest_mixed=float(diff)))
    return out


def nu_table(rows):
    lines = ["| level | nu | formulation | dofs | u_y(x=0) (um) | max rel. diff. vs finest mixed |", "|---|---|---|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['level']} | {r['nu']} | {r['formulation']} | {r['dofs']} | {r['uy_at_0_um']:.4f} | "
                     f"{r['rel_diff_vs_finest_mixed']:.2e} |")
    return "\n".join(lines)
