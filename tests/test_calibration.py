"""`fibrejax calibrate`: the frozen-bed fit of drag constants and porosity knobs.

Independent references: a synthetic truth (data made by the model with perturbed
constants, which the fit must recover), the law's own scaling symmetry (which predicts the
combination dP-U data cannot determine), Ergun's (1952) equation at the bed's porosity,
central finite differences of the loss, a second identical run (bit for bit). One bed for
all (configs/calibrate.toml, deposited by a calibration once per session: conftest.py),
six target velocities, so every fit shares one compiled program. float64 (conftest.py).
"""
import dataclasses
import os
import shutil
import signal

import h5py
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _beds import CALIBRATE
from _signals import SignalAt

from fibrejax import analysis, config
from fibrejax._pytree import pytree_dataclass
from fibrejax.cli import main
from fibrejax.coupling.exchange import bed_geometry
from fibrejax.coupling.mapping import interpolate_cells_to_spheres
from fibrejax.experiments import calibration_fit, run_job
from fibrejax.experiments.calibration import (CalibrationSetup, bed_from_file,
                                              load_target_data)
from fibrejax.experiments.calibration_fit import gauss_newton
from fibrejax.io.calibration import read_calibration
from fibrejax.io.checkpoint import save_checkpoint
from fibrejax.scene.gasbuild import porosity_from_config

U = [0.05, 0.1, 0.2, 0.3, 0.4, 0.5]
TRUTH = {"c0": 1.10, "c1": 0.85}          # the synthetic truth: c0 +10 %, c1 -15 %


def _cfg(bed, *overrides, data=None):
    sets = [f'calibration.bed="{bed}"']
    if data is not None:
        sets += [f"calibration.velocities={U}", f"calibration.pressure_drop={[float(v) for v in data]}"]
    return config.load(CALIBRATE, sets + list(overrides))


@pytest.fixture(scope="module")
def bed(calibration_bed):
    return os.path.join(calibration_bed, "bed.h5")


@pytest.fixture(scope="module")
def synthetic(bed):
    """(data at the truth, the truth's full parameter vector, the set-up of the default start)."""
    cfg = _cfg(bed)
    setup = CalibrationSetup(cfg, bed_from_file(cfg, bed))
    truth = np.array(setup.space.base)
    for name, factor in TRUTH.items():
        truth[setup.space.names.index(name)] *= factor
    dp = setup.objective._run(truth, 0.0, np.zeros(len(U)))[0]
    return dp, truth, setup


def test_synthetic_recovery_of_two_constants(bed, synthetic, tmp_path):
    # data made with c0 +10 % and c1 -15 %, fit from the defaults (L-BFGS): both recovered. The
    # data come from the same model at the same steady-state tolerance (1e-7 per step, dp
    # converged to ~1e-11), so the optimum lies at the truth to ~1e-9: 1e-6 is a safe bound;
    # the issue asks for < 1 %.
    dp, truth, setup = synthetic
    r = run_job(_cfg(bed, data=dp), str(tmp_path / "fit"), job="calibration", quiet=True)
    names = setup.space.fitted_names
    want = np.array([truth[setup.space.names.index(n)] for n in names])
    err = r["theta_final"] / want - 1
    print(f"\nrecovered {dict(zip(names, r['theta_final']))}, relative errors {err}, "
          f"{r['steps']} steps, {r['evaluations']} evaluations, loss {r['loss_initial']:.3g} "
          f"-> {r['loss_final']:.3g}; condition number {r['condition_number']:.3g}")
    assert np.all(np.abs(err) < 1e-6)
    # c0 (inertial, ~U^2) and c1 (viscous, ~U) are separated by six velocities over a decade:
    # the scaled Gauss-Newton matrix is well conditioned
    assert r["condition_number"] < 1e3
    assert r["status"].startswith("converged")


