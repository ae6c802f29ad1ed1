"""The ways of evaluating one DEM step agree: every entry at once (the accelerator path, no
loop or conditional) or only the active ones (CPU), and one device or the work split over two.

Reference: the one-device CPU path ("active"). The paths differ only in the order in which
the same contact forces are summed, so in float64 they agree to round-off (the beds are
chaotic, so round-off grows over the steps; the tolerances hold a margin of 1e3 over the
differences measured).
"""
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fibrejax.dem import system as dem
from fibrejax.dem.params import DEMModel, DEMParams, Domain
from fibrejax.runner import DEMProgram, run_chunk
from fibrejax.scene.fibres import insert_fibres

R = 1.0e-3


def _scene(evaluate="auto", devices=1, n_fibres=24):
    """Fibres of four spheres thrown at each other and at the bottom wall in a small box."""
    L = (0.02, 0.03, 0.02)
    x = insert_fibres(n_fibres, 4, 2 * R, L, seed=11)
    rng = np.random.default_rng(3)
    target = np.array([0.5 * L[0], 2 * R, 0.5 * L[2]])
    v = np.repeat(rng.normal(scale=0.2, size=(n_fibres, 1, 3)), 4, axis=1)
    v += (target - x.mean(1))[:, None, :] * 200.0              # converge near the floor
    params = DEMParams.create(radius=R, E_c=1e6, E_b=1e6, mu=0.4)
    model = DEMModel(n_fibres=n_fibres, n_per_fibre=4, domain=Domain(lengths=L, top_wall=True))
    system = dem.make_system(model, params, skin=0.4 * R, evaluate=evaluate, devices=devices)
    return system, params, dem.init_state(system, jnp.asarray(x), jnp.asarray(v))


def _run(system, params, state, steps=1500, dt=2e-6):
    return run_chunk(DEMProgram.create(system, params, dt), state, steps)[0]


def test_every_entry_path_matches_the_active_path():
    outs = {}
    for evaluate in ("active", "all"):
        system, params, s0 = _scene(evaluate)
        outs[evaluate] = _run(system, params, s0)
    a, b = outs["active"], outs["all"]
    assert int(jnp.sum(a.contacts.mode != 0)) > 10          # contacts did happen
    assert int(jnp.sum(a.walls.mode != 0)) > 0
    assert int(a.n_rebuilds) > 0
    assert int(a.n_rebuilds) == int(b.n_rebuilds)      # the select rebuilds when the cond does
    for name in ("x", "v", "w"):
        p, q = (np.asarray(getattr(s.spheres, name)) for s in (a, b))
        np.testing.assert_allclose(p, q, rtol=0, atol=1e-9 * np.abs(p).max())
    np.testing.assert_allclose(np.asarray(a.contacts.ft), np.asarray(b.contacts.ft), rtol=0,
                               atol=1e-9 * float(np.abs(np.asarray(a.contacts.ft)).max()))
    assert np.array_equal(np.asarray(a.contacts.mode), np.asarray(b.contacts.mode))


@pytest.mark.parametrize("M, p", [(5000, 0.1), (5000, 0.0), (5000, 1.0), (7, 0.5)])
def test_active_index_lists_the_selected_entries_in_order(M, p):
    """The active path's list of entries (one scatter of the running count) is exactly
    numpy's nonzero, padded with the out-of-range index M; the chunks tile it."""
    from fibrejax.dem import active as act
    mask = np.random.default_rng(M).random(M) < p
    size, n_chunks = act.chunking(M)
    index, count = act.active_index(jnp.asarray(mask), size, n_chunks)
    want = np.full(size * n_chunks, M)
    want[:mask.sum()] = np.nonzero(mask)[0]
    assert int(count) == mask.sum()
    assert np.array_equal(np.asarray(index), want)
    chunks = [np.asarray(act.chunk_of(index, jnp.int32(k), size)) for k in range(n_chunks)]
    assert np.array_equal(np.concatenate(chunks), want)



@pytest.mark.parametrize("M, count, p", [(5000, 1700, 0.3), (5000, 0, 0.5), (5000, 5000, 1.0),
                                         (7, 5, 0.5)])
def test_selected_index_lists_a_compact_lists_entries_chunk_by_chunk(M, count, p):
    """The pair pass's list of entries, built chunk by chunk over the first ``count`` of M
    only (chunks past it skipped), is numpy's nonzero of the whole mask (no True past
    ``count``), under jit as well."""
    from fibrejax.dem import active as act
    mask = (np.random.default_rng(count).random(M) < p) & (np.arange(M) < count)
    size, n_chunks = act.chunking(M)
    padded = jnp.asarray(np.pad(mask, (0, size * n_chunks - M)))
    test = lambda k: jax.lax.dynamic_slice_in_dim(padded, k * size, size)
    run = jax.jit(lambda c: act.selected_index(test, c, size, n_chunks, M))
    index, n = run(jnp.int32(count))
    want = np.full(size * n_chunks, M)
    want[:mask.sum()] = np.nonzero(mask)[0]
    assert int(n) == mask.sum()
    assert np.array_equal(np.asarray(index), want)

def test_every_entry_path_has_no_loop_or_conditional_in_its_step():
    """The accelerator path's whole step, the neighbour rebuild included (a select, not a
    cond), compiles to straight-line code; the CPU path keeps its conds (a check that the
    test sees them)."""
    for evaluate, straight in (("all", True), ("active", False)):
        system, params, s0 = _scene(evaluate)
        fn = jax.jit(lambda s: dem.step(s, system, params, 1e-6))
        text = fn.lower(s0).compile().as_text()
        assert (" while(" not in text and " conditional(" not in text) == straight, evaluate


_TWO_DEVICES = textwrap.dedent("""
    import os, sys
    os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
    import jax
    jax.config.update("jax_enable_x64", True)
    import numpy as np
    sys.path.insert(0, {tests!r})
    from test_dem_paths import _scene, _run
    one = _run(*_scene(devices=1))
    two = _run(*_scene(devices=2))
    assert len(two.nbrs.idx.sharding.device_set) == 2
    for name in ("x", "v", "w"):
        p, q = (np.asarray(getattr(s.spheres, name)) for s in (one, two))
        err = np.abs(p - q).max() / np.abs(p).max()
        assert err < 1e-9, (name, err)
    assert int(one.n_rebuilds) == int(two.n_rebuilds) > 0
    n1 = int((np.asarray(one.contacts.mode) != 0).sum())
    n2 = int((np.asarray(two.contacts.mode) != 0).sum())
    assert n1 == n2 > 10, (n1, n2)
    print("ok")
""")


@pytest.mark.slow      # 25-50 s: CI's slow pass (the default suite stays near 10 min)
def test_two_devices_match_one():
    # a fresh interpreter: the number of CPU devices is fixed when JAX starts
    code = _TWO_DEVICES.format(tests=os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ)
    env.pop("XLA_FLAGS", None)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         timeout=900)
    assert out.returncode == 0 and "ok" in out.stdout, out.stderr[-3000:]
