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


# ---------------------------------------------------------------- the extended layer and the 3D layer
import contextlib  # noqa: E402
import resource  # noqa: E402
import time  # noqa: E402

from ehd_reduced import extended, inverse_a  # noqa: E402
from ehd_reduced import layer as ly  # noqa: E402
from ehd_reduced.layer3d import Layer3D  # noqa: E402

XKW = dict(gamma=2e-4, kappa=0.2, phi0=8e-6, p0_bar=30.0, beta=0.02, nu=0.45)
GAP = lambda z: 2 - 0.95 * np.tanh(z)  # noqa: E731
DELTA = lambda z: 0.1 * XI(np.asarray(z, float))  # noqa: E731  (beta / kappa) xi


@contextlib.contextmanager
def _address_space(extra=2 * 2**30):
    """The process's address space capped at its present size + ``extra`` while inside, so that
    a refusal that fails to happen raises MemoryError instead of filling the machine."""
    with open("/proc/self/status") as f:
        vm = next(int(line.split()[1]) * 1024 for line in f if line.startswith("VmSize:"))
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    cap = vm + extra if hard == resource.RLIM_INFINITY else min(hard, vm + extra)
    resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def _refused(fn):
    """fn() raises MemoryLimitError; returns (the error, tracemalloc's peak, seconds)."""
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        with _address_space(), pytest.raises(MemoryLimitError) as e:
            fn()
        return e.value, tracemalloc.get_traced_memory()[1], time.perf_counter() - t0
    finally:
        tracemalloc.stop()


def _solve_options(**kw):
    """estimate_extended's options for solve_extended(XI, ...) with these keywords."""
    ends = kw.get("ends", "rollers")
    q, h, ef = extended.default_mesh(ends)
    layer_3d = kw.get("layer_3d")
    xg = np.linspace(-5, 5, 1001)
    return dict(kappa=XKW["kappa"], beta=XKW["beta"], width=kw.get("width", math.inf), ends=ends,
                sides=kw.get("sides", "free"), degree=q, h_max=h, end_fraction=ef, estimate=kw.get("estimate", True),
                film="span" if layer_3d else kw.get("film", "averaged"),
                layer_3d=(40, 2, 14) if layer_3d is True else layer_3d,
                xi_ends=(float(XI(-5.0)), float(XI(5.0))), xi_min=float(XI(xg).min()))


@pytest.mark.parametrize("cells", [(400, 64, 400), (400, 400, 400)])
def test_an_oversized_3d_layer_is_refused_before_allocating(cells):
    # before: layer_3d up to 400^3 cells went straight to the assembly (400 x 64 x 400: 2.5e8 dofs,
    # a band of 6.2e5, petabytes), max_memory was not a keyword of the extended solves
    calls = {
        "solve_extended": lambda: extended.solve_extended(XI, 0.0, width=1.0, layer_3d=cells, **XKW),
        "solve": lambda: solve(XI, 0.0, layer="extended", width=1.0, layer_3d=cells, **XKW),
        "inverse_b_extended": lambda: extended.inverse_b_extended(
            GAP, 0.0, gamma=2e-4, kappa=0.2, phi0=2.846e-6, beta=0.02, nu=0.45, width=1.0, layer_3d=cells),
    }
    s = memory.layer_3d_sizes(*cells)
    for name, call in calls.items():
        err, peak, seconds = _refused(call)
        assert peak < 2e6 and seconds < 1.0, (name, peak, seconds)
        msg = str(err)
        assert f"layer_3d={cells!r}) on 1001 points needs about" in msg, msg
        assert f"layer_3d={cells!r} cells (nx, ny, nz) = {' x '.join(map(str, cells))}" in msg, msg
        assert f"{s['dofs']:.3g} dofs, half-bandwidth {s['bandwidth']:.3g}" in msg and "fewer layer_3d cells" in msg
        assert "above the memory limit of" in msg and "max_memory=" in msg and f"{memory.ENV}=16G" in msg
        assert err.estimate >= memory.estimate_layer_3d(*cells)[0] > 1e15 and err.limit == memory.limit()


