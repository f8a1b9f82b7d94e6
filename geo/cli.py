"""Command line: ``python -m geo mesh SCENE.toml [--level LEVEL] --out DIR [--no-png]``, and
``python -m geo cad SCENE.toml --out DIR [--width-mm MM]`` (the scene's layer for fabrication:
``layer.step``, ``layer.stl`` in mm, full width, ``layer.csv`` with columns ``x_mm,delta_mm``,
``cad.json``; see :mod:`geo.cad`).

Writes into DIR:

* ``mesh.msh`` -- the gmsh mesh (format 4.1, physical groups = tag ids);
* ``mesh.xdmf`` (+ ``mesh.h5``) -- the dolfinx mesh with its cell and facet
  tags, for ParaView (coordinates in mm);
* ``mesh.png`` -- the geometry coloured by region, y exaggerated (pyvista);
* ``mesh.json`` -- counts, measured and expected volumes and areas, minimum
  scaled Jacobian, tags, thin spots (``clamped``), platform deviation,
  timing, the resolved scene, versions and git commit.

Everything is written into a temporary directory beside DIR, which then
replaces DIR in one rename (``ehd_reduced._io.OutputDir``, opened on rank 0 by
:func:`geo.parallel.output_dir`), so DIR is either
the old or the complete new output; a DIR that this project did not make
(``--out .``) is refused, never replaced, as is a DIR that another run is
writing. Exit codes (ehd_reduced.cmdline): 0 success; 2 refused before anything
is built (a bad scene, option, value or output directory; ``error: ...`` on
stderr, naming the file, key or value); 1 it ran and failed (OpenCASCADE, a
write that failed); 130/143 stopped by SIGINT/SIGTERM. An error on one MPI rank
ends every rank.
Runs under MPI too (``mpirun -n 2 python3 -m geo mesh ...``): gmsh meshes on
rank 0, every rank takes part in the XDMF output, rank 0 writes the rest.
"""
from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

from ehd_reduced import cmdline
from ehd_reduced._io import git_commit, jsonable, write_json

from .scene import LEVELS


def write_outputs(geom, out: Path, comm, msh_file: Path | None, png: bool = True) -> None:
    """Write mesh.xdmf, mesh.png, mesh.json (and move mesh.msh) into ``out`` (collective)."""
    from dolfinx.io import XDMFFile

    msh = geom.mesh
    with XDMFFile(comm, str(out / "mesh.xdmf"), "w") as f:
        f.write_mesh(msh)
        f.write_meshtags(geom.cell_tags, msh.geometry)
        f.write_meshtags(geom.facet_tags, msh.geometry)
    if png:
        from .plot import render

        render(geom, out / "mesh.png")
    if comm.rank == 0:
        info = dict(geom.info)
        info["git_commit"] = git_commit()
        info["files"] = sorted(p.name for p in out.iterdir()) + ["mesh.json"]
        write_json(out / "mesh.json", jsonable(info), indent=1, allow_nan=False)


def cmd_mesh(args) -> int:
    from mpi4py import MPI

    from . import build, load, resources
    from .parallel import agreed, output_dir

    comm = MPI.COMM_WORLD

    def prepare():
        scene = load(args.scene)
        resources.check(scene, args.level, ranks=comm.size, what="mesh", limit_gb=args.memory_limit)
        return scene

    scene = agreed(comm, prepare, code=cmdline.EXIT_REFUSED)
    with output_dir(comm, args.out, "geo mesh", code=cmdline.EXIT_REFUSED) as out:
        tmp = out.tmp
        t0 = time.perf_counter()
        geom = build(scene, level=args.level, comm=comm, msh_path=tmp / "mesh.msh")
        write_outputs(geom, tmp, comm, tmp / "mesh.msh", png=not args.no_png)
        out.commit()
        if comm.rank == 0:
            i = geom.info
            print(f"{out.target}: {i['cells']['fluid']} fluid + {i['cells']['solid']} solid {i['cell_type']} cells, "
                  f"min scaled Jacobian {i['min_scaled_jacobian']['overall']:.3f}, thin spots clamped "
                  f"{i['clamped']['count']}, {time.perf_counter() - t0:.2f} s")
    return 0


