"""Reading a scene file and writing a config back as TOML (stored with every output)."""
from __future__ import annotations

import re
import tomllib

from ..errors import ConfigError
from .build import from_dict, parse_override, set_key, to_dict
from .schema import Config

_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f",
            "\r": "\\r"}
_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


MAX_CONFIG_BYTES = 1 << 20
"""A scene file is a few kB; one larger than 1 MiB (``/dev/zero``, a results file by
mistake) is refused before it is read whole."""


def _read(path: str) -> dict:
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_CONFIG_BYTES + 1)
    except FileNotFoundError:
        raise ConfigError("config", f"file not found: {path}") from None
    except OSError as e:
        raise ConfigError("config", f"cannot read {path}: {e.strerror or e}") from None
    if len(data) > MAX_CONFIG_BYTES:
        raise ConfigError("config", f"{path} is larger than {MAX_CONFIG_BYTES // 1024} KiB: "
                                    "not a scene file (a scene file is TOML of a few kB)")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError("config", f"{path} is not UTF-8 text (byte {e.start} is "
                                    f"0x{data[e.start]:02x}); a scene file is TOML") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError("config", f"{path} is not valid TOML: {e}") from None
    except RecursionError:
        raise ConfigError("config", f"{path} nests tables or arrays too deeply to be a scene "
                                    "file (sections hold keys, one level deep)") from None


def load(path: str, overrides=()) -> Config:
    """Read a TOML scene file, apply ``section.key=value`` overrides, validate.

    Raises ConfigError (one line, naming the file or the key) on any bad input.
    """
    return load_with_sources(path, overrides)[0]


def load_with_sources(path: str, overrides=()) -> tuple[Config, dict]:
    """:func:`load`, and where each fidelity knob's value came from:
    ``{knob: (value, "file" | "--set" | "preset <name>" | "default")}``
    (:func:`fibrejax.config.presets.knob_sources`)."""
    from .presets import knob_sources
    raw = _read(path)
    file_raw = {s: dict(t) if isinstance(t, dict) else t for s, t in raw.items()}
    set_keys = []
    for text in overrides:
        key, value = parse_override(text)
        set_key(raw, key, value)
        set_keys.append(key)
    cfg = from_dict(raw)
    return cfg, knob_sources(cfg, file_raw, set_keys)


def toml_string(text: str) -> str:
    """``text`` as a TOML basic string: quotes, backslashes and control characters escaped."""
    out = []
    for ch in text:
        if ch in _ESCAPES:
            out.append(_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _key(name: str) -> str:
    return name if _BARE_KEY.match(name) else toml_string(name)


def toml_value(value) -> str:
    """A plain value (bool, number, string, list, dict of numbers) in TOML syntax."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return toml_string(value)
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        if not value:
            return "{}"
        return "{ " + ", ".join(f"{_key(k)} = {toml_value(v)}" for k, v in value.items()) + " }"
    return repr(value)


def to_toml(cfg: Config) -> str:
    """Every key of ``cfg`` as TOML text; ``load`` of it gives ``cfg`` back."""
    lines = []
    for section, table in to_dict(cfg).items():
        lines.append(f"[{section}]")
        lines.extend(f"{name} = {toml_value(value)}" for name, value in table.items())
        lines.append("")
    return "\n".join(lines)


def loads(text: str) -> Config:
    """Validate TOML text (e.g. the ``config`` stored in a results file)."""
    try:
        return from_dict(tomllib.loads(text))
    except tomllib.TOMLDecodeError as e:
        raise ConfigError("config", f"not valid TOML: {e}") from None

