"""Exceptions of the reduced model.

Bad arguments raise :class:`ValueError`. A request that is well formed but
physically impossible raises a subclass of it that says where and why; a
request too large for the memory limit raises :class:`MemoryLimitError`.
"""
from __future__ import annotations

import math


class ChannelClosedError(ValueError):
    """The gap g = 1 + a xi p reaches zero: the layer touches the bottom wall.

    Going upstream the gap obeys dg/d(-x) = -a xi' p + 12 a xi (g + bb) / (g^3 (g + 4 bb)),
    whose last term grows without bound as g -> 0; so for a layer of finite slope the
    gap can close only at the outlet (1 + a xi(1/kappa) p0_bar <= 0), which is where
    this error is normally raised. Inside the channel it is raised only if a solver's
    own solution has a non-positive gap (then an adaptive integration locates it).

    Attributes
    ----------
    x : float
        Where the gap closes (dimensionless, in [-1/kappa, 1/kappa]).
    """

    def __init__(self, x: float, detail: str = ""):
        self.x = float(x)
        msg = f"the channel closes at x = {self.x:.6g} (gap 1 + a xi p reaches 0)"
        super().__init__(msg + (f": {detail}" if detail else ""))


class InfeasibleTargetError(ValueError):
    """An inverse problem's target cannot be met by a physical input.

    Raised when the target needs an unphysical input (negative slip or
    thickness, slip above the cap) and regularisation is off, or when the
    regularised design's verifying forward solve misses the target by more
    than the tolerance and the step that made it miss was not accepted.

    Attributes
    ----------
    x : float
        Where (dimensionless x): the largest miss, or where the target needs
        the unphysical input.
    miss : float or None
        By how much the regularised design misses the target (None when no
        design was tried).
    step : str or None
        The regularisation step(s) that made it miss ("shift", "cap", "shift
        and cap"), or None.
    reason : str
        Why the target is infeasible.
    """

    def __init__(self, what: str, x: float, detail: str = "", *, miss: float | None = None,
                 step: str | None = None, reason: str = ""):
        self.x = float(x)
        self.miss = None if miss is None else float(miss)
        self.step = step
        self.reason = reason
        super().__init__(f"target {what} at x = {self.x:.6g}" + (f" ({detail})" if detail else "")
                         + (f": {reason}" if reason else ""))


class UnresolvedError(ValueError):
    """A function that adaptive Chebyshev interpolation cannot resolve on [a, b] (a step,
    a kink or a singularity there: :func:`ehd_reduced._cheb.adapt` split the interval down
    to its depth limit). The inverse problems turn it into a message about the target.

    Attributes
    ----------
    a, b : float
        The unresolved interval (dimensionless x).
    """

    def __init__(self, a: float, b: float, message: str | None = None):
        self.a, self.b = float(a), float(b)
        super().__init__(message or f"function not resolved by Chebyshev interpolation on [{self.a:g}, {self.b:g}]")


class ConvergenceError(RuntimeError):
    """A solver did not converge; the message says which and where it stopped."""


#: the environment variable that sets the reduced model's memory limit (ehd_reduced.memory)
ENV = "EHD_REDUCED_MAX_MEMORY"


def fmt_bytes(n: float) -> str:
    """A byte count in words: ``"749 MB"``, ``"unlimited"`` for infinity."""
    if math.isinf(n):
        return "unlimited"
    for unit, size in (("PB", 1e15), ("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n:.0f} B"



class MemoryLimitError(MemoryError, ValueError):
    """The estimated memory of a request is above the limit (see :mod:`ehd_reduced.memory`).

    A :class:`MemoryError` (nothing was allocated) and a :class:`ValueError` (the
    request's size is the bad argument). Attributes ``estimate`` and ``limit`` in bytes.
    """

    def __init__(self, what: str, estimate: float, limit: float, hint: str = ""):
        self.estimate = float(estimate)
        self.limit = float(limit)
        super().__init__(
            f"{what} needs about {fmt_bytes(estimate)}, above the memory limit of {fmt_bytes(limit)}"
            + (f" ({hint})" if hint else "")
            + f"; raise the limit with max_memory= (bytes, or a string like '16G') or the environment "
              f"variable {ENV}=16G, or use fewer points")
