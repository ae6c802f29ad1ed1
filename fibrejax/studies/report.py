"""From a study's summaries to figures and a report: the part that needs no run.

``fibrejax study FILE --report`` reads every unit's summary (fibrejax.studies.summary),
groups the seeds of one (case, preset, label), and hands the groups to the study's report
module (``[study] report``, :data:`fibrejax.studies.REPORTS`), which draws its figures and
writes its page. Everything here reads the JSON files only, so the figures can be remade
on any machine from what is committed.
"""
from __future__ import annotations

import dataclasses
import importlib
import math
import os

import numpy as np

from ..errors import ConfigError
from .spec import Study
from .summary import read_summary


def _num(v) -> float:
    return math.nan if v is None else float(v)


@dataclasses.dataclass
class Group:
    """The seeds of one (case, preset, label): their summaries, complete or partial."""

    case: str
    preset: str
    label: str
    summaries: list
    shared_with: str = ""      # the group whose run these summaries are (same model)

    @property
    def name(self) -> str:
        return f"{self.case} {self.preset}{' ' + self.label if self.label else ''}"

    @property
    def complete(self) -> list:
        return [s for s in self.summaries if s.get("status") == "complete"]

    def seeds_text(self) -> str:
        n, c = len(self.summaries), len(self.complete)
        return f"{c} seed{'s' if c != 1 else ''}" + (f" (+{n - c} partial)" if n > c else "")

    def scalar(self, name: str, complete_only: bool = True) -> tuple[float, float, int]:
        """(mean, standard deviation over seeds (NaN for one), number) of a scalar."""
        src = self.complete if complete_only else self.summaries
        vals = [_num(s["scalars"].get(name)) for s in src]
        vals = [v for v in vals if math.isfinite(v)]
        if not vals:
            return math.nan, math.nan, 0
        return (float(np.mean(vals)), float(np.std(vals, ddof=1)) if len(vals) > 1 else math.nan,
                len(vals))

    def curve(self, column: str, x: str = "U", complete_only: bool = False):
        """(x, mean, std) over seeds of a per-U column, aligned on U; ``x`` = "U" or
        "U/Umf" (each seed's U over its own U_mf)."""
        src = self.complete if complete_only else self.summaries
        table: dict[float, list] = {}
        xs: dict[float, list] = {}
        for s in src:
            U = [_num(u) for u in s["per_U"].get("U", [])]
            ys = [_num(v) for v in s["per_U"].get(column, [math.nan] * len(U))]
            umf = _num(s["scalars"].get("U_mf"))
            for u, y in zip(U, ys):
                table.setdefault(u, []).append(y)
                xs.setdefault(u, []).append(u / umf if x == "U/Umf" else u)
        keys = sorted(table)
        X = np.array([np.nanmean(xs[k]) if np.isfinite(xs[k]).any() else math.nan for k in keys])
        M = np.array([np.nanmean(table[k]) if np.isfinite(table[k]).any() else math.nan
                      for k in keys])
        S = np.array([np.nanstd(table[k], ddof=1) if np.isfinite(table[k]).sum() > 1 else math.nan
                      for k in keys])
        return X, M, S


def load_groups(study: Study, summaries: str) -> dict[tuple, Group]:
    """{(case, preset, label): Group} of every unit with a summary, in study order."""
    groups: dict[tuple, Group] = {}
    for u in study.units:
        s = read_summary(u.summary_path(summaries))
        if s is None:
            continue
        g = groups.setdefault((u.case, u.preset, u.label), Group(u.case, u.preset, u.label, []))
        g.summaries.append(s)
        if s.get("same_model_as"):
            g.shared_with = s["same_model_as"].rsplit("-s", 1)[0]
    return groups


def write_report(study: Study, summaries: str, out: str) -> list[str]:
    """Draw the study's figures and write its page under ``out`` (the report module's
    choice of names); returns the paths written."""
    from . import REPORTS
    if not study.report:
        raise ConfigError("study.report", f"{study.path} names no report ([study] report = "
                                          f"one of {', '.join(REPORTS)})")
    if study.report not in REPORTS:
        raise ConfigError("study.report", f"unknown report {study.report!r}; known: "
                                          f"{', '.join(REPORTS)}")
    module = importlib.import_module(REPORTS[study.report])
    os.makedirs(out, exist_ok=True)
    return module.write_report(study, load_groups(study, summaries), out)
