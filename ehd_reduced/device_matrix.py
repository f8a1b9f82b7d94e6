"""Reduced designs over a matrix of devices: what is designed, warned or refused, and how fast.

Issue 20's range of devices: channel length 2 mm to 10 cm, height 5 to 200 um, width over length
0.01 to 1 and the slit, E 1 kPa to 2 MPa, nu 0.3 to 0.499, with and without slip, targets that
converge, diverge and are non-monotonic. Each device is a device file written here (the text is in
the record) and designed by :func:`ehd_reduced.device_design.design` with the default (auto)
layer model, then the designed layer is predicted again by :func:`device_design.predict` from its
layer.csv values (the round trip: the height the layer gives against the target). The flow rate is
set per device so that the designed layer is of the order of the outlet's (the outlet thickness
is the default, 0.02 x the length): the pressure drop of the undeformed channel times the layer
over M is about the target's rise over H (so every row exercises a real deflection, not a
trivial one). A row's outcome is ``designed`` (with the checks' warnings counted), or the error
class and its message (refused: a device outside the models' validity, or a target no layer
meets).

Run: ``python3 -m ehd_reduced.device_matrix [--quick] [--csv PATH]`` prints the table (and with
--csv writes it); the times are medians of 3 designs (1 with --quick), OPENBLAS_NUM_THREADS=1.
"""
from __future__ import annotations

import argparse
import csv
import itertools
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

#: the layer's scale over the channel length that sets each row's flow rate (:func:`_flow`)
LAYER = 0.05
#: target shapes: the height over H as a formula of s = x / length in [0, 1]
TARGETS = {
    "converging": "1.6 - 0.5 * tanh((x - {c}) / {w})",
    "diverging": "1.6 + 0.5 * tanh((x - {c}) / {w})",
    "non-monotonic": "1.5 + 0.4 * exp(-((x - {c}) / {w})^2)",
}
#: the matrix's axes (each row varies one or two of them from the base device)
BASE = dict(length_mm=20.0, height_um=50.0, width="1", E_kPa=10.0, nu=0.45, slip_um=0.0, target="converging")


def _rows(quick: bool):
    rows = [dict(BASE)]
    axes = [("length_mm", (2.0, 100.0)), ("height_um", (5.0, 200.0)), ("width", ("inf", "0.1", "0.01")),
            ("E_kPa", (1.0, 2000.0)), ("nu", (0.3, 0.49, 0.499)), ("slip_um", (2.0,)),
            ("target", ("diverging", "non-monotonic"))]
    for key, values in axes:
        for v in values:
            rows.append(dict(BASE, **{key: v}))
    if not quick:  # corners: the extreme scales together
        for L, H, w in itertools.product((2.0, 100.0), (5.0, 200.0), ("inf", "0.01")):
            rows.append(dict(BASE, length_mm=L, height_um=H, width=w))
    return rows


def _flow(row) -> float:
    """The flow rate (m^3/s, or m^2/s for the slit) whose pressure drop along the target's mean height
    (1.5 H), 12 mu q length / (1.5 H)^3, times a layer of LAYER x the length over M, is about the
    target's rise (0.5 H): a real deflection at every scale, with a layer of the order of LAYER x
    length."""
    L = 1e-3 * row["length_mm"]
    H = 1e-6 * row["height_um"]
    E, nu = 1e3 * row["E_kPa"], row["nu"]
    M = E * (1 - nu) / ((1 + nu) * (1 - 2 * nu))
    dp = M * 0.5 * H / (LAYER * L)
    q = dp * (1.5 * H) ** 3 / (12 * 1e-3 * L)
    return q if row["width"] == "inf" else q * float(row["width"]) * L


def device_text(row) -> str:
    """The device file of a row."""
    L = row["length_mm"]
    width = '"inf"' if row["width"] == "inf" else f'"{float(row["width"]) * L:.6g} mm"'
    q = _flow(row)
    flow = f'"{q:.6g} m^2/s"' if row["width"] == "inf" else f'"{q * 6e10:.6g} uL/min"'
    shape = TARGETS[row["target"]].format(c=f"{L / 2:g} mm", w=f"{L / 10:g} mm")
    sides = "" if row["width"] == "inf" else 'sides = "clamped"\n'
    return (f'[channel]\nlength = "{L:g} mm"\nheight = "{row["height_um"]:g} um"\nwidth = {width}\n\n'
            f'[layer]\nE = "{row["E_kPa"]:g} kPa"\nnu = {row["nu"]}\n{sides}ends = "rollers"\n\n'
            f'[fluid]\nviscosity = "1 mPa s"\ndensity = "1000 kg/m^3"\nflow_rate = {flow}\n'
            f'slip_length = "{row["slip_um"]:g} um"\n\n[outlet]\npressure = "auto"\n\n'
            f'[target]\nheight = "{row["height_um"]:g} um * ({shape})"\n')


