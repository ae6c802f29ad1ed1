"""What every job shares: its output folder, its checkpoints, its interface.

A job is a :class:`Job` subclass registered in :data:`fibrejax.jobs.JOBS`;
``fibrejax run`` builds it from a config and calls :meth:`Job.run`. The rules
every job keeps:

- **Nothing is destroyed.** :class:`RunFolder` refuses a folder that holds a run
  (a results.h5 or checkpoint.h5) unless the user says ``--resume`` (continue
  it) or ``--overwrite`` (replace it), and a folder another run is writing; the
  old run's files stay until the new run has written its own (:meth:`RunFolder.claim`).
- **Nothing is lost.** :class:`Checkpointer` writes the job's state atomically
  every ``output.checkpoint_interval`` wall-clock seconds, at phase ends and on
  Ctrl-C / SIGTERM (the runner stops at a chunk boundary); ``--resume`` refuses a
  checkpoint written with another config and names the keys that differ.
"""
from __future__ import annotations

import contextlib
import dataclasses
import os
import time
import tomllib
from typing import Any, Callable, ClassVar

import numpy as np

from ..config import Config, loads, to_dict, to_toml
from ..errors import ConfigError
from ..io import checkpoint as ckpt
from ..io.runlock import OverwriteBackup, lock_folder, remove_orphans
from ..progress import NullMeter

RESULTS = "results.h5"
CHECKPOINT = "checkpoint.h5"
# the state at the end of the last finished phase or velocity hold, without the recorded
# time series and snapshots: small, for carrying a run to another machine (fibrejax.studies.packs)
HOLD_CHECKPOINT = "checkpoint-hold.h5"
RUN_FILES = (RESULTS, CHECKPOINT)
"""The files that say a folder holds a simulation run (deposition, fluidization, ensemble)."""
# Files a simulation job writes into its folder (removed by --overwrite, nothing else is
# touched); a job with other files names them in Job.run_files / Job.outputs.
OUTPUTS = (RESULTS, "results.xdmf", CHECKPOINT, HOLD_CHECKPOINT, "pressure_drop.png", "bed_expansion.png",
           "orientation.png", "mixing.png", "deposition.png", "deformation.png", "umf.png")


