"""Interface quasi-Newton with an inverse Jacobian from a least-squares model
(IQN-ILS; Degroote, Bathe & Vierendeels, Comput. Struct. 87, 2009), and Aitken
relaxation, for a fixed point d = S(F(d)) on the interface displacement.

The vectors are replicated on every rank, so the small least-squares problems
are solved identically everywhere.
"""
from __future__ import annotations

import numpy as np


class IQNILS:
    def __init__(self, omega0=0.5, max_columns=30):
        self.omega0 = omega0
        self.max_columns = max_columns
        self.V, self.W = [], []
        self.r_prev = self.xt_prev = None

    def step(self, x, xt):
        """Next input from the input x and the output xt = H(x)."""
        r = xt - x
        if self.r_prev is not None:
            self.V.insert(0, r - self.r_prev)
            self.W.insert(0, xt - self.xt_prev)
            # at most max_columns, and never more than the unknowns: beyond that the columns
            # are dependent and the minimum-norm least squares mixes in stale secant information
            keep = min(self.max_columns, r.size)
            del self.V[keep:], self.W[keep:]
        self.r_prev, self.xt_prev = r.copy(), xt.copy()
        if not self.V:
            return x + self.omega0 * r
        V = np.array(self.V).T
        W = np.array(self.W).T
        c, *_ = np.linalg.lstsq(V, -r, rcond=None)
        return xt + W @ c


class Aitken:
    def __init__(self, omega0=0.5):
        self.omega = omega0
        self.r_prev = None

    def step(self, x, xt):
        r = xt - x
        if self.r_prev is not None:
            dr = r - self.r_prev
            den = float(dr @ dr)
            if den > 0:
                self.omega = -self.omega * float(self.r_prev @ dr) / den
        self.r_prev = r.copy()
        return x + self.omega * r


def accelerator(name: str):
    if name == "iqn-ils":
        return IQNILS()
    if name == "aitken":
        return Aitken()
    raise ValueError(f"coupling must be 'iqn-ils' or 'aitken'; got {name!r}")
