"""`fibrejax calibrate` on several beds (packing scatter in the standard errors) and jointly
with a measured U_mf (issue 20, items 4 and 7; docs/calibration.md).

Independent references: the known truth of synthetic data made on another deposited bed
than the ones fitted (the packing then differs between the data and the model, as between a
rig and its model), Student's t of B - 1 degrees of freedom for the sandwich's scatter,
central finite differences of the model's U_mf (a root solve at each side), and binomial
bounds on the coverage of many linearised fits. float64 (conftest.py).
"""
import dataclasses
import itertools
import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _beds import CALIBRATE

from fibrejax import config
from fibrejax.jobs import calibration_fit, run_job
from fibrejax.jobs.calibration import CalibrationSetup, bed_from_file
from fibrejax.jobs.calibration_fit import gauss_newton, packing_covariance
from fibrejax.io.calibration import read_calibration

U = [0.05, 0.1, 0.2, 0.3, 0.4, 0.5]
TRUTH = {"c0": 1.10, "c1": 0.85}          # the synthetic truth: c0 +10 %, c1 -15 %
SEEDS = list(range(3, 13))                # ten beds of configs/calibrate.toml
MODEL_BEDS = 4                            # beds fitted at once in the tests below


@pytest.fixture(scope="module")
def bed_folder(tmp_path_factory):
    """The folder of ten beds of configs/calibrate.toml (seeds 3-12) that a calibration with
    calibration.beds = 10 deposits (CalibrationJob.deposit: one batched program, an ensemble
    over scene.seed), without the fit: beds/seed_<seed>.h5."""
    from fibrejax.jobs.base import JobContext, RunFolder
    from fibrejax.jobs.calibration import CalibrationJob
    out = tmp_path_factory.mktemp("beds")
    cfg = config.load(CALIBRATE, [f"calibration.beds={len(SEEDS)}"])
    job = CalibrationJob(cfg, JobContext(folder=RunFolder.for_job(str(out), CalibrationJob),
                                         quiet=True))
    job.deposit()
    return out


@pytest.fixture(scope="module")
def beds(bed_folder):
    cfg = config.load(CALIBRATE)
    return [bed_from_file(cfg, str(bed_folder / "beds" / f"seed_{s}.h5")) for s in SEEDS]


@pytest.fixture(scope="module")
def at_truth(beds):
    """The set-up of all ten beds at once, the synthetic truth's full vector, every bed's
    pressure drops dp_b [10, n] and Jacobian J_b [10, n, 2] there (one vmapped program)."""
    cfg = config.load(CALIBRATE, [f"calibration.velocities={U}",
                                  f"calibration.pressure_drop={[1.0] * len(U)}"])
    setup = CalibrationSetup(cfg, beds)
    truth = np.array(setup.space.base)
    for name, factor in TRUTH.items():
        truth[setup.space.names.index(name)] *= factor
    dp = setup.objective._run(truth, 0.0, np.zeros(len(U)))[0]
    J = setup.objective.bed_jacobians(truth)
    theta = np.array([truth[p.index] for p in setup.space.fitted])
    return setup, truth, theta, dp, J


def _linear_joint_fit(dp, J, D, w, theta_true):
    """The least-squares fit of the model linearised at the truth, dp_b + J_b (theta -
    theta*), on the beds of dp [B, n], J [B, n, P] to the data D: (theta, residuals [B, n])."""
    W = w / D ** 2
    H = np.einsum("bni,n,bnj->ij", J, W, J)
    g = np.einsum("bni,n,bn->i", J, W, D - dp)
    delta = np.linalg.solve(H, g)
    model = dp + np.einsum("bni,i->bn", J, delta)
    return theta_true + delta, (model - D) / D


def _analysis(J, D, w, rel, theta, sigma_given):
    """What the job reports of a fit on the beds of J: (one-bed s.e., several-bed s.e.)."""
    gn = gauss_newton(J.mean(axis=0), D, w, rel.mean(axis=0), theta, sigma_given)
    pk = packing_covariance(J, D, w, rel, theta)
    return gn["standard_error"], np.sqrt(np.diag(gn["covariance"] + pk["covariance_packing"]))


