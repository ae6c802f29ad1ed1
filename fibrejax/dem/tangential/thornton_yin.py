"""Mindlin-Deresiewicz tangential force with Thornton & Yin (1991) history ("thornton-yin").

The seed paper's tangential law (section 2.1): loading, unloading and reloading
branches of the Mindlin & Deresiewicz (1953) solution, in the explicit
incremental form of Thornton & Yin (1991), capped at mu F_n. The record of a
contact slot carries the spring force, the loading direction, the previous
normal force and the turning points of the branches.
"""
from __future__ import annotations

import jax.numpy as jnp

from ..._pytree import pytree_dataclass
from ...lawparams import LawParams
from .. import vectors as vec
from ..vectors import dot, safe_cbrt01, safe_norm, unit
from .base import MODE_NONE, TangentialModel, carry_to_tangent_plane, code, coulomb_cap, scalar, vector

# Branch codes of the Thornton-Yin history (the ``mode`` field; 0 is MODE_NONE).
MODE_LOADING = 1    # on the virgin Mindlin-Deresiewicz curve (or gross sliding)
MODE_UNLOADING = 2  # Masing branch from the turning point T* (T decreasing)
MODE_RELOADING = 3  # Masing branch from the turning point T** (T increasing)


@pytree_dataclass
class ThorntonYinHistory:
    """Tangential-contact memory, one record per contact slot (leading shape [...]).

    All zeros means "no contact". The Thornton-Yin law works on a signed scalar
    ``T`` measured along ``direction`` (the loading direction, a unit vector in the
    tangent plane that follows the spring force); ``t_star``, ``t_2star`` and
    ``t_env`` are signed/positive values of that scalar.

    Attributes:
      ft: tangential spring (elastic) force on sphere i, [..., 3] (N); it lies in
        the tangent plane and opposes the accumulated tangential displacement.
      direction: loading direction e, [..., 3] (unit vector or zero); the scalar
        tangential force is ``T = -ft . e``.
      fn: elastic (Hertz) normal force of the previous step, [...] (N); gives dN.
      t_star: turning-point force T* where the last unloading began, [...] (N).
      t_2star: turning-point force T** where the last reloading began, [...] (N).
      t_env: magnitude of T on the virgin loading curve when it was last left,
        [...] (N); an unloading/reloading branch that reaches -t_env / +t_env rejoins
        the virgin curve (Masing's rule).
      mode: branch code, [...] int32: 0 none, 1 loading, 2 unloading, 3 reloading.
    """

    ft: jnp.ndarray = vector("tangential spring force on sphere i (N)")
    direction: jnp.ndarray = vector("loading direction (unit or zero)")
    fn: jnp.ndarray = scalar("elastic normal force of the previous step (N)")
    t_star: jnp.ndarray = scalar("turning-point force T* (N)")
    t_2star: jnp.ndarray = scalar("turning-point force T** (N)")
    t_env: jnp.ndarray = scalar("|T| on the virgin curve when last left (N)")
    mode: jnp.ndarray = code("0 none, 1 loading, 2 unloading, 3 reloading")


