"""Memory estimates and the memory limit of the reduced model's solvers.

Every :func:`~ehd_reduced.solve` and inverse problem estimates, from the sizes
of its grids, the peak memory it will need, before it allocates anything, and
refuses with :class:`~ehd_reduced.errors.MemoryLimitError` (a MemoryError and
a ValueError) when the estimate is above the limit. The message gives the
estimate, the limit and how to raise it.

The limit, first that is set:

1. the keyword ``max_memory=`` of the call (bytes as a number, or a string
   such as ``"16G"``, ``"512M"``, ``"2.5e9"``; ``"inf"`` or ``math.inf``
   switches the check off);
2. the environment variable ``EHD_REDUCED_MAX_MEMORY`` (same syntax);
3. half of the machine's physical memory (8 GiB if it cannot be read).

The estimates are linear in the grid sizes (quadratic in the Chebyshev
interval size), with per-point costs measured as the peak resident set size
of a fresh process over sizes 1e5 to 1e7 points (:func:`measure`; the README
gives the numbers). They are upper estimates: 1.1 to 1.8 times the measured
peak from 1e6 points on; on small grids a fixed allowance of 16 MiB dominates
them.
"""
from __future__ import annotations

import math
import os
import re

__all__ = ["ENV", "limit", "check", "fmt_bytes", "parse_bytes", "estimate_solve", "estimate_inverse"]

ENV = "EHD_REDUCED_MAX_MEMORY"

#: bytes per output-grid point common to every method (the ForwardResult's eight
#: arrays, the coefficients evaluated on the grid, the temporaries of the result);
#: measured 73.
PER_OUTPUT_POINT = 80
#: bytes per Hermite-Simpson node (Newton's work arrays, the banded matrix, the
#: coarser grid of the Richardson estimate, the final cubic Hermite spline); measured 240.
PER_HS_NODE = 260
#: bytes per fd-newton node; measured 281.
PER_FD_NODE = 320
#: bytes per output point of the ivp method beyond the common ones (dense-output
#: evaluation, the second, looser integration of its error estimate); measured 0 to 17.
PER_IVP_POINT = 24
#: bytes per output point of an inverse problem beyond its verifying solve (the target,
#: the design and their extrema on the grid); inverse C alone: measured 48.
PER_INVERSE_POINT = 64
#: bytes per entry of a dense Chebyshev matrix (the differentiation matrix, the
#: Jacobian, its LU factors); measured 32.
PER_CHEB_ENTRY = 40
#: fixed allowance (bytes) for small work arrays and the Chebyshev interpolation's chunks.
FIXED = 16 * 2**20

_UNITS = {"": 1, "b": 1, "k": 2**10, "m": 2**20, "g": 2**30, "t": 2**40}


def parse_bytes(value) -> float:
    """Bytes from a number or a string like ``"16G"``, ``"512m"``, ``"2.5e9"``, ``"inf"``."""
    if isinstance(value, bool):
        raise ValueError(f"max_memory must be a number of bytes or a size like '16G'; got {value!r}")
    if isinstance(value, (int, float)):
        v = float(value)
    elif isinstance(value, str):
        text = value.strip().lower()
        if text in ("inf", "none", "off", "unlimited"):
            return math.inf
        m = re.fullmatch(r"([0-9]*\.?[0-9]+(?:e[+-]?[0-9]+)?)\s*([kmgt]?)(?:i?b)?", text)
        if m is None:
            raise ValueError(f"max_memory must be a number of bytes or a size like '16G', '512M', 'inf'; "
                             f"got {value!r}")
        v = float(m.group(1)) * _UNITS[m.group(2)]
    else:
        raise ValueError(f"max_memory must be a number of bytes or a size like '16G'; got {value!r}")
    if math.isnan(v) or v <= 0:
        raise ValueError(f"max_memory must be > 0 bytes; got {value!r}")
    return v


def _physical_memory() -> float:
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return 16.0 * 2**30


def limit(max_memory=None) -> float:
    """The memory limit in bytes: ``max_memory``, else ``$EHD_REDUCED_MAX_MEMORY``, else half the RAM."""
    if max_memory is not None:
        return parse_bytes(max_memory)
    env = os.environ.get(ENV)
    if env is not None and env.strip():
        try:
            return parse_bytes(env)
        except ValueError as exc:
            raise ValueError(f"environment variable {ENV}: {exc}") from None
    return 0.5 * _physical_memory()


def fmt_bytes(n: float) -> str:
    if math.isinf(n):
        return "unlimited"
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n:.0f} B"


