"""Command line: ``fibrejax run CONFIG [--out DIR] [--set key=value ...] [--resume | --overwrite]``,
``fibrejax calibrate CONFIG [--out DIR] [--set key=value ...] [--overwrite]``.

``fibrejax sweep CONFIG --vary KEY=v1,v2,... [--out DIR] [--set ...] [--resume | --overwrite]``
runs the members (the config with KEY at each value) as one batched program (the ensemble
job, docs/ensembles.md). ``fibrejax analyze`` and ``fibrejax plot`` read the results file of
any registered job: the file names its job and the job's ``summarize`` and ``plot`` do the
rest (fibrejax.jobs.base.Job); this module names no job.

Bad input (unknown key, wrong type, out-of-range value, a bed that does not fit,
a time step above the limit, a scene larger than the memory, a folder that holds a
run) prints one line, ``fibrejax: config error: <key>: <message>``, naming the key and
the allowed range, and exits with status 2, before any output directory is made.
A stopped simulation (NaN, runaway energy) exits with 3; Ctrl-C with 130 and SIGTERM
with 143, each after a checkpoint was written. A sweep that completed with some members
failed and masked (docs/ensembles.md, "Failing members") exits with 4, ``PARTIAL``, after
one line naming them; its results.h5 is complete for the others.
"""
from __future__ import annotations

import argparse
import os
import shutil
import signal
import sys

from .errors import ConfigError, SimulationError

PARTIAL = 4
"""Exit status of a sweep that completed with members failed and masked."""


def cmd_run(args) -> int:
    from . import config as config_mod
    cfg, sources = config_mod.load_with_sources(args.config, args.set or [])
    return _run(cfg, args, sources=sources)


def say_knobs(sources: dict, out=None) -> None:
    """Print each fidelity knob's effective value and where it came from, and a warning for
    each knob the config file pins against its preset (fibrejax.config.presets)."""
    from .config.presets import preset_conflicts
    out = out or sys.stdout
    width = max(len(k) for k in sources)
    print("fidelity knobs (value: from)", file=out)
    for key, (value, source) in sources.items():
        print(f"  {key:<{width}}  {value!r}: {source}", file=out)
    for line in preset_conflicts(sources):
        print(f"fibrejax: warning: {line}", file=sys.stderr)


def parse_vary(text: str) -> tuple[str, list[float]]:
    """``KEY=v1,v2,...`` -> (KEY, [v1, v2, ...]); the key's form is checked here, whether
    it is a traced parameter where the scene is built (fibrejax.scene.sweepable)."""
    import tomllib

    from .config.schema import ensemble_key_problem
    if "=" not in text:
        raise ConfigError("--vary", f"expected KEY=v1,v2,..., got {text!r}")
    key, _, rest = (t.strip() for t in text.partition("="))
    if not key or "." not in key:
        raise ConfigError("--vary", f"expected section.key=v1,v2,..., got {text!r}")
    problem = ensemble_key_problem(key)
    if problem:
        raise ConfigError(key, problem)
    values = []
    for item in (v.strip() for v in rest.split(",")):
        try:
            v = tomllib.loads(f"v = {item}")["v"]
        except tomllib.TOMLDecodeError:
            v = None
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ConfigError("--vary", f"the values of {key} must be numbers separated by "
                                        f"commas, got {item!r}")
        values.append(v)
    return key, values


def cmd_sweep(args) -> int:
    from . import config as config_mod
    from .jobs import job_for_command
    cfg, sources = config_mod.load_with_sources(args.config, args.set or [])
    if args.vary:
        if len(args.vary) > 1:
            raise ConfigError("--vary", "one key per sweep (give --vary once)")
        key, values = parse_vary(args.vary[0])
        cfg = config_mod.replace_keys(cfg, {"ensemble.vary": key, "ensemble.values": values})
    elif not cfg.ensemble.vary:
        raise ConfigError("--vary", "give --vary KEY=v1,v2,... (or an [ensemble] section with "
                                    "vary and values in the config)")
    cfg = config_mod.replace(cfg, "scene.job", job_for_command("sweep").name)
    return _run(cfg, args, members=len(cfg.ensemble.values), sources=sources)


def _run(cfg, args, members: int = 1, sources: dict | None = None) -> int:
    # cfg's form and ranges were checked by the config (no JAX, no engine imported yet); the
    # memory estimate next imports no job, gas solver, coupling or h5py (fibrejax.scene.budget
    # needs the DEM's parameter pytree, fibrejax.dem.params: JAX), so both refuse at once.
    # job_for then imports the jobs, loads the plugins (fibrejax.plugins) and checks
    # scene.job; Job.check the other names (tests/test_layers.py holds the CLI to this order)
    from . import config as config_mod
    out = config_mod.output_dir(cfg, args.out)
    from .scene.budget import check_memory
    check_memory(cfg, members)
    from .jobs import job_for
    return _start(cfg, args, out, job_for(cfg), sources)


