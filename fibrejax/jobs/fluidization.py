"""The fluidization job: deposit the bed, sweep the superficial gas velocity, analyse, write.

For each U of ``protocol.velocities`` the coupled model runs ``protocol.hold_time``
(one :func:`fibrejax.runner.advance` per hold, chunks of ``output.series_interval``).
The terms of the momentum budget (the inlet-plane pressure, the inlet momentum flux, the
wall forces: fibrejax.runner.observers.momentum_budget) are recorded after every gas step.
After every chunk a hook samples the bed (fibrejax.analysis.sampling) with their chunk
means, appends the time series, takes snapshots at ``output.snapshot_interval`` and
checkpoints every ``output.checkpoint_interval``; the last ``protocol.average_time`` of a
hold is its summary row. After the sweep fibrejax.analysis.fluidization gives, from the
plenum's pressure drop, the plateau (from the data alone), U_mf, dP*, H/H_mf, the Ergun
line and the momentum budget's closure per U, and warns of velocities at which the bed
reached the outlet.

Mode "ascending" (the default) continues each U from the state the previous U left,
like raising the blower speed in an experiment and like the paper's sweep: a bed near
U_mf is already loosened, and no hold is spent re-settling from the packed bed. Mode
"independent" restarts every U from the deposited bed, so the velocities are
independent runs. With ``gas.frozen_bed`` the deposited bed is held fixed (gas only).
"""
from __future__ import annotations

import dataclasses
import math
import os
import time

import numpy as np

from .. import analysis
from ..analysis.fluidization import (find_umf, momentum_budget_columns, outlet_warnings,
                                     packed_bed_ergun, sweep_columns)
from ..analysis.orientation import THETA_RANGES
from ..analysis.sampling import THETA_BINS, Sample, sample_bed, summarize_window
from ..cfd import pressure_drop as gas_pressure_drop
from ..dem import system as dem
from ..io.results import ResultsRecorder
from ..runner import CoupledProgram, Interrupted, SaveAt, Single, observers
from ..scene.coupled import build_coupled_scene
from ..scene.gas import started_gas_dt_and_substeps
from ..scene.sizes import sphere_diameter
from .base import Job, as_arrays, member_failures, restore_failures
from .deposition import Beds, DepositionPhase, DepositionProgress, static_attrs

# A bed whose kinetic energy exceeds this many times N m_s g L_y has blown up (the whole
# bed falling the full box height has 1 x).
RUNAWAY_FACTOR = 100.0
SERIES = ("time", "U", "pressure_drop", "bed_height", "kinetic_energy", "potential_energy",
          "vertical_fraction", "S_mean", "at_outlet", "pressure_drop_plenum",
          "inlet_momentum_flux", "bottom_wall_force", "top_wall_force", "bed_momentum")
# recorded after every gas step of a sweep's chunks, averaged over the chunk on the host
BUDGET_SAVE = SaveAt.of(1, budget=observers.momentum_budget)


