"""Plugins: a user's package that registers drag laws, contact laws, fibre shapes or jobs.

A plugin is a module that, when imported, registers entries into the registries of
:mod:`fibrejax.registry` (``DRAG_LAWS``, ``TANGENTIAL_MODELS``, ``FIBRE_SHAPES``,
``JOBS``, ...). fibrejax finds plugins by two routes:

- the **entry points** of the group ``fibrejax.plugins`` (:data:`GROUP`) of every
  installed distribution (:func:`importlib.metadata.entry_points`); an entry is a
  module (``mymodels = "mypkg.models"``: importing it registers) or a callable
  (``mymodels = "mypkg.models:register"``: imported, then called with no arguments);
- the modules a scene file lists in ``[scene] plugins`` (``plugins = ["mypkg.models"]``),
  imported from ``sys.path`` (an installed package, or a folder on ``PYTHONPATH``).

:func:`load_plugins` loads both, each once per process, before the names a config gives
are checked (:func:`fibrejax.scene.names.check_names`, where a scene is checked or built;
:func:`fibrejax.jobs.job_for`, where the job is picked), so a plugin's names work
from a TOML file and the command line, and an unknown name is refused with the registered
names, the plugins' among them. A plugin that fails to load is a :class:`ConfigError` of
one line: which plugin, the exception's message and what to do. docs/architecture.md
("Plugins") shows one.
"""
from __future__ import annotations

import importlib
from importlib import metadata

from .errors import ConfigError

GROUP = "fibrejax.plugins"
"""The entry-point group that names the plugins of installed distributions."""

_loaded: list[str] = []
"""What this process loaded, in order: ``"entry point NAME = VALUE"`` or ``"module NAME"``."""
_entry_points_done = False


def loaded() -> tuple[str, ...]:
    """The plugins loaded so far, in the order they were loaded."""
    return tuple(_loaded)


def load_plugins(modules=()) -> tuple[str, ...]:
    """Load the entry-point plugins (:data:`GROUP`) and then ``modules`` (module names, e.g.
    a config's ``scene.plugins``), each at most once per process; returns :func:`loaded`.

    A plugin that fails to import (or whose callable raises) is a ConfigError (one line)."""
    load_entry_points()
    for name in modules:
        load_module(name)
    return loaded()


def load_entry_points() -> None:
    """Import (and call, for a ``module:callable`` entry) every entry point of :data:`GROUP`.
    The installed entry points are read once; one that failed is tried again next time."""
    global _entry_points_done
    if _entry_points_done:
        return
    seen = set()
    for ep in metadata.entry_points(group=GROUP):
        tag = f"entry point {ep.name} = {ep.value}"
        if tag in seen or tag in _loaded:         # a distribution found twice on sys.path
            continue
        seen.add(tag)
        dist = f" of {ep.dist.name} {ep.dist.version}" if ep.dist is not None else ""
        what = f"the plugin entry point {ep.name!r} = {ep.value!r} (group {GROUP}{dist})"
        _call("plugins", what, "fix the package or uninstall it", lambda ep=ep: _run_entry(ep))
        _loaded.append(tag)
    _entry_points_done = True


def _run_entry(ep) -> None:
    obj = ep.load()
    if ep.attr:
        if not callable(obj):
            raise TypeError(f"{ep.value} is not callable")
        obj()


def load_module(name: str) -> None:
    """Import the plugin module ``name`` (a ``[scene] plugins`` entry) once."""
    tag = f"module {name}"
    if tag in _loaded:
        return
    what = f"the plugin module {name!r} ([scene] plugins)"
    _call("scene.plugins", what, "install it or put its folder on PYTHONPATH, fix it, or "
          "remove it from [scene] plugins", lambda: importlib.import_module(name))
    _loaded.append(tag)


def _call(key: str, what: str, todo: str, load) -> None:
    """Run ``load``; any exception becomes a ConfigError of ``key``: one line naming ``what``
    failed, the exception's message and ``todo``."""
    try:
        load()
    except ConfigError:
        raise
    except Exception as e:  # noqa: BLE001  (a plugin may raise anything on import)
        message = " ".join(str(e).split()) or "no message"
        raise ConfigError(key, f"{what} failed to load: {type(e).__name__}: "
                               f"{message}; {todo}") from e
