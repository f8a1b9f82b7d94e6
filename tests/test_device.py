"""Device files (ehd_reduced.device): the paper's systems and cases as device files give
params.system's groups and cases' targets to 1e-12 (and the same designs); the same device in
other units gives the same groups; the groups of tests/data/issue20-device.toml (the issue's device) computed by hand from
the paper's definitions; every refusal names the file, the key, the value and the expected
dimension or range; formulas are parsed by a whitelist, never eval'd; the checks and the record."""
import json
import math
from pathlib import Path

import numpy as np
import pint
import pytest

from ehd_reduced import cases, device, inverse_b, inverse_c, layer_models, params, solve
from ehd_reduced.device import DeviceCheckError, DeviceError

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
X = np.linspace(-5.0, 5.0, 1001)  # the model's x
REL = 1e-12

DATA = Path(__file__).resolve().parent / "data"
MY = (DATA / "issue20-device.toml").read_text()
SLIT = """
[channel]
length = "20 mm"
height = "50 um"
width = "inf"
[layer]
E = "120 kPa"
nu = 0.45
[fluid]
viscosity = "1 mPa s"
flow_rate = "1e-7 m^2/s"
[target]
height = "50 um * (2 - 0.95 * tanh((x - 10 mm) / 2 mm))"
"""


def dev(text, **kw):
    return device.loads(text, source="dev.toml", **kw)


def edit(text, section, key, value):
    """The device text with [section] key set to value (a TOML literal), or removed (None)."""
    out, in_sec, done = [], False, False
    for ln in text.splitlines():
        s = ln.strip()
        if s.startswith("["):
            if in_sec and not done and value is not None:
                out.append(f"{key} = {value}")
                done = True
            in_sec = s.split("]")[0].strip("[ ") == section
        elif in_sec and s.split("=")[0].strip() == key:
            done = True
            if value is not None:
                out.append(f"{key} = {value}")
            continue
        out.append(ln)
    if not done and value is not None:
        if not in_sec:
            out.append(f"[{section}]")
        out.append(f"{key} = {value}")
    return "\n".join(out) + "\n"


def refused(text, *parts, kind=DeviceError, **kw):
    with pytest.raises(kind) as exc:
        dev(text, **kw)
    msg = str(exc.value)
    assert msg.startswith("dev.toml"), msg
    for p in parts:
        assert p in msg, (p, msg)
    return msg


def close(a, b, rel=REL):
    return abs(a - b) <= rel * max(abs(a), abs(b))


# ------------------------------------------------------------------ the paper's devices
PAPER = {  # file: (system, case)
    "paper-fig3b-table1": ("table1", "fig3b"),
    "paper-fig3b-table2": ("table2", "fig3b"),
    "paper-fig6a-table1": ("table1", "fig6a"),
    "paper-fig6a-table2": ("table2", "fig6a"),
    "paper-fig2a-table1": ("table1", "fig2a"),
    "paper-fig3b-table1-wL": ("table1", "fig3b"),
}


@pytest.mark.parametrize("name", PAPER)
def test_paper_device_gives_the_paper_system_and_groups(name):
    d = device.load(EXAMPLES / f"{name}.toml")
    ref = params.system(PAPER[name][0])
    for f in ("L", "H", "Delta_max", "E", "nu", "mu", "rho", "Q", "kappa"):
        assert close(getattr(d.system, f), getattr(ref, f)), (f, getattr(d.system, f), getattr(ref, f))
    g, r = d.groups, ref.dimensionless()
    for f in ("gamma", "kappa", "beta", "phi0"):
        assert close(getattr(g, f), getattr(r, f)), f
    assert close(d.pressure_scale, ref.pressure_scale) and close(d.reduced_reynolds, ref.reynolds)
    assert close(d.M, ref.M) and d.kappa == cases.KAPPA
    assert not d.accepted and all(c.severity == "ok" for c in d.checks)


@pytest.mark.parametrize("name", [n for n in PAPER if PAPER[n][1] != "fig2a"])
def test_paper_device_target_is_the_case_target(name):
    d = device.load(EXAMPLES / f"{name}.toml")
    ref = cases.TARGETS[PAPER[name][1]](X)
    np.testing.assert_allclose(d.target_gap(X), ref, rtol=REL, atol=0)
    assert d.groups.p0_bar is None and d.p0 is None


