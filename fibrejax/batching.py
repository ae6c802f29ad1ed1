"""Decisions shared by the members of a batch, so that ``vmap`` keeps a ``lax.cond`` a cond.

Under ``jax.vmap`` a ``lax.cond`` whose predicate differs between the members of the
batch becomes a select: both branches are computed for every member. The DEM step skips
work with conds (the empty chunks of the active-slot contact evaluation, the neighbour
rebuild, :mod:`fibrejax.dem.system`); an ensemble (:mod:`fibrejax.runner.ensemble`) that
paid for both branches of every one of them would cost several single runs per member.

:func:`batch_max` is the identity outside ``vmap``; under ``vmap`` it returns the maximum
over the batch as an *unbatched* value (a ``custom_vmap`` rule), so a predicate built from
it is the same for every member and the cond stays a cond. The DEM uses it for bounds,
never for values: a chunk index below the batch's largest active-slot count but above a
member's own evaluates no slot of that member (its force and history are unchanged), and
:func:`shared_cond` runs the expensive branch once for the batch when any member needs it
and keeps each member's own branch by a select, so every member's result is exactly what
it is alone. :func:`member_cond` is for an expensive branch that members need at
different times (the neighbour table's rebuild): under ``vmap`` each member runs its own
branch, one member after the other (``lax.map``), so a member pays only for its own
rebuilds. Only integer and boolean values pass through the ``custom_vmap`` rules (no
tangents; :func:`member_cond` stops the gradient of its operand), so ``grad``,
``vmap(grad)`` and ``grad`` of a ``vmap`` all go through.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import custom_batching

__all__ = ["batch_max", "batch_any", "shared_cond", "member_cond"]


@custom_batching.custom_vmap
def batch_max(x):
    """``x`` alone; the maximum over the batch (unbatched) under ``vmap``.

    For integer or boolean ``x`` (counts, flags): a bound shared by the batch.
    """
    return x


@batch_max.def_vmap
def _batch_max_rule(axis_size, in_batched, x):
    (batched,) = in_batched
    return (jnp.max(x, axis=0) if batched else x), False


def batch_any(pred):
    """``pred`` alone; whether any member's ``pred`` holds (unbatched) under ``vmap``."""
    return batch_max(jnp.asarray(pred, jnp.int32)) > 0


def shared_cond(pred, true_fn, false_fn, operand):
    """``lax.cond(pred, true_fn, false_fn, operand)`` that stays a cond under ``vmap``.

    Alone it is that cond (``true_fn``'s result is selected where ``pred`` holds, which
    is ``true_fn``'s result itself). Under ``vmap``, ``true_fn`` runs for the whole batch
    when any member's ``pred`` holds and each member keeps the branch of its own ``pred``
    (a select); when none holds only ``false_fn`` runs. ``false_fn`` should be cheap
    (it runs in both branches), e.g. the identity.
    """
    return jax.lax.cond(batch_any(pred), lambda o: select(pred, true_fn, false_fn, o),
                        false_fn, operand)


def select(pred, true_fn, false_fn, operand):
    """``lax.cond(pred, ...)`` without a conditional: both branches run and ``jnp.where``
    keeps ``true_fn``'s result where ``pred`` holds (per member under ``vmap``). For an
    accelerator, where a conditional costs a device-host round trip."""
    a, b = true_fn(operand), false_fn(operand)
    return jax.tree_util.tree_map(lambda x, y: jnp.where(pred, x, y), a, b)


def _broadcast(a, batched: bool, size: int):
    return a if batched else jnp.broadcast_to(a, (size,) + jnp.shape(a))


def member_cond(pred, true_fn, false_fn, operand):
    """``lax.cond(pred, true_fn, false_fn, operand)`` for integer results, per member under vmap.

    Under ``vmap`` the members run one after the other (``lax.map``), each taking the
    branch of its own ``pred``: the cost of the expensive branch is paid only by the
    members that need it, not by the whole batch. The branches must return integers or
    booleans only (indices, flags): ``operand`` is not differentiated (``stop_gradient``),
    so the rule never sees a tangent.
    """
    operand = jax.lax.stop_gradient(operand)

    @custom_batching.custom_vmap
    def run(p, o):
        return jax.lax.cond(p, true_fn, false_fn, o)

    @run.def_vmap
    def _rule(axis_size, in_batched, p, o):
        p_batched, o_batched = in_batched
        p = _broadcast(p, p_batched, axis_size)
        o = jax.tree_util.tree_map(lambda a, b: _broadcast(a, b, axis_size), o, o_batched)
        out = jax.lax.map(lambda po: jax.lax.cond(po[0], true_fn, false_fn, po[1]), (p, o))
        return out, jax.tree_util.tree_map(lambda _: True, out)

    return run(pred, operand)
