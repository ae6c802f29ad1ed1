"""Deposit every paper case dry (configs/paper/caseNN.toml with gas.enabled = false).

Each case runs as `fibrejax run` would run it (the deposition job: the fall at
deposition.modulus, the staged stiffening to the paper's moduli, the settle rule), into
OUT/caseNN; the table gives the bed height (eq 4.1), the initial porosity, whether the bed
settled, the simulated fall time, the steps and the wall time. A stopped sweep continues
where it stopped (each case's checkpoint; finished cases are read back, not rerun).

    .venv/bin/python benchmarks/paper_depositions.py [--out runs/paper-dry] [--cases 1 4 10]
        [--set section.key=value ...]
"""
from __future__ import annotations

import argparse
import glob
import os
import time

from fibrejax import config, set_precision
from fibrejax.jobs import run_job
from fibrejax.io.results import read_results
from fibrejax.progress import TqdmMeter

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default=os.path.join("runs", "paper-dry"))
    p.add_argument("--cases", type=int, nargs="*", default=None)
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    a = p.parse_args(argv)
    files = sorted(glob.glob(os.path.join(ROOT, "configs", "paper", "case*.toml")))
    rows = []
    for path in files:
        case = int(os.path.basename(path)[4:6])
        if a.cases and case not in a.cases:
            continue
        cfg = config.load(path, ["gas.enabled=false"] + a.set)
        set_precision(cfg.fidelity.precision)
        out = os.path.join(a.out, f"case{case:02d}")
        results = os.path.join(out, "results.h5")
        t0 = time.perf_counter()
        if not os.path.exists(results):
            resume = os.path.exists(os.path.join(out, "checkpoint.h5"))
            run_job(cfg, out, meter=TqdmMeter(), resume=resume, quiet=True)
        dep = read_results(results, snapshots=False)["deposition"]["attrs"]
        rows.append((case, cfg.fibres.spheres_per_fibre, cfg.fibres.n_fibres, cfg.material.E_b,
                     dep, time.perf_counter() - t0))
        print(f"case {case:02d}: H {1e3 * dep['bed_height']:.1f} mm, porosity "
              f"{dep['porosity']:.4f}, settled {dep['settled']}", flush=True)
    print("| case | AR | fibres | E_b (Pa) | H (mm) | porosity | settled | fall (s) | steps | wall (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for case, n, F, Eb, dep, wall in rows:
        print(f"| {case} | {n} | {F} | {Eb:.1e} | {1e3 * dep['bed_height']:.1f} | "
              f"{dep['porosity']:.4f} | {dep['settled']} | {dep['simulated_time']:.3f} | "
              f"{dep['steps']} | {dep['wall_seconds']:.0f} |")


if __name__ == "__main__":
    main()
