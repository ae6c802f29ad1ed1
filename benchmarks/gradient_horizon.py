"""How far the derivative of a fluidized bed's mean pressure drop is useful (docs/gradients.md).

J_T(theta) = mean of the bed's pressure drop over the first T gas steps of a fluidized bed,
for theta = log c0 (the Di Felice drag constant of eq 2.18) and theta = log E_b (the bond
modulus), i.e. the relative sensitivities dJ/dlog(theta). For every horizon T in --horizons
it prints, over --seeds beds (independently inserted, deposited and fluidized for --spinup s):

  tangent   dJ_T/dtheta by automatic differentiation of the whole run (forward mode,
            ``jax.jvp`` of every chunk with the tangent carried: the exact derivative of
            the discrete map, the same number reverse mode gives; every T from one run),
            mean and standard deviation over the seeds;
  FD(h)     the central difference (J_T(theta + h) - J_T(theta - h)) / 2h of the members
            of one ensemble (fibrejax.runner.Ensemble: seeds x {+h, -h} x {c0, E_b} as one
            batched program), for a small h (the tangent's check, up to --small-upto
            gas steps) and a finite h (the response of the mean), mean and standard
            error over the seeds.

The seeds' beds are one ensemble too (deposition and spin-up batched). Stages are cached in
--cache (the spun-up beds as a checkpoint), so the script can be rerun to extend it.

    python benchmarks/gradient_horizon.py [--fibres 80] [--seeds 4] [--U 3.0]
        [--horizons 10,30,100,300,1000,3000,10000] [--chunk 10] [--h 0.05] [--small-upto 300]
        [--cache ~/.cache/fibrejax-gradients]
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fibres", type=int, default=80)
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--U", type=float, default=3.0, help="superficial gas velocity (m/s)")
    ap.add_argument("--spinup", type=float, default=0.3, help="fluidized time before t = 0 (s)")
    ap.add_argument("--horizons", default="10,30,100,300,1000,3000,10000")
    ap.add_argument("--chunk", type=int, default=10, help="gas steps per compiled chunk")
    ap.add_argument("--h", type=float, default=0.05, help="finite step of log(theta)")
    ap.add_argument("--h-small", type=float, default=1e-6, help="small step of log(theta)")
    ap.add_argument("--small-upto", type=int, default=300,
                    help="longest horizon of the small-step check (gas steps; 0 = T_max)")
    ap.add_argument("--cache", default=os.path.expanduser("~/.cache/fibrejax-gradients"))
    args = ap.parse_args()
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    sys.path.insert(0, here)
    import fibrejax
    fibrejax.set_precision("float64")
    import jax
    import jax.numpy as jnp

    from fibrejax import config
    from fibrejax.dem import system as dem
    from fibrejax.jobs.deposition import Beds, deposit_beds
    from fibrejax.jobs.ensemble import member_configs, member_scenes
    from fibrejax.jobs.fluidization import FluidizationSetup
    from fibrejax.io.checkpoint import load_checkpoint, save_checkpoint
    from fibrejax.progress import NullMeter
    from fibrejax.runner import Ensemble, SaveAt, observers, run_chunk

    horizons = [int(t) for t in args.horizons.split(",")]
    T_max = max(horizons)
    n_chunks = -(-T_max // args.chunk)
    S = args.seeds
    print(f"jax {jax.__version__}, devices {jax.devices()}; {args.fibres} AR-4 fibres, "
          f"U = {args.U} m/s, {S} seeds, horizons {horizons} gas steps")
    cfg = config.load(os.path.join(here, "configs", "quickstart.toml"), [
        f"fibres.n_fibres={args.fibres}", "domain.size=[0.03, 0.08, 0.015]",
        "deposition.time=0.25", f"protocol.velocities=[{args.U}]", 'fidelity.precision="float64"'])
    cfg = config.replace_keys(cfg, {"ensemble.vary": "scene.seed",
                                    "ensemble.values": list(range(1, S + 1))})
    cfgs = member_configs(cfg)
    scenes, _ = member_scenes(cfgs, "scene.seed")
    setups = [FluidizationSetup(c, sc) for c, sc in zip(cfgs, scenes)]
    s0 = setups[0]
    print(f"dt_dem {s0.dt_dem:.3g} s, dt_gas {s0.dt_gas:.3g} s ({s0.n_sub} sub-steps), "
          f"T_max = {T_max} gas steps = {T_max * s0.dt_gas:.3g} s")
    seeds = Ensemble(S)

    # -- 1. the seeds' fluidized beds (cached) -------------------------------------------------
    os.makedirs(args.cache, exist_ok=True)
    tag = f"f{args.fibres}_s{S}_U{args.U:g}_t{args.spinup:g}"
    path = os.path.join(args.cache, f"beds_{tag}.h5")
    spin = int(round(args.spinup / s0.dt_gas))
    spin -= spin % args.chunk
    if os.path.exists(path):
        from fibrejax.io.checkpoint import read_checkpoint_meta
        caps = read_checkpoint_meta(path)["capacity"]
        like = [s.start_state(dem.with_table_capacity(s.scene.state, *caps), args.U)
                for s in setups]
        states = load_checkpoint(path, like)
    else:
        t0 = time.perf_counter()
        beds = deposit_beds(Beds(scenes=scenes, members=seeds), cfgs[0].deposition,
                            cfgs[0].dem.chunk_steps, meter=NullMeter())
        seeds.set_live([True] * S)         # the deposition leaves settled members paused
        # one table size for all (generous: the tangent run cannot regrow it)
        states = [s.start_state(b.state, args.U) for s, b in zip(setups, beds)]
        res = seeds.advance([s.program(args.U) for s in setups], seeds.stack(states), spin,
                            chunk=args.chunk * 10)
        states = [seeds.member(res.state, m) for m in range(S)]
        slots, cells, rows = (max(dem.table_capacity(s.dem)[k] for s in states) + 8
                              for k in range(3))
        states = [s.replace(dem=dem.pad_table(s.dem, slots, cells, rows)) for s in states]
        save_checkpoint(path, states, dict(capacity=[slots, cells, rows]))
        print(f"deposited and spun up {S} beds in {time.perf_counter() - t0:.0f} s")

    # -- 2. the tangent: jvp of every chunk, the tangent carried -------------------------------
    base = seeds.program([s.program(args.U) for s in setups])
    c0_ref = base.members.drag_params.c0
    Eb_ref = base.members.dem_params.E_b
    save = SaveAt.of(1, dp=observers.pressure_drop)
    head = s0.gas_head

    def with_theta(theta):
        m = base.members
        return base.replace(members=m.replace(
            drag_params=m.drag_params.replace(c0=c0_ref * jnp.exp(theta[0])),
            dem_params=m.dem_params.replace(E_b=Eb_ref * jnp.exp(theta[1]))))

    state0 = seeds.stack(states)
    leaves, treedef = jax.tree_util.tree_flatten(state0)
    real = [jnp.issubdtype(a.dtype, jnp.inexact) for a in leaves]

    def split(tree):
        lv = jax.tree_util.tree_leaves(tree)
        return ([a for a, r in zip(lv, real) if r], [a for a, r in zip(lv, real) if not r])

    def merge(fl, il):
        fi, ii = iter(fl), iter(il)
        return jax.tree_util.tree_unflatten(treedef, [next(fi) if r else next(ii) for r in real])

    def chunk(theta, fl, il):
        new, rec = run_chunk(with_theta(theta), merge(fl, il), args.chunk, seeds.observe(save))
        f2, i2 = split(new)
        return (f2, rec["dp"]), i2

    @jax.jit
    def tangent_chunk(theta, fl, il, t_theta, t_fl):
        return jax.jvp(lambda a, b: chunk(a, b, il), (theta, fl), (t_theta, t_fl), has_aux=True)

    tpath = os.path.join(args.cache, f"tangent_{tag}_T{T_max}_c{args.chunk}.npz")
    if os.path.exists(tpath):
        z = np.load(tpath)
        dp, ddp = z["dp"], z["ddp"]
    else:
        dp = np.full((T_max, S), np.nan)
        ddp = np.full((2, T_max, S), np.nan)
        for i in range(2):
            t0 = time.perf_counter()
            theta = jnp.zeros(2)
            fl, il = split(state0)
            t_fl = [jnp.zeros_like(a) for a in fl]
            e = jnp.zeros(2).at[i].set(1.0)
            for c in range(n_chunks):
                (fl, dpc), (t_fl, t_dp), il = tangent_chunk(theta, fl, il, e, t_fl)
                if bool(np.any(np.asarray(merge(fl, il).dem.nbrs.did_buffer_overflow))):
                    raise RuntimeError("the neighbour table overflowed: raise the padding")
                sl = slice(c * args.chunk, (c + 1) * args.chunk)
                dp[sl] = np.asarray(dpc)[:, :S] - head
                ddp[i, sl] = np.asarray(t_dp)[:, :S]
                if not np.isfinite(ddp[i, sl]).all():
                    print(f"  tangent {('c0', 'E_b')[i]} not finite after {(c + 1) * args.chunk} "
                          "gas steps: stopped there")
                    break
            print(f"tangent of {('c0', 'E_b')[i]}: {time.perf_counter() - t0:.0f} s", flush=True)
        np.savez(tpath, dp=dp, ddp=ddp)

    # -- 3. central differences: seeds x {c0, E_b} x {+h, -h} as one ensemble -------------------
    def fd_runs(h, T):
        n = -(-T // args.chunk) * args.chunk
        fpath = os.path.join(args.cache, f"fd_{tag}_T{n}_h{h:g}.npz")
        if os.path.exists(fpath):
            return np.load(fpath)["dp"]
        members, start = [], []
        for i in range(2):
            for sign in (+1, -1):
                for m in range(S):
                    theta = np.zeros(2)
                    theta[i] = sign * h
                    members.append(seeds.member(with_theta(jnp.asarray(theta)).members, m))
                    start.append(states[m])
        ens = Ensemble(len(members))
        t0 = time.perf_counter()
        res = ens.advance(members, ens.stack(start), n, chunk=args.chunk * 10, save=save)
        out = np.asarray(res.records["dp"])[:n, :len(members)] - head
        out = out.reshape(n, 2, 2, S)
        print(f"FD ensemble of {len(members)} members (h = {h:g}): "
              f"{time.perf_counter() - t0:.0f} s", flush=True)
        np.savez(fpath, dp=out)
        return out

    small_T = min(args.small_upto or T_max, T_max)
    fd = {args.h_small: fd_runs(args.h_small, small_T), args.h: fd_runs(args.h, T_max)}

    # -- 4. the table ---------------------------------------------------------------------------
    def running_mean(x):                       # [T, ...] -> mean over the first T steps
        return np.cumsum(x, axis=0) / np.arange(1, len(x) + 1).reshape((-1,) + (1,) * (x.ndim - 1))

    J = running_mean(dp)
    dJ = running_mean(np.nan_to_num(ddp.transpose(1, 0, 2), nan=np.inf))      # [T, 2, S]
    dJ[~np.isfinite(dJ)] = np.nan
    FD = {h: (running_mean(v[:, :, 0]) - running_mean(v[:, :, 1])) / (2 * h) for h, v in fd.items()}
    print(f"\nJ_T = mean bed pressure drop over T gas steps (dt_gas = {s0.dt_gas:.3g} s); "
          f"d/dlog(theta) over {S} seeds: tangent mean +- std; FD mean +- standard error")
    hdr = f"{'T':>6s} {'t (s)':>6s} {'J_T (Pa)':>14s}"
    for name in ("c0", "E_b"):
        hdr += (f" | {'tangent ' + name:>22s} {f'FD {args.h_small:g}':>20s} "
                f"{f'FD {args.h:g}':>18s}")
    print(hdr)
    for T in horizons:
        k = T - 1
        row = f"{T:6d} {T * s0.dt_gas:6.3f} {np.mean(J[k]):8.3f}+-{np.std(J[k]):5.3f}"
        for i in range(2):
            t = dJ[k, i]
            row += f" | {_pm(np.nanmean(t), np.nanstd(t)):>22s}"
            for h in (args.h_small, args.h):
                v = FD[h][k, i] if k < len(FD[h]) else np.full(S, np.nan)
                row += f" {_pm(np.mean(v), np.std(v) / math.sqrt(S)):>{20 if h == args.h_small else 18}s}"
        print(row)


def _pm(m, s) -> str:
    if not np.isfinite(m):
        return "-"
    return f"{m:9.3g}+-{s:8.2g}"


if __name__ == "__main__":
    main()
