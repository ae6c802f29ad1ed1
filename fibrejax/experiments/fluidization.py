"""The fluidization job: deposit the bed, sweep the superficial gas velocity, analyse, write.

For each U of ``protocol.velocities`` the coupled model runs ``protocol.hold_time``
(one :func:`fibrejax.runner.advance` per hold, chunks of ``output.series_interval``).
After every chunk a hook samples the bed (fibrejax.analysis.sampling), appends the
time series, takes snapshots at ``output.snapshot_interval`` and checkpoints every
``output.checkpoint_interval``; the last ``protocol.average_time`` of a hold is its
summary row. After the sweep fibrejax.analysis.fluidization gives U_mf, the plateau,
dP*, H/H_mf and the Ergun line, and warns of velocities at which the bed reached the
outlet.

Mode "ascending" (the default) continues each U from the state the previous U left,
like raising the blower speed in an experiment and like the paper's sweep: a bed near
U_mf is already loosened, and no hold is spent re-settling from the packed bed. Mode
"independent" restarts every U from the deposited bed, so the velocities are
independent runs. With ``gas.frozen_bed`` the deposited bed is held fixed (gas only).
"""
from __future__ import annotations

import dataclasses
import math
import time

import jax.numpy as jnp
import numpy as np

from .. import analysis
from ..analysis.fluidization import (find_umf, outlet_warnings, packed_bed_ergun,
                                     sweep_columns)
from ..analysis.sampling import THETA_BINS, Sample, sample_bed, summarize_window
from ..cfd import pressure_drop as gas_pressure_drop
from ..coupling.step import init_coupled
from ..coupling.system import make_coupled_system
from ..dem import system as dem
from ..io.results import ResultsRecorder
from ..runner import CoupledProgram, Interrupted, advance
from ..scene.build import build_scene
from ..scene.gasbuild import (drag_params_from_config, gas_dt_and_substeps,
                              gas_params_from_config, grid_from_config)
from ..scene.sizes import sphere_diameter
from .base import Job, as_arrays, table_capacities
from .deposition import DepositionPhase, DepositionProgress, static_attrs

# A bed whose kinetic energy exceeds this many times N m_s g L_y has blown up (the whole
# bed falling the full box height has 1 x).
RUNAWAY_FACTOR = 100.0
SERIES = ("time", "U", "pressure_drop", "bed_height", "kinetic_energy", "potential_energy",
          "vertical_fraction", "S_mean", "at_outlet")


class FluidizationSetup:
    """Everything a sweep needs, built once from the config: the scene, the gas grid and
    parameters, the two clocks (dt_gas = n_sub dt_dem), the coupled system."""

    def __init__(self, cfg):
        self.cfg = cfg
        self.scene = build_scene(cfg)
        d = sphere_diameter(cfg)
        self.grid = grid_from_config(cfg, d)
        self.gas_params = gas_params_from_config(cfg)
        self.drag_params = drag_params_from_config(cfg)
        self.dt_gas, self.n_sub = gas_dt_and_substeps(cfg, self.grid, self.gas_params,
                                                      self.scene.dt)
        self.csys = make_coupled_system(self.scene.system, self.grid, drag=cfg.drag.law,
                                        kernel=cfg.gas.kernel, n_sub=self.n_sub,
                                        frozen_bed=cfg.gas.frozen_bed)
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
        return self.gas_params.replace(U_in=jnp.asarray(U, self.gas_params.U_in.dtype))

    def program(self, U) -> CoupledProgram:
        return CoupledProgram.create(self.csys, self.scene.params, self.gas_params_at(U),
                                     self.drag_params, self.dt_gas,
                                     max_kinetic_energy=self.runaway)

    def start_state(self, dem_state, U):
        return init_coupled(dem_state, self.csys, self.scene.params, self.gas_params_at(U),
                            self.drag_params)

    def sample(self, state, U) -> Sample:
        sph = state.dem.spheres
        bc = self.csys.gas_bc(self.gas_params_at(U))
        dp = float(gas_pressure_drop(state.gas, self.grid, bc)) - self.gas_head
        return sample_bed(float(state.time), U, dp, sph.x, sph.v, sph.w, state.gas_force,
                          self.m_s, self.J_s, self.g, self.scene.model.n_per_fibre,
                          radius=float(self.scene.params.radius), box_height=self.Ly)


