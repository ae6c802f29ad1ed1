"""fibrejax: differentiable DEM-CFD for gas-fluidized beds of flexible fibres.

The few things a user needs are here (the rest lives in its package, docs/architecture.md)::

    import fibrejax as fj

    cfg = fj.config.load("configs/deposit.toml", ["fibres.n_fibres=40"])
    scene = fj.build_scene(cfg)
    program = fj.DEMProgram.create(scene.system, scene.params, scene.dt)
    res = fj.advance(program, scene.state, 500, chunk=250,
                     save=fj.SaveAt.of(50, height=fj.observers.bed_height))
    fj.run_job(cfg, "runs/dry")          # a whole job into a folder, as `fibrejax run` does
    fj.read_results("runs/dry/results.h5")["deposition"]["bed_height"]

- configs: :mod:`fibrejax.config` (``load``, ``loads``, ``replace``; docs/configs.md),
  :class:`ConfigError` (bad input, one line) and :class:`SimulationError` (a run that
  stopped);
- a scene and its programs: :func:`build_scene`, :class:`DEMProgram`,
  :class:`CoupledProgram`, :func:`advance`, :class:`SaveAt`, :mod:`observers`
  (fibrejax.runner);
- jobs and their files: :func:`run_job`, :data:`JOBS`, :class:`Job`
  (fibrejax.jobs), :func:`read_results` (fibrejax.io.results; docs/output.md);
- the precision: :func:`set_precision`, :func:`get_precision`; ``__version__``.

Everything is imported when it is first used, so that ``import fibrejax`` (and the
command line's start, and ``import fibrejax.config``) imports neither JAX nor the engine;
with ``FIBREJAX_PRECISION`` set, ``import fibrejax`` applies it at once (fibrejax.precision,
which imports JAX).
"""
import os as _os
from importlib import import_module as _import_module
from importlib import metadata as _metadata

if _os.environ.get("FIBREJAX_PRECISION"):
    from . import precision as _precision  # noqa: F401  (applies the variable)

try:
    __version__ = _metadata.version("fibrejax")   # pyproject.toml's version, as installed
except _metadata.PackageNotFoundError:            # a source tree on sys.path, not installed
    __version__ = "0+unknown"

_LAZY = {
    # name: (module, attribute; None: the module itself)
    "config": (".config", None),
    "ConfigError": (".errors", "ConfigError"),
    "SimulationError": (".errors", "SimulationError"),
    "build_scene": (".scene.build", "build_scene"),
    "DEMProgram": (".runner", "DEMProgram"),
    "CoupledProgram": (".runner", "CoupledProgram"),
    "SaveAt": (".runner", "SaveAt"),
    "advance": (".runner", "advance"),
    "observers": (".runner.observers", None),
    "run_job": (".jobs", "run_job"),
    "JOBS": (".jobs", "JOBS"),
    "Job": (".jobs", "Job"),
    "read_results": (".io.results", "read_results"),
    "set_precision": (".precision", "set_precision"),
    "get_precision": (".precision", "get_precision"),
}

__all__ = ["__version__", *_LAZY]


def __getattr__(name: str):
    if name not in _LAZY:
        raise AttributeError(f"module 'fibrejax' has no attribute {name!r}")
    module, attr = _LAZY[name]
    value = _import_module(module, __name__)
    if attr is not None:
        value = getattr(value, attr)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
