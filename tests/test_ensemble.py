"""Ensembles (`fibrejax sweep`, the ensemble job): the members of one batched program against
independent references.

References: the serial runs of the members' configs (`run_job` of each, one at a time), a
run without the member that fails, the unsharded run (for the sharded one), the members'
own time steps (for the shared one). Tolerances: float64 throughout; the batched program
does the serial program's arithmetic lane by lane, so the members equal the serial runs to
round-off (measured 1e-17 m in the positions, 1e-14 Pa in the pressure drop over the
horizon here, 800 DEM steps of deposition and 43 gas steps of sweep, before the bed's
chaos can grow round-off); the bound asked is 1e-10 of the box (5e-12 m) and 1e-10 of the
bed weight per area. Where the claim is bit-identity (a masked member, the sharded run)
the check is exact.
"""
import os
import subprocess
import sys

import jax.numpy as jnp
import numpy as np
import pytest

from fibrejax import config, set_precision
from fibrejax.cli import main
from fibrejax.jobs import JOBS, job_for, run_job
from fibrejax.jobs.ensemble import member_configs, member_scenes
from fibrejax.io.results import read_results

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
QUICK = os.path.join(ROOT, "configs", "quickstart.toml")
# 20 AR-4 fibres, 0.02 s of deposition (800 steps), one hold of 0.02 s at 0.8 m/s; dem.dt
# given, so that every member's serial run has the step the ensemble shares
TINY = ["fibres.n_fibres=20", "domain.size=[0.03, 0.05, 0.015]", "deposition.time=0.02",
        "dem.dt=2.5e-5", "protocol.velocities=[0.8]", "protocol.hold_time=0.02",
        "protocol.average_time=0.01", "output.series_interval=0.005",
        "output.snapshot_interval=0.01", 'fidelity.precision="float64"']
E_B = [4.4e5, 4.4e4, 4.4e3]
LY = 0.05


@pytest.fixture(autouse=True)
def _keep_float64():
    # the command line switches precision per config; the rest of the suite runs in float64
    yield
    set_precision("float64")


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """The ensemble over E_b through the command line, and each member's serial run."""
    out = tmp_path_factory.mktemp("sweep")
    args = ["sweep", QUICK, "--vary", "material.E_b=" + ",".join(f"{e:g}" for e in E_B),
            "--out", str(out / "ens")] + sum((["--set", t] for t in TINY), [])
    assert main(args) == 0
    base = config.load(QUICK, TINY)
    for k, E in enumerate(E_B):
        run_job(config.replace(base, "material.E_b", E), str(out / f"serial{k}"), quiet=True)
    ens = read_results(str(out / "ens" / "results.h5"))
    serial = [read_results(str(out / f"serial{k}" / "results.h5")) for k in range(len(E_B))]
    return out, ens, serial


@pytest.mark.slow
def test_members_equal_the_serial_runs(sweep):
    out, ens, serial = sweep
    assert len(ens["members"]) == len(E_B)
    W = serial[0]["attrs"]["bed_weight_per_area"]
    for k, (m, s) in enumerate(zip(ens["members"], serial)):
        assert len(m["particles"]) == len(s["particles"]) == 6
        dx = max(np.max(np.abs(a["position"] - b["position"]))
                 for a, b in zip(m["particles"], s["particles"]))
        ddp = np.max(np.abs(m["timeseries"]["pressure_drop"] - s["timeseries"]["pressure_drop"]))
        print(f"member {k}: max |x - x_serial| = {dx:.2e} m, |dP - dP_serial| = {ddp:.2e} Pa")
        assert dx <= 1e-10 * LY
        assert ddp <= 1e-10 * W
        np.testing.assert_allclose(m["timeseries"]["fibre_height"],
                                   s["timeseries"]["fibre_height"], rtol=0, atol=1e-10 * LY)
        np.testing.assert_allclose(m["deposition"]["kinetic_energy"],
                                   s["deposition"]["kinetic_energy"], rtol=1e-9)
        for key in ("time", "U"):
            np.testing.assert_array_equal(m["timeseries"][key], s["timeseries"][key])
        assert m["attrs"]["dt_dem"] == s["attrs"]["dt_dem"]
        assert m["attrs"]["n_sub"] == s["attrs"]["n_sub"]
    # E_b matters: the members' beds differ far beyond the tolerance
    a, b = ens["members"][0]["particles"][-1], ens["members"][2]["particles"][-1]
    assert np.max(np.abs(a["position"] - b["position"])) > 1e-6


