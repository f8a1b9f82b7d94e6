"""The load check of a device design: Lambda = (max p / G) x (max deflection / max height), the
group that the 3D reference's difference from the linear reduced layer follows (a linear layer
loaded on its deformed surface; measured 0.17-3.0 % of the max gap for Lambda 0.04-0.51 on three
devices). Its value is recomputed here from the design's own outputs (the inlet pressure is the
largest for these monotonic pressures; G = E / (2 (1 + nu)) written out)."""
import numpy as np
import pytest

pytest.importorskip("pint")

from ehd_reduced import device, device_design as dd  # noqa: E402
from pathlib import Path  # noqa: E402

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.mark.parametrize("name, E, nu, severity", [("paper-fig3b-table1.toml", 9.5e3, 0.46, "ok"),
                                                   ("my-device.toml", 5e3, 0.49, "warning")])
def test_the_load_level_is_the_design_s_own_and_warns_above_its_limit(name, E, nu, severity):
    dev = device.load(EXAMPLES / name)
    res = dd.design(dev, layer_model="winkler")  # the paper's layer: a closed-form design, fast
    load = [c for c in res.checks if c.name == "load"]
    assert len(load) == 1
    G = E / (2 * (1 + nu))
    defl = np.abs(res.height_m - dev.H).max()
    want = res.inlet_pressure_Pa / G * defl / np.abs(res.height_m).max()
    assert load[0].value == pytest.approx(want, rel=1e-9)
    assert load[0].severity == severity
    if severity == "warning":
        assert "load level" in load[0].message and "beyond the layer map's references" in load[0].message
        assert load[0].message in dd.design(dev, layer_model="winkler").record()["warnings"]
        assert res.layer_model["extrapolated"] is True and "load" in res.layer_model["extrapolated_in"]
        assert "beyond the layer map's references in" in res.layer_model["reason"]
    else:
        assert "extrapolated_in" not in res.layer_model
