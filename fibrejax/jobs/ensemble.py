"""The ensemble job: the members of a sweep, one config with one key varied, as one program.

``fibrejax sweep configs/paper/case10.toml --vary material.E_b=4.4e9,4.4e8,...,4.4e2`` is
the seed paper's section 5 (cases 10-16 differ only in E_b) in one run. Member k is the
config with ``ensemble.vary`` set to ``ensemble.values[k]`` (:func:`member_configs`: the
config a serial ``fibrejax run`` of that member would use); the members run the same job
as that run would (the deposition, then the velocity sweep or the frozen bed's gas sweep;
a dry config: the deposition alone), written once for both in
fibrejax/jobs/fluidization.py and deposition.py, as one batched program
(:class:`fibrejax.runner.Ensemble`: vmapped, the member axis sharded over the devices).

What the members share, so that they are one program:

- **Static shapes**: the key must be a leaf of the traced parameter pytrees (or the
  insertion seed: :func:`fibrejax.scene.sweepable.sweepable_keys`, derived from the
  pytrees); the neighbour table has one size for all, regrown for all when any member's
  overflows.
- **One deposition** when the varied key sets no leaf of the DEM's parameters (the gas,
  the drag constants, the velocities: :meth:`EnsembleJob.shared_deposition`): the bed is
  deposited once and every member starts its sweep from it.
- **The time step** at every stage: the smallest of the members' own, the stiffest
  member's (the deposition's fall and stiffening stages, the DEM step of the sweep and
  its sub-step count n_sub). The job says which member sets it and stores it
  (``dt_dem``, ``dt_dem_member``, ``/ensemble/dt_dem_own``). A member whose own step is
  larger runs exactly as a serial run with ``--set dem.dt=<that step>`` would.

A member that fails (non-finite state, runaway energy) is reported and masked: its last
good state is kept and written, its rows are NaN from the hold in which it failed, and the
others go on, computing exactly what they would without it (fibrejax/runner/ensemble.py).

Output (docs/ensembles.md): one results.h5 whose ``/members/NNNNN`` groups each hold
everything a run's file holds, the ensemble's attributes at the root and
``/ensemble`` (the varied values, which members failed, U_mf and the plateau per member).
"""
from __future__ import annotations

import dataclasses
import math
import os

import jax
import numpy as np

from ..config import Config, replace, replace_keys
from ..config.fields import meta_of
from ..config.schema import SECTIONS
from ..errors import ConfigError
from ..io.results import write_ensemble
from ..runner import Ensemble
from ..scene.build import build_scene, check_scene, fibre_model, params_from_config, time_step
from ..scene.names import CONSTANT_TABLES, check_names
from ..scene.sweepable import SEED, check_vary
from ..scene.gas import gas_dt_and_substeps, gas_params_from_config, grid_from_config
from ..scene.sizes import sphere_diameter
from .base import Briefing
from .deposition import Beds, DepositionJob
from .fluidization import FluidizationJob, FluidizationSetup


def member_value(key: str, value: float):
    """The config value of ``key`` in a member whose ensemble value is ``value``."""
    if key == "protocol.velocities":
        return [value]                      # one superficial velocity per member
    if key == SEED:
        if not float(value).is_integer():
            raise ConfigError("ensemble.values", f"scene.seed takes integers, got {value!r}")
        return int(value)
    return value


def member_configs(cfg: Config) -> list[Config]:
    """The config of each member: ``cfg`` with ``ensemble.vary`` set to its value, its
    [ensemble] section cleared and ``scene.job`` "auto" (what a serial run would use).

    Raises ConfigError naming the key: a key that is no leaf of the traced parameters
    (:func:`fibrejax.scene.sweepable.check_vary`: the one line lists those that are), a
    value outside the key's range (a law's constant: checked here, as where a scene is
    built).
    """
    key, values = cfg.ensemble.vary, cfg.ensemble.values
    if not key:
        raise ConfigError("ensemble.vary", "no key to vary: give --vary KEY=v1,v2,... or an "
                                           "[ensemble] section with vary and values")
    check_names(cfg)
    check_vary(cfg, key)
    if key == "protocol.velocities" and not cfg.gas.enabled:
        raise ConfigError(key, "a dry config (gas.enabled = false) has no velocities to vary")
    base = replace_keys(cfg, {"ensemble.vary": "", "ensemble.values": [], "scene.job": "auto"})
    members = [replace(base, key, member_value(key, v)) for v in values]
    if key.count(".") == 2:
        for member in members:
            check_names(member)        # a law constant's range (the config checks form only)
    return members


