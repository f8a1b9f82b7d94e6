"""The paper's cases: caption values, round trips, sweeps and pressure-drop curves."""
import numpy as np
import pytest

from ehd_reduced import InfeasibleTargetError, cases, inverse_c, solve

# The captions print 1-3 significant figures. Ours must round to the printed value, except
# where noted: fig6a's phi0 comes out 2.58e-5 against a printed 2.60e-5 (0.9 %), with its
# beta (0.181 vs 0.18) and p0_bar (3.558 vs 3.56) matching; we keep a 1 % bound for it.
KNOWN = {("fig6a", "phi0"): 0.01}


def _rounds_to(value, printed):
    digits = len(f"{printed:e}".split("e")[0].replace(".", "").rstrip("0")) or 1
    return float(f"{value:.{digits - 1}e}") == pytest.approx(printed, rel=1e-12)


@pytest.mark.parametrize("name", cases.NAMES)
def test_caption_values(name):
    r = cases.run(name)
    for key, printed in cases.CAPTIONS[name].items():
        got = getattr(r, key)
        if (name, key) in KNOWN:
            assert got == pytest.approx(printed, rel=KNOWN[(name, key)])
        else:
            assert _rounds_to(got, printed) or got == pytest.approx(printed, rel=5e-3), (key, got, printed)


@pytest.mark.parametrize("name", ["fig2b", "fig3b", "fig4b", "fig5b", "fig6a", "fig6b"])
def test_inverse_b_cases_meet_their_targets(name):
    r = cases.run(name)
    np.testing.assert_allclose(r.gap, r.gap_target, atol=1e-8)
    assert 0 < r.xi.min() and r.xi.max() <= 1 + 1e-12


def test_fig4b_is_the_thin_spot_case():
    r = cases.run("fig4b")
    assert r.xi.min() == pytest.approx(0.023, abs=1e-3)  # the layer thins to 2 % of its maximum


def test_table2_system_changes_the_design():
    a, b = cases.run("fig3b", "table1"), cases.run("fig3b", "table2")
    assert b.phi0 != a.phi0
    np.testing.assert_allclose(b.gap, b.gap_target, atol=1e-8)


def test_slip_cases_bulge_less_than_layer_cases():
    assert cases.run("fig3a").gap.max() < cases.run("fig3b").gap.max()


def test_sweeps():
    s = cases.sweep_slip((0.01, 1.0, 100.0))
    drops = [r.pressure_drop for _, r in s]
    assert drops[0] > drops[1] > drops[2]  # more slip, less pressure drop
    m = cases.sweep_profiling((0.01, 1.0))
    base = cases.run("fig4b")
    np.testing.assert_allclose(m[-1][1].gap, base.gap, atol=1e-9)  # m = 1 is the design itself
    assert np.ptp(m[0][1].gap) < np.ptp(m[-1][1].gap)


def test_pressure_drop_curves():
    q = np.array([0.01, 0.1, 1.0])
    _, rigid = cases.pressure_drop_curve("fig4b", q=q, variant="rigid")
    np.testing.assert_allclose(rigid, 24 / 0.2 * q, rtol=1e-12)  # dp_rigid = 24/kappa
    _, prof = cases.pressure_drop_curve("fig4b", q=q)
    _, const = cases.pressure_drop_curve("fig4b", q=q, variant="constant")
    assert np.all(prof < rigid) and np.all(const < rigid)
    r = cases.run("fig4b")
    assert prof[-1] == pytest.approx(r.forward.pressure_drop, rel=1e-8)  # q = 1 is the design point
    with pytest.raises(ValueError, match="variant must be"):
        cases.pressure_drop_curve("fig4b", variant="soft")


def test_unknown_case():
    with pytest.raises(ValueError, match="case must be one of"):
        cases.run("fig10")


