"""The calibration's loss: cost of a loss+gradient against one forward evaluation, the gas
steps to steady state, and four ways to differentiate a steady state.

    python benchmarks/bench_calibration.py [--bed PATH] [--config configs/calibrate.toml]
                                           [--scan-steps 100,400,1500] [--parts 1,2,3]

The bed: ``--bed`` (a results.h5 / bed.h5 / checkpoint.h5), else the one
configs/calibrate.toml deposits (120 spheres, 2 x 7 x 2 cells), made once with
``fibrejax calibrate`` into a temporary folder. The loss is the calibration's, at the
config's six target velocities (all U in one vmapped call), differentiated with respect
to (c0, c1). Printed:

1. convergence: |dp_n / dp_inf - 1| after n gas steps from plug flow, per U, and the steps
   the fixed point takes at the default tolerance;
2. seconds per evaluation (median of 7, compilation excluded, compile time beside it) of the
   forward pressure drops and of the loss with its gradient (the calibration's program);
3. the steady state's gradient four ways: fibrejax's fixed point with its implicit
   (IFT + GMRES) VJP, the checkpointed scan of fixed_bed_pressure_drop for n steps,
   diffrax (Euler on y' = G(y) - y with dt 1, steady_state_event, ImplicitAdjoint with
   its default linear solver), optimistix (fixed_point, ImplicitAdjoint with GMRES):
   time, compile time, XLA's temporary memory of the compiled gradient, and the gradient
   error against central differences of the steady state converged to 1e-11.

``--parts 1,2,3`` picks the tables. optimistix comes with diffrax (which uses it); the
benchmark imports both only to compare with them, the calibration job uses neither.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import tempfile
import time

import fibrejax.precision as precision

precision.set_precision("float64")

import diffrax as dfx  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import lineax as lx  # noqa: E402
import numpy as np  # noqa: E402
import optimistix as optx  # noqa: E402

from fibrejax import config  # noqa: E402
from fibrejax.cfd.projection import GasParams, initial_gas_state, pressure_drop  # noqa: E402
from fibrejax.coupling.drag import DiFeliceParams  # noqa: E402
from fibrejax.coupling.exchange import bed_geometry  # noqa: E402
from fibrejax.jobs.calibration import CalibrationSetup, bed_from_file  # noqa: E402
from fibrejax.jobs.calibration_fit import bed_pressure_drops, evaluate  # noqa: E402
from fibrejax.jobs.fixed_bed import (fixed_bed_pressure_drop, frozen_bed_step,  # noqa: E402
                                            scaled_problem, steady_bed_pressure_drop)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _median(fn, *args, repeat=7):
    """Median wall time of ``repeat`` calls after a warm-up call (the machine may be shared)."""
    out = fn(*args)
    jax.block_until_ready(out)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), out


def _compiled(fn, *args):
    t0 = time.perf_counter()
    c = jax.jit(fn).lower(*args).compile()
    return c, time.perf_counter() - t0


def _bed(args):
    cfg = config.load(args.config)
    if args.bed:
        return cfg, bed_from_file(cfg, args.bed)
    from fibrejax.cli import main
    folder = tempfile.mkdtemp(prefix="bench-calibration-")
    print(f"depositing the bed of {args.config} (fibrejax calibrate, one step) into {folder}")
    assert main(["calibrate", args.config, "--out", folder, "--set", "calibration.steps=1"]) == 0
    return cfg, bed_from_file(cfg, os.path.join(folder, "bed.h5"))


class Problem:
    """The calibration's loss at (c0, c1), its pieces as plain functions of (c0, c1)."""

    def __init__(self, setup: CalibrationSetup):
        self.s = setup
        m = setup.model
        self.geom = bed_geometry(m.x, m.radius, setup.grid)
        self.gp = lambda U: GasParams(rho_g=m.rho_g, mu_g=m.mu_g, U_in=U, gravity=m.gravity)

    def loss(self, dp):
        m = self.s.model
        rel = (dp - m.head - m.data) / m.data
        return jnp.sum(m.weight * rel * rel)

    def params(self, c):
        return DiFeliceParams.create(c0=c[0], c1=c[1])

    def implicit(self, c, rtol=1e-7, tol=None):
        m = self.s.model
        return jax.vmap(lambda U, dt: steady_bed_pressure_drop(
            self.geom, m.radius, self.s.grid, self.gp(U), self.params(c), "di_felice", dt,
            rtol=rtol, max_steps=20000, tol=tol).pressure_drop)(m.U, m.dt)

    def scan(self, c, n):
        m = self.s.model
        return jax.vmap(lambda U, dt: fixed_bed_pressure_drop(
            m.x, m.radius, self.s.grid, self.gp(U), self.params(c), "di_felice", "cic", dt,
            n))(m.U, m.dt)

    def _problem(self, c, U, dt):
        return scaled_problem(self.geom, self.s.model.radius, self.s.grid, self.gp(U),
                              self.params(c), "di_felice", dt)

    def diffrax(self, c, rtol=1e-7):
        def one(U, dt):
            step, y0, params, unscale = self._problem(c, U, dt)
            vf = lambda t, y, p: jax.tree_util.tree_map(jnp.subtract, step(y, p), y)
            event = dfx.Event(dfx.steady_state_event(rtol=rtol, atol=rtol, norm=optx.max_norm))
            sol = dfx.diffeqsolve(dfx.ODETerm(vf), dfx.Euler(), 0.0, 20000.0, 1.0, y0,
                                  args=params, event=event, adjoint=dfx.ImplicitAdjoint(),
                                  max_steps=20001, throw=False)
            return pressure_drop(unscale(jax.tree_util.tree_map(lambda a: a[-1], sol.ys)),
                                 self.s.grid)
        m = self.s.model
        return jax.vmap(one)(m.U, m.dt)

    def optimistix(self, c, rtol=1e-7):
        def one(U, dt):
            step, y0, params, unscale = self._problem(c, U, dt)
            gmres = lx.GMRES(rtol=rtol, atol=0.0, restart=50, stagnation_iters=50)
            sol = optx.fixed_point(step, optx.FixedPointIteration(rtol=rtol, atol=rtol), y0,
                                   params, adjoint=optx.ImplicitAdjoint(linear_solver=gmres),
                                   max_steps=20000, throw=False)
            return pressure_drop(unscale(sol.value), self.s.grid)
        m = self.s.model
        return jax.vmap(one)(m.U, m.dt)


