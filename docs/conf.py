"""Sphinx configuration of the ehd-shape documentation (``make docs``: HTML into build/docs,
warnings as errors). The pages are MyST Markdown; the tables and the command-line reference are
generated at build time by ``_ext/ehd_docs.py`` from the project's records."""
from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))              # the checkout's packages, not an installed copy
# the tutorials' kernels too (they are separate processes)
os.environ["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.pop("MPLBACKEND", None)        # the kernels' own inline backend shows the figures
sys.path.insert(0, str(Path(__file__).parent / "_ext"))

project = "ehd-shape"
author = "the ehd-shape developers"
copyright = "the ehd-shape developers, MIT licence"
release = version = "0.1.0"

extensions = [
    "myst_nb",                             # MyST Markdown pages, and the executed tutorials
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "ehd_docs",
]

source_suffix = {".md": "myst-nb", ".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = ["_build", "**/__pycache__", "*.csv"]

# MyST: ```{directive} fences, $...$ maths, heading anchors for [text](page.md#anchor) links
myst_enable_extensions = ["colon_fence", "dollarmath", "deflist"]
myst_heading_anchors = 3

# The tutorials (docs/tutorials/*.md with a file_format: mystnb header) are executed at every
# build, in a fresh kernel each; an error in a cell fails the build
nb_execution_mode = "force"
nb_execution_timeout = 120
nb_execution_raise_on_error = True
nb_execution_show_tb = True
nb_merge_streams = True

# autodoc: numpydoc docstrings through napoleon; the FEniCSx stack is mocked so that the 3D
# tools' modules import on a host without it (their signatures and docstrings are what is shown)
autodoc_mock_imports = ["dolfinx", "petsc4py", "mpi4py", "ufl", "basix", "gmsh", "pyvista", "adios4dolfinx"]
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_preserve_defaults = True
napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_rtype = False
# the docstrings write "name : what it is" (prose, not a type): no cross-references made of its words
napoleon_use_param = False

html_theme = "furo"
html_title = "ehd-shape"
html_static_path = []

# Docstrings that are plain text, not valid reStructuredText (indented formulas and lists without
# a blank line or "::"): shown preformatted, as written, instead of failing the build. Each is a
# docstring to fix in its module; remove it here once it is.
ehd_plain_docstrings = (
    "ehd_reduced.extended.solve_extended",          # unexpected indentation
)