def key_unit(cfg: Config, key: str) -> str:
    """The unit of an ensemble key (its setting's, or the law constant's)."""
    table, _, constant = key.rpartition(".")
    if table in CONSTANT_TABLES:
        law_key, constants_of = CONSTANT_TABLES[table]
        section, name = law_key.split(".")
        return constants_of(getattr(getattr(cfg, section), name))[constant]["unit"] or "1"
    section, name = key.split(".", 1)
    field = next(f for f in dataclasses.fields(SECTIONS[section]) if f.name == name)
    return meta_of(field).unit or "1"


def member_scenes(cfgs: list[Config], key: str) -> list:
    """One built scene per member, each with the members' common DEM step (the smallest
    of their own); the fibres are inserted once unless the seed is what varies.

    Returns (scenes, own steps).
    """
    for c in cfgs:
        check_scene(c)
    models = sorted({fibre_model(c) for c in cfgs})
    if len(models) > 1:
        raise ConfigError("fidelity.rigid_above", f"splits the members between "
                          f"{' and '.join(models)} fibres (by their simulated E_b); "
                          "the members share one program: set it outside the varied range, or 0")
    if key == SEED:
        scenes = [build_scene(c) for c in cfgs]
    else:
        base = build_scene(cfgs[0])
        scenes = [dataclasses.replace(base, cfg=c, params=params_from_config(c),
                                      dt=time_step(c, params_from_config(c))) for c in cfgs]
    own = [sc.dt for sc in scenes]
    dt = min(own)
    return [dataclasses.replace(sc, dt=dt) for sc in scenes], own