def convergence(pb: Problem, n_max: int = 1500):
    """|dp_n / dp_inf - 1| per U after n steps (dp_inf: the fixed point at 1e-11)."""
    s, m = pb.s, pb.s.model

    @jax.jit
    def history(c):
        def one(U, dt):
            gp = pb.gp(U)
            g0 = initial_gas_state(s.grid, gp, pb.geom.eps_f)

            def body(g, _):
                g = frozen_bed_step(g, pb.geom, m.radius, s.grid, gp, "di_felice",
                                    pb.params(c), dt)
                return g, pressure_drop(g, s.grid)
            return jax.lax.scan(body, g0, None, length=n_max)[1]
        return jax.vmap(one)(m.U, m.dt)

    c = jnp.array([0.63, 4.8])
    hist = np.asarray(history(c))
    ref = np.asarray(jax.jit(lambda c: pb.implicit(c, rtol=1e-11, tol=1e-13))(c))
    steps = np.asarray(jax.jit(lambda: bed_pressure_drops(s.settings, m, jnp.asarray(
        s.space.base), s.space.n_law)[1])())
    rel = np.abs(hist / ref[:, None] - 1)
    Lx, Ly, _ = s.grid.lengths
    nu = float(m.mu_g / m.rho_g)
    tau_visc = 1.0 / (nu * (2 * np.pi / Lx) ** 2)
    print("\n1. convergence from plug flow: gas steps n until |dp_n / dp_inf - 1| stays below "
          "1e-3, 1e-6, 1e-9;\n   the tail's e-folding time (from the 1e-6 and 1e-9 steps); the "
          "freeboard's flow-through time (Ly - H) / U\n   and the viscous decay time of the "
          f"widest lateral mode 1 / (nu (2 pi / Lx)^2) = {tau_visc:.3g} s; steps of the fixed "
          f"point at steady_tolerance {s.steady_tolerance:g}")
    print(f"{'U (m/s)':>8} {'dt (ms)':>8} {'1e-3':>6} {'1e-6':>6} {'1e-9':>6} {'tail (s)':>9} "
          f"{'(Ly-H)/U (s)':>13} {'fixed point':>12}")
    for i, U in enumerate(np.asarray(m.U)):
        first = [int(np.argmax(np.maximum.accumulate(rel[i, ::-1])[::-1] < t)) + 1
                 for t in (1e-3, 1e-6, 1e-9)]
        tail = float(m.dt[i]) * (first[2] - first[1]) / np.log(1e3)
        print(f"{U:8.3g} {1e3 * float(m.dt[i]):8.3g} {first[0]:6d} {first[1]:6d} {first[2]:6d} "
              f"{tail:9.3g} {(Ly - s.bed_height) / U:13.3g} {int(steps[i]):12d}")
    print("\n   the fixed point's steady tolerance: gas steps per U and max_U |dp / dp_inf - 1|")
    for rtol in (1e-6, 1e-7, 1e-8):
        st = dataclasses.replace(s.settings, rtol=rtol)
        dp, n, ok = jax.jit(lambda th: bed_pressure_drops(st, m, th, s.space.n_law))(
            jnp.asarray(s.space.base))
        err = float(np.max(np.abs(np.asarray(dp + m.head) / ref - 1)))
        print(f"   {rtol:g}: steps {np.asarray(n).tolist()} (converged {bool(np.all(ok))}), "
              f"dp to {err:.1e}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--bed", default=None)
    p.add_argument("--config", default=os.path.join(ROOT, "configs", "calibrate.toml"))
    p.add_argument("--scan-steps", default="100,400,1500")
    p.add_argument("--parts", default="1,2,3", help="which of the three tables to print")
    args = p.parse_args(argv)
    parts = set(map(int, args.parts.split(",")))
    print(f"jax {jax.__version__}, devices {jax.devices()}")
    cfg, bed = _bed(args)
    setup = CalibrationSetup(cfg, bed)
    pb = Problem(setup)
    print(f"bed: {bed.x.shape[0]} spheres, grid {setup.grid.shape}, U = "
          f"{list(map(float, setup.data.U))} m/s, steady_tolerance {setup.steady_tolerance:g}")
    if 1 in parts:
        convergence(pb)
    if 2 in parts:
        program_cost(setup)
    if 3 in parts:
        gradient_methods(pb, list(map(int, args.scan_steps.split(","))))
    return 0


