"""Benchmark of the coupled DEM-CFD step (fibrejax.coupling.step).

Measures, at two grid sizes, the gas throughput (cell-steps per second of
cfd.gas_step) and the cost of one coupled gas step split into its parts:

  gas      one gas_step (3 RK stages, implicit drag, pressure solves)
  mapping  weights + cell/face porosity + drag coefficients and beta/vs fields +
           the eq 2.13 force on every sphere (bed_geometry, implicit_drag,
           gas_force_with_coefficient)
  DEM      n_sub DEM sub-steps (contacts, walls, leapfrog) with the gas force
  coupled  coupled_step as compiled in the runner's scan (fibrejax.runner.run_chunk) (all of the above)

Scenes: AR = 1 spheres of 3.969 mm (the paper's cases 1/4) in cells of 2 d,
inserted at random in the lower part of the box (loose, not deposited), paper
materials (E_c = 4.4e9 Pa, so dt_dem from the Rayleigh limit), air, U = 0.5 m/s.
The same script runs unchanged on CPU and GPU (it prints jax.devices()).

    python benchmarks/bench_coupled.py [--precision float32|float64] [--steps 4] [--E_c 4.4e9]
"""
from __future__ import annotations

import argparse
import time

import numpy as np


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--precision", default="float32", choices=("float32", "float64"))
    ap.add_argument("--steps", type=int, default=4, help="gas steps per timed scan")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--sizes", default="small,large", help="comma list of small,large")
    ap.add_argument("--E_c", type=float, default=4.4e9,
                    help="contact modulus (Pa); sets dt_dem (Rayleigh) and so n_sub")
    args = ap.parse_args()

    import fibrejax
    fibrejax.set_precision(args.precision)
    import jax
    import jax.numpy as jnp

    from fibrejax.cfd import GasParams, Grid, gas_step
    from fibrejax.coupling.drag import DiFeliceParams
    from fibrejax.coupling.exchange import bed_geometry, gas_force_with_coefficient, implicit_drag
    from fibrejax.coupling.step import coupled_step, dem_substeps, init_coupled
    from fibrejax.coupling.system import make_coupled_system
    from fibrejax.coupling.timestep import choose_gas_time_step, choose_substeps
    from fibrejax.dem import system as dem
    from fibrejax.dem.timestep import choose_time_step
    from fibrejax.params import DEMModel, DEMParams, Domain
    from fibrejax.scene.fibres import insert_fibres

    print(f"jax {jax.__version__}, devices {jax.devices()}, precision {args.precision}, "
          f"E_c {args.E_c:.3g} Pa")
    d = 3.969e-3
    h = 2 * d
    scenes = {"small": ((8, 20, 4), 864), "large": ((16, 40, 8), 3456)}

    def timed(fn, *a):
        out = fn(*a)
        jax.block_until_ready(out)             # compile + first run
        best = np.inf
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            jax.block_until_ready(fn(*a))
            best = min(best, time.perf_counter() - t0)
        return best

    rows = []
    for name in args.sizes.split(","):
        shape, n_sph = scenes[name]
        L = tuple(n * h for n in shape)
        grid = Grid(shape, L)
        x = insert_fibres(n_sph, 1, d, L, insert_height=0.45 * L[1], seed=1)
        model = DEMModel(n_fibres=n_sph, n_per_fibre=1, domain=Domain(lengths=L, top_wall=True))
        params = DEMParams.create(radius=d / 2, E_c=args.E_c)
        system = dem.make_system(model, params)
        dstate = dem.init_state(system, jnp.asarray(x))
        gp = GasParams.create(U_in=0.5)
        dfp = DiFeliceParams.create()
        dt_dem = choose_time_step(params, False)
        dt_gas = choose_gas_time_step(grid, gp, 3.0, d / 2, 500.0)
        n_sub = choose_substeps(dt_gas, dt_dem)
        csys = make_coupled_system(system, grid, n_sub=n_sub)
        state = init_coupled(dstate, csys, params, gp, dfp)
        K = args.steps

        # gas only: K gas steps with the bed's eps and drag fields held fixed
        x_flat = state.dem.spheres.x.reshape(-1, 3)
        v_flat = state.dem.spheres.v.reshape(-1, 3)
        geom = bed_geometry(x_flat, d / 2, grid)
        out = implicit_drag(state.gas, geom, v_flat, d / 2, gp, grid, "di_felice", dfp)

        @jax.jit
        def gas_run(g):
            def body(g, _):
                return gas_step(g, grid, gp, geom.eps_c, geom.eps_c, geom.eps_f, out.beta_face,
                                out.vs_face, None, dt_gas)[0], None
            return jax.lax.scan(body, g, None, length=K)[0]

        @jax.jit
        def mapping(xf, vf, g):
            gm = bed_geometry(xf, d / 2, grid)
            o = implicit_drag(g, gm, vf, d / 2, gp, grid, "di_felice", dfp)
            f, _ = gas_force_with_coefficient(g, gm.weights, o.eps, o.coefficient, vf, d / 2, gp,
                                              grid, csys.gas_bc(gp))
            return f, o.beta_face, o.vs_face, gm.eps_f

        @jax.jit
        def dem_run(s, f):
            return dem_substeps(s, system, params, dt_gas / n_sub, n_sub, f_ext=f)[0]

        @jax.jit
        def coupled_run(s):
            def body(s, _):
                return coupled_step(s, csys, params, gp, dfp, dt_gas), None
            return jax.lax.scan(body, s, None, length=K)[0]

        t_gas = timed(gas_run, state.gas) / K
        t_map = timed(mapping, x_flat, v_flat, state.gas)
        t_dem = timed(dem_run, state.dem, state.gas_force)
        t_cpl = timed(coupled_run, state) / K
        ncell = grid.n_cells
        rows.append((name, shape, ncell, n_sph, n_sub, dt_gas, t_gas, ncell / t_gas, t_map, t_dem,
                     t_dem / n_sub, t_cpl))

    hdr = ("grid", "cells", "spheres", "n_sub", "dt_gas s", "gas ms", "cell-steps/s", "map ms",
           "DEM ms", "DEM/sub ms", "coupled ms", "gas+map+DEM")
    print("\n| " + " | ".join(hdr) + " |")
    print("|" + "---|" * len(hdr))
    for (name, shape, ncell, n_sph, n_sub, dt_gas, t_gas, cps, t_map, t_dem, t_sub, t_cpl) in rows:
        parts = t_gas + t_map + t_dem
        print(f"| {name} {shape[0]}x{shape[1]}x{shape[2]} | {ncell} | {n_sph} | {n_sub} | "
              f"{dt_gas:.2e} | {1e3*t_gas:.2f} | {cps:.3g} | {1e3*t_map:.2f} | {1e3*t_dem:.1f} | "
              f"{1e3*t_sub:.3f} | {1e3*t_cpl:.1f} | {1e3*parts:.1f} |")
    print("\nshares of one coupled step (parts timed separately):")
    for (name, *_, t_gas, cps, t_map, t_dem, t_sub, t_cpl) in rows:
        tot = t_gas + t_map + t_dem
        print(f"  {name}: gas {100*t_gas/tot:.1f} %, mapping {100*t_map/tot:.1f} %, "
              f"DEM {100*t_dem/tot:.1f} %")


if __name__ == "__main__":
    main()
