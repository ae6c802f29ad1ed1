"""The DEM step with its work split over several devices of one host (e.g. the CPU cores).

Force decomposition, not domain decomposition: every device holds all spheres
(positions, velocities, spins: replicated) and computes the forces of its share of
the interactions: the pairs (i, j) with (i + j) mod D = d of its own pair list
(built and rebuilt by each device for its share, :func:`fibrejax.dem.neighbours.build`),
the walls of its block of N / D spheres and the bonds of its block of F / D fibres
(their histories live on that device only). One all-reduce (``psum``) of the partial
forces and torques per step gives every device the total, and each integrates all
spheres (cheap, and it keeps them identical without a broadcast). With D CPU devices
(``XLA_FLAGS=--xla_force_host_platform_device_count=D`` before JAX starts) the step
runs on D cores; the result equals the one-device step up to the order of summation.

Layout of a state on D devices (:func:`state_specs`): the pair lists and their contact
histories are stacked along their first axis ([D N, K, ...]: device d's list is rows
d N .. (d + 1) N - 1), the wall histories are split by sphere blocks and the bond states
by fibre blocks; everything else is replicated. F must be a multiple of D.
"""
from __future__ import annotations

import functools

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

AXIS = "dem"


@functools.lru_cache(maxsize=None)
def mesh(devices: int) -> Mesh:
    """A 1-D mesh of the first ``devices`` devices (axis :data:`AXIS`)."""
    have = jax.devices()
    if len(have) < devices:
        raise ValueError(
            f"the DEM system asks for {devices} devices but JAX has {len(have)} "
            f"({have[0].platform}); on a CPU set XLA_FLAGS=--xla_force_host_platform_device_count="
            f"{devices} before JAX starts")
    return Mesh(np.array(have[:devices]), (AXIS,))


def state_specs(state):
    """PartitionSpecs of a DEMState on the mesh (module docstring)."""
    split, whole = P(AXIS), P()
    tree = lambda t, spec: jax.tree_util.tree_map(lambda _: spec, t)
    return state.replace(spheres=tree(state.spheres, whole), bonds=tree(state.bonds, split),
                         contacts=tree(state.contacts, split), walls=tree(state.walls, split),
                         nbrs=tree(state.nbrs, split), x_ref=whole, time=whole,
                         n_rebuilds=whole, bodies=tree(state.bodies, whole))


def place(state, devices: int):
    """``state`` put on the mesh of ``devices`` devices with its :func:`state_specs`."""
    m = mesh(devices)
    shardings = jax.tree_util.tree_map(lambda s: NamedSharding(m, s), state_specs(state))
    return jax.device_put(state, shardings)


def split_step(local_step, devices: int):
    """``local_step(state, params, dt, f_ext) -> (state, aux)`` run on every device of the
    mesh, each on its share of the state (``shard_map``); aux is replicated."""
    def run(state, params, dt, f_ext):
        whole = lambda t: jax.tree_util.tree_map(lambda _: P(), t)
        specs = state_specs(state)
        fn = jax.shard_map(local_step, mesh=mesh(devices),
                           in_specs=(specs, whole(params), P(), whole(f_ext)),
                           out_specs=(specs, P()))
        return fn(state, params, dt, f_ext)
    return run


def part_index():
    """This device's index on the mesh axis (inside :func:`split_step`)."""
    return jax.lax.axis_index(AXIS)


def total(x):
    """Sum over the devices of the mesh (inside :func:`split_step`)."""
    return jax.lax.psum(x, AXIS)
