"""ehd_reduced.robustness: the height of a designed layer with E, nu, the flow rate and the
thickness off by stated amounts, checked against the Winkler layer's closed form in the
small-deflection limit and an independent finite difference of the paper's forward solve
(built from params.System, not from the device), for symmetry of the +- perturbations, for a
zero perturbation and a flow-rate multiple of 1 (the design's height), for the sign of a
thickness offset, in the result's own model (a 3D-layer prediction: E changes its solve), and for
its refusals."""
import json
import math

import numpy as np
import pytest

pytest.importorskip("pint")

from ehd_reduced import device, device_design, forward, params, robustness  # noqa: E402

H_M = 50e-6


def _slit(rise_in, rise_out, E="20 kPa"):
    """A 20 mm slit whose target height falls from H (1 + rise_in) to H (1 + rise_out)."""
    mid, half = (rise_in + rise_out) / 2, (rise_in - rise_out) / 2
    return device.from_dict({
        "channel": {"length": "20 mm", "height": "50 um", "width": "inf"},
        "layer": {"E": E, "nu": 0.45},
        "fluid": {"viscosity": "1 mPa s", "density": "1000 kg/m^3", "flow_rate": "1e-6 m^2/s"},
        "outlet": {"pressure": "auto"},
        "target": {"height": f"50 um * (1 + {mid!r} - {half!r} * tanh((x - 10 mm) / 2 mm))"}})


@pytest.fixture(scope="module")
def moderate():
    """A Winkler design whose height rises 10-30 % above H (a pressure-coupled deflection)."""
    return device_design.design(_slit(0.3, 0.1), layer_model="winkler")


def _only(name, amount, **kw):
    """The amounts with one parameter perturbed (the others zero, no other flow rates)."""
    a = dict(E=0.0, nu=0.0, flow_rate=0.0, thickness_m=0.0, flow_rates=())
    a.update({name: amount}, **kw)
    return a


def _pm(rob, name):
    e = rob["parameters"][name]
    return 1e-6 * np.array(e["minus"]["height_um"]), 1e-6 * np.array(e["plus"]["height_um"])


def _independent(res, E):
    """The paper's forward solve of the designed layer at Young's modulus E, set up from a
    params.System (phi0, the pressure scale) and not from the device or the module."""
    dev = res.device
    t = res.thickness_m
    s = params.System(L=dev.L, H=dev.H, Delta_max=float(t.max()), E=E, nu=dev.nu, mu=dev.mu, rho=dev.rho, Q=dev.q,
                      kappa=dev.kappa)
    g = s.dimensionless()
    x = dev.x_model(res.x_m)
    r = forward.solve(t / t.max(), 0.0, gamma=g.gamma, kappa=g.kappa, phi0=g.phi0,
                      p0_bar=res.outlet_pressure_Pa / s.pressure_scale, x=x)
    return np.asarray(r.gap) * dev.H


def test_E_against_the_winkler_closed_form_in_the_small_deflection_limit():
    # Winkler: h - H = Delta p / M with M proportional to E; at fixed p, dh/dE = -(h - H)/E, so
    # the two-sided change over 2 eps tends to -(h - H) as the deflection (and with it the change of
    # the pressure) vanishes: the misfit is O(deflection / H)
    misfit = []
    for rise in (2e-3, 1e-3):
        res = device_design.design(_slit(rise, rise / 2, E="20 kPa"), layer_model="winkler")
        d = res.height_m - H_M
        rob = robustness.sensitivity(res, **_only("E", 0.01))
        lo, hi = _pm(rob, "E")
        D = (hi - lo) / (2 * 0.01)
        misfit.append(np.abs(D + d).max() / np.abs(d).max())
        assert misfit[-1] <= 3 * rise  # measured 2.2 x rise
    assert misfit[1] <= 0.6 * misfit[0]  # halves with the deflection