def test_what_dp_u_data_cannot_separate(synthetic, bed):
    # References: two symmetries of the model, derived from the law, not from the fit.
    # (a) C_s ~ eps^(1 - chi0) (c0 sqrt|s| + c1 sqrt(...))^2 (eqs 2.17-2.20): c0, c1 -> lambda c0,
    #     lambda c1 with chi0 -> chi0 + 2 ln(lambda) / ln(eps) leaves every sphere's drag
    #     unchanged if all had the same eps; in relative coordinates the direction
    #     (1, 1, 2 / (chi0 ln eps)), eps the spheres' geometric-mean porosity.
    # (b) the drag sees s eps_s + delta (gas.porosity_scale, gas.porosity_offset) only: at a
    #     common eps_s the pair (d ln s, d delta) = (1, -eps_s) changes nothing, eps_s the
    #     spheres' mean porosity.
    # The spheres' porosities spread (0.39-0.68), so neither is exact; the fit's Gauss-Newton
    # matrix must show both as its two weakest directions.
    dp, truth, _ = synthetic
    cfg = _cfg(bed, 'calibration.parameters=["c0", "c1", "chi0", "porosity_scale", '
                    '"porosity_offset"]', data=dp)
    setup = CalibrationSetup(cfg, bed_from_file(cfg, bed))
    names = setup.space.fitted_names
    theta = np.array([truth[p.index] for p in setup.space.fitted])
    J = setup.objective.jacobian(truth)
    gn = {k: gauss_newton(J[:, :k], dp, np.ones(len(U)), np.zeros(len(U)), theta[:k], False)
          for k in (2, 3, 5)}
    full = gn[5]
    lam = full["eigenvalues"] / full["eigenvalues"][-1]
    print(f"\neigenvalues / largest of the scaled J^T W J ({', '.join(names)}):")
    for l, vec in zip(lam, full["eigenvectors"].T):
        print(f"  {l:.3e}: {calibration_fit.describe_combination(vec, names, 0.01)}")
    print(f"condition numbers: (c0, c1) {gn[2]['condition_number']:.3g}, (c0, c1, chi0) "
          f"{gn[3]['condition_number']:.3g}, all five {full['condition_number']:.3g}")
    geom = bed_geometry(jnp.asarray(setup.bed.x), setup.bed.radius, setup.grid)
    eps_s = np.asarray(interpolate_cells_to_spheres(geom.eps_c, geom.weights))
    a = np.array([1.0, 1.0, 2.0 / (theta[2] * np.mean(np.log(eps_s))), 0, 0])
    b = np.array([0, 0, 0, 1.0, -np.mean(eps_s)])
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    cos3 = abs(a[:3] @ gn[3]["eigenvectors"][:, 0])
    weak = full["eigenvectors"][:, :2]
    spans = [float(np.linalg.norm(weak.T @ v)) for v in (a, b)]
    print(f"(a) {a[:3]}: cosine to the weakest of (c0, c1, chi0) {cos3:.6f}; (a), (b) {b[3:]}: "
          f"norm of their projections on the two weakest of five {spans}")
    assert cos3 > 0.999 and min(spans) > 0.999
    # c0 and c1 alone are well determined; chi0 added makes (a) nearly null; both symmetries
    # lie > 1e8 below the largest eigenvalue, the next direction > 1e-6 of it
    assert gn[2]["condition_number"] < 1e3 and gn[3]["condition_number"] > 1e6
    assert lam[1] < 1e-8 and lam[2] > 1e-6


def test_fit_to_ergun_at_the_beds_own_porosity(bed, tmp_path):
    # Target: Ergun's packed-bed drop dP = H (150 mu U (1-eps)^2 / (eps^3 d^2) + 1.75 rho U^2
    # (1-eps) / (eps^3 d)) at the deposited bed's eq 4.1 height and porosity. Di Felice with the
    # published constants is 15-30 % below it; c0 and c1 move the U^2 and U terms, but the law's
    # U^1.5 cross term and chi(Re) keep the shapes from coinciding, and the bed's looser wall
    # layer and smeared surface make its drag differ from a uniform bed's: a residual of a
    # few tenths of a percent remains. Bounds: rms relative error after < 1 % and < 1/10 of
    # the start's.
    cfg0 = _cfg(bed)
    b = bed_from_file(cfg0, bed)
    setup = CalibrationSetup(cfg0, b)
    ergun = np.asarray(analysis.ergun_pressure_gradient(np.array(U), setup.bed_porosity,
                                                         2 * b.radius, cfg0.gas.rho_g,
                                                         cfg0.gas.mu_g)) * setup.bed_height
    r = run_job(_cfg(bed, data=ergun), str(tmp_path / "ergun"), job="calibration", quiet=True)
    print(f"\nErgun at eps = {setup.bed_porosity:.4f}, H = {1e3 * setup.bed_height:.2f} mm: "
          f"{ergun}\nrms relative residual {r['rms_relative_initial']:.4f} -> "
          f"{r['rms_relative_final']:.4f}; fitted {dict(zip(('c0', 'c1'), r['theta_final']))}"
          f" +- {r['standard_error']}")
    assert r["rms_relative_final"] < 0.01
    assert r["rms_relative_final"] < 0.1 * r["rms_relative_initial"]