def test_a_3d_layer_just_above_a_small_limit_is_refused_and_just_below_it_runs():
    kw = dict(width=1.0, layer_3d=(6, 2, 5), estimate=False)
    est = memory.estimate_extended(1001, **_solve_options(**kw))
    assert 40e6 < est < 100e6, est
    err, peak, seconds = _refused(lambda: extended.solve_extended(XI, 0.0, max_memory=est * (1 - 1e-9), **kw, **XKW))
    assert err.estimate == pytest.approx(est, rel=1e-12) and peak < 3e6 and seconds < 1.0, (err, peak, seconds)
    assert "solve(layer='extended', layer_3d=(6, 2, 5)) on 1001 points needs about" in str(err)
    r = extended.solve_extended(XI, 0.0, max_memory=est * (1 + 1e-9), **kw, **XKW)
    assert r.layer_model["layer_3d"]["cells"] == [6, 2, 5]
    assert r.layer_model["layer_3d"]["dofs"] == memory.layer_3d_sizes(6, 2, 5)["dofs"]


def test_the_default_3d_layer_and_a_slit_solve_pass_under_the_default_limit():
    est3 = memory.estimate_extended(1001, **_solve_options(width=1.0, layer_3d=True))
    assert 0.23e9 < est3 < 0.3e9 < memory.limit(), est3  # measured: 0.231 GB peak RSS (memory.estimate_layer_3d)
    r = solve(XI, 0.0, layer="extended", width=1.0, layer_3d=True, estimate=False, **XKW)
    assert r.layer_model["layer_3d"]["cells"] == [40, 2, 14] and r.layer_model["layer_3d"]["dofs"] == 27632
    slit = solve(XI, 0.0, layer="extended", **XKW)
    assert slit.method == "extended-layer" and slit.error_estimate < 1e-3 * slit.p.max()
    assert memory.estimate_extended(1001, **_solve_options()) < 64e6


def test_max_memory_reaches_the_extended_solves(monkeypatch):
    with pytest.raises(MemoryLimitError, match=r"solve\(layer='extended'\) on 1001 points needs about .* above "
                                               r"the memory limit of 1.05 MB"):
        solve(XI, 0.0, layer="extended", max_memory="1M", **XKW)
    # (the front designs with the Winkler layer first, its own check at 17.4 MB: a limit above it
    # reaches the extended inverse's)
    with pytest.raises(MemoryLimitError, match=r"inverse_b\(layer='extended'\) on 1001 points needs about .* above "
                                               r"the memory limit of 21 MB"):
        inverse_b(GAP, 0.0, gamma=2e-4, kappa=0.2, phi0=2.846e-6, beta=0.02, layer="extended", nu=0.45,
                  max_memory="20M")
    with pytest.raises(MemoryLimitError, match=r"inverse_a\(layer='extended'\) on 1001 points needs about"):
        inverse_a(GAP, XI, gamma=2e-4, kappa=0.2, phi0=2.846e-6, beta=0.02, layer="extended", nu=0.45,
                  max_memory="1M")
    # the environment's limit, and the keyword above it (which the solve's own Winkler start obeys too)
    monkeypatch.setenv(memory.ENV, "1M")
    with pytest.raises(MemoryLimitError, match="above the memory limit of 1.05 MB"):
        extended.solve_extended(XI, 0.0, **XKW)
    assert extended.solve_extended(XI, 0.0, max_memory=math.inf, estimate=False, **XKW).p.size == 1001
    assert solve(XI, 0.0, layer="extended", max_memory="1G", estimate=False, **XKW).p.size == 1001


