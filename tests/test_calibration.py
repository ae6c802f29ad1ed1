"""`fibrejax calibrate`: the frozen-bed fit of drag constants and porosity knobs.

Independent references: a synthetic truth (data made by the model with perturbed
constants, which the fit must recover), the law's own scaling symmetry (which predicts the
combination dP-U data cannot determine), Ergun's (1952) equation at the bed's porosity,
central finite differences of the loss, a second identical run (bit for bit). One bed for
all (configs/calibrate.toml, deposited by a calibration once per session: conftest.py),
six target velocities, so every fit shares one compiled program. float64 (conftest.py).
"""
import dataclasses
import functools
import math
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
from fibrejax.jobs import calibration_fit, run_job
from fibrejax.jobs.calibration import (CalibrationSetup, bed_from_file,
                                              load_target_data)
from fibrejax.jobs.calibration_fit import gauss_newton
from fibrejax.io.calibration import read_calibration
from fibrejax.io.checkpoint import save_checkpoint
from fibrejax.scene.gas import porosity_from_config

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
            if isinstance(a[g][k], (np.ndarray, float)):    # NaN (chi2 without sigma) = NaN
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
    # a sweep's checkpoint (fluidization job: one member's deposited bed beside its state)
    # gives the deposited bed, not the state; an ascending sweep's hold checkpoint keeps the
    # state only (fibrejax.jobs.fluidization: the sweep never goes back to the bed), and a
    # run resumed from it too: refused in one line saying what to give instead
    moved = State(Spheres(jnp.asarray(a.x.reshape(120, 1, 3)) + 0.01))
    bed_tree = State(Spheres(jnp.asarray(a.x.reshape(120, 1, 3))))
    sweep = dict(job="fluidization", config=config.to_toml(cfg), stage="sweep")
    save_checkpoint(ck, {"deposited": [bed_tree], "state": [moved]}, sweep)
    np.testing.assert_array_equal(bed_from_file(cfg, ck).x, a.x)
    save_checkpoint(ck, {"state": [moved]}, sweep)
    with pytest.raises(config.ConfigError, match="holds no deposited bed .* results.h5"):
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


def test_analyze_and_plot_read_a_calibrations_folder_and_fitted_toml_runs_as_is(
        calibration_bed, tmp_path, capsys):
    # the file names its job; `fibrejax analyze DIR` / `fibrejax plot DIR` find calibration.h5
    # in the folder and dispatch to the calibration job's summarize / plot
    from fibrejax.jobs import job_for, results_job
    from fibrejax.jobs.calibration import CalibrationJob
    from fibrejax.io.results import read_results
    from fibrejax.scene.build import check_scene
    folder = calibration_bed
    path = os.path.join(folder, "calibration.h5")
    r = read_calibration(path)
    assert r["attrs"]["job"] == "calibration"
    assert results_job(read_results(path, snapshots=False), path) is CalibrationJob
    capsys.readouterr()
    assert main(["analyze", folder]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"calibration: {r['attrs']['status']}, 1 steps")
    assert "fitted to the face pressure drop" in out and "condition number" in out
    for name, v in zip(r["parameters"]["name"], r["parameters"]["final"]):
        assert any(line.split()[:1] == [name] and f"{v:.8g}" in line for line in out.splitlines())
    assert len([line for line in out.splitlines() if line.strip().startswith(("0.", "1."))
                and len(line.split()) == 5]) == len(r["data"]["U"])
    assert main(["plot", folder, "--out", str(tmp_path / "figs")]) == 0
    assert capsys.readouterr().out.split() == [str(tmp_path / "figs" / "calibration.png")]
    assert (tmp_path / "figs" / "calibration.png").stat().st_size > 10_000
    # a calibration.h5 without the attribute (written before it was) is read by its content
    old = tmp_path / "old" / "calibration.h5"
    old.parent.mkdir()
    shutil.copy(path, old)
    with h5py.File(old, "a") as f:
        del f.attrs["job"]
    assert main(["analyze", str(old.parent)]) == 0
    assert capsys.readouterr().out == out
    # fitted.toml is a whole config: it loads, passes the scene's static checks, runs the
    # scene (not the fit again) and differs from the calibration's config by the fitted keys only
    fitted = config.load(os.path.join(folder, "fitted.toml"))
    check_scene(fitted)
    assert job_for(fitted) is not CalibrationJob
    stored = config.to_dict(config.loads(r["attrs"]["config"]))
    got = config.to_dict(fitted)
    assert got["drag"]["constants"] == dict(stored["drag"]["constants"], **dict(
        zip(r["parameters"]["name"], map(float, r["parameters"]["final"]))))
    for t in (stored, got):
        t["drag"].pop("constants")
    assert got == stored


