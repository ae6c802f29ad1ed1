"""The fidelity knobs past the parser: presets, modulus caps, rigid fibres above an E_b.

References: the preset's own table (fibrejax.config.presets) for what it sets, and the
analytic scaling of the two step limits with the modulus (Rayleigh's dt_R ~ sqrt(rho/G)
and eq 3.1's dt ~ sqrt(m / k_b), k_b ~ E_b): a cap from E to E' multiplies the step by
sqrt(E/E') exactly (to round-off, 1e-12).
"""
import math

import pytest

from fibrejax import config
from fibrejax.config.presets import PRESETS
from fibrejax.errors import ConfigError
from fibrejax.scene.build import fibre_model, params_from_config, time_step

BASE = {"fibres": {"n_fibres": 10, "spheres_per_fibre": 4, "d_eq": 3.969e-3},
        "material": {"E_c": 4.4e9, "E_b": 4.4e9}, "domain": {"size": [0.04, 0.1, 0.024]},
        "gas": {"enabled": False}}


def cfg_with(**sections):
    raw = {k: dict(v) for k, v in BASE.items()}
    for section, table in sections.items():
        raw.setdefault(section, {}).update(table)
    return config.from_dict(raw)


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_a_preset_sets_the_keys_the_file_leaves_out(name):
    cfg = cfg_with(fidelity={"preset": name})
    for key, value in PRESETS[name].items():
        section, field = key.split(".")
        assert getattr(getattr(cfg, section), field) == value, key


def test_a_key_in_the_file_wins_over_the_preset_and_round_trips(tmp_path):
    cfg = cfg_with(fidelity={"preset": "fast", "precision": "float64"}, dem={"dt_fraction": 0.3})
    assert cfg.fidelity.precision == "float64" and cfg.dem.dt_fraction == 0.3
    fast = PRESETS["fast"]
    assert cfg.fidelity.contact_modulus_cap == fast["fidelity.contact_modulus_cap"]
    path = tmp_path / "c.toml"
    path.write_text(config.to_toml(cfg))
    assert config.load(str(path)) == cfg
    assert cfg_with(fidelity={"preset": ""}) == cfg_with()          # no preset: defaults


def test_an_unknown_preset_is_refused_naming_the_allowed_ones():
    with pytest.raises(ConfigError, match="fidelity.preset: must be one of .*paper.*fast"):
        cfg_with(fidelity={"preset": "quick"})


@pytest.mark.parametrize("n, cap_key, modulus", [
    (1, "contact_modulus_cap", "E_c"),       # spheres: Rayleigh's step
    (4, "bond_modulus_cap", "E_b"),          # stiff bonded fibres: eq 3.1
])
def test_a_modulus_cap_buys_the_step_sqrt_of_the_ratio(n, cap_key, modulus):
    raw = {"fibres": {"spheres_per_fibre": n}}
    full = cfg_with(**raw)
    capped = cfg_with(**raw, fidelity={cap_key: 4.4e5, "contact_modulus_cap": 4.4e5})
    p, pc = params_from_config(full), params_from_config(capped)
    assert float(getattr(pc, modulus)) == 4.4e5 and float(getattr(p, modulus)) == 4.4e9
    ratio = time_step(capped, pc) / time_step(full, p)
    assert ratio == pytest.approx(math.sqrt(4.4e9 / 4.4e5), rel=1e-12)
    # a cap above the modulus changes nothing
    same = cfg_with(**raw, fidelity={cap_key: 1e12})
    assert float(getattr(params_from_config(same), modulus)) == 4.4e9


def test_rigid_above_switches_stiff_fibres_only():
    stiff = cfg_with(fidelity={"rigid_above": 4.4e6})
    soft = cfg_with(material={"E_b": 4.4e4}, fidelity={"rigid_above": 4.4e6})
    spheres = cfg_with(fibres={"spheres_per_fibre": 1}, fidelity={"rigid_above": 4.4e6})
    assert fibre_model(stiff) == "rigid" and fibre_model(soft) == "bonded"
    assert fibre_model(spheres) == "bonded"
    # the step of the rigid fibres is the contacts' (Rayleigh), not eq 3.1's smaller one
    bonded = cfg_with()
    assert time_step(stiff, params_from_config(stiff)) > 3 * time_step(bonded, params_from_config(bonded))
    # after a bond cap below the threshold they stay bonded
    capped = cfg_with(fidelity={"rigid_above": 4.4e6, "bond_modulus_cap": 4.4e5})
    assert fibre_model(capped) == "bonded"


def test_an_ensemble_split_between_bonded_and_rigid_is_refused():
    from fibrejax.jobs.ensemble import member_configs, member_scenes
    cfg = cfg_with(fidelity={"rigid_above": 4.4e6},
                   ensemble={"vary": "material.E_b", "values": [4.4e9, 4.4e4]})
    with pytest.raises(ConfigError, match="fidelity.rigid_above: splits the members"):
        member_scenes(member_configs(cfg), "material.E_b")
