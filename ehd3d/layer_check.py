"""``python3 -m ehd3d layer-check SCENE``: the reduced model's layer against 3D elasticity of the same layer.

The scene's layer alone (its thickness Delta(x), Poisson ratio, end and side faces; no fluid)
under a uniform pressure on its film face, solved with dolfinx (Q2 hexahedra, MUMPS), in the
reduced model's units (x in x_c, G = 1), beside the extended layer model of ehd_reduced
under the same load (the plane-strain layer along x times the cross-section shape across).
Both are reported relative to Winkler's u = Delta p / (lambda + 2G):

    python3 -m ehd3d layer-check scenes/fig6a-table2-wL.toml --out results/layer-check

writes ``layer_check.csv`` (x, z / W, 3D and reduced ratios on the layer's surface),
``layer_check.json`` (the settings and the largest differences) and ``layer_check.png``,
and prints the midplane table. It tells whether the reduced layer holds for a layer before a
design leans on it: the product of the two plane responses is exact for a layer of uniform
thickness and for an infinitely wide one; where the layer is thick against x_c and free at its
sides its thickness changes couple the two (fig6a Table II's layer at W = L: the product's
midplane compliance is 9.5 % below the 3D one at x = 0; fig3b's within 0.1 %). The reduced
model's ``layer_3d=True`` solves the layer as one body (ehd_reduced.layer3d).

The mesh: ``--nx`` elements along 2L (uniform), ``--ny`` through the thickness, ``--nz``
across the half-width (graded to the side face, z = W sin(pi zeta / 2)); a second solve on
half the counts gives the 3D discretisation estimate in the JSON (``--no-estimate`` skips it).
Serial (one rank): a layer-only solve of this size takes seconds.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
from ehd_reduced import cmdline


def solve_3d(delta, kappa, nu, W, ends="rollers", sides="free", nx=80, ny=4, nz=28):
    """The layer (thickness ``delta(x)``, x in [-1/kappa, 1/kappa], half-width W, all in x_c)
    in 3D elasticity with G = 1: its flat face y = 0 under a uniform pressure 1 (the film's
    side), its face y = Delta(x) bonded (the platform's), as in the device and in
    ehd_reduced's layer; returns (x, z, ratio) on the loaded face's Q2 nodes,
    ratio = u_y / (Delta / (lambda + 2G)) (relative to Winkler's compression)."""
    import ufl
    from dolfinx import fem, mesh
    from dolfinx.fem.petsc import LinearProblem
    from mpi4py import MPI
    comm = MPI.COMM_SELF
    half = 1.0 / kappa
    msh = mesh.create_box(comm, [np.array([-half, 0.0, 0.0]), np.array([half, 1.0, 1.0])], [nx, ny, nz],
                          cell_type=mesh.CellType.hexahedron)
    X = msh.geometry.x
    X[:, 2] = W * np.sin(0.5 * np.pi * X[:, 2])  # graded to the side face
    X[:, 1] = X[:, 1] * delta(X[:, 0])
    G = 1.0
    lam = 2.0 * G * nu / (1.0 - 2.0 * nu)
    V = fem.functionspace(msh, ("Lagrange", 2, (3,)))
    u, v = ufl.TrialFunction(V), ufl.TestFunction(V)

    def eps(w):
        return ufl.sym(ufl.grad(w))

    def sig(w):
        return 2 * G * eps(w) + lam * ufl.tr(eps(w)) * ufl.Identity(3)
    fdim = 2

    def facets(f):
        return mesh.locate_entities_boundary(msh, fdim, f)
    # as in the device and in the reduced model's layer: the film's face y = 0 is flat and loaded,
    # the face on the platform, y = Delta(x), is bonded
    surface = facets(lambda x: np.isclose(x[1], 0.0))
    end_f = facets(lambda x: np.isclose(np.abs(x[0]), half))
    sym = facets(lambda x: np.isclose(x[2], 0.0))
    side = facets(lambda x: np.isclose(x[2], W))
    platform = facets(lambda x: np.isclose(x[1], delta(x[0]), rtol=0, atol=1e-9 * max(1.0, float(np.max(delta(x[0]))))))
    bcs = [fem.dirichletbc(np.zeros(3), fem.locate_dofs_topological(V, fdim, platform), V)]
    fixed = [(2, sym)]
    fixed += {"rollers": [(0, end_f)], "clamped": [(0, end_f), (1, end_f), (2, end_f)], "free": []}[ends]
    fixed += {"rollers": [(2, side)], "clamped": [(0, side), (1, side), (2, side)], "free": []}[sides]
    for comp, fs in fixed:
        Vc = V.sub(comp)
        bcs.append(fem.dirichletbc(0.0, fem.locate_dofs_topological(Vc, fdim, fs), Vc))
    tags = mesh.meshtags(msh, fdim, np.sort(surface), np.ones(len(surface), dtype=np.int32))
    ds = ufl.Measure("ds", domain=msh, subdomain_data=tags)
    n = ufl.FacetNormal(msh)
    prob = LinearProblem(ufl.inner(sig(u), eps(v)) * ufl.dx, -ufl.inner(n, v) * ds(1), bcs=bcs,
                         petsc_options={"ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "mumps"})
    uh = prob.solve()
    Vy, m = V.sub(1).collapse()
    uy = uh.x.array[m]
    xy = Vy.tabulate_dof_coordinates()
    msh.topology.create_connectivity(fdim, 3)
    on = np.unique(fem.locate_dofs_topological(Vy, fdim, surface))
    # the thickness above a node is the mesh's (trilinear geometry: linear between the x vertices)
    xv = np.linspace(-half, half, nx + 1)
    d = np.interp(xy[on, 0], xv, delta(xv))
    ratio = uy[on] / (d / (lam + 2 * G))  # the pressure pushes the surface into the layer: u_y > 0
    return np.round(xy[on, 0], 12) + 0.0, np.round(xy[on, 2], 12) + 0.0, ratio


def reduced(delta, kappa, nu, W, ends, sides, x, z):
    """The extended layer model's surface ratio at (x, z) under the uniform pressure: the
    plane-strain layer's response (relative to Winkler) times the section shape s(z; Delta/W)."""
    from ehd_reduced import extended as ex
    degree, h_max, end_fraction = ex.default_mesh(ends)
    lay = ex.discrete_layer(delta, kappa, nu, ends, degree, h_max, end_fraction)
    nodes = lay.mesh.nodes
    w = lay.solve(np.ones(len(nodes))) / delta(nodes)  # Layer.solve is Delta p for Winkler's layer
    wx = lay.interpolate(w, x)
    if sides == "rollers":
        return wx
    r = delta(nodes) / W
    sec = ex.cross_section(float(r.min()), float(r.max()), nu, sides, max(8, degree + 2))
    s = np.array([float(sec.shape_at(float(delta(np.array([xx]))[0] / W), np.array([zz / W]))[0])
                  for xx, zz in zip(x, z)])
    return wx * s


def _load(scene_path, nu=None):
    """The scene and the layer's Poisson ratio, checked (ValueError naming what is wrong)."""
    import geo
    scene = geo.load(scene_path)
    if scene.dimension != 3:
        raise ValueError(f"{scene_path}: layer-check needs a 3D scene (its layer's sides and width)")
    nu = scene.system.nu if nu is None else nu
    if not 0.0 <= nu < 0.5:
        raise ValueError(f"--nu must lie in [0, 0.5) (the displacement form); got {nu!r}")
    return scene, nu


def check(scene_path, nx=80, ny=4, nz=28, estimate=True, nu=None, scene=None):
    """Both ratios for the scene's layer; returns (rows (x, z/W, ratio_3d, ratio_reduced), summary).
    ``scene``: the scene already loaded from ``scene_path`` (and ``nu`` resolved) by :func:`_load`."""
    if scene is None:
        scene, nu = _load(scene_path, nu)
    d = scene.design()
    kappa, beta = d.kappa, d.beta
    W = scene.W / scene.L / kappa

    def delta(x):
        return (beta / kappa) * d.xi_at(np.asarray(x, float))
    sides, ends = scene.boundary.layer_sides, scene.boundary.layer_ends
    t0 = time.perf_counter()
    x, z, r3 = solve_3d(delta, kappa, nu, W, ends, sides, nx, ny, nz)
    t3 = time.perf_counter() - t0
    o = np.lexsort((z, x))
    x, z, r3 = x[o], z[o], r3[o]
    t0 = time.perf_counter()
    rr = reduced(delta, kappa, nu, W, ends, sides, x, z)
    tr = time.perf_counter() - t0
    mid = np.isclose(z, 0.0)
    diff = rr - r3
    summary = dict(scene=str(scene_path), nu=nu, ends=ends, sides=sides, W_over_L=scene.W / scene.L,
                   delta_max_over_xc=float(beta / kappa), mesh=dict(nx=nx, ny=ny, nz=nz),
                   midplane_max_rel_diff=float(np.abs(diff[mid] / r3[mid]).max()),
                   midplane_x_of_max=float(x[mid][np.argmax(np.abs(diff[mid] / r3[mid]))]),
                   surface_max_rel_diff=float(np.abs(diff / r3).max()), solve_3d_s=t3, reduced_s=tr)
    if estimate:
        xc, zc, rc = solve_3d(delta, kappa, nu, W, ends, sides, max(2, nx // 2), max(1, ny // 2), max(2, nz // 2))
        midc = np.isclose(zc, 0.0)
        oc = np.argsort(xc[midc])
        summary["midplane_3d_level_change"] = float(np.abs(np.interp(x[mid], xc[midc][oc], rc[midc][oc]) - r3[mid]).max()
                                                    / np.abs(r3[mid]).max())
    return np.column_stack([x, z / W, r3, rr]), summary


def _png(rows, path: Path, summary):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    mid = np.isclose(rows[:, 1], 0.0)
    a.plot(rows[mid, 0], rows[mid, 2], "k-", label="3D elasticity (dolfinx)")
    a.plot(rows[mid, 0], rows[mid, 3], "C0--", label="reduced: plane strain x section")
    a.set_xlabel("x / x_c")
    a.set_ylabel("u / u_Winkler at the midplane")
    a.legend(fontsize=8)
    xs = np.unique(rows[:, 0])
    for k, xv in enumerate(xs[np.linspace(0, len(xs) - 1, 5).astype(int)[1:-1]]):
        sel = np.isclose(rows[:, 0], xv)
        b.plot(rows[sel, 1], rows[sel, 2], "-", color=f"C{k}", label=f"3D, x = {xv:.2f}")
        b.plot(rows[sel, 1], rows[sel, 3], "--", color=f"C{k}", label="reduced")
    b.set_xlabel("z / W")
    b.set_yscale("log")
    b.legend(fontsize=7)
    fig.suptitle(f"{Path(summary['scene']).name}: the layer alone under a uniform pressure "
                 f"(nu {summary['nu']}, {summary['sides']} sides, {summary['ends']} ends)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def check_memory(nx: int, ny: int, nz: int, limit_gb: float | None = None) -> float:
    """The layer check's memory estimate (MB, :func:`geo.resources.layer_check_estimate_mb`);
    ValueError naming the counts, the estimate and the limit if it exceeds the limit."""
    from geo import resources
    if limit_gb is not None and not (limit_gb > 0 and math.isfinite(limit_gb)):
        raise ValueError(f"--memory-limit must be a positive number of GB; got {limit_gb!r}")
    est = resources.layer_check_estimate_mb(nx, ny, nz)
    lim, src = resources.limit_mb(limit_gb)
    if est > lim:
        n = 3 * (2 * nx + 1) * (2 * ny + 1) * (2 * nz + 1)
        raise ValueError(f"--nx {nx} --ny {ny} --nz {nz} ({nx * ny * nz:.3g} Q2 cells, {n:.3g} unknowns) needs about "
                         f"{est / 1024:.3g} GB, above the limit of {lim / 1024:.3g} GB ({src}); use fewer cells "
                         f"(the default 80 x 4 x 28 needs about {resources.layer_check_estimate_mb(80, 4, 28) / 1024:.2g} GB) "
                         f"or raise the limit with --memory-limit GB or {resources.ENV_LIMIT}")
    return est


def _count(text):
    v = int(text)
    if not 1 <= v <= 400:
        raise argparse.ArgumentTypeError(f"must be an integer in [1, 400]; got {text!r}")
    return v


def main(argv=None) -> int:
    """The command line (SIGTERM/SIGINT unwind it and remove its build directory: geo.parallel.main)."""
    from geo.parallel import main as guarded
    return guarded(lambda: _main(argv), prog="ehd3d layer-check")


def _main(argv=None) -> int:
    ap = cmdline.ArgumentParser(prog="python3 -m ehd3d layer-check", description=__doc__.split("\n\n")[0])
    ap.add_argument("scene", help="a 3D scene TOML file")
    ap.add_argument("--out", required=True, help="output directory (new, empty, or an earlier output of layer-check)")
    ap.add_argument("--nx", type=_count, default=80, help="elements along 2L (default 80)")
    ap.add_argument("--ny", type=_count, default=4, help="elements through the thickness (default 4)")
    ap.add_argument("--nz", type=_count, default=28, help="elements across the half-width (default 28)")
    ap.add_argument("--nu", type=float, default=None, help="override the layer's Poisson ratio, in [0, 0.5)")
    ap.add_argument("--no-estimate", action="store_true", help="skip the half-resolution 3D solve")
    ap.add_argument("--memory-limit", type=float, metavar="GB",
                    help="refuse a mesh whose memory estimate exceeds GB (default: 90 %% of this machine's "
                         "memory, or EHD_MEMORY_LIMIT_GB)")
    args = ap.parse_args(argv)
    from ehd_reduced._io import OutputDir, OutputError
    try:
        scene, nu = _load(args.scene, args.nu)
        est = check_memory(args.nx, args.ny, args.nz, args.memory_limit)
        out = OutputDir(Path(args.out), tool="ehd3d layer-check")
    except (ValueError, OSError, OutputError) as exc:
        cmdline.error(exc)
        return 2
    n = 3 * (2 * args.nx + 1) * (2 * args.ny + 1) * (2 * args.nz + 1)
    print(f"layer-check: 3D layer {args.nx} x {args.ny} x {args.nz} Q2 cells, {n} unknowns, memory estimate "
          f"{est / 1024:.2g} GB; solving (about a minute at the default mesh on an idle 2-core machine)",
          file=sys.stderr, flush=True)
    try:
        with out as od:
            rows, summary = check(args.scene, args.nx, args.ny, args.nz, not args.no_estimate, nu, scene=scene)
            np.savetxt(od.tmp / "layer_check.csv", rows, delimiter=",", header="x,z_over_W,ratio_3d,ratio_reduced",
                       comments="", fmt="%.10g")
            (od.tmp / "layer_check.json").write_text(json.dumps(summary, indent=1) + "\n")
            _png(rows, od.tmp / "layer_check.png", summary)
            od.commit()
    except (OutputError, RuntimeError) as exc:
        cmdline.error(exc)
        return 1
    except OSError as exc:
        from ehd_reduced._io import describe_os_error
        cmdline.error(describe_os_error(exc))
        return 1
    mid = np.isclose(rows[:, 1], 0.0)
    print(f"{summary['scene']}: the layer alone, uniform pressure; u / u_Winkler at the midplane")
    print("     x     3D      reduced   reduced/3D - 1")
    xm = rows[mid]
    for i in np.linspace(0, len(xm) - 1, min(len(xm), 21)).astype(int):
        print(f"{xm[i, 0]:7.3f}  {xm[i, 2]:.4f}  {xm[i, 3]:.4f}  {100 * (xm[i, 3] / xm[i, 2] - 1):+7.2f} %")
    change = summary.get("midplane_3d_level_change")
    change = ("not estimated (--no-estimate)" if change is None else
              f"{100 * change:.2f} % (against half the cells)")
    print(f"largest midplane difference {100 * summary['midplane_max_rel_diff']:.2f} % at x = "
          f"{summary['midplane_x_of_max']:.3f}; 3D level change {change}; "
          f"3D solve {summary['solve_3d_s']:.1f} s, reduced {summary['reduced_s']:.2f} s; wrote {Path(args.out)}")
    return 0