@pytest.mark.parametrize("columns, where", [
    (("U", "pressure_drop", "sigma"), "csv"),
    (("U", "pressure_drop", "pressure_drop_std"), "csv"),
    (("U", "pressure_drop_plenum", "Uncertainty"), "csv"),
    (("U", "pressure_drop", "sigma"), "h5"),
    (("U", "pressure_drop", "uncertainty_Pa"), "h5:summary"),
])
def test_an_uncertainty_column_not_named_as_documented_is_refused(tmp_path, columns, where):
    # never silently dropped (the fit would then run unweighted, without chi^2): refused,
    # one line naming the columns found
    values = {"U": U, "pressure_drop": [1.0 + k for k in range(6)]}
    if where == "csv":
        path = tmp_path / "points.csv"
        path.write_text(",".join(columns) + "\n" + "".join(
            f"{u},{1 + k},0.1\n" for k, u in enumerate(U)))
    else:
        path = tmp_path / "points.h5"
        group = "summary/" if where.endswith("summary") else ""
        with h5py.File(path, "w") as f:
            for c in columns:
                f.create_dataset(group + c, data=values.get(c, [0.1] * 6))
    cfg = config.load(CALIBRATE, [f'calibration.data="{path}"'])
    with pytest.raises(config.ConfigError) as e:
        load_target_data(cfg.calibration)
    msg = str(e.value)
    assert e.value.key == "calibration.data" and "\n" not in msg
    assert f"columns found: {', '.join(sorted(columns) if where != 'csv' else columns)}" in msg
    assert f"{columns[2]} looks like an uncertainty: name it 'uncertainty'" in msg


def test_a_fluidization_results_summary_is_data_whatever_else_it_holds(tmp_path):
    # a fluidization's /summary: pressure_drop_std (a hold's fluctuation, not an
    # uncertainty) and the other datasets beside the columns are not refused
    path = tmp_path / "results.h5"
    with h5py.File(path, "w") as f:
        for k, v in (("U", U), ("pressure_drop", [1.0 + k for k in range(6)]),
                     ("pressure_drop_plenum", [1.1 + k for k in range(6)]),
                     ("pressure_drop_std", [0.1] * 6), ("bed_height_std", [0.1] * 6)):
            f.create_dataset(f"summary/{k}", data=v)
    got = load_target_data(config.load(CALIBRATE, [f'calibration.data="{path}"',
                                                   'calibration.pressure="plenum"']).calibration)
    np.testing.assert_array_equal(got.pressure_drop, [1.1 + k for k in range(6)])
    assert got.uncertainty is None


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
    from fibrejax.jobs.fluidization import FluidizationSetup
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
    ('calibration.pressure="inlet"', "calibration.pressure"),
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


@pytest.mark.slow   # it recompiles the fit's gradient twice (clear_caches): minutes on 2 cores
def test_an_adjoint_gmres_that_does_not_converge_stops_the_fit(bed, synthetic, tmp_path, capsys,
                                                               monkeypatch):
    # issue 21, part 2: the gradient's linear solve (I - dG/dg)^T lambda = dL/dg*, GMRES in
    # fibrejax.fixed_point, given one iteration and an unreachable tolerance, fails; the
    # parameter cotangent is then NaN by design, and the fit must stop with exit 3 naming a
    # non-finite gradient at its first step, never step on with it
    import jax
    import lineax
    real = lineax.GMRES
    monkeypatch.setattr(lineax, "GMRES", lambda **kw: real(**dict(kw, rtol=1e-300, max_steps=1,
                                                                   restart=1,
                                                                   stagnation_iters=1)))
    jax.clear_caches()                      # the compiled gradient must be traced again
    dp, _, _ = synthetic
    out = tmp_path / "gmres"
    rc = main(["calibrate", CALIBRATE, "--out", str(out), "--set", f'calibration.bed="{bed}"',
               "--set", f"calibration.pressure_drop={[float(v) for v in dp]}"])
    err = capsys.readouterr().err
    assert rc == 3, err
    assert "non-finite gradient" in err and "calibration step" in err
    monkeypatch.undo()
    jax.clear_caches()                      # the next tests get the real solver back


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


