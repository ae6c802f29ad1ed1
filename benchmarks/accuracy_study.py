"""Speed against accuracy: each fidelity knob alone and each preset, against a reference, seeds as the noise floor.

    .venv/bin/python benchmarks/accuracy_study.py [--kinds spheres,ar3,ar6,ar6flex]
        [--runs E4.4e5,float32@5,...] [--seeds 4] [--host-devices 2] [--out runs/accuracy]
    .venv/bin/python benchmarks/accuracy_study.py --report [--out runs/accuracy]

Four small beds in the quickstart's box (40 x 100 x 24 mm, 24 mm the paper's depth b), the
paper's d_eq = 3.969 mm and rho_f = 500 kg/m^3: ``spheres`` (480 spheres, AR 1), ``ar3`` and
``ar6`` (240 stiff fibres of 3 and 6 spheres, E_b = E_c) and ``ar6flex`` (240 AR 6 fibres,
E_b = 4.4e4 Pa): beds 3 to 5 gas cells deep. Each run is
one fibrejax job (deposition, then an ascending sweep 0.3 ... 1.8 m/s, 0.2 s per velocity,
the last 0.1 s averaged) for several insertion seeds at once (an ensemble over
``scene.seed``, its member axis sharded over ``--host-devices`` XLA host devices).

A run is a kind plus a set of config overrides (RUNS below); every setting not named is
the paper's: float64, Thornton-Yin, 0.4 of the critical step, gas cells of 2 sphere
diameters, CIC mapping, bonded fibres. ``E4.4e5`` ... ``E4.4e9`` set the contact modulus
(and E_b of the stiff kinds); above 4.4e6 Pa the fall is at 4.4e6 and the bed is then
stiffened, as configs/paper/ do. ``x@5`` is knob x alone at E = 4.4e5 Pa, compared with
``E4.4e5`` (knobs that leave the step alone cost the same at any modulus, and at 4.4e5 a
run takes 1/100 of the paper modulus' steps); the moduli, and ``rigid@9``, are compared
with the stiffest bonded run of the kind that was affordable (reference_of), ``rigid@6``
with ``E4.4e6``, ``float32@7`` and ``float32@9`` with float64 at the same modulus.

Per member (seed) it records U_mf (where the Ergun-shaped fit of the packed branch meets
W/A: fibrejax.analysis.fluidization.umf_weight_intersection; the job's own data-defined
U_mf beside it), the packed-bed pressure
drop at 0.6 m/s over W/A, the mean pressure drop over W/A of the fluidized rows
(U >= U_mf), the initial porosity, H/H_mf at the top velocity (1.8 m/s: 1.5 U_mf is above
the sweep for AR 6), the vertical fraction and the mixing
rate (means over the fluidized rows), S_mean (mean over all rows), and the cost: wall
seconds per member (the job's wall time less XLA compilation, over the members), per
simulated second, and sphere-steps
per second. The costs of finished runs are kept in OUT/costs.csv and the runs' results.h5
files in OUT/KIND/RUN; finished runs are not rerun (a stopped study goes on).

``--report`` prints, per kind, each run's mean +- standard deviation over the seeds, its
DEM steps and measured wall time relative to its reference, its difference from the
reference in units of the noise floor z (the two runs' seed-to-seed standard errors of the
mean, combined in quadrature) and the largest |z| over DECISION, and writes OUT/pareto.png (cost against error).
"""
from __future__ import annotations

import argparse
import csv
import math
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# --- the beds -----------------------------------------------------------------------------
D_EQ = 3.969e-3
BOX = [0.040, 0.100, 0.024]
KINDS = {
    "spheres": dict(n_fibres=480, spheres_per_fibre=1, E_b=None),
    "ar3": dict(n_fibres=240, spheres_per_fibre=3, E_b=None),
    "ar6": dict(n_fibres=240, spheres_per_fibre=6, E_b=None),
    "ar6flex": dict(n_fibres=240, spheres_per_fibre=6, E_b=4.4e4),
}
VELOCITIES = [0.3, 0.6, 0.9, 1.2, 1.5, 1.8]
PAPER_E = 4.4e9
SOFT_E = 4.4e5

# --- the runs: overrides on top of the kind's base (the paper reference) ------------------
# E_c (and E_b of the stiff kinds, "E" below) as a value; the fall is at min(E, 4.4e6).
PAPER = {"fidelity.precision": "float64", "dem.tangential": "thornton-yin",
         "dem.dt_fraction": 0.4, "grid.cell_size": 2.0, "gas.kernel": "cic",
         "fibres.model": "bonded", "gas.advection_damping": 0.0}