def test_paper_fig3b_device_gives_the_paper_design():
    for name in ("paper-fig3b-table1", "paper-fig3b-table2"):
        d, g = device.load(EXAMPLES / f"{name}.toml"), None
        g = d.groups
        ref = cases.run("fig3b", PAPER[name][0])
        des = inverse_b(d.target_gap, d.slip_input, gamma=g.gamma, kappa=g.kappa, phi0=g.phi0, beta=g.beta, x=X)
        np.testing.assert_allclose(des.xi, ref.xi, rtol=REL, atol=REL)
        for f in ("beta", "phi0", "p0_bar"):
            assert close(getattr(des, f), getattr(ref, f)), f
        # the layer in metres: Delta = beta L xi; the outlet keeps the reference thickness
        assert close(des.beta * d.L * des.xi[-1], d.thickness_ref)


def test_paper_fig6a_device_gives_the_paper_slip_and_design():
    d = device.load(EXAMPLES / "paper-fig6a-table1.toml")
    g = d.groups
    np.testing.assert_allclose(d.shear_target(X), cases.SHEAR_TARGET, rtol=REL)
    ref = cases.run("fig6a", "table1")
    c = inverse_c(d.shear_target, d.target_gap, kappa=g.kappa, x=X, accept=("cap",))
    np.testing.assert_allclose(c.b_over_H, ref.b_over_H, rtol=1e-12, atol=1e-12 * ref.b_over_H.max())
    des = inverse_b(d.target_gap, c.b_over_H_at, gamma=g.gamma, kappa=g.kappa, phi0=g.phi0, beta=g.beta, x=X)
    np.testing.assert_allclose(des.xi, ref.xi, rtol=REL, atol=REL)
    assert close(des.beta, ref.beta) and close(des.p0_bar, ref.p0_bar)
    d2 = device.load(EXAMPLES / "paper-fig6a-table2.toml")
    np.testing.assert_allclose(d2.shear_target(X), cases.SHEAR_TARGET, rtol=REL)


def test_paper_fig2a_device_is_the_forward_case():
    d = device.load(EXAMPLES / "paper-fig2a-table1.toml")
    assert d.has_layer and not d.has_target
    assert close(d.groups.p0_bar, cases.P0_BAR_SLIP) and d.xi_input == 1.0
    np.testing.assert_allclose(d.xi(X), 1.0, rtol=0, atol=0)
    np.testing.assert_allclose(d.slip(X), cases.slip_fig2a(X), rtol=REL, atol=REL * 10)
    ref = cases.run("fig2a", "table1")
    g = d.groups
    f = solve(d.xi_input, d.slip, gamma=g.gamma, kappa=g.kappa, phi0=g.phi0, p0_bar=g.p0_bar, x=X)
    np.testing.assert_allclose(f.gap, ref.gap, rtol=1e-12)


def test_paper_wl_device_matches_its_scene():
    geo_scene = pytest.importorskip("geo.scene")
    s = geo_scene.load(ROOT / "scenes" / "fig3b-table1-wL.toml")
    d = device.load(EXAMPLES / "paper-fig3b-table1-wL.toml")
    assert close(d.W, s.W) and close(d.q, s.Q) and close(d.width_over_L, s.geometry.width)
    assert close(d.flow_rate, s.Q * 2 * s.W)  # the 3D inlet carries q 2W
    assert d.sides == s.boundary.layer_sides and d.ends == s.boundary.layer_ends
    layer = d.layer()
    assert (layer.width, layer.sides, layer.nu) == (pytest.approx(1.0, rel=REL), "free", 0.46)


