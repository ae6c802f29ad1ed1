"""calibration.h5, the file `fibrejax calibrate` writes (layout: docs/calibration.md).

One writer, :func:`write_calibration`, writes the whole file at once and atomically
(fibrejax.io.atomic), like results.h5: root attributes, then groups of datasets, every
dataset with a ``units`` attribute. Parameter-valued datasets (one entry per fitted
parameter, in the order of the root attribute ``parameter_names``) take their units
from /parameters/unit; their ``units`` attribute says so. One reader,
:func:`read_calibration`, gives plain dicts of numpy arrays and Python values.
"""
from __future__ import annotations

import os

import h5py
import numpy as np

from .atomic import atomic_path

PER_PARAMETER = "per parameter: /parameters/unit"
"""``units`` of a dataset whose entries are parameters (or products of two parameters)."""


def _store(value) -> np.ndarray:
    """A dataset value: strings as UTF-8 bytes (h5py stores no numpy unicode)."""
    arr = np.asarray(value)
    if arr.dtype.kind == "U":
        arr = np.char.encode(arr, "utf-8")
    return arr


def write_calibration(path: str, attrs: dict, groups: dict) -> None:
    """Write calibration.h5 to ``path`` atomically.

    Args:
      attrs: root attributes (strings, numbers, numeric arrays, lists of strings).
      groups: {group name: (datasets {name: array}, units {name: unit}, attrs {name: value})};
        every dataset needs a unit ("1" for dimensionless, :data:`PER_PARAMETER` for
        parameter-valued ones), else ValueError.
    """
    for gname, (data, units, _) in groups.items():
        missing = sorted(set(data) - set(units))
        if missing:
            raise ValueError(f"calibration.h5 /{gname}: no units for {missing}")
    from .. import __version__
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            for k, v in dict(attrs, fibrejax_version=__version__).items():
                f.attrs[k] = _store(v) if isinstance(v, (list, tuple)) else v
            for gname, (data, units, gattrs) in groups.items():
                g = f.create_group(gname)
                for k, v in gattrs.items():
                    g.attrs[k] = v
                for k, v in data.items():
                    ds = g.create_dataset(k, data=_store(v))
                    ds.attrs["units"] = units[k]


def _plain(v):
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.ndarray) and v.dtype.kind == "S":
        return [x.decode() for x in v.reshape(-1)]
    return v


def read_calibration(path: str) -> dict:
    """Read a calibration.h5: {"attrs": {...}, group: {dataset: array, "attrs": {...}},
    "units": {"group/dataset": unit}}; string datasets come back as lists of str.

    Raises FileNotFoundError for a missing file and ValueError naming the file when HDF5
    cannot read it.
    """
    if not os.path.isfile(path):
        raise FileNotFoundError(f"calibration file not found: {path}")
    out: dict = {"units": {}}
    try:
        with h5py.File(path, "r") as f:
            out["attrs"] = {k: _plain(v) for k, v in f.attrs.items()}
            for gname, g in f.items():
                out[gname] = {"attrs": {k: _plain(v) for k, v in g.attrs.items()}}
                for k, ds in g.items():
                    out[gname][k] = _plain(ds[()])
                    out["units"][f"{gname}/{k}"] = _plain(ds.attrs["units"])
    except OSError as e:
        raise ValueError(f"{path} is not a readable calibration file (HDF5: {e})") from None
    return out


__all__ = ["PER_PARAMETER", "write_calibration", "read_calibration"]
