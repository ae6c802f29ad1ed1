"""The run folder: --overwrite loses nothing the new run does not replace, one run at a time
per folder (a lock, taken over from a dead run), no litter of killed atomic writes."""
import os
import subprocess
import sys

import pytest

from fibrejax.cli import main
from fibrejax.errors import ConfigError
from fibrejax.jobs import RunFolder
from fibrejax.io.runlock import BACKUP, LOCK, FolderInUse, lock_folder

from _beds import TINY_DRY as TINY  # noqa: E402


def _scene(tmp_path):
    p = tmp_path / "scene.toml"
    p.write_text(TINY)
    return str(p)


def _old_run(folder):
    """A folder holding a finished run (its files' bytes are what must survive)."""
    folder.mkdir()
    files = {"results.h5": os.urandom(256), "checkpoint.h5": os.urandom(128),
             "deposition.png": os.urandom(64)}
    for name, data in files.items():
        (folder / name).write_bytes(data)
    return files


def _contents(folder):
    return {p: (folder / p).read_bytes() for p in os.listdir(folder)}


def _one_line(capsys, *needles):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    for n in needles:
        assert n in err[0], err[0]
    return err[0]


def _dead_pid():
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_overwrite_keeps_the_old_run_when_the_job_refuses_the_config(tmp_path, capsys,
                                                                    monkeypatch):
    # a refusal found only once the job runs (here: the fibres cannot be inserted)
    import fibrejax.scene.build as build

    def cannot_insert(*args, **kwargs):
        raise ConfigError("fibres.n_fibres", "could only insert 3 of 8 fibres")

    monkeypatch.setattr(build, "insert_fibres", cannot_insert)
    out = tmp_path / "run"
    before = _old_run(out)
    assert main(["run", _scene(tmp_path), "--out", str(out), "--overwrite"]) == 2
    _one_line(capsys, "fibres.n_fibres")
    assert _contents(out) == before            # every old file back, nothing else left


def test_overwrite_with_an_ensemble_of_nothing_is_refused_first(tmp_path, capsys):
    out = tmp_path / "run"
    before = _old_run(out)
    assert main(["run", _scene(tmp_path), "--out", str(out), "--overwrite",
                 "--set", 'scene.job="ensemble"']) == 2
    _one_line(capsys, "ensemble.vary")
    assert _contents(out) == before


def test_a_backup_left_by_a_killed_overwrite_is_put_back(tmp_path, capsys):
    # kill -9 after --overwrite moved the old run aside, before the new one wrote anything
    out = tmp_path / "run"
    before = _old_run(out)
    (out / BACKUP).mkdir()
    for name in before:
        os.replace(out / name, out / BACKUP / name)
    assert main(["run", _scene(tmp_path), "--out", str(out)]) == 2
    _one_line(capsys, "holds a run", "--overwrite")
    assert _contents(out) == before


def test_a_second_run_into_a_folder_in_use_is_refused(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    held = lock_folder(str(out))           # the first run, before its first checkpoint
    try:
        assert main(["run", _scene(tmp_path), "--out", str(out)]) == 2
        _one_line(capsys, "config error: --out:", "in use", f"pid {os.getpid()}")
        assert sorted(os.listdir(out)) == [LOCK]
    finally:
        held.release()
    assert os.listdir(out) == []               # released: the lock file is gone


def test_two_claims_of_one_folder_and_a_dead_runs_lock_taken_over(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / LOCK).write_text(f"{_dead_pid()} {os.uname().nodename} 2026-01-01T00:00:00\n")
    folder = RunFolder(str(out))
    with folder.claim(resume=False, overwrite=False):
        assert (out / LOCK).read_text().split()[0] == str(os.getpid())
        with pytest.raises(FolderInUse, match="in use"):
            with RunFolder(str(out)).claim(resume=False, overwrite=False):
                pass
    assert not (out / LOCK).exists()


def test_orphaned_temporary_files_are_removed_on_resume(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "checkpoint.h5").write_bytes(b"state")
    (out / ".tmp-k3j2checkpoint.h5").write_bytes(b"half")    # kill -9 inside an atomic write
    (out / ".tmp-9zq1results.h5").write_bytes(b"half")
    (out / "notes.txt").write_text("mine")
    with RunFolder(str(out)).claim(resume=True, overwrite=False):
        pass
    assert sorted(os.listdir(out)) == ["checkpoint.h5", "notes.txt"]
