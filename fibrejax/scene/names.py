"""The names a config gives to parts of the engine, checked where the scene is built.

A config checks the form and the ranges of its keys only (fibrejax.config imports no
engine); the keys that name a registered part (``drag.law``, ``dem.tangential``,
``gas.kernel``, ``fibres.shape``, ``fibres.model``: a setting whose ``choices`` is a
callable of :mod:`fibrejax.config.choices`) and the laws' constants (``drag.constants``,
``dem.normal_constants``, ``dem.tangential_constants``: names and ranges from the law's
``Params`` pytree) are checked here,
when a scene is checked or built (:func:`fibrejax.scene.build.check_scene`,
``build_scene``), so a model a user's module registered before that is allowed. The error
is the config's one line, naming the key and the allowed names. ``scene.job`` is checked
where the job is picked (:func:`fibrejax.jobs.job_for`). The plugins
(:mod:`fibrejax.plugins`: entry points and ``scene.plugins``) are loaded first, so their
names are allowed and listed.
"""
from __future__ import annotations

import dataclasses

from ..config import Config
from ..config.choices import CONTACT_CONSTANTS, drag_law_constants
from ..config.fields import meta_of
from ..config.schema import SECTIONS
from ..errors import ConfigError
from ..plugins import load_plugins
from . import shapes  # noqa: F401  (fibres.shape's registry, named by kind in the config)

CHECKED_ELSEWHERE = ("scene.job",)
"""Registry keys checked where their part is used (the job: where it is picked)."""


def check_names(cfg: Config) -> None:
    """ConfigError (one line) for a registry name or a drag constant ``cfg`` gives that the
    engine does not have (module docstring), after loading the plugins."""
    load_plugins(cfg.scene.plugins)
    for section, cls in SECTIONS.items():
        for f in dataclasses.fields(cls):
            key = f"{section}.{f.name}"
            meta = meta_of(f)
            if not meta.registered or key in CHECKED_ELSEWHERE:
                continue
            value = getattr(getattr(cfg, section), f.name)
            allowed = meta.allowed_choices()
            for v in (value if isinstance(value, tuple) else (value,)):
                if v not in allowed:
                    raise ConfigError(key, f"must be one of {', '.join(allowed)}; got {v!r}")
    check_drag_constants(cfg)
    check_contact_constants(cfg)


CONSTANT_TABLES = {"drag.constants": ("drag.law", drag_law_constants),
                   **{key: (law_key, constants_of) for key, (law_key, _, _, constants_of)
                      in CONTACT_CONSTANTS.items()}}
"""The laws' tables of constants: table key -> (the key naming the law, its constants)."""


def check_drag_constants(cfg: Config) -> None:
    """``drag.constants``: every name a constant of ``drag.law``, every value in its range."""
    check_constants("drag.constants", cfg.drag.constants, "drag law", cfg.drag.law,
                    drag_law_constants)


def check_contact_constants(cfg: Config) -> None:
    """``dem.normal_constants``, ``dem.tangential_constants``: every name a constant of the
    law ``dem.normal`` / ``dem.tangential`` names, every value in its range."""
    for key, (law_key, what, _, constants_of) in CONTACT_CONSTANTS.items():
        section, name = key.split(".")
        law_section, law_name = law_key.split(".")
        check_constants(key, getattr(getattr(cfg, section), name), what,
                        getattr(getattr(cfg, law_section), law_name), constants_of)


def check_constants(key: str, given, what: str, law: str, constants_of) -> None:
    """ConfigError (one line) for a constant of the table ``key`` (``given``: (name, value)
    pairs) that law ``law`` (a ``what``) lacks, or a value outside the law's range
    (``constants_of(law)``: its Params metadata)."""
    if not given:
        return
    allowed = constants_of(law)
    for name, value in given:
        if name not in allowed:
            raise ConfigError(f"{key}.{name}", f"not a constant of {what} {law!r}; allowed: "
                              f"{', '.join(allowed) or 'none (it has no constants of its own)'}")
        lo, hi = allowed[name]["range"]
        if not lo <= value <= hi:
            raise ConfigError(f"{key}.{name}", f"must be in [{lo:g}, {hi:g}] "
                              f"({allowed[name]['unit']}), got {value!r}")
