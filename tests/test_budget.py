"""The momentum budget of a fluidized bed, the plenum pressure and the data-defined plateau.

References: synthetic dp(U) curves whose plateau is known by construction (an Ergun-shaped
packed branch, a flat plateau, a slug drop, with noise); the plenum formula computed cell by
cell from the face porosities of the mapping, apart from the observer; and the momentum
conservation law of gas + spheres (docs/analysis.md, "Momentum budget") in a small
fluidized bed.
"""
import math
import os

import numpy as np
import pytest

from fibrejax import config
from fibrejax.analysis import fluidization as fl
from fibrejax.analysis import inlet_momentum_excess, plenum_pressure_drop

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
QUICK = os.path.join(ROOT, "configs", "quickstart.toml")

# --------------------------------------------------------------------------- plateau
P_TRUE = 60.0               # Pa, the plateau of the synthetic bed
A_E, B_E = 40.0, 20.0       # Ergun-shaped branch dp = a U + b U^2 (Pa, U in m/s)
U_MF = (-A_E + math.sqrt(A_E ** 2 + 4 * B_E * P_TRUE)) / (2 * B_E)   # 1.0 m/s
U_SWEEP = np.array([0.2, 0.4, 0.6, 0.8, 1.1, 1.3, 1.5, 1.7, 1.9, 2.1])
U_SLUG = 1.8                # from here on the bed slugs: its mean drop falls
STD = 0.06 * P_TRUE         # each hold's own fluctuation (std over its window)


def synthetic(rng=None, noise=0.01, slug_drop=0.2):
    """(U, dp, dp_std, truth mask): branch min(aU + bU^2, P), a drop of slug_drop P per
    0.1 m/s above U_SLUG, mean noise ``noise`` P (a window of ~36 independent samples of a
    6 % fluctuation)."""
    dp = np.minimum(A_E * U_SWEEP + B_E * U_SWEEP ** 2, P_TRUE)
    slug = U_SWEEP > U_SLUG
    dp = np.where(slug, P_TRUE * (1 - slug_drop * (U_SWEEP - U_SLUG) / 0.1), dp)
    if rng is not None:
        dp = dp + noise * P_TRUE * rng.standard_normal(dp.size)
    truth = (U_SWEEP >= U_MF) & ~slug
    return U_SWEEP.copy(), dp, np.full(dp.size, STD), truth


def test_plateau_of_an_exact_curve_is_the_constructed_one():
    # Exact data: the plateau points are those between U_mf and the slug drop, the level is P
    # and U_mf is exact (Ergun-shaped branch through the origin: the fit is exact); the bed
    # weight is not an input, so a plateau 8 % under some weight is reported as it is.
    U, dp, sd, truth = synthetic()
    mask = fl.plateau_points(U, dp, sd)
    np.testing.assert_array_equal(mask, truth)
    U_mf, plateau, on, method = fl.find_umf(U, dp, sd)
    np.testing.assert_array_equal(on, truth)
    assert plateau == pytest.approx(P_TRUE, rel=1e-12)
    assert U_mf == pytest.approx(U_MF, rel=1e-9)
    assert "weight is not used" in method
    # any order of the points, and zero fluctuation (exact data: bands of 1e-9 of the peak)
    perm = np.random.default_rng(1).permutation(U.size)
    np.testing.assert_array_equal(fl.plateau_points(U[perm], dp[perm], np.zeros(U.size)),
                                  truth[perm])


def test_plateau_under_noise_over_many_draws():
    # Mean noise of 1 % of P against fluctuations (bands) of 6 %: noise would have to move a
    # point by ~4 standard errors to cross a band, so the constructed plateau is found in
    # every one of 200 draws; its level is then the mean of 5 noisy points (standard error
    # 0.45 % of P: tolerance 2 %, 4.5 sigma) and U_mf follows the noisy branch (1 % noise on
    # its 4 points moves the two-parameter fit and the plateau: measured over these draws
    # sigma = 1.5 %, largest 4.3 %, mean +0.2 %). Tolerances: 8 % on each (5 sigma), 2.5 % on
    # sigma and 0.6 % on the mean (5 standard errors of 0.11 %): no bias.
    rng = np.random.default_rng(7)
    errs = []
    for _ in range(200):
        U, dp, sd, truth = synthetic(rng)
        U_mf, plateau, on, _ = fl.find_umf(U, dp, sd)
        np.testing.assert_array_equal(on, truth)
        assert abs(plateau / P_TRUE - 1) < 0.02
        errs.append(U_mf / U_MF - 1)
    errs = np.asarray(errs)
    print(f"U_mf relative error: mean {errs.mean():.4f}, std {errs.std():.4f}, "
          f"max {np.abs(errs).max():.4f}")
    assert np.all(np.abs(errs) < 0.08) and errs.std() < 0.025 and abs(errs.mean()) < 0.006


