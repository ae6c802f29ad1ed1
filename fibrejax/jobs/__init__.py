"""The jobs a user runs, above the engine: deposition, fluidization, ensembles, calibration, ...

:data:`JOBS` is the registry of jobs (``scene.job``); :func:`run_job` runs the job a
config asks for in an output folder. A new job is a :class:`~fibrejax.jobs.base.Job`
subclass in a file of its own plus one registration here, or in a user's package
registered by a plugin (fibrejax.plugins; docs/architecture.md, "Plugins").
``scene.job = "auto"`` is one fixed rule that names a built-in job (:func:`auto_job`),
whatever else is registered.
"""
from ..registry import Registry
from .base import Briefing, Job, JobContext, RunFolder

JOBS: Registry = Registry("job")

from .calibration import CalibrationJob  # noqa: E402
from .deposition import DepositionJob  # noqa: E402
from .ensemble import EnsembleJob  # noqa: E402
from .fluidization import FluidizationJob  # noqa: E402

JOBS.register(EnsembleJob.name, EnsembleJob)
JOBS.register(DepositionJob.name, DepositionJob)
JOBS.register(FluidizationJob.name, FluidizationJob)
JOBS.register(CalibrationJob.name, CalibrationJob)

from .run import (auto_job, job_class, job_for, job_for_command, plot_results,  # noqa: E402
                  results_file, results_job, run_job, summarize_results)

__all__ = ["JOBS", "Briefing", "Job", "JobContext", "RunFolder", "auto_job", "job_class",
           "job_for", "job_for_command", "plot_results", "results_file", "results_job", "run_job",
           "summarize_results"]
