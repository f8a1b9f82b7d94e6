"""The coupling accelerators (ehd3d.coupling) on fixed-point problems with a known
answer, and the one coupling loop (ehd3d.coupling.fixed_point) with its failure branches,
through both coupled problems (FSIProblem.solve and LubricationProblem.solve).

The accelerators are pure numpy, so those tests also run on the host. For an
affine map H(x) = A x + b in R^n, IQN-ILS's least-squares model is exact once it
holds n independent differences: the input after n + 1 steps is the fixed point
(x* = (I - A)^-1 b), whatever the spectral radius of A (the plain iteration
diverges for rho(A) > 1). Aitken's relaxation is the secant method on the
residual: on a scalar affine map its second relaxation factor is exactly
1/(1 - a), so the third input is the fixed point.
"""
import types

import numpy as np
import pytest

from ehd3d.coupling import IQNILS, Aitken, accelerator


def _affine(n, radius, seed):
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    A = Q @ np.diag(radius * rng.uniform(-1, 1, n)) @ Q.T + 0.1 * radius * rng.standard_normal((n, n)) / np.sqrt(n)
    b = rng.standard_normal(n)
    return A, b, np.linalg.solve(np.eye(n) - A, b)


def _iterate(acc, A, b, steps):
    """Inputs x_1 = 0, x_2, ... produced by the accelerator; returns the errors |x_k - x*| / |x*|."""
    x = np.zeros(b.size)
    xs = np.linalg.solve(np.eye(b.size) - A, b)
    err = [np.linalg.norm(x - xs) / np.linalg.norm(xs)]
    for _ in range(steps):
        x = acc.step(x, A @ x + b)
        err.append(np.linalg.norm(x - xs) / np.linalg.norm(xs))
    return np.array(err)


@pytest.mark.parametrize("n", [1, 3, 8])
@pytest.mark.parametrize("radius", [0.5, 2.0])
def test_iqn_ils_solves_an_affine_map_in_n_plus_one_steps(n, radius):
    A, b, xs = _affine(n, radius, seed=n)
    assert (max(abs(np.linalg.eigvals(A))) > 1.0) == (radius > 1.0)  # the plain iteration diverges for 2.0
    err = _iterate(IQNILS(), A, b, n + 1)
    assert err[n + 1] < 1e-10, err  # the (n + 2)-th input is x*
    if radius > 1.0:
        assert err[n] > 1e-2, err  # and not before: the model needed all n differences


def test_iqn_ils_converges_on_a_nonlinear_contraction():
    """x = 0.5 cos(x) + c componentwise in R^5 (roots by Brent's method): superlinear, 1e-12
    in 12 steps (the plain iteration contracts by up to 0.42 per step). With more secant
    columns than unknowns (the old column limit was 30 for any size) the minimum-norm
    least squares mixed in stale columns and this stayed at 2.5e-6."""
    c = np.linspace(-1.0, 1.0, 5)
    from scipy.optimize import brentq
    xs = np.array([brentq(lambda t, ci=ci: t - 0.5 * np.cos(t) - ci, -5, 5, xtol=1e-15) for ci in c])
    acc, x = IQNILS(), np.zeros(5)
    for k in range(12):
        x = acc.step(x, 0.5 * np.cos(x) + c)
    assert np.abs(x - xs).max() < 1e-12


def test_aitken_is_exact_on_a_scalar_affine_map():
    for a in (-3.0, 0.3, 0.9, 1.5):
        b = np.array([2.0])
        A = np.array([[a]])
        err = _iterate(Aitken(), A, b, 2)
        assert err[2] < 1e-13, (a, err)
        acc = Aitken()
        x = np.zeros(1)
        for _ in range(2):
            x = acc.step(x, A @ x + b)
        assert acc.omega == pytest.approx(1.0 / (1.0 - a), rel=1e-13)


def test_aitken_converges_on_a_linear_map_where_fixed_relaxation_stalls():
    """Eigenvalues of A in [0.6, 0.95]: relaxation by 0.5 contracts by 0.975 per step;
    Aitken reaches 1e-10 in 40 steps, relaxation with the fixed 0.5 is still at 0.3."""
    rng = np.random.default_rng(3)
    Q, _ = np.linalg.qr(rng.standard_normal((6, 6)))
    A = Q @ np.diag(np.linspace(0.6, 0.95, 6)) @ Q.T
    b = rng.standard_normal(6)
    err = _iterate(Aitken(), A, b, 40)
    assert err[-1] < 1e-10, err
    fixed = Aitken()
    fixed.step = lambda x, xt: x + 0.5 * (xt - x)  # the same start, no adaptation
    assert _iterate(fixed, A, b, 40)[-1] > 0.1


def test_accelerator_names():
    assert isinstance(accelerator("iqn-ils"), IQNILS) and isinstance(accelerator("aitken"), Aitken)
    with pytest.raises(ValueError, match="'iqn-ils' or 'aitken'.*'newton'"):
        accelerator("newton")


