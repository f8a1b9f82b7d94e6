"""The 1-rank against 2-rank comparison shared by the MPI tests of the coupled solvers.

``serial_on_root(world, key, solve)`` runs ``solve(MPI.COMM_SELF)`` on rank 0 alone (once per
key and session) while the other rank waits without spinning, so that the solve has a core to
itself, and sends what it returned to every rank; an exception there is sent too, never
leaving rank 1 at the broadcast.

``assert_same_solve(parallel, serial)`` compares two coupled solves of one problem: the
interface points, the gaps (to 1e-9), the inlet pressure (to 1e-10), and the fixed-point
iteration itself: the residual histories agree while they stand above the round-off of the
solves (where the 1- and 2-rank sums differ, ~1e-11 in these tests), and the counts differ by at
most one (the last step may cross tol one iteration apart).
"""
import time

import numpy as np
import pytest
from mpi4py import MPI

_CACHE = {}


def serial_on_root(world, key, solve):
    if key not in _CACHE:
        out = None
        if world.rank == 0:
            try:
                out = ("ok", solve(MPI.COMM_SELF))
            except Exception as exc:  # never leave rank 1 waiting
                out = ("error", repr(exc))
        req = world.Ibarrier()
        while not req.Test():
            time.sleep(0.005)
        _CACHE[key] = world.bcast(out, root=0)
    status, value = _CACHE[key]
    assert status == "ok", value
    return value


def summary(xs, g, res):
    """What assert_same_solve compares, picklable: points, gaps, p_in, iterations, residuals."""
    return (np.asarray(xs), np.asarray(g), float(res.p_in), int(res.iterations),
            [float(h["residual"]) for h in res.history])


def assert_same_solve(parallel, serial, *, roundoff=1e-9):
    xs, g, p, it, r = parallel
    xs_s, g_s, p_s, it_s, r_s = serial
    np.testing.assert_allclose(xs, xs_s, rtol=0, atol=1e-12)
    assert np.abs(g - g_s).max() < 1e-9
    assert p == pytest.approx(p_s, rel=1e-10)
    shared = [(a, b) for a, b in zip(r, r_s) if max(a, b) > roundoff]
    assert len(shared) >= 4, (r, r_s)
    for a, b in shared:
        assert a == pytest.approx(b, rel=1e-3), (r, r_s)
    assert abs(it - it_s) <= 1, (r, r_s)
