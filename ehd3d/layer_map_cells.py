"""``python3 -m ehd3d.layer_map_cells``: how the reduced 3D layer's midplane gap changes with its
cells through the thickness, on the layer map's points with free sides tall against the width.

The layer map (``ehd3d layer-map``, docs/layer-map.csv) measures the 3D layer with the span film
(``layer_3d=True``) at its default mesh, 40 x 2 x 14 cells (x, thickness, half-width), against the
3D reference. Where the free side face is as tall as the channel is wide (Delta_max / W above
~0.5), two cells through the thickness are coarse. This re-solves the reduced model alone (no 3D
reference, host only: the layer-map point's scene, material, sides and design, as
``ehd3d.layer_map`` builds it, through :meth:`ehd3d.run.RunConfig.extended`) with ny = 2, 4, 8
cells through the thickness and records each gap's max difference from the ny = 8 one, relative
to its max gap. That is the 3D layer's own mesh sensitivity: an estimate, not an error against
a 3D reference. Writes a CSV (default docs/layer-3d-cells.csv); one solve takes 5 s (ny = 2) to
about a minute (ny = 8), about 15 minutes for the default points on one core.
"""
from __future__ import annotations

import argparse
import csv
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ehd_reduced import cmdline

from .layer_map import ROOT, variant

#: (base scene, W / L) of the map points with free sides and Delta_max / W > 0.5, and one below
#: (fig3b Table I at W = 0.3 L, Delta_max / W = 0.19) as a control
POINTS = (("fig3b-table1-wL", 0.3), ("fig3b-table1-wL", 0.1), ("fig3b-table1-wL", 0.03),
          ("fig3b-table2-wL", 0.1), ("fig3b-table2-wL", 0.03),
          ("fig6a-table1-wL", 0.3), ("fig6a-table1-wL", 0.1), ("fig6a-table1-wL", 0.03),
          ("fig6a-table2-wL", 0.3), ("fig6a-table2-wL", 0.1), ("fig6a-table2-wL", 0.03))
NY = (2, 4, 8)
NX, NZ = 40, 14


def study(points=POINTS, sides="free", ny=NY, log=print):
    rows = []
    from .run import prepare
    with tempfile.TemporaryDirectory() as tmp:
        for base, width in points:
            path = variant(ROOT / "scenes" / f"{base}.toml", width, Path(tmp) / f"{base}-w{width}.toml")
            cfg = prepare(path, "medium", {"layer_sides": sides}, memory_limit_gb=1e6)
            gaps, times = {}, {}
            for n in ny:
                t0 = time.perf_counter()
                gaps[n] = np.asarray(cfg.extended(film="span", layer_3d=(NX, n, NZ)).gap, float)
                times[n] = time.perf_counter() - t0
                log(f"{base}-w{width}-{sides}: ny = {n}: {times[n]:.1f} s", flush=True)
            finest = gaps[max(ny)]
            scale = float(np.abs(finest).max())
            d = cfg.design
            for n in ny:
                rows.append(dict(point=f"{base}-w{width}-{sides}", nu=cfg.nu, width=width, sides=sides,
                                 beta_over_kappa=d.beta / d.kappa, delta_over_W=d.beta / width, nx=NX, ny=n, nz=NZ,
                                 change_vs_finest=float(np.abs(gaps[n] - finest).max() / scale),
                                 finest_ny=max(ny), solve_s=times[n]))
    return rows


def main(argv=None) -> int:
    ap = cmdline.ArgumentParser(prog="python3 -m ehd3d.layer_map_cells", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "layer-3d-cells.csv"), help="the CSV to write")
    args = ap.parse_args(argv)
    rows = study(log=lambda *a, **k: print(*a, file=sys.stderr, **k))
    with open(args.out, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(f"layer_map_cells: wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
