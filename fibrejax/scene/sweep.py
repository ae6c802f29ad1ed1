"""The fluidization job: deposit, sweep U, analyse, write results (the README's main job).

Host loop over compiled chunks of ``output.series_interval`` simulated time.
Nothing inside a chunk talks to the host; between chunks the bed is sampled
(scene/fluidize.py), snapshots are taken at ``output.snapshot_interval``, NaN or
runaway energy stops the run, and a checkpoint is written every
``output.checkpoint_interval`` wall-clock seconds (atomically). Ctrl-C writes a
checkpoint before it exits; ``--resume`` continues from it and reproduces the
uninterrupted run exactly (same chunks, same order).
"""
from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import signal
import threading
import time

import jax
import jax.numpy as jnp
import numpy as np

from .. import analysis
from ..cfd import pressure_drop as gas_pressure_drop
from ..config import Config, to_toml
from ..coupling.step import init_coupled
from ..coupling.system import make_coupled_system
from ..runner import CoupledProgram, advance
from ..dem import system as dem
from ..errors import ConfigError, SimulationError
from ..io import checkpoint as ckpt
from ..io.results import ResultsRecorder
from .build import build_scene, sphere_diameter
from .fluidize import THETA_BINS, Sample, sample_bed, summarize_window
from .gasbuild import (drag_params_from_config, gas_dt_and_substeps, gas_params_from_config,
                       grid_from_config)
from .protocols import deposit

CHECKPOINT = "checkpoint.h5"
RESULTS = "results.h5"
# A bed whose kinetic energy per sphere exceeds this many times m_s g L_y has blown up.
RUNAWAY_FACTOR = 100.0
# A fluidized small bed's pressure drop fluctuates by several percent around its weight
# (a few bubbles at a time); points within 10 % of the bed weight count as the plateau.
PLATEAU_TOL = 0.10


@dataclasses.dataclass
class Progress:
    """Where a sweep stands (what a checkpoint stores besides the states)."""

    k: int = 0                 # index of the current U
    chunks_done: int = 0       # chunks done in the current hold
    next_snapshot: float = 0.0  # simulated time of the next snapshot
    samples: list = dataclasses.field(default_factory=list)   # Samples of the current hold
    rows: list = dataclasses.field(default_factory=list)      # finished summary rows


def _samples_to_arrays(samples):
    if not samples:
        return {}
    keys = [f.name for f in dataclasses.fields(Sample)]
    return {k: np.stack([np.asarray(getattr(s, k)) for s in samples]) for k in keys}


def _samples_from_arrays(arrs):
    if not arrs:
        return []
    n = len(arrs["time"])
    return [Sample(**{k: (arrs[k][i] if arrs[k].ndim > 1 else float(arrs[k][i])) for k in arrs})
            for i in range(n)]


SERIES = ("time", "U", "pressure_drop", "bed_height", "kinetic_energy", "potential_energy",
          "vertical_fraction", "S_mean")


def _append_series(recorder, s: Sample):
    data = {k: np.array([getattr(s, k)]) for k in SERIES}
    data["fibre_height"] = np.asarray(s.fibre_height)[None, :]
    recorder.add_timeseries(data)


