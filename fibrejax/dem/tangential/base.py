"""What every tangential contact model shares: its history record and its update.

A model is a :class:`TangentialModel` subclass registered in
``fibrejax.dem.tangential.TANGENTIAL_MODELS``. It OWNS ITS CONSTANTS: ``Params`` is a
pytree dataclass deriving from :class:`fibrejax.lawparams.LawParams`, fields made by
:func:`fibrejax.lawparams.constant` (unit, doc, range), which the config validates,
documents and sweeps (``dem.tangential_constants``); the registered models use only the
shared materials (mu, G*: DEMParams) and have empty ones. It DECLARES THE HISTORY IT
CARRIES: ``History`` is a pytree dataclass of per-contact-slot arrays with
leading shape [...] (one record per neighbour slot or wall slot), built from
:func:`vector`, :func:`scalar` and :func:`code` fields, and it must have the
integer field ``mode``: 0 (:data:`MODE_NONE`) means "no contact" (an empty
record, all zeros), any other value a live contact. The DEM selects the slots to
evaluate by ``hist.mode != MODE_NONE`` and carries every leaf of the record
across neighbour-list rebuilds by partner id, whatever the model.

A record is stored with its vector fields as [..., 3] arrays; the kernels work on
it in structure-of-arrays form, vector fields as (x, y, z) tuples of [...] arrays
(:mod:`fibrejax.dem.vectors`): :func:`to_components` and :func:`from_components`
convert. The model's ``update`` takes and returns that form. It advances the
tangential spring by one step of a contact that is touching;
:func:`fibrejax.dem.contact.contact_force` adds the damping of eq 2.8, caps the
total at mu F_n and empties the record where the contact is open.

Conventions as in :mod:`fibrejax.dem.contact` (SI): ``n`` the unit normal from
sphere i toward its partner, the displacement increment of a step ``v_t dt``.
"""
from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from ...precision import real_dtype
from .. import vectors as vec

MODE_NONE = 0  # the ``mode`` of an empty record: no contact


# --------------------------------------------------------------------------
# history fields
# --------------------------------------------------------------------------
def vector(doc: str = ""):
    """A history field of 3-vectors, [..., 3], real."""
    return dataclasses.field(metadata={"trailing": (3,), "integer": False, "doc": doc})


def scalar(doc: str = ""):
    """A history field of scalars, [...], real."""
    return dataclasses.field(metadata={"trailing": (), "integer": False, "doc": doc})


def code(doc: str = ""):
    """A history field of integer codes, [...], int32 (the ``mode`` field)."""
    return dataclasses.field(metadata={"trailing": (), "integer": True, "doc": doc})


def empty_record(history_cls, shape, dtype=None):
    """An all-zero ("no contact") record of ``history_cls`` with leading shape ``shape``."""
    shape = (shape,) if isinstance(shape, int) else tuple(shape)
    dtype = real_dtype() if dtype is None else dtype
    leaves = {}
    for f in dataclasses.fields(history_cls):
        kind = jnp.int32 if f.metadata["integer"] else dtype
        leaves[f.name] = jnp.zeros(shape + tuple(f.metadata["trailing"]), kind)
    return history_cls(**leaves)


def _vector_fields(record):
    return {f.name for f in dataclasses.fields(record) if f.metadata["trailing"] == (3,)}


def to_components(record):
    """The record with its vector fields as (x, y, z) tuples (the kernels' form)."""
    return record.replace(**{k: vec.split(getattr(record, k)) for k in _vector_fields(record)})


def from_components(record):
    """The record with its vector fields back as [..., 3] arrays (the stored form)."""
    return record.replace(**{k: vec.join(getattr(record, k)) for k in _vector_fields(record)})


# --------------------------------------------------------------------------
# tangential-plane operations (3-vectors as component tuples)
# --------------------------------------------------------------------------
def carry_to_tangent_plane(v, n):
    """Turn a stored tangential vector into the current tangent plane.

    Removes the component along the current normal ``n`` and restores the
    original magnitude, so that a rigid rotation of the contact neither creates
    nor destroys tangential force (a first-order rotation of the vector with the
    contact normal). A vector that has become parallel to ``n`` is lost (zero).
    The spin of the pair about ``n`` is not applied (its effect on the force is
    of the order of the twist angle per step).
    """
    projected = vec.sub(v, vec.scale(vec.dot(v, n), n))
    return vec.scale(vec.safe_norm(v), vec.unit(projected))


def coulomb_cap(v, limit):
    """Coulomb's law: scale tangential vectors longer than ``limit`` (N) back to ``limit``.

    Returns (capped vector, sliding mask).
    """
    mag = vec.safe_norm(v)
    sliding = mag > limit
    s = jnp.where(sliding, limit / jnp.where(sliding, mag, 1.0), 1.0)
    return vec.scale(s, v), sliding


# --------------------------------------------------------------------------
# the model interface
# --------------------------------------------------------------------------
class TangentialModel:
    """A tangential contact model: the ``History`` it carries and its ``update``."""

    name: str = ""
    Params: type = None
    History: type = None

    @classmethod
    def default_params(cls):
        """The model's own constants at their defaults."""
        return cls.Params.create()

    @classmethod
    def empty(cls, shape, dtype=None):
        """An all-zero ("no contact") History with leading shape ``shape``."""
        return empty_record(cls.History, shape, dtype)

    @staticmethod
    def update(law, hist, n, ddelta, a, F_n):
        """One step of the tangential spring of a touching contact (component form).

        Args:
          law: the contact's :class:`fibrejax.dem.contact.ContactLaw`: the friction
            coefficient ``law.mu``, ``law.G_eff`` (G*, Pa), the model's own constants
            ``law.tangential_constants``.
          hist: the slot's History of the last step (empty for a new contact), vector
            fields as (x, y, z) tuples (:func:`to_components`).
          n: current unit normal from i toward the partner, (x, y, z) of [...].
          ddelta: tangential displacement increment v_t dt of i's contact point
            relative to the partner's, (x, y, z) of [...] (m).
          a: contact radius (m) and F_n: elastic normal force (N), from the normal law.

        Returns:
          (spring force on i (x, y, z) (N), within mu F_n; tangent stiffness K_t (N/m)
          of the step for eq 2.8, 0 while sliding; the new History, in component form,
          with a mode that is not MODE_NONE).
        """
        raise NotImplementedError


__all__ = ["MODE_NONE", "vector", "scalar", "code", "empty_record", "to_components",
           "from_components", "carry_to_tangent_plane", "coulomb_cap", "TangentialModel"]
