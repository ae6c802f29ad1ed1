"""`fibrejax study`: a list of runs that resumes what is partial, skips what is done, runs
a model once when a preset makes two entries the same, and keeps a small summary per run.

References: the summary against the run's own results.h5 (the same numbers, read back
independently with h5py); "same model" against the rule of fibrejax.scene.build.fibre_model
(E_b at or above fidelity.rigid_above -> rigid, whose bonds are unused) applied by hand.
"""
import json
import math
import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from fibrejax import config
from fibrejax.cli import main
from fibrejax.errors import ConfigError
from fibrejax.studies import load_study
from fibrejax.studies.models import model_key, run_size
from fibrejax.studies.runner import plan

from _signals import velocities_written

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PAPER = os.path.join(ROOT, "configs", "paper")
QUICK = os.path.join(ROOT, "configs", "quickstart.toml")
TINY = ["fibres.n_fibres=40", "domain.size=[0.03, 0.06, 0.015]", "deposition.time=0.04",
        "protocol.velocities=[0.6, 1.2]", "protocol.hold_time=0.03", "protocol.average_time=0.02",
        "output.series_interval=0.005", "output.snapshot_interval=0.01",
        "output.checkpoint_interval=0.5"]


def _launches_recorded(monkeypatch) -> list:
    """The commands the study would start, recorded instead of run."""
    from fibrejax.studies import runner
    cmds = []

    class FakePopen:
        def __init__(self, cmd, **kw):
            cmds.append(cmd)
            self.pid = 0
    monkeypatch.setattr(runner.subprocess, "Popen", FakePopen)
    return cmds


def _study(tmp_path, entries: str, head: str = "") -> str:
    path = tmp_path / "study.toml"
    path.write_text(f'[study]\nname = "t"\nruns = "{tmp_path / "runs"}"\n'
                    f'summaries = "{tmp_path / "summ"}"\n{head}\n{entries}')
    return str(path)


def _entry(case, preset="paper", seeds="[1]", extra=()):
    sets = ", ".join(json.dumps(s) for s in list(TINY) + list(extra))
    return (f'[[run]]\ncase = "{case}"\nconfig = "{QUICK}"\npreset = "{preset}"\n'
            f"seeds = {seeds}\nset = [{sets}]\n")


@pytest.mark.parametrize("text, key", [
    ('[[run]]\ncase = "a"\nconfig = "x.toml"\npreset = "fast"\n', "run[0].seeds"),
    ('[[run]]\ncase = "a b"\nconfig = "x.toml"\npreset = "fast"\nseeds = [1]\n', "run[0].case"),
    ('[[run]]\ncase = "a"\nconfig = "x.toml"\npreset = "fast"\nseeds = [1]\ncolour = 1\n',
     "run[0].colour"),
    ('[[run]]\ncase = "a"\nconfig = "x.toml"\npreset = "fast"\nseeds = [1, 1]\n', "run[0].seeds"),
    ('[[run]]\ncase = "a"\nconfig = "x.toml"\npreset = "fast"\nseeds = [true]\n', "run[0].seeds"),
    ("", "run"),
])
def test_a_bad_study_file_is_one_line_naming_the_key(tmp_path, text, key):
    with pytest.raises(ConfigError) as e:
        load_study(_study(tmp_path, text))
    assert e.value.key == key and "\n" not in str(e.value)


def test_a_bad_unit_config_is_refused_before_anything_runs(tmp_path, capsys):
    path = _study(tmp_path, _entry("a", extra=["fibres.n_fibres=-3"]))
    assert main(["study", path]) == 2
    err = capsys.readouterr().err
    assert "fibres.n_fibres" in err and "study unit a-paper-s1" in err
    assert not (tmp_path / "runs").exists()


def test_presets_make_the_stiff_paper_cases_one_model():
    def key(case, preset, *extra):
        return model_key(config.load(os.path.join(PAPER, f"case{case:02d}.toml"),
                                     [f"fidelity.preset={preset}", "scene.seed=1", *extra]))
    # E_b = 4.4e9 ... 4.4e6 Pa: all >= rigid_above = 4.4e6 under fast and balanced -> rigid
    for preset in ("fast", "balanced"):
        assert len({key(c, preset) for c in (10, 11, 12, 13)}) == 1
        assert key(14, preset) != key(10, preset)           # E_b = 4.4e4: bonded
    # at the paper's settings every case is bonded and its own model
    assert len({key(c, "paper") for c in (10, 11, 12, 13)}) == 4
    # case 13 with its bonds kept is another model; another seed is another model
    assert key(13, "fast", "fidelity.rigid_above=0.0") != key(10, "fast")
    assert key(10, "fast", "scene.seed=2") != key(10, "fast")


def test_run_size_counts_the_steps_of_the_config():
    cfg = config.load(os.path.join(PAPER, "case06.toml"), ["fidelity.preset=fast"])
    s = run_size(cfg)
    assert s.fibre_model == "spheres" and s.n_spheres == 1728
    # the step rules by hand: 0.5 x the Rayleigh limit at the 4.4e5 Pa cap
    r, nu = 3.969e-3 / 2, 0.3
    dt = 0.5 * np.pi * r * np.sqrt(500.0 * 2 * (1 + nu) / 4.4e5) / (0.1631 * nu + 0.8766)
    assert s.dt_dem == pytest.approx(dt, rel=1e-9)
    assert s.dem_steps == pytest.approx((1.0 + 3.0 * 19) / dt, rel=1e-9)


def test_status_tells_done_partial_missing_and_shared(tmp_path, capsys):
    path = _study(tmp_path, _entry("a", seeds="[1, 2, 3]") + _entry("b"))
    study = load_study(path)
    runs, summ = str(tmp_path / "runs"), str(tmp_path / "summ")
    os.makedirs(os.path.join(runs, "a-paper-s2"))
    open(os.path.join(runs, "a-paper-s2", "checkpoint.h5"), "w").close()
    os.makedirs(summ)
    with open(os.path.join(summ, "a-paper-s3.json"), "w") as f:
        json.dump({"format": "fibrejax-study-summary/1", "status": "complete", "cost": {}}, f)
    states = {p.unit.id: p.state for p in plan(study, list(study.units), runs, summ)}
    assert states == {"a-paper-s1": "missing", "a-paper-s2": "partial", "a-paper-s3": "done",
                      "b-paper-s1": "shared"}
    assert main(["study", path, "--status"]) == 0
    out = capsys.readouterr()
    assert "b-paper-s1 | shared (a-paper-s1)" in out.out and "same model" in out.err
    with pytest.raises(ConfigError, match="--only"):
        study.select("case99")
    assert [u.id for u in study.select("a")] == ["a-paper-s1", "a-paper-s2", "a-paper-s3"]
    assert [u.id for u in study.select("3")] == ["b-paper-s1"]
    # --only repeated adds units (it once kept only the last one, silently)
    assert main(["study", path, "--status", "--only", "a-paper-s1", "--only", "b"]) == 0
    rows = [ln for ln in capsys.readouterr().out.splitlines() if "-paper-s" in ln]
    assert [ln.split("|")[2].strip() for ln in rows] == ["a-paper-s1", "b-paper-s1"]