def test_a_fall_smaller_than_the_fluctuation_stays_on_the_plateau():
    # A slow decline of 3 % of P per 0.1 m/s above U_SLUG: at 1.9 m/s (-3 %, half the 6 %
    # band) the point stays; at 2.1 m/s (-9 %, more than the band under the running mean of
    # the plateau) it ends the plateau, although its fall from the previous point (6 %) is
    # no more than the band: the running mean, not the last point, is the reference.
    # A drop of 20 % per point ends the plateau before its first point.
    U, dp, sd, truth = synthetic(slug_drop=0.03)
    mask = fl.plateau_points(U, dp, sd)
    np.testing.assert_array_equal(mask, (U >= U_MF) & (U < 2.0))
    U, dp, sd, truth = synthetic(slug_drop=0.2)
    assert not fl.plateau_points(U, dp, sd)[U > U_SLUG].any()


def test_no_plateau_is_reported_as_such():
    # A sweep that still rises at its end has a one-point "plateau" (its last point): no U_mf,
    # and the reason says so; a failed member's NaN rows are left out.
    U = np.array([0.2, 0.4, 0.6, 0.8])
    dp = A_E * U + B_E * U ** 2
    U_mf, plateau, on, method = fl.find_umf(U, dp, np.full(4, 0.5))
    assert math.isnan(U_mf) and math.isnan(plateau) and on.sum() == 1 and on[-1]
    assert "fewer than 2" in method
    U2, dp2, sd2, truth = synthetic()
    dp2[3] = np.nan
    U_mf, plateau, on, _ = fl.find_umf(U2, dp2, sd2)
    np.testing.assert_array_equal(on, truth)
    assert U_mf == pytest.approx(U_MF, rel=1e-9)
    with pytest.raises(ValueError, match="dp_std"):
        fl.plateau_points(U, dp, -np.ones(4))


# --------------------------------------------------------------------------- budget columns
def test_budget_columns_close_a_consistent_balance():
    # dP_plenum A + S = W_b + dP/dt built by hand: both closures follow the definitions
    # (zero with the storage, the storage's share of W_b without it), NaN wall forces
    # (a frozen bed) give NaN.
    A, W = 1e-3, 50.0                      # m^2, Pa
    S = np.array([0.01, 0.002, np.nan])    # N
    rate = np.array([0.0, 0.001, 0.0])     # N
    dp = (W * A + rate - S) / A
    cols = fl.momentum_budget_columns(dict(pressure_drop_plenum=dp, wall_support=S,
                                           bed_momentum_rate=rate), area=A, weight_per_area=W)
    np.testing.assert_allclose(cols["budget_closure_storage"][:2], 0.0, atol=1e-14)
    np.testing.assert_allclose(cols["budget_closure"][:2], rate[:2] / (W * A), atol=1e-14)
    np.testing.assert_allclose(cols["wall_support_fraction"][:2], S[:2] / (W * A), rtol=1e-14)
    assert all(math.isnan(cols[k][2]) for k in cols)