def program_cost(setup: CalibrationSetup):
    """2. the calibration's own program: forward only vs loss + gradient."""
    m, sp = setup.model, setup.space
    theta = jnp.asarray(sp.base)
    zeros = jnp.zeros(len(setup.data.U))
    fwd = lambda th: bed_pressure_drops(setup.settings, m, th, sp.n_law)[0]
    cf, tf = _compiled(fwd, theta)
    t_fwd, _ = _median(cf, theta)
    cv, tv = _compiled(lambda th: evaluate(setup.settings, sp.n_law, m, th, 1.0, zeros), theta)
    t_vg, _ = _median(cv, theta)
    print("\n2. the calibration's program (all U in one vmapped call)")
    print(f"{'':34} {'s / call':>9} {'compile (s)':>12}")
    print(f"{'forward pressure drops':34} {t_fwd:9.3f} {tf:12.1f}")
    print(f"{'loss + gradient (implicit VJP)':34} {t_vg:9.3f} {tv:12.1f}")
    print(f"{'ratio':34} {t_vg / t_fwd:9.2f}")


def gradient_methods(pb: Problem, scan_steps: list):
    """3. four ways to the gradient of the steady state."""
    c = jnp.array([0.63, 4.8])
    loss_of = lambda f: (lambda c: pb.loss(f(c)))
    ref_f = jax.jit(lambda c: pb.loss(pb.implicit(c, rtol=1e-11, tol=1e-13)))
    h = 1e-5
    g_ref = np.array([(float(ref_f(c.at[i].mul(1 + h))) - float(ref_f(c.at[i].mul(1 - h))))
                      / (2 * h * float(c[i])) for i in range(2)])
    methods = [("implicit: fixed point + IFT/GMRES (chosen)", loss_of(pb.implicit)),
               ("diffrax: steady_state_event + ImplicitAdjoint", loss_of(pb.diffrax)),
               ("optimistix: fixed_point + ImplicitAdjoint", loss_of(pb.optimistix))]
    methods += [(f"checkpointed scan, n = {n}", loss_of(lambda c, n=n: pb.scan(c, n)))
                for n in scan_steps]
    print("\n3. the gradient of the steady-state loss w.r.t. (c0, c1); reference: central "
          "differences of the fixed point at 1e-11")
    print(f"{'method':48} {'s / loss+grad':>13} {'compile (s)':>12} {'temp memory':>12} "
          f"{'grad rel. error':>16}")
    for name, f in methods:
        comp, t_c = _compiled(jax.value_and_grad(f), c)
        t, (_, g) = _median(comp, c, repeat=5)
        mem = comp.memory_analysis()
        temp = getattr(mem, "temp_size_in_bytes", float("nan")) / 2 ** 20
        err = float(np.max(np.abs(np.asarray(g) / g_ref - 1)))
        print(f"{name:48} {t:13.3f} {t_c:12.1f} {temp:10.2f} MB {err:16.2e}")
        sys.stdout.flush()
    print("the calibration job keeps the first: fibrejax.fixed_point.fixed_point (its own "
          "iteration, implicit-function-theorem VJP by GMRES)")


if __name__ == "__main__":
    sys.exit(main())
