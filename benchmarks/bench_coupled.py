"""The coupled DEM-CFD step on deposited fibre beds of growing size: cost per step, compilations.

    python benchmarks/bench_coupled.py [--fibres 50,100,200,400] [--hold 0.2] [--steps 20]
        [--repeat 3] [--U 1.2] [--precision float32] [--cache DIR] [--no-profile]

The scene is the quickstart's (configs/quickstart.toml), a paper-like bed at a softer
modulus: AR = 4 fibres (d_eq = 3.969 mm: four 2.5 mm spheres), E_c = E_b = 4.4e5 Pa, the
paper's friction, damping and gas (air, Di Felice drag), a box 100 mm tall with the
quickstart's floor area per fibre (40 x 24 mm for 240 fibres; 24 mm deep, the paper's b,
down to a square floor for small beds), gas cells of two sphere diameters. Each bed is inserted at random and deposited (fibrejax.jobs.
deposition.deposit_bed, cached in --cache). The coupled scene is the one a run builds
(fibrejax.scene.coupled.build_coupled_scene: the config's drag law, kernel, porosity knobs
and advection damping; the gas step of the one step rule, fibrejax.coupling.timestep: CFL
0.3 with u_max = max U / 0.35 and the drag relaxation bound, n_sub whole DEM steps), as a
sweep at the velocity --U runs it: chunks of fibrejax.runner.advance over a CoupledProgram.

Reported per bed: the hold (--hold s of simulated time from the deposited bed at rest, in
the sweep's chunks of output.series_interval = 5 ms: compilation, and every regrowth of
the neighbour table with its recompilation, included; the bed fluidizes), the number of
XLA compilations and of table regrowths in it, then best and median ms per gas step over
--repeat timed runs of --steps gas steps from the state the hold ended with, ms per gas
step per sphere (flat if the cost grows linearly with the bed), and the split of a step
(dem: the n_sub DEM sub-steps; mapping: porosity and drag fields; gas: the gas step and
the force of eq 2.13; other).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

import jax
import jax.numpy as jnp

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [HERE, os.path.dirname(HERE)]   # this checkout's fibrejax, not an installed one
import xla_stats                                    # noqa: E402

from fibrejax.config import from_dict               # noqa: E402
from fibrejax.dem import system as dem              # noqa: E402
from fibrejax.precision import set_precision        # noqa: E402
from fibrejax.runner import CoupledProgram, advance, run_chunk  # noqa: E402
from fibrejax.scene.build import build_scene         # noqa: E402
from fibrejax.scene.coupled import build_coupled_scene  # noqa: E402
from fibrejax.jobs.deposition import deposit_bed  # noqa: E402
from fibrejax.progress import NullMeter             # noqa: E402

SCOPES = ("dem", "mapping", "gas")
AREA_PER_FIBRE = 0.040 * 0.024 / 240   # m^2, the quickstart's floor per fibre
MIN_SIDE = 0.0135                      # m, > fibre length + one sphere diameter


def floor_size(n_fibres):
    """(width, depth) (m) with the quickstart's floor area per fibre: depth 24 mm (the
    paper's b) down to a square floor for small beds."""
    area = n_fibres * AREA_PER_FIBRE
    depth = min(0.024, max(MIN_SIDE, area ** 0.5))
    return max(MIN_SIDE, area / depth), depth


def scene_config(n_fibres, U, precision, per_fibre=4):
    width, depth = floor_size(n_fibres)
    return from_dict({
        "scene": {"name": "bench_coupled", "seed": 3},
        "fibres": {"n_fibres": n_fibres, "spheres_per_fibre": per_fibre, "d_eq": 3.969e-3},
        "material": {"E_c": 4.4e5, "E_b": 4.4e5},
        "domain": {"size": [width, 0.100, depth]},
        "dem": {"chunk_steps": 1000},
        "deposition": {"time": 0.30, "settle_velocity": 5e-3},
        "gas": {"enabled": True, "cfl": 0.3},
        "grid": {"cell_size": 2.0},
        "protocol": {"velocities": [U], "hold_time": 0.3, "average_time": 0.2},
        "fidelity": {"precision": precision},
    })


def deposited(cfg, cache_dir):
    """The scene and its deposited DEM state (positions cached)."""
    scene = build_scene(cfg)
    n = cfg.fibres.n_fibres
    path = os.path.join(cache_dir, f"coupled_bed_{n}x{cfg.fibres.spheres_per_fibre}_v2.npz")
    if os.path.exists(path):
        z = np.load(path)
        x = jnp.asarray(z["x"], scene.state.spheres.x.dtype)
        return scene, dem.init_state(scene.system, x)
    res = deposit_bed(scene, cfg.deposition, cfg.dem.chunk_steps, meter=NullMeter())
    os.makedirs(cache_dir, exist_ok=True)
    np.savez(path, x=np.asarray(res.state.spheres.x))
    # the bed as a sweep starts it: at rest, its table allocated for the deposited bed
    return scene, dem.init_state(scene.system, res.state.spheres.x)


