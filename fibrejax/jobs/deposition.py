"""Deposition: fibres fall under gravity onto the bottom wall and come to rest (the one path).

Every job that needs a packed bed (the dry deposition job, the fluidization
sweep, the calibration) gets it from :func:`deposit_bed`:

1. **Fall** at the deposition moduli (``deposition.modulus``: the material's, or a
   softer one for an affordable step, see 2), in chunks of ``dem.chunk_steps``,
   until the bed is settled (:class:`SettleRule`) or ``deposition.time`` is spent.
2. **Stiffen** (only when the fall used a softer modulus): the contact and bond
   moduli are raised to the material's by factors of sqrt(10); at each stage the
   velocities are zeroed and ``deposition.quench_steps`` steps run at that stage's
   own stable step, ``deposition.quench_cycles`` times (twice as often at the
   target), so the elastic energy freed as overlaps shrink is dissipated instead of
   throwing the bed apart. A bed deposited at 4.4e6 Pa and stiffened this way
   differs from one deposited at the target modulus by less than the
   seed-to-seed spread (docs/configs.md, [deposition]; benchmarks/deposition_stiffening.py).

Settled means settled: not before the free-fall time of the highest sphere to
the floor (fibres start at rest, so early in the fall the rms speed g t is
small), the rms sphere speed below ``deposition.settle_velocity``, and the bed
height (eq 4.1) changing by less than ``deposition.height_tolerance`` sphere
diameters between two checks.

The phase is resumable: :class:`DepositionProgress` is what a checkpoint stores.
"""
from __future__ import annotations

import dataclasses
import math
import os
import time
from typing import Callable

import jax.numpy as jnp
import numpy as np

from .. import analysis
from ..config import to_toml
from ..dem import system as dem
from ..io.results import ResultsRecorder
from ..runner import DEMProgram, Interrupted, SaveAt, Single, observers
from ..scene.build import build_scene, time_step
from ..scene.stiffening import stiffening_moduli
from .base import Job, member_failures, restore_failures

RECORDS_PER_CHUNK = 10             # energy/height records per chunk of the fall


@dataclasses.dataclass(frozen=True)
class SettleRule:
    """When a depositing bed counts as settled.

    Attributes:
      min_time: simulated time before which no bed is settled (s).
      rms_speed: the rms sphere speed must be below this (m/s).
      height_change: eq 4.1's bed height may change by at most this much between
        two checks (m).
    """

    min_time: float
    rms_speed: float
    height_change: float

    def settled(self, t: float, rms: float, height: float, previous_height: float) -> bool:
        return (t >= self.min_time and rms < self.rms_speed
                and abs(height - previous_height) <= self.height_change)


def free_fall_time(x, radius: float, g: float) -> float:
    """Time (s) for a sphere at rest at the top of ``x`` to fall onto the floor y = r:
    t = sqrt(2 (y_max - r) / g); 0 without gravity."""
    drop = max(float(np.max(np.asarray(x)[..., 1])) - radius, 0.0)
    return math.sqrt(2.0 * drop / g) if g > 0 else 0.0


def softened(params, modulus: float):
    """``params`` with E_c and E_b capped at ``modulus`` (Pa); 0 or inf = unchanged."""
    if not modulus or not math.isfinite(modulus):
        return params
    cap = lambda E: jnp.minimum(E, jnp.asarray(modulus, E.dtype))
    return params.replace(E_c=cap(params.E_c), E_b=cap(params.E_b))


@dataclasses.dataclass
class DepositionProgress:
    """Where a deposition stands (what a checkpoint stores besides the state).

    ``stage`` is -1 during the fall, then the index of the next stiffening stage;
    ``series`` holds the fall's records (time, energies, bed height, rms speed).
    """

    state: dem.DEMState
    stage: int = -1
    settled: bool = False
    last_height: float = math.nan
    steps: int = 0
    wall_seconds: float = 0.0
    series: dict = dataclasses.field(default_factory=dict)

    def meta(self) -> dict:
        return dict(stage=self.stage, settled=self.settled, last_height=self.last_height,
                    steps=self.steps, wall_seconds=self.wall_seconds,
                    series={k: np.asarray(v) for k, v in self.series.items()})

    @staticmethod
    def from_meta(state, meta: dict) -> "DepositionProgress":
        return DepositionProgress(state=state, stage=int(meta["stage"]),
                                  settled=bool(meta["settled"]),
                                  last_height=float(meta["last_height"]), steps=int(meta["steps"]),
                                  wall_seconds=float(meta["wall_seconds"]),
                                  series={k: np.asarray(v) for k, v in meta["series"].items()})


