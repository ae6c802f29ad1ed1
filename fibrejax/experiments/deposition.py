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
import time
from typing import Callable

import jax.numpy as jnp
import numpy as np

from .. import analysis
from ..config import to_toml
from ..dem import system as dem
from ..io.results import ResultsRecorder
from ..runner import DEMProgram, Interrupted, SaveAt, advance, observers
from ..scene.build import build_scene, time_step
from .base import Job, table_capacities

STIFFEN_FACTOR = math.sqrt(10.0)   # modulus ratio between stiffening stages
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


def stiffening_moduli(soft: float, target: float) -> list[float]:
    """Moduli of the stiffening stages from ``soft`` to ``target`` (Pa), factor sqrt(10) apart,
    ending exactly at ``target``; empty when soft >= target."""
    out, E = [], soft
    while E * STIFFEN_FACTOR < target * (1 - 1e-9):
        E *= STIFFEN_FACTOR
        out.append(E)
    return out + [target] if soft < target else []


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


def _fall(progress: DepositionProgress, scene, dep, chunk_steps: int, meter, interrupt,
          on_chunk: Callable) -> None:
    params = softened(scene.params, dep.modulus)
    dt = time_step(scene.cfg, params)
    rule = settle_rule(scene, dep)
    every = max(1, chunk_steps // RECORDS_PER_CHUNK)
    save = SaveAt.of(every, time=observers.time, energies=observers.energies,
                     bed_height=observers.bed_height, rms_speed=observers.rms_speed)
    program = DEMProgram.create(scene.system, params, dt)
    # whole chunks (one compilation): the fall may run up to one chunk past deposition.time
    total = int(math.ceil(dep.time / dt / chunk_steps)) * chunk_steps
    t0 = time.perf_counter() - progress.wall_seconds
    series = {k: [v] for k, v in progress.series.items()}

    with meter.phase("deposition", total=dep.time, unit="s") as bar:
        def record(report):
            rec = report.records
            e = rec["energies"]
            new = dict(time=rec["time"], bed_height=rec["bed_height"],
                       rms_speed=rec["rms_speed"],
                       kinetic_energy=e["kinetic_translational"] + e["kinetic_rotational"],
                       potential_energy=e["potential"], bond_elastic_energy=e["bond_elastic"])
            for k, v in new.items():
                series.setdefault(k, []).append(np.asarray(v))
            progress.state = report.state
            progress.steps = done0 + report.steps_done
            progress.wall_seconds = time.perf_counter() - t0
            progress.series = {k: np.concatenate(v) for k, v in series.items()}
            bar.update(float(report.state.time), rms=_rms(report.state))

        def stop(report):
            H = _height(report.state)
            settled = rule.settled(float(report.state.time), _rms(report.state), H,
                                   progress.last_height)
            progress.last_height = H
            progress.settled = settled
            on_chunk(progress)
            return settled

        done0 = progress.steps
        advance(program, progress.state, max(total - done0, 0), chunk=chunk_steps, save=save,
                hooks=(record,), stop=stop, interrupt=interrupt, keep_records=False)
    if not progress.settled:
        meter.message(f"deposition: not settled after {dep.time:g} s (rms speed "
                      f"{_rms(progress.state):.3g} m/s, settle_velocity {dep.settle_velocity:g}"
                      " m/s): raise deposition.time")


def _stiffen(progress: DepositionProgress, scene, dep, meter, interrupt, on_chunk) -> None:
    target = float(max(scene.params.E_c, scene.params.E_b))
    moduli = stiffening_moduli(min(dep.modulus, target), target) if dep.modulus else []
    for k in range(max(progress.stage, 0), len(moduli)):
        params = softened(scene.params, moduli[k])
        dt = time_step(scene.cfg, params)
        program = DEMProgram.create(scene.system, params, dt)
        cycles = dep.quench_cycles * (2 if k == len(moduli) - 1 else 1)
        state = progress.state
        for _ in range(cycles):
            sph = state.spheres
            state = state.replace(spheres=sph.replace(v=jnp.zeros_like(sph.v),
                                                      w=jnp.zeros_like(sph.w)))
            state = advance(program, state, dep.quench_steps, chunk=dep.quench_steps,
                            interrupt=None).state
        progress.state, progress.stage = state, k + 1
        progress.steps += cycles * dep.quench_steps
        meter.message(f"deposition: stiffened to {moduli[k]:.3g} Pa (dt {dt:.3g} s), rms speed "
                      f"{_rms(state):.3g} m/s")
        on_chunk(progress)
        if interrupt is not None:
            interrupt.raise_if_set()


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
    if progress is None:
        progress = DepositionProgress(state=scene.state)
    if progress.stage < 0:
        _fall(progress, scene, dep, chunk_steps, meter, interrupt, on_chunk)
        progress.stage = 0
        on_chunk(progress)
    _stiffen(progress, scene, dep, meter, interrupt, on_chunk)
    st = progress.state
    x = np.asarray(st.spheres.x)
    Lx, _, Lz = scene.model.domain.lengths
    H = _height(st)
    eps = float(analysis.bed_porosity(x, float(scene.params.radius), Lx * Lz, H))
    return DepositedBed(state=st, bed_height=H, porosity=eps, settled=progress.settled,
                        time=float(progress.series["time"][-1]) if progress.series else 0.0,
                        steps=progress.steps, wall_seconds=progress.wall_seconds,
                        series=dict(progress.series), rms_speed=_rms(st))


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
    """:func:`deposit_bed` inside a job: particle snapshots into ``recorder`` at the
    ``output.snapshots`` cadence, and ``save(progress)`` (the job's checkpoint) every
    ``output.checkpoint_interval`` and when interrupted."""

    def __init__(self, job, scene, recorder, save: Callable[[DepositionProgress], None]):
        self.job, self.scene, self.recorder, self.save = job, scene, recorder, save
        cfg = job.cfg
        n = cfg.output.snapshots
        self.every = cfg.deposition.time / n if n else math.inf
        self.next_snapshot = 0.0

    def _snapshot(self, state) -> None:
        self.recorder.add_particle_snapshot(float(state.time), 0.0, "deposition", state,
                                            self.scene.params)

    def on_chunk(self, progress: DepositionProgress) -> None:
        t = float(progress.state.time)
        if progress.stage < 0 and t >= self.next_snapshot - 1e-12:
            self._snapshot(progress.state)
            self.next_snapshot += self.every
        if self.job.checkpointer.due():
            self.save(progress)

    def run(self, progress: DepositionProgress | None = None) -> DepositedBed:
        if progress is None:
            progress = DepositionProgress(state=self.scene.state)
            self._snapshot(progress.state)
            self.next_snapshot = self.every
        try:
            bed = deposit_bed(self.scene, self.job.cfg.deposition, self.job.cfg.dem.chunk_steps,
                              meter=self.job.ctx.meter, interrupt=self.job.ctx.interrupt,
                              progress=progress, on_chunk=self.on_chunk)
        except Interrupted:
            self.save(progress)
            raise
        self._snapshot(bed.state)
        self.recorder.set_group("deposition", {k: np.asarray(v) for k, v in bed.series.items()},
                                attrs=bed.summary())
        return bed

    def meta(self) -> dict:
        return dict(next_snapshot=self.next_snapshot)

    def restore(self, meta: dict) -> None:
        self.next_snapshot = float(meta["next_snapshot"])


class DepositionJob(Job):
    """Dry deposition: the bed settles under gravity; results.h5 holds its series, snapshots
    and summary (/deposition), the summary is printed."""

    name = "deposition"

    @staticmethod
    def applies(cfg) -> bool:
        return not cfg.gas.enabled

    def _save(self, progress: DepositionProgress, phase, recorder) -> None:
        self.checkpointer.save({"state": progress.state},
                               dict(deposition=progress.meta(), phase=phase.meta(),
                                    capacity=table_capacities(state=progress.state),
                                    recorder=recorder.to_state_dict()))

    def run(self) -> dict:
        t0 = time.perf_counter()
        scene = build_scene(self.cfg)
        recorder = ResultsRecorder()
        recorder.set_attrs(static_attrs(self.cfg, scene))
        phase = DepositionPhase(self, scene, recorder,
                                lambda p: self._save(p, phase, recorder))
        progress = None
        if self.ctx.resume:
            def template(meta):
                return {"state": dem.with_table_capacity(scene.state, *meta["capacity"]["state"])}
            tree, meta = self.checkpointer.load(template)
            progress = DepositionProgress.from_meta(tree["state"], meta["deposition"])
            phase.restore(meta["phase"])
            recorder = ResultsRecorder.from_state_dict(meta["recorder"])
            phase.recorder = recorder
        bed = phase.run(progress)
        recorder.write(self.ctx.folder.results)
        final = DepositionProgress(state=bed.state, stage=10 ** 6, settled=bed.settled,
                                   steps=bed.steps, wall_seconds=bed.wall_seconds,
                                   series=bed.series)
        self._save(final, phase, recorder)
        summary = dict(bed.summary(), n_fibres=scene.model.n_fibres,
                       spheres_per_fibre=scene.model.n_per_fibre,
                       sphere_diameter=2 * float(scene.params.radius), dt=scene.dt,
                       sphere_steps_per_second=scene.model.n_spheres * bed.steps
                       / max(bed.wall_seconds, 1e-9))
        if not self.ctx.quiet:
            from ..plots import summary_table
            print(summary_table(self.ctx.folder.results))
            print(f"wall time {time.perf_counter() - t0:.1f} s; wrote {self.ctx.folder.results}")
        return summary
