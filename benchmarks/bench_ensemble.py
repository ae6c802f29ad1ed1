"""Benchmark of ensembles: K members as one batched program against K serial runs.

For K = 1, 2, 4, 7 members (bond moduli E_b = 4.4e5 x 10^-k Pa, one DEM step for all) it
times the same work done as K runs one after the other (each member's program through
fibrejax.runner.advance) and as one ensemble (fibrejax.runner.Ensemble: the members
vmapped, the lanes sharded over the devices), and prints per member:

  s/member    wall time of the phase divided by K (compilation excluded): best and median
              of --repeat rounds, each round timing the K serial runs and then the batch
              (interleaved, so both see the same machine load)
  ratio       batched / serial (1.0 = a member costs what its own run costs): of the bests,
              and the median of the rounds' own ratios
  MB/member   XLA's memory of the compiled chunk (arguments + temporaries, from
              ``compiled.memory_analysis()``) divided by K

Phases (the scene is the quickstart's: 240 AR-4 fibres of 2.5 mm spheres in a 40 x 100 x
24 mm box, contacts at E_c = 4.4e5 Pa):

  dem      the first --dem-steps steps of the deposition's fall from the inserted fibres
           (neighbour rebuilds every few steps: the rebuild-heavy DEM case)
  coupled  --gas-steps coupled gas steps (n_sub DEM sub-steps each) of the deposited bed
           at U = 1.5 m/s (the bed is deposited once and cached in --cache)

``--host-devices N`` splits the CPU into N XLA host devices (set before jax is imported)
so that the ensemble's lanes are sharded over them; the serial runs use device 0. The
script runs unchanged on GPUs (it prints jax.devices()).

    python benchmarks/bench_ensemble.py [--members 1,2,4,7] [--phases dem,coupled]
        [--dem-steps 1000] [--gas-steps 10] [--repeat 5] [--precision float64]
        [--host-devices 2] [--cache ~/.cache/fibrejax-bench]
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--members", default="1,2,4,7")
    ap.add_argument("--phases", default="dem,coupled")
    ap.add_argument("--dem-steps", type=int, default=1000)
    ap.add_argument("--gas-steps", type=int, default=10)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--precision", default="float64", choices=("float32", "float64"))
    ap.add_argument("--host-devices", type=int, default=0,
                    help="split the CPU into this many XLA devices (0: as jax finds them)")
    ap.add_argument("--cache", default=os.path.expanduser("~/.cache/fibrejax-bench"))
    args = ap.parse_args()
    if args.host_devices:
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_"
                                   f"platform_device_count={args.host_devices}").strip()
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    sys.path.insert(0, here)
    import fibrejax
    fibrejax.set_precision(args.precision)
    import jax
    import jax.numpy as jnp

    from fibrejax import config
    from fibrejax.jobs.deposition import deposit_bed
    from fibrejax.jobs.fluidization import FluidizationSetup
    from fibrejax.progress import NullMeter
    from fibrejax.runner import DEMProgram, Ensemble, advance, run_chunk

    print(f"jax {jax.__version__}, devices {jax.devices()}, precision {args.precision}")
    cfg = config.load(os.path.join(here, "configs", "quickstart.toml"),
                      [f'fidelity.precision="{args.precision}"', "protocol.velocities=[1.5]"])
    setup = FluidizationSetup(cfg)
    scene = setup.scene
    # one step for all members: the stiffest (E_b = E_c) member's, which the scene has
    E_b = lambda K: [4.4e5 * 10.0 ** -k for k in range(K)]

    def timed(fns):
        """Interleaved rounds of every fn (compiled and run once before): [repeat, len(fns)] s."""
        for fn in fns:
            jax.block_until_ready(fn())                   # compile + first run
        out = np.empty((args.repeat, len(fns)))
        for r in range(args.repeat):
            for i, fn in enumerate(fns):
                t0 = time.perf_counter()
                jax.block_until_ready(fn())
                out[r, i] = time.perf_counter() - t0
        return out

    def memory(program, state, n):
        m = run_chunk.lower(program, state, n).compile().memory_analysis()
        if m is None:
            return float("nan")
        return (m.argument_size_in_bytes + m.temp_size_in_bytes) / 2**20

    phases = {}
    if "dem" in args.phases:
        def dem_programs(K):
            return [DEMProgram.create(scene.system, scene.params.replace(E_b=jnp.asarray(E)),
                                      scene.dt) for E in E_b(K)]
        phases["dem"] = (dem_programs, scene.state, args.dem_steps)
    if "coupled" in args.phases:
        os.makedirs(args.cache, exist_ok=True)
        path = os.path.join(args.cache, f"quickstart_bed_{args.precision}.npz")
        if os.path.exists(path):
            z = np.load(path)
            from fibrejax.dem import system as dem
            bed = dem.init_state(scene.system, jnp.asarray(z["x"]))
        else:
            print("depositing the bed once (cached in", path, ")")
            bed = deposit_bed(scene, cfg.deposition, cfg.dem.chunk_steps, meter=NullMeter()).state
            np.savez(path, x=np.asarray(bed.spheres.x))
        start = setup.start_state(bed, 1.5)

        def coupled_programs(K):
            out = []
            for E in E_b(K):
                p = setup.program(1.5)
                out.append(p.replace(dem_params=p.dem_params.replace(E_b=jnp.asarray(E))))
            return out
        phases["coupled"] = (coupled_programs, start, args.gas_steps)

    rows = []
    for phase, (programs_of, state, n) in phases.items():
        serial_one = None
        for K in [int(k) for k in args.members.split(",")]:
            programs = programs_of(K)
            ens = Ensemble(K)
            batch = ens.stack([state] * K)
            # serial: each member's own run (one compilation serves them all), then the
            # batch, interleaved round by round so that both see the same machine load
            serial = lambda: [advance(p, state, n, chunk=n).state for p in programs]
            t = timed([serial, lambda: ens.advance(programs, batch, n, chunk=n).state]) / K
            if serial_one is None:
                serial_one = memory(programs[0], state, n)
            mem = memory(ens.program(programs), batch, n) / K
            rows.append((phase, K, len(ens.devices), ens.lanes, t[:, 0].min(), t[:, 1].min(),
                         np.median(t[:, 0]), np.median(t[:, 1]),
                         np.median(t[:, 1] / t[:, 0]), serial_one, mem))
            print(f"{phase:8s} K={K} done", flush=True)

    print(f"\nper member: wall seconds of {args.dem_steps} DEM steps (dem) or {args.gas_steps} "
          f"gas steps of {setup.n_sub} DEM sub-steps (coupled), {scene.model.n_spheres} spheres")
    print(f"best and median of {args.repeat} interleaved rounds; ratio = batched / serial of the "
          "best, and the median of the rounds' own ratios")
    print(f"{'phase':8s} {'K':>2s} {'dev':>3s} {'lanes':>5s} {'serial best':>11s} {'batched best':>12s} "
          f"{'ratio best':>10s} {'serial med':>10s} {'batched med':>11s} {'ratio med':>9s} "
          f"{'serial MB':>9s} {'batched MB/m':>12s}")
    for (ph, K, dev, lanes, sb, bb, sm, bm, rm, m1, mk) in rows:
        print(f"{ph:8s} {K:2d} {dev:3d} {lanes:5d} {sb:11.3f} {bb:12.3f} {bb / sb:10.2f} "
              f"{sm:10.3f} {bm:11.3f} {rm:9.2f} {m1:9.1f} {mk:12.1f}")


if __name__ == "__main__":
    main()