def test_loss_gradient_matches_central_differences(synthetic):
    # The job's gradient (implicit VJP at the default steady tolerance 1e-7, GMRES to 1e-7)
    # against central differences of the loss of the steady state converged 10^4 times
    # tighter (1e-11 per step, pressure solves to 1e-13: dp to ~1e-14, so the two forward
    # evaluations of a quotient add < ~1e-9 of it even at this small h). Every transform at
    # once: log (c0, c1), identity (chi0), logistic (porosity_offset in (-1, 1)). h = 1e-5 in
    # the fitted coordinates: the truncation error of the quotient, ~h^2, was measured at
    # 1e-5 (h = 1e-3), 1e-7 (h = 1e-4) and 1e-9 (h = 1e-5) of the gradient, the same at
    # steady tolerances 1e-7 and 1e-11 of the implicit gradient. Bound 1e-6 (the issue's).
    dp, truth, setup = synthetic
    cfg = config.replace(setup.cfg, "calibration.parameters",
                         ["c0", "c1", "chi0", "porosity_offset"])
    cfg = config.replace(config.replace(cfg, "calibration.velocities", U),
                         "calibration.pressure_drop", list(dp))
    s = CalibrationSetup(cfg, setup.bed)
    z0 = s.space.z_of(s.space.base)
    ev = s.objective(z0)
    tight = dataclasses.replace(s.settings, rtol=1e-11, max_steps=20000, pressure_tol=1e-13)
    forward = jax.jit(lambda th: calibration_fit.bed_pressure_drops(tight, s.model, th,
                                                                    s.space.n_law))

    def loss(z):
        dp_z, _, ok = forward(jnp.asarray(s.space.theta_full(z)[0]))
        assert np.all(np.asarray(ok))
        return float(calibration_fit.loss_of(dp_z, s.model.data, s.model.weight))

    h = 1e-5
    for j, name in enumerate(s.space.fitted_names):
        e = np.eye(len(z0))[j] * h
        fd = (loss(z0 + e) - loss(z0 - e)) / (2 * h)
        print(f"dL/dz[{name}]: implicit {ev.grad[j]:.12e}, central differences {fd:.12e}, "
              f"relative {ev.grad[j] / fd - 1:.2e}")
        assert ev.grad[j] == pytest.approx(fd, rel=1e-6)


def _contents(path):
    r = read_calibration(path)
    r["attrs"].pop("wall_seconds")
    return r


def test_same_config_same_result(bed, synthetic, tmp_path):
    # Adam (the default optimizer), a few steps, twice: every dataset and attribute of
    # calibration.h5 and the text of fitted.toml are identical bit for bit.
    dp, _, _ = synthetic
    cfg = _cfg(bed, 'calibration.optimizer="adam"', "calibration.steps=3", data=dp)
    outs = [tmp_path / "a", tmp_path / "b"]
    for out in outs:
        run_job(cfg, str(out), job="calibration", quiet=True)
    a, b = (_contents(str(o / "calibration.h5")) for o in outs)
    assert a.keys() == b.keys()
    for g in a:
        assert a[g].keys() == b[g].keys()
        for k in a[g]:
            if isinstance(a[g][k], np.ndarray):
                np.testing.assert_array_equal(a[g][k], b[g][k], err_msg=f"{g}/{k}")
            else:
                assert a[g][k] == b[g][k], f"{g}/{k}"
    assert (outs[0] / "fitted.toml").read_text() == (outs[1] / "fitted.toml").read_text()
    assert a["attrs"]["steps"] == 3 and len(a["history"]["loss"]) == 4


