"""The defaults that the config and the engine share: one place for each.

A scene-file key whose value an engine function also takes (the drag law, the mapping
kernel, the gas's CFL number, its advection damping and its properties) has its default
here: :mod:`fibrejax.config.schema` reads it for the key and the engine
(:mod:`fibrejax.coupling`, :mod:`fibrejax.cfd`) for the argument, so a run, a test and a
benchmark that leave it out run the same scheme. The models themselves are registered
where they are defined (fibrejax/coupling/drag/__init__.py, fibrejax/coupling/kernels.py).
This module imports nothing, so ``import fibrejax.config`` stays free of JAX and the engine.
"""

DRAG_LAW = "di_felice"
"""``drag.law``: Di Felice (1994), the seed paper's eqs 2.17-2.20."""

MAPPING_KERNEL = "cic"
"""``gas.kernel``: trilinear cloud-in-cell."""

GAS_CFL = 0.3
"""``gas.cfl``: the CFL (and viscous) number of the gas step (fibrejax.cfd.gas_time_step)."""

ADVECTION_DAMPING = 1.0
"""``gas.advection_damping``: kappa of the freeboard's grid-scale advection dissipation
(fibrejax.cfd.projection.advection_term; docs/gas.md)."""

RHO_G = 1.204
"""``gas.rho_g`` (kg/m^3): air at 20 C and 1 atm (the seed paper's section 3)."""

MU_G = 1.81e-5
"""``gas.mu_g`` (Pa s): air at 20 C (not stated in the seed paper)."""

NORMAL_LAW = "hertz"
"""``dem.normal``, ``DEMModel.normal``: Hertz (1882) with the damping of eq 2.7, the seed
paper's normal contact law (registered in fibrejax/dem/normal/__init__.py)."""

TANGENTIAL_MODEL = "thornton-yin"
"""``dem.tangential``, ``DEMModel.tangential``: Mindlin-Deresiewicz with Thornton & Yin
(1991) history, the seed paper's tangential contact law (registered in
fibrejax/dem/tangential/__init__.py)."""
