"""Normal contact laws, by name (``DEMModel.normal``, ``dem.normal``).

``NORMAL_LAWS.get(name)`` gives a :class:`NormalLaw`: its ``Params`` (the constants it
owns, ``dem.normal_constants``), ``elastic`` and ``damping``. Registered laws:

* ``"hertz"`` (the default, :data:`fibrejax.defaults.NORMAL_LAW`): Hertz (1882) with the
  damping of eq 2.7, the seed paper's law (hertz.py); its constants are the materials
  E_c, nu_c, beta_c;
* ``"linear"``: a linear spring-dashpot with its own stiffness ``k_n`` and restitution
  ``e`` (linear.py).

A new law is one file with a NormalLaw subclass (its ``name``, ``Params``, ``elastic``,
``damping`` and time scales) and one registration (here, or ``NORMAL_LAWS.register`` in a
plugin, fibrejax.plugins), and it is then a value of ``dem.normal`` with its constants in
``dem.normal_constants``.
"""
from ... import defaults
from ...registry import Registry
from .base import NormalLaw  # noqa: F401
from .hertz import Hertz, HertzParams, damping_coefficient, hertz_normal  # noqa: F401
from .linear import Linear, LinearParams, linear_damping_coefficient  # noqa: F401

NORMAL_LAWS: Registry = Registry("normal contact law")
NORMAL_LAWS.register(Hertz.name, Hertz)
NORMAL_LAWS.register(Linear.name, Linear)


def normal_law(law=None) -> type:
    """The NormalLaw ``law``: a registered name, a law class (returned as it is) or
    None / "" (the default, :data:`fibrejax.defaults.NORMAL_LAW`)."""
    if isinstance(law, type):
        return law
    return NORMAL_LAWS.get(law or defaults.NORMAL_LAW)


def law_of(constants) -> type:
    """The registered NormalLaw whose ``Params`` ``constants`` is (None: the default law)."""
    if constants is None:
        return normal_law()
    for name in NORMAL_LAWS:
        if type(constants) is NORMAL_LAWS.get(name).Params:
            return NORMAL_LAWS.get(name)
    raise TypeError(f"{type(constants).__name__} are not the constants of a registered normal "
                    f"law ({', '.join(NORMAL_LAWS)})")


__all__ = ["NORMAL_LAWS", "normal_law", "law_of", "NormalLaw", "Hertz", "HertzParams",
           "hertz_normal", "damping_coefficient", "Linear", "LinearParams",
           "linear_damping_coefficient"]
