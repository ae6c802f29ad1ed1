"""Fixed points y* = G(y*, params) with implicit-function-theorem derivatives.

A steady state of a time-stepping scheme is a fixed point of its step map G. Its
derivative with respect to the parameters needs none of the iterations that led to it:
differentiating y* = G(y*, p) gives (I - dG/dy) dy*/dp = dG/dp, so reverse mode solves
one linear system with the transposed Jacobian at y*,

    lambda = (dG/dy)^T lambda + ybar,        pbar = (dG/dp)^T lambda,

by GMRES (lineax), one vector-Jacobian product of G per iteration; the memory is that
of one step's linearisation and GMRES's Krylov basis (restart 50), not of the
iterations. :func:`fixed_point` is the forward iteration and that backward rule (a
``jax.custom_vjp``): the discrete map is iterated as it is (no pseudo-time ODE around
it), so the derivative is exactly that of the fixed point of the scheme that is run.
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp


def relative_change(new, old):
    """max_i |new_i - old_i| / (1 + |new_i|) over every leaf (the convergence measure)."""
    leaves = jax.tree_util.tree_leaves(jax.tree_util.tree_map(
        lambda a, b: jnp.max(jnp.abs(a - b) / (1.0 + jnp.abs(a))), new, old))
    return functools.reduce(jnp.maximum, leaves)


@functools.partial(jax.custom_vjp, nondiff_argnums=(0, 3, 4, 5))
def fixed_point(step, y0, params, rtol: float, max_steps: int, adjoint_rtol: float):
    """Iterate y <- step(y, params) from y0 until one step changes y by at most ``rtol``.

    Converged means :func:`relative_change` <= rtol (the variables of y should be scaled
    to order one), at most ``max_steps`` steps. ``step`` must be a function of (y, params)
    only (no traced values in a closure); ``params`` is any pytree.

    Returns (y*, steps taken, converged). Reverse mode: the cotangent of y* is carried to
    ``params`` by the implicit function theorem (module docstring), GMRES to a relative
    residual ``adjoint_rtol``; if GMRES does not reach it the parameter cotangent is NaN,
    so a caller that checks its gradient sees the failure. y0 gets a zero cotangent (a
    fixed point does not depend on where the iteration started).
    """
    return _iterate(step, y0, params, rtol, max_steps)


def _iterate(step, y0, params, rtol, max_steps):
    def cond(carry):
        _, k, change = carry
        return (k < max_steps) & (change > rtol)

    def body(carry):
        y, k, _ = carry
        new = step(y, params)
        return new, k + 1, relative_change(new, y)

    inf = jnp.asarray(jnp.inf, jnp.result_type(float))
    y, k, change = jax.lax.while_loop(cond, body, (y0, jnp.asarray(0, jnp.int32), inf))
    return y, k, change <= rtol


def _fixed_point_fwd(step, y0, params, rtol, max_steps, adjoint_rtol):
    y, k, ok = _iterate(step, y0, params, rtol, max_steps)
    return (y, k, ok), (y, params, y0)


def _fixed_point_bwd(step, rtol, max_steps, adjoint_rtol, residuals, cotangents):
    import lineax as lx     # here, so importing fibrejax does not import lineax
    y, params, y0 = residuals
    ybar = cotangents[0]
    _, vjp_y = jax.vjp(lambda v: step(v, params), y)
    operator = lx.FunctionLinearOperator(
        lambda lam: jax.tree_util.tree_map(jnp.subtract, lam, vjp_y(lam)[0]),
        jax.eval_shape(lambda: y))
    solver = lx.GMRES(rtol=adjoint_rtol, atol=0.0, restart=50, stagnation_iters=50)
    sol = lx.linear_solve(operator, ybar, solver, throw=False)
    ok = sol.result == lx.RESULTS.successful
    _, vjp_p = jax.vjp(lambda p: step(y, p), params)
    pbar = vjp_p(sol.value)[0]
    pbar = jax.tree_util.tree_map(
        lambda g: jnp.where(ok, g, jnp.nan) if jnp.issubdtype(g.dtype, jnp.inexact) else g, pbar)
    return jax.tree_util.tree_map(jnp.zeros_like, y0), pbar


fixed_point.defvjp(_fixed_point_fwd, _fixed_point_bwd)

__all__ = ["fixed_point", "relative_change"]
