"""``python -m ehd3d``: run a scene (under mpirun), or the benchmark.

    mpirun -n 2 python3 -m ehd3d run scenes/fig3b-table1-2d.toml --level coarse --out results/fig3b-2d
"""
from __future__ import annotations

import argparse
import sys


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m ehd3d", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="solve one scene and write its outputs")
    r.add_argument("scene", help="scene TOML file")
    r.add_argument("--level", default=None, help="mesh level (default: the scene's)")
    r.add_argument("--out", required=True, help="output directory")
    r.add_argument("--no-fields", action="store_true", help="skip the VTX field files")
    r.add_argument("--no-png", action="store_true", help="skip the PNG pictures")
    r.add_argument("--nu", type=float, help="override the layer's Poisson ratio (stability sweeps)")
    r.add_argument("--flow-factor", type=float, help="flow rate over the design's, outlet pressure held")
    r.add_argument("--thin-floor", type=float, help="override the mesh's thin-spot floor (fraction of max)")
    r.add_argument("--layer-ends", choices=("rollers", "free", "clamped"), help="override the layer's end faces")
    r.add_argument("--layer-sides", choices=("free", "clamped", "rollers"), help="override the layer's side faces")
    sub.add_parser("bench", help="cost and error per mesh level (see ehd3d.bench)", add_help=False)
    if argv is None:
        argv = sys.argv[1:]
    sub.add_parser("validate", help="the appendix scenes at several levels against the reduced model", add_help=False)
    if argv and argv[0] == "validate":
        from .validate import main as validate_main
        return validate_main(argv[1:])
    if argv and argv[0] == "bench":
        from .bench import main as bench_main
        return bench_main(argv[1:])
    args = ap.parse_args(argv)
    if args.cmd == "run":
        from .run import run
        try:
            ov = dict(fields=False if args.no_fields else None, png=False if args.no_png else None, nu=args.nu,
                      flow_factor=args.flow_factor, thin_floor=args.thin_floor,
                      layer_ends=args.layer_ends, layer_sides=args.layer_sides)
            info = run(args.scene, args.out, level=args.level, overrides={k: v for k, v in ov.items() if v is not None})
        except (ValueError, FileNotFoundError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        return 0 if info["converged"] else 1
    return 2
