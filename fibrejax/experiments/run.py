"""Running a job from a config: pick it, guard its folder, defer Ctrl-C/SIGTERM, run it."""
from __future__ import annotations

from ..config import Config
from ..progress import NullMeter
from ..runner import deferred_interrupts
from .base import JobContext, RunFolder


def job_for(cfg: Config):
    """The job class a config runs: ``scene.job``, or for "auto" the first registered job
    that applies (deposition for a dry config, else fluidization)."""
    from . import JOBS
    if cfg.scene.job != "auto":
        return JOBS.get(cfg.scene.job)
    for name in JOBS:
        if JOBS.get(name).applies(cfg):
            return JOBS.get(name)
    raise LookupError("no registered job applies to this config")


def run_job(cfg: Config, out_dir: str, *, meter=None, resume: bool = False,
            overwrite: bool = False, quiet: bool = False) -> dict:
    """Run the job of ``cfg`` into ``out_dir``; returns its summary dict.

    The folder is refused if it holds a run and neither ``resume`` nor ``overwrite`` is
    given (fibrejax.experiments.base.RunFolder). Ctrl-C and SIGTERM stop the run at the
    next chunk boundary with a checkpoint written (fibrejax.runner.Interrupted, a
    KeyboardInterrupt, is raised then). ``meter`` is a progress meter (fibrejax.progress;
    default: none).
    """
    folder = RunFolder(out_dir)
    job_cls = job_for(cfg)
    folder.prepare(resume=resume, overwrite=overwrite)
    with deferred_interrupts() as flag:
        ctx = JobContext(folder=folder, meter=meter or NullMeter(), resume=resume,
                         interrupt=flag, quiet=quiet)
        return job_cls(cfg, ctx).run()
