"""Issue 20's user case, rerun: a dynamic packed-bed sweep of 110 spheres at c0 = 0.57,
c1 = 5.6, its results.h5 as the calibration's bed and data (docs/calibration.md, "The issue's
case, rerun").

    python benchmarks/calibration_user_case.py OUT [--pressure plenum|face] [--rows 1,2,3]

Writes OUT/fluid110.toml and runs it (``fibrejax run``: deposition, then the sweep, ~4.5 min
on the shared 2-core machine), then fits from the law's defaults (c0 = 0.63, c1 = 4.8) with
L-BFGS: row 1 the noise-free results.h5, row 2 the same with 2 % Gaussian noise (seed 2) and
sigma = 2 % given (a CSV), row 3 (c0, c1, chi0) on the noise-free data. Prints one JSON line
per row: fitted value, s.e., error / s.e., chi^2 / dof, condition number, the words on what is
not determined, the wall time.
"""
from __future__ import annotations

import argparse
import json
import os
import time

import h5py
import numpy as np

CONFIG = """# The issue-20 user's run: 110 spheres of 3.969 mm, a dynamic (not frozen) packed-bed sweep
# at Di Felice c0 = 0.57, c1 = 5.6; its results.h5 is then the calibration's bed and data.
[scene]
name = "fluid110"
seed = 3

[fibres]
n_fibres = 110
spheres_per_fibre = 1
d_eq = 3.969e-3

[material]
E_c = 4.4e6
E_b = 4.4e6

[domain]
size = [0.016, 0.06, 0.016]

[dem]
chunk_steps = 1000

[deposition]
time = 0.25
settle_velocity = 2e-3

[gas]
enabled = true

[drag]
law = "di_felice"
constants = { c0 = 0.57, c1 = 5.6 }

[grid]
cell_size = 2.0

[protocol]
velocities = [0.05, 0.1, 0.2, 0.3, 0.4, 0.5]
hold_time = 0.2
average_time = 0.1
mode = "ascending"

[output]
series_interval = 0.01
snapshot_interval = 0.1

[fidelity]
precision = "float64"
"""
TRUTH = {"c0": 0.57, "c1": 5.6}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out")
    ap.add_argument("--pressure", default="plenum", choices=("plenum", "face"))
    ap.add_argument("--rows", default="1,2,3")
    a = ap.parse_args()
    from fibrejax import config, set_precision
    from fibrejax.cli import main as cli
    from fibrejax.jobs import run_job
    set_precision("float64")
    os.makedirs(a.out, exist_ok=True)
    toml = os.path.join(a.out, "fluid110.toml")
    with open(toml, "w") as f:
        f.write(CONFIG)
    res = os.path.join(a.out, "fluid110", "results.h5")
    if not os.path.exists(res):
        assert cli(["run", toml, "--out", os.path.dirname(res)]) == 0
    base = [f'calibration.bed="{res}"', 'calibration.optimizer="lbfgs"', "calibration.steps=60",
            f'calibration.pressure="{a.pressure}"', "drag.constants={}"]
    col = "pressure_drop_plenum" if a.pressure == "plenum" else "pressure_drop"
    with h5py.File(res, "r") as f:
        U, D = f["summary/U"][()], f[f"summary/{col}"][()]
    for row in a.rows.split(","):
        sets = list(base)
        if row == "2":
            rng = np.random.default_rng(2)
            sigma = 0.02 * D
            noisy = D + sigma * rng.standard_normal(len(D))
            csv = os.path.join(a.out, f"noisy_{a.pressure}.csv")
            with open(csv, "w") as f:
                f.write(f"U,pressure_drop_{a.pressure},uncertainty\n")
                f.writelines(f"{float(u)!r},{float(d)!r},{float(s)!r}\n"
                             for u, d, s in zip(U, noisy, sigma))
            sets.append(f'calibration.data="{csv}"')
        else:
            sets.append(f'calibration.data="{res}"')
        if row == "3":
            sets.append('calibration.parameters=["c0", "c1", "chi0"]')
        cfg = config.load(toml, sets)
        t0 = time.perf_counter()
        r = run_job(cfg, os.path.join(a.out, f"fit_{a.pressure}_{row}"), job="calibration",
                    overwrite=True)
        names = list(cfg.calibration.parameters)
        line = {n: dict(value=float(v), se=float(s),
                        error_over_se=float((v - TRUTH[n]) / s) if n in TRUTH else None)
                for n, v, s in zip(names, r["theta_final"], r["standard_error"])}
        line.update(row=row, pressure=a.pressure, chi2_per_dof=r["chi2_per_dof"],
                    chi2_far=r["chi2_far"], condition_number=r["condition_number"],
                    undetermined=r["undetermined"], status=r["status"],
                    wall_seconds=time.perf_counter() - t0)
        print(json.dumps(line), flush=True)


if __name__ == "__main__":
    main()
