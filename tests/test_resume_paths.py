"""Paths the presets switch on that no other test runs: rigid fibres in a coupled job through
a checkpoint and ``--resume``; a float32 job stopped by a real SIGTERM through the command
line (exit 143 after a checkpoint) and resumed; a corrupted checkpoint refused through the
command line.

Reference: the same config run uninterrupted through the command line. A resumed run must
equal it bit for bit (every /summary and /timeseries column and every particle snapshot,
compared with ``np.testing.assert_array_equal``), so any state the checkpoint drops or
rebuilds differently (a rigid body's orientation, float32's compensated positions, the
neighbour table) fails the test.
"""
import os
import shutil
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from fibrejax import config
from fibrejax.cli import main
from fibrejax.io.checkpoint import checkpoint_leaves, read_checkpoint_meta
from fibrejax.io.results import read_results
from fibrejax.scene.build import fibre_model

from _signals import SignalAt, velocities_written

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
QUICK = os.path.join(ROOT, "configs", "quickstart.toml")
# 40 AR-4 fibres (quickstart's E_b = 4.4e5 Pa), 0.04 s of deposition, three holds of 0.03 s
TINY = ["fibres.n_fibres=40", "domain.size=[0.03, 0.06, 0.015]", "deposition.time=0.04",
        "protocol.velocities=[0.6, 0.9, 1.2]", "protocol.hold_time=0.03",
        "protocol.average_time=0.02", "output.series_interval=0.005",
        "output.snapshot_interval=0.01"]
# E_b = 4.4e5 >= rigid_above: every fibre one rigid body (what `fast` and `balanced` do to
# the paper's stiff fibres), in float64
RIGID = TINY + ["fidelity.rigid_above=4.4e5", 'fidelity.precision="float64"']
FLOAT32 = TINY + ['fidelity.precision="float32"']


def _sets(keys):
    return sum((["--set", t] for t in keys), [])


def assert_same_run(a, b):
    """Every /summary and /timeseries column and every particle snapshot of the run in
    folder ``b`` equals the one in ``a`` bit for bit."""
    ra, rb = read_results(str(a / "results.h5")), read_results(str(b / "results.h5"))
    for group in ("summary", "timeseries"):
        # every column but the wall-clock seconds a hold took (a measured cost, not a result)
        keys = sorted(k for k in ra[group] if k not in ("attrs", "wall_time"))
        assert keys == sorted(k for k in rb[group] if k not in ("attrs", "wall_time")), group
        assert keys, group
        for k in keys:
            np.testing.assert_array_equal(np.asarray(rb[group][k]), np.asarray(ra[group][k]),
                                          err_msg=f"{group}/{k}")
    with h5py.File(a / "results.h5") as fa, h5py.File(b / "results.h5") as fb:
        assert sorted(fa["particles"]) == sorted(fb["particles"])
        for name in fa["particles"]:
            for ds in ("position", "velocity", "angular_velocity", "gas_force"):
                np.testing.assert_array_equal(fb["particles"][name][ds][()],
                                              fa["particles"][name][ds][()],
                                              err_msg=f"particles/{name}/{ds}")
        return fa["particles"][sorted(fa["particles"])[-1]]["position"].dtype


