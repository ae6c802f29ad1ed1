"""The names a config gives to parts of the engine, checked where the scene is built.

A config checks the form and the ranges of its keys only (fibrejax.config imports no
engine); the keys that name a registered part (``drag.law``, ``dem.tangential``,
``gas.kernel``, ``fibres.shape``, ``fibres.model``: a setting whose ``choices`` is a
callable of :mod:`fibrejax.config.choices`) and the drag law's constants
(``drag.constants``: names and ranges from the law's ``Params`` pytree) are checked here,
when a scene is checked or built (:func:`fibrejax.scene.build.check_scene`,
``build_scene``), so a model a user's module registered before that is allowed. The error
is the config's one line, naming the key and the allowed names. ``scene.job`` is checked
where the job is picked (:func:`fibrejax.experiments.job_for`). The plugins
(:mod:`fibrejax.plugins`: entry points and ``scene.plugins``) are loaded first, so their
names are allowed and listed.
"""
from __future__ import annotations

import dataclasses

from ..config import Config
from ..config.choices import drag_law_constants
from ..config.fields import meta_of
from ..config.schema import SECTIONS
from ..errors import ConfigError
from ..plugins import load_plugins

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


def check_drag_constants(cfg: Config) -> None:
    """``drag.constants``: every name a constant of ``drag.law``, every value in its range."""
    drag = cfg.drag
    if not drag.constants:
        return
    allowed = drag_law_constants(drag.law)
    for name, value in drag.constants:
        if name not in allowed:
            raise ConfigError(f"drag.constants.{name}", f"not a constant of drag law "
                              f"{drag.law!r}; allowed: {', '.join(allowed)}")
        lo, hi = allowed[name]["range"]
        if not lo <= value <= hi:
            raise ConfigError(f"drag.constants.{name}", f"must be in [{lo:g}, {hi:g}] "
                              f"({allowed[name]['unit']}), got {value!r}")