KNOBS = {
    "float32": {"fidelity.precision": "float32"},
    "dt0.5": {"dem.dt_fraction": 0.5},
    "dt0.2": {"dem.dt_fraction": 0.2},
    "cell3": {"grid.cell_size": 3.0},
    "tsc": {"gas.kernel": "tsc"},
    "mindlin": {"dem.tangential": "mindlin-coulomb"},
    "rigid": {"fibres.model": "rigid"},
    "damp": {"gas.advection_damping": 1.0},
}
# the modulus runs: E4.4e5 ... E4.4e9 (E_c, and E_b of the stiff kinds)
RUNS = {f"E{E:.1e}".replace("e+0", "e"): {"E": E} for E in (SOFT_E, 4.4e6, 4.4e7, PAPER_E)}
RUNS.update({f"{k}@5": {"E": SOFT_E, **v} for k, v in KNOBS.items()})
RUNS["float32-damp@5"] = {"E": SOFT_E, **KNOBS["float32"], **KNOBS["damp"]}
RUNS["rigid@6"] = {"E": 4.4e6, **KNOBS["rigid"]}
RUNS["rigid@9"] = {"E": PAPER_E, **KNOBS["rigid"]}
# float32 at a stiff modulus (compensated positions): against float64 at the same modulus
RUNS["float32@9"] = {"E": PAPER_E, **KNOBS["float32"]}
RUNS["float32@7"] = {"E": 4.4e7, **KNOBS["float32"]}
# the presets (fibrejax.config.presets) on the paper's moduli: only the preset is set
RUNS.update({f"preset-{p}": {"E": PAPER_E, "fidelity.preset": p} for p in ("balanced", "fast")})
# the balanced preset as it was first chosen (contact modulus capped at 4.4e6 Pa), kept for
# the comparison that moved its cap to 4.4e7 (docs/accuracy.md, "AR 6 at the paper's modulus")
RUNS["preset-balanced@cap6"] = {"E": PAPER_E, "fidelity.preset": "balanced",
                                "fidelity.contact_modulus_cap": 4.4e6}
# the same comparisons again with the gas's freeboard damping on both sides (``+damp``;
# ``damp@5`` is E4.4e5 with it): the damping tightens the AR 6 noise floor
for _base in ("E4.4e6", "E4.4e7", "E4.4e9", "rigid@6", "rigid@9", "rigid@5", "mindlin@5",
              "dt0.5@5", "float32@7"):
    RUNS[_base + "+damp"] = {**RUNS[_base], **KNOBS["damp"]}
BASE5 = "E4.4e5"
# runs also compared with E4.4e6: rigid fibres with soft contacts against stiff bonded ones,
# and the soft modulus against the stiff one with the freeboard damping on both sides
# (and the presets, which run with the job's default damping, against the damped stiff run)
EXTRA_PAIRS = (("rigid@5", "E4.4e6"), ("rigid@5+damp", "E4.4e6+damp"),
               ("damp@5", "E4.4e6+damp"), ("preset-balanced", "E4.4e6+damp"),
               ("preset-fast", "E4.4e6+damp"), ("float32-damp@5", "damp@5"),
               ("preset-balanced", "E4.4e9+damp"), ("preset-fast", "E4.4e9+damp"),
               ("preset-balanced@cap6", "E4.4e9+damp"), ("preset-balanced@cap6", "E4.4e6+damp"),
               ("E4.4e6+damp", "E4.4e7+damp"), ("rigid@9+damp", "E4.4e7+damp"),
               ("damp@5", "E4.4e9+damp"), ("dt0.5@5+damp", "E4.4e9+damp"),
               ("mindlin@5+damp", "E4.4e9+damp"))


def damped(run: str) -> str:
    """The name of ``run`` with the freeboard damping on (``damp@5`` for E4.4e5)."""
    return "damp@5" if run == BASE5 else run + "+damp"


