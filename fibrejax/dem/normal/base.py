"""What every normal contact law shares: its constants and the elastic and viscous parts.

A law is a :class:`NormalLaw` subclass registered in
``fibrejax.dem.normal.NORMAL_LAWS``. It owns its constants: ``Params`` is a pytree
dataclass deriving from :class:`fibrejax.lawparams.LawParams` whose fields are made by
:func:`fibrejax.lawparams.constant` (unit, doc, range), so the config validates,
documents and sweeps them (``dem.normal_constants``) with no edit elsewhere; a law whose
constants are the shared materials of :class:`fibrejax.dem.params.DEMParams` (E_c, nu_c,
beta_c: Hertz) has an empty ``Params``.

The law gives, for a touching contact (``delta > 0``), the elastic normal force, its
stiffness dF/d delta, the contact radius the tangential models use, and the viscous
coefficient of the normal dashpot; :func:`fibrejax.dem.contact.contact_force` adds the
dashpot ``-c_n v_n``, the tangential force and the Coulomb cap. Its functions take the
:class:`fibrejax.dem.contact.ContactLaw` of the contact (its own constants
``law.normal_constants`` and the materials ``law.E_eff``, ``law.beta_c``, ...). SI units.

A law also states its time scales, for the DEM step (:mod:`fibrejax.dem.timestep`): the
critical step of a contact and the duration of a head-on impact.
"""
from __future__ import annotations


class NormalLaw:
    """A normal contact law: its ``Params`` and the elastic and viscous normal force."""

    name: str = ""
    Params: type = None

    @classmethod
    def default_params(cls):
        """The law's own constants at their defaults."""
        return cls.Params.create()

    @staticmethod
    def elastic(law, delta, R_eff):
        """Elastic normal force of a touching contact.

        Args:
          law: the contact's :class:`fibrejax.dem.contact.ContactLaw`.
          delta: overlap (m), [...], > 0 (the caller masks delta <= 0 with a safe value).
          R_eff: effective radius R* (m).

        Returns:
          (F_n (N), the normal stiffness K_n = dF_n/d delta (N/m), the contact radius a (m)
          that the tangential models use), each broadcast to ``delta``'s shape.
        """
        raise NotImplementedError

    @staticmethod
    def damping(law, m_eff, K_n):
        """Coefficient c_n (kg/s) of the normal dashpot ``-c_n v_n`` for the effective mass
        ``m_eff`` (kg) of the two fibres and the stiffness ``K_n`` (N/m) of :meth:`elastic`."""
        raise NotImplementedError

    @staticmethod
    def critical_time_step(constants, params) -> float:
        """The contact's limit dt_crit (s) of the DEM step (host, concrete numbers): its own
        ``constants`` (a ``Params``) and the scene's :class:`fibrejax.dem.params.DEMParams`."""
        raise NotImplementedError

    @staticmethod
    def contact_time(constants, params, speed: float) -> float:
        """Duration (s) of a head-on impact of two equal spheres at ``speed`` (m/s) (host)."""
        raise NotImplementedError


__all__ = ["NormalLaw"]
