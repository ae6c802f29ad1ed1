"""Tangential contact models, by name (``DEMModel.tangential``).

``TANGENTIAL_MODELS.get(name)`` gives a :class:`TangentialModel`: the History
record it carries per contact slot (``.History``, ``.empty(shape, dtype)``) and
its ``.update``. Registered models:

* ``"thornton-yin"`` (default): Mindlin-Deresiewicz with Thornton & Yin (1991)
  loading/unloading/reloading history, the seed paper's law (thornton_yin.py);
* ``"mindlin-coulomb"``: no-slip Mindlin stiffness 8 G* a with a Coulomb cap
  (mindlin_coulomb.py); it carries only the spring force and the contact flag.

A new model is one file with a TangentialModel subclass and one registration.
"""
from ...registry import Registry
from .base import (MODE_NONE, TangentialModel, carry_to_tangent_plane,  # noqa: F401
                   coulomb_cap, empty_record, from_components, to_components)
from .mindlin_coulomb import MindlinCoulomb, MindlinCoulombHistory, mindlin_coulomb_update  # noqa: F401
from .thornton_yin import (MODE_LOADING, MODE_RELOADING, MODE_UNLOADING,  # noqa: F401
                           ThorntonYin, ThorntonYinHistory, thornton_yin_update)

TANGENTIAL_MODELS: Registry = Registry("tangential contact model")
TANGENTIAL_MODELS.register("thornton-yin", ThorntonYin)
TANGENTIAL_MODELS.register("mindlin-coulomb", MindlinCoulomb)


def empty_history(model: str, shape, dtype=None):
    """An all-zero ("no contact") History of the model named ``model``, leading shape ``shape``."""
    return TANGENTIAL_MODELS.get(model).empty(shape, dtype)


__all__ = [
    "TANGENTIAL_MODELS", "empty_history", "MODE_NONE", "TangentialModel",
    "carry_to_tangent_plane", "coulomb_cap", "empty_record", "to_components",
    "from_components", "MindlinCoulomb",
    "MindlinCoulombHistory", "mindlin_coulomb_update", "MODE_LOADING", "MODE_UNLOADING",
    "MODE_RELOADING", "ThorntonYin", "ThorntonYinHistory", "thornton_yin_update",
]
