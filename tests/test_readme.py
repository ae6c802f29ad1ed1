"""The front door: README.md's Python example runs and gives the leapfrog's exact free fall;
the README shows the commands CI runs, links pages that exist, indexes every page of docs/,
and holds no measured figures (they live in docs/ and benchmarks/README.md); the file map of
docs/architecture.md and the grid docs/quickstart.md states are the code's."""
import dataclasses
import math
import os
import re

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Pages the README links that are still being written; remove a name here once its file is
# in the tree (the test then checks it like any other link).
PENDING: set = set()


def _read(*parts):
    with open(os.path.join(ROOT, *parts), encoding="utf-8") as f:
        return f.read()


def _python_blocks(text):
    return re.findall(r"^```python\n(.*?)^```", text, flags=re.M | re.S)


def test_readme_example_runs_and_falls_freely(monkeypatch):
    blocks = _python_blocks(_read("README.md"))
    assert len(blocks) == 1
    assert len(blocks[0].strip().splitlines()) <= 12
    monkeypatch.chdir(ROOT)                  # the example names configs/ relative to the repo
    ns = {}
    exec(compile(blocks[0], "README.md", "exec"), ns)   # prints its records
    scene, res = ns["scene"], ns["res"]
    height, walls = np.asarray(res.records["height"]), np.asarray(res.records["walls"])
    assert height.shape == (10,) and walls.shape == (10, 2, 3) and res.steps == 500
    # The fibres start at rest, apart, above the floor: for these 500 steps nothing touches,
    # so every sphere falls freely and the leapfrog (kick, then drift) is exact:
    # y_N = y_0 - g dt^2 N (N + 1) / 2, and eq 4.1's H = 2 mean(y) falls by twice that.
    x0 = np.asarray(scene.state.spheres.x)
    g, dt = -float(scene.params.gravity[1]), float(scene.dt)
    N = 50 * np.arange(1, 11)
    want = 2.0 * x0[..., 1].mean() - g * dt**2 * N * (N + 1)
    np.testing.assert_allclose(height, want, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(walls, 0.0)


def test_readme_shows_the_commands_ci_runs():
    text = _read("README.md")
    ci = _read(".ci", "run")
    for command in (".venv/bin/python -m pytest -q -n auto", ".venv/bin/python -m pytest -q -m slow"):
        assert command in ci
        assert f"`{command}`" in text or f"\n{command}\n" in text
    assert ("bash scripts/setup.sh && .venv/bin/fibrejax run configs/quickstart.toml "
            "--out runs/quickstart") in text


def test_readme_is_short_and_holds_no_measurements():
    text = _read("README.md")
    assert 100 <= len(text.splitlines()) <= 130
    # measured figures (percentages, standard errors, timings) are linked, not copied
    assert "%" not in text
    assert not re.search(r"\bz[- ]scores?\b|standard errors?|\d+(\.\d+)? ?(ms|min|h)\b|\d+x\b",
                         text)


def _linked_paths(text):
    found = set(re.findall(r"\]\(([^)#\s]+)\)", text))
    found |= set(re.findall(r"`((?:docs|configs|tests|benchmarks|notebooks|scripts|fibrejax)"
                            r"/[A-Za-z0-9_./-]*)`", text))
    return {p for p in found if not p.startswith("http")}


def test_readme_links_resolve():
    paths = _linked_paths(_read("README.md"))
    assert len(paths) > 20
    missing = [p for p in sorted(paths)
               if not os.path.exists(os.path.join(ROOT, p)) and p not in PENDING]
    assert not missing, f"README.md links what does not exist: {missing}"


def test_readme_indexes_every_doc_page():
    text = _read("README.md")
    index = text.split("\n## Documentation\n", 1)[1]
    listed = re.findall(r"^- \[(docs/[a-z_]+\.md)\]\(\1\): \S", index, flags=re.M)
    pages = sorted(f"docs/{n}" for n in os.listdir(os.path.join(ROOT, "docs"))
                   if n.endswith(".md"))
    unlisted = sorted(set(pages) - set(listed))
    assert not unlisted, f"docs/ pages missing from the README's index: {unlisted}"
    assert len(listed) == len(set(listed))


def _architecture_files():
    """Paths named in the code block of docs/architecture.md's "## Files" section: each
    line's first name is a file or folder under the current folder (by indentation), and
    the .py names of its description lie in that folder too."""
    text = _read("docs", "architecture.md").split("\n## Files\n", 1)[1]
    block = text.split("```\n", 2)[1]
    stack, paths, here = [], [], None
    for line in block.splitlines():
        m = re.match(r"^( *)([A-Za-z0-9_.]+/?)( |$)", line)
        if m and len(m.group(1)) % 2 == 0 and len(m.group(1)) <= 2 * len(stack):
            depth = len(m.group(1)) // 2
            del stack[depth:]
            name = m.group(2)
            path = "/".join(stack + [name.rstrip("/")])
            paths.append(path)
            if name.endswith("/"):
                stack.append(name.rstrip("/"))
                here = path
            else:
                here = "/".join(stack)
            rest = line[m.end():]
        else:
            rest = line
        if here is not None and here.startswith("fibrejax"):
            paths += [f"{here}/{n}" for n in re.findall(r"\b([a-z0-9_]+\.py)\b", rest)]
    return paths


def test_architecture_file_map_names_files_that_exist():
    paths = _architecture_files()
    assert "fibrejax/dem/contact.py" in paths and "fibrejax/io/results.py" in paths
    assert len(paths) > 50
    missing = [p for p in paths if not os.path.exists(os.path.join(ROOT, p))]
    assert not missing, f"docs/architecture.md names files that do not exist: {missing}"


def test_quickstart_grid_is_the_configs():
    from fibrejax import config
    from fibrejax.scene.sizes import grid_shape, sphere_diameter

    cfg = config.load(os.path.join(ROOT, "configs", "quickstart.toml"))
    cells = grid_shape(cfg, sphere_diameter(cfg))
    shown = " × ".join(str(c) for c in cells)
    assert cells == (7, 19, 4)
    assert f"The gas grid is {shown} cells" in " ".join(_read("docs", "quickstart.md").split())


def test_readme_preset_table_is_the_presets():
    from fibrejax import config
    from fibrejax.config.presets import PAPER, PRESETS

    text = _read("README.md")
    rows = dict(re.findall(r"^\| `([a-z]+)` \| ([^|]+) \|", text, flags=re.M))
    assert set(rows) == set(PRESETS)
    def named(value, row):                       # 4.4e7, 0.5, "float64" as written there
        if isinstance(value, str):
            return value in row
        return any(math.isclose(float(n), value) for n in re.findall(r"\d+(?:\.\d+)?(?:e\d+)?", row))
    assert "float64" in rows["paper"] and "0.4 of the critical step" in rows["paper"]
    for name, knobs in PRESETS.items():
        for key, value in knobs.items():
            if value != PAPER[key]:             # what the preset changes is in its row
                assert named(value, rows[name]), (name, key, value)
    # "without a preset ... the paper's settings, but in float32"
    defaults = {f"{s}.{f.name}": f.default for s, cls in config.SECTIONS.items()
                for f in dataclasses.fields(cls)}
    differ = {k for k, v in PAPER.items() if defaults[k] != v}
    assert differ == {"fidelity.precision"} and defaults["fidelity.precision"] == "float32"
    assert "the paper's settings, but in float32" in " ".join(text.split())