def test_E_against_an_independent_finite_difference_and_symmetric_to_second_order(moderate):
    res = moderate
    E0 = res.device.E
    d = res.height_m - H_M
    scale = np.abs(d).max()
    # the independent derivative: a two-sided difference of the paper's forward solve, eps = 1e-4
    h_hi, h_lo = _independent(res, E0 * (1 + 1e-4)), _independent(res, E0 * (1 - 1e-4))
    deriv = (h_hi - h_lo) / 2e-4
    assert np.abs(deriv + d).max() > 0.05 * scale  # the pressure coupling matters here
    one_sided, two_sided, sym = [], [], []
    for eps in (0.04, 0.02, 0.01):
        rob = robustness.sensitivity(res, **_only("E", eps))
        lo, hi = _pm(rob, "E")
        # the + and - solves are the paper's forward solve at E (1 +- eps), applied as stated
        assert np.abs(hi - _independent(res, E0 * (1 + eps))).max() <= 1e-9 * scale
        assert np.abs(lo - _independent(res, E0 * (1 - eps))).max() <= 1e-9 * scale
        assert rob["parameters"]["E"]["plus"]["value"] == pytest.approx(E0 * (1 + eps), rel=1e-15)
        dp, dm = hi - res.height_m, lo - res.height_m
        one_sided.append(np.abs(dp / eps - deriv).max() / scale)
        two_sided.append(np.abs((dp - dm) / (2 * eps) - deriv).max() / scale)
        sym.append(np.abs(dp + dm).max() / scale)
    for k in (0, 1):
        assert 1.7 <= one_sided[k] / one_sided[k + 1] <= 2.3  # O(eps)
        assert 3.4 <= two_sided[k] / two_sided[k + 1] <= 4.6  # O(eps^2)
        assert 3.4 <= sym[k] / sym[k + 1] <= 4.6  # |dh+ + dh-| = O(eps^2)
    assert two_sided[-1] <= 2e-3
    assert rob["parameters"]["E"]["plus"]["signed_change"] < 0 < rob["parameters"]["E"]["minus"]["signed_change"]


def test_a_zero_perturbation_gives_the_designs_height_exactly(moderate):
    res = moderate
    rob = robustness.sensitivity(res, E=0, nu=0, flow_rate=0, thickness_m=0, flow_rates=(1.0,), samples=3)
    want = (1e6 * res.height_m).tolist()
    assert rob["height_um"] == want
    for e in rob["parameters"].values():
        assert e["minus"]["height_um"] == want and e["plus"]["height_um"] == want and e["max_change"] == 0.0
    assert rob["combined"]["lower_um"] == want == rob["combined"]["upper_um"]
    assert rob["flow_rates"][0]["height_um"] == want
    assert rob["solves"] == 1 and rob["nominal_residual"] <= 1e-8
    json.dumps(rob, allow_nan=False)


def test_a_flow_rate_multiple_of_one_is_the_design(moderate):
    res = moderate
    rob = robustness.sensitivity(res, **_only("E", 0.0, flow_rates=(1.0, 1.0 + 1e-6, 1.5)))
    f1, f1e, f15 = rob["flow_rates"]
    assert f1["height_um"] == (1e6 * res.height_m).tolist()
    assert f1["flow_rate"] == res.device.flow_rate
    # the nominal solve of the module (q and the outlet pressure as designed) is the design's height
    s = robustness._Solver(res)
    h = s.height(res.device.E, res.device.nu, 1.0, 0.0)
    assert np.abs(h - res.height_m).max() <= 1e-8 * res.height_m.max()
    # a multiple near 1 moves the height a little, 1.5 by much more
    assert 0 < f1e["max_change"] <= 1e-5
    assert f15["max_change"] > 1e4 * f1e["max_change"]
    assert f15["flow_rate"] == pytest.approx(1.5 * res.device.flow_rate, rel=1e-15)
    # the outlet pressure is held in Pa: the Winkler layer's outlet height (Delta p0 / M) is the design's
    assert 1e-6 * f15["height_um"][-1] == pytest.approx(res.height_m[-1], rel=1e-9)
    assert 1e-6 * f15["height_um"][0] > res.height_m[0]


def test_a_thicker_layer_deflects_more_where_the_pressure_is_positive(moderate):
    res = moderate
    assert res.outlet_pressure_Pa > 0  # the pressure falls to p0 > 0: positive everywhere
    rob = robustness.sensitivity(res, **_only("thickness_m", 20e-6))
    lo, hi = _pm(rob, "thickness_m")
    defl = res.height_m - H_M
    assert np.all(defl > 0)
    assert np.all(hi - H_M > defl) and np.all(lo - H_M < defl)
    # Winkler at the outlet (p = p0 held): the deflection is in proportion to the thickness
    t_out = res.thickness_m[-1]
    assert (hi[-1] - H_M) / defl[-1] == pytest.approx((t_out + 20e-6) / t_out, rel=1e-6)
    e = rob["parameters"]["thickness_m"]
    assert e["plus"]["value"] == 20e-6 and e["minus"]["value"] == -20e-6


