"""Jobs own their edges: a job registered anywhere gets its own ``fibrejax analyze`` and
``fibrejax plot`` (the results file names its job), and the command line names no job."""
import ast
import os

import pytest

import fibrejax.cli
from fibrejax import set_precision
from fibrejax.cli import main
from fibrejax.jobs import JOBS, Job, results_job
from fibrejax.jobs.deposition import DepositionJob
from fibrejax.jobs.ensemble import EnsembleJob
from fibrejax.jobs.fluidization import FluidizationJob
from fibrejax.io.results import ResultsRecorder


class ToyJob(Job):
    """A job of this test module: its summary and its plot are its own."""

    name = "toy-job-of-a-test"

    @staticmethod
    def summarize(res: dict) -> str:
        return f"toy summary: answer = {float(res['attrs']['answer']):g}"

    @staticmethod
    def plot(res: dict, out_dir: str) -> list[str]:
        path = os.path.join(out_dir, "toy.txt")
        with open(path, "w") as f:
            f.write("drawn")
        return [path]


@pytest.fixture(autouse=True)
def _keep_float64():
    # the command line switches precision per config; the rest of the suite runs in float64
    yield
    set_precision("float64")


@pytest.fixture
def toy_registered():
    JOBS.register(ToyJob.name, ToyJob)
    yield
    JOBS._entries.pop(ToyJob.name)


def _toy_results(tmp_path):
    rec = ResultsRecorder()
    rec.set_attrs(dict(job=ToyJob.name, answer=42.0))
    path = str(tmp_path / "results.h5")
    rec.write(path, xdmf=False)
    return path


def test_a_job_registered_elsewhere_has_its_own_analyze_and_plot(tmp_path, capsys,
                                                                 toy_registered):
    path = _toy_results(tmp_path)
    assert main(["analyze", str(tmp_path)]) == 0
    assert capsys.readouterr().out == "toy summary: answer = 42\n"
    assert main(["plot", path, "--out", str(tmp_path / "figs")]) == 0
    assert capsys.readouterr().out.split() == [str(tmp_path / "figs" / "toy.txt")]
    assert (tmp_path / "figs" / "toy.txt").read_text() == "drawn"
    # the library's entry points dispatch the same way
    from fibrejax.jobs import summarize_results
    assert summarize_results(path).startswith("toy summary")


def test_a_job_not_registered_here_is_one_line(tmp_path, capsys):
    _toy_results(tmp_path)
    assert main(["analyze", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and ToyJob.name in err[0] and "not registered" in err[0]


def test_files_without_a_job_are_read_by_their_content():
    summary = {"U": [1.0], "attrs": {}}
    assert results_job({"attrs": {}, "members": [{}]}) is EnsembleJob
    assert results_job({"attrs": {}, "summary": {}, "deposition": {"bed_height": 1}}) \
        is DepositionJob
    assert results_job({"attrs": {}, "summary": summary, "deposition": {"bed_height": 1}}) \
        is FluidizationJob
    assert results_job({"attrs": {}}) is FluidizationJob      # its reader says what is wrong
    assert results_job({"attrs": {"job": b"deposition"}, "summary": summary}) is DepositionJob


def test_the_command_line_names_no_job():
    # every string constant of cli.py: none is a registered job's name
    tree = ast.parse(open(fibrejax.cli.__file__).read())
    strings = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant)
               and isinstance(n.value, str)}
    assert not strings & set(JOBS.names()), strings & set(JOBS.names())
    # and the sub-commands of their own go through the jobs' ``command``
    assert {JOBS.get(n).command for n in JOBS} >= {"calibrate", "sweep"}


def test_a_jobs_check_runs_before_anything_is_written(tmp_path, capsys, monkeypatch):
    # `fibrejax run` calls the job's own check: a refusal there is one line, no folder
    from fibrejax.errors import ConfigError

    def refuse(cfg):
        raise ConfigError("scene.job", "refused by the job's check")

    monkeypatch.setattr(DepositionJob, "check", staticmethod(refuse))
    cfg = tmp_path / "dry.toml"
    cfg.write_text('[scene]\nname = "dry"\n[gas]\nenabled = false\n')
    out = tmp_path / "out"
    assert main(["run", str(cfg), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["fibrejax: config error: scene.job: refused by the job's check"]
    assert not out.exists()


def test_interrupt_message_is_the_jobs(monkeypatch, tmp_path, capsys):
    import fibrejax.jobs.calibration as cal

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(cal.CalibrationJob, "check", staticmethod(interrupted))
    cfg = tmp_path / "c.toml"
    cfg.write_text('[scene]\nname = "c"\n')
    assert main(["calibrate", str(cfg), "--out", str(tmp_path / "o")]) == 130
    assert cal.CalibrationJob.kept_on_interrupt in capsys.readouterr().err


def test_the_scenes_warnings_are_said_before_the_run(tmp_path, capsys, monkeypatch):
    # check_scene's warnings (what runs otherwise than asked) reach stderr through Job.check
    import fibrejax.scene.build as build
    from fibrejax.errors import ConfigError

    def warned(cfg):
        return ["protocol.hold_time = 1 s runs as 2 records"]

    def stop(*args, **kwargs):
        raise ConfigError("test", "stopped after the check")

    monkeypatch.setattr(build, "check_scene", warned)
    monkeypatch.setattr(fibrejax.cli, "_run_in", stop)
    cfg = tmp_path / "dry.toml"
    cfg.write_text('[scene]\nname = "dry"\n[gas]\nenabled = false\n')
    assert main(["run", str(cfg), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert "fibrejax: warning: protocol.hold_time = 1 s runs as 2 records" in err
