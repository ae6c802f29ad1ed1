"""Reverse-mode friendly long scans: lax.scan checkpointed at two levels."""
from __future__ import annotations

import math

import jax


def block_length(n_steps: int) -> int:
    """Block size B of :func:`checkpointed_scan`: the divisor of n_steps nearest sqrt(n_steps)."""
    divisors = [b for b in range(1, n_steps + 1) if n_steps % b == 0]
    return min(divisors, key=lambda b: (abs(b - math.sqrt(n_steps)), b))


def checkpointed_scan(body, carry, xs):
    """lax.scan(body, carry, xs) as a scan over blocks of B steps, checkpointed at both levels.

    Reverse mode then stores the carry at every block boundary (n/B) and, while
    one block is replayed, at each of its B steps, instead of every intermediate
    of every step: memory ~ (n/B + B) carries + one step's intermediates, i.e.
    ~2 sqrt(n) carries when n has a divisor near sqrt(n) (:func:`block_length`).
    The forward pass is computed about three times in a gradient. Only one copy
    of ``body`` is compiled. xs: array with leading axis n. Returns (carry, ys)
    like lax.scan (ys with leading axis n, or None).
    """
    n = xs.shape[0]
    B = block_length(n)
    inner = jax.checkpoint(body)

    @jax.checkpoint
    def block(c, xb):
        return jax.lax.scan(inner, c, xb)

    carry, ys = jax.lax.scan(block, carry, xs.reshape((n // B, B) + xs.shape[1:]))
    ys = jax.tree_util.tree_map(lambda y: y.reshape((n,) + y.shape[2:]), ys)
    return carry, ys


__all__ = ["checkpointed_scan", "block_length"]