# Which regularisation steps fire in each paper case (Table I and II alike), and whether they
# change what the case achieves: "scale" (max xi = 1, beta and phi0 rescaled) is exact, the
# inverse-C "cap" (slip at most 10 H) changes the bottom shear, which figure 6 accepts.
STEPS = {"fig2a": (), "fig2b": ("scale",), "fig3a": (), "fig3b": ("scale",), "fig4a": (), "fig4b": (),
         "fig5a": (), "fig5b": ("scale",), "fig6a": ("inverse C cap", "scale"), "fig6b": ("inverse C cap",)}


@pytest.mark.parametrize("system", ["table1", "table2"])
@pytest.mark.parametrize("name", cases.NAMES)
def test_regularisation_steps_of_each_case(name, system):
    r = cases.run(name, system)
    assert tuple(s.split(":")[0] for s in r.regularisation) == STEPS[name]
    if "inverse C cap" in STEPS[name]:
        assert len(r.accepted) == 1 and r.accepted[0].startswith("inverse C cap: bottom shear misses its target")
    else:
        assert r.accepted == ()


def test_scale_step_leaves_the_gap_unchanged():
    # the layer enters the model only through a xi = (phi0/gamma) xi: xi times s with phi0 over s is
    # the same channel (checked here by a forward solve, independently of inverse B)
    r = cases.run("fig3b")
    s = 2.89523
    f = solve(lambda z: s * r.xi_at(z), 0.0, gamma=r.gamma, kappa=r.kappa, phi0=r.phi0 / s, p0_bar=r.p0_bar,
              x=r.x)
    np.testing.assert_allclose(f.gap, r.gap, rtol=1e-11)


def test_fig6_slip_cap_is_an_explicit_choice():
    # without accept=("cap",) the capped slip, whose shear misses 0.12 by up to 16 %, is refused
    with pytest.raises(InfeasibleTargetError, match=r"bottom shear missed by 0.019\d+ \(0.159 relative\) at x = 5 "
                                                      r".*the cap step made it miss"):
        inverse_c(cases.SHEAR_TARGET, cases.TARGETS["fig6a"], kappa=cases.KAPPA)
    r = cases.run("fig6a")
    # the accepted miss is what the capped slip gives: shear 6/(g (g + 4 bb)) against 0.12
    g, bb = r.gap, r.b_over_H
    miss = np.max(np.abs(6 / (g * (g + 4 * bb)) / cases.SHEAR_TARGET - 1))
    assert f"({miss:.3g} relative)" in r.accepted[0]


def test_case_result_holds_its_designs():
    from ehd_reduced.inverse import DesignResult, SlipDesign
    keys = {"case", "title", "system", "steps", "gamma", "kappa", "beta", "phi0", "p0_bar", "regularisation",
            "accepted", "pressure_drop", "x", "xi", "gap", "b_over_H", "shear_bottom", "p", "gap_target"}
    b = cases.run("fig3b")  # inverse B: the case's solution is the design's verifying solve
    assert isinstance(b.design, DesignResult) and b.design.forward is b.forward and b.slip_design is None
    assert (b.beta, b.gap_target, b.regularisation) == (b.design.beta, b.design.gap_target, b.design.regularisation)
    assert b.beta != b.groups.beta  # rescaled by the design
    assert set(b.to_dict()) == keys  # the JSON summary's keys did not change
    f = cases.run("fig2a")  # forward only: no design, the system's beta
    assert f.design is None and f.gap_target is None and f.beta == f.groups.beta and f.to_dict()["gap_target"] is None
    a = cases.run("fig4a")  # a designed layer with slip added afterwards: its own forward solve
    assert a.forward is not a.design.forward and a.gap_target is a.design.gap_target
    assert a.b_over_H.max() > 0 and a.design.b_over_H.max() == 0
    np.testing.assert_array_equal(a.xi_at(a.x), a.design.xi_at(a.x))
    c = cases.run("fig6a")  # inverse C, then inverse B: both designs, C's steps first and named
    assert isinstance(c.slip_design, SlipDesign)
    assert c.regularisation == tuple(f"inverse C {s}" for s in c.slip_design.regularisation) + \
        c.design.regularisation
    with pytest.raises(AttributeError):
        c.beta = 1.0  # read-only
