"""Command line: ``fibrejax run CONFIG [--out DIR] [--set key=value ...] [--resume | --overwrite]``.

Bad input (unknown key, wrong type, out-of-range value, a bed that does not fit,
a time step above the limit, a scene larger than the memory, a folder that holds a
run) prints one line, ``fibrejax: config error: <key>: <message>``, naming the key and
the allowed range, and exits with status 2, before any output directory is made.
A stopped simulation (NaN, runaway energy) exits with 3; Ctrl-C with 130 and SIGTERM
with 143, each after a checkpoint was written.
"""
from __future__ import annotations

import argparse
import os
import shutil
import signal
import sys

from .errors import ConfigError, SimulationError


def cmd_run(args) -> int:
    from . import config as config_mod
    cfg = config_mod.load(args.config, args.set or [])
    out = config_mod.output_dir(cfg, args.out)
    from .scene.budget import check_memory
    check_memory(cfg)  # before the engine is imported: a scene too big is refused at once
    from .precision import set_precision
    set_precision(cfg.fidelity.precision)
    from .scene.build import check_scene
    check_scene(cfg)  # every static check before anything is written
    from .experiments import RunFolder, run_job
    RunFolder(out).check(resume=args.resume, overwrite=args.overwrite)
    from .progress import TqdmMeter
    created = not os.path.exists(out)
    try:
        run_job(cfg, out, meter=TqdmMeter(), resume=args.resume, overwrite=args.overwrite)
    except ConfigError:
        if created:
            shutil.rmtree(out, ignore_errors=True)   # nothing half-made is left behind
        raise
    except BaseException:
        if created and os.path.isdir(out) and not os.listdir(out):
            shutil.rmtree(out, ignore_errors=True)
        raise
    return 0


def _one_line(error: BaseException) -> str:
    return " ".join(str(error).splitlines())


def _results_path(path: str) -> str:
    if os.path.isdir(path):
        path = os.path.join(path, "results.h5")
    if not os.path.exists(path):
        raise ConfigError("results", f"no such file: {path}")
    return path


def cmd_analyze(args) -> int:
    from .plots import summary_table
    print(summary_table(_results_path(args.results)))
    return 0


def cmd_plot(args) -> int:
    from .plots import plot_all
    path = _results_path(args.results)
    for png in plot_all(path, args.out or os.path.dirname(os.path.abspath(path))):
        print(png)
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="fibrejax", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="build, deposit (and later fluidize) a scene from a TOML config")
    r.add_argument("config")
    r.add_argument("--out", default=None, help="output directory (default runs/<scene.name>)")
    r.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                   help="override a config key (repeatable)")
    r.add_argument("--resume", action="store_true",
                   help="continue a stopped run from DIR/checkpoint.h5")
    r.add_argument("--overwrite", action="store_true",
                   help="replace the run in DIR (its results, checkpoint and plots)")
    a = sub.add_parser("analyze", help="print the summary table of a results.h5")
    a.add_argument("results")
    pl = sub.add_parser("plot", help="redraw the PNG plots of a results.h5")
    pl.add_argument("results")
    pl.add_argument("--out", default=None, help="folder for the PNGs (default: beside the file)")
    args = p.parse_args(argv)
    try:
        if args.command == "run":
            return cmd_run(args)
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
        print(f"fibrejax: interrupted by {signal.Signals(signum).name}; the checkpoint is kept "
              "(continue with --resume)", file=sys.stderr)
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
