"""What a preset does to the seed paper's own configs, and where each fidelity knob comes from.

References, independent of the preset table the code reads:
- the built model of paper case 10 under ``balanced``: rigid fibres (E_b = 4.4e9 >= 4.4e6),
  contacts at 4.4e7 Pa, float64, and a DEM step of 0.4 x the Rayleigh limit
  dt_R = pi r sqrt(rho / G) / (0.1631 nu + 0.8766) at E_c = 4.4e7 Pa (G = E / (2 (1 + nu))),
  computed here from Rayleigh's formula, to round-off (1e-12);
- the same case under ``fast``: contacts at 4.4e5 Pa, 0.5 x that limit;
- the paper case as written (preset "paper"): float64, bonded, its own moduli, 0.4 x
  min(eq 3.1, Rayleigh), eq 3.1's bond limit as a mass on a spring, dt = sqrt(m / k_b),
  k_b = E_b A / l_b (eq 3.1 prints sqrt(2/3) as 0.8165: tolerance 1e-4).
"""
import math
import os

import pytest

from fibrejax import config
from fibrejax.config.presets import KNOBS, preset_conflicts
from fibrejax.scene.build import fibre_model, params_from_config, time_step, simulated_moduli

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CASE10 = os.path.join(ROOT, "configs", "paper", "case10.toml")


def rayleigh(r, rho, E, nu):
    G = E / (2.0 * (1.0 + nu))
    return math.pi * r * math.sqrt(rho / G) / (0.1631 * nu + 0.8766)


@pytest.mark.parametrize("preset, E_c, fraction", [("balanced", 4.4e7, 0.4), ("fast", 4.4e5, 0.5)])
def test_a_preset_on_a_paper_config_runs_what_was_measured(preset, E_c, fraction):
    cfg, sources = config.load_with_sources(CASE10, [f"fidelity.preset={preset}"])
    assert cfg.fidelity.precision == "float64"
    assert fibre_model(cfg) == "rigid"
    assert simulated_moduli(cfg)[0] == pytest.approx(E_c, rel=1e-12)
    p = params_from_config(cfg)
    r = cfg.fibres.d_eq / 6 ** (1 / 3) / 2
    assert time_step(cfg, p) == pytest.approx(fraction * rayleigh(r, 500.0, E_c, 0.3), rel=1e-9)
    # every knob came from the preset, except the preset itself (the command line)
    assert sources["fidelity.preset"] == (preset, "--set")
    for key in KNOBS:
        assert sources[key][1] == f"preset {preset}", key
    assert preset_conflicts(sources) == []


def test_the_paper_config_as_written_is_the_paper_preset():
    cfg, sources = config.load_with_sources(CASE10)
    assert sources["fidelity.preset"] == ("paper", "file")
    assert all(sources[k][1] == "preset paper" for k in KNOBS)
    assert cfg.fidelity.precision == "float64" and fibre_model(cfg) == "bonded"
    p = params_from_config(cfg)
    r = cfg.fibres.d_eq / 6 ** (1 / 3) / 2
    m = 500.0 * 4 / 3 * math.pi * r ** 3
    # eq 3.1 for a bond of two spheres of diameter 2 r: k_b = E_b A / L, A = pi r^2, L = 2 r
    k_b = 4.4e9 * math.pi * r ** 2 / (2 * r)
    bond = math.sqrt(m / k_b)
    dt = time_step(cfg, p)
    # eq 3.1 prints 0.8165 for sqrt(2/3) = 0.816497: agreement to that rounding (1e-4)
    assert dt == pytest.approx(0.4 * min(bond, rayleigh(r, 500.0, 4.4e9, 0.3)), rel=1e-4)


@pytest.mark.parametrize("path", sorted(
    os.path.join(ROOT, "configs", "paper", f) for f in os.listdir(os.path.join(ROOT, "configs", "paper"))
    if f.startswith("case")))
def test_no_paper_config_pins_a_fidelity_knob(path):
    for preset in ("balanced", "fast"):
        _, sources = config.load_with_sources(path, [f"fidelity.preset={preset}"])
        assert [k for k in KNOBS if sources[k][1] != f"preset {preset}"] == [], path


def test_a_file_that_pins_a_knob_says_so_and_wins(tmp_path, capsys):
    text = open(CASE10).read().replace('preset = "paper"', 'preset = "paper"\nprecision = "float32"')
    path = tmp_path / "pinned.toml"
    path.write_text(text)
    cfg, sources = config.load_with_sources(str(path), ["fidelity.preset=fast", "dem.dt_fraction=0.3"])
    assert cfg.fidelity.precision == "float32" and sources["fidelity.precision"] == ("float32", "file")
    assert sources["dem.dt_fraction"] == (0.3, "--set")          # --set wins over the preset
    lines = preset_conflicts(sources)
    assert len(lines) == 1 and "fidelity.precision" in lines[0] and "'fast'" in lines[0]
