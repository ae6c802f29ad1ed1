"""A run's small, versionable summary: what a study keeps of a results.h5 (a few kB of JSON).

``summarize(results_path, unit)`` reads a fluidization run's results.h5, finished or
partial, and returns a plain dict:

- ``status``: "complete" (every velocity held and the sweep's summary written) or
  "partial" (the velocities finished so far);
- ``unit``: the study unit (id, case, preset, seed, config, overrides);
- ``scalars``: U_mf (m/s), dP_plateau and bed_weight_per_area (Pa), plateau_deviation,
  H_mf (m), porosity_initial, the deposition's bed height (m) and porosity, the run's
  steps (dt_dem, dt_gas, n_sub), its size (fibres, spheres per fibre, gas cells) and the
  fidelity knobs with their sources;
- ``per_U``: one list per /summary column (U, pressure drops, dP*, bed height, H/H_mf,
  vertical fraction, mixing rate, S_mean, porosity, energies, the momentum budget,
  wall_time ...), NaN written as null;
- ``pdfs``: the orientation pdf per U (/orientation/theta_pdf) and its bin edges (deg);
  the pdf per U of each fibre's gas force over its weight (/forces/Fgf_over_Gf, figs 10
  and 17), 0-4 in 80 bins;
- ``cost``: wall seconds of the deposition and of each finished hold, simulated seconds,
  wall seconds per simulated second of the sweep, and the peak memory when known; for a
  member of a batched run (``members_in_run`` > 1), these are the whole run's, shared by
  its members;
- ``profiles``: per U, the gas pressure (Pa) and porosity averaged over each horizontal
  plane of cells and over the gas snapshots of the hold's averaging window, with the cell
  centres' heights ``y_m`` (m): the pressure's path through the bed (:func:`gas_profiles`);
- ``series`` (only when asked: the short runs held at multiples of U_mf): each hold's time
  series at the run's own sampling, for the figures of time evolutions (8b, 11, 13): time
  from the hold's start (s), the fibres' kinetic and potential energy (J), the plenum
  pressure drop (Pa), the bed height (m), the fraction of fibres within 45 deg of the flow
  the mixing rate of eq 4.2 between consecutive samples (% per s), 5 significant digits, and
  the fractions of fibres in each 15 deg range of theta (fig 8b, 4 digits, where recorded);
  and the hold's last ``SNAPSHOTS_PER_HOLD`` particle snapshots as fibre maps for fig 9
  (:func:`fibre_maps`: each fibre's centre seen from the front and its gas force over its
  weight).

The JSON is indented, with each list of numbers on one line (a few hundred kB at most).

Figures are made from these dicts alone (fibrejax.studies.report).
"""
from __future__ import annotations

import json
import math
import re

import numpy as np

FORMAT = "fibrejax-study-summary/1"
FGF_MAX, FGF_BINS = 4.0, 80   # F_gf / G_f histogram: 0-4 in steps of 0.05 (larger values in the last bin)
SCALARS = ("U_mf", "U_mf_method", "dP_plateau", "bed_weight_per_area", "plateau_deviation",
           "H_mf", "porosity_initial", "dt_dem", "dt_gas", "n_sub", "n_fibres",
           "spheres_per_fibre", "sphere_diameter", "rho_g", "mu_g", "rho_f", "gas_head",
           "warnings", "fibrejax_version", "records_from_hold")


def _plain(v):
    """JSON-ready: numpy scalars and arrays as Python numbers and lists, NaN / inf as None."""
    if isinstance(v, (bytes, np.bytes_)):
        return v.decode()
    if isinstance(v, np.ndarray):
        return [_plain(x) for x in v.tolist()] if v.ndim else _plain(v.item())
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, (np.floating, float)):
        return float(v) if math.isfinite(float(v)) else None
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


SERIES = ("kinetic_energy", "potential_energy", "pressure_drop_plenum", "bed_height",
          "vertical_fraction")


def _rounded(a, digits: int = 5) -> list:
    """``a`` as a list of floats of ``digits`` significant digits (NaN as None)."""
    return [_plain(float(f"{x:.{digits}g}")) for x in np.asarray(a, dtype=float).tolist()]