@pytest.mark.slow
def test_the_file_holds_every_member_and_analyze_reads_it(sweep, capsys):
    out, ens, serial = sweep
    e = ens["ensemble"]
    np.testing.assert_array_equal(e["values"], E_B)
    assert ens["units"]["ensemble/values"] == "Pa" and e["attrs"]["vary"] == "material.E_b"
    assert list(e["failed"]) == [0, 0, 0]
    assert ens["attrs"]["n_members"] == 3 and "stiffest" in ens["attrs"]["clocks"]
    for m, s in zip(ens["members"], serial):
        for group in ("summary", "timeseries", "deposition", "orientation", "forces"):
            assert set(m[group]) == set(s[group]), group
        assert len(m["gas"]) == len(s["gas"]) > 0
        assert config.loads(m["attrs"]["config"]) == config.loads(s["attrs"]["config"])
    xdmf = (out / "ens" / "results.xdmf").read_text()
    assert "member_00002_particles" in xdmf and "/members/00001/gas/" in xdmf
    assert main(["analyze", str(out / "ens")]) == 0
    text = capsys.readouterr().out
    assert "3 members varying material.E_b" in text and text.count("U_mf =") == 3
    assert main(["plot", str(out / "ens")]) == 0
    pngs = capsys.readouterr().out.split()
    assert {os.path.basename(p) for p in pngs} >= {"pressure_drop.png", "bed_expansion.png",
                                                   "orientation.png", "mixing.png",
                                                   "deformation.png", "umf.png"}
    # a second sweep into the folder is refused, as a run is
    assert main(["sweep", QUICK, "--vary", "material.E_b=1e5,1e4", "--out",
                 str(out / "ens")] + sum((["--set", t] for t in TINY), [])) == 2
    assert "--resume" in capsys.readouterr().err


def test_the_step_is_the_stiffest_members():
    # Without dem.dt each member's own step differs (eq 3.1's bond limit falls with E_b);
    # every member gets the smallest, which is member 0's (the stiffest bonds).
    cfg = config.replace_keys(config.load(QUICK, [t for t in TINY if not t.startswith("dem.dt")]),
                              {"ensemble.vary": "material.E_b", "ensemble.values": E_B})
    assert job_for(cfg) is JOBS.get("ensemble")
    cfgs = member_configs(cfg)
    own = [config.replace(cfg, "material.E_b", E) for E in E_B]
    from fibrejax.scene.build import params_from_config, time_step
    own_dt = [time_step(c, params_from_config(c)) for c in own]
    scenes, reported = member_scenes(cfgs, "material.E_b")
    np.testing.assert_allclose(reported, own_dt, rtol=1e-15)
    assert own_dt[0] < own_dt[1] < own_dt[2]
    assert {sc.dt for sc in scenes} == {own_dt[0]}
    # a member's config is the serial run's (its [ensemble] cleared)
    assert cfgs[1] == config.replace(config.replace_keys(
        cfg, {"ensemble.vary": "", "ensemble.values": []}), "material.E_b", E_B[1])