@dataclasses.dataclass
class DepositedBed:
    """A packed bed and how it was made (SI units)."""

    state: dem.DEMState
    bed_height: float      # m, eq 4.1
    porosity: float        # 1, with eq 4.1's height
    settled: bool
    time: float            # s of simulated fall
    steps: int
    wall_seconds: float
    series: dict           # name -> array over the fall's records
    rms_speed: float       # m/s at the end

    def summary(self) -> dict:
        """Scalars of the bed for results.h5's /deposition attributes."""
        return dict(bed_height=self.bed_height, porosity=self.porosity, settled=int(self.settled),
                    simulated_time=self.time, steps=self.steps, rms_speed=self.rms_speed,
                    wall_seconds=self.wall_seconds)


def _rms(state) -> float:
    v = np.asarray(state.spheres.v)
    return float(np.sqrt(np.mean(np.sum(v * v, axis=-1))))


def _height(state) -> float:
    return float(analysis.bed_height(np.asarray(state.spheres.x)))


def settle_rule(scene, dep) -> SettleRule:
    """The :class:`SettleRule` of a scene's [deposition] settings."""
    d = 2.0 * float(scene.params.radius)
    g = float(-np.asarray(scene.params.gravity)[1])
    t_min = dep.min_time if dep.min_time > 0 else free_fall_time(
        scene.state.spheres.x, 0.5 * d, g)
    return SettleRule(min_time=t_min, rms_speed=dep.settle_velocity,
                      height_change=dep.height_tolerance * d)


@dataclasses.dataclass(frozen=True)
class Beds:
    """What a deposition deposits: the scenes of its members and what runs them.

    A plain run has one scene and :class:`fibrejax.runner.Single`; an ensemble
    (fibrejax/jobs/ensemble.py) one scene per member (equal static systems,
    different traced values) and a :class:`fibrejax.runner.Ensemble`, which runs them as
    one batched program. ``labels`` prefix a member's messages (default: none for one
    scene, "member k: " for several).
    """

    scenes: list
    members: object
    labels: tuple = ()

    def label(self, m: int) -> str:
        if m < len(self.labels):
            return self.labels[m]
        return f"member {m}: " if self.size > 1 else ""

    @staticmethod
    def one(scene) -> "Beds":
        return Beds(scenes=[scene], members=Single())

    @property
    def size(self) -> int:
        return len(self.scenes)


