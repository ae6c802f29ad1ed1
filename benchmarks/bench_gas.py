"""Gas-solver throughput: cell-steps per second at two grid sizes, and the split of a step.

    python benchmarks/bench_gas.py [--precision float32|float64] [--steps N]

The scene is a "breathing" bed: the lower 40% of the column has porosity
0.45 +- 0.05 (random per cell) that oscillates by +-0.03 at 10 Hz with a random
phase per cell, so the porosity changes every step as with moving particles,
and an Ergun-sized drag coefficient; the rest is empty. U_in = 1 m/s; dt from
gas_time_step at cfl 0.5 (with u_max = 3 U_in / eps).
One gas step = three RK3 stages, each: explicit terms (predictor), one pressure
solve (CG + FFT/tridiagonal preconditioner), correction. The split times the
three parts separately (each jit-compiled, three calls per step), so it adds
up only approximately to the fused step.
"""
from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp

import fibrejax
from fibrejax.cfd import (GasBC, apply_velocity_bc, GasParams, Grid, correction_gradient, divergence,
                          face_average_of_cells, gas_step, gas_time_step, initial_gas_state,
                          solve_pressure)
from fibrejax.cfd.projection import RK3_GAMMA, damping_weight, explicit_acceleration
from fibrejax.defaults import ADVECTION_DAMPING


def _timeit(fn, *args, repeat=5):
    out = fn(*args)
    jax.block_until_ready(out)
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return best, out


def bench(shape, steps):
    Lc = 0.004                                   # 4 mm cells, roughly the seed paper's
    grid = Grid(shape, tuple(n * Lc for n in shape))
    params = GasParams.create(U_in=1.0)
    bc = GasBC.from_params(params)
    X, Y, Z = grid.cell_mesh()
    k1, k2 = jax.random.split(jax.random.PRNGKey(0))
    bed = (Y < 0.4 * grid.lengths[1]) * 1.0
    base = 1.0 - bed * (0.55 + 0.05 * (2 * jax.random.uniform(k1, grid.shape) - 1))
    phase = 2 * jnp.pi * jax.random.uniform(k2, grid.shape)
    eps_at = lambda t: base + bed * 0.03 * jnp.sin(2 * jnp.pi * 10.0 * t + phase)
    d_s, mu, rho = 2.2e-3, float(params.mu_g), float(params.rho_g)
    ergun = lambda e: (150 * mu * (1 - e) ** 2 / (e * d_s ** 2) + 1.75 * rho * (1 - e) * 2.0 / d_s)
    dt = gas_time_step(grid, params, 3.0 / 0.45, cfl=0.5)

    def coupling_fields(n):
        e0, e1 = eps_at(n * dt), eps_at((n + 1) * dt)
        eps_f = face_average_of_cells(e1, grid)
        return e0, e1, eps_f, tuple(ergun(e) for e in eps_f)

    gas = initial_gas_state(grid, params, coupling_fields(0)[2])

    @jax.jit
    def run(g, n0):
        def body(g, n):
            e0, e1, eps_f, beta_f = coupling_fields(n)
            g, info = gas_step(g, grid, params, e0, e1, eps_f, beta_f, None, None, dt,
                               advection_damping=ADVECTION_DAMPING)    # a run's scheme
            return g, info["iterations"]
        return jax.lax.scan(body, g, n0 + jnp.arange(steps))

    gas, _ = run(gas, 0)                         # develop the flow (and compile)
    t_run, (_, iters) = _timeit(run, gas, steps, repeat=3)
    rate = grid.n_cells * steps / t_run

    # --- split of one stage, timed part by part ----------------------------------------
    vel = gas.velocity
    h = RK3_GAMMA[0] * dt
    e0, e1, eps_f, beta_f = coupling_fields(steps)

    @jax.jit
    def predictor(vel):
        n = explicit_acceleration(vel, grid, params, bc, ADVECTION_DAMPING,
                                  damping_weight(eps_f))
        u_hat, coeff = [], []
        for c in range(3):
            a = eps_f[c] * rho + h * beta_f[c]
            num = eps_f[c] * rho * (vel[c] + dt * RK3_GAMMA[0] * n[c]) + h * eps_f[c] * rho * params.gravity[c]
            u_hat.append(num / a)
            coeff.append(h * eps_f[c] ** 2 / a)
        u_hat[1] = apply_velocity_bc(u_hat[1], eps_f[1], bc)
        src = divergence(tuple(e * q for e, q in zip(eps_f, u_hat)), grid) + (e1 - e0) / dt
        return tuple(u_hat), tuple(coeff), src

    @jax.jit
    def poisson(coeff, src, p0):
        return solve_pressure(coeff, src, grid, bc, p0=p0)

    @jax.jit
    def correct(u_hat, coeff, p):
        g = correction_gradient(p, grid, bc)
        return tuple(q - c / e * gr for q, c, e, gr in zip(u_hat, coeff, eps_f, g))

    t_pred, (u_hat, coeff, src) = _timeit(predictor, vel)
    t_pois, (p, info) = _timeit(poisson, coeff, src, gas.p)
    t_corr, _ = _timeit(correct, u_hat, coeff, p)
    return dict(shape=shape, dt=float(dt), t_step=t_run / steps, rate=rate,
                iters_mean=float(jnp.mean(iters)), iters_max=int(jnp.max(iters)),
                t_pred=3 * t_pred, t_pois=3 * t_pois, t_corr=3 * t_corr,
                stage_iters=int(info["iterations"]))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--precision", default="float32", choices=("float32", "float64"))
    ap.add_argument("--steps", type=int, default=20)
    args = ap.parse_args()
    fibrejax.set_precision(args.precision)
    print(f"jax {jax.__version__}, devices {jax.devices()}, precision {args.precision}")
    for shape in ((16, 40, 8), (32, 80, 16)):
        r = bench(shape, args.steps)
        n = shape[0] * shape[1] * shape[2]
        print(f"grid {shape} ({n} cells), dt {r['dt']:.3e} s: {r['t_step'] * 1e3:.2f} ms/step, "
              f"{r['rate']:.3e} cell-steps/s; CG iterations per stage mean {r['iters_mean']:.1f} "
              f"max {r['iters_max']}")
        print(f"   split (3 stages, separately jitted): predictor {r['t_pred'] * 1e3:.2f} ms, "
              f"Poisson {r['t_pois'] * 1e3:.2f} ms ({r['stage_iters']} it), "
              f"correction {r['t_corr'] * 1e3:.2f} ms")


if __name__ == "__main__":
    main()
