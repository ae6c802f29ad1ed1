"""The jobs the command line runs, as plain Python functions (also the API).

``run_job(cfg, out_dir)``: build the scene and deposit the fibres under gravity;
with a gas phase, sweep the superficial velocity (scene/fluidize.py), then
analyse the sweep as the paper does and write ``results.h5``, ``results.xdmf``
and PNG plots into ``out_dir``. Checkpoints are written atomically every
``output.checkpoint_interval`` wall-clock seconds, after each velocity and on
Ctrl-C; ``run_job(..., resume=True)`` continues from the last one.
"""
from __future__ import annotations

import math
import os
import time

import numpy as np

from . import analysis
from .config import Config, to_toml
from .io.hdf5 import write_deposition
from .scene.build import build_scene
from .scene.protocols import deposit

RESULTS = "results.h5"


# ----------------------------------------------------------------------------- dry deposition
def deposition_summary(scene, result) -> dict:
    """Bed height (eq 4.1), packed-bed porosity and energies of a deposited bed."""
    x = np.asarray(result.state.spheres.x)
    Lx, Ly, Lz = scene.model.domain.lengths
    H = float(analysis.bed_height(x))
    eps = float(analysis.bed_porosity(x, float(scene.params.radius), Lx * Lz, H))
    y = x[..., 1]
    return {
        "n_fibres": (scene.model.n_fibres, "1"),
        "spheres_per_fibre": (scene.model.n_per_fibre, "1"),
        "sphere_diameter": (2 * float(scene.params.radius), "m"),
        "dt": (scene.dt, "s"),
        "simulated_time": (float(result.state.time), "s"),
        "steps": (result.steps, "1"),
        "settled": (int(result.settled), "1"),
        "rms_speed": (result.rms_speed, "m/s"),
        "bed_height": (H, "m"),
        "porosity": (eps, "1"),
        "min_sphere_y": (float(y.min()), "m"),
        "max_sphere_y": (float(y.max()), "m"),
        "wall_seconds": (result.wall_seconds, "s"),
        "sphere_steps_per_second": (scene.model.n_spheres * result.steps / result.wall_seconds, "1/s"),
    }


def print_table(rows: dict, title: str) -> None:
    print(title)
    width = max(len(k) for k in rows)
    for k, (v, unit) in rows.items():
        val = f"{v:.6g}" if isinstance(v, float) else str(v)
        print(f"  {k:<{width}}  {val:>14} {'' if unit == '1' else unit}")


def _deposit_scene(cfg, progress, snapshots=None):
    scene = build_scene(cfg)
    dep = cfg.deposition
    n_snap = cfg.output.snapshots
    every = dep.time / n_snap if n_snap else math.inf
    next_snap = [every]
    if snapshots is not None:
        snapshots.append((0.0, scene.state))
    bar = progress("deposition") if progress else None

    def on_chunk(done, total, state):
        if bar:
            bar(done, total)
        if snapshots is not None and done >= next_snap[0]:
            snapshots.append((float(state.time), state))
            next_snap[0] += every

    res = deposit(scene.state, scene.system, scene.params, scene.dt, dep.time,
                  dep.settle_velocity, chunk_steps=cfg.dem.chunk_steps, progress=on_chunk)
    if bar:
        bar(1.0, 1.0)
    if snapshots is not None and snapshots[-1][1] is not res.state:
        snapshots.append((float(res.state.time), res.state))
    return scene, res


def run_deposition_job(cfg: Config, out_dir: str, progress=None) -> dict:
    """Dry run: deposit the bed, write ``results.h5`` (config, series, snapshots), print a summary."""
    t0 = time.perf_counter()
    snapshots = []
    scene, res = _deposit_scene(cfg, progress, snapshots)
    summary = deposition_summary(scene, res)
    os.makedirs(out_dir, exist_ok=True)
    path = os.path.join(out_dir, RESULTS)
    series = {"kinetic_energy": (res.kinetic, "J"), "potential_energy": (res.potential, "J"),
              "bond_elastic_energy": (res.bond_elastic, "J")}
    write_deposition(path, to_toml(cfg), scene.model.domain.lengths, np.asarray(scene.params.gravity),
                     snapshots, res.times, series, summary, scene.params)
    print_table(summary, f"fibrejax deposition of {cfg.scene.name!r} "
                         f"({time.perf_counter() - t0:.1f} s wall) -> {path}")
    return summary


def run_job(cfg: Config, out_dir: str, progress=None, resume: bool = False) -> dict:
    """The main job of a config: dry deposition, or deposition + fluidization sweep."""
    if not cfg.gas.enabled:
        return run_deposition_job(cfg, out_dir, progress)
    from .scene.sweep import run_fluidization_job
    return run_fluidization_job(cfg, out_dir, progress=progress, resume=resume)