class Compilations:
    """Counts XLA compilations (and their seconds) while active."""

    def __init__(self):
        self.n, self.seconds, self.on = 0, 0.0, False
        jax.monitoring.register_event_duration_secs_listener(self._event)

    def _event(self, name, secs, **kw):
        if self.on and "backend_compile" in name:
            self.n += 1
            self.seconds += secs


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--fibres", default="50,100,200,400", help="bed sizes in fibres (comma list)")
    ap.add_argument("--hold", type=float, default=0.2, help="simulated time of the hold (s)")
    ap.add_argument("--steps", type=int, default=20, help="gas steps per timed run (default 20)")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs (default 3)")
    ap.add_argument("--U", type=float, default=1.2, help="superficial gas velocity (m/s)")
    ap.add_argument("--per-fibre", type=int, default=4,
                    help="spheres per fibre (default 4; 1: spheres of d_eq)")
    ap.add_argument("--precision", default="float32", choices=("float32", "float64"))
    ap.add_argument("--cache", default=os.path.join(os.path.expanduser("~"), ".cache",
                                                    "fibrejax-bench"))
    ap.add_argument("--no-profile", action="store_true", help="skip the split of a step")
    args = ap.parse_args(argv)
    sizes = [int(v) for v in args.fibres.split(",") if v]
    if args.steps < 1 or args.repeat < 1 or not sizes:
        ap.error("--steps, --repeat must be >= 1 and --fibres non-empty")
    set_precision(args.precision)
    print(f"jax {jax.__version__}, devices {jax.devices()}, precision {args.precision}, "
          f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    compiles = Compilations()
    rows = []
    for n_fibres in sizes:
        cfg = scene_config(n_fibres, args.U, args.precision, args.per_fibre)
        scene, dstate = deposited(cfg, args.cache)
        coupled = build_coupled_scene(cfg, scene)     # what a run of cfg builds
        grid, csys, dp = coupled.grid, coupled.system, coupled.drag_params
        dt_gas, n_sub = coupled.dt_gas, coupled.n_sub
        gp = coupled.gas_params_at(args.U)
        state = coupled.start_state(dstate, args.U)
        program = CoupledProgram.create(csys, scene.params, gp, dp, dt_gas)
        N = scene.model.n_spheres
        print(f"  {n_fibres} fibres ({N} spheres), grid {grid.shape}, dt_gas {dt_gas:.3g} s = "
              f"{n_sub} x {scene.dt:.3g} s ...", flush=True)
        compiles.on, compiles.n, compiles.seconds = True, 0, 0.0
        chunk = max(1, int(round(cfg.output.series_interval / dt_gas)))
        n_chunks = max(1, int(round(args.hold / (chunk * dt_gas))))
        regrowths, out = 0, state
        t0 = time.perf_counter()
        for _ in range(n_chunks):           # as FluidizationRun.run_chunk does
            cap = dem.table_capacity(out.dem)
            out = advance(program, out, chunk, chunk=chunk).state
            regrowths += dem.table_capacity(out.dem) != cap
        jax.block_until_ready(out)
        first = time.perf_counter() - t0
        compiles.on = False
        n_comp, t_comp = compiles.n, compiles.seconds
        start = out
        jax.block_until_ready(advance(program, start, args.steps, chunk=args.steps).state)
        times = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            jax.block_until_ready(advance(program, start, args.steps, chunk=args.steps).state)
            times.append(time.perf_counter() - t0)
        split = {}
        if not args.no_profile:
            jitted = jax.jit(lambda p, s: run_chunk(p, s, args.steps))
            jax.block_until_ready(jitted(program, start))
            split = {k: v / args.steps * 1e3
                     for k, v in xla_stats.profile_split(jitted, (program, start), SCOPES).items()}
        rows.append(dict(F=n_fibres, N=N, cells=grid.n_cells, n_sub=n_sub, dt=dt_gas,
                         first=first, n_comp=n_comp, t_comp=t_comp, regrown=regrowths,
                         best=min(times) / args.steps, median=float(np.median(times)) / args.steps,
                         split=split))
    print(f"\nhold of {args.hold} s at U = {args.U} m/s, then {args.steps} gas steps per timed "
          "run; times per gas step")
    hdr = ("| fibres | spheres | cells | n_sub | dt_gas s | hold s | compiles (s) | regrowths "
           "| best ms | median ms | best us/sphere | split ms: dem / mapping / gas / other |")
    print(hdr)
    print("|" + "---|" * (hdr.count("|") - 1))
    for r in rows:
        s = r["split"]
        parts = " / ".join(f"{s.get(k, float('nan')):.2f}" for k in SCOPES + ("other",))
        print(f"| {r['F']} | {r['N']} | {r['cells']} | {r['n_sub']} | {r['dt']:.2e} | "
              f"{r['first']:.1f} | {r['n_comp']} ({r['t_comp']:.1f}) | "
              f"{r['regrown']} | {r['best'] * 1e3:.1f} | "
              f"{r['median'] * 1e3:.1f} | {r['best'] / r['N'] * 1e6:.1f} | {parts} |")


if __name__ == "__main__":
    sys.exit(main())
