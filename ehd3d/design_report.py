"""``python -m ehd3d design-report``: ``ehd3d design`` for the appendix scenes, and the table.

    python3 -m ehd3d design-report --ranks 2 --out validation/design

Each scene is designed by its own ``mpirun -n RANKS python3 -m ehd3d design SCENE --level LEVEL
--out OUT/SCENE`` (LEVEL: fine for the 2D scenes, medium in 3D, unless --level is given) (a fresh MPI job each, as a user would run it); then OUT/report.md gets one row
per scene: the reduced model's layer in 3D (iteration 0, on the loop's level), the designed
layer's error on the confirmation level, iterations, time, and why a design failed.
A name ending in ``-sides-clamped`` is the scene without that suffix designed with
``--layer-sides clamped`` (the layer's side faces bonded; the W = L/10 scenes' second side
condition). ``--reuse`` keeps the designs already in OUT (their design.json) and only writes
the table.
Exit status: 0 when every design converged, 1 otherwise (the table is written either way).
"""
from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import time
from pathlib import Path

from ehd_reduced import cmdline

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_SCENES = ("fig3b-table1-2d", "fig3b-table2-2d", "fig6a-table1-2d", "fig6a-table2-2d",
                  "fig3b-table1-wL", "fig3b-table2-wL", "fig6a-table1-wL", "fig6a-table2-wL",
                  "fig3b-table1-wL10", "fig3b-table2-wL10", "fig6a-table1-wL10", "fig6a-table2-wL10",
                  "fig3b-table1-wL10-sides-clamped", "fig3b-table2-wL10-sides-clamped",
                  "fig6a-table1-wL10-sides-clamped", "fig6a-table2-wL10-sides-clamped")
VARIANT = "-sides-clamped"  # a scene name with this suffix: the scene designed with --layer-sides clamped


def _scene(name: str):
    """(scene file, extra ``ehd3d design`` options) of a name of the table."""
    if name.endswith(VARIANT):
        return ROOT / "scenes" / f"{name[: -len(VARIANT)]}.toml", ["--layer-sides", "clamped"]
    return ROOT / "scenes" / f"{name}.toml", []


def build_parser() -> argparse.ArgumentParser:
    ap = cmdline.ArgumentParser(prog="python -m ehd3d design-report", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="results/design", help="output directory (default %(default)s)")
    ap.add_argument("--scenes", nargs="+", default=list(DEFAULT_SCENES), metavar="NAME",
                    help="scene names under scenes/, NAME-sides-clamped for the scene with bonded layer sides "
                         "(default: the twelve appendix scenes and the four W = L/10 ones with clamped sides)")
    ap.add_argument("--ranks", type=int, default=2, help="MPI ranks per design, in [1, 256] (default 2)")
    ap.add_argument("--level", default=None, choices=("coarse", "medium", "fine"),
                    help="the loop's level, confirmed on the next finer one (default: fine for the 2D scenes, "
                         "where a solve takes seconds and the roller end's boundary layer needs it, medium in 3D)")
    ap.add_argument("--tolerance", default=None, type=float,
                    help="design tolerance (default: 0.005 for 2D and W = L, 0.01 for W = L/10, the goals)")
    ap.add_argument("--reuse", action="store_true", help="keep the designs already in OUT; only write the table")
    return ap


def _tolerance(name: str, given):
    if given is not None:
        return given
    return 0.01 if name.endswith(("-wL10", "-wL10" + VARIANT)) else 0.005


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if not 1 <= args.ranks <= 256:
        print(f"error: --ranks must lie in [1, 256]; got {args.ranks}", file=sys.stderr)
        return 2
    scenes = []
    for name in args.scenes:
        p, extra = _scene(name)
        if not p.is_file():
            print(f"error: --scenes: no scene {name!r} (no {p})", file=sys.stderr)
            return 2
        scenes.append((name, p, extra))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for name, path, extra in scenes:
        target = out / name
        if args.reuse and (target / "design.json").is_file():
            continue
        level = args.level or ("fine" if name.endswith("-2d") else "medium")
        # run from the checkout with the scene's path relative to it: the records and scene.toml name
        # scenes/NAME.toml, not the directory of the clone that ran them
        cmd = ["mpirun", "-n", str(args.ranks), sys.executable, "-m", "ehd3d", "design",
               str(path.relative_to(ROOT)), "--level",
               level, "--tolerance", str(_tolerance(name, args.tolerance)), *extra, "--out", str(target.resolve())]
        print("design-report:", " ".join(cmd), flush=True)
        t0 = time.perf_counter()
        rc = subprocess.call(cmd, cwd=ROOT)
        print(f"design-report: {name}: exit {rc} after {time.perf_counter() - t0:.0f} s", flush=True)
    rows, ok = [], True
    for name, *_ in scenes:
        f = out / name / "design.json"
        if not f.is_file():
            rows.append(f"| {name} | – | – | – | – | – | – | no design.json (the run was refused: see its output) |")
            ok = False
            continue
        d = json.loads(f.read_text())
        ok &= bool(d["converged"])
        red = d["reduced_model"]["error_3d"].get(d["loop_level"])
        model = d["reduced_model"].get("model", "–")
        t = d.get("wall_time_s", float("nan"))
        if d["converged"]:
            designed = f"{100 * d['final_error']:.2f} % ({d['confirm_level']})"
        else:
            done = [(h["error"], h["level"]) for h in d["history"] if h.get("error") is not None]
            last = [e for e in done if e[1] == done[-1][1]] if done else []
            designed = "missed" + (f": best {100 * min(last)[0]:.2f} % ({last[0][1]})" if last else "")
        why = "" if d["converged"] else re.split(r";? \(?errors: ", d.get("error") or "")[0]
        rows.append(f"| {name} | {d['tolerance']:g} | {model} | "
                    + (f"{100 * red:.2f} % ({d['loop_level']})" if red is not None else "–")
                    + f" | {designed} | {d['iterations']} | {t / 60:.1f} | {why} |")
    text = ("# Designs against the 3D reference (`python3 -m ehd3d design`)\n\n"
            f"Written by `python3 -m ehd3d design-report` ({args.ranks} MPI ranks; the loop on the "
            f"{args.level + ' level' if args.level else 'fine level in 2D and the medium level in 3D'}, the "
            "confirmation on the next finer level). Error = max |midplane gap - target| / max target over the "
            "interface nodes. *Reduced model*: the model of the design's fit, the one ehd_reduced.layer_models' auto "
            "rule picks for the scene's layer (design.json's reduced_model: its reason and expected error; \"extended\" "
            "in a design made before the rule); *reduced model in 3D*: that model's fit of the target solved by "
            "ehd3d on the loop level (iteration 0); *designed*: the design's error on the "
            "confirmation level. Time: the whole design (every 3D solve, the reduced fits, the CAD files), minutes "
            "on this machine.\n\n"
            "| scene | tolerance | reduced model | reduced model in 3D | designed | iterations | time (min) | "
            "why it failed |\n"
            "|---|---|---|---|---|---|---|---|\n" + "\n".join(rows) + "\n")
    (out / "report.md").write_text(text)
    print(f"design-report: wrote {out / 'report.md'}")
    return 0 if ok else 1
