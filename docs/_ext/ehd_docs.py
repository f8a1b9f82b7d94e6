"""Sphinx extension of this project's documentation: the tables and command-line reference
that are generated at build time from the project's own records, never typed by hand.

Directives (in a MyST Markdown page, as ```` ```{ehd-table} NAME ```` fences):

``ehd-table NAME``
    A Markdown table generated from a record and parsed in place:

    * ``device-schema``: every key of a device file, from ``ehd_reduced.device.SCHEMA``
      (its ``schema_markdown()``);
    * ``layer-models``: "which model, where, expected error", from
      ``ehd_reduced/data/layer_map.json`` (``ehd_reduced.layer_models.markdown_table()``);
    * ``layer-map``: the layer map's points and each model's error, from ``docs/layer-map.csv``;
    * ``validation-summary``: the reduced models against the 3D references per scene, from
      ``validation/summary.json``;
    * ``design-summary``: the designs against the 3D reference, from
      ``validation/design/*/design.json``;
    * ``memory``: the reduced solvers' memory estimates (computed by ``ehd_reduced.memory`` at
      build time) against their measured peaks, from ``docs/records/memory.json``;
    * ``reduced-bench``, ``layer-model-cost``: the reduced solvers' work-precision benchmark
      and the layer models' solve times, from ``docs/records/reduced-bench.json``;
    * ``bench3d-ns``, ``bench3d-film``: the 3D reference's cost per level and layer solver, from
      ``docs/records/bench3d-ns.json`` and ``docs/records/bench3d-film.json``.

    Each measured table ends with its record's provenance (command, date, machine, load); the
    records are made by ``python3 docs/records/record.py NAME``.

``<!-- ehd-modules: PACKAGE [first: NAME ...] -->`` (a line of its own)
    Replaced, before the page is parsed, by a section and an ``automodule`` (members) for every
    module of PACKAGE whose name does not start with ``_``, found at build time (the names after
    ``first:`` in that order, then the rest alphabetically): a new module gets its reference page
    without anyone listing it.

``ehd-cli MODULE``
    The ``--help`` of the command line whose parser MODULE builds (its ``build_parser()``, else
    the parser its ``main()`` builds, caught before it parses), and of each of its
    sub-commands, as literal blocks. dolfinx, petsc4py, mpi4py, ufl, basix, gmsh and pyvista are
    mocked while the module is imported (``autodoc_mock_imports``), so the 3D tools' pages build
    on a host without FEniCSx.
"""
from __future__ import annotations

import argparse
import contextlib
import csv
import importlib
import importlib.util
import inspect
import io
import json
import math
import os
import pkgutil
import re
from pathlib import Path

from docutils import nodes
from docutils.parsers.rst import directives
from docutils.statemachine import StringList
from sphinx.util.docutils import SphinxDirective

ROOT = Path(__file__).resolve().parents[2]


# ------------------------------------------------------------------------------ tables
def _pct(v, digits=2):
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{100 * v:.{digits}g} %"


def table_device_schema():
    from ehd_reduced import device
    return device.schema_markdown()


def table_layer_models():
    from ehd_reduced import layer_models
    return layer_models.markdown_table()


def table_layer_map():
    rows = list(csv.DictReader((ROOT / "docs" / "layer-map.csv").open(newline="")))
    out = ["| point | dimension | level | nu | W/L | sides | Delta/x_c | Pi | Delta/W | Winkler | extended "
           "| extended, span film | extended, 3D layer |", "|---|---:|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|"]

    def num(s, fmt="{:.3g}"):
        return "–" if s in ("", None) else fmt.format(float(s))

    def err(s):
        return "–" if s in ("", None) else _pct(float(s))

    for r in rows:
        out.append(f"| {r['point']} | {r['dimension']} | {r['level']} | {num(r['nu'])} | {num(r['width'])} | "
                   f"{r['sides'] or '–'} | {num(r['beta_over_kappa'])} | {num(r['Pi'])} | {num(r['delta_over_W'])} | "
                   f"{err(r['error_winkler'])} | {err(r['error_extended'])} | {err(r['error_extended_span'])} | "
                   f"{err(r['error_extended_3d'])} |")
    out += ["", f"({len(rows)} points, read from `docs/layer-map.csv` when these pages were built; errors: "
                "max |gap - gap_3D| / max gap_3D on the midplane.)"]
    return "\n".join(out) + "\n"


