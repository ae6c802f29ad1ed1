"""Files a run leaves behind: checkpoints refuse corruption, results respect the umask.

References: the bytes written (a corrupted copy must be refused, an intact one must load
bit for bit) and the POSIX rule that a new file gets 0666 & ~umask.
"""
import os
import stat

import h5py
import numpy as np
import pytest

from fibrejax.io.atomic import atomic_path
from fibrejax.io.checkpoint import (CheckpointError, load_checkpoint, read_checkpoint_meta,
                                    save_checkpoint)


def _tree(seed=0):
    rng = np.random.default_rng(seed)
    return {"x": rng.normal(size=(50_000,)), "v": rng.normal(size=(300, 3)),
            "k": np.arange(7, dtype=np.int32)}


def _saved(tmp_path):
    path = str(tmp_path / "checkpoint.h5")
    tree = _tree()
    save_checkpoint(path, tree, {"step": 3, "rows": [np.array([0.5, 1.0])]})
    return path, tree


def test_intact_checkpoint_loads_bit_for_bit(tmp_path):
    path, tree = _saved(tmp_path)
    back = load_checkpoint(path, _tree(1))
    for k in tree:
        assert np.asarray(back[k]).tobytes() == tree[k].tobytes()
    assert read_checkpoint_meta(path)["step"] == 3


def test_one_flipped_bit_in_a_velocity_is_refused(tmp_path):
    path, _ = _saved(tmp_path)
    with h5py.File(path, "r+") as f:          # rewrite one element with one bit changed
        ds = f["leaves"]["00001"]              # "v" (sorted keys: k, v, x)
        assert ds.attrs["path"] == "['v']"
        a = ds[()]
        a.view(np.uint64)[17, 1] ^= np.uint64(1 << 3)
        ds[...] = a
    with pytest.raises(CheckpointError, match="corrupted"):
        load_checkpoint(path, _tree(1))
    with pytest.raises(CheckpointError, match="corrupted"):
        read_checkpoint_meta(path)


def test_zeros_written_into_the_middle_are_refused(tmp_path):
    path, _ = _saved(tmp_path)
    size = os.path.getsize(path)
    with open(path, "r+b") as f:               # 256 zero bytes in the middle of the file,
        f.seek(size // 2)                      # inside the 400 kB "x" leaf
        f.write(b"\0" * 256)
    with pytest.raises(CheckpointError, match=os.path.basename(path)):
        load_checkpoint(path, _tree(1))


def test_truncated_or_garbage_file_names_itself(tmp_path):
    path, _ = _saved(tmp_path)
    with open(path, "r+b") as f:
        f.truncate(os.path.getsize(path) // 3)
    with pytest.raises(CheckpointError, match="checkpoint.h5"):
        load_checkpoint(path, _tree(1))
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not hdf5 at all" * 10)
    with pytest.raises(CheckpointError, match="junk.h5"):
        read_checkpoint_meta(str(junk))
    with pytest.raises(CheckpointError, match="no checkpoint at"):
        read_checkpoint_meta(str(tmp_path / "missing.h5"))


@pytest.mark.parametrize("mask,mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_atomic_files_respect_the_umask(tmp_path, mask, mode):
    old = os.umask(mask)
    try:
        target = tmp_path / f"out{mask:o}.h5"
        with atomic_path(str(target)) as tmp:
            with open(tmp, "w") as f:
                f.write("x")
        plain = tmp_path / f"plain{mask:o}.txt"
        plain.write_text("x")                  # what an ordinary open() gives
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.stat(target).st_mode) == mode
    assert stat.S_IMODE(os.stat(target).st_mode) == stat.S_IMODE(os.stat(plain).st_mode)
