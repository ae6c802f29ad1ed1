"""Shared test helper: deposit a small bed with the real scene builder and deposition (float64)."""
from fibrejax.config import from_dict
from fibrejax.experiments.deposition import deposit_bed
from fibrejax.progress import NullMeter
from fibrejax.scene.build import build_scene


def deposited_bed(n_fibres, n_per_fibre, size, time, d_eq=3.969e-3, E_c=4.4e6, E_b=4.4e6, seed=2,
                  mu=0.485, beta_c=1.63e-2, chunk_steps=1000, **deposition):
    """(scene, DepositedBed) of n_fibres fibres of n_per_fibre spheres settled for <= time s.

    Settled: past the free-fall time, rms speed < 2 mm/s, eq 4.1 height steady (the
    deposition's own rule, fibrejax.experiments.deposition.SettleRule).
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
