"""Where a run writes: ``--out``, else ``output.dir``, else ``runs/<scene.name>``."""
from __future__ import annotations

import os

from ..errors import ConfigError
from .schema import Config

RUNS = "runs"


def plain_file_name_problem(name: str) -> str | None:
    """Why ``name`` is not a plain file name (one path component), or None if it is."""
    if not name:
        return "must not be empty"
    if name in (".", ".."):
        return f"must not be {name!r}"
    if "/" in name or (os.sep != "/" and os.sep in name):
        return f"must not contain a path separator, got {name!r}"
    if any(ord(c) < 0x20 or ord(c) == 0x7F for c in name):
        return f"must not contain control characters, got {name!r}"
    return None


def output_dir(cfg: Config, out: str | None = None) -> str:
    """The output directory of a run (not created here).

    ``out`` (the command line's ``--out``) wins, then ``output.dir``; otherwise
    ``runs/<scene.name>``, and then ``scene.name`` must be a plain file name
    (ConfigError otherwise), so the run stays inside ``runs/``.
    """
    if out:
        return out
    if cfg.output.dir:
        return cfg.output.dir
    problem = plain_file_name_problem(cfg.scene.name)
    if problem:
        raise ConfigError("scene.name", f"names the output folder {RUNS}/<name> and {problem} "
                                        "(or set output.dir / --out)")
    return os.path.join(RUNS, cfg.scene.name)
