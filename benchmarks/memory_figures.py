"""Peak memory of a scene against its sizes: the figures of fibrejax/scene/budget.py.

    python benchmarks/memory_figures.py [--precision float32] [--quick]

Each case runs in a fresh process: build the quickstart scene with some sizes
changed (fibres, gas cells, box), start the coupled state and run two chunks of
the sweep, then report the peak resident memory of the second chunk with the
scene's spheres, neighbour slots, hashing cells (x cell capacity) and gas cells,
and the peak of the build (random insertion; fibrejax/scene/budget.py counts
that one from the insertion grid instead). A least-squares fit of

    run peak   = BASE + spheres * SPHERE + spheres * slots * SLOT + gas_cells * GAS_CELL
    build peak = BUILD_BASE + hash_cells * capacity * HASH_ENTRY + insertion grid (counted)

gives the constants; the cases change one size at a time so each is determined. Last, the
estimate of fibrejax.scene.budget is printed beside the measured peak of every case.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

import jax
import numpy as np

from fibrejax import config
from fibrejax.scene import budget

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
QUICK = os.path.join(ROOT, "configs", "quickstart.toml")

# (label, overrides): box 0.1 m cube unless changed, 2.5 mm spheres (AR 4), 8^3 gas cells; the
# big boxes insert their fibres in the lowest 5 cm (a small insertion grid)
BASE = ["domain.size=[0.1, 0.1, 0.1]", "grid.cells=[8, 8, 8]", "fibres.n_fibres=100",
        "protocol.velocities=[0.5]", "output.series_interval=0.002", "protocol.hold_time=0.01",
        "protocol.average_time=0.005"]
LOW = "domain.insert_height=0.05"
CASES = [
    ("base", []),
    ("spheres 16k", ["fibres.n_fibres=4000"]),
    ("spheres 16k, skin 1.0", ["fibres.n_fibres=4000", "dem.skin=1.0"]),
    ("hash, box 0.4 m", ["domain.size=[0.4, 0.4, 0.4]", LOW]),
    ("hash, box 0.6 m", ["domain.size=[0.6, 0.6, 0.6]", LOW]),
    ("gas 8^3, box 0.3 m, skin 2", ["domain.size=[0.3, 0.3, 0.3]", LOW, "dem.skin=2.0"]),
    ("gas 100^3", ["domain.size=[0.3, 0.3, 0.3]", LOW, "dem.skin=2.0", "grid.cells=[100, 100, 100]"]),
    ("gas 115^3", ["domain.size=[0.3, 0.3, 0.3]", LOW, "dem.skin=2.0", "grid.cells=[115, 115, 115]"]),
]
QUICK_CASES = ("base", "spheres 16k", "hash, box 0.4 m", "gas 8^3, box 0.3 m, skin 2", "gas 100^3")

# Peaks are read from /proc/self/status (VmHWM), reset in between (clear_refs 5), so that
# the insertion (numpy, during the build) and the compilation (first chunk) do not hide
# the memory of the run: "peak" is the high-water mark of a second chunk.
CHILD = r"""
import json, math, sys
def status(key):
    with open("/proc/self/status") as f:
        return next(int(l.split()[1]) * 1024 for l in f if l.startswith(key))
def reset_peak():
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")
from fibrejax import config, set_precision
from fibrejax.dem import neighbours
from fibrejax.scene import budget
from fibrejax.jobs.fluidization import FluidizationSetup
from fibrejax.runner import advance
cfg = config.load(sys.argv[1], sys.argv[2:])
set_precision(cfg.fidelity.precision)
reset_peak()
run = FluidizationSetup(cfg)
build = status("VmHWM")
U = cfg.protocol.velocities[0]
chunk = lambda s: advance(run.program(U), s, run.steps_per_chunk, chunk=run.steps_per_chunk).state
state = chunk(run.start_state(run.scene.state, U))
state.dem.spheres.x.block_until_ready()
reset_peak()
state = chunk(state)
state.dem.spheres.x.block_until_ready()
nb = state.dem.nbrs
cells, _ = neighbours.cell_grid(run.scene.system.spec)
print(json.dumps(dict(
    peak=status("VmHWM"), build=build,
    spheres=run.scene.model.n_spheres, slots=int(nb.idx.shape[1]),
    hash_entries=(math.prod(cells) + 1) * int(nb.cell_list_capacity or 0),
    insert_cells=budget.scene_sizes(cfg).insert_cells,
    gas_cells=math.prod(run.grid.shape))))
"""


def measure(overrides, precision):
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    args = [sys.executable, "-c", CHILD, QUICK] + BASE + overrides + [
        f'fidelity.precision="{precision}"']
    done = subprocess.run(args, env=env, capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"case {overrides} failed:\n{done.stderr[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def fit(rows):
    """Least squares of the run peaks for (BASE, SPHERE, SLOT, GAS_CELL) and of the build
    peaks, less the counted insertion grid, for (build base, HASH_ENTRY); bytes."""
    A = np.array([[1.0, r["spheres"], r["spheres"] * r["slots"], r["gas_cells"]] for r in rows])
    run, *_ = np.linalg.lstsq(A, np.array([r["peak"] for r in rows], float), rcond=None)
    B = np.array([[1.0, r["hash_entries"]] for r in rows])
    insertion = np.array([r["insert_cells"] * budget.INSERT_CELL_BYTES for r in rows])
    build, *_ = np.linalg.lstsq(B, np.array([r["build"] for r in rows], float) - insertion,
                                rcond=None)
    coef = dict(zip(("BASE", "SPHERE", "SLOT", "GAS_CELL"), run))
    coef.update(BUILD_BASE=build[0], HASH_ENTRY=build[1])
    return coef, A @ run - [r["peak"] for r in rows]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--precision", default="float32", choices=("float32", "float64"))
    p.add_argument("--quick", action="store_true", help="four cases only (no slot or 2nd points)")
    args = p.parse_args(argv)
    print(jax.devices())
    rows = []
    for label, ov in CASES:
        if args.quick and label not in QUICK_CASES:
            continue
        r = measure(ov, args.precision)
        r.update(label=label, overrides=ov + [f'fidelity.precision="{args.precision}"'])
        rows.append(r)
        print(f"{label:<28} peak {r['peak'] / 2**20:7.1f} MiB (build {r['build'] / 2**20:7.1f})  "
              f"spheres {r['spheres']:6d}  "
              f"slots {r['slots']:3d}  hash entries {r['hash_entries']:9d}  "
              f"gas cells {r['gas_cells']:7d}", flush=True)
    if len(rows) >= 5:
        coef, resid = fit(rows)
        print("fit (bytes): " + ", ".join(f"{k} = {v:.4g}" for k, v in coef.items()))
        print("run-peak residuals (MiB): " + ", ".join(f"{v / 2**20:.1f}" for v in resid))
    for r in rows:
        est, _ = budget.estimate_bytes(config.load(QUICK, BASE + r["overrides"]))
        print(f"{r['label']:<28} measured max {max(r['peak'], r['build']) / 2**20:7.1f} MiB, "
              f"fibrejax.scene.budget estimate {est / 2**20:7.1f} MiB")


if __name__ == "__main__":
    main()
