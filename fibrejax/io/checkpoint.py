"""Checkpoints: the full run state as flattened pytree leaves plus a metadata blob.

File layout (HDF5, written atomically with :func:`fibrejax.io.atomic.atomic_path`):

  attrs  format = "fibrejax-checkpoint", format_version = 2, n_leaves,
         meta (JSON text, see below), fibrejax_version, sha256 (checksum of
         every leaf, the meta text and the meta arrays: see :func:`_digest`)
  /leaves/NNNNN   leaf k of jax.tree_util.tree_flatten(state), exactly as stored
                  in memory (dtype and bits), attrs ``path`` (the leaf's key path,
                  e.g. ".nbrs.idx") and ``kind`` ("array", "python" or "prng_key")
  /meta_arrays/aNNNNN  the numpy/jax arrays found inside ``meta``

Only leaves are stored. The tree structure and its static fields (array
capacities, the pair list's ``cell_list_capacity`` and ``max_occupancy``, grid
shapes, model choices) come from the template ``like`` given to
:func:`load_checkpoint`, built the same way as the saved state (same config);
leaf count, key paths, shapes and dtypes are checked against it.

``meta`` is a nested structure of dicts (string keys), lists/tuples (read back
as lists), strings, numbers, booleans, None and arrays (read back as numpy
arrays with their dtype and shape). Arrays are stored as datasets, the rest as
JSON, so a :meth:`fibrejax.io.results.ResultsRecorder.to_state_dict` fits in it.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import numbers

import h5py
import jax
import jax.numpy as jnp
import numpy as np

from .atomic import atomic_h5

FORMAT = "fibrejax-checkpoint"
FORMAT_VERSION = 2
_ARRAY_TAG = "__ndarray__"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: unreadable, corrupted, or of another config."""


def _digest(meta_json: str, leaves, meta_arrays) -> str:
    """sha256 over the meta text, then every (name, dtype, shape, bytes) of leaves and arrays."""
    h = hashlib.sha256(meta_json.encode("utf-8"))
    for name, arr in list(leaves) + list(meta_arrays):
        arr = np.ascontiguousarray(arr)
        h.update(f"{name}|{arr.dtype.str}|{arr.shape}|".encode())
        h.update(arr.tobytes())
    return h.hexdigest()


@contextlib.contextmanager
def _open(path: str):
    """h5py.File(path, "r") with every HDF5 failure turned into a CheckpointError naming path."""
    try:
        f = h5py.File(path, "r")
    except FileNotFoundError:
        raise CheckpointError(f"no checkpoint at {path}") from None
    except OSError as e:
        raise CheckpointError(f"{path} is not a readable checkpoint (HDF5: {e}); "
                              "start the run again without --resume") from None
    try:
        yield f
    except (OSError, KeyError, RuntimeError) as e:
        raise CheckpointError(f"{path} is damaged (HDF5: {e}); start the run again "
                              "without --resume") from None
    finally:
        f.close()


# --------------------------------------------------------------------------- meta
def _encode_meta(obj, arrays: list, where: str = "meta"):
    """JSON-able copy of ``obj`` with arrays replaced by {"__ndarray__": name}."""
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            if not isinstance(k, str):
                raise ValueError(f"{where}: dict keys must be strings, got {k!r}")
            if k == _ARRAY_TAG:
                raise ValueError(f"{where}: the key {_ARRAY_TAG!r} is reserved")
            out[k] = _encode_meta(v, arrays, f"{where}[{k!r}]")
        return out
    if isinstance(obj, (list, tuple)):
        return [_encode_meta(v, arrays, f"{where}[{i}]") for i, v in enumerate(obj)]
    if isinstance(obj, (np.ndarray, jax.Array)):
        arr = np.asarray(obj)
        if arr.dtype.kind not in "biufc":
            raise ValueError(f"{where}: arrays must be numeric or boolean, got dtype {arr.dtype}")
        name = f"a{len(arrays):05d}"
        arrays.append((name, arr))
        return {_ARRAY_TAG: name}
    if isinstance(obj, np.generic):
        return obj.item()
    if obj is None or isinstance(obj, (str, bool, numbers.Integral, numbers.Real)):
        return obj
    raise ValueError(f"{where}: cannot store a {type(obj).__name__} in checkpoint metadata")


