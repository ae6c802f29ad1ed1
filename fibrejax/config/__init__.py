"""Scene configuration: TOML in, validated, frozen dataclasses out.

    cfg = load("configs/quickstart.toml", ["material.E_b=4.4e6"])
    cfg.material.E_b, cfg.protocol.velocities        # floats, tuples: cfg is frozen and hashable
    cfg2 = replace(cfg, "drag.constants.c0", 0.6)    # validated copy
    text = to_toml(cfg)                              # load(...) of it gives cfg back

Every key has a type, a default (the seed paper's materials where it has one),
a unit and an allowed range, kept in the field metadata of the section
dataclasses (:mod:`fibrejax.config.schema`). A bad value raises
:class:`ConfigError` whose one-line message names the key and what is allowed;
the command line prints it and exits with status 2. The key tables of
``docs/configs.md`` are generated from the same metadata
(``python -m fibrejax.docgen``).

The package is a leaf: building a config imports no engine (no JAX, no job). It checks the
form and the ranges; the names of registered models and their constants are checked where
the scene is built (:func:`fibrejax.scene.names.check_names`), the job's where it is
picked (:func:`fibrejax.jobs.job_for`).
"""
from ..errors import ConfigError
from .build import from_dict, parse_override, replace, replace_keys, to_dict
from .fields import Meta, Section, setting
from .paths import output_dir
from .schema import (SECTIONS, CalibrationSection, Config, DemSection,
                     DepositionSection, DomainSection, DragSection, EnsembleSection,
                     FibresSection, FidelitySection, GasSection, GridSection, MaterialSection,
                     OutputSection, ProtocolSection, SceneSection)
from .tomlfile import load, load_with_sources, loads, to_toml

__all__ = [
    "ConfigError", "Config", "SECTIONS", "Meta", "Section", "setting", "load", "load_with_sources",
    "loads",
    "from_dict", "to_dict", "to_toml", "replace", "replace_keys", "parse_override", "output_dir",
    "SceneSection", "FibresSection", "MaterialSection", "DomainSection", "DemSection",
    "DepositionSection", "GasSection", "DragSection", "GridSection", "ProtocolSection",
    "FidelitySection", "OutputSection", "CalibrationSection", "EnsembleSection",
]