@dataclasses.dataclass
class SweepProgress:
    """Where a sweep stands (what a checkpoint stores besides the states)."""

    k: int = 0                   # index of the current U
    chunks_done: int = 0         # chunks done in the current hold
    next_snapshot: float = 0.0   # simulated time of the next snapshot (s)
    samples: list = dataclasses.field(default_factory=list)   # Samples of the current hold
    rows: list = dataclasses.field(default_factory=list)      # finished summary rows

    def meta(self) -> dict:
        keys = [f.name for f in dataclasses.fields(Sample)]
        samples = ({k: np.stack([np.asarray(getattr(s, k)) for s in self.samples]) for k in keys}
                   if self.samples else {})
        return dict(k=self.k, chunks_done=self.chunks_done, next_snapshot=self.next_snapshot,
                    samples=samples, rows=[{k: np.asarray(v) for k, v in r.items()}
                                           for r in self.rows])

    @staticmethod
    def from_meta(meta: dict) -> "SweepProgress":
        arrs = meta["samples"]
        n = len(arrs["time"]) if arrs else 0
        samples = [Sample(**{k: (arrs[k][i] if arrs[k].ndim > 1 else float(arrs[k][i]))
                             for k in arrs}) for i in range(n)]
        rows = [{k: (v if np.ndim(v) else float(v)) for k, v in r.items()} for r in meta["rows"]]
        return SweepProgress(k=int(meta["k"]), chunks_done=int(meta["chunks_done"]),
                             next_snapshot=float(meta["next_snapshot"]), samples=samples,
                             rows=rows)


