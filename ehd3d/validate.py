"""Validation: the 3D and 2D references against the reduced model, with the 3D
discretisation error bounded, in one command.

    python3 -m ehd3d validate [--scenes NAME ...] [--levels coarse medium fine] [--ranks N]
                              [--out validation] [--reuse] [--no-stability] [--replot]

For every scene (default: the paper's twelve appendix scenes in scenes/) and
level, ``python3 -m ehd3d run`` runs in its own process (run.json and gap CSVs
under ``validation/runs/<scene>-<level>/``; no fields). Then, per scene, on the
nodes of the coarsest mesh (the levels are nested, so these are nodes of every
level):

* the observed order p of the midplane gap from the three finest levels
  (max-norm ratio of successive differences, constant refinement ratio r = 2),
  the Richardson extrapolation gap_ext = gap_1 + (gap_1 - gap_2)/(r^p - 1) and
  the fine-grid convergence index GCI = 1.25 |gap_1 - gap_2| / (r^p - 1) / gap_1
  (Celik et al., J. Fluids Eng. 130, 078001, 2008); if p falls outside [0.5, 4]
  the formal order 2 is used and the table says so;
* the reduced model's difference from gap_ext: max and L2 over x at z = 0, and
  for 3D the span-wise gap at x = 0 against the reduced value there;
* wall time, dofs, coupling iterations and peak memory per level, and the
  reduced model's run time.

It writes ``validation/report.md`` with the table, ``validation/gap_midplane.png``
(gap curves per case, as the paper's appendix figure, with the span-wise gaps
as insets), ``validation/work_precision.png`` and the report's "Error against
run time" table (each level of the reference and each reduced model: Winkler,
the extended layer with the averaged and the span film, the 3D layer, and the
one ``ehd_reduced.layer_models`` picks) and ``validation/summary.json``.
``--replot`` rewrites the report and pictures from summary.json alone. The
stability sweep (``STABILITY``) runs stiff and extreme cases, each with its
numbers (iterations, the layer's max strain, the gap against the reduced model,
and with two levels a mesh study) or its recorded failure and why: nu = 0.499,
0.4999 and 0.5 (the mixed form with 1/lambda = 0), the thin-spot floor at
0.5 %, 2 % and 10 % (above fig3b's thinnest point, 5.2 % of the largest: the
layer is lifted to the floor there and run.json says where), 2, 10 and 100
times the design flow rate (100 x needs continuation in the flow rate: the
run retries with it when the direct coupling diverges), the paper's slip
cases fig2a and fig3a (b/H up to 10) in 2D and 3D (scenes/stability/), and a
very narrow channel W = L/100.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from ehd_reduced._io import save_figure, write_json, write_text
from ehd_reduced import cmdline

ROOT = Path(__file__).resolve().parents[1]
APPENDIX = tuple(f"{c}-{t}-{w}" for c in ("fig3b", "fig6a") for t in ("table1", "table2") for w in ("wL", "wL10", "2d"))
# The stability sweep: (variant, scene under scenes/, levels, extra `ehd3d run` options). One level
# is a single run; two levels are a mesh study (the change of the midplane gap between them). The
# first four are the sweep of issue 10 item 2; the rest the stiff and extreme cases of item 4.
STABILITY = (("nu=0.499", "fig3b-table1-wL", ("medium",), ["--nu", "0.499"]),
             ("thin floor 0.5 %", "fig3b-table1-wL", ("medium",), ["--thin-floor", "0.005"]),
             ("thin floor 2 %", "fig3b-table1-wL", ("medium",), ["--thin-floor", "0.02"]),
             ("2 x design flow rate", "fig3b-table1-wL", ("medium",), ["--flow-factor", "2"]),
             ("nu=0.4999", "fig3b-table1-wL", ("coarse", "medium"), ["--nu", "0.4999"]),
             ("nu=0.5 (mixed form, 1/lambda = 0)", "fig3b-table1-wL", ("coarse", "medium"), ["--nu", "0.5"]),
             ("10 x design flow rate", "fig3b-table1-wL", ("coarse", "medium"), ["--flow-factor", "10"]),
             ("100 x design flow rate", "fig3b-table1-2d", ("medium", "fine"), ["--flow-factor", "100"]),
             ("100 x design flow rate", "fig3b-table1-wL", ("medium",), ["--flow-factor", "100"]),
             ("slip fig2a (b/H up to 10)", "stability/fig2a-table1-2d", ("medium", "fine"), []),
             ("slip fig3a (two patches, b/H up to 10)", "stability/fig3a-table1-2d", ("medium", "fine"), []),
             ("slip fig3a (two patches, b/H up to 10)", "stability/fig3a-table1-wL", ("coarse", "medium"), []),
             ("narrow channel W = L/100", "stability/fig3b-table1-wL100", ("coarse", "medium"), []),
             ("thinnest point below the floor (10 %)", "fig3b-table1-wL", ("coarse", "medium"), ["--thin-floor", "0.1"]))
SENSITIVITY = (("fig3b-table1-2d", "medium", "layer ends free", ["--layer-ends", "free"]),
               ("fig3b-table1-2d", "medium", "layer ends clamped", ["--layer-ends", "clamped"]),
               ("fig3b-table1-wL", "medium", "layer sides clamped", ["--layer-sides", "clamped"]),
               ("fig3b-table1-wL", "medium", "layer sides rollers (plane strain)", ["--layer-sides", "rollers"]),
               ("fig3b-table1-wL10", "medium", "layer sides clamped", ["--layer-sides", "clamped"]),
               ("fig3b-table2-wL10", "medium", "layer sides clamped", ["--layer-sides", "clamped"]),
               ("fig6a-table1-wL10", "medium", "layer sides clamped", ["--layer-sides", "clamped"]),
               ("fig6a-table2-wL10", "medium", "layer sides clamped", ["--layer-sides", "clamped"]))
R = 2.0


def _read_csv(path):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def launch(scene, level, out, ranks, extra=(), *, tag="validate", reuse=False, fields=False):
    """One ``mpirun -n RANKS python3 -m ehd3d run SCENE --level LEVEL --out OUT`` in its own
    process (so that its peak memory is its own), then its run.json as a dict (the one
    launcher of ``ehd3d validate`` and ``ehd3d bench``).

    ``extra``: more ``ehd3d run`` options (``--layer-solver``, ``--fluid-model``, ``--nu`` ...);
    ``fields``: keep the VTX fields and PNGs (default: ``--no-fields --no-png``); ``reuse``:
    return OUT's converged run.json without running. A run that leaves no run.json gives
    ``converged: false`` and ``error`` with the exit status and the last ``error:`` line of its
    stderr. Added keys: ``subprocess_wall_s`` (the launch's wall time), ``returncode``
    (None when reused), ``command`` (the ``ehd3d run ...`` part) and, on failure,
    ``stderr_tail`` (the last 2000 characters)."""
    out = Path(out)
    cmd = ["mpirun", "-n", str(ranks), sys.executable, "-m", "ehd3d", "run", str(scene), "--level", level,
           "--out", str(out)] + ([] if fields else ["--no-fields", "--no-png"]) + [str(a) for a in extra]
    if reuse and (out / "run.json").exists():
        info = json.loads((out / "run.json").read_text())
        if info.get("converged"):
            info.update(reused=True, returncode=None, command=" ".join(cmd[3:]))
            return info
    print(f"{tag}:", " ".join(cmd[3:]), flush=True, file=sys.stderr)  # progress: stdout is the result's
    t0 = time.perf_counter()
    r = subprocess.run(cmd, cwd=ROOT, text=True, capture_output=True)
    info = None
    if (out / "run.json").exists():
        try:
            info = json.loads((out / "run.json").read_text())
        except ValueError:
            info = None
    if info is None:
        err = r.stderr.strip()
        why = next((ln for ln in reversed(err.splitlines()) if ln.startswith("error:")), err[-500:])
        info = dict(converged=False, error=f"no run.json (exit {r.returncode}): {why}")
    info.update(subprocess_wall_s=time.perf_counter() - t0, returncode=r.returncode, command=" ".join(cmd[3:]))
    if r.returncode != 0 or not info.get("converged"):
        info["stderr_tail"] = (r.stdout[-1000:] + r.stderr[-1000:]).strip()
    print(f"{tag}:   {'converged' if info.get('converged') else 'FAILED: ' + str(info.get('error'))} "
          f"({info['subprocess_wall_s']:.1f} s)", flush=True, file=sys.stderr)
    return info


def _run(scene, level, out, ranks, extra=(), reuse=False):
    return launch(scene, level, out, ranks, extra, tag="validate", reuse=reuse)


def level_builds(scene_path, levels):
    """How each level of a scene is built (geo.mesh.level_summary: counts, x grading, z map, edge
    zone), level -> dict; an empty dict where the scene cannot be read."""
    try:
        import geo
        from geo.mesh import level_summary
        sc = geo.load(scene_path)
        return {lv: level_summary(sc, lv) for lv in levels}
    except (ImportError, ValueError, OSError) as exc:
        print(f"validate: no level description for {scene_path}: {exc}", flush=True)
        return {}


# Why the levels are built as they are (docs/mesh-study.md has the measurements).
LEVELS_WHY = (
    "Levels double every cell count (nested meshes: the grading maps are fixed, so every coarse node is a node "
    "of the finer levels and the refinement ratio is 2 in every direction), so the observed order and GCI apply. "
    "x: the nodes equidistribute 1 + x_grading x (the layer's and the designed gap's slopes), shortest cells where "
    "the profile varies fastest. y: uniform cells across the gap (Q2 holds the parabola) and through the layer "
    "(3D: one Q2 cell at the coarse level; the mesh study found 1 -> 2 -> 4 cells change the gap by 2e-3 and 2e-4). "
    "z (3D): the two-scale edge map: the layer's free side face bulges and the flow crowds into the bulged edge "
    "(an edge gap of up to 15 H carries most of the flux), within a few Delta_max of the side wall; cells spread "
    "over that zone (length scale 2 Delta_max), geometric ones next to the wall for the fluid's side-wall layer "
    "(s_w = W / (z_grading - 1) = 0.05 mm), few in the centre. The earlier single geometric map (z_grading 1000, "
    "coarse nz 4) left the edge zone unresolved at the coarse and medium levels: on fig3b Table II W = L the "
    "midplane gap changed by 2.7 % from nz = 8 to 16 and by 0.03 % from 16 to 32, hence the observed order 0.73 "
    "and the GCI 4.9 % of that validation (docs/mesh-study.md).")


def gci(phi_levels):
    """Observed order, extrapolated values and fine-grid GCI from >= 3 nested levels
    (coarse first). Returns dict(p, p_used, formal, ext, gci_rel)."""
    f3, f2, f1 = phi_levels[-3:]
    e21, e32 = f1 - f2, f2 - f3
    n21, n32 = np.abs(e21).max(), np.abs(e32).max()
    p = float(np.log(n32 / n21) / np.log(R)) if n21 > 0 and n32 > 0 else float("nan")
    formal = not (np.isfinite(p) and 0.5 <= p <= 4.0)
    pu = 2.0 if formal else p
    ext = f1 + e21 / (R**pu - 1.0)
    g = 1.25 * np.abs(e21) / (R**pu - 1.0) / np.abs(f1)
    return dict(p=p, p_used=pu, formal=formal, ext=ext, gci_rel=g)


def analyse(name, runs, levels):
    """Per-scene numbers from the runs of its levels (dict level -> (dir, info))."""
    ok = [lv for lv in levels if runs[lv][1].get("converged")]
    res = dict(scene=name, levels={})
    for lv in levels:
        d, info = runs[lv]
        res["levels"][lv] = dict(converged=bool(info.get("converged")), error=info.get("error"),
                                 reused=bool(info.get("reused")),
                                 wall_s=info.get("wall_time_s"), dofs=info.get("dofs"),
                                 iterations=info.get("coupling", {}).get("iterations"),
                                 peak_mb=(info.get("peak_rss_mb") or {}).get("sum"),
                                 fluid_model=info.get("fluid_model"), layer_solver=info.get("layer_solver"))
    if len(ok) < 2:
        res["error"] = f"only {len(ok)} level(s) converged"
        return res
    base = _read_csv(runs[ok[0]][0] / "gap_midplane.csv")
    x = base["x"]
    phis = []
    for lv in ok:
        c = _read_csv(runs[lv][0] / "gap_midplane.csv")
        phis.append(np.interp(x, c["x"], c["gap_3d"]))
    finest = _read_csv(runs[ok[-1]][0] / "gap_midplane.csv")
    red_time = runs[ok[-1]][1]["times_s"].get("reduced_solve_s")
    res.update(x=x.tolist(), reduced_time_s=red_time)
    if len(ok) >= 3:
        g = gci(phis)
        ext = g["ext"]
        res.update(p=g["p"], p_used=g["p_used"], formal_order=g["formal"], gci_max=float(g["gci_rel"].max()),
                   gci_at_0=float(np.interp(0.0, x, g["gci_rel"])))
    else:
        ext = phis[-1]
        res.update(p=None, gci_max=None, note="fewer than 3 levels: no GCI; differences are to the finest level")
    gred = np.interp(x, finest["x"], finest["gap_reduced"])
    diff = gred - ext
    res.update(gap_ext=ext.tolist(), gap_reduced=gred.tolist(), diff_max=float(np.abs(diff).max()),
               diff_l2=float(np.sqrt(np.trapezoid(diff**2, x) / (x[-1] - x[0]))),
               x_of_diff_max=float(x[np.argmax(np.abs(diff))]))
    if "gap_extended" in finest:  # the extended layer model (ehd3d run writes it beside the Winkler one)
        gxt = np.interp(x, finest["x"], finest["gap_extended"])
        dx = gxt - ext
        res.update(gap_extended=gxt.tolist(), diff_max_extended=float(np.abs(dx).max()),
                   x_of_diff_max_extended=float(x[np.argmax(np.abs(dx))]),
                   extended_time_s=(runs[ok[-1]][1].get("extended_model") or {}).get("solve_time_s"))
    res["level_errors"] = {lv: float(np.abs(ph - ext).max()) for lv, ph in zip(ok, phis)}
    span = runs[ok[-1]][0] / "gap_spanwise.csv"
    if span.exists():
        sp = _read_csv(span)
        g0 = float(np.interp(0.0, finest["x"], finest["gap_reduced"]))
        dev = np.abs(sp["gap_3d"] - g0) / g0
        res.update(span_z=sp["z"].tolist(), span_gap=sp["gap_3d"].tolist(), span_reduced_at_0=g0,
                   span_dev_centre=float(dev[0]), span_dev_max=float(dev.max()),
                   edge_zone_z=float(sp["z"][np.argmax(dev > 0.01)]) if np.any(dev > 0.01) else None)
    return res


#: the reduced models that validate and layer-map evaluate on a 3D run beside the run's own two:
#: (key, solve_extended options, the run's CSV column and run.json record if ehd3d run wrote them)
EXTRA_MODELS = (("span", dict(film="span"), "gap_extended_span", "extended_model_span"),
                ("3d", dict(film="span", layer_3d=True), None, None))


def extra_models(scene: Path, run_dir: Path, info: dict):
    """The extended model with the film across the span, and with the layer as one 3D body and
    the span film, on a 3D run's layer, material and sides: (x, gap_3d, {key: (gap, solve time
    s) or None}) on the run CSV's x (key of :data:`EXTRA_MODELS`). The span film is None at side
    rollers (a span-wise uniform layer), both are None for 2D runs, nu = 1/2 or a run that did not
    converge. The run's own column where ``ehd3d run`` wrote one; else evaluated here
    (reduced-model cost; the run's configuration prepared once for both)."""
    from .run import prepare
    out = {key: None for key, *_ in EXTRA_MODELS}
    sides = (info.get("boundary") or {}).get("layer_sides")
    if not info.get("converged") or sides is None:
        return None, None, out
    c = _read_csv(run_dir / "gap_midplane.csv")
    cfg = None
    for key, options, column, record in EXTRA_MODELS:
        if key == "span" and sides == "rollers":
            continue
        if column in c:
            out[key] = (c[column], (info.get(record) or {}).get("solve_time_s"))
            continue
        if cfg is None:
            ov = {k: v for k, v in (info.get("overrides") or {}).items() if k not in ("fields", "png")}
            cfg = prepare(scene, info["level"], ov or None, memory_limit_gb=1e6)
        if cfg.dimension != 3 or cfg.nu >= 0.5:
            break
        t0 = time.perf_counter()
        ext = cfg.extended(**options)
        out[key] = (ext.gap_at(c["x"]), time.perf_counter() - t0)
    return c["x"], c["gap_3d"], out


def _slug(label):
    keep = "".join(c if c.isalnum() or c in ".-" else "-" for c in label.split(" (")[0].replace("%", "pc"))
    return "-".join(p for p in keep.replace(".", "p").split("-") if p)


def stability_row(label, scene, runs):
    """One row of the stability sweep from its runs (level -> (dir, info)): the finest
    converged level's numbers and, with two converged levels, the mesh study (max change of
    the midplane gap between them, on the coarser one's nodes, relative to the largest gap)."""
    levels = list(runs)
    info = runs[levels[-1]][1]
    row = dict(variant=label, scene=scene, levels=levels, info=info,
               converged={lv: bool(i.get("converged")) for lv, (_, i) in runs.items()})
    ok = [lv for lv in levels if runs[lv][1].get("converged")]
    if len(ok) == 2:
        a = _read_csv(runs[ok[0]][0] / "gap_midplane.csv")
        b = _read_csv(runs[ok[1]][0] / "gap_midplane.csv")
        dg = np.abs(np.interp(a["x"], b["x"], b["gap_3d"]) - a["gap_3d"])
        row["mesh_change"] = float(dg.max() / np.abs(b["gap_3d"]).max())
    return row


def _cell(text):
    """Text for one table cell: one line, no column separators."""
    return "" if not text else " ".join(str(text).split()).replace("|", "/")


def _notes(info):
    out = []
    c = info.get("coupling") or {}
    if (c.get("flow_steps") or 1) > 1:
        out.append(f"continuation in {c['flow_steps']} flow steps")
    t = info.get("thin_spots") or {}
    if t.get("count"):
        out.append(f"{t['count']} node(s) lifted to the floor {t['floor']:.3g} {t.get('unit', '')} "
                   f"(thinnest {t['min_raw_thickness']:.3g})")
    s = info.get("layer_strain") or {}
    if s.get("beyond_linear"):
        out.append("strain beyond linear elasticity (> 10 %): the linear model is not the physics")
    return "; ".join(out)


def _fmt(v, f="{:.2e}"):
    return "–" if v is None else f.format(v)


def reused_note(results, stability):
    n = sum(1 for r in results for lv in r["levels"].values() if lv.get("reused"))
    n += sum(1 for row in stability if row["info"].get("reused"))
    return "" if n == 0 else f" for this invocation, which reused {n} converged runs of an earlier one (their wall times are their own)"


def _models(levels, key):
    """The levels' fluid model or layer solver: one name if all agree, else per level."""
    vals = [str(v.get(key) or "–") for v in levels.values()]
    return vals[0] if len(set(vals)) == 1 else " / ".join(vals)


def levels_table(results):
    """Lines of the report's section on how each level was built (and why)."""
    lines = ["", "## How each level was built", "", LEVELS_WHY, "",
             "| scene | level | nx / ny_fluid / ny_solid / nz | x: grading, cell (mm) | z: map, wall cell (mm), "
             "cells in edge zone / all | fluid model | layer solver | dofs (fluid + solid) | peak MB | wall (s) |",
             "|" + "---|" * 10]
    for r in results:
        build = r.get("build") or {}
        for lv, v in r["levels"].items():
            b = build.get(lv)
            if b is None:
                counts = xs = zs = "–"
            else:
                c = b["counts"]
                counts = " / ".join(str(c.get(k, "–")) for k in ("nx", "ny_fluid", "ny_solid", "nz"))
                xs = f"{b['x']['grading']:g}, {b['x']['min_mm']:.3g}-{b['x']['max_mm']:.3g}"
                z = b.get("z")
                if z is None:
                    zs = "– (2D)"
                else:
                    zone = "" if z.get("zone_mm") is None else f", zone {z['zone_mm']:.3g} mm"
                    inz = "–" if z.get("cells_in_zone") is None else str(z["cells_in_zone"])
                    zs = f"{z['map']} (z_grading {z['grading']:g}{zone}), {z['wall_mm']:.3g}, {inz} / {z['cells']}"
            dofs = "–" if not v.get("dofs") else f"{v['dofs'].get('fluid')} + {v['dofs'].get('solid')}"
            lines.append(f"| {r['scene']} | {lv} | {counts} | {xs} | {zs} | {v.get('fluid_model') or '–'} | "
                         f"{v.get('layer_solver') or '–'} | {dofs} | {_fmt(v.get('peak_mb'), '{:.0f}')} | "
                         f"{_fmt(v.get('wall_s'), '{:.1f}') if v.get('converged') else 'failed'} |")
    return lines


def layer_goal(winkler, extended):
    """Issue 11's goal for one scene: the extended model within 1 % of the max gap, or within a
    third of the Winkler model's error where that is above 3 %."""
    return extended <= 0.01 or (winkler > 0.03 and extended <= winkler / 3)


def layer_models_table(results, sensitivity):
    """Both reduced layer models against the reference: max |gap - reference| / max reference gap
    (the extrapolated gap for the scenes, the run's own for the sensitivity variants)."""
    lines = ["", "## Layer models: Winkler (the paper's) and extended (ehd_reduced.extended)", "",
             "Max |gap - reference| / max reference gap on the midplane; the reference is the extrapolated gap "
             "(`gap_ext`) for the scenes and the run itself for the boundary-condition variants. Goal (issue 11): "
             "the extended model within 1 %, or within a third of Winkler's error where that is above 3 %. "
             "`span film`: the extended model with the film's Reynolds equation across the span "
             "(`film=\"span\"`, 3D scenes with free or clamped sides; the run's own column, or evaluated by `validate` "
             "on the same runs where an older run lacks it).", "",
             "`3D layer`: the layer as one 3D body with the span film (`layer_3d=True`).", "",
             "| scene | Winkler | extended (at x) | goal met? | extended, span film (at x) | goal met? | "
             "extended, 3D layer (at x) | goal met? | extended solve (ms): averaged, span, 3D layer |",
             "|---|---|---|---|---|---|---|---|---|"]

    def ms(t):
        return _fmt(t and 1e3 * t, "{:.0f}")

    for r in results:
        if "diff_max_extended" not in r:
            continue
        scale = max(r["gap_ext"])
        w, e = r["diff_max"] / scale, r["diff_max_extended"] / scale
        s = r.get("diff_max_span")
        span = ("–", "–") if s is None else (f"{100 * s / scale:.2f} % ({r['x_of_diff_max_span']:.2f})",
                                            "yes" if layer_goal(w, s / scale) else "no")
        t3 = r.get("diff_max_3d")
        l3 = ("–", "–") if t3 is None else (f"{100 * t3 / scale:.2f} % ({r['x_of_diff_max_3d']:.2f})",
                                           "yes" if layer_goal(w, t3 / scale) else "no")
        lines.append(f"| {r['scene']} | {100 * w:.2f} % | {100 * e:.2f} % ({r['x_of_diff_max_extended']:.2f}) | "
                     f"{'yes' if layer_goal(w, e) else 'no'} | {span[0]} | {span[1]} | {l3[0]} | {l3[1]} | "
                     f"{ms(r.get('extended_time_s'))}, {ms(r.get('span_time_s'))}, {ms(r.get('layer_3d_time_s'))} |")
    for scene, level, name, info in sensitivity:
        gw, ge = (info.get("gap_difference") or {}).get("max"), (info.get("gap_difference_extended") or {}).get("max")
        gs = (info.get("gap_difference_span") or {}).get("max")
        scale = info.get("gap_max_3d")
        if gw is None or ge is None or not scale:
            continue
        w, e = gw / scale, ge / scale
        span = ("–", "–") if gs is None else (f"{100 * gs / scale:.2f} %", "yes" if layer_goal(w, gs / scale) else "no")
        g3d = (info.get("gap_difference_3d") or {}).get("max")
        l3 = ("–", "–") if g3d is None else (f"{100 * g3d / scale:.2f} %", "yes" if layer_goal(w, g3d / scale) else "no")
        lines.append(f"| {scene}, {name} ({level}) | {100 * w:.2f} % | {100 * e:.2f} % | {'yes' if layer_goal(w, e) else 'no'} | "
                     f"{span[0]} | {span[1]} | {l3[0]} | {l3[1]} | {ms((info.get('extended_model') or {}).get('solve_time_s'))}, "
                     f"{ms(info.get('span_time_s'))}, {ms(info.get('layer_3d_time_s'))} |")
    return lines


#: how the report draws each series of ehd_reduced.layer_models (Model.series): marker, label
SERIES_STYLE = {"reduced": ("*", "Winkler (the paper's)"),
                "extended": ("s", "extended: plane-strain (2D) / product, averaged film"),
                "span": ("^", "extended: product, span film"),
                "layer_3d": ("D", "extended: 3D layer, span film")}


def _reduced_series():
    """(series, error key, time key, marker, label) of each series of the registry, cheapest first."""
    from ehd_reduced import layer_models as lm
    out = []
    for m in sorted(lm.MODELS.values(), key=lambda m: m.rank):
        if m.series not in [o[0] for o in out]:
            out.append((m.series, *lm.SERIES_KEYS[m.series], *SERIES_STYLE[m.series]))
    return tuple(out)


REDUCED = _reduced_series()


def auto_pick(scene_name: str):
    """(model, expected error, reason) that ehd_reduced.layer_models' auto rule picks for the
    scene's layer, or None if the scene cannot be read."""
    import geo
    from ehd_reduced import layer_models as lm
    try:
        sc = geo.load(ROOT / "scenes" / f"{scene_name}.toml")
    except (ValueError, OSError):
        return None
    d = sc.design()
    width = math.inf if sc.dimension == 2 else sc.geometry.width
    layer = lm.Layer(nu=sc.nu, ends=sc.boundary.layer_ends, width=width,
                     sides=None if sc.dimension == 2 else (sc.boundary.layer_sides or "free"))
    c = lm.choose(layer, d.beta / d.kappa, d.kappa)
    return c.model, c.expected_error, c.reason


def _key_of(model: str) -> str:
    """The series that holds a layer_models model's numbers in a validation result."""
    from ehd_reduced import layer_models as lm
    return lm.MODELS[model].series


def work_precision_rows(results):
    """Per scene: each 3D/2D level (wall time, error) and each reduced model (solve time, error), the
    errors relative to the largest extrapolated gap, and the model auto picks."""
    rows = []
    for r in results:
        if "level_errors" not in r or "gap_ext" not in r:
            continue
        scale = max(np.abs(r["gap_ext"]))
        levels = {lv: (r["levels"][lv]["wall_s"], e / scale) for lv, e in r["level_errors"].items()}
        models = {}
        for name, ek, tk, *_ in REDUCED:
            if r.get(ek) is not None and r.get(tk) is not None:
                models[name] = (r[tk], r[ek] / scale)
        pick = auto_pick(r["scene"])
        rows.append(dict(scene=r["scene"], levels=levels, models=models,
                         auto=None if pick is None else dict(model=pick[0], key=_key_of(pick[0]),
                                                             expected_error=pick[1])))
    return rows


def honesty_rows(results, scenes=None):
    """Per scene and reduced model: its actual error against the validation's extrapolated gap, the
    layer map's expected error (against the map's references) and the bound (expected plus the
    references' own discretisation error), and whether auto picks it (ehd_reduced.layer_models)."""
    import geo
    from ehd_reduced import layer_models as lm
    rows = []
    for r in results:
        if "gap_ext" not in r:
            continue
        try:
            sc = geo.load(Path(scenes or ROOT / "scenes") / f"{r['scene']}.toml")
        except (ValueError, OSError):
            continue
        d = sc.design()
        width = math.inf if sc.dimension == 2 else sc.geometry.width
        layer = lm.Layer(nu=sc.nu, ends=sc.boundary.layer_ends, width=width,
                         sides=None if sc.dimension == 2 else (sc.boundary.layer_sides or "free"))
        c = lm.choose(layer, d.beta / d.kappa, d.kappa)
        scale = max(abs(g) for g in r["gap_ext"])
        for m, e in c.alternatives.items():
            key = lm.SERIES_KEYS[lm.MODELS[m].series][0]
            if e is None or r.get(key) is None:
                continue
            act = r[key] / scale
            bound = None if c.reference_error is None else e + c.reference_error
            rows.append(dict(scene=r["scene"], model=m, auto=m == c.model, actual=act, expected=e, bound=bound,
                             within=bound is not None and act <= bound))
    return rows


def honesty_table(results):
    """The report's table of the stated expected errors against the actual ones."""
    rows = honesty_rows(results)
    held = sum(r["within"] for r in rows)
    auto = [r for r in rows if r["auto"]]
    lines = ["", "## Expected against actual error of the reduced models", "",
             "Each reduced model's max |gap - gap_ext| / max gap_ext (actual) against what `ehd_reduced.layer_models` "
             "states for the scene's layer: the layer map's expected error (against its references) and the bound, "
             "the expected error plus the references' own discretisation error (the validation's largest at their "
             f"level). Within the bound: {held} of {len(rows)}; auto's picks: {sum(r['within'] for r in auto)} of "
             f"{len(auto)}.", "",
             "| scene | model | auto | actual | expected | bound | within |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['scene']} | {r['model']} | {'yes' if r['auto'] else ''} | {100 * r['actual']:.3g} % | "
                     f"{100 * r['expected']:.3g} % | "
                     + ("–" if r["bound"] is None else f"{100 * r['bound']:.3g} %")
                     + f" | {'yes' if r['within'] else 'no'} |")
    return lines


def work_precision_table(results):
    """The report's error-against-run-time table, every reduced model beside the reference's levels."""
    rows = work_precision_rows(results)
    lines = ["", "## Error against run time", "",
             "Max |gap - gap_ext| at z = 0 over the largest gap_ext, and the wall time: each level of the reference "
             "(the whole coupled run) and each reduced model (its solve alone, cold, as `ehd3d run` and `validate` "
             "timed it on this machine); `auto` is the model `ehd_reduced.layer_models` picks for the scene's layer "
             "(the cheapest the layer map expects within 1 %), with its expected error.", "",
             "| scene | " + " | ".join(f"{lv} level" for lv in ("coarse", "medium", "fine")) + " | "
             + " | ".join(label for *_, label in REDUCED) + " | auto: model, expected, actual |",
             "|" + "---|" * 9]
    for row in rows:
        cells = [f"{100 * row['levels'][lv][1]:.2g} % in {row['levels'][lv][0]:.3g} s" if lv in row["levels"] else "–"
                 for lv in ("coarse", "medium", "fine")]
        cells += [f"{100 * row['models'][n][1]:.2g} % in {1e3 * row['models'][n][0]:.3g} ms" if n in row["models"]
                  else "–" for n, *_ in REDUCED]
        a = row["auto"]
        if a is None:
            auto = "–"
        else:
            got = row["models"].get(a["key"])
            exp = "not estimated" if a["expected_error"] is None else f"{100 * a['expected_error']:.2g} %"
            auto = f"{a['model']}, {exp}, " + ("–" if got is None else f"{100 * got[1]:.2g} %")
        lines.append(f"| {row['scene']} | " + " | ".join(cells) + f" | {auto} |")
    return lines


def report(results, stability, sensitivity, levels, ranks, total_s, out: Path):
    lines = ["# Validation: 3D and 2D references against the reduced model", "",
             f"Written by `python3 -m ehd3d validate` (levels {', '.join(levels)}, {ranks} MPI rank(s)); "
             f"total {total_s / 60:.1f} min on this machine (2 cores){reused_note(results, stability)}. Gap = deformed height / H at the "
             "midplane z = 0; `gap_ext` is the Richardson extrapolation of the three finest levels, GCI the "
             "fine-grid convergence index (Celik et al. 2008), relative.", "",
             "| scene | observed order | GCI max | reduced - 3D: max (at x) | L2 | within GCI? | span-wise at x = 0: centre, max dev. | "
             "wall per level (s) | dofs finest (fluid + solid) | iterations | peak MB finest | reduced (ms) | "
             "fluid model | layer solver |",
             "|" + "---|" * 14]
    for r in results:
        lv = r["levels"]
        walls = " / ".join(_fmt(lv[k]["wall_s"], "{:.1f}") if lv[k]["converged"] else "failed" for k in lv)
        its = " / ".join(str(lv[k]["iterations"]) if lv[k]["converged"] else "–" for k in lv)
        fin = lv[[k for k in lv if lv[k]["converged"]][-1]] if any(lv[k]["converged"] for k in lv) else None
        if "error" in r:
            lines.append(f"| {r['scene']} | {r['error']} |" + " |" * 12)
            continue
        p = "–" if r.get("p") is None else (f"{r['p']:.2f}" + (" (used 2)" if r.get("formal_order") else ""))
        gmax = r.get("gci_max")
        within = "–" if gmax is None else ("yes" if r["diff_max"] <= gmax * max(r["gap_ext"]) else
                                            f"no: {r['diff_max'] / max(gmax * max(r['gap_ext']), 1e-300):.0f}x")
        span = "–" if "span_dev_max" not in r else f"{100 * r['span_dev_centre']:.2f} %, {100 * r['span_dev_max']:.0f} %"
        dofs = "–" if fin is None else f"{fin['dofs']['fluid']} + {fin['dofs']['solid']}"
        lines.append(f"| {r['scene']} | {p} | {_fmt(gmax and 100 * gmax, '{:.3f} %')} | {r['diff_max']:.2e} "
                     f"({r['x_of_diff_max']:.2f}) | {r['diff_l2']:.2e} | {within} | {span} | {walls} | {dofs} | {its} | "
                     f"{_fmt(fin and fin['peak_mb'], '{:.0f}')} | {_fmt(r.get('reduced_time_s') and 1e3 * r['reduced_time_s'], '{:.1f}')} | "
                     f"{_models(lv, 'fluid_model')} | {_models(lv, 'layer_solver')} |")
    lines += layer_models_table(results, sensitivity)
    lines += work_precision_table(results)
    lines += honesty_table(results)
    lines += levels_table(results)
    lines += ["", "## Stability sweep: stiff and extreme cases", "",
              "Each case at the level(s) shown; with two levels, `mesh change` is the max change of the midplane gap "
              "between them (relative to the largest gap), the other numbers are the finer level's. `max strain` is the "
              "layer's largest principal strain away from its ends and sides (|x| < 0.98 L, |z| < 0.98 W), in brackets anywhere "
              "(the corners at the clamped platform are singular: mesh-dependent); linear elasticity is not the physics "
              "above ~10 %.", "",
              "| variant | scene | levels | converged | iterations | max strain (with corners) | gap reduced - 3D, max | mesh change | "
              "wall (s) | notes | reason |", "|" + "---|" * 11]
    for row in stability:
        info = row["info"]
        gd = (info.get("gap_difference") or {}).get("max")
        st = (info.get("layer_strain") or {}).get("interior_max")
        sc = (info.get("layer_strain") or {}).get("max")
        conv = " / ".join("yes" if v else "no" for v in row["converged"].values())
        lines.append(f"| {row['variant']} | {row['scene']} | {' / '.join(row['levels'])} | {conv} | "
                     f"{(info.get('coupling') or {}).get('iterations', '–')} | {_fmt(st and 100 * st, '{:.2g} %')} ({_fmt(sc and 100 * sc, '{:.2g} %')}) | "
                     f"{_fmt(gd)} | {_fmt(row.get('mesh_change'), '{:.1e}')} | "
                     f"{_fmt(info.get('wall_time_s'), '{:.1f}')} | {_notes(info)} | {_cell(info.get('error'))} |")
    lines += ["", "## Boundary-condition sensitivity (DESIGN.md section 4; defaults: rollers at the layer ends, free sides)", "",
              "| scene | level | variant | converged | gap reduced - 3D, max | L2 | wall (s) | reason |",
              "|---|---|---|---|---|---|---|---|"]
    for scene, level, name, info in sensitivity:
        gd = info.get("gap_difference") or {}
        lines.append(f"| {scene} | {level} | {name} | {'yes' if info.get('converged') else 'no'} | {_fmt(gd.get('max'))} | "
                     f"{_fmt(gd.get('l2'))} | {_fmt(info.get('wall_time_s'), '{:.1f}')} | {info.get('error') or ''} |")
    lines += ["", "![midplane gap](gap_midplane.png)", "", "![work-precision](work_precision.png)", ""]
    write_text(out / "report.md", "\n".join(lines))
    return "\n".join(lines)


def plots(results, out: Path):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    cases = ("fig3b", "fig6a")
    fig = Figure(figsize=(12, 4.8))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2)
    style = {"wL": ("C0", "3D, W = L"), "wL10": ("C1", "3D, W = L/10"), "2d": ("C2", "2D")}
    for ax, case in zip(axes, cases):
        for r in results:
            if not r["scene"].startswith(case) or "gap_ext" not in r:
                continue
            _, table, w = r["scene"].split("-")
            col, lab = style[w]
            x = np.array(r["x"])
            if table == "table1":
                ax.plot(x, r["gap_ext"], "-", color=col, label=f"{lab} (Table I)")
                if w == "2d":
                    ax.plot(x, r["gap_reduced"], "k--", lw=1.2, label="reduced model (Table I)")
            else:
                ax.plot(x, r["gap_ext"], "o", ms=3, color=col, mfc="none", label=f"{lab} (Table II)")
        ax.axhline(1.0, color="0.7", lw=0.8)
        ax.set_title(f"{case}: midplane gap (3D and 2D extrapolated)")
        ax.set_xlabel("x = x*/(kappa L)")
        ax.set_ylabel("gap")
        ax.legend(fontsize=7, loc="upper right")
        ins = ax.inset_axes([0.08, 0.1, 0.33, 0.33])
        for r in results:
            if r["scene"].startswith(case) and "span_z" in r and r["scene"].split("-")[1] == "table1":
                w = r["scene"].split("-")[2]
                ins.plot(r["span_z"], r["span_gap"], ".-", color=style[w][0], ms=3)
        ins.set_title("span-wise at x = 0 (z/L)", fontsize=7)
        ins.tick_params(labelsize=6)
    fig.tight_layout()
    save_figure(fig, out / "gap_midplane.png")
    fig = Figure(figsize=(8.4, 5.6))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    from matplotlib import colormaps
    from matplotlib.lines import Line2D
    cmap = colormaps["tab20"]
    for i, row in enumerate(work_precision_rows(results)):
        col = cmap(i % 20)
        lv = row["levels"]
        ax.loglog([lv[k][0] for k in lv], [max(lv[k][1], 1e-8) for k in lv], "o-", ms=3, color=col, lw=1,
                  label=row["scene"])
        for name, _, _, marker, _ in REDUCED:
            if name in row["models"]:
                t, e = row["models"][name]
                ax.loglog([t], [max(e, 1e-8)], marker, ms=7 if marker == "*" else 5, color=col)
        a = row["auto"]
        if a is not None and a["key"] in row["models"]:
            t, e = row["models"][a["key"]]
            ax.loglog([t], [max(e, 1e-8)], "o", ms=12, mfc="none", mec="k", mew=0.8)
    ax.axhline(0.01, color="0.5", lw=0.8, ls=":")
    ax.set_xlabel("wall time (s): the whole reference run, or the reduced solve alone")
    ax.set_ylabel("max |gap - gap_ext| / max gap_ext at z = 0")
    ax.set_title("error against run time: reference levels (o-) and reduced models", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    first = ax.legend(fontsize=6, ncol=2, loc="lower left", title="scene (colour)", title_fontsize=6)
    ax.add_artist(first)
    handles = [Line2D([], [], ls="none", marker=m, color="k", ms=6 if m == "*" else 4, label=lab)
               for _, _, _, m, lab in REDUCED]
    handles.append(Line2D([], [], ls="none", marker="o", ms=10, mfc="none", mec="k", label="auto's pick"))
    ax.legend(handles=handles, fontsize=6, loc="upper right")
    fig.tight_layout()
    save_figure(fig, out / "work_precision.png")




def _check(args):
    """Every argument checked before anything runs; ValueError says which and why."""
    from ehd_reduced._io import check_output_dir
    from geo.scene import LEVELS
    if len(set(args.levels)) != len(args.levels):
        raise ValueError(f"--levels: each level at most once; got {' '.join(args.levels)}")
    order = [LEVELS.index(lv) for lv in args.levels]
    if order != sorted(order):
        raise ValueError(f"--levels must go from coarse to fine ({', '.join(LEVELS)}); got {' '.join(args.levels)}")
    scenes = []
    for name in args.scenes:
        path = ROOT / "scenes" / f"{name}.toml"
        if not path.is_file():
            known = sorted(p.stem for p in (ROOT / "scenes").glob("*.toml"))
            raise ValueError(f"--scenes: no scene {name!r} (no {path}); known: {', '.join(known)}")
        scenes.append(path)
    out = check_output_dir(args.out, "--out")
    return scenes, out


def main(argv=None) -> int:
    from geo.scene import LEVELS
    ap = cmdline.ArgumentParser(prog="python3 -m ehd3d validate", description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenes", nargs="+", default=list(APPENDIX), help="scene names in scenes/ (without .toml)")
    ap.add_argument("--levels", nargs="+", default=["coarse", "medium", "fine"], choices=LEVELS,
                    help="mesh levels, coarse to fine (three or more give the observed order and GCI)")
    ap.add_argument("--ranks", type=cmdline.int_in(1, 256), default=1, help="MPI ranks per run, in [1, 256]")
    ap.add_argument("--out", default=str(ROOT / "results" / "validation"),
                    help="output directory (default results/validation; `make validate` writes validation/)")
    ap.add_argument("--reuse", action="store_true",
                    help="keep converged runs of an earlier validation in OUT/runs (or OUT.failed/runs) "
                         "made from the scene file as it reads now")
    ap.add_argument("--no-stability", action="store_true")
    ap.add_argument("--replot", action="store_true",
                    help="run nothing: rewrite OUT's report.md and pictures from its summary.json (after a change "
                         "of the report or the plots)")
    args = ap.parse_args(argv)
    if args.replot:
        return replot(args.out)
    try:
        scenes, target = _check(args)
    except ValueError as exc:
        cmdline.error(exc)
        return 2
    from ehd_reduced._io import OutputDir, OutputError
    try:
        with OutputDir(target, tool="ehd3d validate", keep=("design",)) as od:  # make design's output lives there
            failures = _validate(args, scenes, od.tmp, target)
            if not failures:
                od.commit()
                print(f"validate: wrote {target / 'report.md'}")
                return 0
            failed = target.with_name(target.name + ".failed")
            with OutputDir(failed, tool="ehd3d validate (failed)") as fd:
                shutil.copytree(od.tmp, fd.tmp, dirs_exist_ok=True)
                fd.commit()
            print(f"error: validate: {len(failures)} run(s) failed ({', '.join(failures)}); {target} is left as "
                  f"it was; this validation is in {failed} (rerun with --reuse to keep its converged runs)",
                  file=sys.stderr)
            return 1
    except OutputError as exc:
        cmdline.error(exc)
        return 2


def replot(out) -> int:
    """Rewrite report.md, gap_midplane.png and work_precision.png of the validation in ``out``
    from its summary.json and runs (no run, no model evaluated again), swapped in whole."""
    from ehd_reduced._io import MARKER, OutputDir, OutputError, check_output_dir, output_tool
    try:
        target = check_output_dir(out, "--out")
        if output_tool(target) != "ehd3d validate" or not (target / "summary.json").is_file():
            raise OutputError(f"--out {out}: --replot needs an earlier validation there (its summary.json)")
        summary = json.loads((target / "summary.json").read_text())
        od = OutputDir(target, tool="ehd3d validate", keep=("design",))
    except (OutputError, OSError, ValueError) as exc:
        cmdline.error(exc)
        return 2
    results, stability = summary["results"], summary["stability"]
    sensitivity = [tuple(s) for s in summary["sensitivity"]]
    levels = list(next((r["levels"] for r in results if "levels" in r), {}))
    ranks = next((json.loads(p.read_text()).get("ranks") for p in sorted((target / "runs").glob("*/run.json"))), 1)
    with od:
        for name in os.listdir(target):
            if name in (MARKER, "report.md", "gap_midplane.png", "work_precision.png", "design"):
                continue
            src = target / name
            (shutil.copytree if src.is_dir() else shutil.copy2)(src, od.tmp / name)
        plots(results, od.tmp)
        report(results, stability, sensitivity, levels, ranks, summary["total_s"], od.tmp)
        od.commit()
    print(f"validate: rewrote {target / 'report.md'} and its pictures from {target / 'summary.json'}")
    return 0


def _same_scene(info: dict, scene: Path, level: str) -> bool:
    """Whether a run record was made from ``scene`` as the file reads now, at ``level`` (a
    changed scene file, e.g. other mesh counts, is not the same run)."""
    import geo

    from .run import apply_overrides
    try:  # the run's own overrides (--thin-floor, ...) applied as the run applied them
        now = apply_overrides(geo.load(scene), info.get("overrides"))[0].to_dict()
    except (ValueError, OSError):
        return False
    def norm(d):  # where the file was read from and what the run wrote do not change the solution
        d = {k: v for k, v in (d or {}).items() if k not in ("source", "output")}
        return json.dumps(d, sort_keys=True, default=str)
    return info.get("level") == level and norm(info.get("scene")) == norm(now)


def _reuse_from(target: Path, rel: Path, dest: Path, scene: Path, level: str):
    """Copy a converged earlier run (target/rel or target.failed/rel) of the same scene file
    and level to dest; True if one was found."""
    for base in (target, target.with_name(target.name + ".failed")):
        src = base / rel
        try:
            info = json.loads((src / "run.json").read_text())
        except (OSError, ValueError):
            continue
        if info.get("converged") and _same_scene(info, scene, level):
            shutil.copytree(src, dest, dirs_exist_ok=False)
            return True
    return False


def _validate(args, scenes, out: Path, target: Path):
    """All runs into ``out`` (the build directory), then the analysis, report and plots.
    Returns the names of the appendix runs that failed."""
    t0 = time.perf_counter()

    def run(scene, level, rel, extra=()):
        d = out / "runs" / rel
        if args.reuse and _reuse_from(target, Path("runs") / rel, d, scene, level):
            return _run(scene, level, d, args.ranks, extra, reuse=True)
        return _run(scene, level, d, args.ranks, extra)

    results = []
    for scene in scenes:
        name = scene.stem
        runs = {lv: (out / "runs" / f"{name}-{lv}", run(scene, lv, f"{name}-{lv}")) for lv in args.levels}
        res = analyse(name, runs, args.levels)
        res["build"] = level_builds(scene, args.levels)
        if "gap_extended" in res:
            lv = [lv for lv in args.levels if runs[lv][1].get("converged")][-1]
            xr, _, extra = extra_models(scene, *runs[lv])
            x = np.asarray(res["x"])
            for key, time_key in (("span", "span_time_s"), ("3d", "layer_3d_time_s")):
                if extra[key] is None:
                    continue
                gk = np.interp(x, xr, extra[key][0])
                dk = gk - np.asarray(res["gap_ext"])
                res.update({f"diff_max_{key}": float(np.abs(dk).max()),
                            f"x_of_diff_max_{key}": float(x[np.argmax(np.abs(dk))]), time_key: extra[key][1]})
                if key == "span":
                    res["gap_extended_span"] = gk.tolist()
        results.append(res)
    stability, sensitivity = [], []
    if not args.no_stability:
        for label, scene, levels, extra in STABILITY:
            runs = {}
            for lv in levels:
                rel = f"stability-{_slug(label)}-{scene.split('/')[-1]}-{lv}"
                runs[lv] = (out / "runs" / rel, run(ROOT / "scenes" / f"{scene}.toml", lv, rel, extra))
            stability.append(stability_row(label, scene, runs))
        names = [s.stem for s in scenes]
        for scene, level, label, extra in SENSITIVITY:
            if scene not in names:
                continue
            rel = "sensitivity-" + scene + "-" + label.split(" (")[0].replace(" ", "-")
            info = run(ROOT / "scenes" / f"{scene}.toml", level, rel, extra)
            _, g3, models = extra_models(ROOT / "scenes" / f"{scene}.toml", out / "runs" / rel, info)
            for key, diff_key, time_key in (("span", "gap_difference_span", "span_time_s"),
                                            ("3d", "gap_difference_3d", "layer_3d_time_s")):
                if models[key] is not None:
                    info = dict(info, **{diff_key: dict(max=float(np.abs(models[key][0] - g3).max())),
                                         time_key: models[key][1]})
            sensitivity.append((scene, level, label, info))
    total = time.perf_counter() - t0
    plots(results, out)
    text = report(results, stability, sensitivity, args.levels, args.ranks, total, out)
    write_json(out / "summary.json", dict(results=results, stability=stability,
                                          sensitivity=[(s, lv, n, i) for s, lv, n, i in sensitivity],
                                          total_s=total), indent=1, default=float)
    print(text)
    print(f"validate: {total / 60:.1f} min")
    return [f"{r['scene']}-{lv}" for r in results for lv, v in r["levels"].items() if not v["converged"]]