@pytest.mark.parametrize("cells, ends, sides", [((6, 2, 5), "rollers", "free"), ((5, 1, 8), "rollers", "free"),
                                                 ((4, 3, 3), "free", "free"), ((3, 2, 2), "clamped", "rollers"),
                                                 ((120, 1, 2), "rollers", "free")])
def test_the_3d_layer_estimate_bounds_its_measured_allocation(cells, ends, sides):
    # numpy's allocations while the layer is built (its element matrices, the band's positions,
    # the band and its Cholesky factor in place; the peak in the first for the small meshes, in
    # the band for 6 x 2 x 5, in the positions for the thin 120 x 1 x 2): the estimate is 1.0 to
    # 1.25 times the peak (memory.estimate_layer_3d's table)
    from ehd_reduced import layer3d
    assert memory.LAYER3D_CHUNK_CELLS == layer3d._CHUNK
    s = memory.layer_3d_sizes(*cells, ends=ends, sides=sides)
    tracemalloc.start()
    try:
        lay = Layer3D(DELTA, kappa=0.2, nu=0.45, W=1.0, ends=ends, sides=sides, nx=cells[0], ny=cells[1], nz=cells[2])
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    est, kept = memory.estimate_layer_3d(*cells, ends=ends, sides=sides)
    assert 1.0 <= est / peak <= 1.25, (est, peak)
    held = lay._cb.nbytes + lay._B.data.nbytes + lay._B.indices.nbytes + lay._B.indptr.nbytes + lay._uy.nbytes
    assert held <= kept <= 1.2 * held  # the Cholesky factor and the load (dominant on a thin mesh)
    # the sizes counted from the numbering against the matrix the layer built: the free dofs
    # exactly, the half-bandwidth exactly where the sides are free and the ends free or nx >= 3
    # (else from above)
    assert lay.dofs == s["dofs"]
    exact = sides == "free" and (ends == "free" or cells[0] >= 3)
    assert lay.bandwidth == s["bandwidth"] if exact else lay.bandwidth <= s["bandwidth"]


def test_the_plane_strain_layer_sizes_are_those_it_builds():
    meshes = ((0.2, 0.1, 0.06, 0.1, 0.25), (0.2, 0.1, 0.06, 0.05, 0.05), (1.0, 1e-3, 3.0, 0.05, 0.05),
              (5.0, 0.5, 0.5, 1.0, 1.0), (0.01, 2.0, 0.1, 0.01, 0.001))
    for kappa, dl, dr, h, ef in meshes:
        assert memory.element_count(kappa, dl, dr, h, ef) == len(ly.element_edges(kappa, dl, dr, h_max=h,
                                                                                    end_fraction=ef)) - 1
    for ends, q in (("rollers", 4), ("free", 8), ("clamped", 3)):
        lay = ly.Layer(DELTA, kappa=0.2, nu=0.45, ends=ends, degree=q, h_max=0.2, end_fraction=0.25)
        s = memory.layer_sizes(len(lay.mesh.edges) - 1, q, ends)
        b = lay.band()
        assert (s["nodes"], s["free"], s["unknowns"]) == (len(lay.mesh.nodes), len(lay.free), b["n"])
        assert s["band_rows"] == b["lo"] + b["up"] + 1 and 0.99 * s["nnz"] <= lay.K.nnz <= s["nnz"]


def test_the_extended_estimate_bounds_a_fine_slit_solve():
    # a fine plane-strain layer (free ends, 456 elements of degree 8): its assembly, band and Newton
    # dominate (tracemalloc's peak measured 124 MB, the estimate 156 MB; HEAD's SuperLU is not seen)
    kw = dict(ends="free", estimate=False)
    opts = dict(_solve_options(**kw), h_max=0.02)
    extended._LAYERS.clear()
    tracemalloc.start()
    try:
        extended.solve_extended(XI, 0.0, h_max=0.02, **kw, **XKW)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
        extended._LAYERS.clear()
    est = memory.estimate_extended(1001, **opts)
    assert 1.0 <= est / peak <= 1.6, (est, peak)
