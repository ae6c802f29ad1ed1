"""Traced physical parameters (pytrees) and the static model description.

Everything a user may sweep with ``vmap`` or differentiate with ``grad`` is a
leaf of :class:`DEMParams` (moduli, damping, friction, sizes, gravity). Shapes
and model choices that fix the compiled program live in :class:`DEMModel`.
All quantities are SI.
"""
from __future__ import annotations

from typing import Any

import jax.numpy as jnp

from .. import defaults
from .._pytree import pytree_dataclass, static


@pytree_dataclass
class DEMParams:
    """Material and contact parameters of one scene (all traced, SI units).

    Attributes:
      radius: sphere radius r_s (m); bond radius r_b = r_s, bond length l_b = 2 r_s.
      rho: fibre material density rho_f (kg/m^3).
      E_c: Young's modulus for sphere contacts (Pa).
      nu_c: Poisson's ratio for contacts.
      mu: sliding friction coefficient sphere-sphere.
      mu_wall: sliding friction coefficient sphere-wall.
      beta_c: contact damping coefficient (eqs 2.7-2.8).
      E_b: bond Young's modulus (Pa), eqs 2.1, 2.4.
      zeta: bond Poisson's ratio zeta (eq 2.2), G_b = E_b / (2 (1 + zeta)).
      beta_b: bond damping coefficient (eqs 2.9-2.12).
      gravity: gravitational acceleration vector (m/s^2), shape (3,).
      normal_constants: the normal contact law's own constants, its ``Params`` pytree
        (e.g. :class:`fibrejax.dem.normal.LinearParams`); None (default) = the law's
        defaults. Hertz (the default law) has none: its constants are E_c, nu_c, beta_c.
      tangential_constants: the same for the tangential contact model.
    """

    radius: jnp.ndarray
    rho: jnp.ndarray
    E_c: jnp.ndarray
    nu_c: jnp.ndarray
    mu: jnp.ndarray
    mu_wall: jnp.ndarray
    beta_c: jnp.ndarray
    E_b: jnp.ndarray
    zeta: jnp.ndarray
    beta_b: jnp.ndarray
    gravity: jnp.ndarray
    normal_constants: Any = None
    tangential_constants: Any = None

    @staticmethod
    def create(radius, rho=500.0, E_c=4.4e9, nu_c=0.3, mu=0.485, mu_wall=None,
               beta_c=1.63e-2, E_b=4.4e9, zeta=0.3, beta_b=3.35e-2,
               gravity=(0.0, -9.81, 0.0), normal_constants=None,
               tangential_constants=None) -> "DEMParams":
        """Build parameters with the seed paper's materials as defaults."""
        f = lambda v: jnp.asarray(v, dtype=jnp.result_type(float))
        return DEMParams(
            radius=f(radius), rho=f(rho), E_c=f(E_c), nu_c=f(nu_c), mu=f(mu),
            mu_wall=f(mu if mu_wall is None else mu_wall), beta_c=f(beta_c),
            E_b=f(E_b), zeta=f(zeta), beta_b=f(beta_b), gravity=f(gravity),
            normal_constants=normal_constants, tangential_constants=tangential_constants)

    # --- derived quantities (cheap, recomputed where used) -------------------
    @property
    def sphere_volume(self):
        """V_s = 4/3 pi r_s^3 (m^3)."""
        return 4.0 / 3.0 * jnp.pi * self.radius ** 3

    @property
    def sphere_mass(self):
        """m_s = rho_f V_s (kg)."""
        return self.rho * self.sphere_volume

    @property
    def sphere_inertia(self):
        """J_s = 2/5 m_s r_s^2 (kg m^2), below eq 2.6."""
        return 0.4 * self.sphere_mass * self.radius ** 2

    @property
    def bond_length(self):
        """l_b = sphere spacing = 2 r_s (m) for touching spheres."""
        return 2.0 * self.radius

    @property
    def G_c(self):
        """Contact shear modulus G = E / (2 (1 + nu)) (Pa)."""
        return self.E_c / (2.0 * (1.0 + self.nu_c))

    @property
    def G_b(self):
        """Bond shear modulus G_b = E_b / (2 (1 + zeta)) (Pa)."""
        return self.E_b / (2.0 * (1.0 + self.zeta))


