"""The package's surface: ``import fibrejax`` offers the few things a user needs (and every
name README.md and notebooks/ import stays importable), lazily; no top-level function or
class is left that nothing uses."""
import ast
import glob
import importlib
import json
import os
import re
import subprocess
import sys

import pytest

import fibrejax

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _read(path):
    with open(os.path.join(ROOT, path), encoding="utf-8") as f:
        return f.read()


def test_every_exported_name_resolves():
    assert {"config", "build_scene", "DEMProgram", "SaveAt", "advance", "observers", "run_job",
            "read_results", "set_precision", "__version__"} <= set(fibrejax.__all__)
    for name in fibrejax.__all__:
        assert getattr(fibrejax, name) is not None, name
        assert name in dir(fibrejax)
    assert fibrejax.build_scene is importlib.import_module("fibrejax.scene.build").build_scene
    assert fibrejax.config is importlib.import_module("fibrejax.config")
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        fibrejax.nope


def test_the_docstring_example_uses_exported_names():
    used = set(re.findall(r"\bfj\.([A-Za-z_]\w*)", fibrejax.__doc__))
    assert len(used) >= 6 and used <= set(fibrejax.__all__), used - set(fibrejax.__all__)


def _code_of_notebooks():
    for path in sorted(glob.glob(os.path.join(ROOT, "notebooks", "*.ipynb"))):
        with open(path, encoding="utf-8") as f:
            for cell in json.load(f)["cells"]:
                if cell["cell_type"] == "code":
                    yield os.path.basename(path), "".join(cell["source"])


def _imports(code):
    """(module, name) of every ``from fibrejax... import name`` of ``code``."""
    for m in re.finditer(r"^\s*from (fibrejax[\w.]*) import ([\w, ]+)$", code, flags=re.M):
        for name in m.group(2).split(","):
            yield m.group(1), name.strip()


def test_what_the_readme_and_the_notebooks_import_is_importable():
    blocks = re.findall(r"^```python\n(.*?)^```", _read("README.md"), flags=re.M | re.S)
    sources = [("README.md", b) for b in blocks] + list(_code_of_notebooks())
    found = [(where, mod, name) for where, code in sources for mod, name in _imports(code)]
    assert len(found) >= 10
    for where, mod, name in found:
        module = importlib.import_module(mod)
        if not hasattr(module, name):
            importlib.import_module(f"{mod}.{name}")        # a submodule


def test_import_fibrejax_is_cheap():
    # the curated names are imported when first used: the command line's start and
    # `import fibrejax` load no job, no scene and no plotting
    code = ("import sys, fibrejax; print(sorted(m for m in sys.modules if m.startswith("
            "('fibrejax.jobs', 'fibrejax.scene', 'fibrejax.runner', 'matplotlib', "
            "'h5py'))))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]", r.stdout


def _top_level_definitions():
    for path in sorted(glob.glob(os.path.join(ROOT, "fibrejax", "**", "*.py"), recursive=True)):
        tree = ast.parse(_read(path))
        for node in tree.body:
            if isinstance(node, (ast.FunctionDef, ast.ClassDef)) and not node.decorator_list:
                yield path, node.name
            elif isinstance(node, ast.Assign):
                for t in node.targets:
                    if isinstance(t, ast.Name):
                        yield path, t.id


def test_no_top_level_name_is_unused():
    # a function, class or constant at the top of a module is used in code (fibrejax/,
    # tests/, benchmarks/, notebooks/) or named in the docs; otherwise it is dead
    files = [p for d in ("fibrejax", "tests", "benchmarks", "docs", "notebooks")
             for p in glob.glob(os.path.join(ROOT, d, "**", "*"), recursive=True)
             if p.endswith((".py", ".md", ".ipynb"))] + [os.path.join(ROOT, "README.md")]
    texts = {p: _read(p) for p in files}
    used = set()
    for p, text in texts.items():
        if p.endswith(".py"):
            for node in ast.walk(ast.parse(text)):
                if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Load):
                    used.add(node.id)
                elif isinstance(node, ast.Attribute):
                    used.add(node.attr)
    dead = []
    for path, name in _top_level_definitions():
        if name.startswith("__") or name in used:
            continue
        word = re.compile(rf"\b{re.escape(name)}\b")
        if not any(word.search(t) for p, t in texts.items() if p != path):
            dead.append(f"{os.path.relpath(path, ROOT)}: {name}")
    assert not dead, f"never used: {dead}"