@pytest.mark.parametrize("vary,key", [
    ("fibres.n_fibres=10,20", "fibres.n_fibres"),         # static: a shape
    ("grid.cell_size=2,3", "grid.cell_size"),
    ("material.colour=1,2", "material.colour"),           # unknown
    ("drag.constants.c9=1,2", "drag.constants.c9"),       # not a constant of the law
    ("material.E_b=1e5,-1", "material.E_b"),              # out of range
    ("material.E_b=1e5,soft", "--vary"),                  # not a number
    ("material.E_b", "--vary"),
])
def test_bad_vary_is_refused_in_one_line(tmp_path, capsys, vary, key):
    out = tmp_path / "out"
    rc = main(["sweep", QUICK, "--vary", vary, "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and key in err[0], err
    assert not out.exists()
    assert main(["sweep", QUICK, "--out", str(out)]) == 2           # nothing to vary
    assert "--vary" in capsys.readouterr().err


@pytest.mark.slow   # three batched and serial depositions: ~65 s of the default suite's ~10 min
def test_a_failing_member_is_masked_and_the_others_are_bit_identical():
    # Member 1 falls under 10^4 g: within the first chunk its kinetic energy passes the
    # runaway limit. It is reported and masked; the others go on, bit for bit what the
    # ensemble without it computes.
    from fibrejax.runner import DEMProgram, Ensemble
    from fibrejax.scene.build import build_scene
    sc = build_scene(config.load(QUICK, TINY + ["gas.enabled=false"]))
    good = [DEMProgram.create(sc.system, sc.params.replace(E_b=jnp.asarray(E)), sc.dt,
                              max_kinetic_energy=1e-2) for E in E_B]
    bad = DEMProgram.create(sc.system, sc.params.replace(gravity=jnp.asarray([0.0, -1e5, 0.0])),
                            sc.dt, max_kinetic_energy=1e-2)
    with_bad = Ensemble(4)
    reports = []
    with_bad.on_failure = lambda m, msg: reports.append((m, msg))
    a = with_bad.advance(good[:1] + [bad] + good[1:], with_bad.stack([sc.state] * 4), 600,
                         chunk=200).state
    without = Ensemble(3)
    b = without.advance(good, without.stack([sc.state] * 3), 600, chunk=200).state
    assert [m for m, _ in reports] == [1] and "runaway kinetic energy" in reports[0][1]
    assert list(with_bad.live) == [True, False, True, True] and 1 in with_bad.failed
    for ka, kb in ((0, 0), (2, 1), (3, 2)):
        for leaf in ("x", "v", "w"):
            np.testing.assert_array_equal(np.asarray(getattr(a.spheres, leaf)[ka]),
                                          np.asarray(getattr(b.spheres, leaf)[kb]))


@pytest.mark.slow
def test_a_member_that_fails_in_a_sweep_leaves_nan_rows(sweep, tmp_path, monkeypatch, capsys):
    # The sweep of the fixture through the command line, with member 1's state poisoned
    # (NaN) at the start of the hold: the run goes on, says so, marks member 1 failed with
    # NaN rows; members 0 and 2 are bit for bit the healthy sweep's. Compared with: the
    # healthy sweep (the fixture), the documented exit status of a partial sweep (4,
    # docs/ensembles.md; it was 0 before), and the member's name in `analyze`'s table and
    # in every plot's legend.
    from fibrejax.cli import PARTIAL
    from fibrejax.runner import ensemble as ens_mod
    real = ens_mod.Ensemble.stack

    def poisoned(self, trees, strict=False):
        out = real(self, trees, strict)
        if hasattr(out, "gas_force") and not strict:
            x = out.dem.spheres.x.at[1, 0, 0, 1].set(np.nan)
            out = out.replace(dem=out.dem.replace(spheres=out.dem.spheres.replace(x=x)))
        return out

    monkeypatch.setattr(ens_mod.Ensemble, "stack", poisoned)
    out = tmp_path / "poisoned"
    args = ["sweep", QUICK, "--vary", "material.E_b=" + ",".join(f"{e:g}" for e in E_B),
            "--out", str(out)] + sum((["--set", t] for t in TINY), [])
    capsys.readouterr()
    assert PARTIAL == 4 and main(args) == PARTIAL
    said = capsys.readouterr()
    assert any(t.startswith("member 1 (material.E_b = 44000): failed and is masked")
               and "non-finite" in t for t in (said.out + said.err).splitlines()), said
    last = said.err.strip().splitlines()[-1]
    assert last.startswith("fibrejax: partial sweep: member 1 of 3 failed") and "4" in last
    res = read_results(str(out / "results.h5"))
    assert list(res["ensemble"]["failed"]) == [0, 1, 0]
    assert np.isnan(res["members"][1]["summary"]["pressure_drop"]).all()
    healthy = sweep[1]
    for k in (0, 2):
        for key in ("pressure_drop", "bed_height", "fibre_height"):
            np.testing.assert_array_equal(res["members"][k]["timeseries"][key],
                                          healthy["members"][k]["timeseries"][key])
    # the table: member 1 FAILED (the others ok), and the failure's line
    assert main(["analyze", str(out)]) == 0
    table = capsys.readouterr().out.splitlines()
    status = {int(line.split()[0]): line.split()[-1] for line in table
              if line.strip() and line.split()[0].isdigit() and line.split()[-1] in ("ok", "FAILED")}
    assert status == {0: "ok", 1: "FAILED", 2: "ok"}, table
    assert any(line.startswith("failed: member 1 (material.E_b = 44000)") for line in table)
    # the plots: every legend names member 1 "(failed)" and no other member so
    import fibrejax.plots as plots_mod
    legends = []
    real_save = plots_mod._save

    def keep_legend(fig, path):
        for ax in fig.axes:
            if ax.get_legend() is not None:
                legends.append([t.get_text() for t in ax.get_legend().get_texts()])
        return real_save(fig, path)

    monkeypatch.setattr(plots_mod, "_save", keep_legend)
    assert main(["plot", str(out), "--out", str(tmp_path / "figs")]) == 0
    assert legends, "no plot with a legend"
    for texts in legends:
        assert [t.endswith("(failed)") for t in texts] == [False, True, False], texts
        assert texts[1].startswith("E_b = 4.4e+04"), texts


@pytest.mark.slow   # a batched frozen sweep and its serial runs: ~60 s
def test_a_frozen_bed_over_velocities_equals_the_serial_frozen_beds(tmp_path):
    # protocol.velocities as the varied key: one U per member, i.e. independent runs; the
    # frozen bed solves only the gas through the deposited bed.
    # gas.dt given: the members' own gas steps (set by their largest U) would differ
    base = config.load(QUICK, TINY + ["gas.frozen_bed=true", "gas.dt=2.6e-4"])
    U = [0.4, 0.8, 1.2]
    cfg = config.replace_keys(base, {"ensemble.vary": "protocol.velocities",
                                     "ensemble.values": U})
    run_job(cfg, str(tmp_path / "ens"), quiet=True)
    ens = read_results(str(tmp_path / "ens" / "results.h5"), snapshots=False)
    for k, u in enumerate(U):
        run_job(config.replace(base, "protocol.velocities", [u]), str(tmp_path / f"s{k}"),
                quiet=True)
        s = read_results(str(tmp_path / f"s{k}" / "results.h5"), snapshots=False)
        m = ens["members"][k]
        W = s["attrs"]["bed_weight_per_area"]
        assert m["attrs"]["dt_gas"] == s["attrs"]["dt_gas"] == 2.5e-4
        np.testing.assert_array_equal(m["timeseries"]["time"], s["timeseries"]["time"])
        np.testing.assert_array_equal(m["timeseries"]["U"], np.full(len(s["timeseries"]["U"]), u))
        np.testing.assert_allclose(m["timeseries"]["pressure_drop"],
                                   s["timeseries"]["pressure_drop"], rtol=0, atol=1e-10 * W)
    dp = [float(m["summary"]["pressure_drop"][0]) for m in ens["members"]]
    assert dp[0] < dp[1] < dp[2]                 # the drag of the packed bed grows with U


SHARDED = r"""
import os, sys
import numpy as np
import fibrejax
fibrejax.set_precision("float64")
import jax
import jax.numpy as jnp
from fibrejax import config
from fibrejax.jobs.fluidization import FluidizationSetup
from fibrejax.runner import Ensemble
assert len(jax.devices()) == 2, jax.devices()
cfg = config.load(sys.argv[1], sys.argv[2:])
s = FluidizationSetup(cfg)
programs = [s.program(u) for u in (0.6, 0.9, 1.2)]
start = s.start_state(s.scene.state, 0.6)
out = {}
for name, devices in (("sharded", jax.devices()), ("one", jax.devices()[:1])):
    ens = Ensemble(3, devices)
    state = ens.stack([start] * 3)
    out[name] = ens.advance(programs, state, 2 * s.steps_per_chunk,
                            chunk=s.steps_per_chunk).state
    out[name + "_lanes"] = ens.lanes
x = out["sharded"].dem.spheres.x
print("lanes", out["sharded_lanes"], out["one_lanes"])
print("sharded", x.sharding.spec == jax.sharding.PartitionSpec("member"),
      len(x.sharding.device_set))
for k in range(3):
    a, b = (np.asarray(out[n].dem.spheres.x[k]) for n in ("sharded", "one"))
    pa, pb = (np.asarray(out[n].gas.p[k]) for n in ("sharded", "one"))
    print("member", k, "dx", float(np.max(np.abs(a - b))), "dp/p",
          float(np.max(np.abs(pa - pb)) / np.max(np.abs(pb))), "moved", float(np.max(np.abs(a - np.asarray(start.dem.spheres.x)))))
"""


@pytest.mark.slow
def test_the_sharded_ensemble_equals_the_unsharded(tmp_path):
    # Two host devices (the flag must be set before jax is imported: a subprocess). Three
    # members over 0.6-1.2 m/s on a freshly inserted bed, 2 chunks of coupled steps: lanes
    # padded to 4, two per device. Each device runs its lanes as the one-device run does,
    # but a batch of 2 instead of 3 lets XLA order a few sums differently: equal to
    # round-off (measured 7e-18 m, 6e-15 of the pressure), bound 1e-10 of the box and
    # 1e-12 of the pressure.
    script = tmp_path / "sharded.py"
    script.write_text(SHARDED)
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2",
               PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, str(script), QUICK] + TINY, env=env, cwd=ROOT,
                       capture_output=True, text=True, timeout=900)
    print(r.stdout, r.stderr[-3000:])
    assert r.returncode == 0
    assert "lanes 4 3" in r.stdout
    assert "sharded True 2" in r.stdout
    rows = [line.split() for line in r.stdout.splitlines() if line.startswith("member")]
    assert len(rows) == 3
    for row in rows:
        dx, dp, moved = float(row[3]), float(row[5]), float(row[7])
        assert dx <= 1e-10 * LY and dp <= 1e-12 and moved > 1e-4