def table_validation_summary():
    data = json.loads((ROOT / "validation" / "summary.json").read_text())
    out = ["| scene | observed order | GCI max | Winkler | extended, averaged film | extended, span film "
           "| extended, 3D layer | fine level's peak (MB) |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in data["results"]:
        ref = max(r["gap_ext"])

        def rel(key):
            v = r.get(key)
            return None if v is None else v / ref
        levels = r.get("levels", {})
        finest = list(levels.values())[-1] if levels else {}
        peak = finest.get("peak_mb")
        out.append(f"| {r['scene']} | {r['p']:.2f} | {_pct(r['gci_max'], 3)} | {_pct(rel('diff_max'))} | "
                   f"{_pct(rel('diff_max_extended'))} | {_pct(rel('diff_max_span'))} | {_pct(rel('diff_max_3d'))} | "
                   f"{'–' if peak is None else f'{peak:.0f}'} |")
    out += ["", "(Read from `validation/summary.json` when these pages were built; model errors: max |gap - "
                "gap_ext| / max gap_ext on the midplane, gap_ext the Richardson extrapolation of the three levels.)"]
    return "\n".join(out) + "\n"


def table_design_summary():
    out = ["| scene | converged | iterations | final error (confirmation level) | tolerance | levels: loop, confirmation |",
           "|---|---|---:|---:|---:|---|"]
    for f in sorted((ROOT / "validation" / "design").glob("*/design.json")):
        d = json.loads(f.read_text())
        tol = d.get("tolerance")
        out.append(f"| {f.parent.name} | {'yes' if d.get('converged') else 'no'} | {d.get('iterations', '–')} | "
                   f"{_pct(d.get('final_error'))} | {'–' if tol is None else _pct(tol)} | "
                   f"{d.get('loop_level', '–')}, {d.get('confirm_level', '–')} |")
    out += ["", "(Read from `validation/design/*/design.json` when these pages were built.)"]
    return "\n".join(out) + "\n"


def table_device_matrix():
    import csv
    path = ROOT / "validation" / "device-matrix.csv"
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    out = ["| device (change from the base) | outcome | model | expected error | design (s) | target error "
           "| round trip | layer (mm) |", "|---|---|---|---:|---:|---:|---:|---|"]
    for r in rows:
        if r["outcome"] != "designed":
            msg = r["message"].split(": ", 1)[-1].replace("|", "\\|")
            out.append(f"| {r['device']} | refused ({r['outcome']}): {msg[:140]} | | | | | | |")
            continue
        exp = r["expected_error"]
        out.append(f"| {r['device']} | designed{' (' + r['warnings'] + ')' if r['warnings'] else ''} | {r['model']} | "
                   f"{_pct(float(exp)) if exp else '–'} | {float(r['design_s']):.2f} | "
                   f"{_pct(float(r['target_error']), 2)} | {_pct(float(r['round_trip']), 2)} | "
                   f"{float(r['min_thickness_mm']):.3g}-{float(r['max_thickness_mm']):.3g} |")
    out += ["", "(Read from `validation/device-matrix.csv` when these pages were built; made by "
                "`python3 -m ehd_reduced.device_matrix --csv validation/device-matrix.csv`, medians of 3 designs; "
                "target error: max |height - target| / max target of the design; round trip: the same of "
                "`predict` on the design's layer.csv.)"]
    return "\n".join(out) + "\n"


# ------------------------------------------------------------------ measurement records (docs/records)
def _record(name):
    return json.loads((ROOT / "docs" / "records" / f"{name}.json").read_text())


def _provenance(name, rec) -> str:
    """Where a table's numbers come from: the record, its command, date, machine and load."""
    m = rec.get("machine") or {}
    where = ", ".join(filter(None, [m.get("cpu"), f"{m['cores']} cores" if m.get("cores") else None,
                                    f"{m['memory_gb']:.0f} GB" if m.get("memory_gb") else None]))
    load = rec.get("load_before")
    load_text = "" if not load else f", load average {load[0]:.1f} when it started"
    took = rec.get("seconds")
    took_text = "" if took is None else f" in {took:.0f} s"
    remake = f"python3 docs/records/record.py {name}"
    again = "" if rec["command"] == remake else f"; `{remake}` makes it again"
    return (f"(Read from `docs/records/{name}.json` when these pages were built: made by `{rec['command']}` "
            f"on {rec['date'][:10]}{took_text}, on {where or 'an unnamed machine'}{load_text}{again}.)")


def _memory_estimate(row):
    from ehd_reduced import memory
    if row.get("problem"):
        return memory.estimate_inverse(row["problem"], row["n"])
    return memory.estimate_solve(row["n"], row.get("solver") or row["method"])


def _memory_ratios(rec, min_points=10**6):
    return [_memory_estimate(r) / max(r["measured"], 1.0) for r in rec["result"] if r["n"] >= min_points]


def table_memory():
    from ehd_reduced import memory
    rec = _record("memory")
    out = ["| problem | points | estimate (MB) | measured (MB) | estimate / measured |", "|---|---:|---:|---:|---:|"]
    for r in rec["result"]:
        what = {"A": "`inverse_a`", "B": "`inverse_b`", "C": "`inverse_c`"}.get(r.get("problem"),
                                                                                f"`solve`, {r.get('solver') or r['method']}")
        est = _memory_estimate(r)
        out.append(f"| {what} | {r['n']:.0e} | {est / 1e6:.0f} | {r['measured'] / 1e6:.0f} | "
                   f"{est / max(r['measured'], 1.0):.2f} |".replace("e+0", "e"))
    ratios = _memory_ratios(rec)
    out += ["", f"The estimates are computed by `ehd_reduced.memory` (`estimate_solve`, `estimate_inverse`) when "
                f"these pages are built; the measured peaks (`ehd_reduced.memory.measure`) are a record. From 1e6 "
                f"points on the estimate is {min(ratios):.2f} to {max(ratios):.2f} times the measured peak; below, "
                f"a fixed allowance of {memory.FIXED / 2**20:.0f} MiB "
                f"dominates it.", "", _provenance("memory", rec)]
    return "\n".join(out) + "\n"


def table_reduced_bench():
    rec = _record("reduced-bench")
    rows = rec["result"]["rows"]
    out = ["| problem | method | setting | nodes | max rel. error | time (ms) |", "|---|---|---|---:|---:|---:|"]
    for r in rows:
        out.append(f"| {r['problem']} | {r['method']} | {r['setting']} | {r['nodes']} | {r['error']:.2e} | "
                   f"{r['time_s'] * 1e3:.2f} |")
    out += ["", "| summary | value |", "|---|---|"]
    acc, speed = [], []
    for pname in dict.fromkeys(r["problem"] for r in rows):
        fd = next(r for r in rows if r["problem"] == pname and r["setting"] == "n=1001")
        au = next(r for r in rows if r["problem"] == pname and r["setting"] == "rtol=1e-08")
        acc.append(fd["error"] / max(au["error"], 1e-300))
        speed.append(au["time_s"] / fd["time_s"])
        out.append(f"| {pname}: auto (rtol 1e-8) vs fd-newton n=1001 | error {au['error']:.1e} vs {fd['error']:.1e} "
                   f"({acc[-1]:.0e}x smaller), time {au['time_s'] * 1e3:.2f} vs {fd['time_s'] * 1e3:.2f} ms |")
    out.append(f"| 100-point pressure-drop curve (fig4b, profiled; the case design cached) | "
               f"{rec['result']['pressure_drop_curve_s']:.3f} s |")
    finest = max(r["nodes"] for r in rows if r["method"] == "fd-newton")
    fine_err = [r["error"] for r in rows if r["method"] == "fd-newton" and r["nodes"] == finest]
    out += ["", f"On this record `auto` at rtol 1e-8 is {min(acc):.0e} to {max(acc):.0e} times more accurate than the "
                f"paper's scheme at n = 1001, in {min(speed):.2f} to {max(speed):.2f} of its time; the paper's scheme "
                f"reaches {min(fine_err):.0e} to {max(fine_err):.0e} at n = {finest}.".replace("e-0", "e-").replace("e+0", "e+"),
            "", _provenance("reduced-bench", rec)]
    return "\n".join(out) + "\n"


def table_layer_model_cost():
    from ehd_reduced import bench
    rec = _record("reduced-bench")
    rows = [dict(r, width=math.inf if r["width"] == "inf" else r["width"]) for r in rec["result"]["layer_models"]]
    return bench.format_layer_table(rows) + "\n\n" + _provenance("reduced-bench", rec) + "\n"


def _table_bench3d(name):
    from ehd3d import bench
    rec = _record(name)
    lines = bench.table(rec["result"], "")
    text = "\n".join(lines.splitlines()[2:])  # without its "scene ..." line: the page names the scene
    levels = list(dict.fromkeys(r["level"] for r in rec["result"]))
    return (text + f"\n\n(Levels {', '.join(levels)}: \"gap vs finest\" is against the {levels[-1]} level's "
            f"direct run.)\n\n" + _provenance(name, rec) + "\n")


TABLES = {
    "memory": table_memory,
    "reduced-bench": table_reduced_bench,
    "layer-model-cost": table_layer_model_cost,
    "bench3d-ns": lambda: _table_bench3d("bench3d-ns"),
    "bench3d-film": lambda: _table_bench3d("bench3d-film"),
    "device-schema": table_device_schema,
    "layer-models": table_layer_models,
    "layer-map": table_layer_map,
    "validation-summary": table_validation_summary,
    "design-summary": table_design_summary,
    "device-matrix": table_device_matrix,
}


class _MarkdownDirective(SphinxDirective):
    def parse_markdown(self, text: str):
        node = nodes.container(classes=["ehd-generated"])
        self.state.nested_parse(StringList(text.splitlines(), source=self.get_source_info()[0]),
                                self.content_offset, node)
        return [node]


class TableDirective(_MarkdownDirective):
    required_arguments = 1
    has_content = False

    def run(self):
        name = self.arguments[0]
        if name not in TABLES:
            raise self.error(f"ehd-table: unknown table {name!r}; known: {', '.join(TABLES)}")
        for dep in {"layer-map": ["docs/layer-map.csv"], "validation-summary": ["validation/summary.json"],
                    "layer-models": ["ehd_reduced/data/layer_map.json"],
                    "device-schema": ["ehd_reduced/device.py"],
                    "memory": ["docs/records/memory.json", "ehd_reduced/memory.py"],
                    "reduced-bench": ["docs/records/reduced-bench.json"],
                    "layer-model-cost": ["docs/records/reduced-bench.json"],
                    "bench3d-ns": ["docs/records/bench3d-ns.json"],
                    "bench3d-film": ["docs/records/bench3d-film.json"]}.get(name, []):
            self.env.note_dependency(str(ROOT / dep))
        return self.parse_markdown(TABLES[name]())


# ------------------------------------------------------------------------------ command lines
class _Caught(BaseException):
    def __init__(self, parser):
        self.parser = parser


@contextlib.contextmanager
def _mocked(app):
    from sphinx.ext.autodoc.mock import mock
    with mock(list(app.config.autodoc_mock_imports)):
        yield


def parser_of(module_name: str) -> argparse.ArgumentParser:
    """The argparse parser of a command-line module: its build_parser(), else the one its main()
    builds (caught at its first parse)."""
    mod = importlib.import_module(module_name)
    if hasattr(mod, "build_parser"):
        return mod.build_parser()
    main = getattr(mod, "_main", None) or mod.main  # _main: the parser inside geo.parallel's MPI guard
    orig = argparse.ArgumentParser.parse_known_args

    def catch(self, *args, **kwargs):
        raise _Caught(self)
    argparse.ArgumentParser.parse_known_args = catch
    try:
        main([])
    except _Caught as c:
        return c.parser
    finally:
        argparse.ArgumentParser.parse_known_args = orig
    raise RuntimeError(f"{module_name}.main() built no argparse parser")


def _subcommands(parser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            yield from action.choices.items()


def _help(parser) -> str:
    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "100"
    try:
        return parser.format_help()
    finally:
        if old is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = old


class CliDirective(SphinxDirective):
    required_arguments = 1
    has_content = False
    option_spec = {"no-subcommands": directives.flag}

    def run(self):
        name = self.arguments[0]
        try:
            with _mocked(self.env.app):
                parser = parser_of(name)
        except Exception as exc:  # noqa: BLE001 - reported as the directive's error
            raise self.error(f"ehd-cli: could not build the parser of {name}: {exc!r}")
        out = [nodes.literal_block(text=_help(parser), language="text")]
        if "no-subcommands" not in self.options:
            for sub, p in _subcommands(parser):
                if not p.add_help:  # a pass-through: the module's own parser is documented on its own
                    continue
                out.append(nodes.rubric(text=p.prog))
                out.append(nodes.literal_block(text=_help(p), language="text"))
        return out


# ------------------------------------------------------------------------------ docstrings
_INLINE_LITERAL = re.compile(r"(``.+?``)")


def _escape_bars(text: str) -> str:
    parts = _INLINE_LITERAL.split(text)
    return "".join(p if i % 2 else p.replace("|", "\\|") for i, p in enumerate(parts))


def plain_bars(app, what, name, obj, options, lines):
    """The project's docstrings write |x| for an absolute value or a norm and never use
    reStructuredText's |substitution|: escape each bar outside literals, so that |gap - target|
    reads as written instead of an undefined substitution."""
    literal_indent = None
    for i, line in enumerate(lines):
        stripped = line.lstrip()
        indent = len(line) - len(stripped)
        if literal_indent is not None:
            if not stripped or indent > literal_indent:
                continue
            literal_indent = None
        if stripped.startswith(">>>"):
            continue
        lines[i] = _escape_bars(line)
        if stripped.endswith("::"):
            literal_indent = indent


_ATTR_SAVED: dict[int, list] = {}


def _save_attribute_doc(app, what, name, obj, options, lines):
    if what in ("data", "attribute", "property"):
        _ATTR_SAVED[id(lines)] = list(lines)


def _restore_attribute_doc(app, what, name, obj, options, lines):
    """The project's ``#:`` comments and docstrings of module data, attributes and properties are prose ("the layer's end
    faces x = -L, L: on rollers ..."); napoleon would read the text before the first colon as a
    type (``x = -L, L``) and cross-reference it. Keep them as written."""
    saved = _ATTR_SAVED.pop(id(lines), None)
    if saved is not None:
        lines[:] = saved


def plain_docstrings(app, what, name, obj, options, lines):
    """The docstrings named in ``ehd_plain_docstrings`` (conf.py: plain text whose indented
    formulas and lists are not valid reStructuredText) are shown as written, preformatted."""
    canonical = f"{getattr(obj, '__module__', '')}.{getattr(obj, '__qualname__', '')}"
    plain = app.config.ehd_plain_docstrings
    if name in plain or canonical in plain or (what == "module" and getattr(obj, "__name__", "") in plain):
        doc = inspect.getdoc(obj) or ""
        lines[:] = ["::", ""] + ["    " + line if line else "" for line in doc.splitlines()] + [""]


# ------------------------------------------------------------------------------ module lists
_MODULES = re.compile(r"^<!-- ehd-modules: (?P<pkg>[\w.]+)(?: first: (?P<first>[\w ]+))? -->$", re.M)


def module_names(pkg: str, first=()):
    """The public modules of a package (by file, nothing imported), ``first`` in that order."""
    spec = importlib.util.find_spec(pkg)
    names = sorted(m.name for m in pkgutil.iter_modules(spec.submodule_search_locations)
                   if not m.name.startswith("_"))
    missing = [n for n in first if n not in names]
    if missing:
        raise ValueError(f"ehd-modules: {pkg} has no module {', '.join(missing)}")
    return [*first, *(n for n in names if n not in first)]


def _expand_modules(match) -> str:
    pkg = match["pkg"]
    out = []
    for name in module_names(pkg, tuple((match["first"] or "").split())):
        out += [f"## `{pkg}.{name}`", "", "```{eval-rst}", f".. automodule:: {pkg}.{name}", "   :members:",
                "```", ""]
    return "\n".join(out)


def source_read(app, docname, source):
    if "<!-- ehd-modules:" in source[0]:
        source[0] = _MODULES.sub(_expand_modules, source[0])


PACKAGES = ("ehd_reduced", "geo", "ehd3d")


def skip_reexported(app, what, name, obj, skip, options):
    """A name that a package re-exports (its ``__all__``) is documented once, on the package's
    page, not again on its module's."""
    if skip or what != "module":
        return None
    current = getattr(app.env, "temp_data", {}).get("autodoc:module") or ""
    pkg = current.split(".")[0]
    if pkg not in PACKAGES or current == pkg:
        return None
    package = importlib.import_module(pkg)
    if name in getattr(package, "__all__", ()) and getattr(package, name, None) is obj:
        return True
    return None


def setup(app):
    app.connect("source-read", source_read)
    app.connect("autodoc-skip-member", skip_reexported)
    app.add_config_value("ehd_plain_docstrings", (), "env")
    app.connect("autodoc-process-docstring", _save_attribute_doc, priority=400)
    app.connect("autodoc-process-docstring", _restore_attribute_doc, priority=550)
    app.connect("autodoc-process-docstring", plain_bars, priority=560)
    app.connect("autodoc-process-docstring", plain_docstrings, priority=600)
    app.add_directive("ehd-table", TableDirective)
    app.add_directive("ehd-cli", CliDirective)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
