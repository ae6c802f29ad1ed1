"""Coverage of the calibration's standard errors, before and after issue 20's fix, and its plot.

    python benchmarks/calibration_coverage.py BED [--parts linear,nonlinear] [--json OUT.json]
    python benchmarks/calibration_coverage.py --plot OUT.json [OUT2.json ...] --png docs/calibration_coverage.png

BED: the bed of configs/calibrate.toml (e.g. the bed.h5 a ``fibrejax calibrate
configs/calibrate.toml`` run keeps). The same data sets and fits as the tests
(tests/test_calibration.py: ``test_standard_errors_cover_the_scatter_of_linearised_fits``,
2000 fits per case of the model linearised at the truth, and
``test_standard_errors_cover_the_scatter_of_nonlinear_fits``, 200 Gauss-Newton fits per case
of the real model, vmapped): the fraction of fits with |error| < 1 and < 2 standard errors,
per constant, with sigma given and without (residual-scaled), with the fixed covariance
s^2 A (A H A)^-1 A and with the old one s^2 (A H A)^-1 / (a a) (its standard errors are the
fixed ones / theta_j^2), beside the reference fractions (normal; Student's t with n - P = 4
degrees of freedom) and their binomial 99.9 % intervals. Cost: the nonlinear part ~6 CPU
minutes on 2 cores (the linearised part seconds, after compiling).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


def measure(bed: str, parts) -> dict:
    sys.path.insert(0, os.path.join(os.path.dirname(HERE), "tests"))
    import jax
    jax.config.update("jax_enable_x64", True)
    import test_calibration as T
    from scipy import stats

    from fibrejax.jobs.calibration import CalibrationSetup, bed_from_file
    cfg = T._cfg(bed)
    setup = CalibrationSetup(cfg, bed_from_file(cfg, bed))
    sp = setup.space
    truth = np.array(sp.base)
    for name, f in T.TRUTH.items():
        truth[sp.names.index(name)] *= f
    dp_true = setup.objective._run(truth, 0.0, np.zeros(len(T.U)))[0]
    th_true = np.array([truth[p.index] for p in sp.fitted])
    J = setup.objective.jacobian(truth)
    n, P = J.shape
    out = {}
    for kind in parts:
        rng = np.random.default_rng(20 if kind == "linear" else 2020)   # the tests' seeds
        m = 2000 if kind == "linear" else 200
        for sg in (True, False):
            D, sigma = T._noisy_data(rng, dp_true, m, sg)
            t0 = time.perf_counter()
            if kind == "linear":
                W = 1.0 / sigma ** 2 if sg else 1.0 / D ** 2
                H = np.einsum("ni,mn,nj->mij", J, W, J)
                g = np.einsum("ni,mn->mi", J, W * (D - dp_true))
                delta = np.linalg.solve(H, g[..., None])[..., 0]
                model, theta = dp_true + delta @ J.T, th_true + delta
                Jm = np.broadcast_to(J, (m, n, P))
            else:
                theta, model, Jm, _ = T._gauss_newton_fits(setup, truth, dp_true, J, D, sigma, sg)
            seconds = time.perf_counter() - t0
            se, chi2 = T._analyse_fits(Jm, D, sigma, theta, model, sg, sp.fitted_names)
            err = theta - th_true
            ref = T._coverage_reference(n - P, sg)
            frac = lambda s: [[float(np.mean(np.abs(err[:, j]) < k * s[:, j])) for k in (1, 2)]
                              for j in range(P)]
            bounds = [[float(stats.binom.ppf(q, m, p) / m) for q in (5e-4, 1 - 5e-4)]
                      for p in ref]
            key = f"{kind}, sigma {'given' if sg else 'not given'}"
            out[key] = dict(names=list(sp.fitted_names), m=m, after=frac(se),
                            before=frac(se / theta ** 2), reference=ref.tolist(), bounds=bounds,
                            mean_chi2_per_dof=float(np.mean(chi2)) if sg else None,
                            fit_seconds=seconds)
            print(key, json.dumps(out[key]), flush=True)
    return out


def plot(results: dict, png: str) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    keys = list(results)
    fig = Figure(figsize=(3.2 * len(keys), 3.6), dpi=120, layout="constrained")
    FigureCanvasAgg(fig)
    for i, key in enumerate(keys):
        r = results[key]
        ax = fig.add_subplot(1, len(keys), i + 1)
        for k, level in enumerate(("1 s.e.", "2 s.e.")):
            lo, hi = r["bounds"][k]
            ax.axhspan(lo, hi, color="0.85", zorder=0)
            ax.axhline(r["reference"][k], color="0.5", lw=0.8)
            for j, name in enumerate(r["names"]):
                x = k * 3 + j
                ax.plot(x, r["before"][j][k], "x", color="C3",
                        label="before the fix" if (k, j) == (0, 0) else None)
                ax.plot(x, r["after"][j][k], "o", color="C0",
                        label="after" if (k, j) == (0, 0) else None)
        ax.set_xticks([0, 1, 3, 4], [f"{n}\n< {lv}" for lv in ("1 s.e.", "2 s.e.")
                                     for n in r["names"]])
        ax.set_ylim(0, 1.02)
        ax.set_title(f"{key} ({r['m']} fits)", fontsize=8)
        if i == 0:
            ax.set_ylabel("fraction of fits with |error| < k s.e.")
            ax.legend(fontsize=7, loc="center right")
    fig.suptitle("coverage of the calibration's standard errors (grey: binomial 99.9 % "
                 "interval of the reference)", fontsize=9)
    fig.savefig(png)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bed", nargs="?")
    ap.add_argument("--parts", default="linear,nonlinear")
    ap.add_argument("--json")
    ap.add_argument("--plot", nargs="+", help="JSON files of earlier measurements to plot")
    ap.add_argument("--png", default="calibration_coverage.png")
    a = ap.parse_args()
    if a.plot:
        results = {}
        for path in a.plot:
            results.update(json.load(open(path)))
        plot(results, a.png)
        print(f"wrote {a.png}")
        return
    results = measure(a.bed, a.parts.split(","))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(results, f, indent=1)


if __name__ == "__main__":
    main()
