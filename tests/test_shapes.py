"""Fibre shapes at insertion (fibrejax.scene.shapes) and their stress-free state.

References: the geometry of a circle (chord d between consecutive centres, all centres at
radius 1/kappa from one point), the insertion rule (no two fibres closer than (1 + gap) d),
and rigid-body motion: a bonded arc inserted stress-free and set spinning in free space
keeps every pairwise distance (the bonds are incremental, eqs 2.1-2.4, so the insertion
shape is the rest shape).
"""
import jax.numpy as jnp
import numpy as np
import pytest

from fibrejax.dem import system as dem
from fibrejax.errors import ConfigError
from fibrejax.dem.params import DEMModel, DEMParams, Domain
from fibrejax.runner import DEMProgram, run_chunk
from fibrejax.scene.fibres import insert_fibres
from fibrejax.scene.shapes import FIBRE_SHAPES, arc, straight

D = 2e-3


def _circle_radius(p):
    """Least-squares circle through planar points p [n, 2]: (centre, radius)."""
    A = np.c_[2 * p, np.ones(len(p))]
    c = np.linalg.lstsq(A, (p ** 2).sum(1), rcond=None)[0]
    return c[:2], np.sqrt(c[2] + c[:2] @ c[:2])


def test_arc_and_straight_shapes_have_touching_spheres():
    for n in (2, 6, 12):
        s = straight(n, D)
        np.testing.assert_allclose(np.linalg.norm(np.diff(s, axis=0), axis=1), D, rtol=1e-14)
        a = arc(n, D, curvature=80.0)
        np.testing.assert_allclose(np.linalg.norm(np.diff(a, axis=0), axis=1), D, rtol=1e-12)
        if n > 2:
            _, R = _circle_radius(a[:, :2])
            np.testing.assert_allclose(R, 1 / 80.0, rtol=1e-10)
        np.testing.assert_allclose(a.mean(axis=0), 0.0, atol=1e-17)
        np.testing.assert_array_equal(arc(n, D, 0.0), s)
    with pytest.raises(ConfigError, match="fibres.curvature"):
        arc(12, D, curvature=400.0)                  # 12 spheres on a 2.5 mm circle close up
    assert FIBRE_SHAPES.names() == ("straight", "arc")


def test_inserted_arcs_do_not_touch_and_keep_their_shape():
    x = insert_fibres(30, 6, D, (0.03, 0.03, 0.03), seed=4, shape="arc", curvature=60.0)
    flat = x.reshape(-1, 3)
    own = np.repeat(np.arange(30), 6)
    dv = flat[:, None] - flat[None]
    dv[..., [0, 2]] -= 0.03 * np.round(dv[..., [0, 2]] / 0.03)
    dist = np.linalg.norm(dv, axis=-1)
    other = own[:, None] != own[None]
    assert dist[other].min() >= 1.02 * D * (1 - 1e-12)
    for f in x:
        np.testing.assert_allclose(np.linalg.norm(np.diff(f, axis=0), axis=1), D, rtol=1e-12)
        # the body frame is turned, not deformed: the arc's pairwise distances are the template's
        t = arc(6, D, 60.0)
        np.testing.assert_allclose(np.linalg.norm(f[:, None] - f[None], axis=-1),
                                   np.linalg.norm(t[:, None] - t[None], axis=-1), atol=1e-15)


def test_a_spinning_arc_is_stress_free():
    params = DEMParams.create(radius=D / 2, E_c=1e7, E_b=1e7, gravity=(0.0, 0.0, 0.0))
    model = DEMModel(n_fibres=1, n_per_fibre=6, domain=Domain(lengths=(0.05, 0.05, 0.05)),
                     walls=False)
    system = dem.make_system(model, params)
    x = arc(6, D, 60.0)[None] + 0.025
    omega = np.array([0.3, -0.2, 0.5])                           # rad/s, a rigid spin
    v = np.cross(omega, x[0] - x[0].mean(0))[None] + np.array([0.1, 0.0, -0.05])
    s0 = dem.init_state(system, jnp.asarray(x), jnp.asarray(v),
                        jnp.broadcast_to(jnp.asarray(omega), x.shape))
    out, _ = run_chunk(DEMProgram.create(system, params, 2e-6), s0, 5000)   # 10 ms
    y = np.asarray(out.spheres.x)[0]
    pair = lambda p: np.linalg.norm(p[:, None] - p[None], axis=-1)
    # rigid motion but for the elastic response to the centrifugal load m omega^2 r ~ 4e-9 N
    # per sphere: bending of the 10 mm arc (3 E_b I / L^3 ~ 24 N/m) opens it by ~2e-10 m at
    # most (measured at 10x this spin: 2.2e-10 m, so ~2e-12 m here): tolerance 2e-11 m.
    # A bond that took the straight chain for its rest shape would pull the arc straight
    # by its sagitta (~0.2 mm).
    np.testing.assert_allclose(pair(y), pair(x[0]), rtol=0, atol=1e-8 * D)
    assert np.linalg.norm(y.mean(0) - x[0].mean(0)) > 5e-4      # it did move (1.1 mm)