def test_bed_and_data_sources(bed, tmp_path):
    # a checkpoint laid out as the deposition job writes it ({"state": DEMState}, finished)
    # holds the same bed as bed.h5, bit for bit
    cfg = _cfg(bed)
    a = bed_from_file(cfg, bed)
    assert a.x.shape == (120, 3) and a.source.startswith(bed)

    @pytree_dataclass
    class Spheres:
        x: jnp.ndarray

    @pytree_dataclass
    class State:
        spheres: Spheres

    ck = str(tmp_path / "checkpoint.h5")
    save_checkpoint(ck, {"state": State(Spheres(jnp.asarray(a.x.reshape(120, 1, 3))))},
                    dict(job="deposition", config=config.to_toml(cfg),
                         deposition=dict(stage=10 ** 6, settled=True)))
    b = bed_from_file(cfg, ck)
    np.testing.assert_array_equal(a.x, b.x)
    assert a.radius == b.radius
    save_checkpoint(ck, {"state": State(Spheres(jnp.asarray(a.x.reshape(120, 1, 3))))},
                    dict(job="deposition", config=config.to_toml(cfg),
                         deposition=dict(stage=-1, settled=False)))
    with pytest.raises(config.ConfigError, match="not finished"):
        bed_from_file(cfg, ck)
    with pytest.raises(config.ConfigError, match="domain.size"):
        bed_from_file(config.replace(cfg, "domain.size", [0.016, 0.07, 0.016]), bed)
    # the same points inline, as CSV and as HDF5 (a fluidization results.h5's /summary layout)
    dp, sigma = [1.1, 2.9, 7.5, 14.0, 23.0, 33.0], [0.1] * 6
    csv = tmp_path / "points.csv"
    csv.write_text("# a comment\nU,pressure_drop,uncertainty\n"
                   + "".join(f"{u},{p},{s}\n" for u, p, s in zip(U, dp, sigma)))
    h5 = tmp_path / "points.h5"
    with h5py.File(h5, "w") as f:
        for k, v in (("U", U), ("pressure_drop", dp), ("uncertainty", sigma)):
            f.create_dataset(f"summary/{k}", data=v)
    inline = load_target_data(_cfg(bed, f"calibration.uncertainty={sigma}",
                                   data=dp).calibration)
    for path in (csv, h5):
        got = load_target_data(_cfg(bed, f'calibration.data="{path}"').calibration)
        for k in ("U", "pressure_drop", "uncertainty"):
            np.testing.assert_array_equal(getattr(got, k), getattr(inline, k))
    cut = load_target_data(_cfg(bed, f'calibration.data="{csv}"',
                                "calibration.max_velocity=0.25").calibration)
    np.testing.assert_array_equal(cut.U, U[:3])
    np.testing.assert_allclose(inline.raw_weight, (np.array(dp) / 0.1) ** 2)


# ----------------------------------------------------------------------------------------------
# the command line
# ----------------------------------------------------------------------------------------------
def test_calibrate_command_deposits_fits_and_guards_its_folder(calibration_bed, bed, synthetic,
                                                                tmp_path, capsys):
    # the session's bed came from `fibrejax calibrate` with calibration.bed = "deposit"
    # (conftest.py): its folder holds the four outputs, and the bed it kept gives the same
    # starting model bit for bit when read back
    folder = calibration_bed
    for f in ("bed.h5", "calibration.h5", "calibration.png", "fitted.toml"):
        assert os.path.exists(os.path.join(folder, f))
    r = read_calibration(os.path.join(folder, "calibration.h5"))
    assert r["attrs"]["bed_source"].startswith("deposited from the config")
    _, _, setup = synthetic
    ev = setup.objective(setup.space.z_of(setup.space.base))
    np.testing.assert_array_equal(ev.dp, r["data"]["model_initial"])
    # fitted.toml is config that fibrejax run reads: the fitted floats come back exactly
    fitted = config.load(os.path.join(folder, "fitted.toml"))
    got = dict(fitted.drag.constants)
    for name, v in zip(r["parameters"]["name"], r["parameters"]["final"]):
        assert got[name] == v
    # a second run into the folder is refused (one line, exit 2), the files untouched;
    # --overwrite would remove the bed it reads: refused too
    out = tmp_path / "cal"
    args = ["calibrate", CALIBRATE, "--out", str(out), "--set", "calibration.steps=1",
            "--set", f'calibration.bed="{bed}"']
    assert main(args) == 0
    assert "condition number" in capsys.readouterr().out
    before = (out / "calibration.h5").read_bytes()
    for extra, word in (([], "--overwrite"), (["--set", f'calibration.bed="{out}/bed.h5"',
                                              "--overwrite"], "calibration.bed")):
        shutil.copy(bed, out / "bed.h5")
        assert main(args + extra) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and word in err[0] and "--resume" not in err[0], err
        assert (out / "calibration.h5").read_bytes() == before
    assert main(args + ["--overwrite"]) == 0
    assert not (out / "bed.h5").exists()      # an output of the earlier run, removed


