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


def job_class(cfg: Config, job: str | None = None):
    """The job class named ``job`` (a registered name), else the one ``cfg`` runs."""
    from . import JOBS
    return job_for(cfg) if job is None else JOBS.get(job)


def run_job(cfg: Config, out_dir: str, *, meter=None, resume: bool = False,
            overwrite: bool = False, quiet: bool = False, job: str | None = None,
            knob_sources: dict | None = None) -> dict:
    """Run the job of ``cfg`` (or the registered job named ``job``) into ``out_dir``;
    returns its summary dict.

    The folder is refused if it holds a run of that job and neither ``resume`` nor
    ``overwrite`` is given (fibrejax.experiments.base.RunFolder). Ctrl-C and SIGTERM stop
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