@pytest.mark.slow   # ten deposited beds and their Jacobians: ~8 min on 2 cores
def test_the_packing_scatter_of_real_beds_is_in_the_several_bed_standard_errors(at_truth):
    # Reference: the known truth. Data made on one deposited bed (bed A, noise 1 % with sigma
    # given), fitted on four others (the model linearised at the truth, the job's implicit
    # Jacobians): the error is then mostly bed A's packing against the model beds', which
    # the one-bed standard error (the data's noise alone) does not know. Every bed in turn is
    # A, with every choice of four model beds among the other nine (126 each): 1260 fits. If
    # the beds' deviations were Gaussian and their Jacobians alike, error / several-bed s.e.
    # would follow Student's t with 3 degrees of freedom (the packing scatter estimated from
    # 4 beds, the noise known): 60.9 % within 1 s.e., 86.1 % within 2. The fractions are
    # averages over ten data beds (the 1260 fits are not independent: a fraction's standard
    # error is about sqrt(p (1 - p) / 10) = 0.15 at 1 s.e., 0.11 at 2), so the bounds are
    # 3 of those: [0.17, 1] and [0.53, 1]. The one-bed figure must fail where they pass: a
    # true error bar would cover 0.954 at 2 s.e., at least 0.954 - 3 sqrt(0.954 0.046 / 10)
    # = 0.75 over ten data beds; it must lie below that (measured 0.44 and 0.50; the
    # several-bed ones 0.686, 0.853 for c0 and 0.624, 0.871 for c1).
    setup, truth, theta, dp, J = at_truth
    K = len(SEEDS)
    rng = np.random.default_rng(4)
    frac_one, frac_all = [], []
    for a in range(K):
        others = [b for b in range(K) if b != a]
        sigma = 0.01 * dp[a]
        D = dp[a] + sigma * rng.standard_normal(len(U))
        w = (D / sigma) ** 2
        for pick in itertools.combinations(others, MODEL_BEDS):
            idx = list(pick)
            fit, rel = _linear_joint_fit(dp[idx], J[idx], D, w, theta)
            se_one, se_all = _analysis(J[idx], D, w, rel, fit, True)
            err = np.abs(fit - theta)
            frac_one.append([err < k * se_one for k in (1, 2)])
            frac_all.append([err < k * se_all for k in (1, 2)])
    one, both = np.mean(frac_one, axis=0), np.mean(frac_all, axis=0)
    print(f"\nthe beds' porosities (eq 4.1) {np.round(setup.bed_porosities, 4)}; dp_b / mean - 1 "
          f"at 0.3 m/s: {np.round(dp[:, 3] / dp[:, 3].mean() - 1, 4)}")
    for j, name in enumerate(setup.space.fitted_names):
        print(f"{name}: |error| < 1, 2 s.e.: one-bed {one[0, j]:.3f}, {one[1, j]:.3f}; "
              f"several-bed {both[0, j]:.3f}, {both[1, j]:.3f} of {len(frac_one)} fits "
              f"(Student's t, 3 dof: 0.609, 0.861)")
    assert np.all(one[1] < 0.75)
    assert np.all(both[0] > 0.17) and np.all(both[1] > 0.53)


@pytest.mark.slow   # the ten beds' fixture
def test_the_sandwich_covers_gaussian_packings_as_students_t(at_truth):
    # Reference: Student's t with B - 1 = 3 degrees of freedom. 4000 synthetic draws of a
    # packing: every bed's deviation from the mean model a Gaussian with the covariance of
    # the ten real beds' deviations (dp_b - mean over b at the truth; rank 9), the data's
    # bed one more draw, noise 0.01 % (sigma given: negligible against the packing, so
    # error / several-bed s.e. is t_3 when the beds' Jacobians are alike: they differ by
    # ~1 % here, a second-order effect). The four model beds keep their real Jacobians. The
    # fractions within 1 and 2 s.e. must lie inside their binomial 99.9 % intervals (+-0.026,
    # +-0.018 at 4000) of t_3's 0.6090 and 0.8607: this checks the sandwich's factors (B /
    # (B - 1), one bed's V = B C_beds, the data bed's (1 + 1/B)) against sampling.
    from scipy import stats
    setup, truth, theta, dp, J = at_truth
    dev = dp - dp.mean(axis=0)
    L = np.linalg.cholesky(np.cov(dev.T) + 1e-14 * np.eye(len(U)) * np.mean(dp) ** 2)
    rng = np.random.default_rng(20)
    m, B = 4000, MODEL_BEDS
    Jm, mean = J[:B], dp.mean(axis=0)
    inside = []
    for _ in range(m):
        d = (L @ rng.standard_normal((len(U), B + 1))).T      # [B + 1, n]
        sigma = 1e-4 * mean
        D = mean + d[0] + sigma * rng.standard_normal(len(U))
        w = (D / sigma) ** 2
        fit, rel = _linear_joint_fit(mean + d[1:], Jm, D, w, theta)
        _, se_all = _analysis(Jm, D, w, rel, fit, True)
        inside.append([np.abs(fit - theta) < k * se_all for k in (1, 2)])
    frac = np.mean(inside, axis=0)
    ref = [2 * stats.t(B - 1).cdf(k) - 1 for k in (1, 2)]
    for k in range(2):
        lo, hi = (stats.binom.ppf(q, m, ref[k]) / m for q in (5e-4, 1 - 5e-4))
        print(f"|error| < {k + 1} s.e.: {frac[k]} of {m} draws; t_3 {ref[k]:.4f}, bounds "
              f"[{lo:.3f}, {hi:.3f}]")
        assert np.all((frac[k] >= lo) & (frac[k] <= hi))