def _start(cfg, args, out: str, job_cls, sources: dict | None = None) -> int:
    """The job's own static checks (``Job.check``: every one before anything is written),
    what it says before it starts, then the run."""
    args.job_cls = job_cls          # what an interrupt message says is kept
    from .precision import use_config_precision
    use_config_precision(cfg.fidelity.precision)
    briefing = job_cls.check(cfg)
    for line in briefing.lines:
        print(line)
    for note in briefing.warnings:
        print(f"fibrejax: warning: {note}", file=sys.stderr)
    if sources is not None:
        say_knobs(sources)
    return _run_in(cfg, out, job_cls.name, resume=getattr(args, "resume", False),
                   overwrite=args.overwrite, knob_sources=sources)


def _run_in(cfg, out: str, job: str, resume: bool, overwrite: bool,
            knob_sources: dict | None = None) -> int:
    """Run ``job`` into ``out`` behind the folder guard; a folder this made is removed again
    if the run fails before writing anything in it."""
    from .jobs import JOBS, RunFolder, run_job
    from .io.runlock import FolderInUse
    job_cls = JOBS.get(job)
    RunFolder.for_job(out, job_cls).check(resume=resume, overwrite=overwrite,
                                          inputs=job_cls.inputs(cfg))
    from .progress import console_meter
    created = not os.path.exists(out)
    try:
        summary = run_job(cfg, out, meter=console_meter(), resume=resume, overwrite=overwrite,
                          job=job, knob_sources=knob_sources)
    except FolderInUse:
        raise                 # the folder of a run that is going: not this run's to remove
    except ConfigError:
        if created:
            shutil.rmtree(out, ignore_errors=True)   # nothing half-made is left behind
        raise
    except BaseException:
        if created and os.path.isdir(out) and not os.listdir(out):
            shutil.rmtree(out, ignore_errors=True)
        raise
    failed = summary.get("failed") if isinstance(summary, dict) else None
    if isinstance(failed, dict) and failed:
        names = ", ".join(str(m) for m in sorted(int(k) for k in failed))
        print(f"fibrejax: partial sweep: member{'s' if len(failed) > 1 else ''} {names} of "
              f"{len(summary.get('values', ())) or '?'} failed and "
              f"{'were' if len(failed) > 1 else 'was'} masked; the others are complete in "
              f"{os.path.join(out, 'results.h5')} (exit status {PARTIAL})", file=sys.stderr)
        return PARTIAL
    return 0


def cmd_calibrate(args) -> int:
    from . import config as config_mod
    cfg = config_mod.load(args.config, args.set or [])
    out = config_mod.output_dir(cfg, args.out)
    from .jobs import job_for_command
    return _start(cfg, args, out, job_for_command("calibrate"))


def cmd_study(args) -> int:
    from .studies import load_study
    from .studies.runner import run_study
    study = load_study(args.study)
    if args.report:
        from .studies.report import write_report
        for path in write_report(study, args.summaries or study.summaries, args.report_dir):
            print(path)
        return 0
    only = ",".join(args.only) if args.only else None
    if args.resummarize:
        from .studies.runner import resummarize
        return resummarize(study, only=only, runs=args.runs, summaries=args.summaries)
    if args.pack:
        from .studies.runner import pack_stopped
        return pack_stopped(study, only=only, runs=args.runs, summaries=args.summaries)
    return run_study(study, only=only, runs=args.runs,
                     summaries=args.summaries, status_only=args.status, jobs=args.jobs,
                     batch_seeds=args.batch_seeds)


def _one_line(error: BaseException) -> str:
    return " ".join(str(error).splitlines())


def _results_path(path: str) -> str:
    """The results file of ``path``: the file itself, or the one a folder holds
    (fibrejax.jobs.results_file: results.h5, else a registered job's own file)."""
    if os.path.isdir(path):
        from .jobs import results_file
        path = results_file(path)
    if not os.path.exists(path):
        raise ConfigError("results", f"no such file: {path}")
    return path


def _results_and_job(path: str):
    """(results dict, the job class that wrote it): the registry reads every job's file."""
    from .jobs import results_job
    from .plots import load_results
    res = load_results(path)
    return res, results_job(res, path)


def cmd_analyze(args) -> int:
    res, job_cls = _results_and_job(_results_path(args.results))
    print(job_cls.summarize(res))
    return 0


def cmd_plot(args) -> int:
    path = _results_path(args.results)
    res, job_cls = _results_and_job(path)
    out = args.out or os.path.dirname(os.path.abspath(path))
    os.makedirs(out, exist_ok=True)
    for png in job_cls.plot(res, out):
        print(png)
    return 0