def _decode_meta(obj, arrays):
    if isinstance(obj, dict):
        if set(obj) == {_ARRAY_TAG}:
            return np.array(arrays[obj[_ARRAY_TAG]][()])
        return {k: _decode_meta(v, arrays) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_decode_meta(v, arrays) for v in obj]
    return obj


# --------------------------------------------------------------------------- leaves
def _is_prng_key(leaf) -> bool:
    return isinstance(leaf, jax.Array) and jax.dtypes.issubdtype(leaf.dtype, jax.dtypes.prng_key)


def _leaf_record(leaf):
    """(numpy data, kind, extra attrs) of one pytree leaf."""
    if _is_prng_key(leaf):
        return np.asarray(jax.random.key_data(leaf)), "prng_key", {
            "impl": str(jax.random.key_impl(leaf))}
    if isinstance(leaf, (bool, int, float, complex)) and not isinstance(leaf, np.generic):
        return np.asarray(leaf), "python", {"python_type": type(leaf).__name__}
    return np.asarray(leaf), "array", {}


def _template_signature(leaf) -> tuple:
    """(shape, dtype string) a stored leaf must have to replace ``leaf``."""
    data, kind, _ = _leaf_record(leaf)
    return kind, tuple(data.shape), str(data.dtype)


def save_checkpoint(path: str, state_pytree, meta: dict | None = None) -> None:
    """Write ``state_pytree`` (any pytree of arrays) and ``meta`` to ``path`` atomically.

    Leaves are copied to the host and stored bit for bit (dtype kept, integer and
    boolean leaves included; typed PRNG keys as their key data). A run killed
    while writing leaves the previous checkpoint intact.
    """
    leaves_with_path, _ = jax.tree_util.tree_flatten_with_path(state_pytree)
    arrays: list = []
    meta_json = json.dumps(_encode_meta(dict(meta or {}), arrays), allow_nan=True)
    from .. import __version__

    records = [_leaf_record(leaf) for _, leaf in leaves_with_path]
    digest = _digest(meta_json, ((f"{k:05d}", r[0]) for k, r in enumerate(records)), arrays)

    with atomic_h5(path) as f:
        f.attrs["format"] = FORMAT
        f.attrs["format_version"] = FORMAT_VERSION
        f.attrs["fibrejax_version"] = __version__
        f.attrs["n_leaves"] = len(leaves_with_path)
        f.attrs["meta"] = meta_json
        f.attrs["sha256"] = digest
        g = f.create_group("leaves")
        for k, ((kp, leaf), (data, kind, extra)) in enumerate(zip(leaves_with_path, records)):
            ds = g.create_dataset(f"{k:05d}", data=data)
            ds.attrs["path"] = jax.tree_util.keystr(kp)
            ds.attrs["kind"] = kind
            for a, v in extra.items():
                ds.attrs[a] = v
        m = f.create_group("meta_arrays")
        for name, arr in arrays:
            m.create_dataset(name, data=arr)


def _open_checked(f: h5py.File, path: str):
    if f.attrs.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a fibrejax checkpoint (format attribute missing)")
    if int(f.attrs["format_version"]) != FORMAT_VERSION:
        raise CheckpointError(f"{path}: checkpoint format version "
                              f"{int(f.attrs['format_version'])}, this fibrejax reads version "
                              f"{FORMAT_VERSION}")


def _verify(f: h5py.File, path: str) -> dict:
    """Check the stored checksum against the content; return {dataset name: array} of leaves."""
    leaves = {k: f["leaves"][k][()] for k in sorted(f["leaves"])}
    arrays = [(k, f["meta_arrays"][k][()]) for k in sorted(f["meta_arrays"])]
    want = f.attrs.get("sha256")
    got = _digest(str(f.attrs["meta"]), leaves.items(), arrays)
    if want != got:
        raise CheckpointError(f"{path} is corrupted: its content does not match the checksum "
                              "written with it; start the run again without --resume (or use "
                              "an intact copy)")
    return leaves