class RunFolder:
    """The output folder of a run and the rule that nothing in it is destroyed.

    Args:
      path: the folder (made if missing).
      run_files: the files whose presence means the folder holds a run of this kind of job.
      outputs: the files this kind of job writes (``--overwrite`` removes them, nothing else).
      resumable: whether the job can continue a run (``--resume``).
    """

    def __init__(self, path: str, run_files=RUN_FILES, outputs=OUTPUTS, resumable: bool = True):
        self.path = str(path)
        self.run_files, self.outputs, self.resumable = tuple(run_files), tuple(outputs), resumable

    @classmethod
    def for_job(cls, path: str, job_cls) -> "RunFolder":
        """The folder with the run files, outputs and resumability of ``job_cls``."""
        return cls(path, job_cls.run_files, job_cls.outputs, job_cls.resumable)

    def file(self, name: str) -> str:
        return os.path.join(self.path, name)

    @property
    def results(self) -> str:
        return self.file(RESULTS)

    @property
    def checkpoint(self) -> str:
        return self.file(CHECKPOINT)

    @property
    def hold_checkpoint(self) -> str:
        return self.file(HOLD_CHECKPOINT)

    def existing_run(self) -> list[str]:
        """Names of the run files already in the folder (results, checkpoint, ...)."""
        return [n for n in self.run_files if os.path.exists(self.file(n))]

    def check(self, resume: bool, overwrite: bool, inputs=()) -> None:
        """Refuse what would destroy a run or resume nothing (ConfigError, one line).

        ``inputs``: (config key, path) of files the job reads; ``overwrite`` must not remove
        one of them (it would be gone before it is read).
        """
        if overwrite:
            outs = {os.path.realpath(self.file(n)) for n in self.outputs}
            for key, path in inputs:
                if os.path.realpath(path) in outs:
                    raise ConfigError(key, f"{path} is one of the files --overwrite removes "
                                           f"from {self.path}: copy it elsewhere or choose "
                                           "another --out")
        if resume and overwrite:
            raise ConfigError("--resume", "give --resume (continue the run) or --overwrite "
                                          "(replace it), not both")
        if resume:
            if not self.resumable:
                raise ConfigError("--resume", "this job cannot be resumed; start it again")
            if not os.path.exists(self.checkpoint):
                raise ConfigError("--resume", f"no checkpoint in {self.path} to continue from "
                                              f"({CHECKPOINT} is missing)")
            return
        held = self.existing_run()
        if held and not overwrite:
            cont = "continue it with --resume, " if self.resumable else ""
            raise ConfigError("--out", f"{self.path} holds a run ({', '.join(held)}): {cont}"
                                       "replace it with --overwrite, or choose another folder")

    @contextlib.contextmanager
    def claim(self, resume: bool, overwrite: bool, inputs=()):
        """The folder for the length of one run (a context manager; fibrejax.io.runlock).

        :meth:`check` first (nothing is made for a refused run); then the folder is made
        if missing and locked until the run ends: a second run into it meanwhile is refused
        (FolderInUse, naming the pid), the lock of a run that died is taken over. Under the
        lock the ``.tmp-*`` files of atomic writes a killed run left are removed, and with
        ``overwrite`` the old run's files are moved aside, not deleted: they are put back if
        the new run stops before it writes a run file of its own (a refusal found while it
        starts, Ctrl-C, or, by the next run into the folder, ``kill -9``) and deleted once
        it has. A folder this made is removed again if the run leaves nothing in it.
        """
        self.check(resume, overwrite, inputs)
        parent = os.path.dirname(os.path.abspath(self.path))
        os.makedirs(parent, exist_ok=True)
        try:
            os.mkdir(self.path)
            made = True
        except FileExistsError:
            made = False
        try:
            lock = lock_folder(self.path)
        except BaseException:
            if made:
                _remove_if_empty(self.path)
            raise
        try:
            backup = OverwriteBackup(self.path, self.run_files)
            backup.recover()
            remove_orphans(self.path)
            self.check(resume, overwrite, inputs)      # again, now that no one else writes
            if overwrite:
                backup.move_aside(self.outputs)
            try:
                yield self
            except BaseException:
                backup.finish()              # the old run back unless the new one wrote
                raise
            backup.finish(restore=False)
        finally:
            lock.release()
            if made:
                _remove_if_empty(self.path)