# ----------------------------------------------------------------------------------------------
# coverage of the standard errors (issue 20): the covariance against the scatter of many fits
# ----------------------------------------------------------------------------------------------
NOISE = (0.01, 0.03)        # relative noise of the synthetic data: 1-3 % of the true dp
COVERAGE_TAIL = 5e-4        # each fraction must lie inside its binomial 99.9 % central interval


def _noisy_data(rng, dp_true, m, sigma_given):
    """m data sets D = dp* + sigma xi (xi standard normal), sigma = rho dp*: with sigma given,
    rho drawn per point from U(1 %, 3 %) (uneven weights); without, one rho per data set (the
    relative errors the residual-scaled covariance assumes are alike)."""
    n = len(dp_true)
    shape = (m, n) if sigma_given else (m, 1)
    sigma = rng.uniform(*NOISE, size=shape) * np.ones((1, n)) * dp_true
    return dp_true + sigma * rng.standard_normal((m, n)), sigma


def _coverage_reference(dof, sigma_given):
    """The fractions of fits with |error| < 1 and < 2 standard errors that a true covariance
    gives: the normal's 0.6827, 0.9545 when sigma is given (errors / s.e. ~ N(0, 1)); with
    the residual-scaled covariance s^2 H^-1, s^2 from dof = n - P residuals, error / s.e. is
    Student's t with dof degrees of freedom (for dof = 4: 0.6261, 0.8839)."""
    from scipy import stats
    dist = stats.norm if sigma_given else stats.t(dof)
    return np.array([2 * dist.cdf(k) - 1 for k in (1.0, 2.0)])


def _check_coverage(err, se, dof, sigma_given, names, label):
    """Per constant: the fractions of |err| < k se, k = 1, 2, inside the binomial central
    99.9 % interval of the reference fractions (scipy.stats.binom). Returns the fractions."""
    from scipy import stats
    m = err.shape[0]
    ref = _coverage_reference(dof, sigma_given)
    frac = np.array([[np.mean(np.abs(err[:, j]) < k * se[:, j]) for k in (1.0, 2.0)]
                     for j in range(err.shape[1])])
    bounds = np.array([[stats.binom.ppf(q, m, p) / m for q in (COVERAGE_TAIL, 1 - COVERAGE_TAIL)]
                       for p in ref])
    for j, name in enumerate(names):
        print(f"{label}: {name}: |error| < 1 s.e. {frac[j, 0]:.3f}, < 2 s.e. {frac[j, 1]:.3f} "
              f"of {m} fits; reference {ref[0]:.4f}, {ref[1]:.4f}, bounds "
              f"[{bounds[0, 0]:.3f}, {bounds[0, 1]:.3f}], [{bounds[1, 0]:.3f}, "
              f"{bounds[1, 1]:.3f}]")
    ok = (frac >= bounds[:, 0]) & (frac <= bounds[:, 1])
    assert ok.all(), f"{label}: coverage {frac} outside {bounds}"
    return frac


def _analyse_fits(J, D, sigma, theta, model, sigma_given, names):
    """gauss_newton of every fit: (standard errors [m, P], chi^2 / dof [m])."""
    se, chi2 = [], []
    for k in range(D.shape[0]):
        w = (D[k] / sigma[k]) ** 2 if sigma_given else np.ones(D.shape[1])
        gn = gauss_newton(J[k], D[k], w, (model[k] - D[k]) / D[k], theta[k], sigma_given, names)
        se.append(gn["standard_error"])
        chi2.append(gn["chi2_per_dof"])
    return np.array(se), np.array(chi2)