# ------------------------------------------------------------------ your device, by hand
def test_my_device_groups_by_hand():
    d = device.load(DATA / "issue20-device.toml")
    # the inputs in SI
    length, H, w = 20e-3, 50e-6, 1e-3
    E, nu, mu, rho = 120e3, 0.49, 1e-3, 1000.0
    Q = 20e-9 / 60.0  # 20 uL/min in m^3/s
    # the paper's definitions (Table III), with L the half length, q per unit width of the full span
    L = length / 2
    q = Q / w
    kappa = 0.2
    gamma = H / L
    M = E * (1 - nu) / ((1 + nu) * (1 - 2 * nu))  # lambda + 2G
    Delta_ref = 0.02 * L  # default outlet thickness
    beta = Delta_ref / L
    phi0 = beta * kappa / gamma**3 * mu * q / (M * L**2)
    P = kappa / gamma**3 * mu * q / L**2
    re_reduced = gamma / kappa * rho * q / mu
    assert close(d.L, 0.01) and close(d.W, 0.5e-3) and close(d.q, 3.3333333333333335e-07)
    assert close(d.M, M) and close(d.q, q) and close(d.thickness_ref, 0.2e-3)
    g = d.groups
    assert close(g.gamma, gamma) and close(g.beta, beta) and close(g.phi0, phi0) and g.kappa == kappa
    assert close(g.phi0, 5.193899782135084e-08, rel=1e-9)  # the number, for the reader
    assert close(d.pressure_scale, P) and close(P, 16 / 3, rel=1e-9)
    assert close(d.reduced_reynolds, re_reduced) and close(re_reduced, 1 / 120, rel=1e-9)
    checks = {c.name: c for c in d.checks}
    assert close(checks["width"].value, 10.0) and checks["width"].severity == "ok"
    assert close(checks["slenderness"].value, H / (kappa * L))
    assert layer_models.check_width(d.width_over_L, g.gamma) == d.width_over_L  # the width rule holds (W = 10 H)
    # the model's x: x_hat = L (1 + kappa x) = 10 mm + 2 mm x, so the target is fig3b's gap
    np.testing.assert_allclose(d.target_gap(X), 2 - 0.95 * np.tanh(X), rtol=REL)
    np.testing.assert_allclose(d.x_inlet(X), 0.01 + 0.002 * X, rtol=REL)
    np.testing.assert_allclose(d.x_model(d.x_inlet(X)), X, atol=1e-12)
    np.testing.assert_allclose(d.target_height(np.array([0.0, 0.01, 0.02])),
                               50e-6 * (2 - 0.95 * np.tanh(np.array([-5.0, 0.0, 5.0]))), rtol=REL)
    assert d.sides == "clamped" and d.ends == "rollers" and d.min_thickness == pytest.approx(50e-6)
    assert d.max_thickness == pytest.approx(5e-3) and d.p0 is None


OTHER_UNITS = """
[channel]
length = "2 cm"
height = "0.05 mm"
width = "1000 um"
[layer]
G = "120 kPa / (2 * (1 + 0.49))"
K = "120 kPa / (3 * (1 - 2 * 0.49))"
sides = "clamped"
max_thickness = "0.5 cm"
min_thickness = "0.05 mm"
[fluid]
viscosity = "1 cP"
density = "1 g/cm^3"
flow_rate = "1.2 mL/h"
slip_length = "0 m"
[outlet]
pressure = "auto"
[target]
height = "0.05 mm * (2 - 0.95 * tanh((x / um - 10000) / 2000))"
"""


def test_same_device_in_other_units_gives_the_same_groups():
    a = device.load(DATA / "issue20-device.toml")
    b = dev(OTHER_UNITS)
    for f in ("L", "H", "W", "E", "nu", "M", "mu", "rho", "q", "thickness_ref"):
        assert close(getattr(a, f), getattr(b, f)), f
    for f in ("gamma", "kappa", "beta", "phi0"):
        assert close(getattr(a.groups, f), getattr(b.groups, f)), f
    np.testing.assert_allclose(a.target_gap(X), b.target_gap(X), rtol=REL)
    for x in (edit(MY, "layer", "E", '"0.12 MPa"'), edit(MY, "layer", "E", '"1.2e5 Pa"'),
              edit(MY, "fluid", "flow_rate", '"3.3333333333333335e-10 m^3/s"'),
              edit(MY, "fluid", "viscosity", '"0.001 Pa*s"'), edit(MY, "fluid", "viscosity", '"1e-3 kg/(m s)"'),
              edit(MY, "fluid", "viscosity", '"1 mPa*s"'), edit(MY, "channel", "length", '"0.02 m"'),
              edit(MY, "layer", "nu", '"49 percent"'), edit(MY, "layer", "nu", '"0.49"')):
        c = dev(x)
        for f in ("gamma", "beta", "phi0"):
            assert close(getattr(a.groups, f), getattr(c.groups, f)), (f, x)


def test_moduli_pairs_agree():
    E, nu = 120e3, 0.49
    G, K = E / (2 * (1 + nu)), E / (3 * (1 - 2 * nu))
    base = device.load(DATA / "issue20-device.toml")
    for pair in ({"E": '"120 kPa"', "G": f'"{G!r} Pa"'}, {"E": '"120 kPa"', "K": f'"{K!r} Pa"'},
                 {"nu": "0.49", "G": f'"{G!r} Pa"'}, {"nu": "0.49", "K": f'"{K!r} Pa"'},
                 {"G": f'"{G!r} Pa"', "K": f'"{K!r} Pa"'}):
        text = edit(edit(MY, "layer", "E", None), "layer", "nu", None)
        for k, v in pair.items():
            text = edit(text, "layer", k, v)
        d = dev(text)
        assert close(d.E, E, rel=1e-12) and close(d.nu, nu, rel=1e-12), pair
        assert close(d.M, base.M, rel=1e-11), pair


