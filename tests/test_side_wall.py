"""The side-wall coefficient c(b/h) (ehd_reduced.side_wall) against its closed forms; numpy only."""
import numpy as np
import pytest

from ehd_reduced.side_wall import C_NO_SLIP, side_wall_coefficient


def test_side_wall_coefficient():
    """c(0) is the classical wide-duct value (96/pi^5) sum_odd n^-5 = 0.3151 (flux factor
    1 - 0.630 h/w for the full width w = 2W); for b -> infinity the bottom is a symmetry
    plane of a duct of height 2h, so the deficit doubles, c -> 2 c(0); c grows with b/h."""
    classical = 96 / np.pi**5 * sum(n**-5.0 for n in range(1, 4001, 2))
    assert C_NO_SLIP == pytest.approx(classical, rel=1e-12)
    c = side_wall_coefficient([0.0, 0.1, 1.0, 10.0, 1e7])
    assert np.all(np.diff(c) > 0)
    assert c[-1] == pytest.approx(2 * classical, rel=1e-5)
    with pytest.raises(ValueError):
        side_wall_coefficient(-1.0)


def test_the_reduced_films_use_the_same_coefficient():
    from ehd_reduced import layer
    assert layer.C_SIDE_WALL == pytest.approx(C_NO_SLIP, rel=1e-9)