def test_standard_errors_cover_the_scatter_of_linearised_fits(synthetic):
    # Reference: the scatter of 2000 least-squares fits per case of the model linearised at
    # the truth (dp = dp* + J* d theta, J* the job's implicit Jacobian at the synthetic
    # truth), to data with 1-3 % noise: for that linear model the standard errors of a
    # correct covariance cover the errors with the normal's (sigma given) or Student's t
    # (residual-scaled, 4 dof) probabilities exactly, so the fractions must lie inside their
    # binomial 99.9 % intervals (+-0.03 at 2000 fits). This checks gauss_newton (the
    # scaling, s^2, its dof, the weights) against sampling; the nonlinear fits of the real
    # model are the slow test below. The old formula (divided by the scales where it must
    # multiply) gives c1's s.e. 1/c1^2 = 1/16.6 of the true one: c1 covered by 1 s.e. in ~5 %
    # of fits, c0's 1/c0^2 = 1.9x too large: covered in ~95 %.
    dp_true, truth, setup = synthetic
    sp = setup.space
    names = sp.fitted_names
    theta_true = np.array([truth[p.index] for p in sp.fitted])
    J = setup.objective.jacobian(truth)
    n, P = J.shape
    rng = np.random.default_rng(20)
    m = 2000
    for sigma_given in (True, False):
        D, sigma = _noisy_data(rng, dp_true, m, sigma_given)
        W = 1.0 / sigma ** 2 if sigma_given else 1.0 / D ** 2
        H = np.einsum("ni,mn,nj->mij", J, W, J)
        g = np.einsum("ni,mn->mi", J, W * (D - dp_true))
        delta = np.linalg.solve(H, g[..., None])[..., 0]
        model = dp_true + delta @ J.T
        theta = theta_true + delta
        se, chi2 = _analyse_fits(np.broadcast_to(J, (m, n, P)), D, sigma, theta, model,
                                 sigma_given, names)
        label = f"linearised, sigma {'given' if sigma_given else 'not given'}"
        _check_coverage(delta, se, n - P, sigma_given, names, label)
        if sigma_given:
            # chi^2 / dof of a true sigma: mean 1, standard deviation sqrt(2 / dof) per fit,
            # of the mean of m fits sqrt(2 / (dof m)) = 0.016: within 4 of those of 1
            print(f"{label}: mean chi^2 / dof {np.mean(chi2):.4f}")
            assert abs(np.mean(chi2) - 1) < 4 * math.sqrt(2 / ((n - P) * m))


@functools.partial(jax.jit, static_argnames=("settings", "n_law", "index"))
def _batched_dp_and_jacobian(settings, n_law, model, truth_full, index, theta):
    """For every row of theta [m, P] (the fitted parameters at the positions ``index`` of the
    full vector, the others at truth_full): dp [m, n], J = d dp / d theta [m, n, P] (n reverse
    passes of the implicit gradient, vmapped) and converged [m, n]: one program."""
    n = model.U.shape[0]

    def one(t):
        def f(th):
            dp, _, ok = calibration_fit.bed_pressure_drops(
                settings, model, truth_full.at[jnp.asarray(index)].set(th), n_law)
            return dp, ok

        dp, vjp, ok = jax.vjp(f, t, has_aux=True)
        return dp, jax.vmap(lambda e: vjp(e)[0])(jnp.eye(n, dtype=dp.dtype)), ok

    return jax.vmap(one)(theta)


def _gauss_newton_fits(setup, truth, dp_true, J_true, D, sigma, sigma_given, iterations=2):
    """Fit every data set [m, n] by Gauss-Newton from the truth: the first step with the
    truth's dp and J, then ``iterations`` evaluations of the vmapped program, each followed
    by a step; returns (theta [m, P], dp [m, n], J [m, n, P], last step / s.e. [m, P])."""
    sp = setup.space
    index = tuple(p.index for p in sp.fitted)
    theta = np.tile([truth[i] for i in index], (D.shape[0], 1))
    dp, J = np.broadcast_to(dp_true, D.shape), np.broadcast_to(J_true, D.shape + J_true.shape[1:])
    for it in range(iterations + 1):
        W = 1.0 / sigma ** 2 if sigma_given else 1.0 / D ** 2
        H = np.einsum("mni,mn,mnj->mij", J, W, J)
        g = np.einsum("mni,mn->mi", J, W * (D - dp))
        step = np.linalg.solve(H, g[..., None])[..., 0]
        if it == iterations:
            return theta, dp, J, step / np.sqrt(np.einsum("mii->mi", np.linalg.inv(H)))
        theta = theta + step
        dp, J, ok = (np.asarray(o) for o in _batched_dp_and_jacobian(
            setup.settings, sp.n_law, setup.model, jnp.asarray(truth), index,
            jnp.asarray(theta)))
        assert ok.all()