# ------------------------------------------------------------------ refusals
def test_wrong_dimension():
    refused(edit(MY, "layer", "E", '"5 mm"'), "[layer] E", "'5 mm'", "wrong dimension", "a length",
            "a pressure", "[mass] / [length] / [time] ** 2", "> 0 Pa")
    refused(edit(MY, "channel", "height", '"5 kPa"'), "[channel] height", "a length ([length])")
    refused(edit(MY, "fluid", "viscosity", '"1 mPa"'), "[fluid] viscosity", "[mass] / [length] / [time]")
    refused(edit(MY, "fluid", "density", '"1000 kg/m^2"'), "[fluid] density", "[mass] / [length] ** 3")
    refused(edit(MY, "outlet", "pressure", '"2 mm"'), "[outlet] pressure", "a pressure", '"auto"')


def test_number_without_unit():
    refused(edit(MY, "channel", "length", "20"), "[channel] length", "= 20", "a number without a unit",
            "a length ([length])", "e.g. \"20 mm\"")
    refused(edit(MY, "channel", "height", '"50"'), "[channel] height", "'50'", "a number without a unit")
    refused(edit(MY, "target", "height", '"2 - 0.95 * tanh(x / mm)"'), "[target] height", "dimensionless",
            "a length ([length])")
    refused(edit(MY, "fluid", "slip_length", "0"), "[fluid] slip_length", "a number without a unit")


@pytest.mark.parametrize("key,value,problem", [
    (("channel", "height"), '"0 um"', "out of range"),
    (("channel", "length"), '"-20 mm"', "out of range"),
    (("fluid", "viscosity"), '"-1 mPa s"', "out of range"),
    (("fluid", "flow_rate"), '"0 uL/min"', "out of range"),
    (("layer", "E"), '"nan kPa"', "not a finite number"),
    (("channel", "length"), '"inf mm"', "not a finite number"),
    (("channel", "length"), '"1e999 mm"', "not finite"),
    (("layer", "max_thickness"), '"0 mm"', "out of range"),
    (("fluid", "density"), "nan", "a number without a unit"),
])
def test_zero_negative_nan_inf(key, value, problem):
    refused(edit(MY, *key, value), f"[{key[0]}] {key[1]}", problem, "> 0")


def test_poisson_ratio_range():
    for v in ("0.5", "-0.1", "0.7", '"0.6"'):
        refused(edit(MY, "layer", "nu", v), "[layer] nu", "out of range", "in [0, 0.5)")
    refused(edit(MY, "layer", "nu", '"0.3 mm"'), "[layer] nu", "has a unit", "a number")
    # a pair of moduli that gives nu outside [0, 0.5)
    text = edit(edit(MY, "layer", "nu", None), "layer", "G", '"100 kPa"')
    refused(text, "[layer] E", "G = '100 kPa'", "nu = -0.4", "outside [0, 0.5)")
    refused(edit(MY, "layer", "G", '"40 kPa"'), "exactly two of E, nu, G, K", "E, nu, G")
    refused(edit(edit(MY, "layer", "E", None), "layer", "nu", None), "exactly two of E, nu, G, K", "none")


def test_unknown_section_and_key():
    refused(MY + "\n[pump]\nrate = \"1 uL/min\"\n", "unknown section [pump]", "[channel]", "[layer]", "[fluid]",
            "[outlet]", "[target]")
    refused(edit(MY, "channel", "diameter", '"1 mm"'), "[channel] diameter", "unknown key 'diameter'",
            "length, height, width")
    refused(edit(MY, "layer", "thikness", '"1 mm"'), "unknown key 'thikness'", "outlet_thickness", "max_slope")
    refused(edit(MY, "channel", "length", None), "[channel] length", "is required", "a length")
    refused("\n".join(ln for ln in MY.splitlines() if not ln.startswith("[fluid]")), "[fluid]")


