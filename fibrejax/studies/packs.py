"""Resume packs: a partial run's checkpoint, compressed, kept beside the study's summaries.

A study's run folders (results.h5, checkpoint.h5) are large and stay on the machine that
ran them; its summaries are small and versioned. A run longer than one sitting (a session,
a cluster job's wall-time limit) would start again from nothing on another machine or a
fresh clone, because its checkpoint stayed behind. A *pack* carries it:

    <summaries>/resume/<run folder name>.ckpt.xz

is the run's hold checkpoint (``checkpoint-hold.h5``: its state at the end of its last
finished hold, or of its deposition, without the recorded time series and snapshots,
fibrejax.jobs.base.HOLD_CHECKPOINT) compressed with LZMA (xz), bit for bit; a run with none
yet (stopped in its deposition) is carried by its full ``checkpoint.h5``. A folder holding
only the unpacked checkpoint resumes with ``--resume`` at the next hold: the hold under way
at the stop is run again; the new results.h5 holds the series and snapshots from there on
(its attribute ``records_from_hold``), every hold's summary row, and the study's summary
keeps the earlier holds' gas profiles and series from the summary it had. The study

- writes a running unit's pack again after every hold it ends (the run's new hold
  checkpoint: fibrejax.studies.runner.RollingPack), so that summaries and packs committed
  while it runs lose at most the hold under way if the machine is lost outright;
- writes a unit's pack when its run stops with its checkpoint saved (Ctrl-C, SIGTERM), and
  for every stopped run with ``fibrejax study FILE --pack`` (e.g. after a run was killed
  outright on a machine that is still there: its last checkpoint, at most
  ``output.checkpoint_interval`` old);
- counts a unit with a pack and no checkpoint as *partial* and unpacks the pack into its
  folder before resuming it;
- deletes the pack once the unit is complete.

The checkpoint's own checksum is verified after unpacking, so a damaged pack is refused
with its name, never resumed from. A pack of a 10,000-sphere run is a few MB (the hold
checkpoint of case 5's packed bed, 6,912 spheres: 17 MB, 2.7 MB packed), where the full
checkpoint grows by some 10 MB a hold (the per-fibre time series, the snapshots).
"""
from __future__ import annotations

import lzma
import os
import shutil

from ..errors import ConfigError
from ..io.atomic import atomic_path

PACK_FOLDER = "resume"
SUFFIX = ".ckpt.xz"
CHECKPOINT = "checkpoint.h5"
HOLD_CHECKPOINT = "checkpoint-hold.h5"      # fibrejax.jobs.base.HOLD_CHECKPOINT


def pack_path(summaries: str, run_dir: str) -> str:
    """Where the pack of the run in ``run_dir`` lives: named by the run folder's name."""
    return os.path.join(summaries, PACK_FOLDER, os.path.basename(os.path.normpath(run_dir))
                        + SUFFIX)


def packed_runs(summaries: str) -> list[str]:
    """The run folder names that have a pack in ``summaries``."""
    try:
        names = os.listdir(os.path.join(summaries, PACK_FOLDER))
    except OSError:
        return []
    return sorted(n[:-len(SUFFIX)] for n in names if n.endswith(SUFFIX))


def has_pack(summaries: str, run_dir: str) -> bool:
    return os.path.exists(pack_path(summaries, run_dir))


def resumable(summaries: str, run_dir: str) -> bool:
    """The run can continue: its folder holds a checkpoint, or a pack holds it."""
    return os.path.exists(os.path.join(run_dir, CHECKPOINT)) or has_pack(summaries, run_dir)


def write_pack(run_dir: str, summaries: str) -> str | None:
    """Compress ``run_dir``'s hold checkpoint (else its checkpoint) into its pack, replacing
    any older one (atomically: a pack is never half written); nothing when there is no
    checkpoint. Returns the pack's path, or None."""
    ckpt = os.path.join(run_dir, HOLD_CHECKPOINT)
    if not os.path.exists(ckpt):
        ckpt = os.path.join(run_dir, CHECKPOINT)
    if not os.path.exists(ckpt):
        return None
    path = pack_path(summaries, run_dir)
    with atomic_path(path) as tmp:
        with open(ckpt, "rb") as src, lzma.open(tmp, "wb", preset=6) as dst:
            shutil.copyfileobj(src, dst, length=1 << 22)
    return path


def unpack(summaries: str, run_dir: str) -> bool:
    """Put the pack of ``run_dir`` there as its checkpoint when the folder has none.
    Returns whether it did. A pack that is not intact (its xz stream, or the checkpoint's
    checksum) is refused: ConfigError naming it and what to do."""
    from ..io.checkpoint import CheckpointError, read_checkpoint_meta
    ckpt = os.path.join(run_dir, CHECKPOINT)
    path = pack_path(summaries, run_dir)
    if os.path.exists(ckpt) or not os.path.exists(path):
        return False
    os.makedirs(run_dir, exist_ok=True)
    try:
        with atomic_path(ckpt) as tmp:
            with lzma.open(path, "rb") as src, open(tmp, "wb") as dst:
                shutil.copyfileobj(src, dst, length=1 << 22)
            read_checkpoint_meta(tmp)             # the checksum written with it
    except (lzma.LZMAError, EOFError, CheckpointError) as e:
        raise ConfigError("resume", f"the resume pack {path} is damaged ({e}); delete it to "
                                    "run that unit again from the start") from None
    return True


def drop_pack(summaries: str, run_dir: str) -> bool:
    """Delete the pack of a run that is complete. Returns whether there was one."""
    path = pack_path(summaries, run_dir)
    if os.path.exists(path):
        os.remove(path)
        return True
    return False