def test_a_stopped_dry_sweep_resumes_where_it_stopped(tmp_path):
    # A dry ensemble (deposition only) over the seed stopped by SIGTERM and resumed equals
    # the uninterrupted one bit for bit; its checkpoint refuses another config.
    import signal

    from test_jobs import SignalAt
    cfg = config.replace_keys(
        config.load(QUICK, TINY + ["gas.enabled=false", "dem.chunk_steps=100",
                                   "output.snapshots=3"]),
        {"ensemble.vary": "scene.seed", "ensemble.values": [1, 2]})
    run_job(cfg, str(tmp_path / "a"), quiet=True)
    b = str(tmp_path / "b")
    with pytest.raises(KeyboardInterrupt):
        run_job(cfg, b, quiet=True, meter=SignalAt("deposition", signal.SIGTERM, 3))
    with pytest.raises(config.ConfigError, match="ensemble.values"):
        run_job(config.replace(cfg, "ensemble.values", [1, 3]), b, resume=True, quiet=True)
    run_job(cfg, b, quiet=True, resume=True)
    ra, rb = (read_results(os.path.join(d, "results.h5")) for d in (str(tmp_path / "a"), b))
    assert len(rb["members"]) == 2
    assert ra["attrs"]["job"] == rb["attrs"]["job"] == "ensemble"
    for ma, mb in zip(ra["members"], rb["members"]):
        for k in ("time", "kinetic_energy", "bed_height"):
            np.testing.assert_array_equal(mb["deposition"][k], ma["deposition"][k], err_msg=k)
        np.testing.assert_array_equal(mb["particles"][-1]["position"],
                                      ma["particles"][-1]["position"])
    p0, p1 = (m["particles"][0]["position"] for m in ra["members"])
    assert np.max(np.abs(p0 - p1)) > 1e-3          # two seeds, two beds


