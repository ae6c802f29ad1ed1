"""A study file: a list of runs (config, preset, seeds, extra keys), typed past the parser.

    [study]
    name = "paper"                   # names the default folders
    runs = "runs/studies/paper"      # large outputs (results.h5, checkpoints); relative to
                                     # the working directory; --runs overrides it
    summaries = "studies/paper"      # small JSON summaries (versioned); --summaries overrides
    report = "paper"                 # the report that reads the summaries (studies.REPORTS)
    batch_seeds = "auto"             # seeds of one entry as one batched run: "yes", "no",
                                     # or "auto" (yes where JAX runs on a GPU or TPU);
                                     # --batch-seeds overrides it

    [[run]]
    case = "case10"                  # names the run's files: <case>-<preset>[-<label>]-s<seed>
    config = "case10.toml"           # relative to the study file
    preset = "fast"                  # fidelity.preset (--set fidelity.preset=...)
    seeds = [1, 2]                   # scene.seed of each run
    set = ["protocol.velocities=[1.3, 1.4, 1.5]"]   # more --set keys (optional)
    label = ""                       # optional, tells apart entries of one case and preset
    at_umf = [1.0, 1.17]             # optional: the velocities as multiples of the U_mf ...
    umf_from = "fast"                # ... that this case's run at this preset (same seed) found

A *unit* is one (entry, seed): one ``fibrejax run`` into ``<runs>/<id>`` and one summary
``<summaries>/<id>.json``; with ``batch_seeds``, the missing seeds of one entry are instead
one ``fibrejax sweep --vary scene.seed=...`` (one batched program) into
``<runs>/<case>-<preset>[-<label>]-s<seed>+<seed>...``, each still its own summary. Every unit's config is built (and validated) when the study
file is read, so a bad entry is refused before anything runs.
"""
from __future__ import annotations

import dataclasses
import os
import re
import tomllib

from ..errors import ConfigError

_ID = re.compile(r"^[A-Za-z0-9_.+-]+$")
ENTRY_KEYS = ("case", "config", "preset", "seeds", "set", "label", "at_umf", "umf_from")
BATCH_SEEDS = ("auto", "yes", "no")


@dataclasses.dataclass(frozen=True)
class Unit:
    """One run of a study: ``fibrejax run CONFIG --set <overrides>`` into ``<runs>/<id>``."""

    index: int
    id: str
    case: str
    preset: str
    seed: int
    label: str
    config: str                  # path of the scene config
    overrides: tuple[str, ...]   # the --set keys, in order: preset, seed, then the entry's
    at_umf: tuple[float, ...] = ()   # velocities as multiples of another unit's U_mf ...
    umf_from: str = ""               # ... the unit <case>-<umf_from>-s<seed>

    @property
    def umf_source(self) -> str:
        """The id of the unit whose U_mf sets this one's velocities ("" for none)."""
        return f"{self.case}-{self.umf_from}-s{self.seed}" if self.at_umf else ""

    @property
    def entry_id(self) -> str:
        """The unit's id without its seed: the seeds of one entry share it."""
        return self.id.rsplit("-s", 1)[0]

    def summary_path(self, summaries: str) -> str:
        return os.path.join(summaries, f"{self.id}.json")

    def run_dir(self, runs: str) -> str:
        return os.path.join(runs, self.id)


@dataclasses.dataclass(frozen=True)
class Study:
    """A parsed study file: its folders, report and units (in file order)."""

    path: str
    name: str
    runs: str
    summaries: str
    report: str
    units: tuple[Unit, ...]
    batch_seeds: str = "auto"    # BATCH_SEEDS: seeds of one entry as one batched run

    def select(self, only: str | None) -> list[Unit]:
        """The units ``--only`` names: a unit index, a unit id, or a case (all its units);
        every unit without ``only``. ConfigError if nothing matches."""
        if not only:
            return list(self.units)
        picked = []
        for token in (t.strip() for t in only.split(",")):
            if token.isdigit():
                i = int(token)
                if not 0 <= i < len(self.units):
                    raise ConfigError("--only", f"index {i} is outside 0..{len(self.units) - 1}")
                match = [self.units[i]]
            else:
                match = [u for u in self.units if token in (u.id, u.case)]
            if not match:
                raise ConfigError("--only", f"{token!r} names no unit of {self.path} (give an "
                                            "index, a unit id or a case: `fibrejax study FILE "
                                            "--status` lists them)")
            picked += [u for u in match if u not in picked]
        return picked


def _need(table: dict, key: str, kind, where: str, default=None):
    if key not in table:
        if default is None:
            raise ConfigError(f"{where}.{key}", "missing")
        return default
    value = table[key]
    if not isinstance(value, kind) or isinstance(value, bool):
        raise ConfigError(f"{where}.{key}", f"must be {kind.__name__}, got {value!r}")
    return value