def test_target_must_be_a_length_of_x_alone():
    refused(edit(MY, "target", "height", '"50 um * tanh(y / mm)"'), "[target] height", "unknown name 'y'",
            "the variable x")
    refused(edit(MY, "target", "height", '"50 um * (2 - tanh(z))"'), "unknown name 'z'")
    refused(edit(MY, "target", "height", '"x * x"'), "wrong dimension", "[length] ** 2", "a length ([length])")
    refused(edit(MY, "target", "height", '"50 um * tanh(x)"'), "the argument of tanh must be dimensionless",
            "a length ([length])")
    refused(edit(MY, "target", "height", '"50 um + x / mm"'), "cannot add a length ([length]) and a number")
    refused(edit(MY, "target", "height", '"50 um * (1 - x / 15 mm)"'), "[target] height", "out of range at x = ",
            "mm", "> 0 m everywhere on the channel")
    refused(edit(MY, "target", "height", '"50 um * (2 - tanh(s / 0.2))"'), "s = second")
    refused(edit(MY, "target", "height", '"50 um * 1 mm / (x - 10 mm)"'), "not finite at x = 10 mm")
    refused(edit(MY, "target", None, None).replace("[target]", "[target]\nbottom_shear_rate = \"1 1/s\"")
            .replace('height = "50 um * (2 - 0.95 * tanh((x - 10 mm) / 2 mm))"', ""), "give the target height")


@pytest.mark.parametrize("text", [
    "__import__('os').system('true')", "x.__class__", "[x for x in (1,)]", "lambda: 1", "x if x else x",
    "open('f')", "(1 mm).real", "2 mm; 3", "x @ x", "x % 2", "x // 2", "{1: 2}", "'a'", "1 < 2",
    "tanh(x, x)", "min(1 mm)", "sin(x=1)", "10 mm ** x", "x ** x",
])
def test_formulas_outside_the_whitelist_are_refused(text):
    refused(edit(MY, "target", "height", json.dumps(text)), "[target] height")


def test_formula_too_long():
    refused(edit(MY, "target", "height", json.dumps("50 um" + " + 0 um" * 100)), "longer than 500")


