"""Coupled runs: a compiled lax.scan of coupled steps, and a host loop over chunks of it.

A long run is a host loop over jit-compiled chunks: between chunks it checks for
neighbour-list overflow (then redoes the chunk with a larger list) and for
non-finite values; inside a chunk nothing touches the host.
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from ..analysis.bed import bed_height
from ..cfd.projection import GasParams, pressure_drop
from ..dem import system as dem
from ..errors import SimulationError
from .exchange import bed_geometry
from .step import coupled_step_with_exchange
from .system import CoupledState, CoupledSystem


def coupled_records(state: CoupledState, csys: CoupledSystem, dem_params) -> dict:
    """Time (s), pressure drop inlet minus outlet (Pa, incl. the gas head), kinetic
    (translational + rotational) and gravitational potential energy (J), bed height
    (eq 4.1, m) of a state."""
    e = dem.energies(state.dem, csys.dem, dem_params)
    dp = (jnp.zeros_like(state.time) if csys.dry else pressure_drop(state.gas, csys.grid))
    return {"time": state.time, "pressure_drop": dp,
            "kinetic": e["kinetic_translational"] + e["kinetic_rotational"],
            "potential": e["potential"], "bed_height": bed_height(state.dem.spheres.x)}


def run_coupled(state: CoupledState, csys: CoupledSystem, dem_params, gas_params: GasParams,
                drag_params, dt_gas, n_steps: int, record_every: int = 1):
    """Run ``n_steps`` coupled gas steps in one jit-compiled lax.scan.

    Returns (state, records) with records every ``record_every`` gas steps (a
    dict of arrays of length n_steps // record_every): "time" (s),
    "pressure_drop" (inlet minus outlet, Pa, including the gas column's
    hydrostatic head rho_g g Ly), "kinetic" and "potential" energy (J),
    "bed_height" (eq 4.1, m) and "cg_iterations" (largest pressure-solver
    iteration count in the block). Blocks of ``record_every`` steps, and every
    step inside them, are wrapped in jax.checkpoint, so reverse-mode memory
    grows like (n_steps / record_every + record_every) coupled states rather
    than n_steps x (all intermediates of a step). A frozen bed is mapped once
    per run. Neighbour-list overflow is not handled inside a compiled run: use
    :func:`advance_coupled` for long runs.
    """
    if isinstance(n_steps, bool) or not isinstance(n_steps, int) or n_steps < 1:
        raise ValueError(f"n_steps must be an integer >= 1, got {n_steps!r}")
    if isinstance(record_every, bool) or not isinstance(record_every, int) or record_every < 1 \
            or n_steps % record_every:
        raise ValueError(f"record_every must be an integer >= 1 dividing n_steps={n_steps}, "
                         f"got {record_every!r}")
    return _run(state, csys, dem_params, gas_params, drag_params, dt_gas, n_steps, record_every)


@functools.partial(jax.jit, static_argnames=("csys", "n_steps", "record_every"))
def _run(state, csys, dem_params, gas_params, drag_params, dt_gas, n_steps, record_every):
    geom = None
    if csys.frozen_bed:
        x_flat = state.dem.spheres.x.reshape(-1, 3)
        geom = bed_geometry(x_flat, dem_params.radius, csys.grid, csys.kernel, csys.eps_min)

    @jax.checkpoint
    def one(s, _):
        s, ex = coupled_step_with_exchange(s, csys, dem_params, gas_params, drag_params, dt_gas,
                                           geometry=geom)
        it = jnp.zeros((), jnp.int32) if ex is None else jnp.max(ex.gas_info["iterations"])
        return s, it

    @jax.checkpoint
    def block(s, _):
        s, its = jax.lax.scan(one, s, None, length=record_every)
        rec = coupled_records(s, csys, dem_params)
        rec["cg_iterations"] = jnp.max(its)
        return s, rec

    return jax.lax.scan(block, state, None, length=n_steps // record_every)


def advance_coupled(state: CoupledState, csys: CoupledSystem, dem_params, gas_params, drag_params,
                    dt_gas, n_steps: int, chunk: int = 100, record_every: int = 10,
                    max_regrow: int = 8, callback=None):
    """Host loop over compiled chunks of :func:`run_coupled` (chunked runs).

    After each chunk: a neighbour-list overflow redoes the chunk with a larger
    list (never dropped); non-finite positions, velocities or pressure raise
    SimulationError. ``callback(state, records)`` after each good chunk.
    chunk must be a multiple of record_every. Returns (state, concatenated records).
    """
    if chunk % record_every:
        raise ValueError(f"chunk={chunk} must be a multiple of record_every={record_every}")
    done, recs = 0, []
    while done < n_steps:
        todo = min(chunk, n_steps - done)
        rec_every = record_every if todo % record_every == 0 else todo
        start = state
        for _ in range(max_regrow + 1):
            new, rec = run_coupled(start, csys, dem_params, gas_params, drag_params, dt_gas,
                                   todo, rec_every)
            if csys.frozen_bed or not dem.overflowed(new.dem):
                break
            start = start.replace(dem=dem.regrow(start.dem, csys.dem))
        else:
            raise SimulationError("neighbour list kept overflowing after regrowth")
        if not csys.frozen_bed:
            dem.check_finite(new.dem, done + todo)
        if new.gas is not None and not bool(jnp.all(jnp.isfinite(new.gas.p))):
            raise SimulationError(f"non-finite gas pressure by gas step {done + todo}: reduce "
                                  "dt_gas (see choose_gas_time_step)")
        state, done = new, done + todo
        recs.append(rec)
        if callback is not None:
            callback(state, rec)
    return state, {k: jnp.concatenate([r[k] for r in recs]) for k in recs[0]}


__all__ = ["coupled_records", "run_coupled", "advance_coupled"]
