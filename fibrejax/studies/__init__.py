"""Studies: lists of runs above the jobs (a paper's sixteen cases, a convergence ladder).

A study file (:mod:`fibrejax.studies.spec`) lists runs as (config, preset, seeds, keys);
``fibrejax study FILE`` (:mod:`fibrejax.studies.runner`) runs what is missing, resumes
what is partial and skips what is done, one ``fibrejax run`` at a time, and keeps of
each a small JSON summary (:mod:`fibrejax.studies.summary`) from which the figures and
the report are made (:data:`REPORTS`, e.g. :mod:`fibrejax.studies.paper`). Nothing here
is imported by the engine or the jobs: a study only drives the command line.
"""
from __future__ import annotations

from .spec import Study, Unit, load_study

REPORTS: dict[str, str] = {"paper": "fibrejax.studies.paper"}
"""Report name (``[study] report``) -> module with ``write_report(study, summaries, out)``."""

__all__ = ["Study", "Unit", "load_study", "REPORTS"]
