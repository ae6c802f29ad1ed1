"""What one gas step of a paper case costs at its own size, and where the time goes.

    python benchmarks/paper_case_cost.py CONFIG --checkpoint RUN/checkpoint.h5
        [--set fidelity.preset=fast ...] [--steps 50] [--repeat 3] [--no-profile]

The bed is the one a real run of CONFIG (with the same ``--set`` keys) deposited and
checkpointed: ``RUN/checkpoint.h5`` of ``fibrejax run`` or ``fibrejax study`` in its
sweep stage (its ``deposited`` tree, table capacities from the checkpoint's meta), so the
timing is of the identical state the run fluidizes. From it, at each ``--U``: one chunk of
``output.series_interval`` to compile and start the flow, then best and median wall time
per gas step over ``--repeat`` runs of ``--steps`` gas steps (the sweep's own program,
fibrejax.runner.advance over CoupledProgram), the split of a step (dem: the n_sub DEM
sub-steps; mapping: the weights and porosity; gas: the drag fields, the projection and the
gas force on the spheres; other; by the XLA
profiler, benchmarks/xla_stats.py), and what that makes of the run: wall seconds per
simulated second, and of the whole sweep (protocol.hold_time x velocities).
The per-chunk host work of a run (samples, records, snapshots) is not in these figures:
the run's own ``/summary/wall_time`` (seconds per hold) holds the whole cost, and the
difference is the host's share.
"""
from __future__ import annotations

import argparse
import os
import resource
import sys
import time

import numpy as np

# the named scopes of the gas exchange (fibrejax.coupling.exchange.gas_exchange)
GAS_PARTS = ("drag_fields", "projection", "sphere_force")
HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [HERE, os.path.dirname(HERE)]   # this checkout's fibrejax, not an installed one


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config")
    ap.add_argument("--checkpoint", required=True, help="a run's checkpoint.h5 (sweep stage)")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    ap.add_argument("--U", default="", help="velocities (m/s, comma list; default: the "
                                            "config's first, middle and last)")
    ap.add_argument("--steps", type=int, default=50, help="gas steps per timed run")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-profile", action="store_true")
    args = ap.parse_args(argv)

    from fibrejax import config
    from fibrejax.precision import set_precision
    cfg = config.load(args.config, args.set)
    set_precision(cfg.fidelity.precision)
    import jax
    import xla_stats
    from fibrejax.dem import system as dem
    from fibrejax.jobs.fluidization import FluidizationSetup
    from fibrejax.io import checkpoint as ckpt
    from fibrejax.runner import advance, run_chunk

    print(f"jax {jax.__version__}, devices {jax.devices()}, precision "
          f"{cfg.fidelity.precision}, load average "
          f"{' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    setup = FluidizationSetup(cfg)
    meta = ckpt.read_checkpoint_meta(args.checkpoint)
    if meta.get("stage") != "sweep":
        ap.error(f"{args.checkpoint} is in stage {meta.get('stage')!r}: a sweep-stage "
                 "checkpoint holds the deposited bed")
    cap = meta["capacity"]
    if "deposited" not in cap:
        ap.error(f"{args.checkpoint} holds no deposited bed (a hold checkpoint of an "
                 "ascending sweep, or a run resumed from one): give the checkpoint.h5 of the "
                 "run that deposited it")
    template = {"deposited": [dem.with_table_capacity(setup.scene.state, *cap["deposited"][0])],
                "state": [setup.start_state(dem.with_table_capacity(setup.scene.state,
                                                                    *cap["state"][0]),
                                            setup.velocities[0])]}
    bed = ckpt.load_checkpoint(args.checkpoint, template)["deposited"][0]
    vs = setup.velocities
    Us = ([float(v) for v in args.U.split(",")] if args.U
          else sorted({vs[0], vs[len(vs) // 2], vs[-1]}))
    N, F = setup.scene.model.n_spheres, setup.scene.model.n_fibres
    print(f"{cfg.scene.name}: {F} fibres, {N} spheres ({setup.scene.system.model.__class__.__name__}"
          f", rigid={setup.scene.model.rigid}), grid {setup.grid.shape} = {setup.grid.n_cells} "
          f"cells, dt_dem {setup.dt_dem:.3g} s, dt_gas {setup.dt_gas:.3g} s = {setup.n_sub} DEM "
          f"steps, {setup.steps_per_chunk} gas steps per {cfg.output.series_interval} s chunk")
    sweep_time = cfg.protocol.hold_time * len(vs)
    rows = []
    for U in Us:
        program = setup.program(U)
        state = setup.start_state(bed, U)
        t0 = time.perf_counter()
        out = advance(program, state, setup.steps_per_chunk, chunk=setup.steps_per_chunk).state
        jax.block_until_ready(out)
        first = time.perf_counter() - t0
        times = []
        for _ in range(args.repeat + 1):     # the first is a compile for this chunk length
            t0 = time.perf_counter()
            jax.block_until_ready(advance(program, out, args.steps, chunk=args.steps).state)
            times.append(time.perf_counter() - t0)
        times = times[1:]
        split = {}
        if not args.no_profile:
            jitted = jax.jit(lambda p, s: run_chunk(p, s, args.steps))
            jax.block_until_ready(jitted(program, out))
            split = {k: v / args.steps for k, v in
                     xla_stats.profile_split(jitted, (program, out), ("dem", "mapping")
                                             + GAS_PARTS).items()}
            split["gas"] = sum(split[k] for k in GAS_PARTS)
        best = min(times) / args.steps
        rows.append(dict(U=U, first=first, best=best, median=float(np.median(times)) / args.steps,
                         split=split))
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 ** 2
    print(f"\n{args.steps} gas steps per timed run, best / median of {args.repeat}; peak memory "
          f"{rss:.2f} GB (this process)")
    hdr = ("| U m/s | first chunk s | best ms/gas step | median ms | split ms: dem / mapping / "
           "gas (drag fields + projection + sphere forces) / other | wall s per simulated s "
           "| sweep h (best) |")
    print(hdr)
    print("|" + "---|" * (hdr.count("|") - 1))
    for r in rows:
        s = r["split"]
        ms = lambda k: f"{s.get(k, float('nan')) * 1e3:.1f}"
        gas = f"{ms('gas')} ({' + '.join(ms(k) for k in GAS_PARTS)})"
        parts = " / ".join((ms("dem"), ms("mapping"), gas, ms("other")))
        per_s = r["best"] / setup.dt_gas
        print(f"| {r['U']} | {r['first']:.1f} | {r['best'] * 1e3:.1f} | {r['median'] * 1e3:.1f} "
              f"| {parts} | {per_s:.0f} | {per_s * sweep_time / 3600:.2f} |")


if __name__ == "__main__":
    sys.exit(main())
