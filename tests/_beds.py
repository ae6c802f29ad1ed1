"""Shared test helper: deposit a small bed with the real scene builder and DEM (float64)."""
from fibrejax.config import from_dict
from fibrejax.scene.build import build_scene
from fibrejax.scene.protocols import deposit


def deposited_bed(n_fibres, n_per_fibre, size, time, d_eq=3.969e-3, E_c=4.4e6, E_b=4.4e6, seed=2):
    """(scene, DepositionResult) of n_fibres fibres of n_per_fibre spheres settled for <= time s."""
    cfg = from_dict({
        "scene": {"seed": seed},
        "fibres": {"n_fibres": n_fibres, "spheres_per_fibre": n_per_fibre, "d_eq": d_eq},
        "material": {"E_c": E_c, "E_b": E_b},
        "domain": {"size": size},
        "deposition": {"time": time},
        "fidelity": {"precision": "float64"},
    })
    scene = build_scene(cfg)
    res = deposit(scene.state, scene.system, scene.params, scene.dt, time, settle_velocity=2e-3,
                  chunk_steps=1000, min_time=0.6 * time)
    return scene, res