def test_fitted_porosity_knobs_reach_the_coupled_model(bed, synthetic, tmp_path):
    dp, _, _ = synthetic
    out = tmp_path / "knobs"
    run_job(_cfg(bed, 'calibration.parameters=["c0", "porosity_offset"]', "calibration.steps=2",
                 data=dp), str(out), job="calibration", quiet=True)
    r = read_calibration(str(out / "calibration.h5"))
    cfg = config.load(CALIBRATE)
    merged = config.replace(cfg, "gas.porosity_offset",
                            config.load(str(out / "fitted.toml")).gas.porosity_offset)
    assert porosity_from_config(merged)[2] == r["parameters"]["final"][1] != 0.0
    from fibrejax.experiments.fluidization import FluidizationSetup
    assert FluidizationSetup(merged).csys.porosity == porosity_from_config(merged)


@pytest.mark.parametrize("override,key", [
    ('calibration.parameters=["c9"]', "calibration.parameters"),
    ("calibration.velocities=[0.1, 0.2]", "calibration.pressure_drop"),
    ('calibration.bed="no/such/results.h5"', "calibration.bed"),
    ('calibration.data="no/such.csv"', "calibration.data"),
    ("calibration.pressure_drop=[1, 2, 3, 4, 5, -6]", "calibration.pressure_drop"),
    ('calibration.optimizer="sgd"', "calibration.optimizer"),
    ("calibration.lower.c0=0.7", "drag.constants.c0"),
    ("calibration.max_velocity=0.01", "calibration.max_velocity"),
])
def test_bad_calibration_input_exit_2_one_line_no_output(tmp_path, capsys, override, key):
    out = tmp_path / "out"
    rc = main(["calibrate", CALIBRATE, "--out", str(out), "--set", override])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and key in err[0], err
    assert not out.exists()


def test_non_finite_loss_stops_with_exit_3_naming_step_and_parameters(bed, tmp_path, capsys,
                                                                       monkeypatch):
    real = calibration_fit.evaluate
    calls = {"n": 0}

    def poisoned(*args):
        calls["n"] += 1
        dp, loss, grad, steps, ok = real(*args)
        return dp, (loss * np.nan if calls["n"] == 3 else loss), grad, steps, ok

    monkeypatch.setattr(calibration_fit, "evaluate", poisoned)
    out = tmp_path / "nan"
    rc = main(["calibrate", CALIBRATE, "--out", str(out), "--set", f'calibration.bed="{bed}"',
               "--set", 'calibration.optimizer="adam"'])
    err = capsys.readouterr().err
    assert rc == 3
    assert "calibration step 2" in err and "non-finite loss" in err and "c0 = " in err
    r = read_calibration(str(out / "calibration.h5"))
    assert r["attrs"]["status"] == "non-finite" and len(r["history"]["loss"]) == 2


def test_ctrl_c_keeps_the_best_parameters_so_far(bed, synthetic, tmp_path, capsys, monkeypatch):
    # a real SIGINT during the fit (at the bar's third update, after step 2): the fit stops after
    # the evaluation in flight, writes calibration.h5 and fitted.toml with the best parameters
    # so far, exit 130
    import fibrejax.progress
    monkeypatch.setattr(fibrejax.progress, "console_meter",
                        lambda: SignalAt("calibration", signal.SIGINT, 3))
    dp, _, _ = synthetic
    out = tmp_path / "stop"
    rc = main(["calibrate", CALIBRATE, "--out", str(out), "--set", f'calibration.bed="{bed}"',
               "--set", f"calibration.pressure_drop={[float(v) for v in dp]}", "--set",
               'calibration.optimizer="adam"'])
    assert rc == 130
    assert "best parameters" in capsys.readouterr().err
    r = read_calibration(str(out / "calibration.h5"))
    assert r["attrs"]["status"] == "interrupted"
    losses = r["history"]["loss"]
    assert len(losses) == 3
    best = int(np.argmin(losses))
    np.testing.assert_array_equal(r["parameters"]["final"], r["history"]["parameters"][best])
    assert config.load(str(out / "fitted.toml")).drag.constants == tuple(
        sorted(zip(r["parameters"]["name"], r["parameters"]["final"])))
