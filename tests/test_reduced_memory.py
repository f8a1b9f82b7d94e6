"""Memory: each solve and inverse estimates its peak memory before allocating and refuses
above a limit (max_memory=, EHD_REDUCED_MAX_MEMORY, half the RAM); the Chebyshev solver's
output interpolation works in chunks (1e7 points took 21.5 GB of 24)."""
import math
import tracemalloc

import numpy as np
import pytest

from ehd_reduced import MemoryLimitError, inverse_b, inverse_c, memory, solve

KW = dict(gamma=2e-4, kappa=0.2, phi0=8e-6, p0_bar=30.0)
XI = lambda z: 0.6 + 0.4 * np.cos(0.5 * z)  # noqa: E731


@pytest.fixture(autouse=True)
def _no_env_limit(monkeypatch):
    monkeypatch.delenv(memory.ENV, raising=False)


def test_chebyshev_output_interpolation_is_chunked():
    # unchunked, the barycentric interpolation built (points x Chebyshev points) matrices:
    # 2.2 GB for 1e6 output points (129 Chebyshev points), 21.5 GB for 1e7
    x = np.linspace(-5, 5, 1_000_001)
    tracemalloc.start()
    try:
        r = solve(XI, 0.0, x=x, method="chebyshev", **KW)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 150e6, peak
    assert peak <= memory.estimate_solve(x.size, "chebyshev")
    ref = solve(XI, 0.0, x=x[::1000], method="ivp", rtol=1e-12, **KW)
    assert np.abs(r.p[::1000] - ref.p).max() < 1e-9 * ref.p.max()


def test_a_solve_above_the_limit_is_refused_before_allocating():
    x = np.linspace(-5, 5, 10_000_000)
    with pytest.raises(MemoryLimitError) as e:
        solve(XI, 0.0, x=x, method="chebyshev", max_memory="100M", **KW)
    msg = str(e.value)
    assert isinstance(e.value, MemoryError) and isinstance(e.value, ValueError)
    assert "solve(method='chebyshev') on 10000000 points needs about" in msg
    assert "above the memory limit of 105 MB" in msg
    assert "max_memory=" in msg and f"{memory.ENV}=16G" in msg
    assert e.value.estimate == pytest.approx(memory.estimate_solve(x.size, "chebyshev"))
    assert e.value.limit == 100 * 2**20


def test_the_environment_variable_sets_the_limit(monkeypatch):
    monkeypatch.setenv(memory.ENV, "1M")
    with pytest.raises(MemoryLimitError, match="above the memory limit of 1.05 MB"):
        solve(1.0, 0.0, **KW)
    assert solve(1.0, 0.0, max_memory=math.inf, **KW).p.size == 1001  # the keyword wins
    monkeypatch.setenv(memory.ENV, "inf")
    assert solve(1.0, 0.0, **KW).p.size == 1001
    monkeypatch.setenv(memory.ENV, "a lot")
    with pytest.raises(ValueError, match=f"environment variable {memory.ENV}: max_memory must be"):
        solve(1.0, 0.0, **KW)


def test_default_limit_is_half_the_ram():
    import os
    ram = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    assert memory.limit() == pytest.approx(ram / 2)
    assert memory.parse_bytes("16G") == 16 * 2**30 and memory.parse_bytes("2.5e9") == 2.5e9
    assert memory.parse_bytes(" 512 MiB ") == 512 * 2**20


def test_a_refinement_above_the_limit_is_checked_before_it_is_allocated():
    # a tight tolerance on a coarse grid makes hermite-simpson refine; the limit admits the first grid only
    x = np.linspace(-5, 5, 41)
    lim = memory.estimate_solve(x.size, "hermite-simpson") + 1
    with pytest.raises(MemoryLimitError, match="hermite-simpson refining to 81 points"):
        solve(XI, 0.0, x=x, rtol=1e-13, method="hermite-simpson", max_memory=lim, **KW)
    r = solve(XI, 0.0, x=x, rtol=1e-13, max_memory=lim, **KW)  # auto falls back to ivp and says why
    assert r.method == "ivp" and "hermite-simpson refining to 81 points" in r.message


def test_inverse_problems_are_checked_too():
    x = np.linspace(-5, 5, 3_000_000)
    g = lambda z: 2 - 0.95 * np.tanh(z)  # noqa: E731
    with pytest.raises(MemoryLimitError, match="inverse_b on 3000000 points needs about"):
        inverse_b(g, 0.0, x=x, gamma=2e-4, kappa=0.2, phi0=2.846e-6, beta=0.02, max_memory="200M")
    with pytest.raises(MemoryLimitError, match="inverse_c on 3000000 points needs about"):
        inverse_c(0.12, g, x=x, kappa=0.2, accept=("cap",), max_memory="100M")


def test_the_estimate_is_an_upper_estimate_of_the_measured_peak_rss():
    # in a fresh process: peak resident set size during the solve, minus the size before it
    d = memory.measure("chebyshev", 1_000_000)
    assert 1.0 <= d["ratio"] <= 2.0, d
