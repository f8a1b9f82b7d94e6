"""The device-matrix benchmark's devices are device files the loader takes (or refuses for a
physical reason, a check, never for their syntax), and its flow rate gives the layer scale it
says (the designed layer of the base device is of the order of LAYER x length)."""
import pytest

pytest.importorskip("pint")

from ehd_reduced import device, device_design, device_matrix as m  # noqa: E402


@pytest.mark.parametrize("row", m._rows(quick=False), ids=m._name)
def test_every_row_is_a_device_file_or_a_physical_refusal(row):
    try:
        dev = device.loads(m.device_text(row), source="<row>")
    except device.DeviceCheckError as exc:  # outside the model's validity: named checks
        assert "outside the model's validity" in str(exc) or "deflection" in str(exc)
        return
    assert dev.length == pytest.approx(1e-3 * row["length_mm"]) and dev.H == pytest.approx(1e-6 * row["height_um"])


def test_the_flow_rate_gives_a_layer_of_the_stated_scale():
    dev = device.loads(m.device_text(dict(m.BASE)), source="<base>")
    res = device_design.design(dev)
    mean = float(res.thickness_m.mean()) / dev.length
    assert 0.2 * m.LAYER < mean < 5 * m.LAYER