def reference_of(run: str, present: set) -> str | None:
    """The run ``run`` is compared with: a knob at 4.4e5 Pa with E4.4e5 (the same modulus,
    every other knob at the paper's setting); a modulus (and rigid@6/9) with the stiffest
    bonded paper-setting run of the kind that is present (the paper's 4.4e9 where it was
    affordable). A ``+damp`` run is compared with the damped version of its base's reference."""
    if run.endswith("+damp"):
        undamped = {r for r in RUNS if damped(r) in present}
        ref = reference_of(run[:-len("+damp")], undamped)
        return damped(ref) if ref else None
    if run.endswith("@5"):
        return BASE5
    if run == "rigid@6":
        return "E4.4e6"
    if run.startswith("float32@"):                # float64 at the same modulus
        return {"float32@7": "E4.4e7", "float32@9": "E4.4e9"}[run]
    ladder = [r for r in ("E4.4e9", "E4.4e7", "E4.4e6", "E4.4e5") if r in present]
    top = ladder[0] if ladder else None
    return None if run == top else top


def kind_config(kind: str, run: str, seeds: list[int]):
    """The typed config of one run of one kind (an ensemble over the seeds)."""
    from fibrejax.config import from_dict
    k, r = KINDS[kind], dict(RUNS[run])
    E = r.pop("E")
    stiff = k["E_b"] is None
    d = {"scene": {"name": f"accuracy-{kind}-{run}", "seed": seeds[0]},
         "fibres": {"n_fibres": k["n_fibres"], "spheres_per_fibre": k["spheres_per_fibre"],
                    "d_eq": D_EQ},
         "material": {"E_c": E, "E_b": E if stiff else k["E_b"]},
         "domain": {"size": BOX},
         "dem": {"chunk_steps": 2000},
         "deposition": {"time": 0.3, "settle_velocity": 5e-3,
                        "modulus": 4.4e6 if E > 4.4e6 else 0.0},
         "gas": {"enabled": True, "cfl": 0.3},
         "drag": {"law": "di_felice"},
         "protocol": {"velocities": VELOCITIES, "hold_time": 0.2, "average_time": 0.1},
         "output": {"snapshot_interval": 10.0, "series_interval": 0.005,
                    "checkpoint_interval": 300.0},
         "ensemble": {"vary": "scene.seed", "values": [float(s) for s in seeds]}}
    knobs = r if "fidelity.preset" in r else {**PAPER, **r}
    for key, value in knobs.items():
        section, name = key.split(".")
        d.setdefault(section, {})[name] = value
    return from_dict(d)


# --- one run ------------------------------------------------------------------------------
COSTS = ["kind", "run", "seed", "n_spheres", "dt_dem", "sim_time", "wall_per_member",
         "compile_s", "wall_per_sim_s", "sphere_steps_per_s"]
COST_FILES = ("costs.csv", "rows.csv")      # rows.csv: the first runs' file (same columns)


def member_metrics(m: dict) -> dict:
    """The study's numbers of one member of a results file (read_results' dict): U_mf by
    the weight intersection (umf_weight_intersection: the study's short holds of slugging
    beds rarely give the job's data-defined plateau two points) and the job's own (NaN
    where it found no plateau); the fluidized rows are U >= the first."""
    import numpy as np

    from fibrejax.analysis.fluidization import umf_weight_intersection
    a, s = m["attrs"], m["summary"]
    U = np.asarray(s["U"], float)
    W = float(a["bed_weight_per_area"])
    dp = np.asarray(s["pressure_drop_plenum"], float)
    U_mf = umf_weight_intersection(U, dp, W)
    fl = U >= U_mf if math.isfinite(U_mf) else np.zeros_like(U, bool)
    mean = lambda k: float(np.nanmean(np.asarray(s[k], float)[fl])) if fl.any() else math.nan
    H = np.asarray(s["bed_height"], float)
    H_mf = float(np.interp(U_mf, U, H)) if math.isfinite(U_mf) else math.nan
    top = float(H[-1]) / H_mf if math.isfinite(H_mf) else math.nan
    return {"U_mf": U_mf, "U_mf_job": float(a["U_mf"]),
            "plateau_over_W": float(np.mean(dp[fl])) / W if fl.any() else math.nan,
            "porosity": float(a["porosity_initial"]), "H_over_Hmf_top": top,
            "vertical_fraction": mean("vertical_fraction"), "mixing_rate": mean("mixing_rate"),
            "S_mean": float(np.nanmean(np.asarray(s["S_mean"], float))),
            "dp_packed_over_W": float(dp[1]) / W,
            "sim_time": float(np.asarray(m["timeseries"]["time"])[-1]),
            "dt_dem": float(a["dt_dem"])}


