"""ehd_reduced: the reduced elastohydrodynamic model of a slit microchannel with
a profiled soft layer (Karan, Chakraborty, Chakraborty, Wereley & Christov,
Phys. Rev. E 104, 015108, 2021), as a library.

Forward problem: :func:`solve`. Inverse problems: :func:`inverse_a` (slip for
a target gap), :func:`inverse_b` (layer profile for a target gap),
:func:`inverse_c` (slip for a target bottom shear). Flow and solid fields:
:mod:`ehd_reduced.fields`. The paper's cases: :mod:`ehd_reduced.cases`.
Dimensional systems and groups: :mod:`ehd_reduced.params`.

The layer beyond Winkler (its thickness, compressibility, end conditions and, at
finite width, its cross-section): ``solve(..., layer="extended", nu=..., beta=...)``
and ``inverse_b(..., layer="extended", ...)``, see :mod:`ehd_reduced.extended`
(mechanics and the exact plane-strain kernel in :mod:`ehd_reduced.layer`).

Every solve and inverse problem estimates its memory before allocating and
refuses above a limit: :mod:`ehd_reduced.memory` (``max_memory=``, the
environment variable ``EHD_REDUCED_MAX_MEMORY``).

Needs only numpy and scipy (matplotlib for :mod:`ehd_reduced.plots`).
"""
from . import memory
from .errors import ChannelClosedError, ConvergenceError, InfeasibleTargetError, MemoryLimitError
from .forward import METHODS, ForwardResult, solve
from .inverse import DesignResult, SlipDesign, inverse_a, inverse_b, inverse_c
from .params import TABLE1, TABLE2, Dimensionless, System, lame, system
from .extended import LAYER_MODELS, ExtendedResult  # noqa: E402  (after forward and inverse)

__version__ = "0.1.0"

__all__ = [
    "solve", "ForwardResult", "METHODS",
    "inverse_a", "inverse_b", "inverse_c", "DesignResult", "SlipDesign",
    "System", "Dimensionless", "TABLE1", "TABLE2", "system", "lame",
    "LAYER_MODELS", "ExtendedResult",
    "ChannelClosedError", "ConvergenceError", "InfeasibleTargetError", "MemoryLimitError", "memory",
    "__version__",
]