def _fall(progress: list, beds: Beds, dep, chunk_steps: int, meter, interrupt,
          on_chunk: Callable) -> None:
    members = beds.members
    params = [softened(sc.params, dep.modulus) for sc in beds.scenes]
    # one step for all members: the smallest (the stiffest member's)
    dt = min(time_step(sc.cfg, p) for sc, p in zip(beds.scenes, params))
    rules = [settle_rule(sc, dep) for sc in beds.scenes]
    # a chunk is never longer than the fall itself (the fall runs whole chunks)
    chunk_steps = max(1, min(chunk_steps, int(math.ceil(dep.time / dt))))
    every = max(1, chunk_steps // RECORDS_PER_CHUNK)
    save = SaveAt.of(every, time=observers.time, energies=observers.energies,
                     bed_height=observers.bed_height, rms_speed=observers.rms_speed)
    programs = [DEMProgram.create(sc.system, p, dt) for sc, p in zip(beds.scenes, params)]
    # whole chunks (one compilation): the fall may run up to one chunk past deposition.time
    total = int(math.ceil(dep.time / dt / chunk_steps)) * chunk_steps
    t0 = time.perf_counter() - progress[0].wall_seconds
    series = [{k: [v] for k, v in p.series.items()} for p in progress]
    members.set_live([not p.settled for p in progress])
    running = members.live_members()
    if not running:
        return
    done0 = progress[running[0]].steps     # the members still falling have run alike

    with meter.phase("deposition", total=dep.time, unit="s") as bar:
        def record(report):
            wall = time.perf_counter() - t0
            for m in members.live_members():
                rec = members.records(report.records, m)
                e = rec["energies"]
                new = dict(time=rec["time"], bed_height=rec["bed_height"],
                           rms_speed=rec["rms_speed"],
                           kinetic_energy=e["kinetic_translational"] + e["kinetic_rotational"],
                           potential_energy=e["potential"], bond_elastic_energy=e["bond_elastic"])
                for k, v in new.items():
                    series[m].setdefault(k, []).append(np.asarray(v))
                p = progress[m]
                p.state = members.member(report.state, m)
                p.steps = done0 + report.steps_done
                p.series = {k: np.concatenate(v) for k, v in series[m].items()}
            for p in progress:
                p.wall_seconds = wall
            live = [progress[m].state for m in members.live_members()]
            if live:
                bar.update(float(live[0].time), rms=max(_rms(s) for s in live))

        def stop(report):
            for m in members.live_members():
                p = progress[m]
                H = _height(p.state)
                p.settled = rules[m].settled(float(p.state.time), _rms(p.state), H,
                                             p.last_height)
                p.last_height = H
                if p.settled:
                    members.pause(m)         # frozen: it waits for the others
            on_chunk(progress)
            return not members.live.any()

        state = members.stack([p.state for p in progress])
        members.advance(programs, state, max(total - done0, 0), chunk=chunk_steps, save=save,
                        hooks=(record,), stop=stop, interrupt=interrupt, keep_records=False)
    for m, p in enumerate(progress):
        if not p.settled and m not in members.failed:
            meter.message(f"{beds.label(m)}deposition: not settled after {dep.time:g} s (rms "
                          f"speed {_rms(p.state):.3g} m/s, settle_velocity "
                          f"{dep.settle_velocity:g} m/s): raise deposition.time")


def _stiffen(progress: list, beds: Beds, dep, meter, interrupt, on_chunk) -> None:
    members = beds.members
    schedules = []
    for sc in beds.scenes:
        target = float(sc.params.E_c if not sc.model.has_bonds
                       else max(sc.params.E_c, sc.params.E_b))
        schedules.append(stiffening_moduli(min(dep.modulus, target), target)
                         if dep.modulus else [])
    for k in range(max(progress[0].stage, 0), max(len(s) for s in schedules)):
        # members whose schedule is done wait (frozen); the others take stage k together
        staged = [k < len(s) and m not in members.failed for m, s in enumerate(schedules)]
        params = [softened(sc.params, s[min(k, len(s) - 1)]) if s else sc.params
                  for sc, s in zip(beds.scenes, schedules)]
        if not any(staged):
            continue
        dt = min(time_step(sc.cfg, p) for sc, p, on in zip(beds.scenes, params, staged) if on)
        programs = [DEMProgram.create(sc.system, p, dt) for sc, p in zip(beds.scenes, params)]
        cycles = [dep.quench_cycles * (2 if k == len(s) - 1 else 1) if on else 0
                  for s, on in zip(schedules, staged)]
        for c in range(max(cycles)):
            members.set_live([n > c for n in cycles])
            state = members.stack([p.state for p in progress])
            state = dem.at_rest(state)
            state = members.advance(programs, state, dep.quench_steps, chunk=dep.quench_steps,
                                    interrupt=None).state
            for m in members.live_members():
                progress[m].state = members.member(state, m)
                progress[m].steps += dep.quench_steps
        for m, p in enumerate(progress):
            p.stage = k + 1
            if staged[m]:
                meter.message(f"{beds.label(m)}deposition: stiffened to {schedules[m][k]:.3g} "
                              f"Pa (dt {dt:.3g} s), rms speed {_rms(p.state):.3g} m/s")
        on_chunk(progress)
        if interrupt is not None:
            interrupt.raise_if_set()


def deposit_beds(beds: Beds, dep, chunk_steps: int, *, meter, interrupt=None,
                 progress: list | None = None,
                 on_chunk: Callable[[list], None] = lambda p: None) -> list:
    """Deposit every member's bed of ``beds`` (fall, then stiffening if softened).

    The members run together (one program, ``beds.members``) at one DEM step, the
    smallest of the members' own (the stiffest member's) at each stage; a member whose
    bed has settled waits, frozen, until the others have. Returns one
    :class:`DepositedBed` per member; ``progress`` and ``on_chunk`` take one
    :class:`DepositionProgress` per member (see :func:`deposit_bed`).
    """
    if progress is None:
        progress = [DepositionProgress(state=sc.state) for sc in beds.scenes]
    if progress[0].stage < 0:
        _fall(progress, beds, dep, chunk_steps, meter, interrupt, on_chunk)
        for p in progress:
            p.stage = 0
        on_chunk(progress)
    _stiffen(progress, beds, dep, meter, interrupt, on_chunk)
    out = []
    for sc, p in zip(beds.scenes, progress):
        st = p.state
        x = np.asarray(st.spheres.x)
        Lx, _, Lz = sc.model.domain.lengths
        H = _height(st)
        eps = float(analysis.bed_porosity(x, float(sc.params.radius), Lx * Lz, H))
        out.append(DepositedBed(state=st, bed_height=H, porosity=eps, settled=p.settled,
                                time=float(p.series["time"][-1]) if p.series else 0.0,
                                steps=p.steps, wall_seconds=p.wall_seconds,
                                series=dict(p.series), rms_speed=_rms(st)))
    return out


def deposit_bed(scene, dep, chunk_steps: int, *, meter, interrupt=None,
                progress: DepositionProgress | None = None,
                on_chunk: Callable[[DepositionProgress], None] = lambda p: None) -> DepositedBed:
    """Deposit ``scene``'s fibres (fall, then stiffening if softened): the packed bed.

    Args:
      scene: a built scene (fibrejax.scene.build.Scene).
      dep: its [deposition] settings.
      chunk_steps: DEM steps per compiled chunk of the fall (dem.chunk_steps).
      meter: a progress meter (fibrejax.progress).
      interrupt: an InterruptFlag; Interrupted is raised at a chunk boundary after
        ``on_chunk`` has seen the consistent progress (the job checkpoints it).
      progress: where a resumed deposition stands (None: from the scene's state).
      on_chunk: called with the :class:`DepositionProgress` after every chunk/stage.
    """
    return deposit_beds(Beds.one(scene), dep, chunk_steps, meter=meter, interrupt=interrupt,
                        progress=None if progress is None else [progress],
                        on_chunk=lambda ps: on_chunk(ps[0]))[0]


# --------------------------------------------------------------------------------------------
# the deposition as a phase of a job (snapshots, checkpoints) and as a job of its own
# --------------------------------------------------------------------------------------------
def static_attrs(cfg, scene) -> dict:
    """Root attributes of every results.h5 (box, gravity, sizes, materials, steps)."""
    from ..scene.sizes import sphere_diameter
    return dict(config=to_toml(cfg), box=np.asarray(scene.model.domain.lengths),
                gravity=np.asarray(scene.params.gravity), sphere_diameter=sphere_diameter(cfg),
                n_fibres=scene.model.n_fibres, spheres_per_fibre=scene.model.n_per_fibre,
                rho_f=cfg.material.rho, dt_dem=scene.dt)


class DepositionPhase:
    """:func:`deposit_beds` inside a job: particle snapshots into the recorders at the
    ``output.snapshots`` cadence, and ``save(progress)`` (the job's checkpoint) every
    ``output.checkpoint_interval`` and when interrupted.

    Given a scene and a recorder, it deposits that one bed: ``save`` gets its
    :class:`DepositionProgress` and :meth:`run` returns its :class:`DepositedBed`. Given
    :class:`Beds` and one recorder per member, ``save`` and :meth:`run` take and give
    lists, one entry per member.
    """

    def __init__(self, job, scene, recorder, save: Callable):
        self.one = not isinstance(scene, Beds)
        self.job, self.save_fn = job, save
        self.beds = Beds.one(scene) if self.one else scene
        self.recorders = [recorder] if self.one else list(recorder)
        cfg = job.cfg
        n = cfg.output.snapshots
        self.every = cfg.deposition.time / n if n else math.inf
        self.next_snapshot = 0.0

    @property
    def recorder(self):
        return self.recorders[0]

    @recorder.setter
    def recorder(self, rec):
        self.recorders = [rec]

    def save(self, progress: list) -> None:
        self.save_fn(progress[0] if self.one else progress)

    def _snapshot(self, m: int, state) -> None:
        self.recorders[m].add_particle_snapshot(float(state.time), 0.0, "deposition", state,
                                                self.beds.scenes[m].params)

    def on_chunk(self, progress: list) -> None:
        if progress[0].stage < 0:
            taken = False
            for m, p in enumerate(progress):
                if float(p.state.time) >= self.next_snapshot - 1e-12 \
                        and m not in self.beds.members.failed:
                    self._snapshot(m, p.state)
                    taken = True
            if taken:
                self.next_snapshot += self.every
        if self.job.checkpointer.due():
            self.save(progress)

    def run(self, progress=None):
        if progress is None:
            progress = [DepositionProgress(state=sc.state) for sc in self.beds.scenes]
            for m, p in enumerate(progress):
                self._snapshot(m, p.state)
            self.next_snapshot = self.every
        elif self.one:
            progress = [progress]
        try:
            beds = deposit_beds(self.beds, self.job.cfg.deposition, self.job.cfg.dem.chunk_steps,
                                meter=self.job.ctx.meter, interrupt=self.job.ctx.interrupt,
                                progress=progress, on_chunk=self.on_chunk)
        except Interrupted:
            self.save(progress)
            raise
        for m, bed in enumerate(beds):
            self._snapshot(m, bed.state)
            self.recorders[m].set_group("deposition",
                                        {k: np.asarray(v) for k, v in bed.series.items()},
                                        attrs=bed.summary())
        return beds[0] if self.one else beds

    def meta(self) -> dict:
        return dict(next_snapshot=self.next_snapshot)

    def restore(self, meta: dict) -> None:
        self.next_snapshot = float(meta["next_snapshot"])


class DepositionJob(Job):
    """Dry deposition: the bed settles under gravity; results.h5 holds its series, snapshots
    and summary (/deposition), the summary is printed."""

    name = "deposition"

    def beds(self) -> Beds:
        """The beds to deposit: this config's one scene (an ensemble: its members')."""
        return Beds.one(build_scene(self.cfg))

    def _save(self, progress: list, phase) -> None:
        self.checkpointer.save({"state": [p.state for p in progress]},
                               dict(deposition=[p.meta() for p in progress], phase=phase.meta(),
                                    capacity=[dem.table_capacity(p.state) for p in progress],
                                    recorders=[r.to_state_dict() for r in phase.recorders],
                                    failed=member_failures(phase.beds.members)))

    def run(self) -> dict:
        t0 = time.perf_counter()
        beds = self.beds()
        recorders = [ResultsRecorder() for _ in beds.scenes]
        for rec, sc in zip(recorders, beds.scenes):
            rec.set_attrs(static_attrs(sc.cfg, sc))
            rec.set_attrs(self.ctx.provenance_attrs(sc.cfg))
        phase = DepositionPhase(self, beds, recorders, lambda ps: self._save(ps, phase))
        progress = None
        if self.ctx.resume:
            def template(meta):
                return {"state": [dem.with_table_capacity(sc.state, *cap)
                                  for sc, cap in zip(beds.scenes, meta["capacity"])]}
            tree, meta = self.checkpointer.load(template)
            progress = [DepositionProgress.from_meta(st, m)
                        for st, m in zip(tree["state"], meta["deposition"])]
            phase.restore(meta["phase"])
            phase.recorders = [ResultsRecorder.from_state_dict(r) for r in meta["recorders"]]
            restore_failures(beds.members, meta["failed"])
        deposited = phase.run(progress)
        self.write_results(phase.recorders)
        final = [DepositionProgress(state=bed.state, stage=10 ** 6, settled=bed.settled,
                                    steps=bed.steps, wall_seconds=bed.wall_seconds,
                                    series=bed.series) for bed in deposited]
        self._save(final, phase)
        summaries = [dict(bed.summary(), n_fibres=sc.model.n_fibres,
                          spheres_per_fibre=sc.model.n_per_fibre,
                          sphere_diameter=2 * float(sc.params.radius), dt=sc.dt,
                          sphere_steps_per_second=sc.model.n_spheres * bed.steps
                          / max(bed.wall_seconds, 1e-9))
                     for sc, bed in zip(beds.scenes, deposited)]
        if not self.ctx.quiet:
            from ..plots import load_results
            res = load_results(self.ctx.folder.results)
            pngs = self.plot(res, self.ctx.folder.path)
            print(self.summarize(res))
            print(f"wall time {time.perf_counter() - t0:.1f} s; wrote {self.ctx.folder.results}"
                  f" and {', '.join(os.path.basename(p) for p in pngs)}")
        return self.summary(summaries)