@pytest.mark.slow   # two tiny coupled runs in subprocesses: ~60-90 s
def test_a_study_runs_once_resumes_after_sigterm_and_skips_what_is_done(tmp_path, capsys):
    path = _study(tmp_path, _entry("a") + _entry("b") + _entry("c", seeds="[2]"))
    runs, summ = tmp_path / "runs", tmp_path / "summ"
    env = dict(os.environ, PYTHONPATH=ROOT)
    cmd = [sys.executable, "-m", "fibrejax", "study", path]
    # stopped by SIGTERM once the first velocity is done: exit 143, a partial summary
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    deadline = time.time() + 300
    while time.time() < deadline and not velocities_written(runs / "a-paper-s1" / "results.h5"):
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    out = proc.communicate(timeout=300)[0].decode()
    assert proc.returncode == 143, out
    first = json.loads((summ / "a-paper-s1.json").read_text())
    assert first["status"] == "partial" and (runs / "a-paper-s1" / "checkpoint.h5").exists()
    # the stop packed the checkpoint beside the summaries; the run folder removed (another
    # machine, a fresh clone holding only the summaries), the study resumes from the pack
    pack = summ / "resume" / "a-paper-s1.ckpt.xz"
    assert pack.exists() and "packed into" in out
    import shutil
    shutil.rmtree(runs / "a-paper-s1")
    # started again, two at a time: a resumed and c started together, both completed;
    # b is the same model as a, not run, and says so
    done = subprocess.run(cmd + ["--jobs", "2"], env=env, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "--resume" in done.stdout and "unpacked from" in done.stdout
    assert not pack.exists()                       # complete: its pack deleted
    a = json.loads((summ / "a-paper-s1.json").read_text())
    b = json.loads((summ / "b-paper-s1.json").read_text())
    assert a["status"] == "complete" and b["same_model_as"] == "a-paper-s1"
    # resumed at the next hold, not run again: the hold finished before the stop keeps its
    # measured time; the new results.h5 records from that hold on, the summary keeps the
    # earlier hold's gas profile from the summary it had
    assert a["cost"]["hold_wall_s"][0] == first["cost"]["hold_wall_s"][0]
    assert a["scalars"]["records_from_hold"] == len(first["per_U"]["U"]) == 1
    assert a["profiles"]["U"] == a["per_U"]["U"]
    assert a["profiles"]["pressure"][0] == first["profiles"]["pressure"][0]
    assert not (runs / "b-paper-s1").exists()
    assert json.loads((summ / "c-paper-s2.json").read_text())["status"] == "complete"
    # the summary holds the run's numbers (read back with h5py)
    with h5py.File(runs / "a-paper-s1" / "results.h5") as f:
        assert a["scalars"]["U_mf"] == (None if np.isnan(f.attrs["U_mf"]) else f.attrs["U_mf"])
        np.testing.assert_array_equal(a["per_U"]["pressure_drop_plenum"],
                                      f["summary/pressure_drop_plenum"][()])
        np.testing.assert_array_equal(a["pdfs"]["theta_pdf"], f["orientation/theta_pdf"][()])
        assert json.loads(f.attrs["fidelity_sources"])["fidelity.preset"]["source"] == "--set"
        # the last hold's pressure profile: the plane means of its snapshots in the window
        prof, per = a["profiles"], a["per_U"]
        inside = [f["gas"][k] for k in sorted(f["gas"])
                  if f["gas"][k].attrs["U"] == prof["U"][-1]
                  and per["t_start"][-1] <= f["gas"][k].attrs["time"] <= per["t_end"][-1]]
        assert inside and len(prof["y_m"]) == f["gas"][sorted(f["gas"])[0]]["pressure"].shape[1]
        np.testing.assert_allclose(      # 5 significant digits kept: 5e-5 relative
            prof["pressure"][-1], np.mean([s["pressure"][()].mean(axis=(0, 2)) for s in inside],
                                          axis=0), rtol=1e-4)
    assert len(a["cost"]["hold_wall_s"]) == 2 and all(w > 0 for w in a["cost"]["hold_wall_s"])
    assert a["cost"]["peak_memory_gb"] > 0
    # a third time: nothing left to run
    again = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0 and "study: a-paper-s1" not in again.stdout
    # --resummarize: a's summary, its pdfs dropped, is written again from its results.h5
    # as it was; b again from a's; c, whose folder a run holds (locked here), is left alone
    from fibrejax.io.runlock import lock_folder
    (summ / "a-paper-s1.json").write_text(json.dumps({k: v for k, v in a.items()
                                                      if k != "pdfs"}))
    c_before = (summ / "c-paper-s2.json").read_text()
    held = lock_folder(str(runs / "c-paper-s2"))
    try:
        assert main(["study", path, "--resummarize"]) == 0
    finally:
        held.release()
    out = capsys.readouterr().out
    assert json.loads((summ / "a-paper-s1.json").read_text()) == a
    assert (summ / "c-paper-s2.json").read_text() == c_before and "c-paper-s2 is running" in out
    assert "b-paper-s1: summary written again (= a-paper-s1)" in out


def test_a_running_units_pack_follows_its_hold_checkpoint(tmp_path):
    # A machine lost outright sends no signal: the pack committed mid-run is all that is
    # left. Reference: the hold checkpoint's own bytes after each hold (the pack must give
    # back the newest bit for bit), and no pack rewritten while the run writes none.
    import lzma
    from fibrejax.io.checkpoint import save_checkpoint
    from fibrejax.studies.runner import RollingPack
    run, summ = tmp_path / "runs" / "a-paper-s1", tmp_path / "summ"
    hold = run / "checkpoint-hold.h5"
    os.makedirs(run)
    save_checkpoint(str(hold), {"x": np.zeros((500, 3))}, {"stage": "sweep", "hold": 3})
    roll = RollingPack(str(run), str(summ))        # the one there at the start: not packed
    pack = summ / "resume" / "a-paper-s1.ckpt.xz"
    assert roll.refresh() is None and not pack.exists()
    for k in (4, 5):                               # the run ends two more holds
        save_checkpoint(str(hold), {"x": np.full((500, 3), float(k))},
                        {"stage": "sweep", "hold": k})
        assert roll.refresh() == str(pack)
        assert lzma.decompress(pack.read_bytes()) == hold.read_bytes()
        before = pack.stat().st_mtime_ns
        assert roll.refresh() is None and pack.stat().st_mtime_ns == before


def test_a_stopped_run_resumes_from_its_pack_where_its_folder_is_gone(tmp_path, monkeypatch,
                                                                     capsys):
    # reference: the checkpoint's own bytes (the pack must give them back bit for bit) and
    # its checksum (a damaged pack is refused, never resumed from)
    from fibrejax.io.checkpoint import save_checkpoint
    from fibrejax.studies import runner
    path = _study(tmp_path, _entry("a", seeds="[1, 2]"))
    study = load_study(path)
    runs, summ = tmp_path / "runs", tmp_path / "summ"
    ckpt = runs / "a-paper-s1" / "checkpoint.h5"
    os.makedirs(ckpt.parent)
    save_checkpoint(str(ckpt), {"x": np.zeros((4000, 3)), "n": np.arange(4000)},
                    {"stage": "sweep"})
    original = ckpt.read_bytes()
    os.makedirs(summ)
    for seed in (1, 2):          # both partial, one hold each; only seed 1 has a checkpoint
        (summ / f"a-paper-s{seed}.json").write_text(json.dumps(
            {"format": "fibrejax-study-summary/1", "status": "partial",
             "cost": {"holds_done": 1, "hold_wall_s": [5.0]}}))
    assert main(["study", path, "--pack"]) == 0
    pack = summ / "resume" / "a-paper-s1.ckpt.xz"
    assert pack.exists() and pack.stat().st_size < len(original) / 5
    import lzma
    assert lzma.decompress(pack.read_bytes()) == original
    # a run's hold checkpoint (its state at its last hold's end, small) is packed before it
    hold = ckpt.parent / "checkpoint-hold.h5"
    save_checkpoint(str(hold), {"x": np.zeros((40, 3))}, {"stage": "sweep"})
    assert main(["study", path, "--pack"]) == 0
    assert lzma.decompress(pack.read_bytes()) == hold.read_bytes()
    os.remove(hold)
    assert main(["study", path, "--pack"]) == 0
    assert not (summ / "resume" / "a-paper-s2.ckpt.xz").exists()
    capsys.readouterr()
    # the folder gone: seed 1 is partial from its pack; seed 2 starts again, and says so
    import shutil
    shutil.rmtree(runs)
    plans = {p.unit.id: p for p in plan(study, list(study.units), str(runs), str(summ))}
    assert (plans["a-paper-s1"].state, plans["a-paper-s1"].lost) == ("partial", 0)
    assert (plans["a-paper-s2"].state, plans["a-paper-s2"].lost) == ("missing", 1)
    assert plans["a-paper-s2"].estimate_s > plans["a-paper-s1"].estimate_s
    assert main(["study", path, "--status"]) == 0
    row = [ln for ln in capsys.readouterr().out.splitlines() if "a-paper-s2" in ln][0]
    assert "its checkpoint is gone: starts again" in row and "0/2 (1 lost)" in row
    cmds = _launches_recorded(monkeypatch)
    r = runner._Running([plans["a-paper-s1"]], str(runs), str(summ))
    assert ckpt.read_bytes() == original and "--resume" in cmds[-1]
    # stopped again: packed again; complete: its pack deleted
    save_checkpoint(str(ckpt), {"x": np.ones((4000, 3)), "n": np.arange(4000)},
                    {"stage": "sweep"})                 # the run went on, then stopped
    newer = ckpt.read_bytes()
    r._carry(143)
    assert lzma.decompress(pack.read_bytes()) == newer != original
    plans["a-paper-s1"].summary = {"status": "complete"}
    r._carry(0)
    assert not pack.exists()
    # a damaged pack: one line naming it, nothing resumed
    save = runner.write_pack(str(ckpt.parent), str(summ))
    data = bytearray(pack.read_bytes())
    data[len(data) // 2] ^= 0xFF
    pack.write_bytes(bytes(data))
    os.remove(ckpt)
    with pytest.raises(ConfigError, match="resume pack .* is damaged"):
        runner._Running([plans["a-paper-s1"]], str(runs), str(summ))
    assert save and not ckpt.exists()


def test_a_summary_resumed_elsewhere_keeps_the_earlier_holds_profiles_and_series():
    # reference: the summaries themselves. A run recording from hold 2 on (records_from_hold)
    # takes holds 0 and 1's profiles and series from the summary it had, by U, in U order;
    # a run without the attribute (or the old summary of another run) is left as it is
    from fibrejax.studies.runner import carry_earlier_holds
    old = {"per_U": {"U": [0.2, 0.4, 0.6]},
           "profiles": {"y_m": [1, 2], "U": [0.2, 0.4, 0.6], "pressure": [[1, 1], [2, 2], [9, 9]],
                        "porosity": [[.4, .4], [.5, .5], [.9, .9]]},
           "series": [{"U": 0.2, "time": [0]}, {"U": 0.4, "time": [1]}, {"U": 0.6, "time": [9]}]}
    new = {"scalars": {"records_from_hold": 2}, "per_U": {"U": [0.2, 0.4, 0.6, 0.8]},
           "profiles": {"y_m": [1, 2], "U": [0.6, 0.8], "pressure": [[3, 3], [4, 4]],
                        "porosity": [[.6, .6], [.7, .7]]},
           "series": [{"U": 0.6, "time": [3]}, {"U": 0.8, "time": [4]}]}
    out = carry_earlier_holds(new, old)
    assert out["profiles"]["U"] == [0.2, 0.4, 0.6, 0.8]
    assert out["profiles"]["pressure"] == [[1, 1], [2, 2], [3, 3], [4, 4]]
    assert out["profiles"]["porosity"][1] == [.5, .5]
    assert [r["time"] for r in out["series"]] == [[0], [1], [3], [4]]
    plain = dict(new, scalars={})
    assert carry_earlier_holds(plain, old) is plain


# -- the report: figures and claims from summaries alone ------------------------------------
def _fake_summary(uid, case, U_mf, porosity, status="complete"):
    U = [0.4, 0.8, 1.2, 1.6, 2.0]
    return {"format": "fibrejax-study-summary/1", "status": status,
            "unit": {"id": uid, "case": case, "preset": "fast", "seed": 1, "label": ""},
            "scalars": {"U_mf": U_mf, "porosity_initial": porosity, "plateau_deviation": -0.02},
            "per_U": {"U": U, "dP_star": [min(1.0, u / U_mf) for u in U],
                      "H_over_Hmf": [1.0, 1.0, 1.1, 1.3, 1.5], "on_plateau": [0, 0, 1, 1, 1],
                      "wall_support_fraction": [0.0, 0.0, 0.03, 0.04, 0.05],
                      "mixing_rate": [0, 1, 20, 30, 40], "S_mean": [0.0] * 5},
            "pdfs": {}, "cost": {"hold_wall_s": [10.0] * 5, "holds_done": 5}}


def test_the_report_is_made_from_summaries_alone_and_checks_the_claims(tmp_path):
    from fibrejax.studies.report import write_report
    study = load_study(os.path.join(PAPER, "study.toml"))
    summ = tmp_path / "summ"
    summ.mkdir()
    # case 10 at the paper's 1.45 m/s (agrees), case 8 at 1.40 against 1.15 (disagrees)
    for uid, case, umf, eps in (("case10-fast-s1", "case10", 1.46, 0.64),
                                ("case10-fast-s2", "case10", 1.44, 0.64),
                                ("case08-fast-s1", "case08", 1.40, 0.55)):
        (summ / f"{uid}.json").write_text(json.dumps(_fake_summary(uid, case, umf, eps)))
    # case 6's sweep finds U_mf = 0.7 m/s; its run held at 1.0 and 1.17 U_mf (0.7, 0.819 m/s)
    # keeps time series: fig 11's period is read at 0.819, not at the sweep's nearest 0.8
    sweep = _fake_summary("case06-fast-s1", "case06", 0.7, 0.39)
    sweep["per_U"]["energy_period"] = [None, 0.5, 0.5, 0.5, 0.5]
    held = _fake_summary("case06-fast-umf-s1", "case06", 1.0, 0.39)
    held["unit"]["label"] = "umf"
    held["per_U"] = {"U": [0.7, 0.819], "energy_period": [0.3, 0.14]}
    held["series"] = [{"U": u, "time": [0.01, 0.02, 0.03], "kinetic_energy": [1e-4, 2e-4, 1e-4],
                       "potential_energy": [0.1, 0.1, 0.1]} for u in (0.7, 0.819)]
    # case 10 held at 1.17 x 1.46 m/s: one fibre map, the lower two fibres at F/G = 2 and 1.5,
    # the upper two at 1 and 0.75: the lower half over the upper half is 1.75 / 0.875 = 2
    held10 = _fake_summary("case10-fast-umf-s1", "case10", 1.0, 0.64)
    held10["unit"]["label"] = "umf"
    held10["per_U"] = {"U": [1.708]}
    held10["series"] = [{"U": 1.708, "time": [0.01, 0.02], "snapshots": [
        {"time": 3.0, "axis": "x", "h_mm": [1, 2, 3, 4], "y_mm": [5, 40, 10, 30],
         "fgf_over_gf": [2.0, 1.0, 1.5, 0.75]}]},
                        # fig 13's hold at 1.31 x 1.46 m/s: the mixing rate between samples
                        # has one value fewer than the times (it is drawn, not refused)
                        {"U": 1.913, "time": [0.01, 0.02, 0.03], "mixing_rate": [10.0, 20.0]}]
    for s in (sweep, held, held10):
        (summ / f"{s['unit']['id']}.json").write_text(json.dumps(s))
    paths = write_report(study, str(summ), str(tmp_path / "docs"))
    page = (tmp_path / "docs" / "reproduction.md").read_text()
    row = lambda text: next(line for line in page.splitlines() if text in line)
    assert "0.14 s (+8%; within 25% agrees) at U = 0.819 m/s [fast] | yes" in row("| case06 | energy period T = 0.13 s")
    assert "upper half: 2 (1 snapshots) [fast] | yes" in row("lower part of the bed")
    assert "checks the porosity reading" in page and "not run yet." in row("porosity reading")
    assert "1.45 +- 0.014 m/s (2 seeds) [fast]: +0% | yes" in row("U_mf = 1.45 m/s for AR 6")
    assert "| no |" in row("U_mf = 1.15 m/s for AR 3") and "+22%" in row("for AR 3")
    yes = sum(" | yes | " in line for line in page.splitlines())
    no = sum(" | no | " in line for line in page.splitlines())
    assert f"Claims checked: {yes} agree, {no} disagree" in page and yes >= 1 and no >= 1
    assert all(os.path.getsize(p) > 0 for p in paths) and len(paths) > 20


def test_the_tension_calculation_is_ergun_balanced_against_the_weight():
    # independent reference: fibrejax.analysis.pressure's Ergun gradient at the computed U_mf
    # carries the buoyant weight per bed volume, (1 - eps)(rho_p - rho_g) g, to round-off
    from fibrejax.analysis.pressure import ergun_pressure_gradient
    from fibrejax.studies import paper
    for eps in (0.38, 0.40, 0.45):
        U = paper.ergun_umf(eps)
        grad = float(ergun_pressure_gradient(U, eps, paper.D_SPHERE, paper.RHO_G, paper.MU_G))
        assert grad == pytest.approx((1 - eps) * (paper.RHO_P - paper.RHO_G) * 9.81, rel=1e-9)
        assert paper.porosity_for_umf(U) == pytest.approx(eps, abs=1e-9)
    # Wen & Yu's correlation at small Ar tends to the Ergun-Kozeny limit of 1650 (Kunii &
    # Levenspiel): U_mf = d^2 (rho_p - rho_g) g / (1650 mu) - checked at d = 0.1 mm
    d = 1e-4
    assert paper.wen_yu_umf(d=d) == pytest.approx(d ** 2 * (500 - 1.204) * 9.81 / (1650 * 1.81e-5),
                                                   rel=2e-3)


def test_a_sweep_says_its_cost_and_what_a_preset_or_a_stiff_member_does():
    from fibrejax.jobs.ensemble import member_configs
    from fibrejax.studies.models import sweep_notes

    def notes(preset, values):
        cfg = config.load(os.path.join(PAPER, "case10.toml"),
                          [f"fidelity.preset={preset}", "ensemble.vary=material.E_b",
                           f"ensemble.values={values}"])
        return sweep_notes(member_configs(cfg), "material.E_b", ["a", "b"])

    line, warn = notes("fast", "[4.4e9, 4.4e8]")       # both rigid under fast: one model
    assert "sweep of 2 members" in line and len(warn) == 1 and "same model" in warn[0]
    # bonded at the paper's settings: eq 3.1's step scales as E_b^-1/2, so the 4.4e9 member's
    # step is sqrt(1e5) = 316x smaller than the 4.4e4 one's (where eq 3.1 still binds) -
    # at most the Rayleigh limit: the ratio printed is the members' own steps'
    line, warn = notes("paper", "[4.4e9, 4.4e4]")
    assert len(warn) == 1 and "member a sets everyone's DEM step" in warn[0] and "b run" in warn[0]


def test_the_paper_study_names_every_case_at_fast_with_two_seeds():
    study = load_study(os.path.join(PAPER, "study.toml"))
    fast = {u.case for u in study.units if u.preset == "fast" and not u.label and u.seed in (1, 2)}
    assert fast == {f"case{c:02d}" for c in range(1, 17)}
    assert sum(u.preset == "fast" and u.label not in ("umf", "tension", "density")
               for u in study.units) \
        == 2 * 17  # + 13 bonded
    umf = {u.case: u.at_umf for u in study.units if u.label == "umf"}
    assert set(umf) == {f"case{c:02d}" for c in (6, 7, 8, 9, 10, 14, 15, 16)}
    assert umf["case06"] == (1.0, 1.17) and umf["case10"] == (1.0, 1.17, 1.31)  # figs 11, 13
    assert umf["case08"] == (1.0, 1.22)                                          # fig 8b
    balanced = {u.case for u in study.units if u.preset == "balanced"}
    assert balanced == {"case06", "case07", "case10", "case14", "case16"}
    for u in study.units:                                  # every unit's config validates
        config.load(u.config, list(u.overrides) + (["protocol.velocities=[1.0]"] if u.at_umf
                                                   else []))


def test_runs_at_a_multiple_of_u_mf_wait_for_the_sweep_that_finds_it(tmp_path):
    entry = _entry("a") + (f'[[run]]\ncase = "a"\nconfig = "{QUICK}"\npreset = "paper"\n'
                           f'label = "umf"\nseeds = [1]\nat_umf = [1.0, 1.17]\n'
                           f'umf_from = "paper"\nset = [{", ".join(json.dumps(s) for s in TINY)}]\n')
    path = _study(tmp_path, entry)
    study = load_study(path)
    runs, summ = str(tmp_path / "runs"), str(tmp_path / "summ")
    p = plan(study, list(study.units), runs, summ)[1]
    assert p.state == "waiting" and "a-paper-s1" in p.shared_with
    os.makedirs(summ)
    with open(os.path.join(summ, "a-paper-s1.json"), "w") as f:
        json.dump({"format": "fibrejax-study-summary/1", "status": "complete",
                   "scalars": {"U_mf": 1.2345}, "cost": {}}, f)
    p = plan(study, list(study.units), runs, summ)[1]
    assert p.state == "missing"
    assert p.overrides[-1] == "protocol.velocities=[1.234, 1.444]"     # 1.2345 x (1, 1.17)
    assert p.cfg.protocol.velocities == (1.234, 1.444)
    with pytest.raises(ConfigError, match="label"):
        load_study(_study(tmp_path, entry.replace('label = "umf"\n', "")))



def test_a_unit_held_at_u_mf_runs_as_soon_as_its_sweep_is_done(tmp_path, monkeypatch):
    # the study's order: a's seeds 1 and 2, then a held at a-paper-s1's U_mf; the held run
    # is launched right after seed 1 (before seed 2), at 1.0 and 1.17 x the U_mf seed 1's
    # summary gives (0.8 m/s here, by construction of the fake run)
    from fibrejax.studies import runner
    entry = _entry("a", seeds="[1, 2]") + (
        f'[[run]]\ncase = "a"\nconfig = "{QUICK}"\npreset = "paper"\nlabel = "umf"\n'
        f'seeds = [1]\nat_umf = [1.0, 1.17]\numf_from = "paper"\n'
        f'set = [{", ".join(json.dumps(s) for s in TINY)}]\n')
    study = load_study(_study(tmp_path, entry))
    runs, summ = str(tmp_path / "runs"), str(tmp_path / "summ")
    launched = []

    class FakeRun:
        def __init__(self, plans, runs, summaries):
            self.plans, self.proc, self.name = plans, object(), plans[0].unit.id
            launched.append((self.name, plans[0].overrides[-1]))

        def poll(self):
            for p in self.plans:
                p.summary = {"format": "fibrejax-study-summary/1", "status": "complete",
                             "scalars": {"U_mf": 0.8}, "cost": {}}
                os.makedirs(summ, exist_ok=True)
                with open(p.unit.summary_path(summ), "w") as f:
                    json.dump(p.summary, f)
            return 0
    monkeypatch.setattr(runner, "_Running", FakeRun)
    monkeypatch.setattr(runner.time, "sleep", lambda s: None)
    assert runner.run_study(study) == 0
    assert [name for name, _ in launched] == ["a-paper-s1", "a-paper-umf-s1", "a-paper-s2"]
    assert launched[1][1] == "protocol.velocities=[0.8, 0.936]"

def test_docs_reproduction_is_what_the_committed_summaries_make(tmp_path):
    # docs/reproduction.md is generated: remade from studies/paper/ it must come out the same
    # (rerun `fibrejax study configs/paper/study.toml --report` after summaries land)
    from fibrejax.studies.report import write_report
    study = load_study(os.path.join(PAPER, "study.toml"))
    write_report(study, os.path.join(ROOT, "studies", "paper"), str(tmp_path))
    made = (tmp_path / "reproduction.md").read_text()
    with open(os.path.join(ROOT, "docs", "reproduction.md")) as f:
        assert f.read() == made, "docs/reproduction.md is stale: run fibrejax study " \
                                 "configs/paper/study.toml --report"
    figures = sorted(os.listdir(tmp_path / "reproduction"))
    assert figures == sorted(os.listdir(os.path.join(ROOT, "docs", "reproduction")))


def test_a_run_says_its_steps_and_cost_before_it_starts():
    from fibrejax.scene.cost import DEFAULT_RATES, cost_line
    cfg = config.load(os.path.join(PAPER, "case06.toml"), ["fidelity.preset=fast"])
    s = run_size(cfg)
    line = cost_line(cfg)
    assert f"{s.dem_steps:.3g} DEM steps" in line and "1728 spheres" in line
    # eq (C) by hand: c_dem N (t_dep + t_sweep) / dt_dem + c_gas cells t_sweep / dt_gas
    hours = (DEFAULT_RATES["c_dem"] * 1728 * (1.0 + 57.0) / s.dt_dem
             + DEFAULT_RATES["c_gas"] * s.n_cells * 57.0 / s.dt_gas) / 3600
    assert f"about {hours:.2g} h" in line


def _what_if_page(tmp_path, study, label: str, umf: float) -> str:
    """The report of case 6 (U_mf 0.68 m/s) and its what-if run ``label`` (U_mf ``umf``)."""
    from fibrejax.studies.report import write_report
    summ = tmp_path / "summ"
    summ.mkdir()
    for uid, lab, u in (("case06-fast-s1", "", 0.68), (f"case06-fast-{label}-s1", label, umf)):
        s = _fake_summary(uid, "case06", u, 0.393)
        s["unit"]["label"] = lab
        (summ / f"{uid}.json").write_text(json.dumps(s))
    write_report(study, str(summ), str(tmp_path / "docs"))
    return (tmp_path / "docs" / "reproduction.md").read_text()


def test_the_tension_run_shifts_the_porosity_the_drag_sees_by_the_stated_offset(tmp_path):
    # the unit's override is paper.TENSION_OFFSET, the offset Ergun needs for 1.15 m/s at the
    # packed porosity (to the rounding of the offset); the report compares its U_mf with both
    from fibrejax.studies import paper
    study = load_study(os.path.join(PAPER, "study.toml"))
    unit = next(u for u in study.units if u.label == "tension")
    assert f"gas.porosity_offset={paper.TENSION_OFFSET}" in unit.overrides
    assert paper.porosity_for_umf(1.15) - 0.393 == pytest.approx(paper.TENSION_OFFSET, abs=1e-3)
    page = _what_if_page(tmp_path, study, "tension", 1.17)
    line = next(x for x in page.splitlines() if "checks the porosity reading" in x)
    assert f"{paper.ergun_umf(0.393 + paper.TENSION_OFFSET):.2f} m/s" in line
    assert "against 0.680 m/s as the case is" in line and "value is reached" in line


def test_what_gives_the_paper_s_umf_is_ergun_solved_for_each_property(tmp_path):
    # reference: ergun_umf itself (tested against analysis.pressure's Ergun above) at the
    # property found: 1.15 m/s to 1e-9; the gas viscosity cannot reach it (inviscid limit
    # below); the density run's override is that density, rounded to 10 kg/m^3
    from fibrejax.studies import paper
    need = paper.what_gives_umf(1.15, 0.393)
    assert paper.ergun_umf(0.393, rho_p=need["rho_p"]) == pytest.approx(1.15, rel=1e-9)
    assert paper.ergun_umf(0.393, d=need["d"]) == pytest.approx(1.15, rel=1e-9)
    assert paper.ergun_umf(0.393, rho_g=need["rho_g"]) == pytest.approx(1.15, rel=1e-9)
    assert need["mu_g"] is None and need["inviscid"] < 1.15
    low = paper.what_gives_umf(0.6, 0.393)       # below the default's 0.66: a viscosity does
    assert paper.ergun_umf(0.393, mu=low["mu_g"]) == pytest.approx(0.6, rel=1e-9)
    assert low["mu_g"] > paper.MU_G
    assert paper.TENSION_DENSITY == pytest.approx(need["rho_p"], abs=5.0)
    study = load_study(os.path.join(PAPER, "study.toml"))
    unit = next(u for u in study.units if u.label == "density")
    assert f"material.rho={paper.TENSION_DENSITY}" in unit.overrides
    page = _what_if_page(tmp_path, study, "density", 1.12)
    line = next(x for x in page.splitlines() if "checks the density reading" in x)
    assert "U_mf = 1.12 m/s (1 seed) against 0.680 m/s as the case is" in line
    assert f"Ergun's {paper.ergun_umf(0.393, rho_p=paper.TENSION_DENSITY):.2f} m/s" in line
    assert "value is reached" in line
    assert "spheres of 1,382 kg/m^3" in page and "no gas viscosity does" in page


def test_a_held_run_keeps_each_hold_s_time_series_split_at_its_end():
    # synthetic record, two holds of 1 s sampled every 0.01 s: the split by /summary/t_end,
    # the clock restarted at each hold, and the mixing rate counted by hand (eq 4.2: one
    # fibre of four crossing up between two samples is 1 / (2 x 0.01 s) = 5000 % per s)
    from fibrejax.studies.summary import hold_series
    t = np.round(np.arange(1, 201) * 0.01, 10)
    y = np.tile([0.1, 0.2, 0.3, 0.4], (t.size, 1))
    y[150:, [0, 3]] = y[150:, [3, 0]]          # fibre 0 (lowest) swaps with fibre 3 at t = 1.51
    ts = dict(time=t, U=np.where(t <= 1.0, 0.5, 0.9), kinetic_energy=t ** 2,
              potential_energy=np.ones_like(t), fibre_height=y)
    frac = np.tile([0.1, 0.2, 0.3, 0.2, 0.1, 0.1], (t.size, 1))
    holds = hold_series(dict(ts, theta_fraction=frac), [1.0, 2.0])
    assert [h["U"] for h in holds] == [0.5, 0.9]
    assert len(holds[1]["theta_fraction"]) == 100 and holds[1]["theta_fraction"][0] == \
        [0.1, 0.2, 0.3, 0.2, 0.1, 0.1]
    assert holds[1]["theta_fraction_labels"][0] == "0-15 deg"
    assert len(holds[1]["theta_fraction_labels"]) == 6
    assert len(holds[0]["time"]) == len(holds[1]["time"]) == 100
    assert holds[1]["time"][0] == pytest.approx(0.01) and holds[1]["time"][-1] == pytest.approx(1.0)
    assert holds[1]["kinetic_energy"][0] == pytest.approx(1.01 ** 2, rel=1e-5)  # 5 digits kept
    rate = np.asarray(holds[1]["mixing_rate"])
    assert rate.size == 99 and rate[49] == pytest.approx(5000.0) and np.sum(rate != 0) == 1
    assert not any(holds[0]["mixing_rate"])


def test_a_fibre_map_is_each_fibre_s_gas_force_over_its_weight_seen_from_the_front():
    # two fibres of three spheres, their spheres stored out of order; the reference is the
    # sum of the forces and masses by hand: fibre 0 |(3, 4, 0)| / (9.81 x 3 x 2e-5) and
    # fibre 1 |(0, 1.2e-3, 0)| / (9.81 x 3 x 1e-5); fibre 1's centre at x = 0.13 m (unwrapped)
    # is put back into the periodic box of Lx = 0.12 m, at 10 mm
    from fibrejax.studies.summary import fibre_map, fibre_maps
    fid = np.array([1, 0, 1, 0, 0, 1])
    pos = np.zeros((6, 3))
    pos[fid == 0] = [[0.02, 0.01, 0.005], [0.03, 0.01, 0.005], [0.04, 0.01, 0.005]]
    pos[fid == 1] = [[0.12, 0.05, 0.01], [0.13, 0.05, 0.01], [0.14, 0.05, 0.01]]
    f = np.zeros((6, 3))
    f[fid == 0] = [[1.0, 1.0, 0.0], [1.0, 2.0, 0.0], [1.0, 1.0, 0.0]]
    f[fid == 1] = [[0.0, 4e-4, 0.0]] * 3
    mass = np.where(fid == 0, 2e-5, 1e-5)
    snap = dict(fibre_id=fid, position=pos, gas_force=f, mass=mass,
                attrs=dict(phase="fluidization", time=0.7))
    m = fibre_map(snap, 9.81, (0.12, 0.15, 0.024))
    assert m["axis"] == "x"
    assert m["h_mm"] == pytest.approx([30.0, 10.0], rel=1e-4)
    assert m["y_mm"] == pytest.approx([10.0, 50.0], rel=1e-4)
    assert m["fgf_over_gf"] == pytest.approx([5.0 / (9.81 * 6e-5), 1.2e-3 / (9.81 * 3e-5)],
                                             rel=2e-3)   # 3 significant digits kept
    # the last two snapshots of each hold, their time from the hold's start
    snaps = [dict(snap, attrs=dict(phase=ph, time=t)) for ph, t in
             [("deposition", 0.1), ("fluidization", 0.4), ("fluidization", 0.7),
              ("fluidization", 1.0), ("fluidization", 1.6), ("fluidization", 2.0)]]
    holds = fibre_maps(snaps, [1.0, 2.0], 9.81, (0.12, 0.15, 0.024), per_hold=2)
    assert [[s["time"] for s in h] for h in holds] == [[0.7, 1.0], [pytest.approx(0.6), 1.0]]


def test_a_summary_is_written_with_its_number_lists_on_one_line(tmp_path):
    from fibrejax.studies.summary import read_summary, write_summary
    summ = {"format": "fibrejax-study-summary/1", "per_U": {"U": [0.2, 1e-05, -3.5, None]},
            "unit": {"overrides": ["a=[1, 2]", "b"]}, "pdfs": {"m": [[1, 2], [3, None]]}}
    path = str(tmp_path / "s.json")
    write_summary(path, summ)
    text = open(path).read()
    assert read_summary(path) == summ
    assert '"U": [ 0.2, 1e-05, -3.5, null ]' in text and "[ 3, null ]" in text
    assert '"a=[1, 2]",\n' in text      # strings stay one per line


def test_the_missing_seeds_of_an_entry_batch_into_one_sweep(tmp_path, monkeypatch, capsys):
    # seeds 1-3 of entry a, seed 3 done: batched, seeds 1 and 2 are one `fibrejax sweep
    # --vary scene.seed=1,2` into a-paper-s1+2 (members 0 and 1), entry b runs alone
    from fibrejax.studies import runner
    path = _study(tmp_path, _entry("a", seeds="[1, 2, 3]") +
                  _entry("b", extra=["fibres.n_fibres=41"]), head='batch_seeds = "yes"')
    study = load_study(path)
    assert study.batch_seeds == "yes"
    runs, summ = str(tmp_path / "runs"), str(tmp_path / "summ")
    os.makedirs(summ)
    with open(os.path.join(summ, "a-paper-s3.json"), "w") as f:
        json.dump({"format": "fibrejax-study-summary/1", "status": "complete", "cost": {}}, f)
    plans = plan(study, list(study.units), runs, summ)
    every = {p.unit.id: p for p in plans}
    todo = [p for p in plans if p.state in ("missing", "partial")]
    launches = runner.batch_launches(todo, every, runs, batch=True)
    assert [[p.unit.id for p in group] for group in launches] == \
        [["a-paper-s1", "a-paper-s2"], ["b-paper-s1"]]
    assert [p.member for p in launches[0]] == [0, 1] and launches[1][0].member is None
    assert launches[0][0].run_dir == os.path.join(runs, "a-paper-s1+2")
    alone = runner.batch_launches([p for p in plan(study, list(study.units), runs, summ)
                                   if p.state == "missing"], every, runs, batch=False)
    assert [len(group) for group in alone] == [1, 1, 1]
    # the command of the batch: a sweep over the seeds, without the seed's own --set
    cmds = _launches_recorded(monkeypatch)
    runner._Running(launches[0], runs, summ)
    cmd = cmds[0]
    assert cmd[3:8] == ["sweep", QUICK, "--vary", "scene.seed=1,2", "--out"]
    assert cmd[8] == os.path.join(runs, "a-paper-s1+2") and "scene.seed=1" not in cmd
    assert "fidelity.preset=paper" in cmd and "--resume" not in cmd
    # once started (its checkpoint there), the batch is found again, resumed as one even
    # with batching off and --only naming one of its seeds
    os.makedirs(os.path.join(runs, "a-paper-s1+2"))
    open(os.path.join(runs, "a-paper-s1+2", "checkpoint.h5"), "w").close()
    plans = plan(study, list(study.units), runs, summ)
    every = {p.unit.id: p for p in plans}
    assert (every["a-paper-s2"].state, every["a-paper-s2"].member) == ("partial", 1)
    again = runner.batch_launches([every["a-paper-s2"]], every, runs, batch=False)
    assert [[p.unit.id for p in group] for group in again] == [["a-paper-s1", "a-paper-s2"]]
    runner._Running(again[0], runs, summ)
    assert "--resume" in cmds[-1] and "scene.seed=1,2" in cmds[-1]
    assert main(["study", path, "--status"]) == 0
    assert "partial (in a-paper-s1+2)" in capsys.readouterr().out
    with pytest.raises(ConfigError, match="batch_seeds"):
        load_study(_study(tmp_path, _entry("a"), head='batch_seeds = "maybe"'))


@pytest.mark.slow   # a batched sweep of two seeds and one seed's serial run: ~2-3 min
def test_a_batched_seed_s_summary_is_its_serial_run_s(tmp_path):
    # reference: the serial run of seed 2 (its own unit, batching off), float64. The batched
    # program's lanes round in the last bits unlike the serial program (2.6e-14 Pa apart in
    # the first hold here): in a fixed bed (U = 0.6 m/s, index 0) that stays there, so it is
    # asked to 1e-9 of the bed weight per area W; the second hold (1.2 m/s) moves the bed,
    # which amplifies it chaotically: measured 2.1e-9 Pa on one machine and 1.9e-5 Pa
    # (1.4e-6 W) on another (repeatable run to run here), so it is asked to 1e-4 W, 100x the
    # larger. Seeds 1 and 2 differ by ~10 % of dP in the first hold and by 2.7e-2 W in the
    # second, so a member read for the wrong seed fails either
    f64 = ['fidelity.precision="float64"']
    path = _study(tmp_path, _entry("a", seeds="[1, 2]", extra=f64), head='batch_seeds = "yes"')
    env = dict(os.environ, PYTHONPATH=ROOT)
    done = subprocess.run([sys.executable, "-m", "fibrejax", "study", path], env=env,
                          capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "scene.seed=1,2" in done.stdout
    summ = tmp_path / "summ"
    batched = [json.loads((summ / f"a-paper-s{k}.json").read_text()) for k in (1, 2)]
    assert [b["status"] for b in batched] == ["complete", "complete"]
    assert [b["cost"]["members_in_run"] for b in batched] == [2, 2]
    (tmp_path / "serial").mkdir()
    serial_path = _study(tmp_path / "serial", _entry("a", seeds="[2]", extra=f64),
                         head='batch_seeds = "no"')
    serial_run = subprocess.run([sys.executable, "-m", "fibrejax", "study", serial_path],
                                env=env, capture_output=True, text=True, timeout=900)
    assert serial_run.returncode == 0, serial_run.stdout + serial_run.stderr
    serial = json.loads((tmp_path / "serial" / "summ" / "a-paper-s2.json").read_text())
    W = serial["scalars"]["bed_weight_per_area"]
    for key in ("pressure_drop_plenum", "bed_height", "vertical_fraction"):
        scale = W if "pressure" in key else 1.0
        got, ref = batched[1]["per_U"][key], serial["per_U"][key]
        assert len(got) == len(ref) == 2, key
        assert got[0] == pytest.approx(ref[0], rel=0, abs=1e-9 * scale), key
        assert got[1] == pytest.approx(ref[1], rel=0, abs=1e-4 * scale), key
    assert abs(batched[0]["per_U"]["pressure_drop_plenum"][1] -
               batched[1]["per_U"]["pressure_drop_plenum"][1]) > 1e-2 * W
    assert batched[1]["scalars"]["porosity_initial"] == \
        pytest.approx(serial["scalars"]["porosity_initial"], abs=1e-12)
    assert abs(batched[0]["per_U"]["pressure_drop_plenum"][0] /
               batched[1]["per_U"]["pressure_drop_plenum"][0] - 1) > 1e-3


def test_each_case_s_umf_is_set_beside_ergun_for_its_spheres_and_its_volume(tmp_path):
    # reference: ergun_umf at the run's own porosity, sphere diameter and properties (the
    # diameter of the fibre's volume: d_s n^(1/3)); the paper's 1.15 m/s beside AR 3
    from fibrejax.studies import paper
    study = load_study(os.path.join(PAPER, "study.toml"))
    summ = tmp_path / "summ"
    summ.mkdir()
    s = _fake_summary("case08-fast-s1", "case08", 0.875, 0.49)
    s["scalars"].update(spheres_per_fibre=3, sphere_diameter=2.752e-3, rho_f=500.0,
                        rho_g=1.204, mu_g=1.81e-5)
    (summ / "case08-fast-s1.json").write_text(json.dumps(s))
    from fibrejax.studies.report import write_report
    write_report(study, str(summ), str(tmp_path / "docs"))
    page = (tmp_path / "docs" / "reproduction.md").read_text()
    row = next(x for x in page.splitlines() if x.startswith("| case08 (AR 3) | 0.490"))
    e_s = paper.ergun_umf(0.49, d=2.752e-3)
    e_v = paper.ergun_umf(0.49, d=2.752e-3 * 3 ** (1 / 3))
    assert row == f"| case08 (AR 3) | 0.490 | 0.875 (1 seed) | {e_s:.3f} | {e_v:.3f} | 1.15 |"
    assert 0.7 < e_s < e_v < 1.0


def test_fig_8b_claim_weighs_the_fractions_drift_against_their_fluctuation():
    # references by hand: a fraction that only drifts linearly has std a W / sqrt(12) over a
    # window W, so its drift a W over its std is sqrt(12) = 3.46 (> 2: "no"); one that only
    # oscillates, A sin, over N whole periods has a fitted slope of at most 6 A / (pi N W)
    # and std A / sqrt(2): a ratio of at most 6 sqrt(2) / (pi N), 0.34 for N = 8 ("yes")
    from fibrejax.studies import paper
    from fibrejax.studies.report import Group
    t = np.round(np.arange(1, 301) * 0.01, 10)                 # a 3 s hold, 0.01 s samples
    wave = 0.2 + 0.01 * np.sin(2 * np.pi * t / 0.25)
    line = 0.2 + 0.02 * t

    def groups(column):
        frac = np.tile(wave[:, None], (1, 6))
        frac[:, 5] = column
        held = {"unit": {"case": "case08", "seed": 1}, "status": "complete",
                "series": [{"U": 1.22, "time": list(t), "theta_fraction": frac.tolist(),
                            "theta_fraction_labels": [f"r{j}" for j in range(6)]}]}
        sweep = {"unit": {"case": "case08", "seed": 1}, "status": "complete",
                 "scalars": {"U_mf": 1.0}}
        return {("case08", "fast", "umf"): Group("case08", "fast", "umf", [held]),
                ("case08", "fast", ""): Group("case08", "fast", "", [sweep])}
    ratio, worst, U = paper._orientation_drift(groups(line), "case08", 1.22)
    assert worst == "r5" and U == 1.22 and ratio == pytest.approx(12 ** 0.5, rel=1e-3)
    ratio, _, _ = paper._orientation_drift(groups(wave), "case08", 1.22)
    assert ratio <= 6 * 2 ** 0.5 / (np.pi * 8) * (1 + 1e-3)


def test_fig_5_and_6_claims_are_the_domains_u_mf_and_the_packed_beds_over_ergun():
    # references by hand: a packed branch at 0.88 / 0.94 of the Ergun line it is compared
    # with reads ratio 0.88 / 0.94 (points at and above 0.9 U_mf left out, they sit on the
    # plateau); 1 - ratio times H_mf is the layer, 0.12 x 30 mm = 3.6 mm and 0.06 x 60 mm =
    # 3.6 mm; U_mf 0.70 and 0.72 differ by 2.9 % (<= 5 %: yes), 0.80 and 1.00 by 25 % (no)
    from fibrejax.studies import paper
    from fibrejax.studies.report import Group

    def sweep(case, U_mf, ratio=None, H=None):
        U = [0.2, 0.4, 0.6, 0.7, 1.0]
        erg = [10.0 * u for u in U]
        s = {"unit": {"case": case, "seed": 1}, "status": "complete",
             "scalars": {"U_mf": U_mf, "H_mf": H, "porosity_initial": 0.39},
             "per_U": {"U": U, "ergun_pressure_drop": erg,
                       "pressure_drop_plenum": [(ratio or 1) * e if u < 0.63 else 1.0
                                                for u, e in zip(U, erg)]}}
        return Group(case, "fast", "", [s])
    groups = {(c, "fast", ""): g for c, g in (
        ("case01", sweep("case01", 0.70, 0.88, 0.030)),
        ("case04", sweep("case04", 0.70, 0.94, 0.060)),
        ("case06", sweep("case06", 0.72)), ("case02", sweep("case02", 1.00)),
        ("case08", sweep("case08", 0.80)))}
    rows = {r[1]: r for r in paper._ergun_claims(groups) + paper._domain_claims(groups)}
    assert "dP / Ergun = 0.880" in rows["case01"][3] and rows["case01"][4] == "no"
    assert "3.6 mm (case01) and 3.6 mm (case04)" in rows["case01"][5]
    assert "dP / Ergun = 0.940" in rows["case04"][3] and rows["case04"][4] == "yes"
    assert rows["case 1, case 6"][4] == "yes" and "2.9%" in rows["case 1, case 6"][3]
    assert rows["case 2, case 8"][4] == "no" and "25.0%" in rows["case 2, case 8"][3]
    assert rows["case 3, case 5, case 9"][4] == "not run yet"
    # the drag law of the reason, against Ergun at the packed porosity: within 2 % (Di
    # Felice's chi fits packed-bed data near Ergun at 0.39; the printed difference above)
    assert abs(paper._drag_over_ergun(0.39, 0.4) - 1) < 0.02


def test_the_orientation_claims_read_the_fluidized_points_of_fig_8d():
    # references by hand: AR 3 at 30 % at every fluidized point (the 0.9 U_mf point at 10 %
    # and the 1.05 U_mf overshoot at 45 % are left out) has mean 30 % and no change; AR 6
    # rising linearly from 20 % at 1.2 U_mf to 40 % at 2.2 U_mf: mean 30 %, change +20 points
    from fibrejax.studies import paper
    from fibrejax.studies.report import Group

    def sweep(case, fractions):
        U = [0.9, 1.05, 1.2, 1.45, 1.7, 1.95, 2.2]
        s = {"unit": {"case": case, "seed": 1}, "status": "complete", "scalars": {"U_mf": 1.0},
             "per_U": {"U": U, "vertical_fraction": fractions}}
        return Group(case, "fast", "", [s])
    groups = {("case08", "fast", ""): sweep("case08", [0.1, 0.45] + [0.3] * 5),
              ("case10", "fast", ""): sweep("case10", [0.1, 0.45, 0.2, 0.25, 0.3, 0.35, 0.4])}
    rows = paper._orientation_claims(groups)
    share = {r[1]: r for r in rows if "~30 %" in r[2]}
    assert share["case08"][3].startswith("30.0% (mean over U/U_mf = 1.20-2.20")
    assert share["case08"][4] == "yes" and share["case10"][3].startswith("30.0%")
    assert "+0.0 points" in next(r[3] for r in rows if r[1] == "case08" and "slightly" in r[2])
    rise = next(r for r in rows if r[1] == "case10" and "rises" in r[2])
    assert "+20.0 points" in rise[3] and rise[4] == "yes"
    assert next(r for r in rows if r[1] == "case09")[4] == "not run yet"


def test_the_inside_of_a_packed_bed_is_read_against_ergun_cell_by_cell():
    # reference: a pressure profile built from Ergun's gradient at each face's porosity plus
    # the gas's weight reads 1; one at 0.8 of it reads 0.8. The first plane (at the
    # distributor, porosity 0.5 here) and the bed's top (0.6, 0.95, 1) are left out: were
    # either read, the ratio would differ from 1 (their gradient is 3 x Ergun's here)
    from fibrejax.analysis.pressure import ergun_pressure_gradient
    from fibrejax.studies import paper
    from fibrejax.studies.report import Group
    d, rho, mu, dy, U = 4e-3, 1.2, 1.8e-5, 0.008, 0.3
    eps = np.array([0.5, 0.38, 0.39, 0.40, 0.38, 0.6, 0.95, 1.0])

    def group(scale):
        p = [500.0]
        for j in range(len(eps) - 1):
            e = 0.5 * (eps[j] + eps[j + 1])
            inner = 1 <= j and max(eps[j], eps[j + 1]) <= 0.39 + 0.03
            grad = (scale if inner else 3.0) * ergun_pressure_gradient(U, e, d, rho, mu)
            p.append(p[-1] - dy * (grad + rho * paper.G))
        s = {"status": "complete", "unit": {"case": "case01", "seed": 1},
             "scalars": {"U_mf": 0.7, "porosity_initial": 0.39, "spheres_per_fibre": 1,
                         "sphere_diameter": d, "rho_g": rho, "mu_g": mu},
             "profiles": {"y_m": list(dy * (0.5 + np.arange(len(eps)))), "U": [U, 0.7],
                          "pressure": [p, p], "porosity": [list(eps), list(eps)]}}
        return Group("case01", "fast", "", [s])
    assert paper._interior_ergun_ratio(group(1.0)) == pytest.approx(1.0, rel=1e-9)
    assert paper._interior_ergun_ratio(group(0.8)) == pytest.approx(0.8, rel=1e-9)


def test_the_plateau_table_averages_the_plateau_s_points_and_says_when_there_are_none():
    # references by hand: wall support 0.04 and 0.06 on the two plateau points (0.5 off it
    # is left out) average to +5.0 %; plateau / W is 1 + (-0.05); a run held only at U_mf
    # (no point on the plateau: plateau_deviation None) says so instead of printing nan
    from fibrejax.studies import paper
    from fibrejax.studies.report import Group

    def run(name, dev, on):
        s = {"unit": {"case": name, "seed": 1}, "status": "complete",
             "scalars": {"plateau_deviation": dev},
             "per_U": {"on_plateau": on, "wall_support_fraction": [0.5, 0.04, 0.06][:len(on)],
                       "budget_closure_storage": [0.5, 0.001, -0.001][:len(on)]}}
        return Group(name, "fast", "", [s])
    rows = paper._plateau_rows({"a": run("case06", -0.05, [0, 1, 1]),
                                "b": run("case07", None, [0])})
    assert rows[0].split(" | ")[2:] == ["0.950", "+5.0 %", "+0.0 % |"]
    assert "no hold on the plateau" in rows[1] and "nan" not in rows[1]


def test_the_u_mf_reason_places_both_values_against_ergun_for_the_fibre_s_spheres():
    # reference: Ergun's U_mf found here by bisection of its pressure gradient against the
    # buoyant weight (not the closed form of fibrejax.studies.paper.ergun_umf), for the AR 6
    # fibre's spheres (d_s = 3.969 mm / 6^(1/3)) and for spheres of its volume (3.969 mm) at
    # porosity 0.55; fibrejax's U_mf put 3 % above the second is "at" it (within 5 %), the
    # paper's 1.45 m/s lies above both (about 1.17 m/s for d_eq)
    from fibrejax.studies import paper
    from fibrejax.studies.report import Group
    mu, rho_g, rho_p, g, eps = 1.81e-5, 1.204, 500.0, 9.81, 0.55

    def ergun(d):
        lo, hi = 0.0, 10.0
        for _ in range(100):
            U = 0.5 * (lo + hi)
            dp = (150 * mu * U * (1 - eps) ** 2 / (eps ** 3 * d ** 2)
                  + 1.75 * rho_g * U ** 2 * (1 - eps) / (eps ** 3 * d))
            lo, hi = (U, hi) if dp < (1 - eps) * (rho_p - rho_g) * g else (lo, U)
        return U
    d_eq = 0.003969
    lo, hi = ergun(d_eq / 6 ** (1 / 3)), ergun(d_eq)
    s = {"unit": {"case": "case10", "seed": 1}, "status": "complete",
         "scalars": {"U_mf": 1.03 * hi, "porosity_initial": eps, "spheres_per_fibre": 6,
                     "sphere_diameter": d_eq / 6 ** (1 / 3), "rho_f": rho_p, "rho_g": rho_g,
                     "mu_g": mu}}
    text = paper._ergun_reason({("case10", "fast", ""): Group("case10", "fast", "", [s])},
                               "case10")
    assert f"gives {lo:.2f} m/s for the fibre's spheres and {hi:.2f} m/s" in text
    assert f"fibrejax's {1.03 * hi:.2f} lies at Ergun's for volume-equivalent spheres (" in text
    assert text.endswith("the paper's 1.45 above both") and 1.45 > 1.05 * hi


def test_the_figures_say_which_cases_repeat_another_s_run():
    # cases 11 and 12 at fast are case 10's run (the summary says so): one sentence names
    # both; a case with its own run is not named
    from fibrejax.studies import paper
    from fibrejax.studies.report import Group
    groups = {}
    for case, shared in (("case10", ""), ("case11", "case10-fast"), ("case12", "case10-fast"),
                         ("case08", "")):
        g = Group(case, "fast", "", [])
        g.shared_with = shared
        groups[(case, "fast", "")] = g
    lines = paper._shared_lines(groups)
    assert len(lines) == 1 and lines[0].startswith("At `fast`, case11, case12 are the same "
                                                   "model as case10-fast")
    assert "case08" not in lines[0]


def test_a_resumed_run_s_peak_memory_is_the_largest_of_its_processes(tmp_path, monkeypatch):
    # a run resumed in a new process: its summary keeps the larger of the peak it had
    # (2.0 GB) and the new process's (1.5 GB keeps 2.0, 2.5 GB gives 2.5; none keeps 2.0)
    from types import SimpleNamespace
    from fibrejax.studies import runner
    (tmp_path / "results.h5").write_bytes(b"")
    monkeypatch.setattr(runner, "summarize", lambda results, unit, n, peak, series, member:
                        {"cost": {"peak_memory_gb": peak}})
    monkeypatch.setattr(runner, "write_summary", lambda path, s: None)
    monkeypatch.setattr(runner, "_unit_dict", lambda unit, overrides: {})
    for new, kept in ((1.5, 2.0), (2.5, 2.5), (None, 2.0)):
        p = SimpleNamespace(run_dir=str(tmp_path), summary={"cost": {"peak_memory_gb": 2.0}},
                            unit=SimpleNamespace(at_umf=(), summary_path=lambda s: s),
                            overrides=[], member=None,
                            cfg=SimpleNamespace(protocol=SimpleNamespace(velocities=(1.0,))))
        runner._write_unit_summary(p, str(tmp_path), str(tmp_path), peak_gb=new)
        assert p.summary["cost"]["peak_memory_gb"] == kept


def test_fig_15c_claims_read_every_deposited_bed_partial_runs_included():
    # A run's sweep never changes its deposited bed, so a partial run's packed porosity
    # counts; a partial run still depositing (no deposition_porosity yet) does not. The
    # references by hand: the slope is cov(log10 E_b, eps) / var(log10 E_b) written out,
    # the spread floor 0.003 (case 10's two beds differ by 0.0027).
    from fibrejax.studies import paper
    from fibrejax.studies.report import Group

    def bed(case, eps, status="partial", label=""):
        sc = {} if eps is None else {"deposition_porosity": eps}
        return {"unit": {"case": case, "seed": 1, "label": label}, "status": status,
                "scalars": sc, "per_U": {}}

    def groups(eps13, eps15=(0.58,)):
        G = {("case10", "fast", ""): Group("case10", "fast", "", [
                 bed("case10", 0.6255, "complete"), bed("case10", 0.6282)]),
             ("case13", "fast", "bonded"): Group("case13", "fast", "bonded", [
                 bed("case13", eps13, label="bonded"), bed("case13", None, label="bonded")]),
             ("case14", "fast", ""): Group("case14", "fast", "", [bed("case14", 0.60)]),
             ("case15", "fast", ""): Group("case15", "fast", "", [bed("case15", e)
                                                                  for e in eps15]),
             ("case16", "fast", ""): Group("case16", "fast", "", [bed("case16", 0.55)])}
        return {r[2]: r for r in paper._packed_porosity_claims(G)}

    plateau = "the packed porosity is on a plateau for E_b >= 4.4e6 Pa"
    trend = "the packed porosity generally decreases as E_b decreases (below 4.4e6 Pa)"
    rows = groups(0.62625)
    # case 10: mean 0.62685, sd 0.0019; case 13 bonded: one bed (its second still deposits)
    assert rows[plateau][4] == "yes" and "(1 bed, 4.4e6 bonded" in rows[plateau][3]
    assert "difference -0.0006" in rows[plateau][3] and "spread 0.0060" in rows[plateau][3]
    x = np.log10([4.4e2, 4.4e3, 4.4e4, 4.4e6])
    y = np.array([0.55, 0.58, 0.60, 0.62625])
    slope = ((x - x.mean()) * (y - y.mean())).sum() / ((x - x.mean()) ** 2).sum()
    assert rows[trend][4] == "yes" and f"slope {slope:+.4f} per decade" in rows[trend][3]
    assert groups(0.615)[plateau][4] == "no"          # 0.012 apart: more than 2 x 0.003
    assert groups(0.55)[trend][4] == "no"             # softest = stiffest: no fall
    missing = groups(0.626, eps15=(None,))[trend]
    assert missing[4] == "not run yet" and "case15" in missing[5]


def test_the_presets_at_the_paper_s_scale_weigh_the_difference_by_the_seed_spread():
    # references by hand: fast seeds U_mf 0.68 and 0.70 (s = 0.01414), balanced one seed
    # 0.72 takes fast's spread: se = s sqrt(1/2 + 1) = 0.01732, z = (0.69 - 0.72) / se =
    # -1.73 (inside), the difference -4.2 %; H/H_mf at 1.5 U_mf of the 0.70 seed is read
    # between its holds at 0.8 and 1.2 m/s (1.0 and 1.1) at 1.05 m/s: 1.0625
    from fibrejax.studies import paper
    from fibrejax.studies.report import Group

    def seed(preset, umf, wall):
        s = _fake_summary(f"case06-{preset}", "case06", umf, 0.39)
        s["unit"]["preset"] = preset
        s["scalars"]["deposition_porosity"] = 0.39
        s["cost"]["sweep_wall_per_simulated_s"] = wall
        return s
    fast = Group("case06", "fast", "", [seed("fast", 0.68, 20.0), seed("fast", 0.70, 20.0)])
    assert paper._at_multiple(fast.summaries[1], "H_over_Hmf", 1.5) == pytest.approx(1.0625)
    assert math.isnan(paper._at_multiple(fast.summaries[1], "H_over_Hmf", 3.0))  # past 2 m/s
    rel, z = paper.preset_difference([0.68, 0.70], [0.72])
    assert rel == pytest.approx(0.69 / 0.72 - 1) and z == pytest.approx(-0.03 / (
        0.02 ** 0.5 * 0.1 * 1.5 ** 0.5), rel=1e-9)
    assert math.isnan(paper.preset_difference([0.7], [0.72])[1])      # no spread: no z
    groups = {("case06", "fast", ""): fast,
              ("case06", "balanced", ""): Group("case06", "balanced", "",
                                                [seed("balanced", 0.72, 70.0)])}
    rows = paper._preset_rows(groups)
    umf = next(r for r in rows if "U_mf (m/s)" in r)
    assert umf.split(" | ")[4:] == ["-4.2 %", "-1.7", "yes |"]
    assert "3.5x the time at balanced" in next(r for r in rows if "wall s per" in r)
    assert not any("vertical fraction" in r for r in rows)            # spheres: no column
    # one preset only: no row
    assert paper._preset_rows({("case06", "fast", ""): fast}) == []


def test_a_unit_is_priced_by_the_holds_most_like_its_own():
    # references by hand: measured / modelled over the chosen holds (sum over sum); a fast
    # sphere run measured at 2x eq C does not price a balanced one, whose DEM share differs
    from types import SimpleNamespace as NS
    from fibrejax.studies.runner import _scale_for

    def unit(preset, model):
        return NS(unit=NS(preset=preset), size=NS(fibre_model=model))
    fast, bal, bal_new, paper_new, rigid_new = (
        unit("fast", "spheres"), unit("balanced", "spheres"), unit("balanced", "spheres"),
        unit("paper", "spheres"), unit("fast", "rigid"))
    timed = [(fast, 20.0, 10.0), (fast, 40.0, 20.0),       # own ratio 60 / 30 = 2
             (bal, 10.0, 40.0), (bal, 30.0, 40.0)]         # 40 / 80 = 0.5
    assert _scale_for(fast, timed) == pytest.approx(2.0)
    assert _scale_for(bal_new, timed) == pytest.approx(0.5)               # its preset's
    assert _scale_for(paper_new, timed) == pytest.approx(100.0 / 110.0)   # spheres at any
    assert _scale_for(rigid_new, timed) == pytest.approx(100.0 / 110.0)   # no rigid: all
    assert _scale_for(rigid_new, []) == 1.0
