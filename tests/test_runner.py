"""The runner: compiled chunks with observers, and the one host loop around them.

References: the exact leapfrog solution of free fall (x_n = x_0 + g dt^2 n (n + 1) / 2 from
rest at the half step), a sphere's weight carried by the floor at rest (Newton's third law),
and the bookkeeping contracts (hooks per chunk, early stop, interrupts, refusals).
"""
import os
import signal

import jax.numpy as jnp
import numpy as np
import pytest

from fibrejax.dem import system as dem
from fibrejax.errors import SimulationError
from fibrejax.dem.params import DEMModel, DEMParams, Domain
from fibrejax.runner import (DEMProgram, Interrupted, InterruptFlag, SaveAt, advance,
                             deferred_interrupts, observers, run_chunk)

R = 1e-3
G = 9.81


def _falling(n_spheres=3, top=0.05, beta_c=1.63e-2):
    params = DEMParams.create(radius=R, E_c=1e6, beta_c=beta_c, gravity=(0.0, -G, 0.0))
    model = DEMModel(n_fibres=n_spheres, n_per_fibre=1,
                     domain=Domain(lengths=(0.02, 0.06, 0.02), top_wall=True))
    system = dem.make_system(model, params)
    x = np.stack([[0.004 + 0.005 * i, top - 0.004 * i, 0.01] for i in range(n_spheres)])[:, None]
    return system, params, dem.init_state(system, jnp.asarray(x))


def test_observers_at_their_cadence_follow_exact_leapfrog_free_fall():
    system, params, s0 = _falling()
    dt, n, every = 1e-4, 47, 5                       # 9 records, 2 unrecorded tail steps
    save = SaveAt.of(every, time=observers.time, x=observers.positions,
                     e=observers.energies, h=observers.bed_height)
    out, rec = run_chunk(DEMProgram.create(system, params, dt), s0, n, save)
    k = every * np.arange(1, n // every + 1)
    np.testing.assert_allclose(np.asarray(rec["time"]), k * dt, rtol=1e-12)
    y0 = np.asarray(s0.spheres.x)[:, 0, 1]
    exact = y0[None, :] - G * dt ** 2 * (k * (k + 1) / 2)[:, None]
    np.testing.assert_allclose(np.asarray(rec["x"])[:, :, 0, 1], exact, rtol=0, atol=1e-15)
    np.testing.assert_allclose(float(out.time), n * dt, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(out.spheres.x)[:, 0, 1],
                               y0 - G * dt ** 2 * n * (n + 1) / 2, rtol=0, atol=1e-15)
    # energies and bed height are records of the same states
    m = float(params.sphere_mass)
    np.testing.assert_allclose(np.asarray(rec["e"]["potential"]),
                               m * G * np.asarray(rec["x"])[:, :, 0, 1].sum(axis=1), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(rec["h"]),
                               2 * np.asarray(rec["x"])[:, :, 0, 1].mean(axis=1), rtol=1e-12)
    # no SaveAt: the same final state, no records
    out2, rec2 = run_chunk(DEMProgram.create(system, params, dt), s0, n)
    assert rec2 == {}
    np.testing.assert_array_equal(np.asarray(out2.spheres.x), np.asarray(out.spheres.x))


@pytest.mark.slow      # 25-50 s: CI's slow pass (the default suite stays near 10 min)
def test_floor_carries_the_weight_of_a_resting_sphere():
    # One sphere dropped from 0.1 mm, strongly damped (beta_c 0.3): at rest it pushes on the
    # floor with its weight m g, to the Hertz oscillation's residual (1e-6 relative).
    params = DEMParams.create(radius=R, E_c=1e6, beta_c=0.3, gravity=(0.0, -G, 0.0))
    model = DEMModel(n_fibres=1, n_per_fibre=1,
                     domain=Domain(lengths=(0.01, 0.01, 0.01), top_wall=True))
    system = dem.make_system(model, params)
    s0 = dem.init_state(system, jnp.array([[[0.005, 1.1 * R, 0.005]]]))
    program = DEMProgram.create(system, params, 2e-6)
    res = advance(program, s0, 40_000, chunk=20_000,
                  save=SaveAt.of(20_000, walls=observers.wall_forces))
    w = np.asarray(res.records["walls"])[-1]
    weight = float(params.sphere_mass) * G
    np.testing.assert_allclose(w[0], [0.0, -weight, 0.0], rtol=0, atol=1e-6 * weight)
    np.testing.assert_array_equal(w[1], 0.0)          # nothing touches the top wall


def test_hooks_stop_and_interrupts_act_between_chunks():
    system, params, s0 = _falling()
    program = DEMProgram.create(system, params, 1e-4)
    seen = []
    res = advance(program, s0, 100, chunk=30, hooks=[lambda r: seen.append(r.steps_done)])
    assert seen == [30, 60, 90, 100] and res.steps == 100 and not res.stopped
    seen.clear()
    res = advance(program, s0, 100, chunk=30, hooks=[lambda r: seen.append(r.steps_done)],
                  stop=lambda r: r.steps_done >= 60)
    assert seen == [30, 60] and res.stopped and res.steps == 60
    np.testing.assert_allclose(float(res.state.time), 60e-4, rtol=1e-12)
    flag = InterruptFlag()
    seen.clear()

    def ask_to_stop(report):
        seen.append(report.steps_done)
        flag.signum = signal.SIGTERM
    with pytest.raises(Interrupted, match="SIGTERM"):
        advance(program, s0, 100, chunk=30, hooks=[ask_to_stop], interrupt=flag)
    assert seen == [30]                                # the hook saw the chunk first


def test_non_finite_and_runaway_states_stop_with_a_message():
    system, params, s0 = _falling()
    bad = s0.replace(spheres=s0.spheres.replace(v=s0.spheres.v.at[1, 0, 0].set(jnp.nan)))
    with pytest.raises(SimulationError, match="sphere 1"):
        advance(DEMProgram.create(system, params, 1e-4), bad, 20, chunk=10)
    fast = s0.replace(spheres=s0.spheres.replace(v=jnp.full_like(s0.spheres.v, 5.0)))
    limit = 0.5 * 3 * float(params.sphere_mass) * 10.0   # below the 3 spheres' 0.5 m |v|^2
    with pytest.raises(SimulationError, match="runaway kinetic energy"):
        advance(DEMProgram.create(system, params, 1e-4, max_kinetic_energy=limit), fast, 20,
                chunk=10)
    with pytest.raises(ValueError, match="chunk"):
        advance(DEMProgram.create(system, params, 1e-4), s0, 20, chunk=0)


def test_sigterm_and_sigint_only_set_the_flag_inside_the_guard():
    before = signal.getsignal(signal.SIGTERM)
    with deferred_interrupts() as flag:
        os.kill(os.getpid(), signal.SIGTERM)
        assert flag.set and flag.signum == signal.SIGTERM
        with pytest.raises(Interrupted):
            flag.raise_if_set()
    with deferred_interrupts() as flag:
        os.kill(os.getpid(), signal.SIGINT)
        assert flag.signum == signal.SIGINT
    assert signal.getsignal(signal.SIGTERM) is before
