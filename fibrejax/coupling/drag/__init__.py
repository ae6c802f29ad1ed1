"""Gas-sphere drag laws as per-sphere coefficients (eqs 2.17-2.20), by name.

``DRAG_LAWS.get(name)`` gives a :class:`DragLaw` (``.coefficient``,
``.Params``, ``.default_params()``); the registered names are

* ``"di_felice"``: Di Felice (1994), the seed paper's eqs 2.17-2.20 (di_felice.py);
* ``"gidaspow"`` and its second name ``"ergun_wen_yu"``: Ergun (1952) for
  eps < 0.8 and Wen & Yu (1966) above, Gidaspow's (1994) combination (gidaspow.py).

A new law is one file with a DragLaw subclass and one ``DRAG_LAWS.register``.
All quantities are SI; a law's constants are traced leaves of its Params
pytree, so they can be swept with ``vmap`` or differentiated with ``grad``.
"""
from ...registry import Registry
from .base import (DragLaw, LawParams, constant, constants, drag_force,  # noqa: F401
                   particle_reynolds, slip_speed, uniform_bed_pressure_gradient)
from .di_felice import (RE_FLOOR, DiFelice, DiFeliceParams, di_felice_chi,  # noqa: F401
                        di_felice_coefficient, terminal_velocity)
from .gidaspow import Gidaspow, GidaspowParams, gidaspow_coefficient  # noqa: F401

DRAG_LAWS: Registry = Registry("drag law")
DRAG_LAWS.register("di_felice", DiFelice)
DRAG_LAWS.register("gidaspow", Gidaspow)
DRAG_LAWS.register("ergun_wen_yu", Gidaspow)

__all__ = [
    "DRAG_LAWS", "DragLaw", "LawParams", "constant", "constants", "drag_force",
    "particle_reynolds", "slip_speed", "uniform_bed_pressure_gradient", "RE_FLOOR", "DiFelice",
    "DiFeliceParams", "di_felice_chi", "di_felice_coefficient", "terminal_velocity", "Gidaspow",
    "GidaspowParams", "gidaspow_coefficient",
]
