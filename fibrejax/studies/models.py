"""When two runs are the same model, and what a run will cost before it starts.

Two configs are the same model when every key that reaches the simulation is equal once
the keys the model ignores are left out: the scene's name and the output settings (they
name and sample, they do not simulate), and for rigid fibres (``fibrejax.scene.build.
fibre_model``) the bond keys, which a rigid body has no use for. Under the ``fast`` and
``balanced`` presets cases 10-13 of the seed paper (E_b = 4.4e9 ... 4.4e6 Pa) are all rigid
and so one model: a study runs it once and gives each case a summary saying so.

The cost model is eq (C) of fibrejax/scene/cost.py (a run's steps at measured rates); a
study rescales its rates by what its finished holds measured (:func:`measured_scale`).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json

from ..config import Config, to_dict
from ..scene.cost import DEFAULT_RATES, run_size

IGNORED = ("scene.name", "scene.job", "output.*", "fidelity.preset")
"""Keys that do not change what is simulated (the preset acts through the keys it sets)."""
RIGID_IGNORED = ("material.E_b", "material.zeta", "material.beta_b",
                 "fidelity.bond_modulus_cap", "fidelity.rigid_above")
"""Keys a rigid-fibre model does not use (it has no bonds)."""


def _ignored(key: str, patterns) -> bool:
    return any(key == p or (p.endswith(".*") and key.startswith(p[:-1])) for p in patterns)


def model_key(cfg: Config) -> str:
    """A hash of every key of ``cfg`` that reaches the simulation (module docstring)."""
    from ..scene.build import fibre_model
    flat = {f"{s}.{k}": v for s, table in to_dict(cfg).items() for k, v in table.items()}
    drop = IGNORED + (RIGID_IGNORED if fibre_model(cfg) == "rigid" else ())
    kept = {k: v for k, v in sorted(flat.items()) if not _ignored(k, drop)}
    return hashlib.sha256(json.dumps(kept, sort_keys=True, default=str).encode()).hexdigest()[:16]


def measured_scale(pairs) -> float:
    """The ratio of measured to modelled wall time over ``pairs`` of (measured s, modelled s)
    of finished holds (1 if there are none): how far this machine, now, is from the
    default rates."""
    pairs = [(m, e) for m, e in pairs if m > 0 and e > 0]
    if not pairs:
        return 1.0
    return sum(m for m, _ in pairs) / sum(e for _, e in pairs)


def sweep_notes(configs: list, key: str, labels=None) -> tuple[str, list[str]]:
    """What a batched sweep of ``configs`` (members differing in ``key``) will cost and what
    to know before it starts: (a cost line, warnings).

    The members share the smallest of their DEM steps (fibrejax/jobs/ensemble.py),
    so the cost is members x that step's count x the measured rates (eq C, per member).
    Warned: members that are the same model (a preset can make them so: E_b above
    ``fidelity.rigid_above`` makes every member rigid, and E_b then never reaches the
    simulation), and a member whose own step is much smaller than the others' (it sets
    everyone's step).
    """
    labels = labels or [f"{key} = {i}" for i in range(len(configs))]
    sizes = [run_size(c) for c in configs]
    dt = min(s.dt_dem for s in sizes)
    shared = [dataclasses.replace(s, dt_dem=dt) for s in sizes]
    wall = sum(s.wall_seconds(**DEFAULT_RATES) for s in shared) if configs[0].gas.enabled \
        else sum(DEFAULT_RATES["c_dem"] * s.n_spheres * s.t_deposition / dt for s in shared)
    steps = shared[0].dem_steps if configs[0].gas.enabled else shared[0].t_deposition / dt
    line = (f"sweep of {len(configs)} members: {steps:.3g} DEM steps of {dt:.3g} s each "
            f"(the smallest member step), about {wall / 3600:.2f} h on a 2-core CPU at the "
            "rates of fibrejax/scene/cost.py (a batch of members costs 0.8-1.0x as many "
            "serial runs on one device: benchmarks/README.md, bench_ensemble.py)")
    warnings = []
    keys = [model_key(c) for c in configs]
    for i, k in enumerate(keys):
        j = keys.index(k)
        if j < i:
            warnings.append(f"members {labels[j]} and {labels[i]} are the same model "
                            f"({sizes[i].fibre_model} fibres: {key} does not reach the "
                            "simulation; a preset's rigid_above can do this): one is enough")
    own = [s.dt_dem for s in sizes]
    stiff = own.index(dt)
    slow = [labels[i] for i, d in enumerate(own) if d > 2.0 * dt]
    if slow:
        warnings.append(f"member {labels[stiff]} sets everyone's DEM step ({dt:.3g} s): "
                        f"{', '.join(slow)} run up to {max(own) / dt:.1f}x more steps than "
                        "alone; run them as their own sweep to save that")
    return line, warnings
