"""The coupling loop (:func:`fixed_point`) and its accelerators: interface
quasi-Newton with an inverse Jacobian from a least-squares model (IQN-ILS; Degroote, Bathe & Vierendeels, Comput. Struct. 87, 2009), and Aitken
relaxation, for a fixed point d = S(F(d)) on the interface displacement. Both
coupled problems (:class:`ehd3d.problem.FSIProblem`,
:class:`ehd3d.lubrication.LubricationProblem`) iterate with :func:`fixed_point`.

The vectors are replicated on every rank, so the small least-squares problems
are solved identically everywhere.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from geo.tags import COUPLINGS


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
    """The accelerator of a coupling scheme of :data:`geo.tags.COUPLINGS`."""
    schemes = dict(zip(COUPLINGS, (IQNILS, Aitken)))
    if name not in schemes:
        raise ValueError(f"coupling must be {' or '.join(map(repr, COUPLINGS))}; got {name!r}")
    return schemes[name]()


# ------------------------------------------------------------------ the coupling loop
class CouplingError(RuntimeError):
    """The coupling failed (diverged, a non-finite residual, out of iterations); ``history``
    holds one dict per iteration done."""

    def __init__(self, msg, history):
        super().__init__(msg)
        self.history = history


@dataclass
class FixedPoint:
    """A converged coupling: the last output ``x`` (the input's shape), the iterations
    done and one history entry per iteration."""

    x: np.ndarray
    iterations: int
    history: list


def fixed_point(evaluate, x0, *, tolerance=1e-8, max_iterations=30, coupling="iqn-ils", log=None,
                label=lambda record: f"newton {record['newton']}"):
    """The fixed point x = evaluate(x) by IQN-ILS or Aitken (``coupling``), from ``x0``.

    ``evaluate(x)`` returns ``(x_out, record)``: the map's output (x's shape) and a dict
    (``newton``, ``p_in``) that goes into this iteration's history entry, between its
    ``residual`` and ``elapsed_s``. Residual |x_out - x| / |x_out|; converged when it is
    below ``tolerance``: returns :class:`FixedPoint` with that output. Every iteration
    logs one line (``label(record)`` in its middle). CouplingError (with the history) if
    the residual is not finite, if from the 4th iteration on it exceeds 10 x the first
    one's (divergence), or after ``max_iterations`` without convergence."""
    log = log or (lambda *a: None)
    t_start = time.perf_counter()
    x = np.array(x0, dtype=float)
    shape = x.shape
    acc = accelerator(coupling)
    history = []
    for k in range(1, max_iterations + 1):
        out, record = evaluate(x)
        res = float(np.linalg.norm(out - x) / max(np.linalg.norm(out), 1e-300))
        history.append(dict(iteration=k, residual=res, **record, elapsed_s=time.perf_counter() - t_start))
        p_in = record.get("p_in")
        log(f"coupling {k:3d}  residual {res:.3e}  {label(record)}  p_in {p_in:.6g} Pa  "
            f"elapsed {time.perf_counter() - t_start:.1f} s")
        if not np.isfinite(res):
            raise CouplingError(f"coupling residual is not finite at iteration {k}", history)
        if res < tolerance:
            return FixedPoint(out, k, history)
        if k >= 4 and res > 10 * history[0]["residual"]:
            raise CouplingError(f"coupling diverges: residual {res:.2e} at iteration {k} vs "
                                f"{history[0]['residual']:.2e} at the first", history)
        x = acc.step(x.ravel(), np.asarray(out).ravel()).reshape(shape)
    raise CouplingError(f"coupling did not reach {tolerance:g} in {max_iterations} iterations "
                        f"(last residual {history[-1]['residual']:.2e})", history)
