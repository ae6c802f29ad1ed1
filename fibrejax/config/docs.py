"""The key tables of ``docs/configs.md``, rendered from the schema's field metadata.

Only the text between the two marker comments (:data:`BEGIN`, :data:`END`) is
generated; the prose around it is written by hand. The file is written by
``python -m fibrejax.docgen`` (``--check``: exit status 1 if it is out of date), which
imports the registries whose names the "allowed" column lists (the jobs, the fibre
shapes: named by kind here, :class:`fibrejax.config.choices.RegisteredNames`) before it
renders the tables with :func:`rewrite`.
"""
from __future__ import annotations

import dataclasses
import os

from . import choices
from .fields import Meta, interval, kind_of, meta_of
from .schema import SECTIONS, DemSection, DragSection

BEGIN = "<!-- BEGIN GENERATED: key tables (python -m fibrejax.docgen) -->"
END = "<!-- END GENERATED: key tables -->"
DOC = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))),
                   "docs", "configs.md")
HEADER = "| key | type | default | unit | allowed | meaning |\n|---|---|---|---|---|---|"


def fmt_number(v) -> str:
    """A number as the tables show it: ``500``, ``0.0163``, ``4.4e9``, ``1.81e-5``."""
    if isinstance(v, int):
        return str(v)
    text = f"{v:.6g}"
    if "e" in text:
        mantissa, exponent = text.split("e")
        text = f"{mantissa}e{int(exponent)}"
    return text


def fmt_value(v) -> str:
    """A default value in TOML-like syntax."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, tuple):
        return "[" + ", ".join(fmt_value(x) if isinstance(x, str) else fmt_number(x)
                               for x in v) + "]"
    return fmt_number(v)


def allowed(kind: str, meta: Meta) -> str:
    """The "allowed" column: range, count of list entries, or choices."""
    if kind == "bool":
        return "true / false"
    if kind == "string":
        c = meta.allowed_choices()
        return " / ".join(f'`"{x}"`' for x in c) if c else "any text"
    if kind == "list":
        count = str(meta.length) if meta.length else "zero or more" if meta.empty else "one or more"
        return f"{count} entries in {interval(meta)}"
    if kind == "names":
        c = meta.allowed_choices()
        return ("distinct names of " + " / ".join(f'`"{x}"`' for x in c) if c
                else "distinct names")
    if kind == "table":
        return "numbers named by the law's constants"
    return interval(meta)


def _row(section: str, field: dataclasses.Field) -> str:
    meta, kind = meta_of(field), kind_of(field).name
    if kind == "table":
        default = "{ " + ", ".join(f"{k} = {fmt_number(x)}" for k, x in field.default) + " }" \
            if field.default else "{}"
    else:
        default = fmt_value(field.default)
    cells = [f"`{section}.{field.name}`", kind, default, meta.unit or "-", allowed(kind, meta),
             meta.doc]
    return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"


def constants_table(law_key: str, names, constants_of) -> str:
    """One row per constant of every law ``names()`` lists (the law named by ``law_key``):
    default, unit, range, doc (``constants_of(law)``: its Params metadata)."""
    rows = [f"| law (`{law_key}`) | constant | default | unit | allowed | meaning |",
            "|---|---|---|---|---|---|"]
    for law in names():
        for name, c in constants_of(law).items():
            lo, hi = c["range"]
            rows.append(f'| `"{law}"` | `{name}` | {fmt_number(c["default"])} | {c["unit"]} | '
                        f'[{fmt_number(lo)}, {fmt_number(hi)}] | {c["doc"]} |')
    return "\n".join(rows)


def drag_constants_table() -> str:
    """One row per constant of every drag law (``drag.constants``): default, unit, range, doc."""
    return constants_table("drag.law", choices.drag_laws, choices.drag_law_constants)


def contact_constants_tables() -> str:
    """The constants of every contact law (``dem.normal_constants``,
    ``dem.tangential_constants``), and the laws that have none of their own."""
    parts = []
    for key, (law_key, what, names, constants_of) in choices.CONTACT_CONSTANTS.items():
        none = [f'`"{law}"`' for law in names() if not constants_of(law)]
        text = (f"Constants of each {what}, the names `{key}` accepts (those of the law's "
                "parameter pytree)")
        if none:
            text += f"; {', '.join(none)} " + ("has none of its own" if len(none) == 1
                                                else "have none of their own")
        table = constants_table(law_key, names, constants_of)
        parts.append(text + ":\n\n" + table if table.count("\n") > 1 else text + ".")
    return "\n\n".join(parts)


def key_tables() -> str:
    """Markdown of every section's key table (and the laws' constants)."""
    parts = []
    for name, cls in SECTIONS.items():
        rows = "\n".join(_row(name, f) for f in dataclasses.fields(cls))
        parts.append(f"### [{name}]\n\n{HEADER}\n{rows}")
        if cls is DemSection:
            parts.append(contact_constants_tables())
        if cls is DragSection:
            parts.append("Constants of each drag law, the names `drag.constants` accepts "
                         "(those of the law's parameter pytree):\n\n" + drag_constants_table())
    return "\n\n".join(parts)


def rewrite(text: str) -> str:
    """``text`` with the part between the markers replaced by :func:`key_tables`."""
    if BEGIN not in text or END not in text:
        raise ValueError(f"docs/configs.md lacks the markers {BEGIN!r} ... {END!r}")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n\n{key_tables()}\n\n{END}{tail}"