def thornton_yin_update(t_vec, ddelta, a, N, dN, mu, G_eff, hist_dir, t_star,
                        t_2star, t_env, mode):
    """Mindlin-Deresiewicz tangential force with Thornton & Yin (1991) history.

    One explicit increment of the scalar law along the loading direction e (a unit
    vector following the spring force), for a contact of radius ``a`` (m) under the
    new elastic normal force ``N`` (N) that changed by ``dN`` since the last step::

        dT = 8 G* a theta ds + d mu dN (1 - theta)
        theta^3 = 1 - (d T + mu dN) / (mu N)             loading (d = direction)
        theta^3 = 1 - (T* - T + 2 mu dN) / (2 mu N)       unloading (d = -1)
        theta^3 = 1 - (T - T** + 2 mu dN) / (2 mu N)      reloading (d = +1)
        theta = 1 when mu dN >= 8 G* a |ds| (no micro-slip while N grows)

    ``theta = c / a`` is the ratio of the stick radius to the contact radius; at
    constant N the loading branch integrates to
    ``T = mu N [1 - (1 - delta_t / delta_t*)^(3/2)]``, ``delta_t* = 3 mu N / (16 G* a)``,
    and the unloading/reloading branches are its Masing images (doubled scale).
    For varying N the loading formula is the explicit form of the exact
    Mindlin-Deresiewicz solution for a shrinking stick zone (Jaeger / Ciavarella
    superposition: ``T = mu [N(a) - N(c)]``), to which it converges at first order.
    A reversal of ``ds`` starts a new branch at the turning point (T* or T**);
    a branch that reaches the mirror of the virgin envelope rejoins the virgin
    curve (Masing); deeper memory of nested loops is not kept. On steps with
    micro-slip, ``T* += mu dN``, ``T** -= mu dN``, ``t_env += mu dN`` (in the
    superposition picture the turning point ``mu [N - N(c*)]`` moves with N), all
    kept within ``[-mu N, mu N]``; a no-slip step (``mu dN >= 8 G* a |ds|``: the new
    contact area sticks) leaves them unchanged (shifting them there would soften
    the contact without any slip having occurred). The component of the increment
    normal to e (a change of loading direction) is taken with the no-slip
    stiffness ``8 G* a``, the elastic response of a fresh direction; the vector is
    then capped at ``mu N`` (gross sliding, branch reset to loading with
    ``t_env = mu N``).

    Vectors are (x, y, z) tuples of [...] arrays (:mod:`fibrejax.dem.vectors`).

    Args:
      t_vec: carried spring force aligned with the tangential displacement (N).
      ddelta: tangential displacement increment v_t dt (m).
      hist_dir: carried loading direction (unit or zero).
      t_star, t_2star, t_env, mode: the scalar history (see :class:`ThorntonYinHistory`).

    Returns:
      (t_vec_new, direction, t_star, t_2star, t_env, mode, K_t) with K_t = 8 G* a theta
      the tangent stiffness of the step (0 while sliding), used by eq 2.8.
    """
    dtype = ddelta[0].dtype
    k0 = 8.0 * G_eff * a
    muN = mu * N
    muN_s = jnp.where(muN > 0, muN, 1.0)
    mu_dN = mu * dN

    # --- loading direction: follow the spring force, keep the sign convention
    t_mag = safe_norm(t_vec)
    has_force = t_mag > 0
    has_dir = safe_norm(hist_dir) > 0
    sgn = jnp.where(dot(t_vec, hist_dir) < 0, -1.0, 1.0)
    e = vec.where(has_force, vec.scale(sgn, unit(t_vec)),
                  vec.where(has_dir, hist_dir, unit(ddelta)))
    T = dot(t_vec, e)                      # signed, |T| = |t_vec|
    ds = dot(ddelta, e)
    dperp = vec.sub(ddelta, vec.scale(ds, e))
    e, T, ds, dperp = vec.materialize((e, T, ds, dperp))

    # --- branch selection (reversals open Masing branches at turning points)
    mode = jnp.where(mode == MODE_NONE, MODE_LOADING, mode)
    rev_load = (mode == MODE_LOADING) & (T * ds < 0)
    rev_unload = (mode == MODE_UNLOADING) & (ds > 0)
    rev_reload = (mode == MODE_RELOADING) & (ds < 0)
    to_unload = (rev_load & (T > 0)) | rev_reload
    to_reload = (rev_load & (T < 0)) | rev_unload
    mode = jnp.where(to_unload, MODE_UNLOADING, jnp.where(to_reload, MODE_RELOADING, mode))
    t_star = jnp.where(to_unload, T, t_star)
    t_2star = jnp.where(to_reload, T, t_2star)
    t_env = jnp.where(rev_load, jnp.abs(T), t_env)

    d_load = jnp.where(ds != 0, jnp.sign(ds), jnp.sign(T))
    d = jnp.where(mode == MODE_LOADING, d_load,
                  jnp.where(mode == MODE_UNLOADING, -1.0, 1.0)).astype(dtype)
    mode, t_star, t_2star, t_env, d = vec.materialize((mode, t_star, t_2star, t_env, d))

    # --- theta of the current branch
    x_load = 1.0 - (d * T + mu_dN) / muN_s
    x_unload = 1.0 - (t_star - T + 2.0 * mu_dN) / (2.0 * muN_s)
    x_reload = 1.0 - (T - t_2star + 2.0 * mu_dN) / (2.0 * muN_s)
    x = jnp.where(mode == MODE_LOADING, x_load,
                  jnp.where(mode == MODE_UNLOADING, x_unload, x_reload))
    theta = safe_cbrt01(jnp.clip(x, 0.0, 1.0))
    no_slip = (dN > 0) & (mu_dN >= k0 * jnp.abs(ds))
    theta = jnp.where(no_slip, 1.0, theta)

    T_new = T + k0 * theta * ds + d * mu_dN * (1.0 - theta)
    theta, no_slip, T_new = vec.materialize((theta, no_slip, T_new))

    # --- Masing: a branch reaching the mirrored envelope rejoins the virgin curve
    rejoin = (((mode == MODE_UNLOADING) & (T_new <= -t_env))
              | ((mode == MODE_RELOADING) & (T_new >= t_env)))
    mode = jnp.where(rejoin, MODE_LOADING, mode)

    # --- while the slip annulus is active the loop follows the Coulomb limits as
    #     N changes; a no-slip step (new contact area sticks) leaves the memory as is
    shift = jnp.where(no_slip, 0.0, mu_dN)
    t_star = jnp.clip(t_star + shift, -muN, muN)
    t_2star = jnp.clip(t_2star - shift, -muN, muN)
    t_env = jnp.where(mode == MODE_LOADING, jnp.abs(T_new), jnp.clip(t_env + shift, 0.0, muN))

    # --- vector force, Coulomb cap (gross sliding)
    t_new, sliding = coulomb_cap(vec.add(vec.scale(T_new, e), vec.scale(k0, dperp)), muN)
    mode = jnp.where(sliding, MODE_LOADING, mode)
    t_env = jnp.where(sliding, muN, t_env)
    k_t = jnp.where(sliding, 0.0, k0 * theta)
    return t_new, e, t_star, t_2star, t_env, mode.astype(jnp.int32), k_t