class FluidizationRun:
    """Everything a sweep needs, built once from the config."""

    def __init__(self, cfg: Config, out_dir: str, progress=None):
        self.cfg, self.out_dir, self.progress = cfg, out_dir, progress
        self.scene = build_scene(cfg)
        d = sphere_diameter(cfg)
        self.grid = grid_from_config(cfg, d)
        self.gas_params = gas_params_from_config(cfg)
        self.drag_params = drag_params_from_config(cfg)
        self.dt_gas, self.n_sub = gas_dt_and_substeps(cfg, self.grid, self.gas_params, self.scene.dt)
        self.csys = make_coupled_system(self.scene.system, self.grid, drag=cfg.drag.law,
                                        kernel=cfg.gas.kernel, n_sub=self.n_sub,
                                        frozen_bed=cfg.gas.frozen_bed)
        self.steps_per_chunk = max(1, int(round(cfg.output.series_interval / self.dt_gas)))
        self.chunk_time = self.steps_per_chunk * self.dt_gas
        self.chunks_per_hold = max(2, int(math.ceil(cfg.protocol.hold_time / self.chunk_time)))
        self.velocities = list(cfg.protocol.velocities)
        p = self.scene.params
        self.m_s, self.J_s = float(p.sphere_mass), float(p.sphere_inertia)
        self.g = cfg.domain.gravity
        Lx, Ly, Lz = self.scene.model.domain.lengths
        self.gas_head = float(analysis.gas_hydrostatic_head(cfg.gas.rho_g, self.g, Ly))
        self.runaway = RUNAWAY_FACTOR * self.m_s * self.g * Ly * self.scene.model.n_spheres

    # -- states ------------------------------------------------------------------------------
    def gas_params_at(self, U):
        return self.gas_params.replace(U_in=jnp.asarray(U, self.gas_params.U_in.dtype))

    def start_state(self, dem_state, U):
        return init_coupled(dem_state, self.csys, self.scene.params, self.gas_params_at(U),
                            self.drag_params)

    def run_chunk(self, state, U):
        n = self.steps_per_chunk
        program = CoupledProgram.create(self.csys, self.scene.params, self.gas_params_at(U),
                                        self.drag_params, self.dt_gas)
        return advance(program, state, n, chunk=n).state

    def sample(self, state, U) -> Sample:
        sph = state.dem.spheres
        dp = float(gas_pressure_drop(state.gas, self.grid)) - self.gas_head
        return sample_bed(float(state.time), U, dp, sph.x, sph.v, sph.w, state.gas_force,
                          self.m_s, self.J_s, self.g, self.scene.model.n_per_fibre)

    def check(self, state, U, s: Sample):
        x = np.asarray(state.dem.spheres.x)
        bad_gas = not all(np.isfinite(np.asarray(a)).all() for a in
                          (state.gas.u, state.gas.v, state.gas.w, state.gas.p))
        if not np.isfinite(x).all() or bad_gas:
            where = "gas field" if bad_gas else f"sphere {int(np.argmax(~np.isfinite(x).all(-1).ravel()))}"
            raise SimulationError(f"non-finite state at t = {s.time:.4g} s, U = {U} m/s ({where}); "
                                  "the last good checkpoint is kept. Reduce gas.cfl or dem.dt_fraction.")
        if not s.kinetic_energy < self.runaway:
            raise SimulationError(f"runaway kinetic energy {s.kinetic_energy:.3g} J at t = {s.time:.4g} s, "
                                  f"U = {U} m/s (limit {self.runaway:.3g} J); the last good checkpoint is kept")


def _summary_rows_to_arrays(rows):
    keys = [k for k in rows[0] if k not in ("fgf_per_fibre", "theta_pdf")]
    return {k: np.array([r[k] for r in rows], dtype=float) for k in keys}


def find_umf(U, dp, W):
    """U_mf (m/s), plateau level (Pa) and a description of the method.

    The plateau points are those within PLATEAU_TOL of the buoyant bed weight per area W.
    The sweep is cut after its last plateau point (above it a small bed may slug or lift as a
    plug, and its mean drop falls below W), then U_mf is where an Ergun-shaped fit of the
    rising packed branch meets the plateau (analysis.minimum_fluidization_velocity).
    """
    on = np.abs(dp / W - 1.0) < PLATEAU_TOL
    if not on.any():
        return math.nan, W, (f"not found: no velocity has a pressure drop within "
                             f"{PLATEAU_TOL:.0%} of the bed weight {W:.4g} Pa")
    last = int(np.max(np.nonzero(on)[0]))
    Uc, dpc = U[:last + 1], dp[:last + 1]
    plateau = float(np.mean(dp[on]))
    try:
        U_mf = float(analysis.minimum_fluidization_velocity(
            Uc, dpc, reference=W, rel_tol=PLATEAU_TOL, min_plateau_points=1))
    except ValueError as e:
        return math.nan, plateau, f"not found: {e}"
    return U_mf, plateau, ("intersection of an Ergun-shaped (aU + bU^2) least-squares fit of the "
                           "rising packed branch with the bed weight; plateau = mean of the points "
                           f"within {PLATEAU_TOL:.0%} of the bed weight")


