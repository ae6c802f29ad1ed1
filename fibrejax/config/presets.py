"""``[fidelity] preset``: measured trades of accuracy for speed, as values of other keys.

A preset names values of the fidelity knobs (precision, modulus caps, rigid fibres, the
step fraction, the gas cell size, the mapping kernel, the tangential model). It sets
those the config file does not set itself: a key written in the file always wins, so
``preset = "fast"`` with ``precision = "float64"`` is the fast preset in float64.

The values are the ones benchmarks/accuracy_study.py measured; what each preset costs
and changes, against the paper's settings and against the seed-to-seed noise floor, is
in docs/accuracy.md ("The trade table"), and on the paper's own cases in
docs/reproduction.md. The rules:

- ``paper``: the seed paper's settings (the material moduli, bonded fibres, float64, 0.4 of
  the critical step, cells of 2 sphere diameters, CIC mapping, Thornton-Yin friction).
- ``balanced``: contacts at a modulus of at most 4.4e7 Pa (the contact step grows as
  E^-1/2: 10x at the paper's 4.4e9) and fibres with E_b >= 4.4e6 Pa as rigid bodies (their
  bending never limits the step); flexible fibres keep their bonds. For results.
- ``fast``: contacts capped at 4.4e5 Pa, the same rigid rule, 0.5 of the critical step.
  For exploring and sweeping; its offsets from the paper's settings are in
  docs/accuracy.md.
"""
from __future__ import annotations

PAPER = {
    "fidelity.precision": "float64",
    "fidelity.contact_modulus_cap": 0.0,
    "fidelity.bond_modulus_cap": 0.0,
    "fidelity.rigid_above": 0.0,
    "dem.dt_fraction": 0.4,
    "dem.tangential": "thornton-yin",
    "grid.cell_size": 2.0,
    "gas.kernel": "cic",
}

PRESETS: dict[str, dict] = {
    "paper": PAPER,
    "balanced": {**PAPER, "fidelity.contact_modulus_cap": 4.4e7, "fidelity.rigid_above": 4.4e6},
    "fast": {**PAPER, "fidelity.contact_modulus_cap": 4.4e5, "fidelity.rigid_above": 4.4e6,
             "dem.dt_fraction": 0.5},
}


KNOBS = tuple(PAPER)
"""The fidelity knobs: the keys every preset sets (``section.key``)."""


def preset_name(raw: dict) -> str:
    """The ``fidelity.preset`` a nested dict names ("" for none)."""
    fidelity = raw.get("fidelity")
    name = fidelity.get("preset", "") if isinstance(fidelity, dict) else ""
    return name if isinstance(name, str) else ""


def _written(raw: dict, key: str) -> bool:
    section, field = key.split(".")
    table = raw.get(section)
    return isinstance(table, dict) and field in table


def knob_sources(cfg, file_raw: dict, set_keys=()) -> dict[str, tuple]:
    """``{knob: (effective value, where it came from)}`` for every fidelity knob (and
    ``fidelity.preset`` itself) of ``cfg``, built from the file's own tables ``file_raw``
    (before any ``--set``) and the keys ``set_keys`` given with ``--set``.

    The source is ``"--set"``, ``"file"``, ``"preset <name>"`` or ``"default"``: a key
    written in the file or set on the command line wins over the preset, which wins over
    the schema's default.
    """
    name = cfg.fidelity.preset
    set_keys = set(set_keys)
    out = {}
    for key in ("fidelity.preset",) + KNOBS:
        section, field = key.split(".")
        value = getattr(getattr(cfg, section), field)
        if key in set_keys:
            source = "--set"
        elif _written(file_raw, key):
            source = "file"
        elif name and key != "fidelity.preset":
            source = f"preset {name}"
        else:
            source = "default"
        out[key] = (value, source)
    return out


def preset_conflicts(sources: dict[str, tuple]) -> list[str]:
    """One line per knob that the config file pins to another value than its preset's
    (the file wins: :func:`apply_preset`), e.g. a paper config written for float32 run
    with ``--set fidelity.preset=fast``; [] without a preset."""
    name = sources["fidelity.preset"][0]
    if not name:
        return []
    lines = []
    for key, want in PRESETS[name].items():
        value, source = sources[key]
        if source == "file" and value != want:
            lines.append(f"{key} = {value!r} is written in the config file and wins over "
                         f"preset {name!r}'s {want!r} (remove it from the file, or --set it, "
                         "to run the preset as measured)")
    return lines


def apply_preset(raw: dict) -> dict:
    """``raw`` (a nested dict of sections) with the keys of its ``fidelity.preset`` that it
    does not set itself filled in; unchanged without a preset. The preset's name was
    checked by the schema's choices first (an unknown name is refused there)."""
    name = preset_name(raw)
    if not name or name not in PRESETS:
        return raw
    out = {s: dict(t) if isinstance(t, dict) else t for s, t in raw.items()}
    for key, value in PRESETS[name].items():
        section, field = key.split(".")
        table = out.setdefault(section, {})
        if isinstance(table, dict):
            table.setdefault(field, value)
    return out
