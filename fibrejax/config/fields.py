"""Settings: dataclass fields whose metadata drives validation and the documentation.

A section of a scene config is a frozen dataclass derived from :class:`Section`;
each of its fields is made by :func:`setting`, which stores the unit, the allowed
range (open or closed at each end), a one-line doc and the allowed choices in the
field's metadata. The field's annotation gives its kind (number, integer, bool,
string, list of numbers or integers, list of names, table of named numbers). Constructing a
section checks and normalises every field (ints to floats, lists to tuples), so a
section that exists is valid; a bad value raises :class:`ConfigError` with a
one-line message that names the key (``section.key``) and what is allowed. Every number
is also refused outside float32's range (0, or 1.2e-38 to 3.4e38 in magnitude).
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, ClassVar

from ..errors import ConfigError

INF = math.inf

Table = tuple[tuple[str, float], ...]
"""Annotation of a table of named numbers ({ name = value, ... } in TOML), stored sorted by name."""


@dataclasses.dataclass(frozen=True)
class Meta:
    """What a setting allows and means (the metadata of its dataclass field).

    Attributes:
      unit: unit of the value ("" for dimensionless or none).
      lo, hi: allowed range of a number (of every entry of a list).
      lo_open, hi_open: whether the ends are excluded.
      doc: one line for the documentation.
      choices: allowed strings: a tuple (checked when the config is built), or a
        zero-argument callable giving the names an engine registry holds (a model, a job):
        those are checked where the scene is built (:func:`fibrejax.scene.names.check_names`)
        or the job picked, so that building a config imports no engine.
      length: required number of list entries (None: one or more).
      empty: whether a list may also be empty (``[]``, e.g. "not given").
      rule: extra check of the normalised value: returns a message or None.
    """

    unit: str = ""
    lo: float = -INF
    hi: float = INF
    lo_open: bool = False
    hi_open: bool = False
    doc: str = ""
    choices: tuple | Callable[[], tuple] | None = None
    length: int | None = None
    empty: bool = False
    rule: Callable[[Any], str | None] | None = None

    def allowed_choices(self) -> tuple[str, ...]:
        """The allowed strings now (calls ``choices`` when it is a callable)."""
        c = self.choices() if callable(self.choices) else self.choices
        return tuple(c or ())

    @property
    def registered(self) -> bool:
        """Whether the allowed strings are the names of an engine registry (``choices`` is
        a callable): the config then checks the form only."""
        return callable(self.choices)

    def static_choices(self) -> tuple[str, ...]:
        """The allowed strings the config checks (none for registry names)."""
        return () if self.registered else tuple(self.choices or ())


def setting(default, *, unit: str = "", lo: float = -INF, hi: float = INF, lo_open: bool = False,
            hi_open: bool = False, doc: str = "", choices=None, length: int | None = None,
            empty: bool = False, rule=None):
    """A dataclass field with a default and the :class:`Meta` of its key."""
    if isinstance(default, (list, dict, set)):
        raise TypeError("settings are immutable: give a tuple default, not a list or dict")
    meta = Meta(unit=unit, lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open, doc=doc,
                choices=choices, length=length, empty=empty, rule=rule)
    return dataclasses.field(default=default, metadata={"setting": meta})


def meta_of(field: dataclasses.Field) -> Meta:
    return field.metadata["setting"]


# ----------------------------------------------------------------------------- ranges
def _num(v: float) -> str:
    return "inf" if v == INF else "-inf" if v == -INF else f"{v:g}"


def interval(meta: Meta) -> str:
    """The allowed range in interval notation, e.g. ``(0, inf)`` or ``[0, 0.5]``."""
    left = "(" if meta.lo_open or meta.lo == -INF else "["
    right = ")" if meta.hi_open or meta.hi == INF else "]"
    return f"{left}{_num(meta.lo)}, {_num(meta.hi)}{right}"


def _in_range(meta: Meta, v: float) -> bool:
    low_ok = v > meta.lo if meta.lo_open else v >= meta.lo
    high_ok = v < meta.hi if meta.hi_open else v <= meta.hi
    return low_ok and high_ok


def range_phrase(meta: Meta) -> str:
    """The range as an error message says it: ``> 0``, ``>= 1`` or ``in [0, 0.5]``."""
    if meta.hi == INF and meta.lo != -INF:
        return f"{'>' if meta.lo_open else '>='} {_num(meta.lo)}"
    return f"in {interval(meta)}"


def _with_unit(text: str, meta: Meta) -> str:
    return f"{text} {meta.unit}" if meta.unit else text


# ----------------------------------------------------------------------------- kinds
def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _is_integer(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and abs(v) < MAX_INTEGER


MAX_INTEGER = 2**63
"""Integers (of integer settings and lists) must be smaller than this in magnitude (int64)."""


def _finite(v) -> bool:
    return isinstance(v, int) or math.isfinite(v)


FLOAT32_MAX = 3.4028234663852886e38
FLOAT32_TINY = 1.1754943508222875e-38
"""Numbers (not integers) must be 0 or inside float32's normal range in magnitude: a run in
float32 stores them so, and beyond it they become inf or 0 (a division by zero, a step of
0 s) instead of a refusal."""


def _float32_problem(v) -> str | None:
    if isinstance(v, int) or v == 0:
        return None
    if abs(v) > FLOAT32_MAX:
        return f"must be at most {FLOAT32_MAX:.4g} in magnitude (float32's range), got {v!r}"
    if abs(v) < FLOAT32_TINY:
        return f"must be 0 or at least {FLOAT32_TINY:.4g} in magnitude (float32's range), got {v!r}"
    return None


def _check_number(key: str, meta: Meta, v) -> None:
    if not _finite(v):
        raise ConfigError(key, f"must be finite, got {v!r}")
    problem = _float32_problem(v)
    if problem:
        raise ConfigError(key, problem)
    if not _in_range(meta, v):
        raise ConfigError(key, _with_unit(f"must be {range_phrase(meta)}", meta) + f", got {v!r}")


def _number(key: str, meta: Meta, v):
    if not _is_number(v):
        unit = f" ({meta.unit})" if meta.unit else ""
        raise ConfigError(key, f"must be a number{unit}, got {v!r}")
    v = float(v)
    _check_number(key, meta, v)
    return v


def _integer(key: str, meta: Meta, v):
    if not _is_integer(v):
        size = " of magnitude below 2^63" if isinstance(v, int) and not isinstance(v, bool) else ""
        raise ConfigError(key, f"must be an integer{size}, got {v!r}")
    _check_number(key, meta, v)
    return v


def _bool(key: str, meta: Meta, v):
    if not isinstance(v, bool):
        raise ConfigError(key, f"must be true or false, got {v!r}")
    return v


def _string(key: str, meta: Meta, v):
    if not isinstance(v, str):
        raise ConfigError(key, f"must be a string, got {v!r}")
    if any(0xD800 <= ord(c) <= 0xDFFF for c in v):
        raise ConfigError(key, f"must be valid Unicode text, got {v!r}")
    choices = meta.static_choices()
    if choices and v not in choices:
        raise ConfigError(key, f"must be one of {', '.join(choices)}; got {v!r}")
    return v


def _list(entry_kind: str, entry_ok: Callable[[Any], bool], convert):
    def coerce(key: str, meta: Meta, v):
        count = f"{meta.length} " if meta.length else ""
        unit = f" ({meta.unit})" if meta.unit else ""
        if not isinstance(v, (list, tuple)) or (not v and not meta.empty) \
                or (meta.length and len(v) != meta.length) or not all(entry_ok(x) for x in v):
            shown = list(v) if isinstance(v, tuple) else v
            raise ConfigError(key, f"must be a list of {count}{entry_kind}{unit}, got {shown!r}")
        for x in v:
            if not (_finite(x) and _in_range(meta, x)):
                raise ConfigError(key, _with_unit(f"every entry must be {range_phrase(meta)}", meta)
                                  + f", got {list(v)!r}")
            problem = _float32_problem(float(x) if entry_kind == "numbers" else x)
            if problem:
                raise ConfigError(key, f"every entry {problem}")
        return tuple(convert(x) for x in v)
    return coerce


def _names(key: str, meta: Meta, v):
    """A list of distinct strings (e.g. names of parameters); ``choices`` if given."""
    if not isinstance(v, (list, tuple)) or (not v and not meta.empty) \
            or not all(isinstance(x, str) and x for x in v):
        shown = list(v) if isinstance(v, tuple) else v
        raise ConfigError(key, f"must be a list of names (non-empty strings), got {shown!r}")
    repeated = sorted({x for x in v if list(v).count(x) > 1})
    if repeated:
        raise ConfigError(key, f"names must be distinct, {', '.join(repeated)} repeated")
    choices = meta.static_choices()
    for x in v:
        if choices and x not in choices:
            raise ConfigError(key, f"must name only {', '.join(choices)}; got {x!r}")
    return tuple(v)


def _table(key: str, meta: Meta, v):
    if isinstance(v, tuple) and all(isinstance(p, tuple) and len(p) == 2 for p in v):
        v = dict(v)                     # already normalised: (name, value) pairs
    if not isinstance(v, dict):
        raise ConfigError(key, f"must be a table {{ name = number, ... }}, got {v!r}")
    out = []
    for name, x in v.items():
        if not _is_number(x):
            raise ConfigError(f"{key}.{name}", f"must be a number, got {x!r}")
        x = float(x)
        _check_number(f"{key}.{name}", meta, x)
        out.append((str(name), x))
    return tuple(sorted(out))


@dataclasses.dataclass(frozen=True)
class Kind:
    """How a setting of one annotation is named in the docs and checked."""

    name: str
    coerce: Callable[[str, Meta, Any], Any]


KINDS: dict[Any, Kind] = {
    float: Kind("number", _number),
    int: Kind("integer", _integer),
    bool: Kind("bool", _bool),
    str: Kind("string", _string),
    tuple[float, ...]: Kind("list", _list("numbers", _is_number, float)),
    tuple[int, ...]: Kind("list", _list("integers", _is_integer, int)),
    tuple[str, ...]: Kind("names", _names),
    Table: Kind("table", _table),
}


def kind_of(field: dataclasses.Field) -> Kind:
    return KINDS[field.type]


# ----------------------------------------------------------------------------- sections
class Section:
    """Base of the frozen section dataclasses: checks and normalises every field on creation.

    Subclasses set ``NAME`` (the TOML table name) and may override :meth:`check` for
    rules that involve more than one key of the section.
    """

    NAME: ClassVar[str] = ""

    def __post_init__(self):
        for f in dataclasses.fields(self):
            key = f"{self.NAME}.{f.name}"
            meta = meta_of(f)
            value = kind_of(f).coerce(key, meta, getattr(self, f.name))
            if meta.rule is not None:
                problem = meta.rule(value)
                if problem:
                    raise ConfigError(key, problem)
            object.__setattr__(self, f.name, value)
        self.check()

    def check(self) -> None:
        """Rules across keys of this section (raise ConfigError); none by default."""

    @classmethod
    def keys(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))