class FluidizationSetup:
    """Everything a sweep needs, built once from the config: the coupled scene
    (:func:`fibrejax.scene.coupled.build_coupled_scene`: the scene, the gas grid and
    parameters, the two clocks, the coupled system), the chunks and the runaway bound.

    ``scene`` and ``clocks`` = (dt_gas, n_sub) as in :func:`build_coupled_scene`; they are
    given by an ensemble, whose members share one pair of clocks, and by a resumed run, which keeps
    the clocks it started with (:meth:`FluidizationJob._resume`).
    """

    def __init__(self, cfg, scene=None, clocks=None):
        self.cfg = cfg
        self.coupled = build_coupled_scene(cfg, scene, clocks)
        c = self.coupled
        self.scene, self.grid, self.csys = c.scene, c.grid, c.system
        self.gas_params, self.drag_params = c.gas_params, c.drag_params
        self.dt_gas, self.n_sub, self.dt_dem = c.dt_gas, c.n_sub, c.dt_dem
        self.steps_per_chunk = max(1, int(round(cfg.output.series_interval / self.dt_gas)))
        chunk_time = self.steps_per_chunk * self.dt_gas
        self.chunks_per_hold = max(2, int(math.ceil(cfg.protocol.hold_time / chunk_time)))
        self.velocities = list(cfg.protocol.velocities)
        p = self.scene.params
        self.m_s, self.J_s = float(p.sphere_mass), float(p.sphere_inertia)
        self.g = cfg.domain.gravity
        self.Ly = self.scene.model.domain.lengths[1]
        self.gas_head = float(analysis.gas_hydrostatic_head(cfg.gas.rho_g, self.g, self.Ly))
        self.runaway = RUNAWAY_FACTOR * self.m_s * self.g * self.Ly * self.scene.model.n_spheres

    def gas_params_at(self, U):
        return self.coupled.gas_params_at(U)

    def program(self, U) -> CoupledProgram:
        return CoupledProgram.create(self.csys, self.scene.params, self.gas_params_at(U),
                                     self.drag_params, self.dt_gas,
                                     max_kinetic_energy=self.runaway)

    def start_state(self, dem_state, U):
        return self.coupled.start_state(dem_state, U)

    def sample(self, state, U, records=None) -> Sample:
        """The chunk's :class:`Sample` from its end ``state`` and its ``records`` of
        BUDGET_SAVE (one per gas step; their means are the chunk's time means). Without
        records the pressure is the end state's and the budget terms are NaN. A frozen bed
        has no wall forces (NaN): the momentum budget does not apply to a held bed."""
        sph = state.dem.spheres
        budget = {}
        if records is None:
            bc = self.csys.gas_bc(self.gas_params_at(U))
            dp = float(gas_pressure_drop(state.gas, self.grid, bc)) - self.gas_head
        else:
            r = {k: np.asarray(v, float) for k, v in records["budget"].items()}
            dp = float(np.mean(r["pressure_drop"])) - self.gas_head
            flux = float(np.mean(r["inlet_momentum_flux"]))
            budget = dict(pressure_drop_plenum=dp + flux, inlet_momentum_flux=flux)
            if not self.cfg.gas.frozen_bed:
                walls = np.mean(r["wall_forces"], axis=0)
                budget.update(bottom_wall_force=float(walls[0]), top_wall_force=float(walls[1]))
        return sample_bed(float(state.time), U, dp, sph.x, sph.v, sph.w, state.gas_force,
                          self.m_s, self.J_s, self.g, self.scene.model.n_per_fibre,
                          radius=float(self.scene.params.radius), box_height=self.Ly,
                          budget=budget)


def _samples_meta(samples: list) -> dict:
    keys = [f.name for f in dataclasses.fields(Sample)]
    return ({k: np.stack([np.asarray(getattr(s, k)) for s in samples]) for k in keys}
            if samples else {})


def _samples_from_meta(arrs: dict) -> list:
    n = len(arrs["time"]) if arrs else 0
    if n and "theta_fraction" not in arrs:     # a checkpoint of a run made before fig 8b's
        arrs = dict(arrs, theta_fraction=np.full((n, len(THETA_RANGES) - 1), np.nan))
    return [Sample(**{k: (arrs[k][i] if arrs[k].ndim > 1 else float(arrs[k][i])) for k in arrs})
            for i in range(n)]


@dataclasses.dataclass
class SweepProgress:
    """Where a sweep stands (what a checkpoint stores besides the states): the members go
    through the velocities together; each has its own samples and rows."""

    k: int = 0                   # index of the current U
    chunks_done: int = 0         # chunks done in the current hold
    next_snapshot: float = 0.0   # simulated time of the next snapshot (s)
    hold_wall: float = 0.0       # wall-clock seconds spent on the current hold so far
    samples: list = dataclasses.field(default_factory=lambda: [[]])  # per member: this hold's
    rows: list = dataclasses.field(default_factory=lambda: [[]])     # per member: finished rows

    @staticmethod
    def start(members: int, next_snapshot: float) -> "SweepProgress":
        return SweepProgress(next_snapshot=next_snapshot, samples=[[] for _ in range(members)],
                             rows=[[] for _ in range(members)])

    def meta(self) -> dict:
        return dict(k=self.k, chunks_done=self.chunks_done, next_snapshot=self.next_snapshot,
                    hold_wall=self.hold_wall, samples=[_samples_meta(s) for s in self.samples],
                    rows=[[{k: np.asarray(v) for k, v in r.items()} for r in rows]
                          for rows in self.rows])

    @staticmethod
    def from_meta(meta: dict) -> "SweepProgress":
        rows = [[{k: (v if np.ndim(v) else float(v)) for k, v in r.items()} for r in member]
                for member in meta["rows"]]
        return SweepProgress(k=int(meta["k"]), chunks_done=int(meta["chunks_done"]),
                             next_snapshot=float(meta["next_snapshot"]),
                             hold_wall=float(meta.get("hold_wall", 0.0)),
                             samples=[_samples_from_meta(a) for a in meta["samples"]], rows=rows)


