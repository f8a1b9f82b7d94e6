"""Command line: ``python -m ehd_reduced <command>``.

Commands
--------
``design --case NAME [--system table1|table2] [--n N] [--json] [-o FILE]``
    Build and solve one of the paper's cases (:func:`ehd_reduced.cases.run`);
    print a summary, or with ``--json`` one JSON object (the case's groups,
    regularisation steps, pressure drop and arrays x, xi, b_over_H, gap,
    gap_target, p, shear_bottom).
``design ... --layer-model extended [--width W|inf] [--sides free|clamped|rollers] [--ends rollers|free|clamped] [--nu F]``
    The case's layer designed for its target with the extended layer model
    (:func:`ehd_reduced.extended.inverse_b_extended`), from the system's starting
    thickness; the summary adds the model's settings and the design's error.
``predict --case NAME [--system ...] [--layer-model winkler|extended] [--width W|inf] [--sides ...] [--ends ...] [--film averaged|span] [--layer-3d] [--nu F] [--json] [-o FILE]``
    The midplane gap of the case's paper design (the Winkler inverse-B layer) under
    the chosen layer model: keys x, gap, solve_time_s, layer_model and its settings.
    ``--width`` is W / L (the channel's half-width over L; inf: the 2D slit, the
    default), ``--sides`` the layer's side faces at finite width (free by default),
    ``--ends`` its end faces (rollers by default, as in the scenes), ``--film`` the
    film at finite width (averaged across the span, the default, or span: its
    Reynolds equation over (x, z); about a second), ``--layer-3d`` the layer as one
    3D body (with the span film; about 8 s on an idle 2-core machine, several times
    that under load), ``--nu`` overrides the system's (with the Winkler layer too:
    phi0 goes as 1 / (lambda + 2G)).

Layer options that do not apply are refused (exit 2), never ignored: --width,
--sides, --ends, --film and --layer-3d with the Winkler layer (and --nu in
``design`` with it); --sides, --film and --layer-3d at --width inf (the slit);
--film span with --sides rollers without --layer-3d (plane strain across the
span: the film is uniform across it); --film averaged with --layer-3d (the 3D
layer's film is the span film).

``solve --xi EXPR --b EXPR --phi0 F --p0-bar F [--gamma F] [--kappa F] [--n N] [--method M] [--json] [-o FILE]``
    The forward problem for a layer profile xi(x) and slip b/H(x) given as
    formulas in x (numbers, ``x``, ``+ - * / **``, ``pi``, ``e`` and the
    functions sin cos tan sinh cosh tanh exp log sqrt arctanh arctan abs),
    parsed by a whitelist of the syntax tree: nothing is ever ``eval``'d.
``figures --out DIR [--system ...] [--only NAME ...]``
    Write the paper's figures 2-9 as PNGs (:func:`ehd_reduced.plots.make_all`;
    needs matplotlib); print each path and the total time.
``bench [ARGS ...]``
    Hand ARGS to ``ehd_reduced.bench.main`` (imported only when asked for).

Exit codes (:mod:`ehd_reduced.cmdline`, the convention of the project's command
lines): 0 success; 2 the request was refused before anything ran (a bad
argument, value or choice, a missing or unknown option, an option that does not
apply, a parameter the library refuses, a request above the memory limit, an
output path that is too long, not writable or under a regular file); 1 it ran
and failed (a solver that does not converge, a channel that closes, a target no
layer can meet, out of memory, a write that fails, matplotlib missing for
``figures``); 130 on Ctrl-C. Refusals and failures print exactly one line
``error: ...`` on stderr and no traceback: a refusal names the option or
parameter, the value and the allowed range or choices (argparse's usage block
is not printed), a failure says where and why. Negative numbers are values in
any spelling (``--p0-bar -1e9``). Output paths (``-o``, ``--out``, ``bench
--plot``) are checked before anything is computed; files are written to a
temporary name in the target directory and renamed into place.

Progress: work that takes more than a few seconds prints short lines on stderr
(never on stdout, which holds ``--json``): ``predict --layer-3d`` at once (its
3D layer's cells and dofs, factorisation time, film steps), any command after 5 s.
"""
from __future__ import annotations

import argparse
import errno
import importlib
import importlib.util
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from . import cases, cmdline, memory
from ._io import json_text, jsonable, write_text
from .cmdline import Failed, Progress, Refused
from .errors import MemoryLimitError
from .formula import FUNCTIONS, Formula
from .forward import METHODS

from . import names  # noqa: E402
from .names import SYSTEMS  # noqa: E402  (spelled once)


