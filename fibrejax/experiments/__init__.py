"""The jobs a user runs, above the engine: deposition, fluidization, fixed bed, ...

:data:`JOBS` is the registry of jobs (``scene.job``); :func:`run_job` runs the job a
config asks for in an output folder. A new job is a :class:`~fibrejax.experiments.base.Job`
subclass in a file of its own plus one registration here.
"""
from ..registry import Registry
from .base import Job, JobContext, RunFolder

JOBS: Registry = Registry("job")

from .deposition import DepositionJob  # noqa: E402
from .fluidization import FluidizationJob  # noqa: E402

JOBS.register(DepositionJob.name, DepositionJob)
JOBS.register(FluidizationJob.name, FluidizationJob)

from .run import job_for, run_job  # noqa: E402

__all__ = ["JOBS", "Job", "JobContext", "RunFolder", "job_for", "run_job"]