def cmd_cad(args) -> int:
    """The scene's layer for fabrication: DIR/layer.step, layer.stl, layer.csv, cad.json.

    The input (width, profile, chord tolerance) is checked before anything is made; the files
    are read back (the STL as a slicer reads it) and must be a closed, outward-oriented surface
    before they replace DIR. A write that fails (a full disk) is one line ``error: DIR/FILE:
    reason`` on stderr and exit status 1; DIR is then as it was and nothing of the run is left
    beside it."""
    import numpy as np

    from ehd_reduced._io import OutputDir, json_text, write_text

    from . import cad, load
    from .scene import write_profile

    t0 = time.perf_counter()
    scene = load(args.scene)
    d = scene.design()
    if scene.dimension == 3:
        width = 2e3 * scene.W if args.width_mm is None else args.width_mm
    elif args.width_mm is None:
        raise ValueError(f"{args.scene}: a 2D scene has no width: give the layer's full width with --width-mm")
    else:
        width = args.width_mm
    L_mm = 1e3 * scene.L
    x = d.x * d.kappa * L_mm
    delta = d.beta * L_mm * np.asarray(d.xi, dtype=float)
    cad._check(x, delta, width, args.chord_tol_mm)  # before anything is written
    with OutputDir(args.out, tool="geo cad") as out:
        name = "layer.step"
        try:
            info = cad.export_layer(x, delta, width, out.tmp / "layer.step", out.tmp / "layer.stl",
                                    chord_tol_mm=args.chord_tol_mm)
            name = "layer.csv"
            write_profile(out.tmp / "layer.csv", x, delta)
            back = cad.read_back(out.tmp / "layer.step", out.tmp / "layer.stl")
            bad = [k for k in ("stl_closed", "stl_oriented", "stl_outward") if not back[k]]
            bad += [k for k in ("stl_normals_disagree", "stl_degenerate") if back[k]]
            if bad:
                raise RuntimeError(f"{out.target / 'layer.stl'}: the STL written fails its read-back "
                                   f"({', '.join(bad)}): {back}; not kept")
            record = dict(scene=str(args.scene), width_mm=width, length_mm=2 * L_mm, beta=d.beta, p0_bar=d.p0_bar,
                          max_thickness_mm=float(delta.max()), min_thickness_mm=float(delta.min()), **info,
                          read_back=back,
                          stl_step_volume_difference=back["stl_volume_mm3"] / back["step_volume_mm3"] - 1,
                          note="y = 0 is the face that lines the channel, y = Delta(x) the face bonded to the "
                               "platform (the mould's profile); x from -L (inlet) to L (outlet), z across the full "
                               "width; the STL is binary, its triangles wound counter-clockwise seen from outside")
            name = "cad.json"
            write_text(out.tmp / "cad.json", json_text(record))
            name = "."
            out.commit()
        except OSError as exc:  # the file in DIR that could not be written, not the temporary beside it
            path = Path(exc.filename) if exc.filename else None
            if path is None or path.name.startswith(".ehd-tmp-"):
                path = out.tmp / name
            try:
                path = out.target / path.relative_to(out.tmp)
            except ValueError:
                pass
            cmdline.error(f"{path}: {exc.strerror or exc}")
            return cmdline.EXIT_FAILED  # leaving the block without a commit removes the temporary directory
    print(f"{out.target}: layer.step, layer.stl ({info['stl_triangles']} triangles, chord tolerance "
          f"{info['chord_tol_mm']:.3g} mm, {back['stl_volume_mm3']:.6g} mm^3, STEP {back['step_volume_mm3']:.6g} mm^3; "
          f"{2 * L_mm:g} x {width:g} mm, {delta.min():.4g} to {delta.max():.4g} mm thick), layer.csv, cad.json, "
          f"{time.perf_counter() - t0:.1f} s")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = cmdline.ArgumentParser(prog="python -m geo", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    m = sub.add_parser("mesh", help="mesh a scene into DIR (mesh.msh, mesh.xdmf, mesh.png, mesh.json)")
    m.add_argument("scene", help="scene file (TOML)")
    m.add_argument("--level", choices=LEVELS, default=None, help="mesh level (default: the scene's [mesh] level)")
    m.add_argument("--out", required=True,
                   help="output directory: new, empty, or an earlier output of this project (replaced as a whole)")
    m.add_argument("--no-png", action="store_true", help="skip the pyvista picture")
    m.add_argument("--memory-limit", type=float, metavar="GB",
                   help="refuse a level whose memory estimate exceeds GB (default: 90 %% of this machine's "
                        "memory, or EHD_MEMORY_LIMIT_GB)")
    c = sub.add_parser("cad", help="the scene's layer for fabrication into DIR (layer.step, layer.stl, layer.csv)")
    c.add_argument("scene", help="scene file (TOML)")
    c.add_argument("--out", required=True,
                   help="output directory: new, empty, or an earlier output of this project (replaced as a whole)")
    c.add_argument("--width-mm", type=float, default=None,
                   help="the layer's full width in mm (default: the 3D scene's 2W; required for a 2D scene); "
                        "from 1e-3 to 1e5")
    c.add_argument("--chord-tol-mm", type=float, default=None, metavar="MM",
                   help="the STL's largest distance from the profile curve (default: 1e-3 mm, or a thousandth "
                        "of the thinnest point if smaller; at least 1e-6)")
    return p


def main(argv=None) -> int:
    from .parallel import main as guarded

    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="geo: %(levelname)s: %(message)s")
    if args.command == "cad":
        def cad():
            try:
                return cmd_cad(args)
            except ValueError as exc:  # a bad scene, width, profile or output directory: nothing was made
                cmdline.error(exc)
                return cmdline.EXIT_REFUSED
            except RuntimeError as exc:  # OpenCASCADE or the read-back failed
                cmdline.error(exc)
                return cmdline.EXIT_FAILED
        return guarded(cad, prog="geo cad")  # SIGTERM/SIGINT unwind it and remove its build directory
    return guarded(lambda: cmd_mesh(args), prog="geo mesh")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
