"""Traced physical parameters (pytrees) and the static model description.

Everything a user may sweep with ``vmap`` or differentiate with ``grad`` is a
leaf of :class:`DEMParams` (moduli, damping, friction, sizes, gravity). Shapes
and model choices that fix the compiled program live in :class:`DEMModel`.
All quantities are SI.
"""
from __future__ import annotations

import jax.numpy as jnp

from ._pytree import pytree_dataclass, static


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

    @staticmethod
    def create(radius, rho=500.0, E_c=4.4e9, nu_c=0.3, mu=0.485, mu_wall=None,
               beta_c=1.63e-2, E_b=4.4e9, zeta=0.3, beta_b=3.35e-2,
               gravity=(0.0, -9.81, 0.0)) -> "DEMParams":
        """Build parameters with the seed paper's materials as defaults."""
        f = lambda v: jnp.asarray(v, dtype=jnp.result_type(float))
        return DEMParams(
            radius=f(radius), rho=f(rho), E_c=f(E_c), nu_c=f(nu_c), mu=f(mu),
            mu_wall=f(mu if mu_wall is None else mu_wall), beta_c=f(beta_c),
            E_b=f(E_b), zeta=f(zeta), beta_b=f(beta_b), gravity=f(gravity))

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


@pytree_dataclass
class DEMModel:
    """Static choices that fix the compiled DEM program.

    Attributes:
      n_fibres: number of fibres N_f.
      n_per_fibre: spheres per fibre n (1 = plain spheres, no bonds).
      domain: the :class:`Domain`.
      tangential: name of the tangential contact model, registered in
        :data:`fibrejax.dem.tangential.TANGENTIAL_MODELS`: "thornton-yin"
        (Mindlin-Deresiewicz with Thornton & Yin 1991 loading history) or
        "mindlin-coulomb" (no-slip Mindlin stiffness, Coulomb cap).
      normal_clamp: False (default) applies eq 2.7 as written, whose net normal force
        turns slightly attractive late in a damped rebound, and which gives exactly
        the restitution of beta = -ln e / sqrt(pi^2 + ln^2 e); True clamps the net
        normal force at >= 0 (no attraction), which raises e (0.9506 instead of
        0.9501 at beta_c = 1.63e-2). Sphere-sphere and sphere-wall contacts alike.
      skin: neighbour-list skin (m); the list is rebuilt when a sphere has moved
        more than skin/2 since the last build.
      walls: whether sphere-wall contacts are computed (False for wall-free tests).
    """

    n_fibres: int = static()
    n_per_fibre: int = static()
    domain: Domain = static()
    tangential: str = static(default="thornton-yin")
    normal_clamp: bool = static(default=False)
    skin: float = static(default=0.0)
    walls: bool = static(default=True)

    @property
    def n_spheres(self) -> int:
        return self.n_fibres * self.n_per_fibre

    @property
    def has_bonds(self) -> bool:
        return self.n_per_fibre > 1


def equal_volume_sphere_diameter(d_eq: float, n_per_fibre: int) -> float:
    """Sphere diameter of an n-sphere fibre with the volume of a d_eq sphere.

    The paper's equal-volume rule (Table 1): d_s = d_eq / n^(1/3), so that
    n pi d_s^3 / 6 = pi d_eq^3 / 6; e.g. d_eq = 3.969 mm, n = 6 -> 2.184 mm.
    """
    return d_eq / n_per_fibre ** (1.0 / 3.0)