@pytest.mark.slow   # a fit on four beds, ~3 min
def test_a_fit_on_several_beds_through_the_job(bed_folder, at_truth, tmp_path, capsys):
    # The job on four of the bed files the deposition wrote (calibration.bed_files, seeds
    # 4-7), data made noise-free on the seed-3 bed at the truth: one vmapped program for
    # the four beds; its table and calibration.h5 give the several-bed standard errors
    # beside the one-bed ones, which are the job's own Jacobians and residuals through
    # gauss_newton and packing_covariance (1e-10: the same numbers in another order). The
    # error of the fit is the seed-3 bed's packing against the four's: within the
    # several-bed standard errors' reach (3 s.e.: P(|t_3| > 3) = 0.058), and the packing
    # scatter the four beds measure is several one-bed (residual-scaled) standard errors.
    # Whether this one draw's error exceeds 2 one-bed s.e. is a coin flip (they cover
    # 44-50 % at 2 s.e., the linearised tests above: the statistical statement), so it is
    # printed, not asserted: the deposited beds' last bits differ between CPUs.
    setup, truth, theta, dp, J = at_truth
    files = [str(bed_folder / "beds" / f"seed_{s}.h5") for s in SEEDS[1:1 + MODEL_BEDS]]
    data = np.array(dp[0])
    out = tmp_path / "fit"
    cfg = config.load(CALIBRATE, [f"calibration.bed_files={files}",
                                  f"calibration.velocities={U}",
                                  f"calibration.pressure_drop={[float(v) for v in data]}"])
    r = run_job(cfg, str(out), job="calibration", quiet=False)
    table = capsys.readouterr().out
    print(table)
    assert "fitted on 4 beds at once" in table and "with packing" in table
    cal = read_calibration(str(out / "calibration.h5"))
    assert cal["attrs"]["n_beds"] == 4 and cal["attrs"]["packing_dof"] == 3
    assert cal["beds"]["model_final"].shape == (4, len(U))
    np.testing.assert_array_equal(cal["parameters"]["standard_error_total"],
                                  r["standard_error_total"])
    # fibrejax analyze reads it back: the same beds line and parameter rows as the table
    from fibrejax.cli import main
    assert main(["analyze", str(out)]) == 0
    summary = capsys.readouterr().out.splitlines()
    for line in table.splitlines():
        if "fitted on 4 beds" in line or line.split()[:1] in (["c0"], ["c1"], ["parameter"]):
            assert line in summary, line
    s = CalibrationSetup(cfg, [bed_from_file(cfg, f) for f in files])
    full = np.array(s.space.base)
    for p, v in zip(s.space.fitted, r["theta_final"]):
        full[p.index] = v
    Jb = s.objective.bed_jacobians(full)
    rel = (cal["beds"]["model_final"] - data) / data
    np.testing.assert_allclose(cal["covariance"]["jacobian"], Jb.mean(axis=0), rtol=1e-10)
    se_one, se_all = _analysis(Jb, data, np.ones(len(U)), rel, r["theta_final"], False)
    np.testing.assert_allclose(se_one, r["standard_error"], rtol=1e-10)
    np.testing.assert_allclose(se_all, r["standard_error_total"], rtol=1e-10)
    err = np.abs(r["theta_final"] - theta)
    print(f"error {err}, one-bed s.e. {r['standard_error']}, several-bed "
          f"{r['standard_error_total']}: {err / r['standard_error']} and "
          f"{err / r['standard_error_total']} of them")
    assert np.all(r["standard_error_total"] > 2 * r["standard_error"])
    assert np.all(err < 3 * r["standard_error_total"])


