"""The layers of fibrejax: the package-level import graph (from the source, by ast) has no
cycle, the engine imports nothing of the layers above it, and the command line refuses bad
input before it imports the engine."""
import ast
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PKG = os.path.join(ROOT, "fibrejax")
QUICK = os.path.join(ROOT, "configs", "quickstart.toml")

ENGINE = ("dem", "cfd", "coupling")
ABOVE_ENGINE = ("jobs", "runner", "io", "studies", "cli", "plots")
"""The engine knows nothing of jobs, files or the screen: it imports none of these."""

def _module_name(path: str) -> str:
    rel = os.path.relpath(path, ROOT)[:-3].replace(os.sep, ".")
    return rel[: -len(".__init__")] if rel.endswith(".__init__") else rel


def _is_module(name: str) -> bool:
    base = os.path.join(ROOT, *name.split("."))
    return os.path.isfile(base + ".py") or os.path.isfile(os.path.join(base, "__init__.py"))


def imports() -> list[tuple[str, str, bool]]:
    """(importing module, imported fibrejax module, at import time?) of every import
    statement in fibrejax/, those inside functions too (``from . import x`` of a submodule
    x is an import of x; of a name, of the package)."""
    out = []
    for folder, _, files in os.walk(PKG):
        for fname in sorted(f for f in files if f.endswith(".py")):
            path = os.path.join(folder, fname)
            module = _module_name(path)
            package = module if fname == "__init__.py" else module.rpartition(".")[0]
            tree = ast.parse(open(path, encoding="utf-8").read(), path)
            top = {id(node) for node in tree.body}
            for node in ast.walk(tree):
                if isinstance(node, ast.Import):
                    targets = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom):
                    if node.level:
                        parts = package.split(".")
                        parts = parts[: len(parts) - node.level + 1]
                        base = ".".join(parts + ([node.module] if node.module else []))
                    else:
                        base = node.module or ""
                    targets = [f"{base}.{a.name}" if _is_module(f"{base}.{a.name}") else base
                               for a in node.names]
                else:
                    continue
                out += [(module, t, id(node) in top) for t in targets
                        if t == "fibrejax" or t.startswith("fibrejax.")]
    return out


def layer(module: str) -> str:
    """The package-level node of a module: its subpackage or top-level module under
    fibrejax (``fibrejax.dem.contact`` -> ``dem``, ``fibrejax.cli`` -> ``cli``)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "fibrejax"


def graph(edges) -> dict[str, set[str]]:
    g: dict[str, set[str]] = {}
    for a, b in edges:
        if layer(a) != layer(b):
            g.setdefault(layer(a), set()).add(layer(b))
    return g


def cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(g.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(set(g) | {w for ws in g.values() for w in ws}):
        if v not in index:
            visit(v)
    return out


def test_the_graph_is_read_from_the_source():
    # the reader sees what is there: known edges of both kinds, relative and absolute
    edges = imports()
    assert ("fibrejax.scene.names", "fibrejax.config", True) in edges
    assert ("fibrejax.cli", "fibrejax.jobs", False) in edges      # inside a function
    assert ("fibrejax.dem.contact", "fibrejax.registry", True) not in edges  # via tangential
    g = graph((a, b) for a, b, _ in edges)
    assert {"config", "errors"} <= g["scene"] and "dem" in g["coupling"]
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_cycle_between_packages_at_import_time():
    # what a module imports when it is imported: a cycle here is an ImportError waiting for
    # the next reordering
    g = graph((a, b) for a, b, top in imports() if top)
    assert cycles(g) == [], cycles(g)


def test_no_cycle_between_packages():
    # every import, those inside functions too: the config names the registries above it
    # by kind (fibrejax.config.choices.RegisteredNames), the docs generator is
    # fibrejax.docgen, the deposition's stiffening schedule is the scene's
    # (fibrejax.scene.stiffening), and the jobs draw and summarize through plots, which
    # imports no job (the dispatch by the file's job is fibrejax.jobs.plot_results)
    g = graph((a, b) for a, b, _ in imports())
    assert cycles(g) == [], cycles(g)


def test_the_engine_imports_nothing_above_it():
    bad = sorted((a, b) for a, b, _ in imports()
                 if layer(a) in ENGINE and layer(b) in ABOVE_ENGINE)
    assert bad == [], bad


def _cli_modules(*argv):
    """(exit status, stderr, the heavy modules loaded) of ``fibrejax ARGV`` in a fresh
    process: JAX, h5py, numpy and the fibrejax packages of the engine and above."""
    code = ("import sys\nfrom fibrejax.cli import main\nrc = main(sys.argv[1:])\n"
            "print(rc, sorted({m.split('.')[0] if not m.startswith('fibrejax') else "
            "'.'.join(m.split('.')[:2]) for m in sys.modules if m.split('.')[0] in "
            "('jax', 'h5py', 'numpy') or m.startswith(('fibrejax.dem', 'fibrejax.cfd', "
            "'fibrejax.coupling', 'fibrejax.jobs', 'fibrejax.runner', 'fibrejax.io', "
            "'fibrejax.studies', 'fibrejax.plots'))}))")
    env = {k: v for k, v in os.environ.items() if k != "FIBREJAX_PRECISION"}
    r = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True,
                       cwd=ROOT, env=env, timeout=300)
    rc, _, loaded = r.stdout.strip().partition(" ")
    return int(rc), r.stderr, loaded


def test_the_command_line_refuses_a_bad_value_before_it_imports_jax_or_the_engine(tmp_path):
    # cli.py's order: the config's checks (form, ranges) import nothing heavy; the memory
    # estimate imports no job, gas solver, coupling, file code or h5py (it needs the DEM's
    # parameter pytree, fibrejax.dem.params: JAX, and the DEM's model registries)
    out = str(tmp_path / "out")
    rc, err, loaded = _cli_modules("run", QUICK, "--set", "material.E_b=-1", "--out", out)
    assert rc == 2 and err.startswith("fibrejax: config error: material.E_b:"), err
    assert loaded == "[]", loaded
    rc, err, loaded = _cli_modules("run", QUICK, "--set", "fibres.n_fibres=100000000", "--set",
                                   "domain.size=[10, 10, 10]", "--out", out)
    assert rc == 2 and "GiB of memory" in err, err
    assert set(eval(loaded)) <= {"jax", "numpy", "fibrejax.dem"}, loaded
    assert not os.path.exists(out)