def check(what: str, estimate: float, max_memory=None, hint: str = "") -> float:
    """Raise MemoryLimitError if ``estimate`` (bytes) is above the limit; return the limit."""
    from .errors import MemoryLimitError
    lim = limit(max_memory)
    if estimate > lim:
        raise MemoryLimitError(what, estimate, lim, hint)
    return lim


def _int(options, key, default):
    """An integer option, or ``default`` when absent or invalid (the solver then reports it)."""
    value = options.get(key)
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        return default
    return value


def _hs_nodes(n, refine=None):
    r = 2 if n < 5 else (1 if refine is None else refine)
    return r * (n - 1) + 1


def estimate_solve(points: int, method: str = "auto", **options) -> float:
    """Estimated peak memory (bytes) of ``solve`` on an output grid of ``points`` points.

    For ``auto`` and ``hermite-simpson`` this is the first grid (the output grid,
    or ``refine`` times it); each refinement is checked again before it is
    allocated. For ``chebyshev`` it is the largest dense interval matrix
    (``n_max`` or ``n`` points); for ``fd-newton`` its ``n`` nodes (default 1001).
    ``options`` are the solver's options.
    """
    out = PER_OUTPUT_POINT * points + FIXED
    if method in ("auto", "hermite-simpson"):
        return out + PER_HS_NODE * _hs_nodes(points, _int(options, "refine", None))
    if method == "chebyshev":
        m = _int(options, "n", None) or _int(options, "n_max", 513)
        return out + PER_CHEB_ENTRY * float(m) ** 2
    if method == "fd-newton":
        return out + PER_FD_NODE * _int(options, "n", 1001)
    if method == "ivp":
        return out + PER_IVP_POINT * points
    raise ValueError(f"unknown method {method!r}")


def estimate_inverse(problem: str, points: int) -> float:
    """Estimated peak memory (bytes) of inverse problem ``problem`` ("A", "B", "C") on ``points`` points."""
    if problem == "C":
        return PER_INVERSE_POINT * (points + 8001) + FIXED
    return PER_INVERSE_POINT / 2 * (points + 8001) + estimate_solve(points, "auto")


def measure(method: str, points: int, problem: str | None = None, **options) -> dict:
    """Peak RSS (bytes) of one solve (or inverse ``problem``) on ``points`` points in a fresh process,
    against the estimate: dict(method, n, estimate, measured, ratio). ``options``: the solver's.

    The peak is the kernel's high-water mark VmHWM, reset just before the solve (Linux
    ``/proc/self/clear_refs``), minus the resident size at that moment; ``x`` and the
    code paths (one solve on 11 points) are in place before, so only the solve counts."""
    import json
    import subprocess
    import sys
    code = f"""
import json, numpy as np
import ehd_reduced as er
from ehd_reduced import memory
n, method, problem, options = {points!r}, {method!r}, {problem!r}, {options!r}
x = np.linspace(-5, 5, n)
def status(key):
    with open('/proc/self/status') as f:
        for line in f:
            if line.startswith(key + ':'):
                return int(line.split()[1]) * 1024
xi = lambda z: 0.6 + 0.4 * np.cos(0.5 * z)
b = lambda z: 3.0 * np.exp(-(z - 1.0) ** 2)
target = lambda z: 2 - 0.95 * np.tanh(z)
kw = dict(gamma=2e-4, kappa=0.2, max_memory='inf')
def run(xg):
    if problem is None:
        return er.solve(xi, b, x=xg, phi0=8e-6, p0_bar=30.0, method=method, **options, **kw)
    if problem == 'B':
        return er.inverse_b(target, b, x=xg, phi0=2.846e-6, beta=0.02, **kw)
    if problem == 'A':
        return er.inverse_a(target, xi, x=xg, phi0=2.846e-6, b_cap=1e6, accept=('shift', 'cap'), **kw)
    return er.inverse_c(0.12, target, x=xg, kappa=0.2, accept=('cap',), max_memory='inf')
run(np.linspace(-5, 5, 11))  # warm up the code paths, so that only the size-dependent memory counts
base = status('VmRSS')
with open('/proc/self/clear_refs', 'w') as f:
    f.write('5')  # reset the peak (VmHWM) to the current RSS
r = run(x)
peak = status('VmHWM')
est = memory.estimate_solve(n, method, **options) if problem is None else memory.estimate_inverse(problem, n)
print(json.dumps(dict(method=method if problem is None else 'inverse ' + problem, n=n, estimate=est,
                      measured=peak - base)))
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    d = json.loads(r.stdout)
    d["ratio"] = d["estimate"] / max(d["measured"], 1.0)
    return d
