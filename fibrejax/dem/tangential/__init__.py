"""Tangential contact models, by name (``DEMModel.tangential``).

``TANGENTIAL_MODELS.get(name)`` gives a :class:`TangentialModel`: the constants it
owns (``.Params``, ``dem.tangential_constants``), the History record it carries per
contact slot (``.History``, ``.empty(shape, dtype)``) and its ``.update``. Registered
models:

* ``"thornton-yin"`` (the default, :data:`fibrejax.defaults.TANGENTIAL_MODEL`):
  Mindlin-Deresiewicz with Thornton & Yin (1991)
  loading/unloading/reloading history, the seed paper's law (thornton_yin.py);
* ``"mindlin-coulomb"``: no-slip Mindlin stiffness 8 G* a with a Coulomb cap
  (mindlin_coulomb.py); it carries only the spring force and the contact flag.

A new model is one file with a TangentialModel subclass and one registration.
"""
from ... import defaults
from ...registry import Registry
from .base import (MODE_NONE, TangentialModel, carry_to_tangent_plane,  # noqa: F401
                   coulomb_cap, empty_record, from_components, to_components)
from .mindlin_coulomb import (MindlinCoulomb, MindlinCoulombHistory,  # noqa: F401
                              MindlinCoulombParams, mindlin_coulomb_update)
from .thornton_yin import (MODE_LOADING, MODE_RELOADING, MODE_UNLOADING,  # noqa: F401
                           ThorntonYin, ThorntonYinHistory, ThorntonYinParams,
                           thornton_yin_update)

TANGENTIAL_MODELS: Registry = Registry("tangential contact model")
TANGENTIAL_MODELS.register(ThorntonYin.name, ThorntonYin)
TANGENTIAL_MODELS.register(MindlinCoulomb.name, MindlinCoulomb)


def tangential_model(model=None) -> type:
    """The TangentialModel ``model``: a registered name, a model class (returned as it is)
    or None / "" (the default, :data:`fibrejax.defaults.TANGENTIAL_MODEL`)."""
    if isinstance(model, type):
        return model
    return TANGENTIAL_MODELS.get(model or defaults.TANGENTIAL_MODEL)


def empty_history(model, shape, dtype=None):
    """An all-zero ("no contact") History of ``model`` (a name or a model class,
    :func:`tangential_model`), leading shape ``shape``."""
    return tangential_model(model).empty(shape, dtype)


__all__ = [
    "TANGENTIAL_MODELS", "tangential_model", "empty_history", "MODE_NONE",
    "TangentialModel", "carry_to_tangent_plane", "coulomb_cap", "empty_record", "to_components",
    "from_components", "MindlinCoulomb",
    "MindlinCoulombParams", "ThorntonYinParams", "MindlinCoulombHistory",
    "mindlin_coulomb_update", "MODE_LOADING", "MODE_UNLOADING", "MODE_RELOADING", "ThorntonYin", "ThorntonYinHistory", "thornton_yin_update",
]