# ----------------------------------------------------------------------------------------------
# a measured U_mf fitted with the pressure drops (issue 20, item 7)
# ----------------------------------------------------------------------------------------------
SIGMA = 0.02                # relative uncertainty of the synthetic pressure drops and U_mf


def _umf_cfg(bed_file, dp, umf, *overrides):
    return config.load(CALIBRATE, [f'calibration.bed="{bed_file}"', f"calibration.velocities={U}",
                                   f"calibration.pressure_drop={[float(v) for v in dp]}",
                                   f"calibration.uncertainty={[SIGMA * float(v) for v in dp]}",
                                   f"calibration.umf={umf}",
                                   f"calibration.umf_uncertainty={SIGMA * umf}"] + list(overrides))


@pytest.fixture(scope="module")
def umf_truth(calibration_bed):
    """The session's bed of configs/calibrate.toml (seed 3, conftest.py) set up for a joint
    fit, and its pressure drops and U_mf at the truth."""
    path = os.path.join(calibration_bed, "bed.h5")
    cfg0 = config.load(CALIBRATE, [f'calibration.bed="{path}"'])
    s0 = CalibrationSetup(cfg0, bed_from_file(cfg0, path))
    truth = np.array(s0.space.base)
    for name, factor in TRUTH.items():
        truth[s0.space.names.index(name)] *= factor
    dp = s0.objective._run(truth, 0.0, np.zeros(len(U)))[0]
    cfg = _umf_cfg(path, dp, 0.7)
    s = CalibrationSetup(cfg, s0.bed)
    sol = s.objective.model_umf(truth, dp)
    assert sol.converged
    return path, s, truth, dp, sol


@pytest.mark.slow   # a tight steady state compiled and 7 root solves, ~2.5 min
def test_the_model_umf_is_where_dp_reaches_the_weight_and_its_gradient_is_implicit(umf_truth):
    # References: (a) the buoyant weight per area W of fibrejax.analysis.bed_weight_per_area
    # (the fluidization job's), N m_s g / A (1 - rho_g / rho_f), by hand; the forward model's
    # dp at the U_mf found equals W to the root's tolerance (1000 float64 epsilons, as the
    # job sets it at steady tolerance 1e-11). (b) Central finite differences of U_mf(theta),
    # each side a root solve of its own (gas steps of their own U_mf: the steady state does
    # not depend on the step), against -(d dp / d theta) / (d dp / d U) at the root. With
    # the steady state converged to 1e-11 per step and the roots to 2e-13 of W, the two U_mf
    # of a quotient carry ~1e-12 of U_mf, ~1e-8 of the quotient at h = 1e-4 relative, and its
    # truncation ~h^2 = 1e-8: bound 1e-6 (the loss gradient's, test_calibration.py).
    from fibrejax.jobs.calibration_fit import solve_umf
    path, s0, truth, dp, _ = umf_truth
    cfg = _umf_cfg(path, dp, 0.7, "calibration.steady_tolerance=1e-11",
                   "calibration.max_gas_steps=20000", 'calibration.parameters=["c0", "c1", "chi0"]')
    s = CalibrationSetup(cfg, s0.bed)
    m_s = cfg.material.rho * math.pi / 6 * (2 * s.bed.radius) ** 3
    W = s.bed.x.shape[0] * m_s * cfg.domain.gravity / (cfg.domain.size[0] * cfg.domain.size[2]) \
        * (1 - cfg.gas.rho_g / cfg.material.rho)
    assert s.umf.weight_per_area == pytest.approx(W, rel=1e-12)
    sol = solve_umf(s.settings, s.space.n_law, s.model, truth, s.umf, 0.7)
    assert sol.converged
    at_root = s.model.replace(U=jnp.asarray([float(sol.U)]),
                              dt=jnp.asarray(s.umf.dt_of(np.array([float(sol.U)]))))
    dp_root = np.asarray(jax.jit(lambda th: calibration_fit.bed_pressure_drops(
        s.settings, at_root, th, s.space.n_law)[0])(jnp.asarray(truth)))[0]
    print(f"\nW = {W:.10g} Pa, U_mf = {float(sol.U):.10g} m/s ({sol.iterations} Newton "
          f"iterations), dp(U_mf) / W - 1 = {dp_root / W - 1:.2e}")
    assert abs(dp_root / W - 1) < 1e-11
    for p in s.space.fitted:
        h = 1e-4 * abs(truth[p.index])
        side = []
        for sign in (1, -1):
            th = np.array(truth)
            th[p.index] += sign * h
            other = solve_umf(s.settings, s.space.n_law, s.model, th, s.umf, float(sol.U))
            assert other.converged
            side.append(float(other.U))
        fd = (side[0] - side[1]) / (2 * h)
        print(f"dU_mf/d{p.name}: implicit {sol.gradient[p.index]:.10e}, central differences "
              f"{fd:.10e}, relative {sol.gradient[p.index] / fd - 1:.2e}")
        assert sol.gradient[p.index] == pytest.approx(fd, rel=1e-6)


