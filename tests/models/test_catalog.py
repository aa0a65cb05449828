"""The variant catalogue: one entry per row, each class found again by its class path."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

from hdril.models import catalog
from hdril.models.base import DynamicsModel
from hdril.models.variants import GruGru


@pytest.mark.parametrize("entry", [e for e in catalog.CATALOG if e.class_path], ids=str)
def test_every_class_path_imports_and_names_its_entry(entry: catalog.Entry) -> None:
    assert entry.class_path is not None
    module, _, name = entry.class_path.rpartition(".")
    cls = getattr(importlib.import_module(module), name)
    assert cls.variant == entry.name
    assert catalog.variant_of(cls) == entry.name


def test_table_2_order_labels_and_families() -> None:
    assert catalog.TABLE_2 == (
        "gru_gru", "res", "int", "resint", "gru_gru_multi", "res_multi", "int_multi",
        "resint_multi",
    )  # fmt: skip
    assert [catalog.label(n) for n in catalog.TABLE_2][:4] == ["GRU-GRU", "Res", "Int", "ResInt"]
    assert catalog.names("multi") == ("gru_gru_multi", "res_multi", "int_multi", "resint_multi")
    assert "hdr_il" not in catalog.trainable_names() and "ode" in catalog.trainable_names()
    assert catalog.combined_label(("resint_multi", "planner")) == "HDR-IL"
    assert catalog.combined_label(("res_multi", "planner")) is None
    assert "baseline" in catalog.FAMILIES
    assert {e.family for e in catalog.CATALOG} <= set(catalog.FAMILIES)
    assert len({e.name for e in catalog.CATALOG}) == len(catalog.CATALOG)
    assert catalog.is_reference("expert") and not catalog.is_reference("gru_gru")
    assert catalog.label("my_variant") == "my_variant"


def test_a_subclass_of_no_entry_keeps_its_parents_name() -> None:
    class MyModel(DynamicsModel):
        pass

    class TweakedGru(GruGru):
        pass

    class Named(GruGru):
        variant = "named"

    assert MyModel.variant == "dynamics" and TweakedGru.variant == "gru_gru"
    assert Named.variant == "named" and catalog.variant_of(Named) == "named"
    assert catalog.variant_of(object()) == "object"  # not a model: named after its class


def test_the_catalogue_does_not_import_torch() -> None:
    code = "import sys, hdril.models.catalog; sys.exit('torch' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
