"""Samples of a fluidizing bed and their window means (host numpy, SI units).

:func:`sample_bed` reads everything the per-velocity summary needs from one
saved state: pressure drop, bed height (eq 4.1), energies, orientation and its
vertical fraction, deformation S (eqs 5.1-5.2), fibre heights (for the mixing
rate, eq 4.2), gas-fibre forces F_gf/G_f, and whether the bed touches the top
of the box. :func:`summarize_window` averages the samples of one hold's window
into a summary row.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from .bed import bed_height
from .deformation import mean_deformation_parameter
from .energy import gravitational_potential_energy, kinetic_energy
from .forces import fibre_resultant
from .geometry import fibre_centres
from .mixing import mean_mixing_rate
from .orientation import (THETA_RANGES, orientation_angles, orientation_fractions,
                          orientation_pdf, vertical_fraction)
from .timeseries import dominant_period

# A sphere whose centre is within this many radii of the top of the box touches the top
# wall (1.0) or nearly: the bed has reached the outlet.
OUTLET_REACH = 1.5


@dataclasses.dataclass
class Sample:
    """Host-side samples of one chunk: its end state, and time means over its gas steps.

    The pressures, the inlet momentum flux and the wall forces are means over every gas
    step of the chunk (the job records them after each step); the rest is the state at
    the chunk's end.
    """

    time: float
    U: float
    pressure_drop: float       # Pa, bed part (inlet plane - outlet - gas head), chunk mean
    bed_height: float          # m, eq 4.1
    kinetic_energy: float      # J
    potential_energy: float    # J
    vertical_fraction: float   # 1
    S_mean: float              # 1
    fibre_height: np.ndarray   # [F] m
    fgf_over_gf: np.ndarray    # [F] |F_res| / G_f
    theta: np.ndarray          # [F] deg, orientation to the flow (NaN for spheres)
    at_outlet: float = 0.0     # 1 if a sphere reaches the top of the box (the outlet), else 0
    pressure_drop_plenum: float = math.nan  # Pa, plenum - outlet - gas head, chunk mean
    inlet_momentum_flux: float = math.nan   # Pa, rho_g U^2 <1/eps_in - 1>, chunk mean
    bottom_wall_force: float = math.nan     # N, y force of the spheres on the bottom wall
    top_wall_force: float = math.nan        # N, y force of the spheres on the top wall
    bed_momentum: float = math.nan          # kg m/s, sum of m v_y at the chunk end
    theta_fraction: np.ndarray | None = None  # [6] fractions of fibres in THETA_RANGES (fig 8b)

# the chunk means a job hands to sample_bed (``budget``)
BUDGET_KEYS = ("pressure_drop_plenum", "inlet_momentum_flux", "bottom_wall_force",
               "top_wall_force")


def touches_top(x, radius: float, height: float) -> bool:
    """Whether a sphere centre lies within OUTLET_REACH radii of the top y = height (m)."""
    return bool(np.max(np.asarray(x)[..., 1]) > height - OUTLET_REACH * radius)


def sample_bed(time, U, dp_bed, x, v, w, gas_force, m_s, J_s, g, n_per_fibre,
               radius=None, box_height=None, budget=None) -> Sample:
    """Everything the summary needs from one saved state (host numpy).

    With ``radius`` and ``box_height`` (m), ``at_outlet`` flags a bed that reaches the top.
    ``budget``: the chunk's time means of BUDGET_KEYS (floats; missing ones stay NaN).
    """
    x = np.asarray(x)
    budget = {k: float(budget[k]) for k in BUDGET_KEYS if k in budget} if budget else {}
    ke = float(kinetic_energy(np.asarray(v), np.asarray(w), m_s, J_s))
    pe = float(gravitational_potential_energy(x, m_s, np.array([0.0, -g, 0.0])))
    centres = np.asarray(fibre_centres(x))
    if n_per_fibre > 1:
        theta = np.asarray(orientation_angles(x))
        vf = float(vertical_fraction(theta))
        fractions = np.asarray(orientation_fractions(theta))
        S = float(mean_deformation_parameter(x))
    else:
        theta = np.full(x.shape[0], np.nan)
        vf, S = math.nan, 0.0
        fractions = np.full(len(THETA_RANGES) - 1, np.nan)
    F_res, _ = fibre_resultant(np.asarray(gas_force), x)
    G_f = n_per_fibre * m_s * g
    ratio = np.linalg.norm(np.asarray(F_res), axis=-1) / G_f
    top = float(touches_top(x, radius, box_height)) if radius is not None else 0.0
    return Sample(time=float(time), U=float(U), pressure_drop=float(dp_bed),
                  bed_height=float(bed_height(x)), kinetic_energy=ke, potential_energy=pe,
                  vertical_fraction=vf, S_mean=S, fibre_height=centres[:, 1], fgf_over_gf=ratio,
                  theta=theta, at_outlet=top, theta_fraction=fractions,
                  bed_momentum=float(m_s * np.sum(np.asarray(v)[..., 1])), **budget)


THETA_BINS = 18  # 5-degree bins over [0, 90]


def summarize_window(samples: list[Sample], t_start: float, t_end: float) -> dict:
    """Window means of one hold (t_start <= t <= t_end).

    Besides the means: the standard deviations of the two pressure drops, the walls'
    support -(F_bottom + F_top) (N, upward force of the walls on the bed) and the rate of
    change of the bed's vertical momentum over the span the window's chunk means cover,
    (P_end - P_start) / T (N), the storage term of the momentum budget.
    """
    idx = [i for i, s in enumerate(samples) if t_start - 1e-12 <= s.time <= t_end + 1e-12]
    if len(idx) < 2:
        idx = list(range(max(0, len(samples) - 2), len(samples)))
    sel = [samples[i] for i in idx]
    arr = lambda k: np.array([getattr(s, k) for s in sel])
    t = arr("time")
    heights = np.stack([s.fibre_height for s in sel])
    row = dict(
        pressure_drop=float(np.mean(arr("pressure_drop"))),
        pressure_drop_std=float(np.std(arr("pressure_drop"))),
        bed_height=float(np.mean(arr("bed_height"))),
        vertical_fraction=float(np.nanmean(arr("vertical_fraction"))) if np.isfinite(arr("vertical_fraction")).any() else math.nan,
        S_mean=float(np.mean(arr("S_mean"))),
        kinetic_energy=float(np.mean(arr("kinetic_energy"))),
        potential_energy=float(np.mean(arr("potential_energy"))),
        Fgf_over_Gf_mean=float(np.mean([s.fgf_over_gf.mean() for s in sel])),
        outlet_fraction=float(np.mean(arr("at_outlet"))),
        t_start=float(t[0]), t_end=float(t[-1]),
        pressure_drop_plenum=float(np.mean(arr("pressure_drop_plenum"))),
        pressure_drop_plenum_std=float(np.std(arr("pressure_drop_plenum"))),
        inlet_momentum_flux=float(np.mean(arr("inlet_momentum_flux"))),
        bottom_wall_force=float(np.mean(arr("bottom_wall_force"))),
        top_wall_force=float(np.mean(arr("top_wall_force"))),
    )
    row["wall_support"] = -(row["bottom_wall_force"] + row["top_wall_force"])
    # the chunk means cover the chunks that END in the window: from the end of the chunk
    # before the window's first (its state is where they start) to the window's end
    first = samples[idx[0] - 1] if idx[0] > 0 else sel[0]
    span = sel[-1].time - first.time
    row["bed_momentum_rate"] = (float((sel[-1].bed_momentum - first.bed_momentum) / span)
                                if span > 0 else math.nan)
    try:
        row["mixing_rate"] = float(mean_mixing_rate(t, heights))
    except ValueError:
        row["mixing_rate"] = math.nan
    try:
        row["energy_period"] = float(dominant_period(t, arr("potential_energy")))
    except ValueError:
        row["energy_period"] = math.nan
    row["fgf_per_fibre"] = np.mean([s.fgf_over_gf for s in sel], axis=0)
    theta = np.concatenate([s.theta for s in sel])
    if np.isfinite(theta).all() and theta.size:
        pdf, _ = orientation_pdf(theta, bins=THETA_BINS)
        row["theta_pdf"] = np.asarray(pdf)
    else:
        row["theta_pdf"] = np.full(THETA_BINS, np.nan)
    return row
