"""Writes the generated part of the docs: the key tables of ``docs/configs.md``.

    python -m fibrejax.docgen           # rewrite the tables in docs/configs.md
    python -m fibrejax.docgen --check   # exit status 1 if they are out of date

The tables are rendered by :mod:`fibrejax.config.docs` from the schema's field metadata;
the "allowed" column of a key that names a registered part lists its registry's names, so
this module, above the config, imports the registries first (the config imports none:
fibrejax.config.choices names them by kind).
"""
from __future__ import annotations

import argparse
import sys

from . import jobs  # noqa: F401  (the registry of jobs: scene.job)
from .config.docs import BEGIN, DOC, END, rewrite
from .scene import shapes  # noqa: F401  (the registry of fibre shapes: fibres.shape)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--check", action="store_true", help="only check; exit 1 if out of date")
    p.add_argument("--path", default=DOC, help="the Markdown file (default docs/configs.md)")
    args = p.parse_args(argv)
    with open(args.path, encoding="utf-8") as f:
        text = f.read()
    new = rewrite(text)
    if args.check:
        if new != text:
            print(f"{args.path} is out of date: run python -m fibrejax.docgen")
            return 1
        return 0
    if new != text:
        with open(args.path, "w", encoding="utf-8") as f:
            f.write(new)
        print(f"rewrote the key tables of {args.path}")
    return 0


__all__ = ["BEGIN", "END", "DOC", "main", "rewrite"]

if __name__ == "__main__":
    sys.exit(main())