def started_clocks(setups: list) -> tuple[float, int]:
    """(dt_gas, n_sub) of a sweep checkpointed before checkpoints stored them: each
    member's clocks under the rule of that time
    (:func:`fibrejax.scene.gas.started_gas_dt_and_substeps`) at the common DEM step,
    the smallest (an ensemble's members shared the smallest n_sub)."""
    return min(started_gas_dt_and_substeps(s.cfg, s.grid, s.gas_params, s.scene.dt)
               for s in setups)


def failed_row(like: dict, U: float) -> dict:
    """A summary row of NaN (arrays of NaN) with the columns of ``like``: a member that
    failed before the end of the hold."""
    row = {k: (np.full(np.shape(v), np.nan) if np.ndim(v) else math.nan) for k, v in like.items()}
    row["U"] = U
    return row


class FluidizationJob(Job):
    """Deposition, then the velocity sweep (or a frozen bed's gas-only sweep).

    Written for the members of a run: one here (:meth:`members`), several in the
    ensemble job (fibrejax/jobs/ensemble.py), which runs them as one program.
    """

    name = "fluidization"

    @classmethod
    def check(cls, cfg):
        """The scene's checks, and what the run will cost (fibrejax.scene.cost.cost_line)."""
        briefing = super().check(cfg)
        if not cfg.gas.frozen_bed:
            from ..scene.cost import cost_line
            briefing.lines.append(cost_line(cfg))
        return briefing

    def members(self):
        """(setups, members, labels): one FluidizationSetup per member, what runs them
        (fibrejax.runner.Single here), and the prefix of each member's messages."""
        return [FluidizationSetup(self.cfg)], Single(), ("",)

    def shared_deposition(self) -> bool:
        """Whether all members deposit the same bed (then it is deposited once)."""
        return False

    # -- checkpoints ---------------------------------------------------------------------------
    def _save_deposition(self, progress: list) -> None:
        self.checkpointer.save({"state": [p.state for p in progress]},
                               dict(stage="deposition", deposition=[p.meta() for p in progress],
                                    phase=self.phase.meta(), failed=member_failures(self.runner),
                                    recorders=[r.to_state_dict() for r in self.recorders],
                                    capacity=[dem.table_capacity(p.state) for p in progress]))

    def _save_sweep(self, deposited: list | None, states: list, prog: SweepProgress,
                    hold_end: bool = False) -> None:
        """The sweep's checkpoint; at a hold's end (``hold_end``: no samples of a hold under
        way) also the small one without the recorded series and snapshots
        (fibrejax.jobs.base.HOLD_CHECKPOINT), which a resume elsewhere starts from.

        The small one keeps the deposited bed only where the sweep needs it again (mode
        "independent" starts every U from it): an "ascending" sweep never goes back to it,
        and it is half of the state. ``deposited`` is None in a run resumed from such a
        checkpoint; its own checkpoints then hold no deposited bed either (its packed
        porosity and height stay in the meta's ``bed``)."""
        self._save_sweep_to(deposited, states, prog, None, records=True)
        if hold_end:
            needed = self.cfg.protocol.mode == "independent"
            self._save_sweep_to(deposited if needed else None, states, prog,
                                self.ctx.folder.hold_checkpoint, records=False)

    def _save_sweep_to(self, deposited, states, prog, path, records: bool) -> None:
        recorders = [r.to_state_dict(records) for r in self.recorders]
        if not records:
            # a run resumed from it records series and snapshots from this hold on; the
            # earlier holds' are those of the file it was written beside
            for r in recorders:
                r["attrs"]["records_from_hold"] = prog.k
        tree = {"state": states}
        capacity = dict(state=[dem.table_capacity(s.dem) for s in states])
        if deposited is not None:
            tree["deposited"] = deposited
            capacity["deposited"] = [dem.table_capacity(d) for d in deposited]
        self.checkpointer.save(tree, dict(stage="sweep", sweep=prog.meta(), bed=self.bed_info,
                                          clocks=[[s.dt_gas, s.n_sub] for s in self.setups],
                                          failed=member_failures(self.runner),
                                          recorders=recorders, capacity=capacity),
                               path=path)

    def _resume(self):
        setups = self.setups

        def template(meta):
            cap = meta["capacity"]
            if meta["stage"] == "deposition":
                return {"state": [dem.with_table_capacity(s.scene.state, *c)
                                  for s, c in zip(setups, cap)]}
            tree = {"state": [s.start_state(dem.with_table_capacity(s.scene.state, *c),
                                            s.velocities[0])
                              for s, c in zip(setups, cap["state"])]}
            if "deposited" in cap:      # not in an ascending sweep's hold checkpoint
                tree["deposited"] = [dem.with_table_capacity(s.scene.state, *c)
                                     for s, c in zip(setups, cap["deposited"])]
            return tree

        tree, meta = self.checkpointer.load(template)
        if meta["stage"] == "sweep":
            self._keep_clocks(meta)
        self.recorders = [ResultsRecorder.from_state_dict(r) for r in meta["recorders"]]
        self.phase.recorders = self.recorders[:len(self.phase.recorders)]
        restore_failures(self.runner, meta["failed"])
        return tree, meta

    def _keep_clocks(self, meta: dict) -> None:
        """A sweep resumes with the gas step and sub-steps it started with: those its
        checkpoint stores (one pair per member), or for a checkpoint written before they
        were stored, those of the rule it was written under (:func:`started_clocks`). If
        today's rule gives other clocks, the stored ones are kept and the run says so."""
        stored = meta.get("clocks") or [started_clocks(self.setups)] * len(self.setups)
        now = [(s.dt_gas, s.n_sub) for s in self.setups]
        kept = [(float(t), int(n)) for t, n in stored]
        if kept != now:
            self.setups = [FluidizationSetup(s.cfg, s.scene, c) for s, c in zip(self.setups, kept)]
            self.ctx.say(f"resuming with the clocks the sweep started with: dt_gas = "
                         f"{kept[0][0]:.4g} s, n_sub = {kept[0][1]} (the step rule now gives "
                         f"{now[0][0]:.4g} s, {now[0][1]}; a new run takes those)")

    # -- the run -------------------------------------------------------------------------------
    def run(self) -> dict:
        t_wall = time.perf_counter()
        self.setups, self.runner, self.labels = self.members()
        self.recorders = [ResultsRecorder() for _ in self.setups]
        for m, rec in enumerate(self.recorders):
            rec.set_attrs(self._static_attrs(m))
            rec.set_attrs(self.ctx.provenance_attrs(self.cfg))
        # members whose beds cannot differ deposit one bed for all (copied after the phase)
        n_dep = 1 if self.shared_deposition() else len(self.setups)
        beds = Beds(scenes=[s.scene for s in self.setups[:n_dep]],
                    members=self.runner if n_dep > 1 else Single(),
                    labels=tuple(self.labels) if n_dep > 1 else ("",))
        self.phase = DepositionPhase(self, beds, self.recorders[:n_dep], self._save_deposition)
        dep_progress, states, prog = None, None, None
        if self.ctx.resume:
            tree, meta = self._resume()
            if meta["stage"] == "deposition":
                dep_progress = [DepositionProgress.from_meta(st, m)
                                for st, m in zip(tree["state"], meta["deposition"])]
                self.phase.restore(meta["phase"])
            else:
                # no deposited bed in an ascending sweep's hold checkpoint (the config
                # check of the resume keeps the mode that wrote it)
                deposited, states = tree.get("deposited"), tree["state"]
                prog = SweepProgress.from_meta(meta["sweep"])
                self.bed_info = meta["bed"]
                if not os.path.exists(self.ctx.folder.results):
                    # stopped before any results were written (by a fibrejax that wrote them
                    # at the first hold's end only): the deposited bed, written now
                    self.write_results(self.recorders)
        if prog is None:
            beds_out = self.phase.run(dep_progress)
            if n_dep < len(self.setups):
                beds_out = beds_out * len(self.setups)
                for rec in self.recorders[1:]:
                    rec.copy_from(self.recorders[0], groups=("deposition",))
            deposited = [b.state for b in beds_out]
            self.bed_info = [dict(bed_height=b.bed_height, porosity=b.porosity,
                                  settled=int(b.settled)) for b in beds_out]
            states = [s.start_state(d, s.velocities[0]) for s, d in zip(self.setups, deposited)]
            prog = SweepProgress.start(len(self.setups), float(states[0].time))
            self._save_sweep(deposited, states, prog, hold_end=True)   # the first good state
            self.write_results(self.recorders)     # a stop in the sweep keeps the packed bed
        states, prog = self._sweep(deposited, states, prog)
        summaries = [self._finish(m, prog) for m in range(len(self.setups))]
        self.write_results(self.recorders)
        self._save_sweep(deposited, states, prog)
        if not self.ctx.quiet:
            from ..plots import load_results
            res = load_results(self.ctx.folder.results)
            pngs = self.plot(res, self.ctx.folder.path)
            print(self.summarize(res))
            print(f"wall time {time.perf_counter() - t_wall:.1f} s; wrote "
                  f"{self.ctx.folder.results}, results.xdmf and {len(pngs)} plots in "
                  f"{self.ctx.folder.path}")
        return self.summary(summaries)

    def _sweep(self, deposited: list, states: list, prog: SweepProgress):
        setups, cfg, runner = self.setups, self.cfg, self.runner
        s0 = setups[0]
        n_U = len(s0.velocities)
        K = len(setups)
        n_chunks = n_U * s0.chunks_per_hold
        with self.ctx.meter.phase("fluidization", total=n_chunks, unit="chunks") as bar:
            while prog.k < n_U:
                U = [s.velocities[prog.k] for s in setups]
                runner.set_live([True] * K)            # failed members stay out
                current = {"states": list(states)}
                t_hold = time.perf_counter() - prog.hold_wall

                def after_chunk(report, U=U):
                    prog.hold_wall = time.perf_counter() - t_hold
                    snap = False
                    for m in runner.live_members():
                        st = runner.member(report.state, m)
                        current["states"][m] = st
                        s = setups[m].sample(st, U[m], runner.records(report.records, m))
                        prog.samples[m].append(s)
                        data = {k: np.array([getattr(s, k)]) for k in SERIES}
                        data["fibre_height"] = np.asarray(s.fibre_height)[None, :]
                        if self._records_theta_fraction(m):
                            data["theta_fraction"] = np.asarray(s.theta_fraction)[None, :]
                        self.recorders[m].add_timeseries(data)
                        if s.time >= prog.next_snapshot - 1e-12:
                            self._snapshot(m, st, U[m])
                            snap = True
                    prog.chunks_done += 1
                    if snap:
                        prog.next_snapshot += cfg.output.snapshot_interval
                    last = prog.samples[runner.live_members()[0]][-1]
                    bar.update(prog.k * s0.chunks_per_hold + prog.chunks_done,
                               U=last.U, dp=last.pressure_drop)
                    if self.checkpointer.due():
                        self._save_sweep(deposited, current["states"], prog)

                todo = (s0.chunks_per_hold - prog.chunks_done) * s0.steps_per_chunk
                try:
                    runner.advance([s.program(u) for s, u in zip(setups, U)],
                                   runner.stack(states), todo, chunk=s0.steps_per_chunk,
                                   save=BUDGET_SAVE, hooks=[after_chunk],
                                   interrupt=self.ctx.interrupt,
                                   keep_records=False)
                except Interrupted:
                    self._save_sweep(deposited, current["states"], prog)
                    self.ctx.say(f"interrupted; checkpoint saved to {self.checkpointer.path} "
                                 "(continue with --resume)")
                    raise
                states = current["states"]
                prog.hold_wall = time.perf_counter() - t_hold
                self._end_hold(prog, U)
                prog.samples, prog.chunks_done, prog.hold_wall = [[] for _ in range(K)], 0, 0.0
                prog.k += 1
                if prog.k < n_U and cfg.protocol.mode == "independent":
                    states = [s.start_state(d, s.velocities[prog.k])
                              for s, d in zip(setups, deposited)]
                for rec, rows in zip(self.recorders, prog.rows):
                    rec.set_summary(as_arrays(rows))
                self.write_results(self.recorders)    # a stop loses no finished U
                self._save_sweep(deposited, states, prog, hold_end=True)
        return states, prog

    def _records_theta_fraction(self, m: int) -> bool:
        """Whether member ``m``'s /timeseries has theta_fraction (fig 8b): every new run;
        not a run resumed from a results record made before it was recorded."""
        names = self.recorders[m].series_names
        return not names or "theta_fraction" in names

    def _end_hold(self, prog: SweepProgress, U: list) -> None:
        """Each member's summary row of the hold just finished (NaN for a failed member)."""
        avg = self.cfg.protocol.average_time
        rows = {}
        for m, samples in enumerate(prog.samples):
            if m not in self.runner.failed:
                t_end = samples[-1].time
                rows[m] = dict(summarize_window(samples, t_end - avg, t_end), U=U[m],
                               wall_time=prog.hold_wall)
        like = next(iter(rows.values()))
        for m in range(len(prog.rows)):
            prog.rows[m].append(rows.get(m) or failed_row(like, U[m]))

    def _snapshot(self, m: int, state, U) -> None:
        s = self.setups[m]
        self.recorders[m].add_particle_snapshot(float(state.time), U, "fluidization", state.dem,
                                                s.scene.params,
                                                gas_force=np.asarray(state.gas_force))
        self.recorders[m].add_gas_snapshot(float(state.time), U, np.asarray(state.eps_c),
                                           state.gas, s.grid)

    def _static_attrs(self, m: int) -> dict:
        s = self.setups[m]
        cfg = s.cfg
        return dict(static_attrs(cfg, s.scene), rho_g=cfg.gas.rho_g, mu_g=cfg.gas.mu_g,
                    dt_dem=s.dt_dem, dt_gas=s.dt_gas, n_sub=s.n_sub,
                    grid_cells=np.asarray(s.grid.shape), gas_head=s.gas_head)

    def _finish(self, m: int, prog: SweepProgress) -> dict:
        """Member m's summary over the sweep: U_mf, plateau, dP*, H/H_mf, Ergun line, warnings."""
        s, rec = self.setups[m], self.recorders[m]
        cfg = s.cfg
        summ = as_arrays(prog.rows[m])
        U = summ["U"]
        Lx, Ly, Lz = s.scene.model.domain.lengths
        n_s = s.scene.model.n_spheres
        W = float(analysis.bed_weight_per_area(n_s, s.m_s, s.g, Lx * Lz, rho_g=cfg.gas.rho_g,
                                               rho_f=cfg.material.rho))
        # the plenum's pressure drop is the measured one: dP*, the plateau and U_mf use it;
        # a row where the bed reached the outlet is no fluidized bed's: left out
        usable = summ["outlet_fraction"] == 0
        U_mf, plateau, on, method = find_umf(
            U, np.where(usable, summ["pressure_drop_plenum"], np.nan),
            summ["pressure_drop_plenum_std"])
        deviation = plateau / W - 1.0
        if not math.isfinite(plateau):
            plateau = W                  # the scale of dP* when there is no plateau
        summ.update(momentum_budget_columns(summ, area=Lx * Lz, weight_per_area=W))
        summ["on_plateau"] = on.astype(float)
        d = sphere_diameter(cfg)
        eps0, H0 = self.bed_info[m]["porosity"], self.bed_info[m]["bed_height"]
        ergun = packed_bed_ergun(U, eps0, H0, d, s.scene.model.n_per_fibre, cfg.gas.rho_g,
                                 cfg.gas.mu_g)
        cols, H_mf = sweep_columns(summ, U_mf=U_mf, plateau=plateau, n_spheres=n_s,
                                   sphere_diameter=d, area_xz=Lx * Lz, ergun=ergun)
        summ.update(cols)
        rec.set_summary(summ)
        rec.set_group("forces", {"Fgf_over_Gf": np.stack([r["fgf_per_fibre"]
                                                          for r in prog.rows[m]])})
        rec.set_group("orientation", {
            "theta_pdf": np.stack([r["theta_pdf"] for r in prog.rows[m]]),
            "theta_edges": np.linspace(0.0, 90.0, THETA_BINS + 1)})
        warnings = outlet_warnings(U, summ["outlet_fraction"], summ["bed_height"], Ly)
        for w in warnings:
            self.ctx.say(f"{self.labels[m]}warning: {w}")
        rec.set_attrs(dict(U_mf=U_mf, U_mf_method=method, dP_plateau=plateau, H_mf=H_mf,
                           bed_weight_per_area=W, plateau_deviation=deviation,
                           porosity_initial=eps0, warnings="\n".join(warnings)))
        return summ | {"U_mf": U_mf, "dP_plateau": plateau, "bed_weight_per_area": W,
                       "plateau_deviation": deviation, "warnings": warnings}