def finish(run: FluidizationRun, prog: Progress, recorder: ResultsRecorder, dep_info: dict) -> dict:
    """Summary over the sweep: U_mf, plateau, dP*, H/H_mf, Ergun line; write results."""
    cfg = run.cfg
    rows = prog.rows
    summ = _summary_rows_to_arrays(rows)
    U, dp = summ["U"], summ["pressure_drop"]
    Lx, Ly, Lz = run.scene.model.domain.lengths
    W = float(analysis.bed_weight_per_area(run.scene.model.n_spheres, run.m_s, run.g, Lx * Lz,
                                           rho_g=cfg.gas.rho_g, rho_f=cfg.material.rho))
    U_mf, plateau, method = find_umf(U, dp, W)
    H_mf = float(np.interp(U_mf, U, summ["bed_height"])) if math.isfinite(U_mf) else math.nan
    d = sphere_diameter(cfg)
    n = run.scene.model.n_per_fibre
    eps0, H0 = dep_info["porosity"], dep_info["bed_height"]
    d_v = d * n ** (1.0 / 3.0)
    ergun = np.asarray(analysis.ergun_pressure_gradient(U, eps0, d_v, cfg.gas.rho_g,
                                                        cfg.gas.mu_g,
                                                        analysis.chain_sphericity(n))) * H0
    n_s = run.scene.model.n_spheres
    V_s = 4.0 / 3.0 * math.pi * (d / 2.0) ** 3
    summ.update(porosity=1.0 - n_s * V_s / (Lx * Lz * summ["bed_height"]))   # with eq 4.1's H
    summ.update(dP_star=dp / plateau, H_over_Hmf=summ["bed_height"] / H_mf,
                U_over_Umf=U / U_mf, ergun_pressure_drop=ergun)
    recorder.set_summary(summ)
    recorder.set_group("forces", {"Fgf_over_Gf": np.stack([r["fgf_per_fibre"] for r in rows])})
    recorder.set_group("orientation", {
        "theta_pdf": np.stack([r["theta_pdf"] for r in rows]),
        "theta_edges": np.linspace(0.0, 90.0, THETA_BINS + 1)})
    recorder.set_attrs(dict(U_mf=U_mf, U_mf_method=method, dP_plateau=plateau, H_mf=H_mf,
                            bed_weight_per_area=W, porosity_initial=eps0, gas_head=run.gas_head))
    return summ | {"U_mf": U_mf, "dP_plateau": plateau, "bed_weight_per_area": W}


@contextlib.contextmanager
def deferred_interrupt():
    """Turn Ctrl-C (SIGINT) into a flag that the sweep checks between chunks.

    The chunk in flight finishes, the sweep's bookkeeping stays consistent, a checkpoint
    is written and KeyboardInterrupt is raised then. Outside the main thread (where
    signal handlers cannot be installed) Ctrl-C behaves as usual.
    """
    flag = {"set": False}
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return

    def handler(signum, frame):
        flag["set"] = True

    old = signal.signal(signal.SIGINT, handler)
    try:
        yield flag
    finally:
        signal.signal(signal.SIGINT, old)


def run_fluidization_job(cfg: Config, out_dir: str, progress=None, resume: bool = False) -> dict:
    with deferred_interrupt() as interrupted:
        return _run_fluidization_job(cfg, out_dir, progress, resume, interrupted)


def _run_fluidization_job(cfg, out_dir, progress, resume, interrupted) -> dict:
    t_wall = time.perf_counter()
    run = FluidizationRun(cfg, out_dir, progress)
    os.makedirs(out_dir, exist_ok=True)
    ck_path = os.path.join(out_dir, CHECKPOINT)
    res_path = os.path.join(out_dir, RESULTS)
    recorder = ResultsRecorder()
    recorder.set_attrs(_static_attrs(run))
    prog = Progress()
    if resume:
        if not os.path.exists(ck_path):
            raise ConfigError("--resume", f"no checkpoint at {ck_path}")
        deposited, state, prog, dep_info, recorder = _load(run, ck_path)
    else:
        bar = progress("deposition") if progress else None
        sc = run.scene
        res = deposit(sc.state, sc.system, sc.params, sc.dt, cfg.deposition.time,
                      cfg.deposition.settle_velocity, chunk_steps=cfg.dem.chunk_steps,
                      progress=(lambda a, b, s: bar(a, b)) if bar else None)
        if bar:
            bar(1.0, 1.0)
        deposited = res.state
        x = np.asarray(deposited.spheres.x)
        Lx, Ly, Lz = sc.model.domain.lengths
        H0 = float(analysis.bed_height(x))
        dep_info = dict(bed_height=H0, porosity=float(analysis.bed_porosity(
            x, float(sc.params.radius), Lx * Lz, H0)), settled=int(res.settled))
        recorder.set_group("deposition", dict(time=res.times, kinetic_energy=res.kinetic,
                                              potential_energy=res.potential,
                                              bond_elastic_energy=res.bond_elastic),
                           attrs=dep_info)
        recorder.add_particle_snapshot(float(deposited.time), 0.0, "deposition", deposited, sc.params)
        state = run.start_state(deposited, run.velocities[0])
        prog.next_snapshot = float(state.time)
        _save(run, ck_path, deposited, state, prog, dep_info, recorder)   # the first good state
    last_ck = time.perf_counter()
    total_chunks = len(run.velocities) * run.chunks_per_hold
    bar = progress("fluidization") if progress else None
    try:
        while prog.k < len(run.velocities):
            U = run.velocities[prog.k]
            while prog.chunks_done < run.chunks_per_hold:
                state = run.run_chunk(state, U)
                s = run.sample(state, U)
                run.check(state, U, s)
                prog.samples.append(s)
                _append_series(recorder, s)
                prog.chunks_done += 1
                if s.time >= prog.next_snapshot - 1e-12:
                    _snapshot(run, recorder, state, U)
                    prog.next_snapshot += cfg.output.snapshot_interval
                if bar:
                    bar(prog.k * run.chunks_per_hold + prog.chunks_done, total_chunks)
                if interrupted["set"]:
                    raise KeyboardInterrupt
                if time.perf_counter() - last_ck > cfg.output.checkpoint_interval:
                    _save(run, ck_path, deposited, state, prog, dep_info, recorder)
                    last_ck = time.perf_counter()
            t_end = prog.samples[-1].time
            row = summarize_window(prog.samples, t_end - cfg.protocol.average_time, t_end)
            row["U"] = U
            prog.rows.append(row)
            prog.samples = []
            prog.chunks_done = 0
            prog.k += 1
            if prog.k < len(run.velocities) and cfg.protocol.mode == "independent":
                state = run.start_state(deposited, run.velocities[prog.k])
            _write_partial(run, recorder, prog, dep_info, res_path)
            _save(run, ck_path, deposited, state, prog, dep_info, recorder)
            last_ck = time.perf_counter()
    except KeyboardInterrupt:
        _save(run, ck_path, deposited, state, prog, dep_info, recorder)
        print(f"\nfibrejax: interrupted; checkpoint saved to {ck_path} (continue with --resume)")
        raise
    summary = finish(run, prog, recorder, dep_info)
    recorder.write(res_path)
    from ..plots import plot_all, summary_table
    pngs = plot_all(res_path, out_dir)
    print(summary_table(res_path))
    print(f"wall time {time.perf_counter() - t_wall:.1f} s; wrote {res_path}, "
          f"{os.path.splitext(res_path)[0]}.xdmf and {len(pngs)} plots in {out_dir}")
    return summary