def run_one(kind: str, run: str, seeds: list[int], out: str) -> list[dict]:
    import jax

    from fibrejax import set_precision
    from fibrejax.jobs import run_job
    from fibrejax.io.results import read_results

    compile_s = [0.0]

    def listen(name, secs, **kw):
        if "backend_compile" in name:
            compile_s[0] += secs
    jax.monitoring.register_event_duration_secs_listener(listen)
    cfg = kind_config(kind, run, seeds)
    set_precision(cfg.fidelity.precision)
    folder = os.path.join(out, kind, run)
    t0 = time.perf_counter()
    run_job(cfg, folder, overwrite=True, quiet=True)
    wall = time.perf_counter() - t0
    res = read_results(os.path.join(folder, "results.h5"), snapshots=False)
    N = cfg.fibres.n_fibres * cfg.fibres.spheres_per_fibre
    rows = []
    for seed, m in zip(seeds, res["members"]):
        r = member_metrics(m)
        per = (wall - compile_s[0]) / len(seeds)
        r.update(kind=kind, run=run, seed=seed, n_spheres=N, wall_per_member=per,
                 compile_s=compile_s[0], wall_per_sim_s=per / r["sim_time"],
                 sphere_steps_per_s=N * r["sim_time"] / r["dt_dem"] / per)
        rows.append(r)
    return rows


def done_runs(out: str) -> set:
    done = set()
    for name in COST_FILES:
        if os.path.exists(os.path.join(out, name)):
            with open(os.path.join(out, name)) as f:
                done |= {(r["kind"], r["run"]) for r in csv.DictReader(f)}
    return done


def append_rows(path: str, rows: list[dict]) -> None:
    new = not os.path.exists(path)
    with open(path, "a", newline="") as f:
        w = csv.DictWriter(f, COSTS)
        if new:
            w.writeheader()
        for r in rows:
            w.writerow({k: r[k] for k in COSTS})


# --- the report ---------------------------------------------------------------------------
METRICS = ["U_mf", "dp_packed_over_W", "plateau_over_W", "porosity", "H_over_Hmf_top", "vertical_fraction",
           "mixing_rate", "S_mean"]


# the metrics a knob's verdict is taken over: the mixing rate of 0.1 s windows is quantized
# (one fibre crossing the bed's middle is 8.7 %/s here) and S_mean is 0 for rigid fibres by
# construction, so both are shown but left out of the largest |z|
DECISION = ["U_mf", "dp_packed_over_W", "plateau_over_W", "porosity", "H_over_Hmf_top",
            "vertical_fraction"]


def read_rows(out: str) -> dict:
    """{(kind, run): {field: [per seed]}}: the costs from the CSV files, the metrics
    recomputed from each run's results.h5 (member_metrics), seeds in member order."""
    import numpy as np

    from fibrejax.io.results import read_results
    rows: dict = {}
    for name in COST_FILES:
        if os.path.exists(os.path.join(out, name)):
            with open(os.path.join(out, name)) as f:
                for r in csv.DictReader(f):
                    rows.setdefault((r["kind"], r["run"]), []).append(
                        {k: float(r[k]) for k in COSTS[2:]})
    data = {}
    for (kind, run), cost in rows.items():
        res = read_results(os.path.join(out, kind, run, "results.h5"), snapshots=False)
        metrics = [member_metrics(m) for m in res["members"]]
        d = {f: np.array([c[f] for c in cost]) for f in COSTS[2:]}
        d.update({f: np.array([m[f] for m in metrics]) for f in metrics[0]})
        data[(kind, run)] = d
    return data


def stats(x):
    """Mean, standard deviation and standard error of the finite entries."""
    import numpy as np
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return math.nan, math.nan, math.nan
    sd = float(np.std(x, ddof=1)) if len(x) > 1 else math.nan
    return float(np.mean(x)), sd, sd / math.sqrt(len(x))


def compare(run: dict, ref: dict, metric: str):
    """(relative difference of the means, difference in noise-floor units): the noise
    floor of a difference of two seed means is sqrt(se_run^2 + se_ref^2)."""
    m, _, se = stats(run[metric])
    m0, _, se0 = stats(ref[metric])
    rel = (m - m0) / abs(m0) if m0 else math.nan
    floor = math.hypot(se, se0)
    z = (m - m0) / floor if floor > 1e-9 * max(abs(m0), 1e-300) else math.nan
    return rel, z