@pytree_dataclass
class Domain:
    """The box (static): periodic in x and z, bounded by walls in y.

    Attributes:
      lengths: (Lx, Ly, Lz) in m; the bottom wall is y = 0, the top y = Ly.
      top_wall: whether spheres are stopped by a wall at y = Ly (gas still leaves
        through the outlet there).
    """

    lengths: tuple = static()
    top_wall: bool = static(default=True)


FIBRE_MODELS = ("bonded", "rigid")


@pytree_dataclass
class DEMModel:
    """Static choices that fix the compiled DEM program.

    Attributes:
      n_fibres: number of fibres N_f.
      n_per_fibre: spheres per fibre n (1 = plain spheres, no bonds).
      domain: the :class:`Domain`.
      normal: the normal contact law, a name registered in
        :data:`fibrejax.dem.normal.NORMAL_LAWS` or the law's class; default
        :data:`fibrejax.defaults.NORMAL_LAW` (Hertz with eq 2.7, the paper's law).
      tangential: the tangential contact model, a name registered in
        :data:`fibrejax.dem.tangential.TANGENTIAL_MODELS` or the model's class; default
        :data:`fibrejax.defaults.TANGENTIAL_MODEL` (Mindlin-Deresiewicz with Thornton &
        Yin 1991 loading history). :func:`fibrejax.dem.system.make_system` replaces both
        names by their classes: the registries are read once, when the system is built,
        and the traced step holds the classes (static).
      normal_clamp: False (default) applies eq 2.7 as written, whose net normal force
        turns slightly attractive late in a damped rebound, and which gives exactly
        the restitution of beta = -ln e / sqrt(pi^2 + ln^2 e); True clamps the net
        normal force at >= 0 (no attraction), which raises e (0.9506 instead of
        0.9501 at beta_c = 1.63e-2). Sphere-sphere and sphere-wall contacts alike.
      skin: neighbour-list skin (m); the list is rebuilt when a sphere has moved
        more than skin/2 since the last build.
      walls: whether sphere-wall contacts are computed (False for wall-free tests).
      fibre_model: "bonded" (default: spheres joined by the bonds of eqs 2.1-2.4, the
        fibre bends) or "rigid" (each fibre one rigid body, :mod:`fibrejax.dem.rigid`:
        no bonds, no eq 3.1 step limit, no contacts within a fibre).
    """

    n_fibres: int = static()
    n_per_fibre: int = static()
    domain: Domain = static()
    normal: Any = static(default=defaults.NORMAL_LAW)
    tangential: Any = static(default=defaults.TANGENTIAL_MODEL)
    normal_clamp: bool = static(default=False)
    skin: float = static(default=0.0)
    walls: bool = static(default=True)
    fibre_model: str = static(default="bonded")

    def __post_init__(self):
        if self.fibre_model not in FIBRE_MODELS:
            raise ValueError(f"fibre_model must be one of {FIBRE_MODELS}, got "
                             f"{self.fibre_model!r}")

    @property
    def n_spheres(self) -> int:
        return self.n_fibres * self.n_per_fibre

    @property
    def has_bonds(self) -> bool:
        return self.n_per_fibre > 1 and self.fibre_model == "bonded"

    @property
    def rigid(self) -> bool:
        """Fibres of more than one sphere moved as rigid bodies."""
        return self.n_per_fibre > 1 and self.fibre_model == "rigid"


def equal_volume_sphere_diameter(d_eq: float, n_per_fibre: int) -> float:
    """Sphere diameter of an n-sphere fibre with the volume of a d_eq sphere.

    The paper's equal-volume rule (Table 1): d_s = d_eq / n^(1/3), so that
    n pi d_s^3 / 6 = pi d_eq^3 / 6; e.g. d_eq = 3.969 mm, n = 6 -> 2.184 mm.
    """
    return d_eq / n_per_fibre ** (1.0 / 3.0)

