"""The extended layer's results are the same as the code's before issue 19's cold-cost speed-up
(the layer's element matrices from reference tensors and its condensed banded Cholesky, the
cross-sections solved together, the span film's reused factorisation, the 3D layer's assembly
straight into its band): the numbers below were recorded with the code before (layer.py and
layer3d.py as at git cd6acca, unchanged to 7e4f483, which reproduces them to 2e-13 of the max
gap, 2.1e-10 with the span film, whose fixed point moves by that with OpenBLAS's threads) on
these settings. Held to 1e-8 of the max gap and of the pressure drop, and the error estimate
(the coarser mesh's solve, where it is made) to 1e-8 of max p; the code after differs from the
code before by at most 4.6e-10 (the span film), 1.5e-11 (the 3D layer) and 1.3e-12 (the
averaged film) of the max gap, and a change of nu by 1e-6 fails every assertion."""
import numpy as np
import pytest

from ehd_reduced import cases, params
from ehd_reduced.extended import solve_extended

XS = np.linspace(-5.0, 5.0, 11)
# (name, settings, pressure drop, error estimate or None (not made: estimate=False), gap at XS),
# from the code before the change
BEFORE = [
    ("fig3b_t2_W1_free_averaged", dict(case="fig3b", system="table2", width=1.0, sides="free"),
     39.52071473180412, 0.023475822466930474,
     [2.747409494112, 2.75719899252, 2.768481189247, 2.754070263301, 2.590464966593, 1.95882052813,
      1.270128854907, 1.083025195431, 1.054051352286, 1.050721075867, 0.952795369527]),
    ("fig3b_t2_W1_free_span",
     dict(case="fig3b", system="table2", width=1.0, sides="free", film="span", estimate=False),
     41.42153611154969, None,
     [2.842501038964, 2.831792253335, 2.836490947847, 2.812803309349, 2.626406086235, 1.952049796402,
      1.261228926978, 1.080385557987, 1.052715470287, 1.049966108464, 0.955552464792]),
    ("fig3b_t1_W01_free", dict(case="fig3b", system="table1", width=0.1, sides="free", estimate=False),
     39.71156646461815, None,
     [4.533876235164, 4.573279430141, 4.609581110175, 4.568062226297, 4.061197111832, 2.29997394954,
      1.269703740654, 1.082462653341, 1.053476570445, 1.049379582831, 1.032700269672]),
    ("fig3b_t2_W01_clamped_freeends",
     dict(case="fig3b", system="table2", width=0.1, sides="clamped", ends="free", estimate=False),
     43.29091123056193, None,
     [32.842044578887, 4.747356795257, 3.246128501717, 3.081824862949, 2.816199076465, 2.004069462717,
      1.268463323619, 1.08167638014, 1.052454975427, 1.047486668608, 1.817098153774]),
    ("fig3b_t1_W1_free_nu033",
     dict(case="fig3b", system="table1", width=1.0, sides="free", nu=0.33, estimate=False),
     44.527753819588014, None,
     [2.945832815334, 2.943784581478, 2.93992773673, 2.908949541728, 2.714466332059, 2.006690139234,
      1.277167687244, 1.084164881627, 1.054686827574, 1.05064473273, 1.046232561043]),
    ("fig6a_t2_W1_3d_small",
     dict(case="fig6a", system="table2", width=1.0, sides="free", layer_3d=(10, 2, 4), estimate=False),
     9.370422815464025, None,
     [3.022137076244, 3.008411187331, 2.969321777823, 2.862155174227, 2.57088573406, 1.958075974548,
      1.327083136599, 1.109176182098, 1.060343018, 1.05259883234, 1.040584414583]),
]


@pytest.mark.parametrize("name,kw,drop,est,gap", BEFORE, ids=[t[0] for t in BEFORE])
def test_the_same_results_as_the_code_before(name, kw, drop, est, gap):
    kw = dict(kw)
    system = kw.pop("system")
    c = cases.run(kw.pop("case"), system)
    nu = kw.pop("nu") if "nu" in kw else params.system(system).nu
    r = solve_extended(c.xi_at, c.b_over_H_at, gamma=c.gamma, kappa=c.kappa, phi0=c.phi0, p0_bar=c.p0_bar,
                       beta=c.beta, nu=nu, **kw)
    assert np.abs(r.gap_at(XS) - np.asarray(gap)).max() <= 1e-8 * r.gap.max(), name
    assert abs(r.pressure_drop - drop) <= 1e-8 * drop, name
    if est is not None:
        assert abs(r.error_estimate - est) <= 1e-8 * r.p.max(), name