# ---------------------------------------------------------------- the coupling loop
def test_fixed_point_records_each_iteration_and_logs_one_line():
    """ehd3d.coupling.fixed_point alone (numpy only): the history entries carry the map's
    record between the residual and the time, one log line per iteration with the label."""
    from ehd3d.coupling import fixed_point
    A, b, xs = _affine(6, 0.5, seed=2)
    lines, calls = [], []

    def step(x):
        calls.append(x.shape)
        return (A @ x.ravel() + b).reshape(3, 2), dict(newton=len(calls), p_in=10.0 * len(calls))

    fp = fixed_point(step, np.zeros((3, 2)), tolerance=1e-12, log=lines.append, label=lambda r: f"n{r['newton']}")
    assert np.abs(fp.x.ravel() - xs).max() < 1e-10 * np.abs(xs).max()
    assert set(calls) == {(3, 2)} and fp.x.shape == (3, 2)  # the input's shape throughout
    assert len(lines) == len(fp.history) == fp.iterations == len(calls) <= 8
    h = fp.history[2]
    assert list(h) == ["iteration", "residual", "newton", "p_in", "elapsed_s"]
    assert (h["iteration"], h["newton"], h["p_in"]) == (3, 3, 30.0)
    assert lines[2].startswith("coupling   3  residual ") and "  n3  p_in 30 Pa  elapsed " in lines[2]
    assert fp.history[-1]["residual"] < 1e-12 <= fp.history[-2]["residual"]


def _fake_problem(evaluate, N=4, gdim=2):
    """An FSIProblem stand-in: the loop's collaborators only (no mesh, no solver)."""
    fluid = types.SimpleNamespace(p_in=types.SimpleNamespace(value=0.0))
    pb = types.SimpleNamespace(x_if=np.zeros((N, gdim)), gdim=gdim, phys=types.SimpleNamespace(p0=0.0),
                               fluid=fluid, log=lambda *a: None, times={}, move_fluid=lambda d: None)
    pb.evaluate = lambda d, p: (evaluate(d), 1)
    return pb


def _fake_film_problem(evaluate, N=4, gdim=2):
    """A LubricationProblem stand-in: the coupling vector is (film nodes x components)."""
    fluid = types.SimpleNamespace(keys=np.zeros((N, 1)), p_in=0.0, stats={}, solve=lambda *a, **k: None)
    pb = types.SimpleNamespace(x_if=np.zeros((N, gdim)), gdim=gdim, fluid=fluid, components=(1, 0),
                               in_plane=True, log=lambda *a: None, times={}, film_guess=lambda d0: np.array(d0),
                               estimates=lambda: {}, interface_displacement=lambda: pb.u.copy())
    pb.evaluate = lambda u: (evaluate(u), 1)
    return pb


def _solve(pb, **kw):
    if hasattr(pb, "components"):
        from ehd3d.lubrication import LubricationProblem
        return LubricationProblem.solve(pb, **kw)
    from ehd3d.problem import FSIProblem
    return FSIProblem.solve(pb, **kw)


PROBLEMS = [pytest.param(_fake_problem, id="navier-stokes"), pytest.param(_fake_film_problem, id="lubrication")]


@pytest.mark.dolfinx
@pytest.mark.parametrize("fake", PROBLEMS)
@pytest.mark.parametrize("coupling", ["iqn-ils", "aitken"])
def test_coupling_loop_returns_the_fixed_point(coupling, fake):
    pytest.importorskip("dolfinx")
    A, b, xs = _affine(8, 0.5, seed=7)
    if coupling == "aitken":
        A = 0.3 * np.eye(8) + 0.01 * A  # nearly a multiple of I: Aitken's secant is nearly exact
        xs = np.linalg.solve(np.eye(8) - A, b)
    pb = fake(lambda d: (A @ d.ravel() + b).reshape(4, 2))
    res = _solve(pb, d0=np.zeros((4, 2)), tolerance=1e-12, max_iterations=30, coupling=coupling)
    assert res.converged and res.iterations <= (10 if coupling == "iqn-ils" else 20)
    assert np.abs(res.d_if.ravel() - xs).max() < 1e-10 * np.abs(xs).max()
    assert [h["iteration"] for h in res.history] == list(range(1, res.iterations + 1))


@pytest.mark.dolfinx
@pytest.mark.parametrize("fake", PROBLEMS)
def test_coupling_loop_raises_on_divergence(fake):
    pytest.importorskip("dolfinx")
    from ehd3d.problem import CouplingError
    calls = []

    def growing(d):  # a residual that grows by 1e3 per evaluation, whatever the input
        calls.append(1)
        return d + 1e3 ** len(calls)

    pb = fake(growing)
    with pytest.raises(CouplingError, match=r"coupling diverges: residual .* at iteration 4") as exc:
        _solve(pb, d0=np.full((4, 2), 1e6), tolerance=1e-8, max_iterations=30)
    h = exc.value.history
    assert len(h) == 4 and h[-1]["residual"] > 10 * h[0]["residual"]


@pytest.mark.dolfinx
@pytest.mark.parametrize("fake", PROBLEMS)
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_coupling_loop_raises_on_a_non_finite_residual(bad, fake):
    pytest.importorskip("dolfinx")
    from ehd3d.problem import CouplingError
    calls = []

    def breaks(d):
        calls.append(1)
        out = 0.5 * d + 1.0
        if len(calls) == 3:
            out[1, 1] = bad
        return out

    pb = fake(breaks)
    with pytest.raises(CouplingError, match="not finite at iteration 3") as exc:
        _solve(pb, d0=np.zeros((4, 2)), tolerance=1e-14, max_iterations=30)
    assert len(exc.value.history) == 3


@pytest.mark.dolfinx
@pytest.mark.parametrize("fake", PROBLEMS)
def test_coupling_loop_raises_when_out_of_iterations(fake):
    pytest.importorskip("dolfinx")
    from ehd3d.problem import CouplingError
    pb = fake(lambda d: 0.5 * np.cos(d) + 1.0)
    with pytest.raises(CouplingError, match=r"did not reach 1e-30 in 3 iterations \(last residual"):
        _solve(pb, d0=np.zeros((4, 2)), tolerance=1e-30, max_iterations=3)