class FluidizationJob(Job):
    """Deposition, then the velocity sweep (or a frozen bed's gas-only sweep)."""

    name = "fluidization"

    @staticmethod
    def applies(cfg) -> bool:
        return cfg.gas.enabled

    # -- checkpoints ---------------------------------------------------------------------------
    def _save_deposition(self, progress: DepositionProgress) -> None:
        self.checkpointer.save({"state": progress.state},
                               dict(stage="deposition", deposition=progress.meta(),
                                    phase=self.phase.meta(), recorder=self.recorder.to_state_dict(),
                                    capacity=table_capacities(state=progress.state)))

    def _save_sweep(self, deposited, state, prog: SweepProgress) -> None:
        self.checkpointer.save({"deposited": deposited, "state": state},
                               dict(stage="sweep", sweep=prog.meta(), bed=self.bed_info,
                                    recorder=self.recorder.to_state_dict(),
                                    capacity=table_capacities(deposited=deposited,
                                                              state=state.dem)))

    def _resume(self):
        setup = self.setup
        base = setup.scene.state

        def template(meta):
            cap = meta["capacity"]
            if meta["stage"] == "deposition":
                return {"state": dem.with_table_capacity(base, *cap["state"])}
            st = setup.start_state(dem.with_table_capacity(base, *cap["state"]),
                                   setup.velocities[0])
            return {"deposited": dem.with_table_capacity(base, *cap["deposited"]), "state": st}

        tree, meta = self.checkpointer.load(template)
        self.recorder = ResultsRecorder.from_state_dict(meta["recorder"])
        self.phase.recorder = self.recorder
        return tree, meta

    # -- the run -------------------------------------------------------------------------------
    def run(self) -> dict:
        t_wall = time.perf_counter()
        self.setup = setup = FluidizationSetup(self.cfg)
        self.recorder = ResultsRecorder()
        self.recorder.set_attrs(self._static_attrs())
        self.phase = DepositionPhase(self, setup.scene, self.recorder, self._save_deposition)
        dep_progress, state, prog = None, None, None
        if self.ctx.resume:
            tree, meta = self._resume()
            if meta["stage"] == "deposition":
                dep_progress = DepositionProgress.from_meta(tree["state"], meta["deposition"])
                self.phase.restore(meta["phase"])
            else:
                deposited, state = tree["deposited"], tree["state"]
                prog = SweepProgress.from_meta(meta["sweep"])
                self.bed_info = meta["bed"]
        if prog is None:
            bed = self.phase.run(dep_progress)
            deposited = bed.state
            self.bed_info = dict(bed_height=bed.bed_height, porosity=bed.porosity,
                                 settled=int(bed.settled))
            state = setup.start_state(deposited, setup.velocities[0])
            prog = SweepProgress(next_snapshot=float(state.time))
            self._save_sweep(deposited, state, prog)          # the first good state
        state, prog = self._sweep(deposited, state, prog)
        summary = self._finish(prog)
        self.recorder.write(self.ctx.folder.results)
        self._save_sweep(deposited, state, prog)
        if not self.ctx.quiet:
            from ..plots import plot_all, summary_table
            pngs = plot_all(self.ctx.folder.results, self.ctx.folder.path)
            print(summary_table(self.ctx.folder.results))
            print(f"wall time {time.perf_counter() - t_wall:.1f} s; wrote "
                  f"{self.ctx.folder.results}, results.xdmf and {len(pngs)} plots in "
                  f"{self.ctx.folder.path}")
        return summary

    def _sweep(self, deposited, state, prog: SweepProgress):
        setup, cfg = self.setup, self.cfg
        n_chunks = len(setup.velocities) * setup.chunks_per_hold
        with self.ctx.meter.phase("fluidization", total=n_chunks, unit="chunks") as bar:
            while prog.k < len(setup.velocities):
                U = setup.velocities[prog.k]
                current = {"state": state}

                def after_chunk(report, U=U):
                    current["state"] = report.state
                    s = setup.sample(report.state, U)
                    prog.samples.append(s)
                    data = {k: np.array([getattr(s, k)]) for k in SERIES}
                    data["fibre_height"] = np.asarray(s.fibre_height)[None, :]
                    self.recorder.add_timeseries(data)
                    prog.chunks_done += 1
                    if s.time >= prog.next_snapshot - 1e-12:
                        self._snapshot(report.state, U)
                        prog.next_snapshot += cfg.output.snapshot_interval
                    bar.update(prog.k * setup.chunks_per_hold + prog.chunks_done,
                               U=U, dp=s.pressure_drop)
                    if self.checkpointer.due():
                        self._save_sweep(deposited, report.state, prog)

                todo = (setup.chunks_per_hold - prog.chunks_done) * setup.steps_per_chunk
                try:
                    state = advance(setup.program(U), state, todo, chunk=setup.steps_per_chunk,
                                    hooks=[after_chunk], interrupt=self.ctx.interrupt,
                                    keep_records=False).state
                except Interrupted:
                    self._save_sweep(deposited, current["state"], prog)
                    self.ctx.say(f"interrupted; checkpoint saved to {self.checkpointer.path} "
                                 "(continue with --resume)")
                    raise
                t_end = prog.samples[-1].time
                row = summarize_window(prog.samples, t_end - cfg.protocol.average_time, t_end)
                row["U"] = U
                prog.rows.append(row)
                prog.samples, prog.chunks_done = [], 0
                prog.k += 1
                if prog.k < len(setup.velocities) and cfg.protocol.mode == "independent":
                    state = setup.start_state(deposited, setup.velocities[prog.k])
                self.recorder.set_summary(as_arrays(prog.rows))
                self.recorder.write(self.ctx.folder.results)    # a stop loses no finished U
                self._save_sweep(deposited, state, prog)
        return state, prog

    def _snapshot(self, state, U) -> None:
        sc = self.setup.scene
        self.recorder.add_particle_snapshot(float(state.time), U, "fluidization", state.dem,
                                            sc.params, gas_force=np.asarray(state.gas_force))
        self.recorder.add_gas_snapshot(float(state.time), U, np.asarray(state.eps_c), state.gas,
                                       self.setup.grid)

    def _static_attrs(self) -> dict:
        s, cfg = self.setup, self.cfg
        return dict(static_attrs(cfg, s.scene), rho_g=cfg.gas.rho_g, mu_g=cfg.gas.mu_g,
                    dt_gas=s.dt_gas, n_sub=s.n_sub, grid_cells=np.asarray(s.grid.shape),
                    gas_head=s.gas_head)

    def _finish(self, prog: SweepProgress) -> dict:
        """Summary over the sweep: U_mf, plateau, dP*, H/H_mf, Ergun line, warnings."""
        s, cfg, rec = self.setup, self.cfg, self.recorder
        summ = as_arrays(prog.rows)
        U, dp = summ["U"], summ["pressure_drop"]
        Lx, Ly, Lz = s.scene.model.domain.lengths
        n_s = s.scene.model.n_spheres
        W = float(analysis.bed_weight_per_area(n_s, s.m_s, s.g, Lx * Lz, rho_g=cfg.gas.rho_g,
                                               rho_f=cfg.material.rho))
        U_mf, plateau, method = find_umf(U, dp, W)
        d = sphere_diameter(cfg)
        eps0, H0 = self.bed_info["porosity"], self.bed_info["bed_height"]
        ergun = packed_bed_ergun(U, eps0, H0, d, s.scene.model.n_per_fibre, cfg.gas.rho_g,
                                 cfg.gas.mu_g)
        cols, H_mf = sweep_columns(summ, U_mf=U_mf, plateau=plateau, n_spheres=n_s,
                                   sphere_diameter=d, area_xz=Lx * Lz, ergun=ergun)
        summ.update(cols)
        rec.set_summary(summ)
        rec.set_group("forces", {"Fgf_over_Gf": np.stack([r["fgf_per_fibre"] for r in prog.rows])})
        rec.set_group("orientation", {
            "theta_pdf": np.stack([r["theta_pdf"] for r in prog.rows]),
            "theta_edges": np.linspace(0.0, 90.0, THETA_BINS + 1)})
        warnings = outlet_warnings(U, summ["outlet_fraction"], summ["bed_height"], Ly)
        for w in warnings:
            self.ctx.say(f"warning: {w}")
        rec.set_attrs(dict(U_mf=U_mf, U_mf_method=method, dP_plateau=plateau, H_mf=H_mf,
                           bed_weight_per_area=W, porosity_initial=eps0,
                           warnings="\n".join(warnings)))
        return summ | {"U_mf": U_mf, "dP_plateau": plateau, "bed_weight_per_area": W,
                       "warnings": warnings}
