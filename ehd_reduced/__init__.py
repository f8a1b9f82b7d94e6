"""ehd_reduced: the reduced elastohydrodynamic model of a slit microchannel with
a profiled soft layer (Karan, Chakraborty, Chakraborty, Wereley & Christov,
Phys. Rev. E 104, 015108, 2021), as a library.

Forward problem: :func:`solve`. Inverse problems: :func:`inverse_a` (slip for
a target gap), :func:`inverse_b` (layer profile for a target gap),
:func:`inverse_c` (slip for a target bottom shear). Flow and solid fields:
:mod:`ehd_reduced.fields`. The paper's cases: :mod:`ehd_reduced.cases`.
Dimensional systems and groups: :mod:`ehd_reduced.params`.

The layer beyond Winkler (its thickness, compressibility, end conditions and, at
finite width, its cross-section): give its physics, ``solve(..., nu=0.49, beta=0.02,
width=1.0, sides="free")`` or ``layer=Layer(...)``, and the model the layer map expects
to hold is chosen and recorded in the result's ``layer_model`` (model, reason,
expected_error): :mod:`ehd_reduced.front`, the rule in :mod:`ehd_reduced.layer_models`,
the models in :mod:`ehd_reduced.extended` (mechanics in :mod:`ehd_reduced.layer` and
:mod:`ehd_reduced.layer3d`). Without the physics the model is the paper's Winkler layer.

Every solve and inverse problem estimates its memory before allocating and
refuses above a limit: :mod:`ehd_reduced.memory` (``max_memory=``, the
environment variable ``EHD_REDUCED_MAX_MEMORY``).

Needs only numpy and scipy (matplotlib for :mod:`ehd_reduced.plots`).

Threads: the extended models' banded LAPACK solves are small; OpenBLAS's threads only wait for
each other on them, and on a busy 2-core machine they made an extended design 200 times slower
(119.5 s against 0.6 s single-threaded, the same result). Imported before numpy, this package
sets ``OPENBLAS_NUM_THREADS=1`` unless the environment sets it (set it yourself, before importing
numpy, in a program that imports numpy first).
"""
import os as _os
import sys as _sys

if "numpy" not in _sys.modules:
    _os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from . import memory  # noqa: E402
from .errors import ChannelClosedError, ConvergenceError, InfeasibleTargetError, MemoryLimitError  # noqa: E402
from .forward import METHODS, ForwardResult  # noqa: E402
from .inverse import DesignResult, SlipDesign, inverse_c  # noqa: E402
from .front import Layer, inverse_a, inverse_b, solve  # noqa: E402
from .params import TABLE1, TABLE2, Dimensionless, System, lame, system  # noqa: E402
from .extended import LAYER_MODELS, ExtendedResult  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "solve", "ForwardResult", "METHODS", "Layer",
    "inverse_a", "inverse_b", "inverse_c", "DesignResult", "SlipDesign",
    "System", "Dimensionless", "TABLE1", "TABLE2", "system", "lame",
    "LAYER_MODELS", "ExtendedResult",
    "ChannelClosedError", "ConvergenceError", "InfeasibleTargetError", "MemoryLimitError", "memory",
    "__version__",
]
