"""``python3 -m ehd3d layer-map``: where each reduced layer model can be trusted.

Runs the 2D and 3D references over the two numbers that decide it and compares the paper's
Winkler layer and the extended layer (ehd_reduced.extended) with them:

* 2D, fine level: the fig3b and fig6a designs (Table I; beta/kappa = 0.29 and 0.90) with the
  layer's Poisson ratio nu from 0.3 to 0.499 (``--nu``): the thickness-compressibility number
  Pi = (beta / kappa)^2 / (1 - 2 nu) from 0.2 to 400;
* 3D, medium level, Reynolds-film fluid (``--fluid-model lubrication``, within 0.2 % of
  Navier-Stokes on these scenes): the fig3b design (a slender layer, Delta_max / x_c = 0.29)
  and the fig6a design (a thick one, 0.90), each with Table I and Table II, half-widths
  W / L = 1, 0.3, 0.1, 0.03, free and clamped layer sides: the section's thickness over its
  half-width, Delta_max / W from 0.06 to 6.

Each point's error is max |gap - reference| / max reference gap on the midplane, for the
Winkler layer, the extended layer with the width-averaged film (the default) and, in 3D, with
the film across the span (``film="span"``) and with the layer as one 3D body and the span film
(``layer_3d=True``), both evaluated here on the same runs. Writes
OUT/map.csv, OUT/map.png (the map) and OUT/runs/ (the reference runs; ``--reuse`` keeps
converged ones). About 5 minutes on 2 cores.
"""
from __future__ import annotations

import argparse
import csv
import math
import re
import sys
from pathlib import Path

import numpy as np
from ehd_reduced import cmdline

ROOT = Path(__file__).resolve().parent.parent
NU_2D = (0.3, 0.4, 0.46, 0.49, 0.499)
CASES_2D = ("fig3b-table1-2d", "fig6a-table1-2d")
WIDTHS = (1.0, 0.3, 0.1, 0.03)
Z_GRADING = {1.0: 1000.0, 0.3: 100.0, 0.1: 30.0, 0.03: 10.0}  # as the scenes grade toward the side walls
BASES_3D = ("fig3b-table1-wL", "fig3b-table2-wL", "fig6a-table1-wL", "fig6a-table2-wL")
SIDES = ("free", "clamped")


def variant(base: Path, width: float, dest: Path) -> Path:
    """The base scene with another half-width (and the side-wall grading for it)."""
    text = base.read_text()
    text = re.sub(r"(?m)^width\s*=.*$", f"width = {width!r}  # W / L (layer-map variant of {base.name})", text)
    text = re.sub(r"(?m)^z_grading\s*=.*$", f"z_grading = {Z_GRADING[width]!r}", text)
    dest.write_text(text)
    return dest


def points(work: Path):
    """(name, scene path, level, extra options, overrides dict) of every map point."""
    out = []
    for case in CASES_2D:
        for nu in NU_2D:
            out.append((f"{case}-nu{nu}", ROOT / "scenes" / f"{case}.toml", "fine", ["--nu", str(nu)], dict(nu=nu)))
    scenes = work / "scenes"
    scenes.mkdir(parents=True, exist_ok=True)
    for base in BASES_3D:
        for width in WIDTHS:
            path = variant(ROOT / "scenes" / f"{base}.toml", width, scenes / f"{base}-w{width}.toml")
            for sides in SIDES:
                out.append((f"{base}-w{width}-{sides}", path, "medium",
                            ["--fluid-model", "lubrication", "--layer-sides", sides], dict(sides=sides)))
    return out


def _errors(run_dir: Path):
    """(Winkler, extended) max |gap - reference| / max reference gap from a run's gap_midplane.csv
    (ehd3d run writes both models' gaps beside its own)."""
    rows = list(csv.DictReader(open(run_dir / "gap_midplane.csv")))
    if "gap_extended" not in rows[0]:
        raise RuntimeError(f"{run_dir}: gap_midplane.csv has no gap_extended column (an older ehd3d run?)")
    ref = np.array([float(r["gap_3d"]) for r in rows])
    win = np.array([float(r["gap_reduced"]) for r in rows])
    ext = np.array([float(r["gap_extended"]) for r in rows])
    scale = float(np.abs(ref).max())
    return float(np.abs(win - ref).max() / scale), float(np.abs(ext - ref).max() / scale)


def build(work: Path, ranks: int, reuse: bool):
    from geo.scene import load

    from .validate import extra_models, launch
    rows = []
    for name, path, level, extra, ov in points(work):
        info = launch(path, level, work / "runs" / name, ranks, extra, tag="layer-map", reuse=reuse)
        if not info.get("converged"):
            raise RuntimeError(f"layer-map: the reference run {name} failed: {info.get('error')}")
        scene = load(path)
        win, exe = _errors(work / "runs" / name)
        _, ref, models = extra_models(path, work / "runs" / name, info)
        (span_err, span_ms), (err3, ms3) = [
            (None, None) if models[key] is None else
            (float(np.abs(models[key][0] - ref).max() / np.abs(ref).max()), 1e3 * models[key][1])
            for key in ("span", "3d")]
        d = scene.design()
        nu = ov.get("nu", scene.system.nu)
        rows.append(dict(point=name, dimension=scene.dimension, level=level, nu=nu,
                         width=scene.W / scene.L if scene.dimension == 3 else math.inf,
                         sides=ov.get("sides", "") if scene.dimension == 3 else "",
                         beta_over_kappa=d.beta / d.kappa, Pi=(d.beta / d.kappa) ** 2 / (1 - 2 * nu),
                         delta_over_W=(d.beta / (scene.W / scene.L)) if scene.dimension == 3 else 0.0,
                         error_winkler=win, error_extended=exe, error_extended_span=span_err, error_extended_3d=err3,
                         extended_ms=1e3 * info["extended_model"]["solve_time_s"], extended_span_ms=span_ms,
                         extended_3d_ms=ms3,
                         reference_wall_s=info.get("wall_time_s")))
    return rows