@pytest.mark.slow   # five tiny coupled runs in this process: 290 s on 2 cores at load 8
def test_rigid_fibres_in_a_coupled_job_resume_bit_for_bit(tmp_path, monkeypatch):
    cfg = config.load(QUICK, RIGID)
    assert fibre_model(cfg) == "rigid"          # the run below is the rigid-body path
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["run", QUICK, "--out", str(a)] + _sets(RIGID)) == 0
    # the same through the command line, stopped by a real SIGTERM in the second hold
    # (the meter's 8th fluidization update; 6 chunks a hold), then --resume
    import fibrejax.progress
    monkeypatch.setattr(fibrejax.progress, "console_meter",
                        lambda: SignalAt("fluidization", signal.SIGTERM, 8))
    assert main(["run", QUICK, "--out", str(b)] + _sets(RIGID)) == 143
    ck = str(b / "checkpoint.h5")
    assert read_checkpoint_meta(ck)["sweep"]["k"] == 1
    paths = [p for p, _, _ in checkpoint_leaves(ck)]
    # the coupled state carries rigid bodies (their orientation quaternions), so the
    # checkpoint round trip below is the rigid one
    assert any(p.endswith("bodies.q") and "deposited" not in p for p in paths), paths
    # the small hold checkpoint (what a study packs) of the hold finished before the stop:
    # the state without the deposited bed, which an ascending sweep never goes back to
    hold = b / "checkpoint-hold.h5"
    assert read_checkpoint_meta(str(hold))["sweep"]["k"] == 1
    held = [p for p, _, _ in checkpoint_leaves(str(hold))]
    assert not any("deposited" in p for p in held) and any("deposited" in p for p in paths)
    assert {p for p in held if p.startswith("['state']")} <= set(paths)
    c = tmp_path / "c"                         # another machine: only the hold checkpoint
    c.mkdir()
    shutil.copy(hold, c / "checkpoint.h5")
    monkeypatch.undo()
    assert main(["run", QUICK, "--out", str(b), "--resume"] + _sets(RIGID)) == 0
    assert assert_same_run(a, b) == np.float64
    # resumed from it, the run goes on at the second hold bit for bit: every hold's /summary
    # row (the first's travelled in the state), the series from the second hold on
    assert main(["run", QUICK, "--out", str(c), "--resume"] + _sets(RIGID)) == 0
    ra, rc = read_results(str(a / "results.h5")), read_results(str(c / "results.h5"))
    assert rc["attrs"]["records_from_hold"] == 1
    for k in ra["summary"]:
        if k not in ("attrs", "wall_time"):
            np.testing.assert_array_equal(np.asarray(rc["summary"][k]),
                                          np.asarray(ra["summary"][k]), err_msg=k)
    t_a, t_c = np.asarray(ra["timeseries"]["time"]), np.asarray(rc["timeseries"]["time"])
    tail = len(t_a) - len(t_c)
    assert 0 < tail < len(t_a)
    for k in ("time", "pressure_drop", "bed_height"):
        np.testing.assert_array_equal(np.asarray(rc["timeseries"][k]),
                                      np.asarray(ra["timeseries"][k])[tail:], err_msg=k)
    assert not any("deposited" in p for p, _, _ in checkpoint_leaves(str(c / "checkpoint.h5")))
    # mode "independent" restarts every U from the deposited bed: its hold checkpoint keeps it
    d = tmp_path / "d"
    indep = RIGID[:3] + ["protocol.velocities=[0.6, 0.9]", 'protocol.mode="independent"'] \
        + RIGID[4:]
    assert main(["run", QUICK, "--out", str(d)] + _sets(indep)) == 0
    assert any("deposited" in p for p, _, _ in checkpoint_leaves(str(d / "checkpoint-hold.h5")))


def _cli(args):
    env = dict(os.environ, PYTHONPATH=ROOT)
    env.pop("FIBREJAX_PRECISION", None)
    return [sys.executable, "-m", "fibrejax"] + args, env


@pytest.mark.slow   # three float32 runs in subprocesses: 480 s on 2 cores at load 8
def test_float32_job_stopped_by_sigterm_exits_143_and_resumes_bit_for_bit(tmp_path, capsys):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    cmd, env = _cli(["run", QUICK, "--out", str(a)] + _sets(FLOAT32))
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    # a real SIGTERM to the command line once the first velocity is written (two to go)
    cmd, env = _cli(["run", QUICK, "--out", str(b)] + _sets(FLOAT32))
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    deadline = time.time() + 600
    while (time.time() < deadline and not velocities_written(b / "results.h5")
           and proc.poll() is None):
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=600)
    # compared with: the documented status (128 + 15) and a checkpoint past the first hold
    assert proc.returncode == 143, (out + err)[-3000:]
    assert "interrupted by SIGTERM" in err, err[-3000:]
    meta = read_checkpoint_meta(str(b / "checkpoint.h5"))
    assert meta["stage"] == "sweep" and meta["sweep"]["k"] >= 1, meta.get("sweep")
    # a copy with one flipped bit in its largest leaf is refused through the command line,
    # naming the file, with exit 2, the copy untouched
    shutil.copytree(b, c)
    ck = c / "checkpoint.h5"
    with h5py.File(ck, "r+") as f:
        name = max(f["leaves"], key=lambda k: f["leaves"][k].size)
        ds = f["leaves"][name]
        arr = ds[()]
        arr.reshape(-1).view(np.uint8)[arr.nbytes // 2] ^= np.uint8(1 << 2)
        ds[...] = arr
    corrupted = ck.read_bytes()
    capsys.readouterr()
    assert main(["run", QUICK, "--out", str(c), "--resume"] + _sets(FLOAT32)) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines and "corrupted" in lines[-1] and str(ck) in lines[-1], lines
    assert ck.read_bytes() == corrupted
    # the intact one resumes (a subprocess, as a user would) to the uninterrupted run's bytes
    cmd, env = _cli(["run", QUICK, "--out", str(b), "--resume"] + _sets(FLOAT32))
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert assert_same_run(a, b) == np.float32
