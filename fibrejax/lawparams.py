"""The constants of a registered law (a drag law, a normal or tangential contact law).

A law's ``Params`` is a pytree dataclass of traced constants deriving from
:class:`LawParams`; every constant is a field made by :func:`constant`, whose metadata
carries its SI unit, a one-line doc and its allowed closed range [low, high]. From that
metadata alone a config layer validates, documents and sweeps the constants of any law
(:func:`constants`), and because they are leaves of a pytree they can be differentiated
with ``grad`` and swept with ``vmap``.
"""
from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp


def _f(v):
    return jnp.asarray(v, dtype=jnp.result_type(float))


def concrete(value):
    """float(value) when it is a concrete scalar, None under tracing."""
    try:
        return float(value)
    except (TypeError, jax.errors.ConcretizationTypeError):
        return None


def constant(default: float, doc: str, unit: str = "1", low: float = -math.inf,
             high: float = math.inf):
    """A traced constant of a law: a dataclass field with its metadata.

    ``metadata`` holds "unit" (SI, "1" for dimensionless), "doc" (one line) and
    "range" = (low, high), the closed interval of allowed values.
    """
    return dataclasses.field(default=default,
                             metadata={"unit": unit, "doc": doc, "range": (low, high)})


def constants(params_cls) -> dict:
    """{name: {"default", "unit", "doc", "range"}} of a law's ``Params`` class."""
    return {f.name: {"default": f.default, **f.metadata} for f in dataclasses.fields(params_cls)}


class LawParams:
    """Mixin of the ``Params`` pytrees: :meth:`create` with defaults and range checks."""

    @classmethod
    def create(cls, **values):
        """Parameters with the field defaults, overridden by ``values`` (as float arrays).

        Concrete values outside a field's range raise ValueError naming the field;
        unknown names raise TypeError (as a dataclass would).
        """
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(values) - names
        if unknown:
            raise TypeError(f"{cls.__name__} has no constant(s) {sorted(unknown)}; "
                            f"known: {sorted(names)}")
        out = {}
        for f in dataclasses.fields(cls):
            v = values.get(f.name, f.default)
            x, (lo, hi) = concrete(v), f.metadata["range"]
            if x is not None and not lo <= x <= hi:
                raise ValueError(f"{cls.__name__}.{f.name} must be in [{lo}, {hi}], got {x}")
            out[f.name] = _f(v)
        return cls(**out)


__all__ = ["concrete", "constant", "constants", "LawParams"]
