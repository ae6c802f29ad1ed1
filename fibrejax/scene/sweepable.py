"""The keys an ensemble may vary, derived from the traced parameter pytrees.

The members of an ensemble are one compiled program (fibrejax/jobs/ensemble.py), so
they may differ only in what the program traces: the leaves of the scene's parameter
pytrees, read from the config where the scene is built,

- :class:`fibrejax.dem.params.DEMParams` (:func:`fibrejax.scene.build.params_from_config`):
  a leaf named as a ``[material]`` key is that key; the contact laws' constants (the
  pytrees ``normal_constants``, ``tangential_constants``) are ``dem.<pytree>.<name>``;
- :class:`fibrejax.cfd.GasParams` (:func:`fibrejax.scene.gas.gas_params_from_config`):
  a leaf named as a ``[gas]`` key is that key;
- the drag law's ``Params`` (:func:`fibrejax.scene.gas.drag_params_from_config`):
  ``drag.constants.<name>``;
- the two leaves with a name of their own (:data:`RENAMED`): ``gravity`` is
  ``domain.gravity``, the inlet velocity ``U_in`` is ``protocol.velocities`` (one U per
  member);

and the insertion seed ``scene.seed``, which changes the initial state only. A leaf with no
key (the sphere radius, set by the fibre geometry, which also sizes the grid) cannot be
varied; nor can any other key, which fixes the program or its shapes. A new traced
parameter named as its key, or a law's new constant, is sweepable with no further edit.
"""
from __future__ import annotations

import dataclasses

import jax

from ..config import Config
from ..config.schema import SECTIONS
from ..errors import ConfigError
from .build import params_from_config
from .gas import drag_params_from_config, gas_params_from_config

SEED = "scene.seed"
"""The insertion seed: the one sweepable key that is no parameter (the initial state)."""

RENAMED = {"gravity": "domain.gravity", "U_in": "protocol.velocities"}
"""Leaves whose config key is not their section's key of the same name."""

SECTION_OF = {"dem": "material", "gas": "gas"}
"""The config section whose keys name a pytree's own leaves."""


def parameter_pytrees(cfg: Config) -> dict:
    """The traced parameter pytrees of the scene ``cfg`` builds: {"dem", "gas", "drag"}."""
    return {"dem": params_from_config(cfg), "gas": gas_params_from_config(cfg),
            "drag": drag_params_from_config(cfg)}


def leaf_key(tree: str, names: tuple[str, ...]) -> str | None:
    """The config key of the leaf at attribute path ``names`` of pytree ``tree`` (module
    docstring), or None for a leaf no key sets."""
    if tree == "drag":
        return "drag.constants." + ".".join(names)
    if len(names) == 2 and tree == "dem" and names[0] in _fields("dem"):
        return f"dem.{names[0]}.{names[1]}"          # a contact law's constant
    if len(names) != 1:
        return None
    if names[0] in RENAMED:
        return RENAMED[names[0]]
    section = SECTION_OF[tree]
    return f"{section}.{names[0]}" if names[0] in _fields(section) else None


def _fields(section: str) -> set[str]:
    return {f.name for f in dataclasses.fields(SECTIONS[section])}


def sweepable_keys(cfg: Config) -> dict[str, frozenset[str]]:
    """Each key an ensemble of ``cfg`` may vary -> the pytrees whose leaves it sets ("dem",
    "gas", "drag"; "state" for :data:`SEED`), in the pytrees' order. ``cfg``'s model names
    must be valid (:func:`fibrejax.scene.names.check_names`): the laws decide the constants."""
    out: dict[str, set[str]] = {}
    for tree, pytree in parameter_pytrees(cfg).items():
        for path, _ in jax.tree_util.tree_flatten_with_path(pytree)[0]:
            key = leaf_key(tree, tuple(p.name for p in path))
            if key is not None:
                out.setdefault(key, set()).add(tree)
    out[SEED] = {"state"}
    return {k: frozenset(v) for k, v in out.items()}


def check_vary(cfg: Config, key: str) -> frozenset[str]:
    """The pytrees ``key`` sets (:func:`sweepable_keys`); ConfigError (one line, listing the
    keys that can vary) when an ensemble of ``cfg`` cannot vary it."""
    keys = sweepable_keys(cfg)
    if key not in keys:
        raise ConfigError(key, "not a traced parameter an ensemble can vary (the members are "
                          f"one program); allowed here: {', '.join(keys)}")
    return keys[key]


__all__ = ["SEED", "RENAMED", "parameter_pytrees", "leaf_key", "sweepable_keys", "check_vary"]
