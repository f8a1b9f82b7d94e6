"""``python -m ehd3d``: run a scene (under mpirun), design a layer against it, the benchmark, or the validation.

    mpirun -n 2 python3 -m ehd3d run scenes/fig3b-table1-2d.toml --level coarse --out results/fig3b-2d

Exit status of ``run``: 0 converged; 1 the solve failed (the reason on stderr
and in run.json); 2 bad input (scene, option, output directory), found before
anything is built. An error on one MPI rank ends every rank (MPI_Abort).
"""
from __future__ import annotations

import argparse
import sys

from ehd_reduced import cmdline, names


def build_parser() -> argparse.ArgumentParser:
    from geo.scene import LAYER_ENDS, LAYER_SIDES, LAYER_SOLVERS, LEVELS
    ap = cmdline.ArgumentParser(prog="python -m ehd3d", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="solve one scene and write its outputs")
    r.add_argument("scene", help="scene TOML file")
    r.add_argument("--level", choices=LEVELS, default=None, help="mesh level (default: the scene's)")
    r.add_argument("--out", required=True, help="output directory (new, empty, or an earlier output of ehd3d)")
    r.add_argument("--no-fields", action="store_true", help="skip the VTX field files")
    r.add_argument("--no-png", action="store_true", help="skip the PNG pictures")
    r.add_argument("--nu", type=float, help="override the layer's Poisson ratio, in [0, 0.5] (0.5: the mixed form, incompressible)")
    r.add_argument("--flow-factor", type=float, help="flow rate over the design's, in (0, 1e6]; outlet pressure held")
    r.add_argument("--thin-floor", type=float, help="override the mesh's thin-spot floor, in (0, 1) of max Delta")
    r.add_argument("--layer-ends", choices=LAYER_ENDS, help="override the layer's end faces")
    r.add_argument("--layer-sides", choices=LAYER_SIDES, help="override the layer's side faces (3D)")
    r.add_argument("--fluid-model", choices=names.FLUID_MODELS,
                   help="override the scene's [fluid] model")
    r.add_argument("--layer-solver", choices=LAYER_SOLVERS,
                   help="override the scene's [solver] layer_solver (ldlt: MUMPS LDL^T; direct: MUMPS LU; "
                        "iterative: MINRES/CG + BoomerAMG; auto: ldlt where it fits in memory, else iterative)")
    r.add_argument("--memory-limit", type=float, metavar="GB",
                   help="refuse a level whose memory estimate exceeds GB (default: 90 %% of this machine's "
                        "memory, or EHD_MEMORY_LIMIT_GB)")
    sub.add_parser("design", help="a layer whose 3D midplane gap meets a target (see ehd3d.design)", add_help=False)
    sub.add_parser("design-report", help="ehd3d design for the appendix scenes, and the table", add_help=False)
    sub.add_parser("bench", help="cost and error per mesh level (see ehd3d.bench)", add_help=False)
    sub.add_parser("validate", help="the appendix scenes at several levels against the reduced model", add_help=False)
    sub.add_parser("layer-map", help="where the Winkler and extended layer models hold (see ehd3d.layer_map)",
                   add_help=False)
    sub.add_parser("layer-check", help="a scene's layer alone: 3D elasticity against the reduced layer model "
                   "(see ehd3d.layer_check)", add_help=False)
    return ap


def _run(args) -> int:
    from .run import run
    ov = dict(fields=False if args.no_fields else None, png=False if args.no_png else None, nu=args.nu,
              flow_factor=args.flow_factor, thin_floor=args.thin_floor,
              layer_ends=args.layer_ends, layer_sides=args.layer_sides, fluid_model=args.fluid_model,
              layer_solver=args.layer_solver)
    info = run(args.scene, args.out, level=args.level, overrides={k: v for k, v in ov.items() if v is not None},
               memory_limit_gb=args.memory_limit)
    return 0 if info["converged"] else 1


def main(argv=None) -> int:
    if argv is None:
        argv = sys.argv[1:]
    if argv and argv[0] == "validate":
        from .validate import main as validate_main
        return validate_main(argv[1:])
    if argv and argv[0] == "design-report":
        from .design_report import main as report_main
        return report_main(argv[1:])
    if argv and argv[0] == "design":
        from .design import main as design_main
        return design_main(argv[1:])
    if argv and argv[0] == "layer-map":
        from .layer_map import main as map_main
        return map_main(argv[1:])
    if argv and argv[0] == "layer-check":
        from .layer_check import main as check_main
        return check_main(argv[1:])
    if argv and argv[0] == "bench":
        from .bench import main as bench_main
        return bench_main(argv[1:])
    args = build_parser().parse_args(argv)
    from geo.parallel import main as guarded
    return guarded(lambda: _run(args), prog="ehd3d run")