@pytree_dataclass
class ThorntonYinParams(LawParams):
    """No constants of its own: mu and G* are the materials of DEMParams."""


class ThorntonYin(TangentialModel):
    """Mindlin-Deresiewicz with Thornton & Yin (1991) history (:func:`thornton_yin_update`)."""

    name = "thornton-yin"
    Params = ThorntonYinParams
    History = ThorntonYinHistory

    @staticmethod
    def update(law, hist, n, ddelta, a, F_n):
        mu, G_eff = law.mu, law.G_eff
        # the spring force aligned with the displacement is -ft (ft acts on i)
        t_vec = vec.neg(carry_to_tangent_plane(hist.ft, n))
        dir_c = unit(carry_to_tangent_plane(hist.direction, n))
        t_vec, dir_c = vec.materialize((t_vec, dir_c))
        dN = F_n - jnp.where(hist.mode != MODE_NONE, hist.fn, 0.0)
        t_new, e, t_star, t_2star, t_env, mode, k_t = thornton_yin_update(
            t_vec, ddelta, a, F_n, dN, mu, G_eff, dir_c, hist.t_star, hist.t_2star,
            hist.t_env, hist.mode)
        new = ThorntonYinHistory(ft=vec.neg(t_new), direction=e, fn=F_n, t_star=t_star,
                                 t_2star=t_2star, t_env=t_env, mode=mode)
        return vec.neg(t_new), k_t, new


__all__ = ["ThorntonYinParams", "MODE_LOADING", "MODE_UNLOADING", "MODE_RELOADING", "ThorntonYinHistory",
           "thornton_yin_update", "ThorntonYin"]