# --------------------------------------------------------------------------- plenum
def test_plenum_pressure_from_the_face_porosities():
    # One coupled gas step of a frozen bed resting on the inlet: the observer's inlet
    # momentum flux and the job's plenum pressure against the momentum balance across the
    # distributor written out face cell by face cell, p_plenum = p_face + rho U^2 / eps -
    # rho U^2, from the face porosities of the mapping called here on its own
    # (coupling.mapping.porosity_faces) and the inlet-plane pressures of the state.
    # Float64: agreement to 1e-12 relative.
    import jax.numpy as jnp

    from fibrejax.coupling.mapping import porosity_faces
    from fibrejax.jobs.fluidization import BUDGET_SAVE, FluidizationSetup
    from fibrejax.runner import run_chunk

    cfg = config.load(QUICK, ["fibres.n_fibres=20", "domain.size=[0.024, 0.04, 0.024]",
                              "gas.frozen_bed=true", 'fidelity.precision="float64"'])
    setup = FluidizationSetup(cfg)
    x = np.asarray(setup.scene.state.spheres.x)
    # squeeze the fibres down onto the inlet so the inlet faces see solid (a held bed: their
    # overlaps do not matter); the lowest sphere a radius above the plane
    r = float(setup.scene.params.radius)
    x = x.copy()
    x[..., 1] = r + 0.1 * (x[..., 1] - x[..., 1].min())
    dem_state = setup.scene.state.replace(
        spheres=setup.scene.state.spheres.replace(x=jnp.asarray(x)))
    U = 0.8
    state = setup.start_state(dem_state, U)
    new, rec = run_chunk(setup.program(U), state, 2, BUDGET_SAVE)
    eps_in = np.asarray(porosity_faces(jnp.asarray(x.reshape(-1, 3)), r, setup.grid, "cic")[1])[:, 0, :]
    assert eps_in.min() < 0.8                 # the bed is there
    rho = cfg.gas.rho_g
    p_face = np.asarray(new.gas.p_in)
    cells = [p_face[i, k] + rho * U ** 2 / eps_in[i, k] - rho * U ** 2
             for i in range(eps_in.shape[0]) for k in range(eps_in.shape[1])]
    flux = float(np.asarray(rec["budget"]["inlet_momentum_flux"])[-1])
    np.testing.assert_allclose(flux, rho * U ** 2 * np.mean(1 / eps_in - 1), rtol=1e-12)
    sample = setup.sample(new, U, {"budget": {k: v[-1:] for k, v in rec["budget"].items()}})
    np.testing.assert_allclose(sample.pressure_drop_plenum + setup.gas_head, np.mean(cells),
                               rtol=1e-12)
    np.testing.assert_allclose(sample.pressure_drop + setup.gas_head, np.mean(p_face), rtol=1e-12)
    assert math.isnan(sample.bottom_wall_force)      # held bed: no wall forces, no budget
    # the formula itself, for a uniform porosity
    assert float(plenum_pressure_drop(10.0, 2.0, np.full((3, 3), 0.5), 1.2)) == \
        pytest.approx(10.0 + 1.2 * 4.0 * 1.0, rel=1e-14)
    assert float(inlet_momentum_excess(2.0, np.ones(4), 1.2)) == 0.0


# --------------------------------------------------------------------------- the budget
BUDGET_BED = [
    "scene.seed=4", "fibres.n_fibres=200", "fibres.spheres_per_fibre=1", "fibres.d_eq=4.0e-3",
    "material.E_c=4.4e5", "domain.size=[0.024, 0.08, 0.024]", "deposition.time=0.3",
    "grid.cell_size=2.0", "protocol.velocities=[0.3, 0.9, 1.4]", "protocol.hold_time=0.3",
    "protocol.average_time=0.2", 'fidelity.precision="float64"',
    "output.snapshot_interval=1.0", "output.series_interval=0.01",
]


@pytest.mark.slow   # 1-3 min on 2 cores
def test_momentum_budget_closes_in_a_fluidized_bed(tmp_path):
    # 200 spheres of 4 mm, 2.4 gas cells deep: packed (0.3 m/s), just fluidized, bubbling.
    # Conservation of vertical momentum of gas + spheres (docs/analysis.md): the time-mean
    # plenum pressure times the area plus the walls' support equals the buoyant weight plus
    # the bed's momentum storage. Measured (float64): -0.03 %, -0.40 %, +0.48 % at 0.3, 0.9,
    # 1.4 m/s (the quickstart, float32: within 0.46 % at all seven velocities). What the
    # budget leaves out is the gas's own momentum storage (rho_g/rho_f ~ 0.2 % of the
    # bed's), the viscous stress on the inlet (~1e-4) and the discretisation (the one-step
    # lag of the exchange, the non-conservative advection, the inlet half cell without gas
    # inertia): tolerance 1 %. Without the storage term the closure is off by 3.8 % at
    # 1.4 m/s, where the 2.4-cell bed slugs: 0.2 s windows do not average a plug's motion.
    # A sign error in the walls (24 % of the weight at 1.4 m/s) or a missing inlet momentum
    # flux (4 %) fails.
    from fibrejax.jobs import run_job
    from fibrejax.io.results import read_results

    cfg = config.load(QUICK, BUDGET_BED)
    run_job(cfg, str(tmp_path), quiet=True)
    res = read_results(os.path.join(str(tmp_path), "results.h5"), snapshots=False)
    s = {k: np.asarray(v) for k, v in res["summary"].items()}
    for k in ("U", "wall_support_fraction", "budget_closure", "budget_closure_storage",
              "inlet_momentum_flux", "pressure_drop", "pressure_drop_plenum"):
        print(k, s[k])
    assert np.all(np.abs(s["budget_closure_storage"]) < 0.01)
    # the plenum pressure is the face pressure plus the inlet flux, and the flux is what the
    # face porosities give (> 0: the bed takes up part of the inlet plane)
    np.testing.assert_allclose(s["pressure_drop_plenum"],
                               s["pressure_drop"] + s["inlet_momentum_flux"], rtol=1e-12)
    assert np.all(s["inlet_momentum_flux"] > 0)
    # packed at 0.3 m/s: the bottom wall carries what the gas does not
    assert s["wall_support_fraction"][0] > 0.2