def test_x_only_in_formulas():
    refused(edit(MY, "layer", "E", '"120 kPa * x / mm"'), "[layer] E", "x is allowed only in a formula")


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_target_csv(tmp_path):
    xs = np.linspace(0, 20, 201)
    h = 50 * (2 - 0.95 * np.tanh((xs - 10) / 2))
    _write(tmp_path, "t.csv", "x_mm,height_um\n" + "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(xs, h)))
    text = MY.replace('height = "50 um * (2 - 0.95 * tanh((x - 10 mm) / 2 mm))"', 'csv = "t.csv"')
    d = device.loads(text, source="dev.toml", base_dir=tmp_path)
    np.testing.assert_allclose(d.target_gap(X), 2 - 0.95 * np.tanh(X), rtol=2e-4)
    np.testing.assert_allclose(d.target_height(xs * 1e-3), h * 1e-6, rtol=1e-12)
    rec = {(e["section"], e["key"]): e for e in d.inputs}
    assert rec[("target", "csv")]["points"] == 201
    # the same points in other units
    rows = "".join(f"{float(1e3 * a)!r},{float(1e-3 * b)!r}\n" for a, b in zip(xs, h))
    _write(tmp_path, "t2.csv", "x_um,height_mm\n" + rows)
    d2 = device.loads(text.replace("t.csv", "t2.csv"), source="dev.toml", base_dir=tmp_path)
    np.testing.assert_allclose(d2.target_gap(X), d.target_gap(X), rtol=1e-12)


@pytest.mark.parametrize("body,problem", [
    ("x,h\n0,60\n20,55\n", "the first line must be the header x_mm,height_um"),
    ("x_mm,height_um,z\n0,60,1\n20,55,1\n", "the first line must be the header"),
    ("x_mm,height_kPa\n0,60\n20,55\n", "height needs a length unit"),
    ("x_mm,height_um\n0,60\n10,58\n10,57\n20,55\n", "line 4: x must increase strictly"),
    ("x_mm,height_um\n0,60\n12,58\n11,57\n20,55\n", "x must increase strictly"),
    ("x_mm,height_um\n0,60\n10,55\n", "x must cover the channel from the inlet, 0, to the outlet, 20 mm"),
    ("x_mm,height_um\n-10,60\n10,55\n", "x is measured from the inlet"),
    ("x_mm,height_um\n0,60\n10,abc\n20,55\n", "line 3: expected two numbers"),
    ("x_mm,height_um\n0,60\n10,-5\n20,55\n", "line 3: height must be > 0"),
    ("x_mm,height_um\n0,60\n10,nan\n20,55\n", "line 3: not finite"),
    ("x_mm,height_um\n0,60\n", "at least 2 points"),
    ("", "empty"),
])
def test_bad_csv(tmp_path, body, problem):
    _write(tmp_path, "t.csv", body)
    text = MY.replace('height = "50 um * (2 - 0.95 * tanh((x - 10 mm) / 2 mm))"', 'csv = "t.csv"')
    with pytest.raises(DeviceError) as exc:
        device.loads(text, source="dev.toml", base_dir=tmp_path)
    msg = str(exc.value)
    assert "[target] csv = 't.csv'" in msg and problem in msg, msg


def test_missing_csv(tmp_path):
    text = MY.replace('height = "50 um * (2 - 0.95 * tanh((x - 10 mm) / 2 mm))"', 'csv = "nope.csv"')
    with pytest.raises(DeviceError, match=r"\[target\] csv = 'nope.csv'.*cannot read"):
        device.loads(text, source="dev.toml", base_dir=tmp_path)


def test_flow_rate_per_width_only_for_the_slit():
    refused(edit(MY, "fluid", "flow_rate", '"1e-7 m^2/s"'), "[fluid] flow_rate", "per unit width",
            "total flow rate", "[length] ** 3 / [time]")
    refused(edit(SLIT, "fluid", "flow_rate", '"20 uL/min"'), "[fluid] flow_rate", "the slit",
            "[length] ** 2 / [time]")
    d = dev(SLIT)
    assert d.slit and d.q == pytest.approx(1e-7) and d.W == math.inf and d.width_over_L == math.inf


def test_combinations_that_do_not_go_together():
    refused(edit(SLIT, "layer", "sides", '"clamped"'), "[layer] sides", "the 2D slit")
    refused(edit(MY, "layer", "sides", '"glued"'), "[layer] sides", "one of 'free', 'clamped', 'rollers'")
    refused(edit(MY, "layer", "ends", '"glued"'), "[layer] ends", "one of 'rollers', 'free', 'clamped'")
    refused(edit(MY, "layer", "thickness", '"1 mm"'), "[outlet] pressure = \"auto\"", "needs the outlet pressure")
    refused(edit(MY, "layer", "min_thickness", '"6 mm"'), "[layer] min_thickness", "below max_thickness")
    refused(edit(MY, "layer", "outlet_thickness", '"6 mm"'), "[layer] outlet_thickness", "max_thickness = '5 mm'")
    refused(edit(edit(MY, "layer", "outlet_thickness", '"1 mm"'), "outlet", "pressure", '"2 kPa"'),
            "outlet_thickness goes with [outlet] pressure = \"auto\"")
    refused(edit(MY, "target", "bottom_shear_rate", '"1 1/s"').replace('slip_length = "0 um"',
                                                                       'slip_length = "1 um"'),
            "bottom_shear_rate", "leave [fluid] slip_length")
    no_target = MY.split("[target]")[0]
    refused(no_target, "nothing to do", "[layer] thickness")
    refused(edit(MY, "channel", "height", '"15 mm"'), "[channel] height", "less than half the length")
    refused(edit(MY, "outlet", "pressure", '"-2 kPa"'), "[outlet] pressure", "outlet layer would be negative")
    refused("[channel\nlength = 1", "not valid TOML")


def test_overrides(tmp_path):
    xs = np.linspace(0, 20, 11)
    rows = "".join(f"{float(a)!r},{float(0.5 + 0.01 * a)!r}\n" for a in xs)
    _write(tmp_path, "layer.csv", "x_mm,thickness_mm\n" + rows)
    d = device.loads(MY, source="dev.toml", overrides={"layer.thickness_csv": str(tmp_path / "layer.csv"),
                                                       "outlet.pressure": "2 kPa"})
    assert d.has_layer and d.has_target and d.p0 == pytest.approx(2000.0)
    assert close(d.thickness_ref, 0.7e-3) and close(float(d.xi(np.array([5.0]))[0]), 1.0)
    assert d.groups.p0_bar == pytest.approx(2000.0 / d.pressure_scale, rel=REL)
    with pytest.raises(DeviceError, match=r"override 'layer.thick'"):
        device.loads(MY, overrides={"layer.thick": "1 mm"})
    with pytest.raises(DeviceError, match=r"\[layer\] E \(given as an override\) = '5 mm'"):
        device.loads(MY, overrides={"layer.E": "5 mm"})
    d = device.loads(MY, overrides={"fluid.slip_length": None})
    assert d.slip_input == 0.0


# ------------------------------------------------------------------ formulas
def test_quantity_binds_before_division_and_units_combine():
    d = dev(edit(MY, "target", "height", '"110 um + 10 um * (x - 10 mm) / 2 mm"'))
    np.testing.assert_allclose(d.target_height(np.array([0.0, 0.01, 0.02])), [60e-6, 110e-6, 160e-6], rtol=1e-12)
    for text, si in (('"1000 kg/m^3"', 1000.0), ('"1 g / cm**3"', 1000.0), ('"1e3 kg m^-3"', 1000.0),
                     ('"1 kg/(m**3) * 1000"', None), ('"2 * 500 kg/m**3"', 1000.0)):
        if si is None:
            continue
        assert dev(edit(MY, "fluid", "density", text)).rho == pytest.approx(si, rel=1e-12), text
    d = dev(edit(MY, "target", "bottom_shear_rate", '"0.75 1/s"'))
    assert float(d.bottom_shear_rate(np.array([0.0]))[0]) == pytest.approx(0.75)
    for text in ('"0.75 s^-1"', '"0.75 / s"', '"0.75 Hz"', '"0.75 s**(-1)"', '"45 1/min"'):
        d = dev(edit(MY, "target", "bottom_shear_rate", text))
        assert float(d.bottom_shear_rate(np.array([0.0]))[0]) == pytest.approx(0.75, rel=1e-12), text
    d = dev(edit(MY, "target", "height", '"max(55 um, min(150 um, 100 um - x * 3e-3))"'))
    np.testing.assert_allclose(d.target_height(np.array([0.0, 0.01, 0.02])), [100e-6, 70e-6, 55e-6], rtol=1e-12)
    d = dev(edit(MY, "target", "height", '"sqrt(3600 um^2) + abs(x - 10 mm) / 1000 + 0 * pi * e"'))
    np.testing.assert_allclose(d.target_height(np.array([0.0, 0.01])), [70e-6, 60e-6], rtol=1e-12)


def test_unit_evaluation_and_si_evaluation_agree():
    texts = ["50 um * (2 - 0.95 * tanh((x - 10 mm) / 2 mm))", "1 um * exp(x / 5 mm) + 0.1 mm",
             "(x / 1 cm)^2 * 10 um + 60 um", "60 um * (1.5 + sin(2 * pi * x / 20 mm) * cos(x / 1 inch))",
             "70 um - 10 um * arctan(x / mm - 10) + 0.01 * sqrt(x * 1 um)"]
    grid = np.linspace(0, 0.02, 101)
    for t in texts:
        e = device._Expr(t, allow_x=True)
        a = e.eval_units(grid).to("m").magnitude
        np.testing.assert_allclose(e.eval_si(grid), a, rtol=1e-13)


def test_schema_rows():
    rows = device.schema()
    keys = {(r["section"], r["key"]) for r in rows}
    for k in [("channel", "length"), ("channel", "height"), ("channel", "width"), ("layer", "E"), ("layer", "nu"),
              ("layer", "sides"), ("layer", "ends"), ("layer", "max_thickness"), ("layer", "min_thickness"),
              ("layer", "max_slope"), ("layer", "thickness"), ("fluid", "viscosity"), ("fluid", "density"),
              ("fluid", "flow_rate"), ("fluid", "slip_length"), ("outlet", "pressure"), ("target", "height"),
              ("target", "csv")]:
        assert k in keys, k
    ureg = device.registry()
    for r, k in zip(rows, device.SCHEMA):
        assert r["meaning"] and r["range"] and set(r) >= {"section", "key", "dimension", "default", "range",
                                                           "meaning"}
        if r["dimension"]:
            # the dimension text is pint's own for the key's SI unit
            si = ureg.Quantity(1.0, device._PINT_SI[r["dimension"]])
            assert str(si.dimensionality) == r["dimension"]
        if r["default"] is not None and r["dimension"] and r["key"] != "outlet_thickness":
            assert r["default"] in ("auto",) or device._Expr(r["default"], allow_x=True)
    nu = next(r for r in rows if r["key"] == "nu")
    assert nu["range"] == "in [0, 0.5)"
    assert "| `[channel] length` | [length] | required |" in device.schema_markdown()
    # the example of every quantity key parses to its dimension
    for k in device.SCHEMA:
        if k.kind in ("quantity", "formula") and k.example:
            v = device._Expr(k.example, allow_x=True).eval_units(np.array([0.01]))
            assert isinstance(v, pint.Quantity) and v.dimensionality == device._dims(k.dimension), k.name


# ------------------------------------------------------------------ checks
def test_checks_and_accept():
    narrow = edit(MY, "channel", "width", '"0.5 mm"')  # W = 0.25 mm = 5 H
    msg = refused(narrow, "outside the model's validity", "width", "W / H = 5 < 10", "widen the channel",
                  "accept=('width',)", kind=DeviceCheckError)
    assert "1 mm" in msg
    d = dev(narrow, accept=("width",))
    c = {c.name: c for c in d.checks}["width"]
    assert c.accepted and c.severity == "error" and c.value == pytest.approx(5.0) and c.limit == 10.0
    assert d.accepted == ("width",) and c in d.warnings
    with pytest.raises(DeviceError, match="unknown check 'widht'"):
        dev(MY, accept=("widht",))
    # inertia: 1000 times the flow rate
    fast = edit(MY, "fluid", "flow_rate", '"20 mL/min"')
    refused(fast, "reynolds", "reduced Reynolds number 8.33 > 1", "lower the flow rate", kind=DeviceCheckError)
    d = dev(edit(MY, "fluid", "flow_rate", '"300 uL/min"'))
    assert {c.name: c.severity for c in d.checks}["reynolds"] == "warning"
    # a short, tall channel
    short = edit(edit(MY, "channel", "length", '"2 mm"'), "channel", "height", '"100 um"')
    short = edit(edit(short, "channel", "width", '"4 mm"'), "target", "height", '"150 um"')
    refused(short, "slenderness", "H / x_c = 0.5 > 0.3", "lengthen the channel", kind=DeviceCheckError)
    d = dev(edit(short, "channel", "height", '"40 um"'))
    assert {c.name: c.severity for c in d.checks}["slenderness"] == "warning"
    # a target below H needs suction, named in mm
    refused(edit(MY, "target", "height", '"50 um * (1.2 - 0.4 * x / 20 mm)"'), "target_below_height",
            "0.8 H at x = 20 mm", "needs suction", kind=DeviceCheckError)
    # a steep target
    refused(edit(MY, "target", "height", '"50 um * (2 - 0.95 * tanh((x - 10 mm) / 0.1 mm))"'), "target_slope",
            "at x = 10 mm", kind=DeviceCheckError)
    # a given outlet pressure implies the outlet thickness, against the bounds
    p = edit(MY, "outlet", "pressure", '"2 Pa"')
    refused(p, "outlet_thickness", "above max_thickness = 5 mm", kind=DeviceCheckError)
    d = dev(edit(MY, "outlet", "pressure", '"2 kPa"'))
    g_out = 2 - 0.95 * math.tanh(5.0)
    assert close(d.thickness_ref, d.M * d.H * (g_out - 1) / 2000.0)
    assert {c.name: c.severity for c in d.checks}["outlet_thickness"] == "ok"
    # large slip is a warning
    d = dev(edit(MY, "fluid", "slip_length", '"1 mm"'))
    assert {c.name: c.severity for c in d.checks}["slip"] == "warning"


def test_given_layer_against_bounds_is_a_warning():
    text = edit(edit(MY, "layer", "thickness", '"6 mm - x / 10"'), "outlet", "pressure", '"2 kPa"')
    d = dev(text.split("[target]")[0])
    c = {c.name: c for c in d.checks}["layer_bounds"]
    assert c.severity == "warning" and "6 mm at x = 0 mm, above max_thickness = 5 mm" in c.message
    assert close(d.thickness_ref, 6e-3) and d.xi(np.array([-5.0]))[0] == pytest.approx(1.0)
    assert d.kind == "predict" and d.record()["kind"] == "predict"
    assert device.load(DATA / "issue20-device.toml").kind == "design"


def test_record_is_json_and_holds_every_input():
    d = device.load(DATA / "issue20-device.toml")
    rec = d.record()
    text = json.dumps(rec, allow_nan=False)
    back = json.loads(text)
    assert back["inputs"]["channel"]["length"] == {"as_written": "20 mm", "default": False, "si": 0.02, "unit": "m"}
    assert back["inputs"]["fluid"]["flow_rate"]["si"] == pytest.approx(20e-9 / 60, rel=1e-12)
    assert back["inputs"]["layer"]["outlet_thickness"]["default"] is True
    assert back["inputs"]["target"]["height"]["formula"] is True
    assert back["groups"]["phi0"] == d.groups.phi0 and back["groups"]["p0_bar"] is None
    assert back["derived"]["q_m2_per_s"] == d.q and back["kind"] == "design"
    assert {c["name"] for c in back["checks"]} >= {"reynolds", "slenderness", "width", "target_slope"}
    slit = dev(SLIT).record()
    json.dumps(slit, allow_nan=False)
    assert slit["groups"]["width"] == "inf"


def test_the_module_never_evals():
    import ast as _ast
    tree = _ast.parse((ROOT / "ehd_reduced" / "device.py").read_text())
    called = {n.func.id for n in _ast.walk(tree) if isinstance(n, _ast.Call) and isinstance(n.func, _ast.Name)}
    assert not called & {"eval", "exec", "compile", "__import__"}