def _remove_if_empty(path: str) -> None:
    try:
        os.rmdir(path)
    except OSError:
        pass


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

    def save(self, tree, meta: dict, path: str | None = None) -> None:
        """Write the checkpoint (to ``path`` instead when given: a second checkpoint of the
        same job, e.g. a run's state at its last hold's end)."""
        ckpt.save_checkpoint(path or self.path, tree,
                             dict(meta, config=to_toml(self.cfg), job=self.job))
        if path is None:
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
      knob_sources: ``{knob: (value, source)}`` of the fidelity knobs
        (:func:`fibrejax.config.presets.knob_sources`), or None (a config built in Python:
        every source is then "config").
    """

    folder: RunFolder
    meter: Any = dataclasses.field(default_factory=NullMeter)
    resume: bool = False
    interrupt: Any = None
    quiet: bool = False
    knob_sources: dict | None = None

    def say(self, text: str) -> None:
        if not self.quiet:
            self.meter.message(text)

    def provenance_attrs(self, cfg: Config) -> dict:
        """Root attributes of a results file that say how it was made: ``fidelity_sources``,
        JSON ``{knob: {"value": v, "source": s}}`` (docs/output.md)."""
        import json

        from ..config.presets import KNOBS
        sources = self.knob_sources
        if sources is None:
            sources = {k: (getattr(getattr(cfg, k.split(".")[0]), k.split(".")[1]), "config")
                       for k in ("fidelity.preset",) + KNOBS}
        return dict(fidelity_sources=json.dumps(
            {k: {"value": v, "source": src} for k, (v, src) in sources.items()}))


@dataclasses.dataclass
class Briefing:
    """What :meth:`Job.check` tells the user before a run starts: ``lines`` (printed as
    they are) and ``warnings`` (printed as ``fibrejax: warning: ...`` on stderr)."""

    lines: list = dataclasses.field(default_factory=list)
    warnings: list = dataclasses.field(default_factory=list)


class Job:
    """A run a user asks for: built from a config, it writes its results into a folder.

    Subclasses set ``name`` and implement :meth:`run`; register them in
    :data:`fibrejax.jobs.JOBS` (what ``scene.job = "auto"`` runs is one rule,
    :func:`fibrejax.jobs.auto_job`). ``run_files``, ``outputs`` and ``resumable``
    tell :class:`RunFolder` what a run of this job is in a folder.

    A job owns its edges too, so that the command line names no job: :meth:`check`
    (every static check before anything is written), :meth:`summarize` (what
    ``fibrejax analyze`` prints of its results file) and :meth:`plot` (what ``fibrejax
    plot`` draws); the results file records the job that wrote it (root attribute
    ``job``) and those two commands dispatch on it (:func:`fibrejax.jobs.results_job`).
    ``command`` is a sub-command of its own that runs the job whatever ``scene.job``
    says (``fibrejax calibrate``, ``fibrejax sweep``); ``kept_on_interrupt`` is what the
    command line says is kept when Ctrl-C or SIGTERM stops it.
    """

    name: ClassVar[str] = ""
    run_files: ClassVar[tuple] = RUN_FILES
    outputs: ClassVar[tuple] = OUTPUTS
    resumable: ClassVar[bool] = True
    command: ClassVar[str] = ""
    kept_on_interrupt: ClassVar[str] = "the checkpoint is kept (continue with --resume)"

    def __init__(self, cfg: Config, ctx: JobContext):
        self.cfg, self.ctx = cfg, ctx
        self.checkpointer = Checkpointer(ctx.folder.checkpoint, cfg, self.name,
                                         cfg.output.checkpoint_interval)

    @staticmethod
    def inputs(cfg: Config) -> list[tuple[str, str]]:
        """(config key, path) of the files the job reads (guarded against --overwrite)."""
        return []

    @classmethod
    def check(cls, cfg: Config) -> Briefing:
        """Every static check of a run of ``cfg`` before anything is written (ConfigError,
        one line); what to tell the user before it starts. Default: the scene
        (:func:`fibrejax.scene.build.check_scene`) and its warnings."""
        from ..scene.build import check_scene
        return Briefing(warnings=list(check_scene(cfg) or []))

    @staticmethod
    def summarize(res: dict) -> str:
        """The text ``fibrejax analyze`` prints of a results file of this job (``res``:
        :func:`fibrejax.io.results.read_results` without snapshots). Default: a run's file
        (:func:`fibrejax.plots.format_summary_table`)."""
        from ..plots import format_summary_table
        return format_summary_table(res)

    @staticmethod
    def plot(res: dict, out_dir: str) -> list[str]:
        """Draw the plots of a results file of this job into ``out_dir``; their paths.
        Default: a run's file (:func:`fibrejax.plots.plot_run`)."""
        from ..plots import plot_run
        return plot_run(res, out_dir)

    def run(self) -> dict:
        raise NotImplementedError

    # -- what an ensemble (fibrejax/jobs/ensemble.py) does per member ------------------
    def write_results(self, recorders: list) -> None:
        """Write the run's results.h5 from its recorders (one; an ensemble: one per member),
        with the root attribute ``job`` (this job's name)."""
        recorders[0].set_attrs(dict(job=self.name))
        recorders[0].write(self.ctx.folder.results)

    def summary(self, members: list[dict]) -> dict:
        """The dict run() returns from the per-member summaries (one: that member's)."""
        return members[0]


def member_failures(members) -> dict:
    """{member index (str): message} of the failed members (a checkpoint's meta)."""
    return {str(m): msg for m, msg in members.failed.items()}


def restore_failures(members, failed: dict) -> None:
    """Mark the members a checkpoint's meta names failed (see :func:`member_failures`)."""
    for m, msg in failed.items():
        members.failed[int(m)] = msg
        members.live[int(m)] = False


def as_arrays(rows: list[dict]) -> dict:
    """Summary rows (dicts of scalars) as columns of float arrays."""
    keys = [k for k in rows[0] if np.ndim(rows[0][k]) == 0]
    return {k: np.array([r[k] for r in rows], dtype=float) for k in keys}