def plot(rows, path: Path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (a, b, c) = plt.subplots(1, 3, figsize=(16, 4.8))
    r2 = [r for r in rows if r["dimension"] == 2]
    for case, mk in zip(CASES_2D, "os"):
        rr = sorted((r for r in r2 if r["point"].startswith(case)), key=lambda r: r["Pi"])
        pi = [r["Pi"] for r in rr]
        a.loglog(pi, [100 * r["error_winkler"] for r in rr], mk + "-", color="C3", label=f"Winkler, {case[:5]}")
        a.loglog(pi, [100 * r["error_extended"] for r in rr], mk + "-", color="C0", label=f"extended, {case[:5]}")
    a.set_xlabel(r"$\Pi = (\beta/\kappa)^2 / (1 - 2\nu)$")
    a.set_ylabel("max |gap - reference| / max gap (%)")
    a.set_title("2D slit (plane strain), fine level")
    from matplotlib.lines import Line2D
    r3 = [r for r in rows if r["dimension"] == 3]
    marks = {}
    for ax, sides in zip((b, c), SIDES):
        for base, mk, ls in zip(BASES_3D, "o^sv", ("-", "-", "--", "--")):
            rr = sorted((r for r in r3 if r["sides"] == sides and r["point"].startswith(base)),
                        key=lambda r: r["delta_over_W"])
            if not rr:
                continue
            dw = [r["delta_over_W"] for r in rr]
            marks[base] = (mk, ls, f"{base[:5]} (Delta/x_c {rr[0]['beta_over_kappa']:.2f}), nu {rr[0]['nu']}")
            ax.loglog(dw, [100 * r["error_winkler"] for r in rr], mk + ls, color="C3")
            ax.loglog(dw, [100 * r["error_extended"] for r in rr], mk + ls, color="C0")
            ax.loglog(dw, [np.nan if r["error_extended_span"] is None else 100 * r["error_extended_span"] for r in rr],
                      mk + ls, color="C2", mfc="none")
            ax.loglog(dw, [np.nan if r.get("error_extended_3d") is None else 100 * r["error_extended_3d"] for r in rr],
                      mk + ls, color="C4", lw=2)
        ax.set_xlabel(r"$\Delta_{max} / W$ (layer thickness over channel half-width)")
        ax.set_title(f"3D, medium level, Reynolds film, {sides} layer sides")
    models = [Line2D([], [], color=c_, label=n) for c_, n in
              (("C3", "Winkler"), ("C0", "extended (averaged film)"), ("C2", "extended, span film"),
               ("C4", "extended, 3D layer + span film"))]
    designs = [Line2D([], [], color="0.3", marker=m, ls=ls_, label=t) for m, ls_, t in marks.values()]
    a.legend(fontsize=7)
    b.legend(handles=models, fontsize=7, loc="lower left")
    c.legend(handles=designs, fontsize=7, loc="upper left")
    for ax in (a, b, c):
        ax.axhline(1.0, color="k", lw=0.6, ls=":")
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    """The command line (SIGTERM/SIGINT unwind it and remove its build directory: geo.parallel.main)."""
    from geo.parallel import main as guarded
    return guarded(lambda: _main(argv), prog="ehd3d layer-map")


def _main(argv=None) -> int:
    ap = cmdline.ArgumentParser(prog="python3 -m ehd3d layer-map", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "results" / "layer-map"), help="output directory")
    ap.add_argument("--ranks", type=int, default=2, help="MPI ranks per reference run, in [1, 256]")
    ap.add_argument("--reuse", action="store_true", help="keep converged reference runs of an earlier map in OUT/runs")
    args = ap.parse_args(argv)
    if not 1 <= args.ranks <= 256:
        print(f"error: --ranks must lie in [1, 256]; got {args.ranks}", file=sys.stderr)
        return 2
    from ehd_reduced._io import OutputDir, OutputError, describe_os_error
    target = Path(args.out).resolve()
    try:
        od = OutputDir(target, tool="ehd3d layer-map")
    except OutputError as exc:
        cmdline.error(exc)
        return 2
    try:
        with od:
            if args.reuse and (target / "runs").is_dir():
                import shutil
                shutil.copytree(target / "runs", od.tmp / "runs", dirs_exist_ok=True)
            rows = build(od.tmp, args.ranks, args.reuse)
            keys = list(rows[0])
            with open(od.tmp / "map.csv", "w", newline="") as fh:
                w = csv.DictWriter(fh, fieldnames=keys)
                w.writeheader()
                w.writerows(rows)
            plot(rows, od.tmp / "map.png")
            od.commit()
    except (OutputError, RuntimeError) as exc:
        cmdline.error(exc)
        return 1
    except OSError as exc:
        cmdline.error(describe_os_error(exc))
        return 1
    print(f"layer-map: wrote {target / 'map.csv'} and {target / 'map.png'}")
    return 0