def _job_parser(sub, name: str, help: str, overwrite_help: str):
    """The sub-command ``name`` that runs a job of a config: CONFIG, --out, --set, --overwrite."""
    p = sub.add_parser(name, help=help)
    p.add_argument("config")
    p.add_argument("--out", default=None, help="output directory (default runs/<scene.name>)")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                   help="override a config key (repeatable)")
    p.add_argument("--overwrite", action="store_true", help=overwrite_help)
    return p


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="fibrejax", description=__doc__.splitlines()[0])
    from . import __version__
    p.add_argument("--version", action="version", version=f"fibrejax {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    r = _job_parser(sub, "run", "build, deposit (and later fluidize) a scene from a TOML config",
                    "replace the run in DIR (its results, checkpoint and plots)")
    r.add_argument("--resume", action="store_true",
                   help="continue a stopped run from DIR/checkpoint.h5")
    _job_parser(sub, "calibrate", "fit drag-law constants and porosity knobs to a frozen bed's "
                "pressure drops ([calibration])",
                "replace the calibration in DIR (calibration.h5, .png, fitted.toml)")
    w = _job_parser(sub, "sweep", "run the members of a sweep (KEY at each value) as one "
                    "batched program (the ensemble job)",
                    "replace the run in DIR (its results, checkpoint and plots)")
    w.add_argument("--vary", action="append", metavar="SECTION.KEY=V1,V2,...",
                   help="the traced key varied over the members and its values (default: the "
                        "config's [ensemble] section)")
    w.add_argument("--resume", action="store_true",
                   help="continue a stopped sweep from DIR/checkpoint.h5")
    st = sub.add_parser("study", help="run a study (a list of runs, e.g. "
                        "configs/paper/study.toml): what is missing, resume what is partial, "
                        "skip what is done; small JSON summaries per run (docs/reproduction.md)")
    st.add_argument("study")
    st.add_argument("--only", action="append", default=None, metavar="X[,Y]",
                    help="run only these units: an index, a unit id or a case (--status lists "
                         "them); repeat it or separate them by commas")
    st.add_argument("--status", action="store_true", help="print the status and cost table only")
    st.add_argument("--jobs", type=int, default=1,
                    help="runs at a time, each its own process (default 1)")
    st.add_argument("--batch-seeds", choices=("auto", "yes", "no"), default=None,
                    help="run the missing seeds of an entry as one batched sweep (default: "
                         "the study's batch_seeds, itself 'auto': yes on a GPU or TPU)")
    st.add_argument("--runs", default=None, help="folder of the runs (default: the study's)")
    st.add_argument("--summaries", default=None,
                    help="folder of the summaries (default: the study's)")
    st.add_argument("--resummarize", action="store_true",
                    help="write the summaries of the finished and partial runs again from "
                         "their results.h5 with this version (runs still going are left)")
    st.add_argument("--pack", action="store_true",
                    help="compress the checkpoint of every stopped partial run into "
                         "SUMMARIES/resume/ (committed with the summaries, it resumes the run "
                         "on another machine); a stopped run is packed by the study itself")
    st.add_argument("--report", action="store_true",
                    help="make the figures and the report from the summaries alone")
    st.add_argument("--report-dir", default="docs", help="where --report writes (default docs)")
    a = sub.add_parser("analyze", help="print the summary table of a results.h5 (or a "
                       "calibration.h5)")
    a.add_argument("results")
    pl = sub.add_parser("plot", help="redraw the PNG plots of a results.h5 (or a "
                        "calibration.h5)")
    pl.add_argument("results")
    pl.add_argument("--out", default=None, help="folder for the PNGs (default: beside the file)")
    args = p.parse_args(argv)
    try:
        if args.command == "run":
            return cmd_run(args)
        if args.command == "calibrate":
            return cmd_calibrate(args)
        if args.command == "sweep":
            return cmd_sweep(args)
        if args.command == "study":
            return cmd_study(args)
        if args.command == "analyze":
            return cmd_analyze(args)
        if args.command == "plot":
            return cmd_plot(args)
    except ConfigError as e:
        print(f"fibrejax: config error: {_one_line(e)}", file=sys.stderr)
        return 2
    except SimulationError as e:
        print(f"fibrejax: simulation stopped: {e}", file=sys.stderr)
        return 3
    except KeyboardInterrupt as e:
        signum = getattr(e, "signum", signal.SIGINT)
        from .jobs.base import Job
        kept = getattr(args, "job_cls", Job).kept_on_interrupt
        print(f"fibrejax: interrupted by {signal.Signals(signum).name}; {kept}",
              file=sys.stderr)
        return 128 + int(signum)
    except MemoryError as e:
        print(f"fibrejax: error: out of memory ({_one_line(e) or 'MemoryError'}); make the scene "
              "smaller (domain.size, grid.cells, fibres.n_fibres)", file=sys.stderr)
        return 2
    except (OSError, ValueError) as e:
        print(f"fibrejax: error: {_one_line(e)}", file=sys.stderr)
        return 2
    return 1


if __name__ == "__main__":
    sys.exit(main())