def _snapshot(run, recorder, state, U):
    sc = run.scene
    recorder.add_particle_snapshot(float(state.time), U, "fluidization", state.dem, sc.params,
                                   gas_force=np.asarray(state.gas_force))
    recorder.add_gas_snapshot(float(state.time), U, np.asarray(state.eps_c), state.gas, run.grid)


def _static_attrs(run):
    cfg = run.cfg
    return dict(config=to_toml(cfg), box=np.asarray(run.scene.model.domain.lengths),
                gravity=np.asarray(run.scene.params.gravity), sphere_diameter=sphere_diameter(cfg),
                n_fibres=run.scene.model.n_fibres, spheres_per_fibre=run.scene.model.n_per_fibre,
                rho_g=cfg.gas.rho_g, mu_g=cfg.gas.mu_g, rho_f=cfg.material.rho,
                dt_dem=run.scene.dt, dt_gas=run.dt_gas, n_sub=run.n_sub,
                grid_cells=np.asarray(run.grid.shape))


def _write_partial(run, recorder, prog, dep_info, path):
    """results.h5 with the velocities finished so far (atomic), so a stop loses nothing done."""
    recorder.set_summary(_summary_rows_to_arrays(prog.rows))
    recorder.write(path)


def _save(run, path, deposited, state, prog, dep_info, recorder):
    """Checkpoint: both states as pytree leaves; progress, summary rows, samples and the
    recorder's content as metadata (written atomically by save_checkpoint)."""
    meta = dict(config=to_toml(run.cfg), k=prog.k, chunks_done=prog.chunks_done,
                next_snapshot=prog.next_snapshot, dep_info=dep_info,
                capacity={"deposited": list(dem.table_capacity(deposited)),
                          "state": list(dem.table_capacity(state.dem))},
                rows=[{k: np.asarray(v) for k, v in r.items()} for r in prog.rows],
                samples=_samples_to_arrays(prog.samples),
                recorder=recorder.to_state_dict())
    ckpt.save_checkpoint(path, {"deposited": deposited, "state": state}, meta)


def _load(run, path):
    meta = ckpt.read_checkpoint_meta(path)
    if meta["config"] != to_toml(run.cfg):
        raise ConfigError("--resume", "the checkpoint was written with a different config; "
                                      "resume with the same config and --set values")
    # templates with the checkpoint's neighbour-table sizes (static fields of the tree)
    cap = meta["capacity"]
    base = run.scene.state
    dep_t = dem.with_table_capacity(base, *cap["deposited"])
    st_t = run.start_state(dem.with_table_capacity(base, *cap["state"]), run.velocities[0])
    tree = ckpt.load_checkpoint(path, like={"deposited": dep_t, "state": st_t})
    prog = Progress(k=int(meta["k"]), chunks_done=int(meta["chunks_done"]),
                    next_snapshot=float(meta["next_snapshot"]))
    prog.rows = [{k: (v if np.ndim(v) else float(v)) for k, v in r.items()} for r in meta["rows"]]
    prog.samples = _samples_from_arrays(meta["samples"])
    recorder = ResultsRecorder.from_state_dict(meta["recorder"])
    return tree["deposited"], tree["state"], prog, meta["dep_info"], recorder