@pytest.mark.slow   # ~5 min on 2 cores: 400 nonlinear fits of the real model
def test_standard_errors_cover_the_scatter_of_nonlinear_fits(synthetic):
    # Reference: the known truth of synthetic data. 200 data sets per case, dp* of the frozen
    # bed's steady model at the synthetic truth with 1-3 % noise, each fitted to convergence
    # by Gauss-Newton on the real model (every dp and Jacobian of all 200 fits in one vmapped
    # program: the implicit gradient's reverse passes), the job's gauss_newton at each fit.
    # Bounds: every fraction inside its binomial 99.9 % interval (about +-0.11 at 200 fits) of
    # the normal's 0.6827 / 0.9545 (sigma given) or Student's t's 0.6261 / 0.8839 (4 dof,
    # residual-scaled). Converged: the last Gauss-Newton step < 1e-3 s.e. for every fit.
    dp_true, truth, setup = synthetic
    sp = setup.space
    names = sp.fitted_names
    J_true = setup.objective.jacobian(truth)
    n, P = J_true.shape
    rng = np.random.default_rng(2020)
    m = 200
    for sigma_given in (True, False):
        D, sigma = _noisy_data(rng, dp_true, m, sigma_given)
        theta, dp, J, last = _gauss_newton_fits(setup, truth, dp_true, J_true, D, sigma,
                                                sigma_given)
        assert np.max(np.abs(last)) < 1e-3
        se, chi2 = _analyse_fits(J, D, sigma, theta, dp, sigma_given, names)
        err = theta - np.array([truth[p.index] for p in sp.fitted])
        label = f"nonlinear fits, sigma {'given' if sigma_given else 'not given'}"
        _check_coverage(err, se, n - P, sigma_given, names, label)
        if sigma_given:
            # mean chi^2 / dof of 200 fits: 1 +- sqrt(2 / (4 * 200)) = 0.05; within 4 of those
            print(f"{label}: mean chi^2 / dof {np.mean(chi2):.4f}")
            assert abs(np.mean(chi2) - 1) < 4 * math.sqrt(2 / ((n - P) * m))


