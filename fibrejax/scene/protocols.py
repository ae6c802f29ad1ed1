"""Run protocols built from DEM chunks: deposition (dry settling under gravity)."""
from __future__ import annotations

import dataclasses
import time
from typing import Callable

import jax.numpy as jnp
import numpy as np

from ..dem import system as dem
from ..runner import DEMProgram, SaveAt, advance, observers


@dataclasses.dataclass
class DepositionResult:
    state: dem.DEMState
    times: np.ndarray          # s, at each record
    kinetic: np.ndarray        # J (translational + rotational)
    potential: np.ndarray      # J
    bond_elastic: np.ndarray   # J
    rms_speed: float           # m/s at the end
    settled: bool
    wall_seconds: float
    steps: int


def rms_speed(state: dem.DEMState) -> float:
    v = np.asarray(state.spheres.v)
    return float(np.sqrt(np.mean(np.sum(v * v, axis=-1))))


def deposit(state: dem.DEMState, system: dem.DEMSystem, params, dt: float, max_time: float,
            settle_velocity: float, chunk_steps: int = 2000, record_every: int = 0,
            min_time: float = 0.0, progress: Callable | None = None) -> DepositionResult:
    """Let the fibres fall onto the bottom wall until the rms speed < settle_velocity.

    Runs chunks of ``chunk_steps`` steps; stops at ``max_time`` (s) of simulated time
    if the bed has not settled by then (``settled`` is False). ``progress(done_s,
    total_s, state)`` is called after each chunk.
    """
    record_every = record_every or max(1, chunk_steps // 10)
    record_every = min(record_every, chunk_steps)
    n_total = int(np.ceil(max_time / dt))
    t_rec, ke, pe, eb = [], [], [], []
    t0 = time.perf_counter()
    steps = 0
    settled = False
    while steps < n_total:
        todo = min(chunk_steps, n_total - steps)
        todo = max(record_every, (todo // record_every) * record_every)
        res = advance(DEMProgram.create(system, params, dt), state, todo, chunk=todo,
                      save=SaveAt.of(record_every, energies=observers.energies))
        state, rec = res.state, res.records.get("energies", {})
        steps += todo
        if rec:
            k = np.asarray(rec["kinetic_translational"]) + np.asarray(rec["kinetic_rotational"])
            n_rec = len(k)
            t_rec.append(float(state.time) - dt * record_every * np.arange(n_rec)[::-1])
            ke.append(k)
            pe.append(np.asarray(rec["potential"]))
            eb.append(np.asarray(rec["bond_elastic"]))
        if progress is not None:
            progress(steps * dt, n_total * dt, state)
        if steps * dt >= min_time and rms_speed(state) < settle_velocity:
            settled = True
            break
    cat = lambda a: np.concatenate(a) if a else np.zeros(0)
    return DepositionResult(state=state, times=cat(t_rec), kinetic=cat(ke), potential=cat(pe),
                            bond_elastic=cat(eb), rms_speed=rms_speed(state), settled=settled,
                            wall_seconds=time.perf_counter() - t0, steps=steps)
