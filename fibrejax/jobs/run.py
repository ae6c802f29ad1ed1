"""Running a job from a config: pick it, guard its folder, defer Ctrl-C/SIGTERM, run it."""
from __future__ import annotations

import os

from ..config import Config
from ..errors import ConfigError
from ..progress import NullMeter
from ..runner import deferred_interrupts
from .base import JobContext, RunFolder


def auto_job(cfg: Config) -> str:
    """What ``scene.job = "auto"`` runs, one rule whatever the order jobs register in:
    ``"ensemble"`` when ``ensemble.vary`` is set, else ``"deposition"`` when
    ``gas.enabled`` is false, else ``"fluidization"``."""
    if cfg.ensemble.vary:
        return "ensemble"
    return "fluidization" if cfg.gas.enabled else "deposition"


def job_for(cfg: Config):
    """The job class a config runs: ``scene.job``, or for "auto" :func:`auto_job`'s.
    A name no job is registered under is a ConfigError (one line, the registered names, the
    plugins' among them: fibrejax.plugins are loaded first)."""
    from ..plugins import load_plugins
    from . import JOBS
    load_plugins(cfg.scene.plugins)
    name = auto_job(cfg) if cfg.scene.job == "auto" else cfg.scene.job
    if name not in JOBS:
        raise ConfigError("scene.job", f"must be one of {', '.join(('auto',) + JOBS.names())}; "
                                       f"got {name!r}")
    return JOBS.get(name)


def job_class(cfg: Config, job: str | None = None):
    """The job class named ``job`` (a registered name), else the one ``cfg`` runs."""
    from . import JOBS
    return job_for(cfg) if job is None else JOBS.get(job)


def job_for_command(command: str):
    """The registered job whose own sub-command is ``command`` (``Job.command``)."""
    from . import JOBS
    for name in JOBS:
        if JOBS.get(name).command == command:
            return JOBS.get(name)
    raise LookupError(f"no registered job has the command {command!r}")


def results_job(res: dict, path: str = "results"):
    """The job class that reads a results file (``res``: :func:`fibrejax.io.results.read_results`).

    The file's root attribute ``job`` names it; a file without one (written before the
    attribute was) is read by its content, as it always was: an ensemble's if it has
    ``/members``, a calibration's (calibration.h5) if it has ``/parameters`` and
    ``/covariance``, a dry deposition's if it has a ``/deposition`` group and no
    ``/summary``, else a fluidization's. A job that is not registered here (nor by an
    entry-point plugin, fibrejax.plugins) is a ConfigError naming it.
    """
    from ..plugins import load_plugins
    from . import JOBS
    load_plugins()
    from .calibration import CalibrationJob
    from .deposition import DepositionJob
    from .ensemble import EnsembleJob
    from .fluidization import FluidizationJob
    name = (res.get("attrs") or {}).get("job")
    if isinstance(name, bytes):
        name = name.decode()
    if name:
        if name not in JOBS:
            raise ConfigError("results", f"{path} was written by the job {name!r}, which is "
                              f"not registered here (registered: {', '.join(JOBS)}); import "
                              "the module that registers it")
        return JOBS.get(name)
    if "members" in res:
        return EnsembleJob
    if "parameters" in res and "covariance" in res:
        return CalibrationJob
    if not (res.get("summary") or {}).keys() - {"attrs"} and "bed_height" in (
            res.get("deposition") or {}):
        return DepositionJob
    return FluidizationJob


def summarize_results(h5_path: str) -> str:
    """What ``fibrejax analyze`` prints of a results.h5 of any job: the ``summarize`` of
    the job that wrote it (:func:`results_job`)."""
    from ..plots import load_results
    res = load_results(h5_path)
    return results_job(res, h5_path).summarize(res)


def plot_results(h5_path: str, out_dir: str) -> list[str]:
    """Write the plots of a results.h5 of any job into ``out_dir`` (the ``plot`` of the job
    that wrote it, :func:`results_job`); return their paths."""
    from ..plots import load_results
    res = load_results(h5_path)
    os.makedirs(out_dir, exist_ok=True)
    return results_job(res, h5_path).plot(res, out_dir)


def results_file(folder: str) -> str:
    """The results file a run's folder holds: its results.h5, else the first run file of a
    registered job that is not a checkpoint (a calibration's calibration.h5); results.h5's
    path when it holds none."""
    import os

    from . import JOBS
    from .base import CHECKPOINT, RESULTS
    names = [RESULTS] + [n for job in JOBS for n in JOBS.get(job).run_files
                         if n not in (RESULTS, CHECKPOINT)]
    for name in names:
        if os.path.isfile(os.path.join(folder, name)):
            return os.path.join(folder, name)
    return os.path.join(folder, RESULTS)


def run_job(cfg: Config, out_dir: str, *, meter=None, resume: bool = False,
            overwrite: bool = False, quiet: bool = False, job: str | None = None,
            knob_sources: dict | None = None) -> dict:
    """Run the job of ``cfg`` (or the registered job named ``job``) into ``out_dir``;
    returns its summary dict.

    The folder is refused if it holds a run of that job and neither ``resume`` nor
    ``overwrite`` is given (fibrejax.jobs.base.RunFolder). Ctrl-C and SIGTERM stop
    the run at the next chunk boundary with a checkpoint written (or, for a calibration,
    with the best parameters so far; fibrejax.runner.Interrupted, a KeyboardInterrupt, is
    raised then). ``meter`` is a progress meter (fibrejax.progress; default: none).
    ``knob_sources``: where each fidelity knob came from
    (:func:`fibrejax.config.load_with_sources`), written into the results.
    """
    job_cls = job_class(cfg, job)
    folder = RunFolder.for_job(out_dir, job_cls)
    with folder.claim(resume=resume, overwrite=overwrite, inputs=job_cls.inputs(cfg)), \
            deferred_interrupts() as flag:
        ctx = JobContext(folder=folder, meter=meter or NullMeter(), resume=resume,
                         interrupt=flag, quiet=quiet, knob_sources=knob_sources)
        return job_cls(cfg, ctx).run()
