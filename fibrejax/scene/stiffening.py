"""The deposition's stiffening schedule: the moduli it steps through from its soft start
to the scene's own.

A deposition falls with its moduli capped at ``deposition.modulus`` (a soft bed settles
in fewer, longer steps), then stiffens in stages a factor STIFFEN_FACTOR apart up to the
moduli the scene uses. The schedule is a rule of the scene (its step count is checked
where the scene is, :func:`fibrejax.scene.build.check_step_counts`) and of the deposition job
(:mod:`fibrejax.jobs.deposition`), so it lives here, below both.
"""
from __future__ import annotations

import math

STIFFEN_FACTOR = math.sqrt(10.0)
"""Modulus ratio between successive stiffening stages."""


def stiffening_moduli(soft: float, target: float) -> list[float]:
    """Moduli of the stiffening stages from ``soft`` to ``target`` (Pa), factor sqrt(10) apart,
    ending exactly at ``target``; empty when soft >= target."""
    out, E = [], soft
    while E * STIFFEN_FACTOR < target * (1 - 1e-9):
        E *= STIFFEN_FACTOR
        out.append(E)
    return out + [target] if soft < target else []


__all__ = ["STIFFEN_FACTOR", "stiffening_moduli"]