def report(out: str) -> None:
    import numpy as np
    data = read_rows(out)
    kinds = [k for k in KINDS if any(key[0] == k for key in data)]
    pareto = []
    for kind in kinds:
        runs = [r for r in RUNS if (kind, r) in data]
        print(f"\n### {kind}: mean +- sd over seeds\n")
        print("| run | seeds | " + " | ".join(METRICS) + " | s wall / s sim | sphere-steps/s |")
        print("|---|---|" + "---|" * (len(METRICS) + 2))
        for r in runs:
            d = data[(kind, r)]
            cells = []
            for mname in METRICS:
                m, sd, _ = stats(d[mname])
                cells.append(f"{m:.4g} +- {sd:.2g}")
            print(f"| {r} | {len(d['seed'])} | " + " | ".join(cells) +
                  f" | {np.median(d['wall_per_sim_s']):.3g} | "
                  f"{np.median(d['sphere_steps_per_s']):.3g} |")
        print(f"\n{kind}: against the reference (relative difference; in noise-floor units z)\n")
        print("| run | against | DEM steps | wall speed-up | " + " | ".join(METRICS) +
              " | largest \\|z\\| |")
        print("|---|---|---|---|" + "---|" * (len(METRICS) + 1))
        pairs = [(r, reference_of(r, set(runs))) for r in runs]
        # the presets' combinations measured against the stiff reference as well
        pairs += [(r, ref) for r, ref in EXTRA_PAIRS if r in runs and ref in runs]
        for r, ref in pairs:
            if ref is None or (kind, ref) not in data:
                continue
            d, d0 = data[(kind, r)], data[(kind, ref)]
            speed = np.median(d0["wall_per_sim_s"]) / np.median(d["wall_per_sim_s"])
            cells, zs = [], []
            for mname in METRICS:
                rel, z = compare(d, d0, mname)
                cells.append(f"{100 * rel:+.1f} % ({z:+.1f})")
                if math.isfinite(z) and mname in DECISION:
                    zs.append(abs(z))
            zmax = max(zs) if zs else math.nan
            steps = float(np.median(d0["dt_dem"]) / np.median(d["dt_dem"]))
            print(f"| {r} | {ref} | {steps:.3g}x | {speed:.2f}x | " + " | ".join(cells) +
                  f" | {zmax:.1f} |")
            rel_umf, _ = compare(d, d0, "U_mf")
            pareto.append((kind, r, ref, speed, abs(rel_umf), zmax))
    if pareto:
        write_pareto(out, pareto)


def write_pareto(out: str, points: list) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    markers = dict(zip(KINDS, "osD^"))
    for kind, r, ref, speed, err, z in points:
        for ax, y in zip(axes, (100 * err, z)):
            ax.scatter(speed, y, marker=markers[kind], color="C1" if ref == BASE5 else "C0")
            ax.annotate(r, (speed, y), fontsize=7, xytext=(3, 2), textcoords="offset points")
    axes[0].set_ylabel("|U_mf error| (%)")
    axes[1].set_ylabel("largest |difference| / noise floor over the metrics")
    axes[1].axhline(2.0, color="k", lw=0.8, ls="--")
    for ax in axes:
        ax.set_xscale("log")
        ax.set_xlabel("speed-up (reference wall s per simulated s / the run's)")
    fig.suptitle("fibrejax accuracy study (benchmarks/accuracy_study.py): o spheres, s AR 3, "
                 "D AR 6, ^ AR 6 flexible\nblue: moduli against the stiffest affordable run; "
                 "orange: knobs at 4.4e5 Pa against E4.4e5", fontsize=9)
    fig.tight_layout()
    path = os.path.join(out, "pareto.png")
    fig.savefig(path, dpi=120)
    print(f"\nwrote {path}")