def test_a_batched_dem_step_keeps_its_conds(monkeypatch):
    # Under vmap the DEM's skips stay conds (fibrejax.batching): the active-entry chunks and
    # the rebuild are not computed for every member at every step. Chunks of 8 entries, so
    # that the tiny scene's list has several (one chunk has no cond to keep).
    import jax

    from fibrejax.dem import active
    from fibrejax.dem import system as dem
    from fibrejax.scene.build import build_scene
    monkeypatch.setattr(active, "MIN_CHUNK", 8)
    sc = build_scene(config.load(QUICK, TINY + ["gas.enabled=false"]))
    system = sc.system.replace(evaluate="active")        # the CPU path, with its skips
    step = lambda s, p: dem.step(s, system, p, sc.dt)
    alone = str(jax.make_jaxpr(step)(sc.state, sc.params)).count("cond[")
    stack = lambda t: jax.tree_util.tree_map(lambda a: jnp.stack([a, a]), t)
    batched = str(jax.make_jaxpr(jax.vmap(step))(stack(sc.state), stack(sc.params)))
    assert alone >= 4                     # the chunks' skips and the rebuild's
    assert batched.count("cond[") == alone


def _traced_leaves(setup) -> dict:
    """{(pytree, attribute path): value} of a member's traced parameters as its program
    gets them (the DEM's, the gas's at the member's velocity, the drag law's)."""
    import jax
    trees = {"dem": setup.scene.params, "gas": setup.gas_params_at(setup.velocities[0]),
             "drag": setup.drag_params}
    return {(t, tuple(p.name for p in path)): np.asarray(v)
            for t, tree in trees.items()
            for path, v in jax.tree_util.tree_flatten_with_path(tree)[0]}


