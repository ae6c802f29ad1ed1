"""The bond pass and the leapfrog update alone, on a bed of the peer's size (1,728 fibres of six
spheres): wall time per call, XLA fusions, and the sum of the per-operation minima.

    python benchmarks/bench_bonds.py [--precision float64,float32] [--calls 200] [--rounds 7]

The fibres are random crooked chains of 2.184 mm spheres with preloaded bonds (the values do
not change the cost). Reported per precision and kernel: best and median ms per call over
--rounds rounds of --calls calls (the jit dispatch of one call included), the fusions of the
compiled kernel (xla_stats.hlo_counts) and, from one profiled round, the sum over its XLA
operations of each one's shortest run: an estimate of the kernel's cost without the waits a
loaded machine adds to every operation (the split of bench_dem.py adds those waits to the
operation they interrupt).
"""
from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import os
import shutil
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [HERE, os.path.dirname(HERE)]   # this checkout's fibrejax, not an installed one
import jax                         # noqa: E402
import jax.numpy as jnp            # noqa: E402
import xla_stats                   # noqa: E402

from fibrejax.dem import bonds as bonds_mod           # noqa: E402
from fibrejax.dem.integrate import Spheres, leapfrog_update  # noqa: E402
from fibrejax.dem.params import DEMParams                 # noqa: E402
from fibrejax.precision import set_precision          # noqa: E402

F, N_PER_FIBRE, RADIUS, DT = 1728, 6, 1.092e-3, 1e-6


def inputs(dtype):
    rng = np.random.default_rng(0)
    d = np.array([1.0, 0.0, 0.0]) + 0.05 * rng.normal(size=(F, N_PER_FIBRE, 3))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    x = np.cumsum(2 * RADIUS * d, axis=1) + rng.uniform(0.0, 0.1, size=(F, 1, 3))
    v, w = 0.01 * rng.normal(size=x.shape), rng.normal(size=x.shape)
    nb = N_PER_FIBRE - 1
    b = bonds_mod.BondState(f_n=1e-5 * rng.normal(size=(F, nb)),
                            f_t=1e-6 * rng.normal(size=(F, nb, 3)),
                            m_n=1e-9 * rng.normal(size=(F, nb)),
                            m_t=1e-9 * rng.normal(size=(F, nb, 3)))
    acc = rng.normal(size=(F * N_PER_FIBRE, 6))
    cast = lambda a: jnp.asarray(a, dtype)
    return tuple(map(cast, (x, v, w))), jax.tree_util.tree_map(cast, b), cast(acc)


def kernels(params):
    def bonds(x, v, w, b):
        return bonds_mod.bond_force_rows(x, v, w, b, params, DT)

    def leapfrog(x, v, w, acc):          # as dem.system's step: rows [N, 6] -> [F, n, 3]
        force = (acc[:, :3] + params.sphere_mass * params.gravity).reshape(x.shape)
        return leapfrog_update(Spheres(x, v, w), force, acc[:, 3:].reshape(x.shape),
                               params.sphere_mass, params.sphere_inertia, DT)
    return {"bond pass": jax.jit(bonds), "leapfrog": jax.jit(leapfrog)}


def per_op_minima(fn, args, calls):
    tmp = tempfile.mkdtemp(prefix="fibrejax-prof-")
    try:
        with jax.profiler.trace(tmp, create_perfetto_trace=True):
            for _ in range(calls):
                out = fn(*args)
            jax.block_until_ready(out)
        path = glob.glob(os.path.join(tmp, "**", "*.json.gz"), recursive=True)[0]
        with gzip.open(path) as f:
            trace = json.load(f)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    ops = {name for name, _, _ in xla_stats._instructions(xla_stats.compiled_text(fn, *args))}
    events = trace["traceEvents"] if isinstance(trace, dict) else trace
    runs = collections.defaultdict(list)
    for e in events:
        if e.get("ph") == "X" and e.get("name") in ops:
            runs[e["name"]].append(e.get("dur", 0.0))
    return sum(min(d) * len(d) / calls for d in runs.values()) * 1e-3   # ms per call


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--precision", default="float64,float32")
    ap.add_argument("--calls", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=7)
    args = ap.parse_args(argv)
    precisions = [p for p in args.precision.split(",") if p]
    if not precisions or any(p not in ("float32", "float64") for p in precisions):
        ap.error(f"--precision must be float32 and/or float64, got {args.precision!r}")
    if args.calls < 1 or args.rounds < 1:
        ap.error("--calls and --rounds must be >= 1")
    print(f"jax {jax.__version__}, cpus {os.cpu_count()}, load average "
          f"{' '.join(f'{v:.2f}' for v in os.getloadavg())}; {F} fibres x {N_PER_FIBRE} spheres")
    hdr = (f"{'kernel':<11}{'precision':<10}{'best ms':>9}{'median ms':>11}{'fusions':>9}"
           f"{'sum of op minima ms':>21}")
    print(hdr)
    print("-" * len(hdr))
    for prec in precisions:
        set_precision(prec)
        dtype = jnp.result_type(float)
        params = DEMParams.create(radius=RADIUS, rho=500.0, E_c=4.4e7, E_b=4.4e7, beta_b=0.1)
        (x, v, w), b, acc = inputs(dtype)
        cases = {"bond pass": (x, v, w, b), "leapfrog": (x, v, w, acc)}
        fns = kernels(params)
        for name, fn in fns.items():
            jax.block_until_ready(fn(*cases[name]))
        times = {name: [] for name in fns}
        for _ in range(args.rounds):                  # interleaved rounds
            for name, fn in fns.items():
                t0 = time.perf_counter()
                for _ in range(args.calls):
                    out = fn(*cases[name])
                jax.block_until_ready(out)
                times[name].append((time.perf_counter() - t0) / args.calls * 1e3)
        for name, fn in fns.items():
            fusions = xla_stats.hlo_counts(fn, *cases[name])["fusions"]
            minima = per_op_minima(fn, cases[name], min(args.calls, 50))
            print(f"{name:<11}{prec:<10}{min(times[name]):>9.3f}{np.median(times[name]):>11.3f}"
                  f"{fusions:>9}{minima:>21.3f}")


if __name__ == "__main__":
    sys.exit(main())