def extrapolate(rates: dict, gas_ms: float) -> None:
    """What each preset makes of the paper's case 10 (10,368 spheres, AR 6) and case 1 (864
    spheres): DEM and gas steps of the whole run (deposition.time + every velocity's hold,
    configs/paper/), and the wall time at the measured DEM throughput ``rates``
    (sphere-steps/s per bed size class, "small" < 5,000 spheres, and precision, from
    bench_dem.py) plus ``gas_ms`` per gas step."""
    from fibrejax import config
    from fibrejax.config.presets import PRESETS
    from fibrejax.scene.build import fibre_model, params_from_config, time_step
    from fibrejax.scene.gas import (gas_dt_and_substeps, gas_params_from_config,
                                         grid_from_config)
    from fibrejax.scene.sizes import sphere_diameter
    print("| case | preset | precision | fibres | DEM step (s) | DEM steps | gas steps | "
          "DEM sphere-steps/s used | wall (h) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for case in ("case10", "case01"):
        path = os.path.join(ROOT, "configs", "paper", f"{case}.toml")
        base = config.load(path)
        for preset in ("", "paper", "balanced", "fast"):
            raw = config.to_dict(base)
            for key in PRESETS.get(preset or "paper", {}):      # the file's own keys give way
                section, name = key.split(".")
                raw[section].pop(name, None)
            raw["fidelity"]["preset"] = preset
            cfg = config.from_dict(raw) if preset else base
            params = params_from_config(cfg)
            dt = time_step(cfg, params)
            grid = grid_from_config(cfg, sphere_diameter(cfg))
            dt_gas, n_sub = gas_dt_and_substeps(cfg, grid, gas_params_from_config(cfg), dt)
            T = cfg.deposition.time + len(cfg.protocol.velocities) * cfg.protocol.hold_time
            N = cfg.fibres.n_fibres * cfg.fibres.spheres_per_fibre
            steps, gas_steps = T / dt, T / dt_gas
            rate = rates[("small" if N < 5000 else "large", cfg.fidelity.precision)]
            wall = steps * N / rate + gas_steps * gas_ms * 1e-3
            print(f"| {case[4:]} | {preset or '(config as written)'} | "
                  f"{cfg.fidelity.precision} | {fibre_model(cfg) if cfg.fibres.spheres_per_fibre > 1 else 'spheres'} | {dt:.3g} | {steps:.3g} | "
                  f"{gas_steps:.3g} | {rate:.3g} | {wall / 3600:.3g} |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kinds", default=",".join(KINDS))
    ap.add_argument("--runs", default=",".join(RUNS))
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--host-devices", type=int, default=2)
    ap.add_argument("--out", default=os.path.join("runs", "accuracy"))
    ap.add_argument("--report", action="store_true")
    ap.add_argument("--extrapolate", action="store_true",
                    help="print each preset's steps and wall time for paper cases 10 and 1")
    ap.add_argument("--rate-float64", type=float, default=6.49e6,
                    help="DEM sphere-steps/s in float64 (default: bench_dem.py, peer bed, "
                    "one device, this CPU, benchmarks/README.md)")
    ap.add_argument("--rate-float32", type=float, default=8.31e6,
                    help="the same in float32")
    ap.add_argument("--rate-small", type=float, default=6.83e6,
                    help="DEM sphere-steps/s of a ~1,000-sphere bed (default: bench_dem.py "
                    "--scene falling --sizes 1000, float64; used for both precisions, float32 "
                    "not measured at that size)")
    ap.add_argument("--gas-ms", type=float, default=2.0,
                    help="ms per gas step, mapping included (default: bench_coupled.py, "
                    "1,000 cells)")
    a = ap.parse_args(argv)
    if a.report:
        report(a.out)
        return
    if a.extrapolate:
        extrapolate({("large", "float64"): a.rate_float64, ("large", "float32"): a.rate_float32,
                     ("small", "float64"): a.rate_small, ("small", "float32"): a.rate_small},
                    a.gas_ms)
        return
    kinds = [k for k in a.kinds.split(",") if k]
    runs = [r for r in a.runs.split(",") if r]
    bad = [k for k in kinds if k not in KINDS] + [r for r in runs if r not in RUNS]
    if bad or a.seeds < 2:
        ap.error(f"unknown kinds/runs {bad} (kinds: {', '.join(KINDS)}; runs: "
                 f"{', '.join(RUNS)}), or --seeds < 2")
    if a.host_devices > 1:
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_"
                                   f"platform_device_count={a.host_devices}")
    from fibrejax.errors import SimulationError
    os.makedirs(a.out, exist_ok=True)
    path = os.path.join(a.out, COST_FILES[0])
    seeds = list(range(1, a.seeds + 1))
    for kind in kinds:
        for run in runs:
            if run.startswith("rigid"):
                if KINDS[kind]["spheres_per_fibre"] == 1 or KINDS[kind]["E_b"] is not None:
                    continue                      # rigid: stiff fibres only
            if (kind, run) in done_runs(a.out):
                continue
            t0 = time.perf_counter()
            try:
                rows = run_one(kind, run, seeds, a.out)
            except SimulationError as e:                  # the study goes on; said here
                print(f"{kind} {run}: FAILED after {time.perf_counter() - t0:.0f} s: {e}",
                      flush=True)
                continue
            append_rows(path, rows)
            u = [f"{r['U_mf']:.3f}" for r in rows]
            print(f"{kind} {run}: {time.perf_counter() - t0:.0f} s, U_mf {u}, porosity "
                  f"{[round(r['porosity'], 4) for r in rows]}", flush=True)


if __name__ == "__main__":
    sys.exit(main())