@pytest.mark.slow
def test_every_sweepable_key_is_a_traced_leaf_and_no_other_key_is(tmp_path, capsys):
    # the derived list (fibrejax.scene.sweepable, from the parameter pytrees) against the
    # members' programs themselves: varying a key over two values gives two members whose
    # traced leaves differ exactly in the leaves that key sets, and the seed varies the
    # initial positions only. Exact comparisons: the leaves are copied from the config.
    from fibrejax.jobs.fluidization import FluidizationSetup
    from fibrejax.scene.sweepable import leaf_key, parameter_pytrees, sweepable_keys
    base = config.load(QUICK, [t for t in TINY if not t.startswith("dem.dt")]
                       + ['dem.normal="linear"'])           # a law with constants of its own
    keys = sweepable_keys(base)
    assert {"material.E_b", "gas.mu_g", "protocol.velocities", "drag.constants.c0",
            "dem.normal_constants.k_n", "scene.seed"} <= set(keys)
    for key in keys:
        section, name, *const = key.split(".")
        value = getattr(getattr(base, section), name)
        if const:                                   # a law's constant: its default here
            tree = parameter_pytrees(base)["drag" if section == "drag" else "dem"]
            value = float(getattr(getattr(tree, name) if section == "dem" else tree, const[0]))
        value = value[0] if isinstance(value, tuple) else value
        other = value + 1 if key == "scene.seed" else 0.5 * value if value else 0.5
        cfg = config.replace_keys(base, {"ensemble.vary": key, "ensemble.values": [value, other]})
        cfgs = member_configs(cfg)
        scenes, _ = member_scenes(cfgs, key)
        a, b = (_traced_leaves(FluidizationSetup(c, sc)) for c, sc in zip(cfgs, scenes))
        differ = {leaf for leaf in a if not np.array_equal(a[leaf], b[leaf])}
        if key == "scene.seed":
            assert not differ and not np.array_equal(scenes[0].state.spheres.x,
                                                     scenes[1].state.spheres.x)
        else:
            assert differ and differ == {leaf for leaf in a if leaf_key(*leaf) == key}, (key, differ)
    # a key that fixes the program or its shapes: one line naming it and what can vary
    out = tmp_path / "out"
    assert main(["sweep", QUICK, "--vary", "fibres.n_fibres=10,20", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("fibrejax: config error: fibres.n_fibres: not a "
                                               "traced parameter"), err
    assert all(k in err[0] for k in sweepable_keys(config.load(QUICK))), err
    assert not out.exists()