@pytest.mark.slow   # the U_mf program compiled, ~1 min
def test_the_joint_fit_covers_its_errors_and_umf_informs_the_inertial_constant(umf_truth):
    # Reference: the scatter of 2000 least-squares fits of the model linearised at the truth
    # (the job's Jacobian of dp and the implicit gradient of U_mf), to data with 1-3 % noise
    # on dp (sigma per point) and 2 % on U_mf, sigma given: the job's joint rows
    # (calibration.joint_rows: [(dp_i - D_i) / sigma_i ..., (U_mf - umf) / sigma_umf]) through
    # gauss_newton must cover the errors as the normal does, every fraction inside its
    # binomial 99.9 % interval (+-0.035 at 2000: test_calibration.py's _check_coverage); the
    # mean chi^2 / dof (5 dof) within 4 of its standard errors of 1. And U_mf is data: on
    # the two slowest points alone (0.05, 0.1 m/s, where the drop is nearly all viscous)
    # c0's standard error is over twice that with U_mf added (2.78 times measured).
    from test_calibration import NOISE, _check_coverage
    from fibrejax.jobs.calibration import TargetData, joint_rows
    path, s, truth, dp_true, sol = umf_truth
    sp = s.space
    idx = [p.index for p in sp.fitted]
    theta_true = truth[idx]
    J = s.objective.jacobian(truth)
    g = sol.gradient[idx]
    umf_true = float(sol.U)
    rng = np.random.default_rng(7)
    m, n, P = 2000, len(U), len(idx)
    errs, ses, chi2 = [], [], []
    for _ in range(m):
        sigma = rng.uniform(*NOISE, size=n) * dp_true
        D = dp_true + sigma * rng.standard_normal(n)
        umf = umf_true * (1 + SIGMA * rng.standard_normal())
        t = dataclasses.replace(s.umf, value=umf, sigma=SIGMA * umf_true)
        A = np.vstack([J / sigma[:, None], g[None] / t.sigma])
        b = np.append((D - dp_true) / sigma, (umf - umf_true) / t.sigma)
        delta = np.linalg.lstsq(A, b, rcond=None)[0]
        data = TargetData(U=np.array(U), pressure_drop=D, uncertainty=sigma, source="")
        Jr, Dr, wr, rel = joint_rows(data, t, idx, dp_true + J @ delta, J[None],
                                     umf_true + g @ delta, sol.gradient[None])
        gn = gauss_newton(Jr[0], Dr, wr, rel[0], theta_true + delta, True, sp.fitted_names)
        errs.append(delta)
        ses.append(gn["standard_error"])
        chi2.append(gn["chi2_per_dof"])
    _check_coverage(np.array(errs), np.array(ses), n + 1 - P, True, sp.fitted_names,
                    "joint dp and U_mf, linearised")
    print(f"mean chi^2 / dof {np.mean(chi2):.4f}")
    assert abs(np.mean(chi2) - 1) < 4 * math.sqrt(2 / ((n + 1 - P) * m))
    slow = [0, 1]
    W = 1 / (SIGMA * dp_true[slow]) ** 2
    H2 = J[slow].T @ (W[:, None] * J[slow])
    H3 = H2 + np.outer(g, g) / (SIGMA * umf_true) ** 2
    se2, se3 = (np.sqrt(np.diag(np.linalg.inv(H)))[0] for H in (H2, H3))
    print(f"c0's s.e. on 0.05, 0.1 m/s: {se2:.4g}; with U_mf: {se3:.4g}")
    assert se2 > 2 * se3