def test_a_3d_layer_prediction_is_perturbed_in_its_own_model():
    # my-device (10 mm wide, clamped sides) with a given 2 mm layer, predicted: the auto model is the
    # 3D layer; E changes its solve, in that model, by about the 1/E of a linear layer
    import tomllib
    path = device_design.Path(__file__).resolve().parents[1] / "examples" / "my-device.toml"
    d = tomllib.loads(path.read_text())
    d["layer"].pop("outlet_thickness")
    d["layer"]["thickness"] = "2 mm"
    d.pop("target")
    d["outlet"]["pressure"] = "1.4 kPa"
    dev = device.from_dict(d, source=str(path))
    res = device_design.predict(dev)
    assert res.kind == "predict" and res.layer_model["model"] == "layer-3d"
    rob = robustness.sensitivity(res, **_only("E", 0.05))
    assert rob["model"] == "layer-3d" and rob["solves"] == 3 and rob["nominal_residual"] == 0.0
    lo, hi = _pm(rob, "E")
    d = res.height_m - dev.H
    assert np.all(hi <= res.height_m + 1e-12 * dev.H) and np.abs(hi - res.height_m).max() > 0.01 * np.abs(d).max()
    assert np.abs((hi - lo) / 0.1 + d).max() <= 0.5 * np.abs(d).max()


def test_nu_is_clipped_and_says_so(moderate):
    res = moderate
    rob = robustness.sensitivity(res, **_only("nu", 0.1))
    e = rob["parameters"]["nu"]
    assert e["plus"]["value"] == robustness.NU_MAX and e["minus"]["value"] == pytest.approx(0.35)
    assert "clipped" in e["note"]
    # a stiffer (less compressible) Winkler layer deflects less
    assert e["plus"]["signed_change"] < 0 < e["minus"]["signed_change"]


def test_the_combined_box_and_its_record(moderate):
    res = moderate
    rob = robustness.sensitivity(res, samples=5)
    c = rob["combined"]
    assert c["corners"] == 16 and c["samples"] == 5
    assert rob["solves"] == 1 + 8 + 16 + 5 + 4
    lower, upper = np.array(c["lower_um"]), np.array(c["upper_um"])
    assert np.all(lower <= upper) and c["max_change"] >= max(e["max_change"] for e in rob["parameters"].values())
    assert set(c["worst"]) == set(robustness.PARAMETERS)
    assert len(rob["summary"]) == 8 + 1 + 4 and "E -20 %" in rob["summary"][0]
    json.dumps(rob, allow_nan=False)
    again = robustness.sensitivity(res, samples=5)
    assert again["combined"] == c  # seeded


def test_plot_draws_a_panel(moderate):
    pytest.importorskip("matplotlib")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rob = robustness.sensitivity(res := moderate)
    fig, ax = plt.subplots()
    assert robustness.plot(ax, rob) is ax
    assert len(ax.lines) >= 1 + len(rob["flow_rates"]) and len(ax.collections) == 5
    assert ax.get_xlim()[1] >= 1e3 * res.x_m[-1] * 0.99
    fig2 = plt.figure()
    assert robustness.plot(fig2, rob) in fig2.axes
    plt.close("all")


@pytest.mark.parametrize("kw, words", [
    (dict(E=-0.1), ["E", "[0, 1)"]),
    (dict(E=1.0), ["E", "[0, 1)"]),
    (dict(E=math.nan), ["E", "[0, 1)"]),
    (dict(nu=-0.01), ["nu", "[0, 0.5)"]),
    (dict(nu=0.5), ["nu", "[0, 0.5)"]),
    (dict(flow_rate=1.2), ["flow_rate", "[0, 1)"]),
    (dict(flow_rate=float("inf")), ["flow_rate", "[0, 1)"]),
    (dict(thickness_m=-1e-6), ["thickness_m", "[0, inf)"]),
    (dict(thickness_m="20 um"), ["thickness_m", "[0, inf)"]),
    (dict(flow_rates=(0.5, 0.0)), ["flow_rates", "> 0"]),
    (dict(flow_rates=(-1.0,)), ["flow_rates", "> 0"]),
    (dict(flow_rates=(math.nan,)), ["flow_rates", "> 0"]),
    (dict(samples=-1), ["samples", ">= 0"]),
    (dict(samples=2.5), ["samples", ">= 0"]),
    (dict(thickness_m=1e-3), ["thickness_m", "would leave the layer", "mm", "thinnest"]),
])
def test_bad_amounts_are_refused_naming_the_argument_and_its_range(moderate, kw, words):
    with pytest.raises(ValueError) as exc:
        robustness.sensitivity(moderate, **kw)
    for w in words:
        assert w in str(exc.value)
