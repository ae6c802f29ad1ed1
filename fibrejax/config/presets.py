"""``[fidelity] preset``: measured trades of accuracy for speed, as values of other keys.

A preset names values of the fidelity knobs (precision, modulus caps, rigid fibres, the
step fraction, the gas cell size, the mapping kernel, the tangential model). It sets
those the config file does not set itself: a key written in the file always wins, so
``preset = "fast"`` with ``precision = "float64"`` is the fast preset in float64.

The values are the ones benchmarks/accuracy_study.py measured inside the seed-to-seed
noise floor of its reference (docs/accuracy.md, "The trade table"), never guesses:

- ``paper``: the seed paper's settings (float64, the material moduli, bonded fibres,
  0.4 of the critical step, cells of 2 sphere diameters, CIC, Thornton-Yin).
- ``balanced``: what the study found to change no result beyond the noise floor at a
  step the paper's settings allow.
- ``fast``: adds the modulus caps (the largest step), where the study measured the
  change (documented per result): the setting for exploratory sweeps.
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
    "balanced": {**PAPER, "fidelity.precision": "float32"},
    "fast": {**PAPER, "fidelity.precision": "float32",
             "fidelity.contact_modulus_cap": 4.4e6, "fidelity.bond_modulus_cap": 4.4e6},
}


def apply_preset(raw: dict) -> dict:
    """``raw`` (a nested dict of sections) with the keys of its ``fidelity.preset`` that it
    does not set itself filled in; unchanged without a preset. The preset's name was
    checked by the schema's choices first (an unknown name is refused there)."""
    name = raw.get("fidelity", {}).get("preset", "") if isinstance(raw.get("fidelity"), dict) else ""
    if not name or name not in PRESETS:
        return raw
    out = {s: dict(t) if isinstance(t, dict) else t for s, t in raw.items()}
    for key, value in PRESETS[name].items():
        section, field = key.split(".")
        table = out.setdefault(section, {})
        if isinstance(table, dict):
            table.setdefault(field, value)
    return out
