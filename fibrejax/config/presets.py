"""``[fidelity] preset``: measured trades of accuracy for speed, as values of other keys.

A preset names values of the fidelity knobs (precision, modulus caps, rigid fibres, the
step fraction, the gas cell size, the mapping kernel, the tangential model). It sets
those the config file does not set itself: a key written in the file always wins, so
``preset = "fast"`` with ``precision = "float64"`` is the fast preset in float64.

The values are what benchmarks/accuracy_study.py measured (docs/accuracy.md, "The trade
table"), never guesses:

- ``paper``: the seed paper's settings: float64, the material moduli, bonded fibres, 0.4 of
  the critical step, cells of 2 sphere diameters, CIC, Thornton-Yin.
- ``balanced``: the contact modulus capped at 4.4e7 Pa (a step sqrt(100) = 10x larger than
  at the paper's 4.4e9 where the contacts set it) and fibres with E_b >= 4.4e6 Pa as rigid
  bodies (no eq 3.1 limit). Measured against the paper's moduli: bonded AR 6 at 4.4e7
  against 4.4e9 within the seed-to-seed noise floor (|z| <= 1.3), rigid AR 6 at 4.4e9
  against bonded at 4.4e9 within it (|z| <= 1.6, 2.6x faster); spheres at 4.4e7 against
  4.4e9 within it (|z| <= 0.8). Run as a preset, against the paper's 4.4e9: AR 6 within
  (|z| <= 1.5), 13x faster; spheres within (|z| <= 0.8), 4.6x. The cap was first 4.4e6 Pa: that gives the paper's U_mf,
  packed pressure drop and porosity but, on a fluidized AR 6 bed, a bed expansion 7 % and a
  vertical fraction 15 % above the paper modulus' (|z| 4.2 and 3.7), so it moved to 4.4e7.
  float64: float32 was within the noise floor on spheres at 4.4e5 and 4.4e9 Pa and on
  bonded AR 6 fibres at 4.4e5 Pa (with the gas's freeboard damping), marginal on bonded AR 6
  at 4.4e7 (packed pressure drop +3 %, |z| 2.0; one seed of four fluidized late), and not
  measured on rigid fibres, whose body positions float32 stores uncompensated
  (docs/accuracy.md).
  Flexible fibres (E_b < 4.4e6) keep their bonds.
- ``fast``: the contact modulus capped at 4.4e5 Pa, stiff fibres rigid, 0.5 of the critical
  step. Spheres at the 4.4e5 cap: U_mf 3.3 % and the porosity 2.2 % below the paper
  modulus' (|z| 3-4, outside the noise floor: said so), 16x faster; AR 6 rigid at 4.4e5
  against bonded at 4.4e6: within the floor; the 0.5 step alone: within it for AR 6, one
  spheres result +1.7 %. Run as a preset: AR 6 within the floor of bonded fibres at
  4.4e6 (|z| <= 1.9), 4.2x; spheres outside it as the cap alone was (U_mf -3.1 %,
  porosity -2.1 %), 16x; AR 6 against the paper's 4.4e9 outside too (bed expansion +5.3 %,
  packed pressure drop +3.7 %; |z| 4.6 and 2.8; U_mf -1.3 %), 41x. For exploratory
  sweeps, not for numbers to publish.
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
