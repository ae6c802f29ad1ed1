"""Floating-point precision switch.

fibrejax runs in float32 (fast, the GPU default) or float64 (physics tests,
gradients checked against finite differences). Choose once, before any array
is created:

    import fibrejax
    fibrejax.set_precision("float64")

or set the environment variable ``FIBREJAX_PRECISION=float64`` before import (for
``import fibrejax`` in Python). A scene config sets it with ``[fidelity] precision =
"float64"``, and the command line runs every config at that precision (default float32):
there the config wins over the variable, and a variable that says otherwise gets a
one-line warning that names both (:func:`use_config_precision`); a variable that names no
precision is refused there (exit 2) and ignored with a warning on import.
"""
from __future__ import annotations

import os
import sys
import warnings

import jax
import jax.numpy as jnp

_ALLOWED = ("float32", "float64")


def set_precision(name: str) -> None:
    """Select ``"float32"`` or ``"float64"`` for every array fibrejax creates."""
    if name not in _ALLOWED:
        raise ValueError(f"precision must be one of {_ALLOWED}, got {name!r}")
    jax.config.update("jax_enable_x64", name == "float64")


def get_precision() -> str:
    return "float64" if jax.config.jax_enable_x64 else "float32"


def real_dtype():
    """The floating dtype arrays are created with under the current precision."""
    return jnp.float64 if jax.config.jax_enable_x64 else jnp.float32


ENV = "FIBREJAX_PRECISION"


def use_config_precision(name: str) -> None:
    """The command line's switch: ``name`` (a config's ``fidelity.precision``), which wins
    over FIBREJAX_PRECISION; a variable that names the other precision is named in a
    warning on stderr, one that names none is refused (ConfigError)."""
    from .errors import ConfigError
    env = os.environ.get(ENV, "")
    if env and env not in _ALLOWED:
        raise ConfigError(ENV, f"must be one of {', '.join(_ALLOWED)} (or unset), got {env!r}")
    if env and env != name:
        print(f"fibrejax: warning: {ENV}={env} is not used: a config runs at its "
              f"fidelity.precision = {name!r} (set that key, e.g. --set "
              f"fidelity.precision=\"{env}\")", file=sys.stderr)
    set_precision(name)


_env = os.environ.get(ENV)
if _env in _ALLOWED:
    set_precision(_env)
elif _env:
    warnings.warn(f"{ENV}={_env!r} ignored: must be one of {', '.join(_ALLOWED)}", stacklevel=2)