@pytest.mark.slow   # a joint fit, 43 evaluations with root solves, ~2 min
def test_a_joint_fit_through_the_job_recovers_the_truth(umf_truth, tmp_path, capsys):
    # Data made by the model at the truth (noise-free) on the seed-3 bed: its dp at six U and
    # its U_mf, sigma 2 % each; fitted from the law's defaults (L-BFGS): c0, c1 recovered to
    # 1e-6 (the root and the steady state converge to ~1e-10: the optimum lies at the truth
    # to ~1e-8), U_mf the measured one; the table and calibration.h5 say so.
    path, s, truth, dp, sol = umf_truth
    umf = float(sol.U)
    out = tmp_path / "joint"
    r = run_job(_umf_cfg(path, dp, umf), str(out), job="calibration", quiet=False)
    table = capsys.readouterr().out
    print(table)
    want = np.array([truth[p.index] for p in s.space.fitted])
    assert np.all(np.abs(r["theta_final"] / want - 1) < 1e-6), r["theta_final"]
    assert "U_mf: measured" in table
    cal = read_calibration(str(out / "calibration.h5"))
    assert cal["umf"]["attrs"]["measured"] == umf
    assert cal["umf"]["model_final"][0] == pytest.approx(umf, rel=1e-6)
    assert cal["attrs"]["dof"] == len(U) + 1 - 2
    assert cal["covariance"]["jacobian"].shape == (len(U) + 1, 2)


def test_the_sandwich_is_the_jackknife_over_beds_linearised():
    # Reference: the exact leave-one-bed-out jackknife of a linear joint fit, refitted B
    # times: var_J = (B - 1) / B sum_b (theta_(-b) - mean)(...)^T. When every bed has the
    # same Jacobian (beds differing by an offset of their pressure drops), packing_covariance's
    # C_beds equals it exactly (both are 1 / (B (B - 1)) sum_b A d_b d_b^T A^T, A = (J^T W
    # J)^-1 J^T W, d_b a bed's deviation from the mean): 1e-10, round-off of a 2 x 2 inverse;
    # with Jacobians 1 % apart, to the first order only (measured 0.5 % and 0.9 % on the
    # diagonal): 0.05.
    rng = np.random.default_rng(3)
    B, n, P = 5, 6, 2
    Uv = np.array(U)
    J0 = np.stack([Uv ** 2, Uv], axis=1) * np.array([30.0, 12.0])     # Pa per unit
    theta = np.array([0.7, 4.1])
    D = J0 @ theta
    w = (D / (0.02 * D)) ** 2
    for spread, tol in ((0.0, 1e-10), (0.01, 0.05)):
        J = J0 * (1 + spread * rng.standard_normal((B, n, P)))
        base = np.einsum("bni,i->bn", J, theta) + 0.05 * D * rng.standard_normal((B, n))

        def fit(idx):       # dp_b(theta) = base_b + J_b (theta - theta0): linear, exact
            t, _ = _linear_joint_fit(base[idx], J[idx], D, w, theta)
            return t

        full = fit(list(range(B)))
        rel = (base + np.einsum("bni,i->bn", J, full - theta) - D) / D
        pk = packing_covariance(J, D, w, rel, full)
        loo = np.array([fit([c for c in range(B) if c != b]) for b in range(B)])
        dev = loo - loo.mean(axis=0)
        jack = (B - 1) / B * dev.T @ dev
        print(f"spread {spread}: C_beds {np.diag(pk['covariance_beds'])}, jackknife "
              f"{np.diag(jack)}")
        np.testing.assert_allclose(pk["covariance_beds"], jack, rtol=tol, atol=0)
        np.testing.assert_allclose(pk["covariance_packing"], pk["covariance_beds"] * (B + 1),
                                   rtol=1e-12)


@pytest.mark.parametrize("overrides, key", [
    (["calibration.umf=0.7"], "calibration.umf_uncertainty"),
    (["calibration.umf_uncertainty=0.01"], "calibration.umf_uncertainty"),
    (["calibration.umf=0.7", "calibration.umf_uncertainty=0.01"], "calibration.umf"),
    (['calibration.bed="no/such/bed.h5"', "calibration.beds=2"], "calibration.beds"),
    (['calibration.bed_files=["no/such/bed.h5"]'], "calibration.bed_files"),
    (['calibration.bed_files=["a.h5", "b.h5"]', "calibration.beds=2"], "calibration.bed_files"),
])
def test_bad_beds_and_umf_input_exit_2_one_line_no_output(tmp_path, capsys, overrides, key):
    # a U_mf without its uncertainty, an uncertainty without a U_mf, a joint fit without the
    # pressure drops' uncertainties (the two kinds of data are weighed by them), several
    # deposited beds with a bed file, a missing bed file, both ways of giving beds at once
    from fibrejax.cli import main
    out = tmp_path / "out"
    args = ["calibrate", CALIBRATE, "--out", str(out)]
    for o in overrides:
        args += ["--set", o]
    rc = main(args)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and key in err[0], err
    assert not out.exists()