def _formula_arg(text):
    try:
        return Formula(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


# ------------------------------------------------------------ argument types
def _int_at_least(lo):
    def parse(text):
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer >= {lo}; got {text!r}") from None
        if v < lo:
            raise argparse.ArgumentTypeError(f"must be an integer >= {lo}; got {v}")
        return v
    return parse


def _finite_float(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a finite number; got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be a finite number; got {text!r}")
    return v


def _path_arg(text):
    """A path; an empty one is refused (Path('') would silently mean the current directory)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("must be a non-empty path")
    return Path(text)


def _positive_float(text):
    v = _finite_float(text)
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be > 0; got {text!r}")
    return v


# ------------------------------------------------------------ output
def write_atomic(path, text: str) -> Path:
    """Write ``text`` to ``path`` via a temporary file in the same directory and os.replace."""
    try:
        return write_text(path, text)
    except OSError as exc:  # it ran: a disk that fills, a directory removed meanwhile
        raise Failed(f"cannot write {path}: {os_reason(exc, path)}") from None


def _existing_ancestor(p: Path) -> Path:
    while not os.path.lexists(p) and p != p.parent:
        p = p.parent
    return p


def os_reason(exc: OSError, path) -> str:
    """Why an OSError happened, in words about the user's path (not a temporary name)."""
    p = Path(os.path.abspath(os.path.expanduser(str(path))))
    anc = _existing_ancestor(p.parent)
    if exc.errno in (errno.ENOTDIR, errno.EEXIST) and not anc.is_dir():
        return f"{anc} is not a directory"
    if exc.errno == errno.EISDIR or (p.is_dir() and exc.errno in (errno.EEXIST, errno.EISDIR)):
        return f"{p} is a directory"
    if exc.errno == errno.ENAMETOOLONG:
        return "a file name in it is longer than the file system allows"
    if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        return f"no permission to write in {anc} ({exc.strerror})"
    return exc.strerror or str(exc)


def check_output_path(path, what: str, kind: str = "file") -> Path:
    """Refuse, before anything is computed, an output path that cannot be written:
    a name longer than the file system allows, a parent that is a regular file, a
    directory where a file is wanted (or a file where a directory is), a parent
    without write permission. Nothing is left behind (a probe file in the nearest
    existing directory is removed at once). Raises cmdline.Refused naming it."""
    raw = str(path)
    if not raw.strip():
        raise Refused(f"{what}: empty path")
    p = Path(os.path.abspath(os.path.expanduser(raw)))
    anc = _existing_ancestor(p)
    try:
        name_max = os.pathconf(anc if anc.is_dir() else anc.parent, "PC_NAME_MAX")
        path_max = os.pathconf(anc if anc.is_dir() else anc.parent, "PC_PATH_MAX")
    except (OSError, ValueError):
        name_max, path_max = 255, 4096
    for part in p.parts[1:]:
        if len(os.fsencode(part)) > name_max:
            raise Refused(f"{what} {raw}: the name {part[:40]!r}... has {len(os.fsencode(part))} bytes; this "
                          f"file system allows at most {name_max}")
    if len(os.fsencode(str(p))) >= path_max:
        raise Refused(f"{what} {raw}: the path has {len(os.fsencode(str(p)))} bytes; at most {path_max - 1} allowed")
    if anc == p:  # the path itself exists
        if kind == "file" and p.is_dir():
            raise Refused(f"{what} {raw}: is a directory, not a file")
        if kind == "dir" and not p.is_dir():
            raise Refused(f"{what} {raw}: exists and is not a directory")
        where = p if kind == "dir" else p.parent
    else:
        if not anc.is_dir():
            raise Refused(f"{what} {raw}: {anc} is not a directory")
        where = anc
    if not os.access(where, os.W_OK | os.X_OK):
        raise Refused(f"{what} {raw}: no permission to write in {where}")
    # access() says yes to root everywhere; a probe file (removed at once) asks the file system
    import tempfile
    try:
        fd, probe = tempfile.mkstemp(dir=where, prefix=".ehd-probe-")
    except OSError as exc:
        raise Refused(f"{what} {raw}: no permission to write in {where} ({exc.strerror})") from None
    os.close(fd)
    os.unlink(probe)
    return p


def _emit(args, payload: dict, summary: str) -> None:
    text = json_text(jsonable(payload), allow_nan=False)
    if args.output is not None:
        write_atomic(args.output, text)
    if args.json:
        print(text, end="")
    else:
        print(summary)
        if args.output is not None:
            print(f"wrote {args.output}")


def _extremes(label, x, y, fmt="{:.4g}"):
    i, j = int(np.argmin(y)), int(np.argmax(y))
    return (f"  {label}: min {fmt.format(y[i])} at x = {x[i]:.3g}, "
            f"max {fmt.format(y[j])} at x = {x[j]:.3g}")


# ------------------------------------------------------------ commands
#: the case options a device file replaces (its own channel, layer and flow)
_CASE_ONLY = (("case", "--case"), ("n", "--n"), ("width", "--width"), ("sides", "--sides"), ("ends", "--ends"),
              ("film", "--film"), ("layer_3d", "--layer-3d"), ("nu", "--nu"), ("output", "-o"))


def _device_args(args, command):
    """A device-file command's checks: the case options do not apply, --out is given and checked."""
    for dest, flag in _CASE_ONLY:
        if getattr(args, dest, None) is not None:
            raise Refused(f"{flag} does not apply with a device file ({args.device}): its [channel], [layer], "
                          f"[fluid] and [target] say it ({flag} is an option of --case NAME, the paper's cases)")
    if args.system != "table1" and args.system is not None:
        raise Refused(f"--system does not apply with a device file ({args.device})")
    if args.layer_model not in ("auto", "winkler", "plane-strain", "product", "product-span", "layer-3d"):
        raise Refused(f"--layer-model {args.layer_model} does not apply with a device file: name a model or leave "
                      "the default auto")
    if args.out is None:
        raise Refused(f"{command} {args.device}: --out DIR is required (design.json, layer.csv, design.png)")
    check_output_path(args.out, "--out", kind="dir")


def _case_args(args):
    """A paper case's command: the device file's options do not apply."""
    for flag, given in (("--out", args.out is not None), ("--accept", bool(args.accept)),
                        ("--no-robustness", args.no_robustness)):
        if given:
            raise Refused(f"{flag} applies to a device file (DEVICE.toml), not to --case {args.case}")


def _load_device(args):
    if importlib.util.find_spec("matplotlib") is None:  # design.png: found out before anything runs
        raise Failed("a device file's design.png needs matplotlib; install it with: pip install matplotlib")
    from . import device
    overrides = None
    if getattr(args, "outlet_pressure", None) is not None:
        # a given layer at a given outlet pressure: the design's outlet thickness no longer applies
        overrides = {"outlet.pressure": args.outlet_pressure, "layer.outlet_thickness": None}
    try:
        return device.load(args.device, accept=tuple(a for a in args.accept if a in device.CHECKS),
                           overrides=overrides)
    except OSError as exc:
        raise Refused(f"{args.device}: cannot read the device file ({os_reason(exc, args.device)})") from None


def _device_summary(res, out):
    m = res.layer_model
    exp = m.get("expected_error")
    exp = "not estimated" if exp is None else f"{100 * exp:.2g} % of the max height"
    lines = [f"{res.device.source}: {res.kind} with the {m['model']} layer model (expected error {exp})",
             f"    why: {m['reason']}",
             f"  layer {1e3 * res.thickness_m.min():.4g}-{1e3 * res.thickness_m.max():.4g} mm thick; height "
             f"{1e6 * res.height_m.min():.4g}-{1e6 * res.height_m.max():.4g} um",
             f"  outlet pressure {res.outlet_pressure_Pa:.5g} Pa, inlet {res.inlet_pressure_Pa:.5g} Pa, pressure drop "
             f"{res.pressure_drop_Pa:.5g} Pa; reduced Reynolds number {res.device.reduced_reynolds:.3g}"]
    if res.target_error is not None:
        lines.append(f"  max |height - target| = {100 * res.target_error:.2g} % of the max target")
    lines += [f"  miss: {t}" for t in res.misses]
    lines += [f"  note: {t}" for t in res.notes]
    lines += [f"  warning: {c.message}" for c in tuple(res.device.checks) + tuple(res.checks)
              if c.severity == "warning"]
    if res.robustness is not None:
        rob = res.robustness
        lines.append(f"  robustness ({rob['solves']} solves, {rob['time_s']:.3g} s; layer and outlet pressure held):")
        lines += [f"    {t}" for t in rob["summary"]]
    lines.append(f"wrote {out}: design.json, layer.csv, design.png; the 3D check: docker/run mpirun -n 2 python3 -m "
                 f"ehd3d run {out}/check-3d.toml --out {out}-3d")
    return "\n".join(lines)


def _cmd_design_device(args) -> int:
    _device_args(args, "design")
    from . import device_design as dd
    dev = _load_device(args)
    with Progress(f"design: {args.device}", after=_PROGRESS_AFTER, every=_PROGRESS_EVERY):
        res = dd.design(dev, accept=tuple(args.accept), layer_model=args.layer_model)
    if not args.no_robustness:
        with Progress(f"design: {args.device}: robustness", after=_PROGRESS_AFTER, every=_PROGRESS_EVERY):
            res = dd.with_robustness(res)
    out = dd.write(res, args.out, tool="ehd_reduced design")
    print(_device_summary(res, out))
    return 0


def _cmd_predict_device(args) -> int:
    _device_args(args, "predict")
    from . import device_design as dd
    dev = _load_device(args)
    with Progress(f"predict: {args.device}", after=_PROGRESS_AFTER, every=_PROGRESS_EVERY):
        res = dd.predict(dev, args.layer, accept=tuple(args.accept), layer_model=args.layer_model)
    if not args.no_robustness:
        with Progress(f"predict: {args.device}: robustness", after=_PROGRESS_AFTER, every=_PROGRESS_EVERY):
            res = dd.with_robustness(res)
    out = dd.write(res, args.out, tool="ehd_reduced predict")
    print(_device_summary(res, out))
    return 0


def _cmd_design(args) -> int:
    if args.device is not None:
        return _cmd_design_device(args)
    if args.case is None:
        raise Refused("design: give a device file (design DEVICE.toml --out DIR) or --case NAME (a paper case)")
    _case_args(args)
    _check_layer_options(args)
    if args.output is not None:
        check_output_path(args.output, "-o")
    choice = None
    if args.layer_model != "winkler":
        choice = _design_choice(args)
        if choice is not None and choice.model != "winkler":
            if args.n is not None:
                raise Refused(f"--n {args.n}: the {choice.model} design runs on the case's 1001-point grid (--n "
                              "applies to the paper's Winkler design only)")
            return _design_extended(args)
    if args.n is not None:  # the grid itself is allocated here, so check before it is
        memory.check(f"design --case {args.case} on {args.n} points", memory.estimate_inverse("B", args.n))
    x = None if args.n is None else np.linspace(-1.0 / cases.KAPPA, 1.0 / cases.KAPPA, args.n)
    with Progress(f"design: case {args.case}", after=_PROGRESS_AFTER, every=_PROGRESS_EVERY):
        res = cases.run(args.case, args.system, x=x)
    d = res.to_dict()
    err = None if res.gap_target is None else float(np.max(np.abs(res.gap - res.gap_target)))
    d.update(target_error=err, paper_caption=cases.CAPTIONS[args.case], method=res.forward.method,
             solver_message=res.forward.message, n=int(res.x.size))
    cap = cases.CAPTIONS[args.case]
    lines = [f"case {res.name}: {res.title} (system {res.system})",
             *_model_lines(choice, d, "the paper's design with the Winkler layer"),
             f"  steps: {'; '.join(res.steps)}",
             f"  beta = {res.beta:.4g}, phi0 = {res.phi0:.4g}, p0_bar = {res.p0_bar:.4g}, "
             f"gamma = {res.gamma:.4g}, kappa = {res.kappa:.4g}",
             f"  paper caption: beta = {cap['beta']:g}, phi0 = {cap['phi0']:g}, p0_bar = {cap['p0_bar']:g}",
             "  regularisation:" + (" none" if not res.regularisation else ""),
             *[f"    - {s}" for s in res.regularisation],
             *(["  accepted misses of a target:", *[f"    - {s}" for s in res.accepted]] if res.accepted else []),
             _extremes("gap", res.x, res.gap),
             _extremes("xi", res.x, res.xi),
             _extremes("b/H", res.x, res.b_over_H),
             f"  pressure drop = {res.forward.pressure_drop:.6g}",
             f"  gap target error = {err:.3g}" if err is not None else "  gap target: none (forward case)",
             f"  solver: {res.forward.method}, {res.forward.message}"]
    _emit(args, d, "\n".join(lines))
    return 0


def _width_arg(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number > 0 or inf (W / L); got {text!r}") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be > 0 or inf (W / L); got {text!r}")
    return v


_PROGRESS_AFTER, _PROGRESS_EVERY = 5.0, 10.0  # a command that runs longer than 5 s says so, then every 10 s
_LAYER_OPTIONS = (("width", "--width"), ("sides", "--sides"), ("ends", "--ends"), ("film", "--film"),
                  ("layer_3d", "--layer-3d"), ("nu", "--nu"))
_LAYER_3D_CELLS = (40, 2, 14)  # ehd_reduced.extended's default for layer_3d=True
# python -m ehd_reduced predict --case fig6a --system table2 --layer-model extended --width 1 --layer-3d: 9.1, 8.5,
# 7.0 s (the solve 7.5, 7.0, 5.6 s) on the project's 2-core machine, idle (load 0.5-0.9); with --film span instead
# of --layer-3d the command 2.4-3.0 s, its solve about 1 s. Under load (2-3 other busy processes) both took 3-20
# times as long: the banded LAPACK calls of OpenBLAS's threads wait for each other (OPENBLAS_NUM_THREADS=1: 7-10 s)
_LAYER_3D_TIME = "about 8 s"
_SPAN_FILM_TIME = "about a second"


def _given(args):
    """The layer options given on the command line (their defaults are None)."""
    return [flag for dest, flag in _LAYER_OPTIONS if getattr(args, dest) is not None]


def _check_layer_options(args):
    """Refuse a layer option that does not apply to the others (it was ignored before), naming it."""
    given = _given(args)
    if args.layer_model == "winkler":
        # predict applies --nu to the Winkler layer (phi0 goes as 1 / (lambda + 2G)); design's is the paper's
        for flag in given:
            if flag == "--nu" and args.command == "predict":
                continue
            extra = " (the Winkler layer has no thickness, end or side effects)" if flag != "--nu" else \
                " (design with the Winkler layer is the paper's, at the system's nu; predict takes --nu)"
            raise Refused(f"{flag} does not apply to --layer-model winkler{extra}; give another --layer-model (auto, "
                          "the default, or a model that has it)")
        return
    if args.layer_model != "extended":
        for flag in ("--film", "--layer-3d"):
            if flag in given:
                why = ("which chooses the film and the 3D layer itself" if args.layer_model == "auto" else
                       "a model with its own film and layer")
                raise Refused(f"{flag} does not apply with --layer-model {args.layer_model}, {why}; name the model "
                              f"instead (--layer-model product-span for the span film, layer-3d for the 3D layer)")
    slit = args.width is None or not math.isfinite(args.width)
    if slit:
        w = "--width inf (the default)" if args.width is None else "--width inf"
        why = {"--sides": f"{w} is the 2D slit, which has no side faces",
               "--film": f"{w} is the 2D slit, whose film has no span to average over or solve across",
               "--layer-3d": f"{w} is the 2D slit, whose layer is the plane-strain one already"}
        for flag in ("--sides", "--film", "--layer-3d"):
            if flag in given:
                raise Refused(f"{flag} needs a finite --width: {why[flag]}")
        return
    if args.layer_3d and args.film == "averaged":
        raise Refused("--film averaged does not apply with --layer-3d: the 3D layer's film is the span film "
                      "(give --film span or no --film)")
    if args.film == "span" and args.sides == "rollers" and not args.layer_3d:
        raise Refused("--film span does not apply with --sides rollers: the layer on side rollers deflects in plane "
                      "strain, uniform across the span, and so is the film (give --film averaged, no --film, or "
                      "--sides free|clamped)")


def _json_settings(settings):
    """JSON has no infinity: the slit's width is written "inf"."""
    w = settings.get("width")
    return dict(settings, width="inf") if w is not None and not math.isfinite(w) else settings


def _phi0_for_nu(phi0, system, nu):
    """phi0 of the same system with another Poisson ratio: phi0 goes as 1 / (lambda + 2G)."""
    return phi0 * system.M / system.with_(nu=nu).M


def _width_text(settings):
    if settings.get("sides") is None:
        return "inf (2D slit)"
    return (f"{settings['width']:g}, {settings['sides']} sides, film {settings['film']}"
            + (", 3D layer" if settings.get("layer_3d") else ""))


def _progress(command, args, settings=None):
    """Progress lines on stderr for a command's solve: with the 3D layer at once (its cells, what
    it does, how long it takes idle), every 5 s; anything else after 5 s, every 10 s."""
    what = f"{command}: case {args.case}" + (" with the extended layer" if args.layer_model == "extended" else "")
    if settings is not None and settings.get("layer_3d"):
        nx, ny, nz = _LAYER_3D_CELLS
        what = f"{command}: 3D layer {nx} x {ny} x {nz} cells"
        if command == "design":  # every correction of the thickness is a new layer: factorised again
            start = (f"case {args.case}, one 3D-layer solve per correction of the thickness (up to 30; "
                     f"each {_LAYER_3D_TIME} on an idle machine)")
        else:
            start = (f"case {args.case}, assembling, factorising and solving it with the span film (and a "
                     f"{max(4, nx // 2)} x {ny} x {max(4, nz // 2)} one for the error estimate; {_LAYER_3D_TIME} "
                     "on an idle machine)")
        return Progress(what, after=0.0, every=5.0, start=start)
    return Progress(what, after=_PROGRESS_AFTER, every=_PROGRESS_EVERY)


def _layer_3d_done(lm, wall):
    """The last progress line of a 3D-layer solve, from its result's layer_model."""
    l3 = lm.get("layer_3d") or {}
    return (f"{l3.get('dofs')} dofs, built in {l3.get('build_s', float('nan')):.1f} s (factorising "
            f"{l3.get('factor_s', float('nan')):.1f} s of it); the span film in {lm.get('span_steps')} fixed-point "
            f"steps; {wall:.1f} s in all (with the error estimate's coarser layer)")


def _front_layer(args, sysm):
    """The front's ``layer`` and physics keywords from the command line (ehd_reduced.front)."""
    physics = dict(nu=sysm.nu if args.nu is None else args.nu, ends=args.ends, width=args.width, sides=args.sides)
    if args.layer_model == "extended":
        physics.update(film=args.film, layer_3d=True if args.layer_3d else None)
    return (None if args.layer_model == "auto" else args.layer_model), physics


def _design_choice(args):
    """The model a layer design of the case takes (ehd_reduced.layer_models.choose), or None for a
    case that is not a layer design (its pipeline is the paper's)."""
    from . import front, layer_models as lm, params
    if args.case not in _LAYER_DESIGNS:
        if args.layer_model not in ("auto", "winkler"):
            raise Refused(f"--case {args.case}: it has no layer design for its gap (it is a forward or slip case); "
                          f"--layer-model {args.layer_model} designs {', '.join(_LAYER_DESIGNS)}")
        return None
    sysm = params.system(args.system)
    res = cases.run(args.case, args.system)  # the paper's (Winkler) design: the layer the model is chosen for
    model, physics = _front_layer(args, sysm)
    spec = front.layer_of(model, **physics)
    lm.check_width(spec.width, res.gamma)
    return lm.choose(spec, res.beta / res.kappa, res.kappa)


#: the paper's cases whose design is a layer for a target gap (inverse B)
_LAYER_DESIGNS = ("fig2b", "fig3b", "fig4b", "fig5b", "fig6a", "fig6b")


def _model_lines(choice, d, winkler_text):
    """The summary's lines for the layer model used (and d's layer_model record)."""
    if choice is None:
        d["layer_model"] = dict(model="winkler", reason=winkler_text, expected_error=None)
        return [f"  layer model: winkler ({winkler_text})"]
    rec = choice if isinstance(choice, dict) else choice.record()
    d["layer_model"] = {k: rec[k] for k in ("model", "reason", "expected_error", "cells", "holds", "extrapolated",
                                            "alternatives", "mesh_change") if k in rec}
    exp = rec.get("expected_error")
    exp = "not estimated" if exp is None else f"{100 * exp:.2g} % of the max gap"
    return [f"  layer model: {rec['model']}, expected error {exp}", f"    why: {rec['reason']}"]


def _cmd_predict(args) -> int:
    if args.device is not None:
        return _cmd_predict_device(args)
    if args.case is None:
        raise Refused("predict: give a device file (predict DEVICE.toml [--layer layer.csv] --out DIR) or --case "
                      "NAME (a paper case)")
    if args.layer is not None:
        raise Refused("--layer (a layer CSV) applies to a device file: predict DEVICE.toml --layer layer.csv")
    _case_args(args)
    from . import front, params
    _check_layer_options(args)
    if args.output is not None:
        check_output_path(args.output, "-o")
    res = cases.run(args.case, args.system)
    sysm = params.system(args.system)
    t0 = time.perf_counter()
    kw = dict(gamma=res.gamma, kappa=res.kappa, phi0=res.phi0, p0_bar=res.p0_bar, x=res.x)
    if args.nu is not None and args.nu != sysm.nu:
        kw["phi0"] = _phi0_for_nu(res.phi0, sysm, args.nu)
    model, physics = _front_layer(args, sysm)
    spec = front.layer_of(model, **physics)
    from . import layer_models as lm
    lm.check_width(spec.width, res.gamma)
    choice = lm.choose(spec, res.beta / res.kappa, res.kappa)
    settings = _settings_of(choice, spec)
    with _progress("predict", args, settings) as pr:
        r = front.solve(res.xi_at, res.b_over_H_at, **kw, layer=spec, beta=res.beta)
        if choice.model == "layer-3d":
            pr.done(_layer_3d_done(r.layer_model, time.perf_counter() - t0))
    wall = time.perf_counter() - t0
    d = dict(case=res.name, system=args.system, settings=_json_settings(settings),
             x=r.x, gap=r.gap, p=r.p, solve_time_s=wall, pressure_drop=r.pressure_drop,
             beta=res.beta, phi0=kw["phi0"], p0_bar=res.p0_bar, message=r.message)
    lines = [f"case {res.name} (system {args.system}), its paper design under the {choice.model} layer model",
             *_model_lines(r.layer_model, d, ""),
             f"  nu = {settings['nu']:g}" + (f", ends {settings['ends']}, W / L = {_width_text(settings)}"
                                             if "ends" in settings else ""),
             _extremes("midplane gap", r.x, r.gap),
             f"  gap at the inlet {r.gap[0]:.5g}, at x = 0 {np.interp(0.0, r.x, r.gap):.5g}, at the outlet {r.gap[-1]:.5g}",
             f"  pressure drop = {r.pressure_drop:.6g}",
             f"  solve time {1e3 * wall:.1f} ms ({r.message})"]
    _emit(args, d, "\n".join(lines))
    return 0


def _settings_of(choice, spec):
    """The layer's settings as the summary and the JSON show them."""
    from . import layer_models as lm
    if choice.model == "winkler":
        return dict(nu=spec.nu, note="the Winkler layer has no thickness, end or side effects")
    out = dict(nu=spec.nu, ends=spec.ends, width=spec.width, sides=spec.sides)
    if math.isfinite(spec.width):
        out["film"] = lm.MODELS[choice.model].film
        if choice.model == "layer-3d":
            out["layer_3d"] = list(choice.cells)
    return out


def _design_extended(args) -> int:
    from . import front, params
    res = cases.run(args.case, args.system)
    sysm = params.system(args.system)
    model, physics = _front_layer(args, sysm)
    spec = front.layer_of(model, **physics)
    start = sysm.dimensionless()
    phi0 = start.phi0 if spec.nu == sysm.nu else _phi0_for_nu(start.phi0, sysm, spec.nu)
    from . import layer_models as lm
    settings = _settings_of(lm.choose(spec, res.beta / res.kappa, res.kappa), spec)
    t0 = time.perf_counter()
    with _progress("design", args, settings):
        des = front.inverse_b(res.gap_target, res.b_over_H_at, gamma=start.gamma, kappa=start.kappa, phi0=phi0,
                              beta=start.beta, x=res.x, layer=spec)
    wall = time.perf_counter() - t0
    scale = float(np.abs(des.gap_target).max())
    d = dict(case=res.name, system=args.system, settings=_json_settings(settings),
             beta=des.beta,
             phi0=des.phi0, p0_bar=des.p0_bar, gamma=des.gamma, kappa=des.kappa,
             regularisation=list(des.regularisation), target_error=des.target_error,
             relative_error=des.target_error / scale, tol=des.tol, design_time_s=wall, x=des.x, xi=des.xi,
             b_over_H=des.b_over_H, gap=des.gap, gap_target=des.gap_target,
             paper_design=dict(beta=res.beta, p0_bar=res.p0_bar, xi=res.xi))
    lines = [f"case {res.name}: {res.title} (system {args.system}), layer designed with the "
             f"{des.layer_model['model']} layer model",
             *_model_lines(des.layer_model, d, ""),
             f"  nu = {settings['nu']:g}, ends {settings['ends']}, W / L = {_width_text(settings)}",
             f"  beta = {des.beta:.4g} (paper's Winkler design {res.beta:.4g}), phi0 = {des.phi0:.4g}, "
             f"p0_bar = {des.p0_bar:.4g}",
             *[f"    - {s}" for s in des.regularisation],
             _extremes("xi", des.x, des.xi),
             _extremes("gap", des.x, des.gap),
             f"  max |gap - target| = {des.target_error:.3g} ({100 * des.target_error / scale:.2f} % of the max "
             f"target; tol {100 * des.tol:g} %), {wall:.1f} s"]
    _emit(args, d, "\n".join(lines))
    return 0


def _cmd_solve(args) -> int:
    from . import _validate
    from .forward import solve
    if args.output is not None:
        check_output_path(args.output, "-o")
    _validate.kappa(args.kappa)
    memory.check(f"solve(method={args.method!r}) on {args.n} points", memory.estimate_solve(args.n, args.method))
    x = np.linspace(-1.0 / args.kappa, 1.0 / args.kappa, args.n)
    with Progress("solve", after=_PROGRESS_AFTER, every=_PROGRESS_EVERY):
        r = solve(args.xi, args.b, gamma=args.gamma, kappa=args.kappa, phi0=args.phi0, p0_bar=args.p0_bar, x=x,
                  method=args.method)
    d = dict(xi_formula=args.xi.text, b_over_H_formula=args.b.text, gamma=r.gamma, kappa=r.kappa, phi0=r.phi0,
             p0_bar=r.p0_bar, method=r.method, message=r.message,
             n_nodes=r.n_nodes, newton_iterations=r.newton_iterations, error_estimate=r.error_estimate,
             pressure_drop=r.pressure_drop, x=r.x, xi=r.xi, b_over_H=r.b_over_H, p=r.p, h=r.h, gap=r.gap,
             shear_bottom=r.shear_bottom)
    lines = [f"forward problem: xi = {args.xi.text}, b/H = {args.b.text}",
             f"  gamma = {r.gamma:.4g}, kappa = {r.kappa:.4g}, phi0 = {r.phi0:.4g}, p0_bar = {r.p0_bar:.4g}",
             f"  solver: {r.method}, {r.message}",
             f"  pressure drop = {r.pressure_drop:.6g}",
             _extremes("gap", r.x, r.gap),
             _extremes("p", r.x, r.p),
             _extremes("bottom shear", r.x, r.shear_bottom)]
    _emit(args, d, "\n".join(lines))
    return 0


def _cmd_figures(args) -> int:
    check_output_path(args.out, "--out", kind="dir")  # the path first: its error is the user's to fix either way
    try:
        from . import plots
    except ImportError as exc:
        # a valid request this installation cannot run: exit 1 (cmdline)
        raise Failed(f"the figures need matplotlib ({exc}); install it with: pip install matplotlib") from None
    t0 = time.perf_counter()
    names = plots.FIGURES if not args.only else tuple(args.only)
    try:
        plots.make_all(args.out, args.system, names=names,
                       log=lambda p, s: print(f"{p}  ({s:.2f} s)", flush=True))
    except OSError as exc:
        target = exc.filename if exc.filename and not os.path.basename(str(exc.filename)).startswith(".ehd-tmp") \
            else args.out
        raise Failed(f"cannot write the figures into {args.out}: {os_reason(exc, target)}") from None
    print(f"total {time.perf_counter() - t0:.2f} s for {len(names)} figure(s)")
    return 0


def _cmd_bench(args, extra) -> int:
    name = f"{__package__}.bench"
    if name not in sys.modules and importlib.util.find_spec(name) is None:
        raise Failed("the benchmark module ehd_reduced.bench is not installed")
    bench = importlib.import_module(name)
    rc = bench.main(list(extra))
    return 0 if rc is None else int(rc)




# ------------------------------------------------------------ parser
#: the --layer-model choices: auto (the default), the models of ehd_reduced.layer_models, and
#: extended (the spelling of earlier releases, with --film and --layer-3d)
LAYER_MODEL_CHOICES = ("auto", "winkler", "plane-strain", "product", "product-span", "layer-3d", "extended")


def _case_options(p, models=LAYER_MODEL_CHOICES):
    """DEVICE or --case, --system, --json, -o and the layer options: what design and predict share."""
    p.add_argument("device", nargs="?", default=None, metavar="DEVICE.toml",
                   help="a device file in physical units (examples/*.toml; ehd_reduced.device): the command for your "
                        "own channel; writes design.json, layer.csv and design.png into --out")
    p.add_argument("--out", type=_path_arg, default=None, help="with a device file: the output directory")
    p.add_argument("--accept", nargs="+", default=[], metavar="CHECK",
                   help="with a device file: checks whose errors are accepted (recorded in design.json): "
                        "reynolds, slenderness, width, target_slope, layer_bounds, strain, aspect, ...")
    p.add_argument("--no-robustness", action="store_true",
                   help="with a device file: skip the robustness (the height when E, nu, the flow rate and the layer "
                        "are off by E +-20 %%, nu +-0.005, Q +-10 %%, thickness +-20 um, and at 0.5-1.5 x the flow rate)")
    p.add_argument("--case", default=None, choices=cases.NAMES, metavar="NAME",
                   help=f"a paper case instead of a device file, one of: {', '.join(cases.NAMES)}")
    p.add_argument("--system", choices=SYSTEMS, default="table1", help="dimensional system (default table1)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a summary")
    p.add_argument("-o", "--output", type=_path_arg, default=None, help="also write the JSON object to this file")
    _layer_options(p, models)


def _layer_options(p, models):
    p.add_argument("--layer-model", choices=models, default="auto",
                   help="the layer model: auto (default: the cheapest model the layer map expects within 1 %% of "
                        "the max gap for this layer, printed with its expected error and why: "
                        "ehd_reduced.layer_models), winkler (the paper's), plane-strain, product, product-span, "
                        "layer-3d, or extended (with --film and --layer-3d, as in earlier releases)")
    # the layer options default to None, so that one given where it does not apply is refused (_check_layer_options)
    p.add_argument("--width", type=_width_arg, default=None,
                   help="extended layer: W / L, the channel's half-width over L, > 0 or inf (default inf: the 2D slit)")
    p.add_argument("--sides", choices=names.SIDES, default=None,
                   help="extended layer at finite width: the layer's side faces (default free)")
    p.add_argument("--ends", choices=names.ENDS, default=None,
                   help="extended layer: its end faces (default rollers, as in the scenes)")
    p.add_argument("--layer-3d", action="store_true", default=None,
                   help="extended layer at finite width: the layer as one 3D elastic body (Q2, 40 x 2 x 14 cells) "
                        "with the span film, instead of the product of its plane responses (a thick layer with free "
                        f"sides; {_LAYER_3D_TIME} on an idle machine, progress on stderr)")
    p.add_argument("--film", choices=("averaged", "span"), default=None,
                   help="extended layer at finite width: averaged (default; p uniform across the span) or span (the "
                        "film's Reynolds equation over (x, z): wide channels with bulging free sides; "
                        f"{_SPAN_FILM_TIME} on an idle machine; not with --sides rollers, where the film is uniform "
                        "across)")
    p.add_argument("--nu", type=_nu_arg, default=None, help="Poisson's ratio of the layer, in [0, 0.5) "
                   "(default: the system's; design: extended layer only)")


def _nu_arg(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number in [0, 0.5); got {text!r}") from None
    if not 0.0 <= v < 0.5:
        raise argparse.ArgumentTypeError(f"must lie in [0, 0.5); got {text!r}")
    return v


def build_parser() -> argparse.ArgumentParser:
    """The parser (a cmdline.ArgumentParser: a bad argument is one line and exit 2; its sub-parsers too)."""
    p = cmdline.ArgumentParser(prog="python -m ehd_reduced",
                                description="Reduced EHD model of a compliant microchannel with a profiled "
                                            "soft layer (Karan et al., PRE 104, 015108, 2021).")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    d = sub.add_parser("design", help="build and solve one of the paper's cases (figures 2-6)",
                       description="Build and solve one of the paper's cases.")
    _case_options(d)
    d.add_argument("--n", type=_int_at_least(5), default=None,
                   help="points of the output grid on [-5, 5] (default 1001)")
    d.set_defaults(handler=_cmd_design)

    pr = sub.add_parser("predict", help="midplane gap of a case's paper design under a layer model",
                        description="The midplane gap of a paper case's design (the Winkler inverse-B layer) "
                                    "under the chosen layer model.")
    _case_options(pr)
    pr.add_argument("--layer", type=_path_arg, default=None, metavar="layer.csv",
                    help="with a device file: the layer (x_mm,thickness_mm from the inlet: a design's layer.csv, or "
                         "a layer as fabricated and measured); default the device's [layer] thickness")
    pr.add_argument("--outlet-pressure", default=None, metavar="P",
                    help="with a device file: the outlet pressure with its unit (e.g. '102.7 kPa', a design.json's "
                         "outlet_pressure_Pa), in place of the file's [outlet] pressure")
    pr.set_defaults(handler=_cmd_predict)

    s = sub.add_parser("solve", help="forward problem for formulas xi(x) and b/H(x)",
                       description="Solve the forward problem for a layer profile and slip given as formulas "
                                   "in x (numbers, x, + - * / **, pi, e, " + " ".join(FUNCTIONS) + ").")
    s.add_argument("--xi", type=_formula_arg, default=Formula("1"),
                   help="layer thickness over its maximum, a formula in x (default 1)")
    s.add_argument("--b", type=_formula_arg, default=Formula("0"),
                   help="slip length over H, a formula in x (default 0)")
    s.add_argument("--phi0", type=_positive_float, required=True, help="deflection scale phi0 (> 0)")
    s.add_argument("--p0-bar", dest="p0_bar", type=_finite_float, required=True,
                   help="dimensionless outlet pressure")
    s.add_argument("--gamma", type=_positive_float, default=2e-4, help="H / L (default 2e-4)")
    s.add_argument("--kappa", type=_positive_float, default=cases.KAPPA, help="x_c / L (default 0.2)")
    s.add_argument("--n", type=_int_at_least(5), default=1001, help="points of the output grid (default 1001)")
    s.add_argument("--method", choices=METHODS, default="auto", help="solver (default auto)")
    s.add_argument("--json", action="store_true", help="print one JSON object instead of a summary")
    s.add_argument("-o", "--output", type=_path_arg, default=None, help="also write the JSON object to this file")
    s.set_defaults(handler=_cmd_solve)

    f = sub.add_parser("figures", help="write the paper's figures 2-9 as PNGs (needs matplotlib)",
                       description="Write fig2a.png ... fig6b.png, fig7.png, fig8.png, fig9.png.")
    f.add_argument("--out", type=_path_arg, required=True, help="output directory (created if missing)")
    f.add_argument("--system", choices=SYSTEMS, default="table1", help="dimensional system (default table1)")
    f.add_argument("--only", nargs="+", metavar="NAME", default=None,
                   choices=(*cases.NAMES, "fig7", "fig8", "fig9"), help="write only these figures")
    f.set_defaults(handler=_cmd_figures)

    b = sub.add_parser("bench", add_help=False, help="run ehd_reduced.bench (arguments passed through)",
                       description="Run ehd_reduced.bench.main with the remaining arguments.")
    b.set_defaults(handler=None)
    return p


def _subparser(parser, name):
    """The sub-parser of a command (its error() names the command's --help)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction) and name in action.choices:
            return action.choices[name]
    return parser


def main(argv=None) -> int:
    """Run the command line; returns the exit code (:mod:`ehd_reduced.cmdline`): 0 success,
    2 refused before anything ran (one line ``error: ...``, argparse's errors too), 1 it ran and
    failed (one line), 130 on Ctrl-C; ``--help`` returns 0 after printing the help."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    try:
        args, extra = parser.parse_known_args(argv)
        if args.command != "bench" and extra:
            _subparser(parser, args.command).error(f"unrecognized arguments: {' '.join(extra)}")
    except SystemExit as exc:  # argparse: --help (0) or a bad argument (2, its one line printed)
        return exc.code if isinstance(exc.code, int) else cmdline.EXIT_REFUSED
    return cmdline.run(_dispatch, args, extra)


def _dispatch(args, extra) -> int:
    try:
        if args.command == "bench":
            return _cmd_bench(args, extra)
        return args.handler(args)
    except MemoryError as exc:
        if isinstance(exc, MemoryLimitError):  # refused before anything was allocated: exit 2
            raise
        raise Failed(f"out of memory ({exc or 'MemoryError'}); the estimate was below the limit of "
                     f"{memory.fmt_bytes(memory.limit())}: lower the limit ({memory.ENV}) or the grid size") from None


_error = cmdline.error  # one line on stderr, ``error: ...`` (ehd_reduced.bench uses it)