def run_row(row, repeats: int = 3) -> dict:
    """Design a row's device (median time of ``repeats``) and predict its layer again."""
    from . import device, device_design
    out = dict(row)
    text = device_text(row)
    try:
        dev = device.loads(text, source=f"<{_name(row)}>")
        times, res = [], None
        for _ in range(repeats):
            t0 = time.perf_counter()
            res = device_design.design(dev)
            times.append(time.perf_counter() - t0)
    except ValueError as exc:
        out.update(outcome=type(exc).__name__, message=str(exc).split("\n")[0][:300])
        return out
    lm = res.layer_model
    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / "layer.csv"
        p.write_text(device_design.layer_csv_text(res.x_m, res.thickness_m))  # the design's own layer.csv
        given = device.loads(text, source=f"<{_name(row)}>", overrides={
            "outlet.pressure": f"{res.outlet_pressure_Pa!r} Pa"}, accept=dev.accepted)
        back = device_design.predict(given, p)
    rt = float(np.abs(back.height_m - res.target_m).max() / np.abs(res.target_m).max())
    warnings = [c.name for c in tuple(dev.checks) + tuple(res.checks) if c.severity == "warning"]
    out.update(outcome="designed", model=lm["model"], expected_error=lm.get("expected_error"),
               design_s=statistics.median(times), target_error=res.target_error, round_trip=rt,
               max_thickness_mm=1e3 * float(res.thickness_m.max()), min_thickness_mm=1e3 * float(res.thickness_m.min()),
               warnings=";".join(warnings), message="")
    return out


def _name(row) -> str:
    return "-".join(f"{k}={v}" for k, v in row.items() if BASE.get(k) != v) or "base"


COLUMNS = ("device", "outcome", "model", "expected_error", "design_s", "target_error", "round_trip",
           "max_thickness_mm", "min_thickness_mm", "warnings", "message")


def table(results) -> str:
    head = "| device | outcome | model | expected | design (s) | target error | round trip | layer (mm) | warnings |"
    lines = [head, "|" + "---|" * 9]
    for r in results:
        if r["outcome"] != "designed":
            lines.append(f"| {r['device']} | {r['outcome']}: {r['message'][:90]} | | | | | | | |")
            continue
        exp = "-" if r["expected_error"] is None else f"{100 * r['expected_error']:.2g} %"
        lines.append(f"| {r['device']} | designed | {r['model']} | {exp} | {r['design_s']:.3f} | "
                     f"{r['target_error']:.1e} | {r['round_trip']:.1e} | {r['min_thickness_mm']:.3g}-"
                     f"{r['max_thickness_mm']:.3g} | {r['warnings'] or '-'} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python3 -m ehd_reduced.device_matrix", description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="the one-axis rows only, one design each")
    ap.add_argument("--csv", metavar="PATH", help="write the table's records as CSV")
    args = ap.parse_args(argv)
    results = []
    for row in _rows(args.quick):
        r = run_row(row, repeats=1 if args.quick else 3)
        r["device"] = _name(row)
        results.append(r)
        print(f"{r['device']}: {r['outcome']}" + (f" in {r['design_s']:.3f} s" if r["outcome"] == "designed" else
                                                    f": {r['message'][:120]}"), file=sys.stderr, flush=True)
    print(table(results))
    designed = [r for r in results if r["outcome"] == "designed"]
    if designed:
        ts = sorted(r["design_s"] for r in designed)
        print(f"\n{len(designed)} of {len(results)} designed; design time median {statistics.median(ts):.3f} s, "
              f"max {ts[-1]:.3f} s")
    if args.csv:
        import io

        from ._io import write_text
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(COLUMNS)
        for r in results:
            w.writerow(["" if r.get(c) is None else (f"{r[c]:.6g}" if isinstance(r[c], float) else r[c])
                        for c in COLUMNS])
        write_text(args.csv, buf.getvalue())
    return 0


if __name__ == "__main__":
    sys.exit(main())