def hold_series(timeseries: dict, t_end) -> list[dict]:
    """The time series of each hold of a sweep (the module docstring's ``series``).

    Hold k spans (t_end[k-1], t_end[k]] of the run's clock (the first from the run's start);
    its time is given from the hold's start. The mixing rate is eq 4.2 between consecutive
    samples (:func:`fibrejax.analysis.mixing.mixing_rate_series`, lag 1), at the earlier one.
    """
    from ..analysis.mixing import mixing_rate_series
    from ..analysis.orientation import THETA_RANGES
    t = np.asarray(timeseries["time"], dtype=float)
    U = np.asarray(timeseries["U"], dtype=float)
    heights = timeseries.get("fibre_height")
    out, start = [], -np.inf
    for end in np.atleast_1d(np.asarray(t_end, dtype=float)):
        k = (t > start) & (t <= end)
        if k.sum() < 2:
            start = end
            continue
        t0 = start if np.isfinite(start) else 0.0
        rec = dict(U=_plain(float(np.median(U[k]))), time=_rounded(t[k] - t0))
        rec.update({name: _rounded(np.asarray(timeseries[name])[k]) for name in SERIES
                    if name in timeseries})
        if "theta_fraction" in timeseries:
            # fig 8b: the fractions of fibres in each range of THETA_RANGES, one row a sample
            rec["theta_fraction"] = [_rounded(row, 4) for row in
                                     np.asarray(timeseries["theta_fraction"])[k]]
            rec["theta_fraction_labels"] = [f"{a:g}-{b:g} deg" for a, b in
                                            zip(THETA_RANGES[:-1], THETA_RANGES[1:])]
        if heights is not None:
            _, _, r = mixing_rate_series(t[k], np.asarray(heights)[k])
            rec["mixing_rate"] = _rounded(r)
        out.append(rec)
        start = end
    return out


def gas_profiles(gas: list, per_U: dict) -> dict | None:
    """The summary's ``profiles``: for each finished U, the x-z plane means of the gas
    pressure p (Pa) and porosity eps of the gas snapshots inside its averaging window
    [t_start, t_end] (its last snapshot where none is), 5 significant digits; ``y_m`` the
    cell centres' heights (m). None without gas snapshots."""
    if not gas or "U" not in per_U:
        return None
    y_axis = 1                            # arrays [nz, ny, nx]; origin, spacing (x, y, z)
    a = gas[0]["attrs"]
    ny = np.shape(gas[0]["pressure"])[y_axis]
    y = float(np.asarray(a["origin"])[1]) + float(np.asarray(a["spacing"])[1]) * np.arange(ny)
    U_s = np.array([float(s["attrs"]["U"]) for s in gas])
    t_s = np.array([float(s["attrs"]["time"]) for s in gas])
    t0 = per_U.get("t_start") or [None] * len(per_U["U"])
    t1 = per_U.get("t_end") or [None] * len(per_U["U"])
    out = dict(y_m=_rounded(y), U=[], pressure=[], porosity=[])
    for u, lo, hi in zip(per_U["U"], t0, t1):
        mine = np.flatnonzero(np.isclose(U_s, u, rtol=1e-9, atol=1e-12))
        if not mine.size:
            continue
        inside = mine[(t_s[mine] >= (lo if lo is not None else -np.inf))
                      & (t_s[mine] <= (hi if hi is not None else np.inf))]
        use = inside if inside.size else mine[-1:]
        plane = lambda name: np.mean([np.asarray(gas[i][name], float).mean(axis=(0, 2))
                                      for i in use], axis=0)
        out["U"].append(_plain(u))
        out["pressure"].append(_rounded(plane("pressure")))
        out["porosity"].append(_rounded(plane("porosity")))
    return out if out["U"] else None


SNAPSHOTS_PER_HOLD = 3


