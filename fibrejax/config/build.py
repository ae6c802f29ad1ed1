"""Nested dicts (parsed TOML) to a validated :class:`Config` and back; overrides."""
from __future__ import annotations

import dataclasses
import tomllib
from typing import Any

from ..errors import ConfigError
from .fields import kind_of
from .presets import apply_preset
from .schema import MOVED, SECTIONS, Config


def _unknown_key(section: str, name: str) -> ConfigError:
    full = f"{section}.{name}"
    hint = f" (renamed: use {MOVED[full]})" if full in MOVED else ""
    return ConfigError(full, f"unknown key{hint}; allowed in [{section}]: "
                             f"{', '.join(SECTIONS[section].keys())}")


def _not_a_table(section: str, value) -> ConfigError:
    return ConfigError(section, f"must be a table [{section}] of keys, got {value!r}")


def from_dict(raw: dict) -> Config:
    """Validate a nested dict {section: {key: value}} (parsed TOML); missing keys take
    defaults, or the values of ``fidelity.preset`` where it names them
    (:mod:`fibrejax.config.presets`).

    Raises ConfigError naming the first bad section or key.
    """
    if not isinstance(raw, dict):
        raise ConfigError("config", f"must be a table of sections, got {raw!r}")
    for section, table in raw.items():
        if section not in SECTIONS:
            raise ConfigError(section, f"unknown section; allowed: {', '.join(SECTIONS)}")
        if not isinstance(table, dict):
            raise _not_a_table(section, table)
        for name in table:
            if name not in SECTIONS[section].keys():
                raise _unknown_key(section, name)
    raw = apply_preset(raw)
    return Config(**{s: SECTIONS[s](**table) for s, table in raw.items()})


def _plain(field: dataclasses.Field, value):
    kind = kind_of(field).name
    return dict(value) if kind == "table" else list(value) if kind in ("list", "names") else value


def to_dict(cfg: Config) -> dict[str, dict[str, Any]]:
    """The config as nested plain dicts (lists for tuples, dicts for tables), every key."""
    return {s: {f.name: _plain(f, getattr(getattr(cfg, s), f.name))
                for f in dataclasses.fields(getattr(cfg, s))}
            for s in SECTIONS}


def set_key(raw: dict, key: str, value) -> None:
    """Set ``section.key`` (or ``section.key.entry`` inside a table) in a nested dict."""
    parts = key.split(".")
    if len(parts) < 2 or not all(parts):
        raise ConfigError(key, "expected section.key")
    node = raw
    for depth, part in enumerate(parts[:-1]):
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            where = ".".join(parts[:depth + 1])
            raise ConfigError(where, f"must be a table, got {node!r}; cannot set {key}")
    node[parts[-1]] = value


def replace(cfg: Config, key: str, value) -> Config:
    """A copy of ``cfg`` with ``key`` ("section.key") set to ``value``, validated."""
    return replace_keys(cfg, {key: value})


def replace_keys(cfg: Config, values: dict) -> Config:
    """A copy of ``cfg`` with every ``key: value`` of ``values`` set, validated together
    (for keys that are checked together, e.g. ``ensemble.vary`` and ``ensemble.values``)."""
    raw = to_dict(cfg)
    for key, value in values.items():
        set_key(raw, key, value)
    return from_dict(raw)


def parse_override(text: str) -> tuple[str, Any]:
    """``section.key=value`` from the command line -> (``"section.key"``, value).

    The value is TOML (``1e-3``, ``[0.1, 0.2]``, ``"name"``, ``{ c0 = 0.6 }``); text
    that is not TOML is taken as a bare string.
    """
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise ConfigError("--set", f"expected section.key=value, got {text!r}")
    key, value = (s.strip() for s in text.split("=", 1))
    try:
        parsed = tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value
    return key, parsed
