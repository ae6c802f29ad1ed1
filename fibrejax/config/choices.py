"""Allowed values of the keys that name a part of the engine: one function per key.

Each function is evaluated when a value is checked (not at import), so the
engine's tables are imported only then. When an engine table becomes a
:class:`fibrejax.registry.Registry`, its function here becomes ``return X.names()``.
"""
from __future__ import annotations

import dataclasses


def drag_laws() -> tuple[str, ...]:
    """Names of the drag laws (``drag.law``)."""
    from ..coupling.drag import DRAG_LAWS
    return tuple(DRAG_LAWS)


def mapping_kernels() -> tuple[str, ...]:
    """Names of the sphere-grid mapping kernels (``gas.kernel``)."""
    from ..coupling.mapping import KERNELS
    return tuple(KERNELS)


def tangential_models() -> tuple[str, ...]:
    """Names of the tangential contact models (``dem.tangential``)."""
    from ..params import TANGENTIAL_MODELS
    return tuple(TANGENTIAL_MODELS)


def drag_law_constants(law: str) -> dict[str, float]:
    """The constants of drag law ``law`` and their defaults (``drag.constants``).

    They are the fields of the law's parameter pytree
    (:func:`fibrejax.coupling.drag.drag_law` returns its defaults).
    """
    from ..coupling.drag import drag_law
    _, params = drag_law(law)
    return {f.name: float(getattr(params, f.name)) for f in dataclasses.fields(params)}
