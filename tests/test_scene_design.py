"""A scene's design (geo.scene.Scene.design: inverse B on the scene's case, with its custom
target or slip): a target that cannot be met is an error naming the scene file and the key,
never a silently wrong layer. Host only: geo.scene imports no dolfinx or gmsh."""
import numpy as np
import pytest

from ehd_reduced import InfeasibleTargetError, cases
from geo import scene as gscene


def _scene(tmp_path, name="fig3b", extra=""):
    path = tmp_path / "custom.toml"
    path.write_text(f'[case]\nname = "{name}"\nsystem = "table1"\n{extra}[geometry]\ndimension = 2\n')
    return path, gscene.load(path)


def test_infeasible_target_names_the_file_and_the_key(tmp_path):
    # a constant gap 0.5 needs suction everywhere; before, the design came back with beta = 2e5
    # (a 10 km layer) and a gap of 82.7
    path, s = _scene(tmp_path, extra='target = "0.5"\n')
    with pytest.raises(InfeasibleTargetError) as e:
        s.design()
    msg = str(e.value)
    assert msg.startswith(f"{path}: [case] target: target gap missed by 82.2")
    assert "the shift step made it miss" in msg and "needs suction" in msg
    assert e.value.step == "shift" and e.value.x == -5.0
    with pytest.raises(InfeasibleTargetError):  # and everything that needs the design
        s.beta


@pytest.mark.parametrize("extra, key, match", [
    ('target = "log(x)"\n', "target", "gap must be finite; got nan at x = -5"),
    ('target = "1 + 0*x"\n', "target", "gap at the outlet must differ from 1"),
    ('target = "-1 + 0*x"\n', "target", "gap must be > 0; got -1.0 at x = -5"),
    ('target = "1.3 - 0.05*(5 - x)"\n', "target", "missed by 0.20"),
    ('slip = "-1 + 0*x"\n', "slip", "b_over_H must be >= 0; got -1.0 at x = -5"),
    ('slip = "1/x"\n', "slip", "b_over_H must be finite; got inf at x = 0"),
    ('slip = "1e13 + 0*x"\n', "slip", r"b_over_H must be <= 1e\+12"),
])
def test_bad_target_or_slip_values_name_the_file_and_the_key(tmp_path, extra, key, match):
    path, s = _scene(tmp_path, extra=extra)
    with pytest.raises(ValueError, match=match) as e:
        s.design()
    assert str(e.value).startswith(f"{path}: [case] {key}: ")


def test_a_forward_case_with_a_custom_slip_needs_a_target(tmp_path):
    path, s = _scene(tmp_path, name="fig2a", extra='slip = "1 + 0*x"\n')
    with pytest.raises(ValueError, match=r": \[case\] target: is missing: case 'fig2a' is a forward case") as e:
        s.design()
    assert str(e.value).startswith(str(path))


def test_a_feasible_custom_target_is_designed_and_met(tmp_path):
    _, s = _scene(tmp_path, extra='target = "2 - tanh(x)"\n')
    d = s.design()
    np.testing.assert_allclose(d.gap, 2 - np.tanh(d.x), atol=1e-8)
    assert d.regularisation[0].startswith("scale") and d.accepted == ()


def test_fig6a_with_a_custom_target_keeps_the_cases_accepted_slip_cap(tmp_path):
    _, s = _scene(tmp_path, name="fig6a", extra='target = "2 - 0.95*tanh(x)"\n')
    d = s.design()
    assert d.regularisation[0].startswith("inverse C cap")
    assert d.accepted == cases.run("fig6a").accepted
    np.testing.assert_allclose(d.gap, 2 - 0.95 * np.tanh(d.x), atol=1e-8)
