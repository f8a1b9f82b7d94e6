"""The named choices are spelled once (ehd_reduced.names): every module's list is that tuple
itself, not a copy that could drift."""
import importlib

import pytest

from ehd_reduced import names

SAME = [("ehd_reduced.layer_models", "ENDS", "ENDS"), ("ehd_reduced.layer_models", "SIDES", "SIDES"),
        ("ehd_reduced.cli", "SYSTEMS", "SYSTEMS"),
        ("geo.scene", "SYSTEMS", "SYSTEMS"), ("geo.scene", "LEVELS", "LEVELS"), ("geo.scene", "LAYER_ENDS", "ENDS"),
        ("geo.scene", "LAYER_SIDES", "SIDES"), ("geo.scene", "FLUID_MODELS", "FLUID_MODELS"),
        ("geo.scene", "LAYER_SOLVERS", "LAYER_SOLVERS"), ("geo.scene", "COUPLINGS", "COUPLINGS"),
        ("geo.tags", "LAYER_ENDS", "ENDS"), ("geo.tags", "LAYER_SIDES", "SIDES"), ("geo.tags", "COUPLINGS", "COUPLINGS")]


@pytest.mark.parametrize("module, attr, name", SAME, ids=[f"{m}.{a}" for m, a, _ in SAME])
def test_each_list_is_the_one_in_names(module, attr, name):
    mod = pytest.importorskip(module) if module.startswith("geo") else importlib.import_module(module)
    assert getattr(mod, attr) is getattr(names, name)
