"""What every job shares: its output folder, its checkpoints, its interface.

A job is a :class:`Job` subclass registered in :data:`fibrejax.experiments.JOBS`;
``fibrejax run`` builds it from a config and calls :meth:`Job.run`. The rules
every job keeps:

- **Nothing is destroyed.** :class:`RunFolder` refuses a folder that holds a run
  (a results.h5 or checkpoint.h5) unless the user says ``--resume`` (continue
  it) or ``--overwrite`` (replace it).
- **Nothing is lost.** :class:`Checkpointer` writes the job's state atomically
  every ``output.checkpoint_interval`` wall-clock seconds, at phase ends and on
  Ctrl-C / SIGTERM (the runner stops at a chunk boundary); ``--resume`` refuses a
  checkpoint written with another config and names the keys that differ.
"""
from __future__ import annotations

import dataclasses
import os
import time
import tomllib
from typing import Any, Callable, ClassVar

import numpy as np

from ..config import Config, loads, to_dict, to_toml
from ..errors import ConfigError
from ..io import checkpoint as ckpt
from ..progress import NullMeter

RESULTS = "results.h5"
CHECKPOINT = "checkpoint.h5"
# Files a job writes into its folder (removed by --overwrite, nothing else is touched).
OUTPUTS = (RESULTS, "results.xdmf", CHECKPOINT, "calibration.h5", "pressure_drop.png",
           "bed_expansion.png", "orientation.png", "mixing.png", "deposition.png",
           "calibration.png", "fitted.toml")


class RunFolder:
    """The output folder of a run and the rule that nothing in it is destroyed.

    Args:
      path: the folder (made if missing).
    """

    def __init__(self, path: str):
        self.path = str(path)

    def file(self, name: str) -> str:
        return os.path.join(self.path, name)

    @property
    def results(self) -> str:
        return self.file(RESULTS)

    @property
    def checkpoint(self) -> str:
        return self.file(CHECKPOINT)

    def existing_run(self) -> list[str]:
        """Names of the run files already in the folder (results, checkpoint)."""
        return [n for n in (RESULTS, CHECKPOINT) if os.path.exists(self.file(n))]

    def check(self, resume: bool, overwrite: bool) -> None:
        """Refuse what would destroy a run or resume nothing (ConfigError, one line)."""
        if resume and overwrite:
            raise ConfigError("--resume", "give --resume (continue the run) or --overwrite "
                                          "(replace it), not both")
        if resume:
            if not os.path.exists(self.checkpoint):
                raise ConfigError("--resume", f"no checkpoint in {self.path} to continue from "
                                              f"({CHECKPOINT} is missing)")
            return
        held = self.existing_run()
        if held and not overwrite:
            raise ConfigError("--out", f"{self.path} holds a run ({', '.join(held)}): continue "
                                       "it with --resume, replace it with --overwrite, or "
                                       "choose another folder")

    def prepare(self, resume: bool, overwrite: bool) -> None:
        """:meth:`check`, then make the folder; with ``overwrite`` remove the old run's files."""
        self.check(resume, overwrite)
        if overwrite:
            for name in OUTPUTS:
                if os.path.exists(self.file(name)):
                    os.remove(self.file(name))
        os.makedirs(self.path, exist_ok=True)


def _flat(tree: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in tree.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def config_differences(stored_toml: str, cfg: Config) -> list[str]:
    """``key = stored in the checkpoint, now`` for every key whose value differs between a
    stored config (the TOML text a checkpoint keeps) and ``cfg``."""
    try:
        old = _flat(to_dict(loads(stored_toml)))
    except (ConfigError, tomllib.TOMLDecodeError) as e:
        return [f"the stored config is no longer valid ({e})"]
    new = _flat(to_dict(cfg))
    return [f"{k} = {old[k]!r} in the checkpoint, {new[k]!r} now"
            for k in sorted(new) if old.get(k) != new[k]]


class Checkpointer:
    """Atomic checkpoints of one job: the state pytree plus metadata (fibrejax.io.checkpoint).

    ``meta`` gets the config text and the job name added; :meth:`load` refuses a
    checkpoint of another job or config, naming what differs.
    """

    def __init__(self, path: str, cfg: Config, job: str, interval_s: float):
        self.path, self.cfg, self.job, self.interval = path, cfg, job, float(interval_s)
        self._last = time.perf_counter()

    def due(self) -> bool:
        """Whether output.checkpoint_interval wall-clock seconds have passed since the last."""
        return time.perf_counter() - self._last >= self.interval

    def save(self, tree, meta: dict) -> None:
        ckpt.save_checkpoint(self.path, tree, dict(meta, config=to_toml(self.cfg), job=self.job))
        self._last = time.perf_counter()

    def meta(self) -> dict:
        """The checkpoint's metadata, after the checks (job, config)."""
        meta = ckpt.read_checkpoint_meta(self.path)
        if meta.get("job") != self.job:
            raise ConfigError("--resume", f"{self.path} is a checkpoint of the "
                                          f"{meta.get('job')!r} job, not of {self.job!r}")
        diffs = config_differences(meta["config"], self.cfg)
        if diffs:
            raise ConfigError("--resume", "the checkpoint was written with a different config: "
                                          + "; ".join(diffs[:4])
                                          + (f" (and {len(diffs) - 4} more)" if len(diffs) > 4
                                             else "")
                                          + ". Resume with the same config and --set values")
        return meta

    def load(self, template: Callable[[dict], Any]) -> tuple[Any, dict]:
        """(state tree, meta): the template is built from the checked meta (table sizes)."""
        meta = self.meta()
        try:
            tree = ckpt.load_checkpoint(self.path, template(meta))
        except ckpt.CheckpointError as e:
            raise ConfigError("--resume", str(e)) from None
        return tree, meta


@dataclasses.dataclass
class JobContext:
    """What a job is given besides its config.

    Attributes:
      folder: the output folder.
      meter: progress meter (fibrejax.progress); NullMeter prints nothing.
      resume: continue from the folder's checkpoint.
      interrupt: the InterruptFlag of the run (set by Ctrl-C / SIGTERM), or None.
      quiet: no summary table on stdout.
    """

    folder: RunFolder
    meter: Any = dataclasses.field(default_factory=NullMeter)
    resume: bool = False
    interrupt: Any = None
    quiet: bool = False

    def say(self, text: str) -> None:
        if not self.quiet:
            self.meter.message(text)


class Job:
    """A run a user asks for: built from a config, it writes its results into a folder.

    Subclasses set ``name`` and implement :meth:`run`; register them in
    :data:`fibrejax.experiments.JOBS`. ``applies(cfg)`` says whether ``scene.job =
    "auto"`` picks this job for a config.
    """

    name: ClassVar[str] = ""

    def __init__(self, cfg: Config, ctx: JobContext):
        self.cfg, self.ctx = cfg, ctx
        self.checkpointer = Checkpointer(ctx.folder.checkpoint, cfg, self.name,
                                         cfg.output.checkpoint_interval)

    @staticmethod
    def applies(cfg: Config) -> bool:
        return False

    def run(self) -> dict:
        raise NotImplementedError


def table_capacities(**states) -> dict:
    """{name: [slots per sphere, cell capacity]} of DEM states (a checkpoint's meta)."""
    from ..dem import system as dem
    return {k: list(dem.table_capacity(s)) for k, s in states.items()}


def as_arrays(rows: list[dict]) -> dict:
    """Summary rows (dicts of scalars) as columns of float arrays."""
    keys = [k for k in rows[0] if np.ndim(rows[0][k]) == 0]
    return {k: np.array([r[k] for r in rows], dtype=float) for k in keys}
