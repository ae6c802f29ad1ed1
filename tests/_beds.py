"""Shared test helpers: deposit a small bed with the real scene builder and deposition (float64)."""
import os

from fibrejax.config import from_dict
from fibrejax.jobs.deposition import deposit_bed
from fibrejax.progress import NullMeter
from fibrejax.scene.build import build_scene

TINY_DRY = """
[scene]
name = "tiny"
[fibres]
n_fibres = 8
spheres_per_fibre = 3
d_eq = 3.969e-3
[material]
E_c = 4.4e5
E_b = 4.4e5
[domain]
size = [0.03, 0.03, 0.03]
[dem]
chunk_steps = 200
[deposition]
time = 0.004
[gas]
enabled = false
[output]
snapshots = 2
[fidelity]
precision = "float64"
"""
"""A dry scene file of 8 AR-3 fibres that deposits in a second (the command-line tests')."""


def deposited_bed(n_fibres, n_per_fibre, size, time, d_eq=3.969e-3, E_c=4.4e6, E_b=4.4e6, seed=2,
                  mu=0.485, beta_c=1.63e-2, chunk_steps=1000, **deposition):
    """(scene, DepositedBed) of n_fibres fibres of n_per_fibre spheres settled for <= time s.

    Settled: past the free-fall time, rms speed < 2 mm/s, eq 4.1 height steady (the
    deposition's own rule, fibrejax.jobs.deposition.SettleRule).
    """
    cfg = from_dict({
        "scene": {"seed": seed},
        "fibres": {"n_fibres": n_fibres, "spheres_per_fibre": n_per_fibre, "d_eq": d_eq},
        "material": {"E_c": E_c, "E_b": E_b, "mu": mu, "mu_wall": mu, "beta_c": beta_c},
        "domain": {"size": list(size)},
        "dem": {"chunk_steps": chunk_steps},
        "deposition": {"time": time, "settle_velocity": 2e-3, **deposition},
        "gas": {"enabled": False},
        "fidelity": {"precision": "float64"},
    })
    scene = build_scene(cfg)
    bed = deposit_bed(scene, cfg.deposition, cfg.dem.chunk_steps, meter=NullMeter())
    return scene, bed


CALIBRATE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                         "configs", "calibrate.toml")


def calibration_bed(folder):
    """``fibrejax calibrate configs/calibrate.toml`` with the bed deposited from the config
    (calibration.bed = "deposit") and one optimizer step into ``folder``; returns the folder
    (bed.h5: the deposited bed; calibration.h5, fitted.toml, calibration.png)."""
    from fibrejax.cli import main
    rc = main(["calibrate", CALIBRATE, "--out", str(folder), "--set", "calibration.steps=1"])
    assert rc == 0, rc
    return str(folder)
