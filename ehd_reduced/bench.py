"""Work-precision benchmark of the forward solvers: error against run time.

The reference is the closed form for a uniform layer with constant slip b = H
(:func:`ehd_reduced.model.uniform_slip_pressure`), and for fig3b and fig4b the
Chebyshev solver at rtol = 1e-14 (the tests check it against scipy's DOP853). ``auto`` runs at several tolerances on the default
1001-point output grid; ``fd-newton`` (the paper's scheme) on n = 101 ...
100001 nodes, its error read at its own nodes. Times are medians of repeated
runs on this machine (at least 5 runs or 0.3 s). The second table times the
100-point pressure-drop curve of figure 9 (fig4b, profiled layer). The third times the
layer models side by side on the 1001-point grid (the paper's designs of fig3b, Table I
and II, in the 2D slit and at W = L/10 with free sides; Table II at W = L with free sides
and either film; fig6a Table II at W = L with the 3D layer, whose "layer nodes" are its dofs): the
Winkler solve (auto, rtol
1e-8) and the extended layer's (ehd_reduced.extended) cold, in a fresh state (the layer
assembled and, at finite width, the cross-sections solved), and warm (the same layer
solved again, as in a flow sweep or a design loop).

Run: ``python -m ehd_reduced bench [--json] [--plot PATH] [--quick]``.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import numpy as np

from . import cases, cmdline, model, params
from ._io import save_figure
from .forward import solve

FD_N = (101, 301, 1001, 3001, 10001, 30001, 100001)
AUTO_RTOL = (1e-6, 1e-8, 1e-10, 1e-12)


def _timed(fn, min_runs=5, min_time=0.3):
    times, out = [], None
    t_start = time.perf_counter()
    while len(times) < min_runs or time.perf_counter() - t_start < min_time:
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
        if len(times) >= 200:
            break
    return out, float(np.median(times))


def problems():
    """The benchmark problems: name -> (solve kwargs, exact p callable or None)."""
    d = params.system("table1").dimensionless()
    k = cases.KAPPA
    a = d.phi0 / d.gamma
    out = {"uniform, b = H (closed form)": (
        dict(xi=1.0, b_over_H=1.0, gamma=d.gamma, kappa=k, phi0=d.phi0, p0_bar=35.0),
        lambda x: model.uniform_slip_pressure(x, a=a, p0_bar=35.0, bb=1.0, x_out=1 / k))}
    for name in ("fig3b", "fig4b"):
        c = cases.run(name)
        out[name] = (dict(xi=c.xi_at, b_over_H=0.0, gamma=c.gamma, kappa=k, phi0=c.phi0, p0_bar=c.p0_bar), None)
    return out


def run(quick=False):
    rows = []
    fd_n = FD_N[:5] if quick else FD_N
    for pname, (kw, exact) in problems().items():
        if exact is None:
            ref = solve(**kw, method="chebyshev", rtol=1e-14, n_max=2049)
            exact = ref.pressure_at
        for rtol in AUTO_RTOL:
            r, t = _timed(lambda: solve(**kw, method="auto", rtol=rtol))
            pe = exact(r.x)
            rows.append(dict(problem=pname, method="auto", setting=f"rtol={rtol:g}", nodes=r.n_nodes,
                             error=float(np.abs(r.p - pe).max() / np.abs(pe).max()), time_s=t))
        for n in fd_n:
            xg = np.linspace(-1 / kw["kappa"], 1 / kw["kappa"], n)
            r, t = _timed(lambda: solve(**kw, method="fd-newton", n=n, x=xg), min_runs=3 if n > 10000 else 5)
            pe = exact(r.x)
            rows.append(dict(problem=pname, method="fd-newton", setting=f"n={n}", nodes=n,
                             error=float(np.abs(r.p - pe).max() / np.abs(pe).max()), time_s=t))
    _, tcurve = _timed(lambda: cases.pressure_drop_curve("fig4b"), min_runs=3, min_time=0.0)
    return rows, tcurve


LAYER_CASES = (("fig3b", "table1", float("inf"), None, "averaged"), ("fig3b", "table2", float("inf"), None, "averaged"),
               ("fig3b", "table1", 0.1, "free", "averaged"), ("fig3b", "table2", 0.1, "free", "averaged"),
               ("fig3b", "table2", 1.0, "free", "averaged"), ("fig3b", "table2", 1.0, "free", "span"),
               ("fig6a", "table2", 1.0, "free", "3d"))


def layer_rows():
    """Time per forward solve of the Winkler and the extended layer (see the module docstring)."""
    from . import extended, layer, params
    rows = []
    for name, system, width, sides, film in LAYER_CASES:
        c = cases.run(name, system)
        nu = params.system(system).nu
        kw = dict(gamma=c.gamma, kappa=c.kappa, phi0=c.phi0, p0_bar=c.p0_bar)
        _, t_w = _timed(lambda: solve(c.xi_at, c.b_over_H_at, rtol=1e-8, **kw))

        def ext():
            return extended.solve_extended(c.xi_at, c.b_over_H_at, beta=c.beta, nu=nu, width=width, sides=sides,
                                           estimate=False, film="span" if film == "3d" else film,
                                           layer_3d=film == "3d" or None, **kw)

        def cold():
            extended.clear_caches()
            return ext()
        _, t_cold = _timed(cold, min_runs=3, min_time=0.0)
        r, t_warm = _timed(ext, min_runs=5 if film == "averaged" else 3)
        diff = float(np.abs(r.gap - c.gap).max() / np.abs(c.gap).max())
        rows.append(dict(case=f"{name}, {system}", width=width, sides=sides or "",
                         film=("span, 3D layer" if film == "3d" else film) if sides else "",
                         winkler_ms=1e3 * t_w,
                         extended_cold_ms=1e3 * t_cold, extended_warm_ms=1e3 * t_warm,
                         layer_nodes=r.layer_model["layer_nodes"] if film != "3d" else r.layer_model["layer_3d"]["dofs"],
                         newton=r.newton_iterations,
                         extended_vs_winkler=diff))
    return rows


def format_layer_table(rows) -> str:
    lines = ["| case | W / L | sides | film | Winkler (ms) | extended, cold (ms) | extended, warm (ms) | layer nodes | "
             "Newton | max gap change vs Winkler |", "|---|---|---|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        w = "inf (slit)" if not np.isfinite(r["width"]) else f"{r['width']:g}"
        lines.append(f"| {r['case']} | {w} | {r['sides'] or '-'} | {r['film'] or '-'} | {r['winkler_ms']:.2f} | "
                     f"{r['extended_cold_ms']:.1f} | "
                     f"{r['extended_warm_ms']:.1f} | {r['layer_nodes']} | {r['newton']} | "
                     f"{100 * r['extended_vs_winkler']:.1f} % |")
    return "\n".join(lines)


def _machine():
    return f"{platform.node() or 'host'}: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, " \
           f"Python {platform.python_version()}, numpy {np.__version__}"


def format_table(rows, tcurve) -> str:
    lines = [f"machine: {_machine()}", "",
             "| problem | method | setting | nodes | max rel. error | time (ms) |",
             "|---|---|---|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['problem']} | {r['method']} | {r['setting']} | {r['nodes']} | {r['error']:.2e} | "
                     f"{r['time_s'] * 1e3:.2f} |")
    lines += ["", "| summary | value |", "|---|---|"]
    for pname in dict.fromkeys(r["problem"] for r in rows):
        fd = next(r for r in rows if r["problem"] == pname and r["setting"] == "n=1001")
        au = next(r for r in rows if r["problem"] == pname and r["setting"] == "rtol=1e-08")
        lines.append(f"| {pname}: auto (rtol 1e-8) vs fd-newton n=1001 | error {au['error']:.1e} vs {fd['error']:.1e} "
                     f"({fd['error'] / max(au['error'], 1e-300):.0e}x smaller), time {au['time_s'] * 1e3:.2f} vs "
                     f"{fd['time_s'] * 1e3:.2f} ms |")
    lines.append(f"| 100-point pressure-drop curve (fig4b, profiled; the case design cached) | {tcurve:.3f} s |")
    return "\n".join(lines)


def plot(rows, path):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(6.4, 4.4))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    colors = dict(zip(dict.fromkeys(r["problem"] for r in rows), ("C0", "C1", "C2", "C3")))
    for (pname, method), mk in (((p, m), "o-" if m == "auto" else "s--") for p in colors for m in ("auto", "fd-newton")):
        sel = [r for r in rows if r["problem"] == pname and r["method"] == method]
        ax.loglog([r["time_s"] * 1e3 for r in sel], [max(r["error"], 1e-16) for r in sel], mk,
                  color=colors[pname], label=f"{pname}, {method}", ms=4)
    ax.set_xlabel("run time (ms, median)")
    ax.set_ylabel("max relative error in p")
    ax.set_title("Forward solver: error against run time")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path, dpi=130)


def _nonempty(text):
    if not text.strip():
        raise argparse.ArgumentTypeError("must be a non-empty path")
    return text


def main(argv=None) -> int:
    ap = cmdline.ArgumentParser(prog="python -m ehd_reduced bench", description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", action="store_true", help="print the rows as JSON")
    ap.add_argument("--plot", metavar="PATH", type=_nonempty,
                    help="also write the error-against-time plot (PNG)")
    ap.add_argument("--quick", action="store_true", help="fd-newton only up to n = 10001")
    args = ap.parse_args(argv)
    from .cli import check_output_path, os_reason
    try:
        if args.plot:  # before the benchmark runs, not after
            check_output_path(args.plot, "--plot")
    except cmdline.Refused as exc:
        cmdline.error(exc)
        return cmdline.EXIT_REFUSED
    rows, tcurve = run(quick=args.quick)
    lrows = layer_rows()
    if args.json:
        print(json.dumps(dict(machine=_machine(), rows=rows, pressure_drop_curve_s=tcurve,
                              layer_models=[dict(r, width=r["width"] if np.isfinite(r["width"]) else "inf")
                                            for r in lrows]), indent=1))
    else:
        print(format_table(rows, tcurve))
        print()
        print(format_layer_table(lrows))
    if args.plot:
        try:
            plot(rows, args.plot)
        except OSError as exc:
            cmdline.error(f"cannot write {args.plot}: {os_reason(exc, args.plot)}")
            return cmdline.EXIT_FAILED
        print(f"wrote {args.plot}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