def test_gauss_newton_covariance_is_the_inverse_and_chi2_is_judged():
    # References: numpy's direct inverse of J^T W J (not the eigen route of gauss_newton) for
    # a 3-parameter problem whose constants differ by 1e3 in size (the scaling the old
    # formula got wrong: it divided by a_j a_k where it must multiply), and scipy's chi^2
    # distribution for chi2_cdf. Tolerances: 1e-10 relative (round-off of a condition number
    # ~1e3 inverse); chi2_cdf 1e-12 absolute (its series stops at 1e-16 of the sum).
    from scipy import stats
    rng = np.random.default_rng(7)
    n, theta = 9, np.array([0.02, 3.0, 40.0])
    J = rng.normal(size=(n, 3)) / theta           # each column ~ 1 / theta_j (Pa per unit)
    D = rng.uniform(1.0, 10.0, n)
    sigma = 0.02 * D
    w = (D / sigma) ** 2
    r = 0.02 * rng.normal(size=n)
    gn = gauss_newton(J, D, w, r, theta, True, ["a", "b", "c"])
    want = np.linalg.inv(J.T @ (J / sigma[:, None] ** 2))
    np.testing.assert_allclose(gn["covariance"], want, rtol=1e-10)
    np.testing.assert_allclose(gn["standard_error"], np.sqrt(np.diag(want)), rtol=1e-10)
    gn1 = gauss_newton(J, D, np.ones(n), r, theta, False)
    np.testing.assert_allclose(gn1["covariance"], np.sum(r ** 2) / (n - 3)
                               * np.linalg.inv(J.T @ (J / D[:, None] ** 2)), rtol=1e-10)
    assert gn["weak_directions"] == 0 and gn["determined"].all() and gn["undetermined"] == ""
    for x, k in ((0.3, 1), (4.0, 4), (12.5, 6), (60.0, 40)):
        assert calibration_fit.chi2_cdf(x, k) == pytest.approx(stats.chi2.cdf(x, k), abs=1e-12)
    # chi^2 / dof: r / sigma of N(0, 1) draws gives 1.9 (P(chi^2_6 > 11.4) = 0.076): not far;
    # sigma 5x too small (chi^2 / dof 48, P ~ 1e-58) or 5x too large (0.076, P(chi^2_6 <
    # 0.46) = 1.7e-3) is said to be far (either tail below 0.005)
    r1 = rng.normal(size=n) * sigma / D
    assert not gauss_newton(J, D, w, r1, theta, True)["chi2_far"]
    for f in (5.0, 0.2):
        far = gauss_newton(J, D, w, f * r1, theta, True)
        assert far["chi2_far"], far["chi2_per_dof"]
    # nearly dependent columns: one weak direction, named in words, the three parameters
    # flagged; its standard errors are those of the full inverse (large), no pseudo-inverse
    Jw = J.copy()
    Jw[:, 2] = (J[:, 0] * theta[0] + J[:, 1] * theta[1]) / theta[2] * (1 + 1e-5 * rng.normal(size=n))
    weak = gauss_newton(Jw, D, w, r, theta, True, ["a", "b", "c"])
    assert weak["weak_directions"] == 1 and not weak["determined"].any()
    assert weak["undetermined"].startswith("a, b, c are not separately determined")
    # the direct inverse of the unscaled H (condition number 5e17 here, 1.3e12 scaled) carries
    # round-off far above gauss_newton's (2.5e-5 of its entries measured): 1e-3
    Hw = Jw.T @ (Jw / sigma[:, None] ** 2)
    np.testing.assert_allclose(weak["covariance"], np.linalg.inv(Hw), rtol=1e-3)
    assert np.all(weak["standard_error"] / theta > 100 * gn["standard_error"] / theta)


def test_plenum_pressure_is_the_face_pressure_plus_the_inlet_momentum_excess(bed, synthetic,
                                                                            tmp_path):
    # Reference: the plenum's pressure drop dP_face + rho_g U^2 <1/eps_in - 1> of
    # fibrejax.analysis.plenum_pressure_drop (the momentum balance across the distributor
    # face whose budget closure tests/test_budget.py checks), applied to the face model's dp
    # with the inlet face porosities of the bed's own mapping. The two models share the same
    # steady state, so they must agree to round-off: 1e-12 relative.
    from fibrejax.analysis import plenum_pressure_drop
    _, truth, face = synthetic
    assert face.settings.pressure == "face"          # configs/calibrate.toml fits Ergun's
    cfg = config.replace(face.cfg, "calibration.pressure", "plenum")
    plenum = CalibrationSetup(cfg, face.bed)
    assert plenum.settings == dataclasses.replace(face.settings, pressure="plenum")

    def forward(s):      # the forward program only (compiles in seconds, not the gradient's)
        return np.asarray(jax.jit(lambda th: calibration_fit.bed_pressure_drops(
            s.settings, s.model, th, s.space.n_law)[0])(jnp.asarray(truth)))

    dp_face, dp_plenum = forward(face), forward(plenum)
    np.testing.assert_allclose(dp_face, face.objective._run(truth, 0.0, np.zeros(len(U)))[0],
                               rtol=1e-12)   # the same steady state in the gradient's program
    geom = bed_geometry(jnp.asarray(face.bed.x), face.bed.radius, face.grid)
    eps_in = np.asarray(geom.eps_f[1])[:, 0, :]
    want = np.asarray(plenum_pressure_drop(dp_face, np.array(U), eps_in, cfg.gas.rho_g))
    print(f"\nplenum / face - 1 at U = {U}: {dp_plenum / dp_face - 1}")
    np.testing.assert_allclose(dp_plenum, want, rtol=1e-12)
    assert np.all(dp_plenum > dp_face)
    # a fluidization's results.h5 as data: /summary holds both; the pressure named is read,
    # and said in the data source; a file holding only the other is refused naming the key
    h5 = tmp_path / "results.h5"
    with h5py.File(h5, "w") as f:
        for k, v in (("U", U), ("pressure_drop", dp_face), ("pressure_drop_plenum", dp_plenum)):
            f.create_dataset(f"summary/{k}", data=v)
    for pressure, want_dp in (("plenum", dp_plenum), ("face", dp_face)):
        got = load_target_data(_cfg(bed, f'calibration.data="{h5}"',
                                    f'calibration.pressure="{pressure}"').calibration)
        np.testing.assert_array_equal(got.pressure_drop, want_dp)
        assert f"the {pressure} pressure drop" in got.source
    csv = tmp_path / "plenum.csv"
    csv.write_text("U,pressure_drop_plenum\n" + "".join(f"{u},{p}\n" for u, p in zip(U, dp_plenum)))
    with pytest.raises(config.ConfigError, match="calibration.pressure.*holds the plenum"):
        load_target_data(_cfg(bed, f'calibration.data="{csv}"',
                              'calibration.pressure="face"').calibration)
    with h5py.File(h5, "w") as f:
        f.create_dataset("U", data=U)
        f.create_dataset("pressure_drop", data=dp_face).attrs["pressure"] = "face"
    with pytest.raises(config.ConfigError, match="calibration.pressure.*holds the face"):
        load_target_data(_cfg(bed, f'calibration.data="{h5}"',
                              'calibration.pressure="plenum"').calibration)


