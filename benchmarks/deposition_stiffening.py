"""What the affordable deposition path changes: staged stiffening against a full-stiffness fall.

A small bed of the paper's AR 6 fibres (case 10's material: E_c = E_b = 4.4e9 Pa) is deposited
twice from the same insertion, for several seeds:

  full     the fall at the target moduli (0.4 of the eq 3.1 step, 2.4e-7 s);
  staged   the fall at `deposition.modulus` (default 4.4e6 Pa, a 32x larger step), then
           stiffened to 4.4e9 Pa in stages of sqrt(10) (fibrejax.jobs.deposition);
  rigid    as staged, with rigid fibres (`fibres.model = "rigid"`, fibrejax/dem/rigid.py:
           no bonds, so the contacts alone set the step: 0.4 of the Rayleigh limit);
  rigid-full  rigid fibres falling at 4.4e9 Pa.

It prints, per seed and method, the bed height (eq 4.1), the porosity, whether the bed settled,
the wall time and the DEM steps, then the mean difference of each method from the first one
(per seed: same insertion) against the seed-to-seed spread of the first (the noise floor).
float64 throughout.

    .venv/bin/python benchmarks/deposition_stiffening.py [--seeds 3] [--fibres 40]
        [--methods full,staged,rigid]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from fibrejax import set_precision
from fibrejax.config import from_dict
from fibrejax.jobs.deposition import deposit_bed
from fibrejax.progress import NullMeter
from fibrejax.scene.build import build_scene


METHODS = {            # name: (deposition.modulus, fibres.model)
    "full": (0.0, "bonded"),
    "staged": (None, "bonded"),
    "rigid": (None, "rigid"),
    "rigid-full": (0.0, "rigid"),
}


def config(seed: int, n_fibres: int, modulus: float, time_s: float, fibre_model="bonded"):
    return from_dict({
        "scene": {"seed": seed},
        "fibres": {"n_fibres": n_fibres, "spheres_per_fibre": 6, "d_eq": 3.969e-3,
                   "model": fibre_model},
        "material": {"E_c": 4.4e9, "E_b": 4.4e9},
        "domain": {"size": [0.02, 0.06, 0.02], "insert_height": 0.04},
        "dem": {"chunk_steps": 5000},
        "deposition": {"time": time_s, "settle_velocity": 5e-3, "modulus": modulus},
        "gas": {"enabled": False},
        "fidelity": {"precision": "float64"},
    })


def deposit(seed, n_fibres, modulus, time_s, fibre_model="bonded"):
    cfg = config(seed, n_fibres, modulus, time_s, fibre_model)
    scene = build_scene(cfg)
    t0 = time.perf_counter()
    bed = deposit_bed(scene, cfg.deposition, cfg.dem.chunk_steps, meter=NullMeter())
    return dict(H=bed.bed_height, eps=bed.porosity, settled=bed.settled,
                wall=time.perf_counter() - t0, steps=bed.steps)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--fibres", type=int, default=40)
    p.add_argument("--modulus", type=float, default=4.4e6, help="Pa, the staged fall's modulus")
    p.add_argument("--time", type=float, default=0.4, help="s, the longest fall")
    p.add_argument("--methods", default="full,staged",
                   help=f"comma-separated, the first is the reference; of {', '.join(METHODS)}")
    a = p.parse_args(argv)
    methods = a.methods.split(",")
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        p.error(f"unknown method(s) {unknown}; choose from {list(METHODS)}")
    set_precision("float64")
    rows = []
    print(f"{a.fibres} AR 6 fibres, E 4.4e9 Pa, box 20 x 60 x 20 mm, inserted below 40 mm")
    print("| seed | method | H (mm) | porosity | settled | wall (s) | steps |")
    print("|---|---|---|---|---|---|---|")
    for seed in range(a.seeds):
        for method in methods:
            modulus, fibre_model = METHODS[method]
            r = deposit(seed, a.fibres, a.modulus if modulus is None else modulus, a.time,
                        fibre_model)
            rows.append((seed, method, r))
            print(f"| {seed} | {method} | {1e3 * r['H']:.3f} | {r['eps']:.4f} | {r['settled']} | "
                  f"{r['wall']:.0f} | {r['steps']} |", flush=True)
    ref = methods[0]
    of = lambda method, key: np.array([r[key] for _, m, r in rows if m == method])
    for key, scale, unit in (("eps", 1.0, ""), ("H", 1e3, " mm")):
        base = of(ref, key) * scale
        spread = base.std(ddof=1) if len(base) > 1 else float("nan")
        for method in methods[1:]:
            diff = of(method, key) * scale - base
            print(f"{key}: {method} - {ref} = {diff.mean():+.4g}{unit} (per seed "
                  f"{np.round(diff, 4)}); seed-to-seed spread of {ref} (std) {spread:.4g}{unit}")
    walls = {m: of(m, "wall").sum() for m in methods}
    print("wall time: " + ", ".join(f"{m} {w:.0f} s ({walls[ref] / w:.1f}x faster than {ref})"
                                    if m != ref else f"{m} {w:.0f} s" for m, w in walls.items()))


if __name__ == "__main__":
    main()
