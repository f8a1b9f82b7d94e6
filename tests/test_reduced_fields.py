"""Closed-form fields: flux, boundary conditions, continuity."""
import numpy as np
import pytest
from scipy.integrate import simpson

from ehd_reduced import cases, solve
from ehd_reduced.fields import centreline, flow_field, solid_field


@pytest.fixture(scope="module")
def res():
    return solve(lambda x: 0.6 + 0.4 * np.cos(0.5 * x), lambda x: 3 * np.exp(-(x - 1) ** 2), gamma=2e-4,
                 kappa=0.2, phi0=8e-6, p0_bar=30.0)


def test_flux_is_one_everywhere(res):
    f = flow_field(res, nx=51, ny=201)
    flux = simpson(f["vx"], x=f["Y"], axis=0)
    np.testing.assert_allclose(flux, 1.0, rtol=1e-10)


def test_wall_conditions(res):
    f = flow_field(res, nx=51, ny=11)
    np.testing.assert_allclose(f["vx"][-1], 0.0, atol=1e-12)  # no slip at the layer
    bb = res.b_over_H_at(f["X"][0])
    np.testing.assert_allclose(f["vx"][0], bb * f["shear"][0], rtol=1e-12, atol=1e-14)  # Navier slip
    np.testing.assert_allclose(f["vy"][0], 0.0, atol=1e-14)  # no penetration at the bottom
    # kinematic condition at the moving wall: v_y = v_x g' = 0 there (finite differences, O(h^2))
    assert np.abs(f["vy"][-1]).max() < 1e-4 * np.abs(f["vy"]).max()


def test_continuity(res):
    f = flow_field(res, nx=51, ny=801)
    # dvy/dy (finite differences across each column, fine in y) against -dvx/dx
    dvy = np.gradient(f["vy"], axis=0) / np.gradient(f["Y"], axis=0)
    np.testing.assert_allclose(dvy[2:-2], -f["ext"][2:-2], atol=1e-3 * np.abs(f["ext"]).max())


def test_bottom_shear_and_centreline(res):
    # the wall shear against differentiating the velocity profile across the gap (not the same
    # formula twice): one-sided fourth-order difference of v_x at y = 0 (v_x is a parabola in y)
    f = flow_field(res, nx=201, ny=4001)
    dy = f["Y"][1] - f["Y"][0]
    v = f["vx"]
    dvdy = (-25 * v[0] + 48 * v[1] - 36 * v[2] + 16 * v[3] - 3 * v[4]) / (12 * dy)
    np.testing.assert_allclose(centreline(res, x=f["X"][0])["shear_bottom"], dvdy, rtol=1e-8)
    np.testing.assert_allclose(res.shear_bottom[::5], dvdy, rtol=1e-8)
    c = centreline(res)
    g = res.gap
    # centre-line velocity bounded by the no-slip maximum 1.5/g and the plug limit 1/g
    assert np.all(c["vx"] > 0.99 / g) and np.all(c["vx"] <= 1.5 / g + 1e-12)


def test_solid_displacement_ratio(res):
    beta = 0.05
    s = solid_field(res, beta=beta, nx=11, neta=5)
    np.testing.assert_allclose(s["ratio"][-1], 0.0)  # clamped at the platform
    # kinematics: the interface moves up by exactly the gap's change. u_ybar*/Delta* at eta = 0
    # times Delta* = beta L xi is the displacement (m); the gap changes by (g - 1) H = (g - 1) gamma L
    x = s["X"][0]
    moved = s["ratio"][0] * beta * res.xi_at(x)  # in units of L
    np.testing.assert_allclose(moved, (res.gap_at(x) - 1) * res.gamma, rtol=1e-10)
    # and linearly in between (a uniform strain through the thickness)
    np.testing.assert_allclose(s["ratio"][2], 0.5 * s["ratio"][0], rtol=1e-12)


def test_rigid_uniform_centreline_velocity_is_poiseuille():
    r = solve(1.0, 0.0, gamma=2e-4, kappa=0.2, phi0=1e-20, p0_bar=0.0)
    c = centreline(r)
    np.testing.assert_allclose(c["vx"], 1.5, rtol=1e-9)
    np.testing.assert_allclose(c["ext"], 0.0, atol=1e-8)


def test_fig4b_extensional_rate_changes_sign_at_the_throat():
    r = cases.run("fig4b")
    c = centreline(r.forward)
    i = np.argmin(r.gap)
    assert c["ext"][i - 50] > 0 > c["ext"][i + 50]  # accelerating into the throat, decelerating after