def test_a_combination_the_data_cannot_fix_is_said_and_not_presented_as_a_result(
        bed, synthetic, tmp_path, capsys):
    # Reference: the law's scaling symmetry (test_what_dp_u_data_cannot_separate): fitting
    # c0, c1 and chi0 to dP(U) of one bed leaves 0.64 c0 + 0.64 c1 - 0.43 chi0 (relative
    # changes) nearly free: eigenvalue ~5e-9 of the largest, below ILL_CONDITIONED = 1e-6.
    # The table, calibration.h5 and fitted.toml must say so in words, flag the three values,
    # and the loss profile must be flat along that direction: along the weakest direction
    # the loss rises by less than 3e-3 of its rise along the strongest over the same +-20 %
    # (2.8e-4 measured: after 3 steps the fit is not at the valley's floor, so the loss still
    # has a slope along it; at a minimum the eigenvalue ratio would give ~5e-9; a direction
    # off the valley by a few degrees would give > 1e-2).
    dp, _, _ = synthetic
    out = tmp_path / "three"
    cfg = _cfg(bed, 'calibration.parameters=["c0", "c1", "chi0"]', "calibration.steps=3",
               data=dp)
    r = run_job(cfg, str(out), job="calibration", quiet=False)
    table = capsys.readouterr().out
    print(table)
    assert r["weak_directions"] == 1 and not r["determined"].any()
    assert "c0, c1, chi0 are not separately determined" in r["undetermined"]
    assert "NOT A RESULT" in table and "c0, c1, chi0 are not separately determined" in table
    assert "fitted to the face pressure drop" in table
    cal = read_calibration(str(out / "calibration.h5"))
    assert cal["attrs"]["undetermined"] == r["undetermined"]
    assert cal["attrs"]["pressure"] == "face"
    np.testing.assert_array_equal(cal["parameters"]["determined"], [0, 0, 0])
    assert "NOT DETERMINED" in (out / "fitted.toml").read_text()
    prof = cal["profile"]
    rise = {k: np.nanmax(prof[k]) - np.nanmin(prof[k]) for k in ("loss_weakest",
                                                                  "loss_strongest")}
    print(f"loss rise over +-20 %: weakest {rise['loss_weakest']:.3g}, strongest "
          f"{rise['loss_strongest']:.3g}")
    assert rise["loss_weakest"] < 3e-3 * rise["loss_strongest"]
    # c0 and c1 alone: determined, no profile, no words
    r2 = run_job(_cfg(bed, "calibration.steps=1", data=dp), str(tmp_path / "two"),
                 job="calibration", quiet=True)
    assert r2["weak_directions"] == 0 and r2["determined"].all() and r2["undetermined"] == ""
    assert "profile" not in read_calibration(str(tmp_path / "two" / "calibration.h5"))
