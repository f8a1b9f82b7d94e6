"""Exceptions of the reduced model.

Bad arguments raise :class:`ValueError`. A request that is well formed but
physically impossible raises a subclass of it that says where and why.
"""
from __future__ import annotations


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
    """An inverse problem's target needs an unphysical input (negative slip or
    thickness) and regularisation was switched off."""

    def __init__(self, what: str, x: float, detail: str = ""):
        self.x = float(x)
        super().__init__(f"target {what} at x = {self.x:.6g}" + (f" ({detail})" if detail else ""))


class ConvergenceError(RuntimeError):
    """A solver did not converge; the message says which and where it stopped."""
