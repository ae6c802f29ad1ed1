"""Allowed values of the keys that name a part of the engine: one callable per key.

Each is evaluated when a value is checked (not at import, nor when a config is built):
where the scene is built (:func:`fibrejax.scene.names.check_names`), the job picked
(``scene.job``) and the docs generated. So the engine's registries
(:mod:`fibrejax.registry`) are imported only then, and an entry registered by a user's
module is allowed as soon as it is registered. The parts above the config's users (the
jobs, the fibre shapes of the scene layer) are named by their registry's kind
(:class:`RegisteredNames`): the config imports nothing of them.
"""
from __future__ import annotations


class RegisteredNames:
    """The allowed values of a key that names an entry of the registry of ``kind``
    (:func:`fibrejax.registry.registry_of`), after ``extra``: looked up when called, by the
    layer that has imported that registry (fibrejax.scene.names, the job picker, the docs
    generator fibrejax.docgen)."""

    def __init__(self, kind: str, extra: tuple[str, ...] = ()):
        self.kind, self.extra = kind, tuple(extra)

    def __call__(self) -> tuple[str, ...]:
        from ..registry import registry_of
        return self.extra + registry_of(self.kind).names()

    def __repr__(self) -> str:
        return f"RegisteredNames({self.kind!r})"


def drag_laws() -> tuple[str, ...]:
    """Names of the drag laws (``drag.law``)."""
    from ..coupling.drag import DRAG_LAWS
    return DRAG_LAWS.names()


def mapping_kernels() -> tuple[str, ...]:
    """Names of the sphere-grid mapping kernels (``gas.kernel``)."""
    from ..coupling.kernels import KERNELS
    return KERNELS.names()


def normal_laws() -> tuple[str, ...]:
    """Names of the normal contact laws (``dem.normal``)."""
    from ..dem.normal import NORMAL_LAWS
    return NORMAL_LAWS.names()


def tangential_models() -> tuple[str, ...]:
    """Names of the tangential contact models (``dem.tangential``)."""
    from ..dem.tangential import TANGENTIAL_MODELS
    return TANGENTIAL_MODELS.names()


def normal_law_constants(law: str) -> dict[str, dict]:
    """The constants of normal contact law ``law`` (``dem.normal_constants``), as
    :func:`drag_law_constants`: read from the law's ``Params`` fields."""
    from ..dem.normal import NORMAL_LAWS
    from ..lawparams import constants
    return constants(NORMAL_LAWS.get(law).Params)


def tangential_model_constants(model: str) -> dict[str, dict]:
    """The constants of tangential contact model ``model`` (``dem.tangential_constants``)."""
    from ..dem.tangential import TANGENTIAL_MODELS
    from ..lawparams import constants
    return constants(TANGENTIAL_MODELS.get(model).Params)


CONTACT_CONSTANTS = {
    "dem.normal_constants": ("dem.normal", "normal contact law", normal_laws,
                             normal_law_constants),
    "dem.tangential_constants": ("dem.tangential", "tangential contact model",
                                 tangential_models, tangential_model_constants),
}
"""The contact laws' tables of constants: table key -> (the key naming the law, what the
law is, its names, its constants)."""


def drag_law_constants(law: str) -> dict[str, dict]:
    """The constants of drag law ``law`` (``drag.constants``): name -> {"default", "unit",
    "doc", "range"}, read from the metadata of the law's ``Params`` fields
    (:func:`fibrejax.coupling.drag.base.constants`)."""
    from ..coupling.drag import DRAG_LAWS
    from ..coupling.drag.base import constants
    return constants(DRAG_LAWS.get(law).Params)


def fibre_models() -> tuple[str, ...]:
    """How a fibre's spheres hold together (``fibres.model``): bonds or one rigid body."""
    from ..dem.params import FIBRE_MODELS
    return FIBRE_MODELS


jobs = RegisteredNames("job", extra=("auto",))
""""auto" and the names of the registered jobs (``scene.job``)."""

fibre_shapes = RegisteredNames("fibre shape")
"""Names of the fibre shapes (``fibres.shape``)."""