def read_checkpoint_meta(path: str) -> dict:
    """Only the metadata of a checkpoint (no template needed); the checksum is verified."""
    with _open(path) as f:
        _open_checked(f, path)
        _verify(f, path)
        return _decode_meta(json.loads(f.attrs["meta"]), f["meta_arrays"])


def checkpoint_leaves(path: str) -> list:
    """[(key path, shape, dtype)] of the stored leaves, e.g. to size a template.

    A run whose neighbour table grew (fibrejax.dem.system.regrow) saved a larger
    ``.nbrs.idx``; build the template with a matching capacity before loading
    (fibrejax.dem.system.with_table_capacity).
    """
    with _open(path) as f:
        _open_checked(f, path)
        g = f["leaves"]
        return [(g[k].attrs["path"], tuple(g[k].shape), str(g[k].dtype)) for k in sorted(g)]


def read_checkpoint_leaf(path: str, key_path: str) -> np.ndarray:
    """One stored array leaf by its key path (e.g. ``"['state'].spheres.x"``), without a
    template; the checksum is verified. CheckpointError if no leaf has that path."""
    with _open(path) as f:
        _open_checked(f, path)
        leaves = _verify(f, path)
        for name in sorted(f["leaves"]):
            if f["leaves"][name].attrs["path"] == key_path:
                return np.asarray(leaves[name])
    raise CheckpointError(f"{path} holds no leaf {key_path}")


def load_checkpoint(path: str, like):
    """Rebuild the saved state with the tree structure of the template ``like``.

    Args:
      path: a file written by :func:`save_checkpoint`.
      like: a template state built the same way (same config), whose treedef
        supplies the static fields; its leaves give the expected key paths,
        shapes and dtypes.
    Returns:
      the state with the stored leaves (jax arrays where the template has jax
      arrays, numpy where numpy, Python scalars where Python scalars); the
      metadata is read by :func:`read_checkpoint_meta`.
    Raises:
      CheckpointError (a ValueError) "checkpoint does not match this config: ..."
      naming the first leaf whose count, key path, shape or dtype differs, or
      naming the file when it is unreadable or fails its checksum.
    """
    t_leaves, treedef = jax.tree_util.tree_flatten_with_path(like)
    out = []
    with _open(path) as f:
        _open_checked(f, path)
        stored = _verify(f, path)
        n = int(f.attrs["n_leaves"])
        if n != len(t_leaves):
            raise CheckpointError(f"checkpoint does not match this config: {n} leaves stored vs "
                             f"{len(t_leaves)} in the template state")
        g = f["leaves"]
        for k, (kp, tleaf) in enumerate(t_leaves):
            ds = g[f"{k:05d}"]
            want_path = jax.tree_util.keystr(kp)
            if ds.attrs["path"] != want_path:
                raise CheckpointError(f"checkpoint does not match this config: leaf {k} is "
                                 f"{ds.attrs['path']!r} in the checkpoint vs {want_path!r}")
            kind, shape, dtype = _template_signature(tleaf)
            got = (ds.attrs["kind"], tuple(ds.shape), str(ds.dtype))
            if got[0] != kind:
                raise CheckpointError(f"checkpoint does not match this config: leaf {k} ({want_path}) "
                                 f"is a {got[0]} leaf vs {kind} in the template")
            if got[1] != shape:
                raise CheckpointError(f"checkpoint does not match this config: leaf {k} ({want_path}) "
                                 f"shape {got[1]} vs {shape}")
            if got[2] != dtype:
                raise CheckpointError(f"checkpoint does not match this config: leaf {k} ({want_path}) "
                                 f"dtype {got[2]} vs {dtype}")
            data = stored[f"{k:05d}"]
            if kind == "prng_key":
                out.append(jax.random.wrap_key_data(jnp.asarray(data), impl=ds.attrs["impl"]))
            elif kind == "python":
                out.append(type(tleaf)(np.asarray(data).item()))
            elif isinstance(tleaf, jax.Array):
                out.append(jnp.asarray(data))
            else:
                out.append(np.asarray(data))
    return jax.tree_util.tree_unflatten(treedef, out)