def load_study(path: str) -> Study:
    """Read and check a study file (module docstring); ConfigError, one line, on bad input."""
    from ..config.tomlfile import MAX_CONFIG_BYTES
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_CONFIG_BYTES + 1)
        if len(data) > MAX_CONFIG_BYTES:
            raise ConfigError("study", f"{path} is larger than {MAX_CONFIG_BYTES // 1024} KiB: "
                                       "not a study file")
        raw = tomllib.loads(data.decode("utf-8"))
    except FileNotFoundError:
        raise ConfigError("study", f"file not found: {path}") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        raise ConfigError("study", f"{path} is not a readable TOML file: {e}") from None
    except RecursionError:
        raise ConfigError("study", f"{path} nests too deeply to be a study file") from None
    unknown = set(raw) - {"study", "run"}
    if unknown:
        raise ConfigError(sorted(unknown)[0], "unknown table of a study file; allowed: [study], "
                                              "[[run]]")
    head = raw.get("study", {})
    if not isinstance(head, dict):
        raise ConfigError("study", "must be a table [study]")
    bad = set(head) - {"name", "runs", "summaries", "report", "batch_seeds"}
    if bad:
        raise ConfigError(f"study.{sorted(bad)[0]}", "unknown key; allowed: name, runs, "
                                                     "summaries, report, batch_seeds")
    batch = _need(head, "batch_seeds", str, "study", "auto")
    if batch not in BATCH_SEEDS:
        raise ConfigError("study.batch_seeds", f"must be one of {', '.join(BATCH_SEEDS)}, "
                                               f"got {batch!r}")
    name = _need(head, "name", str, "study")
    if not _ID.match(name):
        raise ConfigError("study.name", f"must be a plain name (letters, digits, _.+-), got {name!r}")
    entries = raw.get("run", [])
    if not isinstance(entries, list) or not entries:
        raise ConfigError("run", "a study needs at least one [[run]] entry")
    here = os.path.dirname(os.path.abspath(path))
    units, seen = [], set()
    for n, entry in enumerate(entries):
        where = f"run[{n}]"
        if not isinstance(entry, dict):
            raise ConfigError(where, "must be a table [[run]]")
        bad = set(entry) - set(ENTRY_KEYS)
        if bad:
            raise ConfigError(f"{where}.{sorted(bad)[0]}", f"unknown key; allowed: "
                                                           f"{', '.join(ENTRY_KEYS)}")
        case = _need(entry, "case", str, where)
        preset = _need(entry, "preset", str, where)
        label = _need(entry, "label", str, where, "")
        for key, text in (("case", case), ("preset", preset), ("label", label or "x")):
            if not _ID.match(text):
                raise ConfigError(f"{where}.{key}", f"must be a plain name (letters, digits, "
                                                    f"_.+-), got {text!r}")
        cfg_path = os.path.join(here, _need(entry, "config", str, where))
        seeds = _need(entry, "seeds", list, where)
        if not seeds or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0
                                for s in seeds):
            raise ConfigError(f"{where}.seeds", f"must be a non-empty list of integers >= 0, "
                                                f"got {seeds!r}")
        extra = _need(entry, "set", list, where, [])
        if not all(isinstance(s, str) and "=" in s for s in extra):
            raise ConfigError(f"{where}.set", "must be a list of \"section.key=value\" strings")
        at_umf = _need(entry, "at_umf", list, where, [])
        if not all(isinstance(a, (int, float)) and not isinstance(a, bool) and 0 < a <= 10
                   for a in at_umf):
            raise ConfigError(f"{where}.at_umf", f"must be a list of multiples of U_mf in "
                                                 f"(0, 10], got {at_umf!r}")
        umf_from = _need(entry, "umf_from", str, where, "")
        if bool(at_umf) != bool(umf_from):
            raise ConfigError(f"{where}.umf_from", "at_umf and umf_from go together (the "
                                                   "velocities are multiples of the U_mf of "
                                                   "this case's run at preset umf_from)")
        if at_umf and not label:
            raise ConfigError(f"{where}.label", "an entry with at_umf needs a label (e.g. "
                                                "\"umf\") to tell its runs from the sweep's")
        for seed in seeds:
            uid = f"{case}-{preset}{'-' + label if label else ''}-s{seed}"
            if uid in seen:
                raise ConfigError(f"{where}.seeds", f"unit {uid} appears twice (give the entry "
                                                    "a label)")
            seen.add(uid)
            overrides = (f"fidelity.preset={preset}", f"scene.seed={seed}", *extra)
            units.append(Unit(index=len(units), id=uid, case=case, preset=preset, seed=seed,
                              label=label, config=cfg_path, overrides=overrides,
                              at_umf=tuple(float(a) for a in at_umf), umf_from=umf_from))
    return Study(path=path, name=name,
                 runs=_need(head, "runs", str, "study", os.path.join("runs", "studies", name)),
                 summaries=_need(head, "summaries", str, "study", os.path.join("studies", name)),
                 report=_need(head, "report", str, "study", ""), units=tuple(units),
                 batch_seeds=batch)