def fibre_map(snapshot: dict, gravity: float, box) -> dict:
    """One particle snapshot as the fibre map of fig 9: each fibre's centre seen from the
    front and |F_res| / G_f, eq 2.13's gas force summed over the fibre (fig 2b) over its
    weight G_f = g sum m_j, as analysis.sampling does for the pdfs of figs 10 and 17.

    The front view projects along the shallower horizontal axis of the box (Lx, Ly, Lz)
    (m): ``h_mm`` along the other one, the centre put back into the periodic box (the
    snapshot's positions are unwrapped), ``y_mm`` the height (mm).
    """
    from ..analysis.forces import fibre_resultant, normalized_gas_fibre_force
    fid = np.asarray(snapshot["fibre_id"])
    order = np.argsort(fid, kind="stable")
    F = int(fid.max()) + 1
    n = fid.size // F
    if n * F != fid.size or not np.array_equal(np.bincount(fid, minlength=F), np.full(F, n)):
        raise ValueError("fibre_map: fibres of unequal sphere counts in a snapshot")
    x = np.asarray(snapshot["position"], float)[order].reshape(F, n, 3)
    f = np.asarray(snapshot["gas_force"], float)[order].reshape(F, n, 3)
    m = np.asarray(snapshot["mass"], float)[order].reshape(F, n).sum(axis=1)
    F_res, _ = fibre_resultant(f, x)
    ratio = np.asarray(normalized_gas_fibre_force(F_res, gravity * m))
    c = x.mean(axis=1)
    axis = 0 if box[0] >= box[2] else 2
    return dict(axis="xz"[axis // 2], h_mm=_rounded(1e3 * np.mod(c[:, axis], box[axis]), 4),
                y_mm=_rounded(1e3 * c[:, 1], 4), fgf_over_gf=_rounded(ratio, 3))


def fibre_maps(particles: list, t_end, gravity: float, box,
               per_hold: int = SNAPSHOTS_PER_HOLD):
    """Per hold (as :func:`hold_series` splits them), the fibre maps of its last
    ``per_hold`` fluidization snapshots, each with ``time`` from the hold's start (s)."""
    snaps = [p for p in particles if p["attrs"].get("phase") == "fluidization"]
    times = np.array([float(p["attrs"]["time"]) for p in snaps])
    out, start = [], -np.inf
    for end in np.atleast_1d(np.asarray(t_end, dtype=float)):
        k = np.flatnonzero((times > start) & (times <= end))[-per_hold:]
        t0 = start if np.isfinite(start) else 0.0
        out.append([dict(time=_plain(float(f"{times[i] - t0:.5g}")),
                         **fibre_map(snaps[i], gravity, box)) for i in k])
        start = end
    return out


def summarize(results_path: str, unit: dict, n_velocities: int,
              peak_memory_gb: float | None = None, series: bool = False,
              member: int | None = None) -> dict:
    """The summary dict of one run's results.h5 (module docstring). ``n_velocities``: the
    sweep's length (to tell a finished run from a partial one); ``series``: keep each
    hold's time series too (a few hundred kB a hold at most: for short runs); ``member``:
    the member of an ensemble's file (a batched run of several seeds) to summarize."""
    from ..io.results import read_results
    res = read_results(results_path, snapshots=True if series else ("gas",))
    n_members = 1
    if member is not None:
        members = res.get("members") or []
        if not 0 <= member < len(members):
            raise KeyError(f"{results_path} has no member {member}")
        res, n_members = members[member], len(members)
    attrs = res.get("attrs", {})
    summ = {k: v for k, v in (res.get("summary") or {}).items() if k != "attrs"}
    n_done = len(np.atleast_1d(summ.get("U", [])))
    complete = n_done == n_velocities and "U_mf" in attrs
    dep = res.get("deposition") or {}
    dep_attrs = dep.get("attrs", {})
    scalars = {k: _plain(attrs[k]) for k in SCALARS if k in attrs}
    scalars["grid_cells"] = _plain(np.asarray(attrs.get("grid_cells", [])))
    for key in ("bed_height", "porosity", "settled", "steps", "wall_seconds", "simulated_time"):
        if key in dep_attrs:
            scalars[f"deposition_{key}"] = _plain(dep_attrs[key])
    if "fidelity_sources" in attrs:
        scalars["fidelity_sources"] = json.loads(attrs["fidelity_sources"])
    per_U = {k: _plain(np.asarray(v, dtype=float).reshape(-1)) for k, v in summ.items()
             if np.ndim(v) == 1 and len(v) == n_done}
    orient = res.get("orientation") or {}
    pdfs = {}
    if "theta_pdf" in orient:
        pdfs = dict(theta_pdf=_plain(np.asarray(orient["theta_pdf"])),
                    theta_edges=_plain(np.asarray(orient["theta_edges"])))
    forces = res.get("forces") or {}
    if "Fgf_over_Gf" in forces:
        # eq 2.13's gas force on each fibre over its weight, one row per U: a histogram per U
        fgf = np.asarray(forces["Fgf_over_Gf"], dtype=float)
        edges = np.linspace(0.0, FGF_MAX, FGF_BINS + 1)
        pdfs["fgf_edges"] = _plain(edges)
        pdfs["fgf_pdf"] = _plain(np.stack([np.histogram(np.clip(r[np.isfinite(r)], 0, FGF_MAX),
                                                        bins=edges, density=True)[0]
                                           if np.isfinite(r).any() else np.full(FGF_BINS, np.nan)
                                           for r in fgf]))
    hold_walls = per_U.get("wall_time") or []
    measured = [w for w in hold_walls if w]
    cost = dict(deposition_wall_s=scalars.get("deposition_wall_seconds"),
                hold_wall_s=hold_walls, holds_done=n_done,
                sweep_simulated_s=None, sweep_wall_per_simulated_s=None,
                peak_memory_gb=peak_memory_gb, members_in_run=n_members)
    if measured and "dt_gas" in attrs:
        # each hold lasts its chunks: the simulated seconds of a hold are hold_time
        from ..config import loads
        hold = loads(attrs["config"]).protocol.hold_time
        cost["sweep_simulated_s"] = hold * len(measured)
        cost["sweep_wall_per_simulated_s"] = sum(measured) / (hold * len(measured))
    out = dict(format=FORMAT, status="complete" if complete else "partial", unit=unit,
               scalars=scalars, per_U=per_U, pdfs=pdfs, cost=cost)
    profiles = gas_profiles(res.get("gas") or [], per_U)
    if profiles:
        out["profiles"] = profiles
    ts = res.get("timeseries") or {}
    if series and n_done and "time" in ts and "t_end" in summ:
        out["series"] = hold_series(ts, summ["t_end"])
        if res.get("particles") and "config" in attrs:
            from ..config import loads
            domain = loads(attrs["config"]).domain
            maps = fibre_maps(res["particles"], summ["t_end"], domain.gravity, domain.size)
            # hold_series skips a hold of fewer than two samples: pair them by U
            for rec in out["series"]:
                k = int(np.argmin(np.abs(np.atleast_1d(summ["U"]) - rec["U"])))
                rec["snapshots"] = maps[k] if k < len(maps) else []
    return out


# a JSON list of numbers and nulls only (json.dumps writes one per line: put them on one)
_ITEM = r"\s*(?:-?[0-9][0-9.eE+-]*|null)\s*"
_NUMBER_LIST = re.compile(rf"\[(?:{_ITEM},)*{_ITEM}\]")


def write_summary(path: str, summary: dict) -> None:
    """Write ``summary`` as indented JSON, atomically (a reader never sees half a file)."""
    from ..io.atomic import atomic_path
    text = _NUMBER_LIST.sub(lambda m: " ".join(m.group(0).split()),
                            json.dumps(summary, indent=1, sort_keys=False, allow_nan=False))
    text += "\n"
    with atomic_path(path) as tmp:
        with open(tmp, "w") as f:
            f.write(text)


def read_summary(path: str) -> dict | None:
    """A summary written by :func:`write_summary`, or None if there is none (or it is not
    one: a file of another format is reported by the caller as missing)."""
    try:
        with open(path) as f:
            data = json.load(f)
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and data.get("format") == FORMAT else None