class EnsembleJob(FluidizationJob, DepositionJob):
    """The members of ``[ensemble]`` (``vary``, ``values``) as one batched program: each
    runs what ``fibrejax run`` of its config would (fluidization, or a dry deposition)."""

    name = "ensemble"
    command = "sweep"

    @classmethod
    def check(cls, cfg: Config) -> Briefing:
        """The members' configs (:func:`member_configs` refuses a key or value they cannot
        take), the memory of all of them and every member's scene (its warnings, once
        each); the sweep's cost line and its warnings
        (:func:`fibrejax.studies.models.sweep_notes`)."""
        from ..scene.budget import check_memory
        check_names(cfg)
        configs = member_configs(cfg)
        check_memory(cfg, len(configs))
        briefing = Briefing()
        for member in configs:
            briefing.warnings += [w for w in check_scene(member) or []
                                  if w not in briefing.warnings]
        if len(configs) > 1:
            from ..studies.models import sweep_notes
            key = cfg.ensemble.vary
            line, notes = sweep_notes(configs, key, [f"{key}={v:g}" for v in cfg.ensemble.values])
            briefing.lines.append(line)
            briefing.warnings.extend(notes)
        return briefing

    @staticmethod
    def summarize(res: dict) -> str:
        from ..plots import format_ensemble_table
        return format_ensemble_table(res)

    @staticmethod
    def plot(res: dict, out_dir: str) -> list[str]:
        from ..plots import plot_ensemble
        os.makedirs(out_dir, exist_ok=True)
        return plot_ensemble(res, out_dir)

    def __init__(self, cfg: Config, ctx):
        super().__init__(cfg, ctx)
        self.cfgs = member_configs(cfg)
        e = cfg.ensemble
        self.key, self.values = e.vary, list(e.values)
        self.labels = tuple(f"member {m} ({self.key} = {v:g}): " for m, v in enumerate(self.values))
        devices = jax.devices()[:e.devices] if e.devices else None
        self.runner = Ensemble(len(self.cfgs), devices)
        self.runner.on_failure = self._failed
        self._scenes = None

    def _failed(self, m: int, message: str) -> None:
        self.ctx.say(f"{self.labels[m]}failed and is masked (the other members go on): "
                     f"{message}")

    def scenes(self) -> list:
        if self._scenes is None:
            self._scenes, self.own_dt = member_scenes(self.cfgs, self.key)
        return self._scenes

    def beds(self) -> Beds:
        return Beds(scenes=self.scenes(), members=self.runner, labels=self.labels)

    def shared_deposition(self) -> bool:
        """A key that sets no leaf of the DEM's parameters (nor the seed: the gas, the drag
        law's constants, the velocities) does not touch the dry deposition: then the
        members' beds are one bed, deposited once (the fibres are inserted once too)."""
        return check_vary(self.cfg, self.key) <= {"gas", "drag"}

    def own_clocks(self) -> list[tuple[float, int]]:
        """Each member's own (dt_gas, n_sub) at the common DEM step (the one rule,
        fibrejax.scene.gas.gas_dt_and_substeps)."""
        dt, d = self.scenes()[0].dt, sphere_diameter(self.cfgs[0])
        return [gas_dt_and_substeps(c, grid_from_config(c, d), gas_params_from_config(c), dt)
                for c in self.cfgs]

    def clocks(self) -> tuple[float, int]:
        """The members' common (dt_gas, n_sub): the member's with the smallest gas step."""
        return min(self.own_clocks())

    def members(self):
        scenes = self.scenes()
        clocks = self.clocks()
        setups = [FluidizationSetup(c, sc, clocks) for c, sc in zip(self.cfgs, scenes)]
        return setups, self.runner, self.labels

    def clocks_line(self) -> str:
        """What the members share, in words (printed at the start, stored in results.h5)."""
        scenes = self.scenes()
        k = int(np.argmin(self.own_dt))
        line = (f"ensemble of {len(self.cfgs)} members varying {self.key} on "
                f"{len(self.runner.devices)} device(s): one DEM step for all, the stiffest "
                f"member's, dt_dem = {scenes[0].dt:.4g} s (member {k}, {self.key} = "
                f"{self.values[k]:g}; the members' own: "
                + ", ".join(f"{t:.3g}" for t in self.own_dt) + " s)")
        if self.cfg.gas.enabled:
            own = [t for t, _ in self.own_clocks()]
            dt_gas, n = self.clocks()
            line += (f"; dt_gas = {dt_gas:.4g} s of {n} DEM steps (member "
                     f"{int(np.argmin(own))}); the deposition's stages likewise take the "
                     "smallest of the members' steps")
        return line

    def run(self) -> dict:
        self.ctx.say(self.clocks_line())
        return FluidizationJob.run(self) if self.cfg.gas.enabled else DepositionJob.run(self)

    def write_results(self, recorders: list) -> None:
        n = len(recorders)
        attr = lambda name: np.array([float(r.attrs.get(name, math.nan)) for r in recorders])
        failed = np.array([m in self.runner.failed for m in range(n)], np.int64)
        scenes = self.scenes()
        info = dict(
            data=dict(values=np.asarray(self.values, float), failed=failed,
                      dt_dem_own=np.asarray(self.own_dt, float), U_mf=attr("U_mf"),
                      dP_plateau=attr("dP_plateau"), H_mf=attr("H_mf")),
            units=dict(values=key_unit(self.cfg, self.key)),
            attrs=dict(vary=self.key, failures="\n".join(
                f"{self.labels[m]}{msg}" for m, msg in sorted(self.runner.failed.items()))))
        from ..config import to_toml
        root = dict(job=self.name, config=to_toml(self.cfg), ensemble_vary=self.key, n_members=n,
                    dt_dem=scenes[0].dt, dt_dem_member=int(np.argmin(self.own_dt)),
                    devices=len(self.runner.devices), lanes=self.runner.lanes,
                    clocks=self.clocks_line())
        if self.cfg.gas.enabled:
            root.update(dt_gas=recorders[0].attrs["dt_gas"], n_sub=recorders[0].attrs["n_sub"])
        write_ensemble(self.ctx.folder.results, recorders, root, info)

    def summary(self, members: list[dict]) -> dict:
        return dict(vary=self.key, values=self.values, members=members,
                    failed=dict(self.runner.failed), dt_dem=self.scenes()[0].dt,
                    dt_dem_member=int(np.argmin(self.own_dt)))


__all__ = ["EnsembleJob", "member_configs", "member_scenes", "member_value", "key_unit"]
