"""Scene configs and reference docs: every shipped config validates and builds its static
checks; the paper's sixteen cases match Table 1 of the seed paper, typed in below from
the paper (not from the files); docs/configs.md, docs/model.md and the maps of
docs/calibration.md and docs/accuracy.md stay true to the code, and every doc page's
`fibrejax.x` names, module tables and signature blocks and every package's docstring name
what exists.
"""
import dataclasses
import glob
import importlib
import math
import os
import re

import pytest

from fibrejax import config
from fibrejax import docgen as config_docs
from fibrejax.config.fields import kind_of
from fibrejax.scene.build import check_scene, sphere_diameter

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIGS = sorted(glob.glob(os.path.join(ROOT, "configs", "*.toml"))
                 + glob.glob(os.path.join(ROOT, "configs", "paper", "case*.toml")))
# configs/paper/study.toml is a study file (fibrejax.studies.spec), not a scene config:
# tests/test_study.py reads it

# Seed paper, Table 1 (section 3): case -> (AR, "diameter", "length" as printed (mm),
# number of fibres, bond bending modulus E_b (Pa, None = N/A), l x b x h (mm)).
TABLE_1 = {
    1: (1, "3.969", "3.969", 864, None, (60, 24, 150)),
    2: (3, "2.752", "8.256", 864, 4.4e9, (60, 24, 150)),
    3: (4, "2.5", "10", 864, 4.4e9, (60, 24, 150)),
    4: (1, "3.969", "3.969", 1728, None, (60, 24, 150)),
    5: (4, "2.5", "10", 1728, 4.4e9, (60, 48, 150)),
    6: (1, "3.969", "3.969", 1728, None, (120, 24, 150)),
    7: (2, "3.15", "6.3", 1728, 4.4e9, (120, 24, 150)),
    8: (3, "2.752", "8.256", 1728, 4.4e9, (120, 24, 150)),
    9: (4, "2.5", "10", 1728, 4.4e9, (120, 24, 150)),
    10: (6, "2.184", "13.1", 1728, 4.4e9, (120, 24, 150)),
    11: (6, "2.184", "13.1", 1728, 4.4e8, (120, 24, 150)),
    12: (6, "2.184", "13.1", 1728, 4.4e7, (120, 24, 150)),
    13: (6, "2.184", "13.1", 1728, 4.4e6, (120, 24, 150)),
    14: (6, "2.184", "13.1", 1728, 4.4e4, (120, 24, 150)),
    15: (6, "2.184", "13.1", 1728, 4.4e3, (120, 24, 150)),
    16: (6, "2.184", "13.1", 1728, 4.4e2, (120, 24, 150)),
}
# Section 3: rho_f, mu_f, E_c, beta_c (e_eff = 0.95), beta_b (e_b = 0.9), rho_g.
PAPER_MATERIAL = dict(rho=500.0, mu=0.485, E_c=4.4e9, beta_c=1.63e-2, beta_b=3.35e-2)
PAPER_RHO_G = 1.204


def _half_ulp(printed: str) -> float:
    """Half a unit of the last printed digit: the rounding error of a printed number."""
    decimals = len(printed.split(".")[1]) if "." in printed else 0
    return 0.5 * 10.0 ** (-decimals)


def _paper(case):
    return config.load(os.path.join(ROOT, "configs", "paper", f"case{case:02d}.toml"))


@pytest.mark.parametrize("path", CONFIGS, ids=[os.path.relpath(p, ROOT) for p in CONFIGS])
def test_every_config_validates_and_passes_static_checks(path):
    cfg = config.load(path)
    check_scene(cfg)  # raises ConfigError on a bed that does not fit or a step above the limit
    if cfg.gas.enabled:
        from fibrejax.scene.gas import grid_from_config

        d = sphere_diameter(cfg)
        grid = grid_from_config(cfg, d)  # raises ConfigError on cells smaller than a sphere
        # section 2.2: cells larger than a sphere, and (the point of the paper's scheme)
        # smaller than a fibre where the fibre is longer than two spheres
        h = [L / n for L, n in zip(cfg.domain.size, grid.shape)]
        assert min(h) >= d
        if cfg.fibres.spheres_per_fibre >= 3:
            assert max(h) < cfg.fibres.spheres_per_fibre * d
    # the stored TOML round-trips to the same validated config
    assert config.loads(config.to_toml(cfg)) == cfg


def test_all_sixteen_paper_cases_exist():
    found = sorted(os.path.basename(p) for p in glob.glob(os.path.join(ROOT, "configs", "paper", "*.toml")))
    assert found == [f"case{c:02d}.toml" for c in range(1, 17)] + ["study.toml"]


@pytest.mark.parametrize("case", sorted(TABLE_1))
def test_paper_case_matches_table_1(case):
    ar, diam, length, n_f, E_b, (l, b, h) = TABLE_1[case]
    cfg = _paper(case)
    f = cfg.fibres
    assert f.spheres_per_fibre == ar
    assert f.n_fibres == n_f
    assert cfg.scene.name == f"case{case:02d}"
    # same volume for every AR: d_eq = 3.969 mm (the AR = 1 diameter); d_s = d_eq / n^(1/3)
    # must reproduce Table 1's printed diameter and length to their last printed digit
    d_s = sphere_diameter(cfg) * 1e3
    assert abs(d_s - float(diam)) <= _half_ulp(diam), (d_s, diam)
    assert abs(ar * d_s - float(length)) <= _half_ulp(length), (ar * d_s, length)
    assert f.d_eq == pytest.approx(3.969e-3, rel=1e-12)
    if E_b is not None:
        assert cfg.material.E_b == pytest.approx(E_b, rel=1e-12)
    # paper l x b x h with h vertical -> our (x, y, z) = (l, h, b), y vertical
    assert cfg.domain.size == pytest.approx((l * 1e-3, h * 1e-3, b * 1e-3), rel=1e-12)
    assert cfg.domain.insert_height == 0.0  # "throughout the computational domain"
    assert cfg.domain.gravity == pytest.approx(9.81, rel=1e-12)
    for key, value in PAPER_MATERIAL.items():
        assert getattr(cfg.material, key) == pytest.approx(value, rel=1e-12), key
    assert cfg.gas.enabled is True
    assert cfg.gas.rho_g == pytest.approx(PAPER_RHO_G, rel=1e-12)
    assert cfg.drag.law == "di_felice"  # eqs 2.17-2.20
    assert cfg.drag.constants == ()     # with the paper's (Di Felice's) constants
    # the fidelity knobs come from the paper preset (tests/test_knob_sources.py)
    assert cfg.fidelity.preset == "paper" and cfg.fidelity.precision == "float64"


def test_paper_damping_coefficients_follow_restitution():
    # section 3: beta = -ln e / sqrt(pi^2 + ln^2 e), e_eff = 0.95 -> beta_c, e_b = 0.9 -> beta_b;
    # the paper prints 3 significant digits, so they agree to half a unit of the 3rd digit
    for e, key in ((0.95, "beta_c"), (0.9, "beta_b")):
        beta = -math.log(e) / math.sqrt(math.pi ** 2 + math.log(e) ** 2)
        for case in TABLE_1:
            assert abs(getattr(_paper(case).material, key) - beta) <= 0.5e-4, (case, key, beta)


def test_gas_properties_are_air_at_20_C():
    # rho_g: ideal gas at the paper's p = 1.01325e5 Pa, T = 293.15 K, R_air = 287.05 J/(kg K);
    # mu_g (not in the paper): Sutherland's law for air (mu_0 = 1.716e-5 Pa s at 273.15 K,
    # S = 110.4 K). Both are correlations good to ~0.5 %; tolerance 1 %.
    T = 293.15
    rho = 1.01325e5 / (287.05 * T)
    mu = 1.716e-5 * (T / 273.15) ** 1.5 * (273.15 + 110.4) / (T + 110.4)
    for case in TABLE_1:
        g = _paper(case).gas
        assert g.rho_g == pytest.approx(rho, rel=1e-2)
        assert g.mu_g == pytest.approx(mu, rel=1e-2)


# U_mf bounds (m/s) read from the paper for each case, see the comments of the configs:
#  AR 3: U = 1.4 m/s is U/U_mf = 1.22 (fig 8) -> 1.15; AR 6 stiff: 1.7 / 1.172 and 1.9 / 1.31 -> 1.45,
#  the same for E_b >= 4.4e6 (fig 16b); AR 2 the smallest (fig 7b) and above 1.0 m/s (section 4.3);
#  AR 4 between AR 3 and AR 6; spheres between AR 3 and AR 4 in the paper (fig 7a) but an Ergun
#  balance gives ~0.62-0.83 m/s; flexible AR 6 below 1.45 and above 1.0 m/s (fig 17a).
def _umf_bounds(ar, E_b):
    if ar == 1:
        return 0.6, 1.5
    if ar == 2:
        return 1.0, 1.15
    if ar == 3:
        return 1.4 / 1.22 * 0.97, 1.4 / 1.22 * 1.03  # +-3 %: the ratio is printed to 3 digits
    if ar == 4:
        return 1.15, 1.45
    if E_b >= 4.4e6:
        return 1.7 / 1.172 * 0.99, 1.9 / 1.31 * 1.01
    return 1.0, 1.45


@pytest.mark.parametrize("case", sorted(TABLE_1))
def test_velocity_protocol_brackets_umf_and_averages_five_periods(case):
    ar, _, _, _, E_b, _ = TABLE_1[case]
    p = _paper(case).protocol
    U = p.velocities
    assert list(U) == sorted(U) and len(set(U)) == len(U)
    lo, hi = _umf_bounds(ar, E_b or 4.4e9)
    # a packed branch to fit (>= 3 points below U_mf) and a plateau (>= 5 points above)
    assert sum(u < lo for u in U) >= 3, (case, lo)
    assert sum(u > hi for u in U) >= 5, (case, hi)
    # the paper averages over at least five bed-height periods (section 4.4);
    # T = 0.13 s for spheres, 0.4 s for AR = 6 (fig 11): 0.4 s bounds the fibres
    period = 0.13 if ar == 1 else 0.4
    assert p.average_time >= 5 * period - 1e-12
    assert p.average_time < p.hold_time  # a transient is discarded at each U
    assert p.mode == "ascending"


# --------------------------------------------------------------------------- docs

def _doc(name):
    with open(os.path.join(ROOT, "docs", name), encoding="utf-8") as f:
        return f.read()


def test_configs_doc_key_tables_are_generated_from_the_schema():
    # the tables between the markers are what python -m fibrejax.docgen writes
    text = _doc("configs.md")
    assert config_docs.BEGIN in text and config_docs.END in text
    assert config_docs.rewrite(text) == text, \
        "docs/configs.md is out of date: run python -m fibrejax.docgen"


def _schema_keys():
    return {f"{s}.{f.name}": f for s, cls in config.SECTIONS.items()
            for f in dataclasses.fields(cls)}


def test_configs_doc_names_only_keys_that_exist():
    # the hand-written prose names no key that does not exist
    text = _doc("configs.md")
    known = _schema_keys()
    named = set(re.findall(r"`([a-z_]+\.[A-Za-z0-9_]+)`", text))
    stale = sorted(n for n in named if n.split(".")[0] in config.SECTIONS and n not in known)
    assert not stale, f"docs/configs.md names keys that are not in the schema: {stale}"


def test_configs_doc_defaults_match_schema():
    # every row of the "## Keys" tables is | `section.key` | type | default | unit | range | doc |
    text = _doc("configs.md")
    text = text.split("\n## Keys", 1)[1].split("\n## ", 1)[0]
    rows = re.findall(r"^\| `([a-z_]+)\.([A-Za-z0-9_]+)` \| [^|]+ \| ([^|]+) \|", text, flags=re.M)
    keys = _schema_keys()
    assert len(rows) == len(keys)
    for section, name, shown in rows:
        default = keys[f"{section}.{name}"].default
        shown = shown.strip().strip("`")
        if isinstance(default, bool):
            assert shown == str(default).lower(), (section, name)
        elif isinstance(default, str):
            assert shown.strip('"') == default, (section, name)
        elif kind_of(keys[f"{section}.{name}"]).name == "table":
            assert shown == "{}" and default == (), (section, name)
        elif kind_of(keys[f"{section}.{name}"]).name == "names":
            entries = shown.strip("[]")
            got = [v.strip().strip('"') for v in entries.split(",")] if entries else []
            assert got == list(default), (section, name)
        elif isinstance(default, tuple):
            entries = shown.strip("[]")
            got = [float(v) for v in entries.split(",")] if entries else []
            assert got == [float(v) for v in default], (section, name)
        else:
            assert float(shown) == pytest.approx(float(default), rel=1e-12), (section, name)


def test_configs_doc_quickstart_table_matches_the_files():
    # the "quickstart vs case 9" table quotes TOML values; they must be the files' values
    import tomllib

    text = _doc("configs.md").split("## What the quickstart changes from the paper", 1)[1]
    rows = re.findall(r"^\| `([a-z_]+)\.([A-Za-z0-9_]+)` \| ([^|]+) \| ([^|]+) \|", text, flags=re.M)
    assert len(rows) >= 6
    quick = config.load(os.path.join(ROOT, "configs", "quickstart.toml"))
    case9 = _paper(9)
    for section, name, q, p in rows:
        for cfg, shown, label in ((quick, q, "quickstart"), (case9, p, "case09")):
            value = tomllib.loads(f"v = {shown.strip()}")["v"]
            parsed = getattr(config.from_dict({section: {name: value}}), section)
            assert getattr(parsed, name) == getattr(getattr(cfg, section), name), \
                (label, section, name, shown)


MODEL_REF = re.compile(r"`(fibrejax(?:\.[A-Za-z_][A-Za-z0-9_]*)+)`")
TEST_REF = re.compile(r"`(tests/test_[a-z0-9_]+\.py)::([A-Za-z0-9_]+)`")
DOC_PAGES = sorted(n for n in os.listdir(os.path.join(ROOT, "docs")) if n.endswith(".md"))
# pages whose tables name many functions: fewer would mean a table was lost
AT_LEAST = {"model.md": 40, "calibration.md": 10, "output.md": 10}
PACKAGES = sorted(glob.glob(os.path.join(ROOT, "fibrejax", "**", "__init__.py"), recursive=True))


def _resolve(ref: str) -> bool:
    """Whether the dotted name ``ref`` (fibrejax.pkg.module.attr...) exists: the longest
    importable module prefix, then attributes."""
    parts = ref.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
            break
        except ImportError:
            continue
    try:
        for attr in parts[i:]:
            obj = getattr(obj, attr)
    except AttributeError:
        return False
    return True


def _module_tables(text: str):
    """(package, file, names) of every row ``| `file.py` | ... |`` or ``| `folder/` | ... |``
    of a page's module tables (the package: the last heading's backticked ``fibrejax.X``),
    and of its signature blocks (a ``# fibrejax.X.Y`` line, then lines ``name(...``)."""
    package, module, fenced = None, None, False
    for line in text.splitlines():
        if line.startswith("```"):
            fenced, module = not fenced, None
            continue
        if fenced:
            m = re.match(r"^# (fibrejax(?:\.\w+)+)\s*$", line)
            if m:
                module = m.group(1)
                continue
            m = re.match(r"^([a-z_][a-z0-9_]*)\(", line)
            if m and module:
                yield module, None, [m.group(1)]
            continue
        if line.startswith("#"):
            m = re.search(r"`(fibrejax(?:\.\w+)*)`", line)
            package = m.group(1) if m else package
            continue
        m = re.match(r"^\| `([a-z0-9_]+(?:\.py|/))` \|(.*)\|\s*$", line)
        if m and package:
            names = [n for n in re.findall(r"`([A-Za-z_][A-Za-z0-9_]*(?:\.py)?)(?:\([^`]*\))?`",
                                           m.group(2))]
            yield package, m.group(1), names


def _module_table_problems(text: str) -> list[str]:
    problems = []
    for package, file, names in _module_tables(text):
        if file is None:                      # a signature block: module.name
            problems += [f"{package}.{n}" for n in names if not _resolve(f"{package}.{n}")]
            continue
        folder = os.path.join(ROOT, *package.split("."))
        path = os.path.join(folder, file)
        if not os.path.exists(path):
            problems.append(f"{package.replace('.', '/')}/{file} (no such file)")
            continue
        if file.endswith("/"):
            here = path
            modules = [f"{package}.{file[:-1]}"] + [
                f"{package}.{file[:-1]}.{n[:-3]}" for n in os.listdir(path) if n.endswith(".py")]
        else:
            here = folder
            modules = [f"{package}.{file[:-3]}"]
        for n in names:
            if n.endswith(".py"):
                if not os.path.exists(os.path.join(here, n)):
                    problems.append(f"{file}: {n} (no such file)")
            elif not any(_resolve(f"{m}.{n}") for m in modules):
                problems.append(f"{file}: {n}")
    return problems


def _docstring_problems(path: str) -> list[str]:
    """What a package's docstring names that does not exist: ``fibrejax.x.y`` names, and
    the files (``name.py``) and folders (``name/``) it names in or below its package (or
    by a path from the repository's root)."""
    import ast
    with open(path, encoding="utf-8") as f:
        doc = ast.get_docstring(ast.parse(f.read())) or ""
    folder = os.path.dirname(path)
    problems = [r for r in sorted(set(re.findall(r"\bfibrejax(?:\.[A-Za-z_]\w*)+", doc)))
                if not _resolve(r)]
    for name in sorted(set(re.findall(r"(?<![\w./-])((?:[\w-]+/)*[a-z_0-9]+(?:\.py|/))(?![\w/])",
                                      doc))):
        candidates = [os.path.join(ROOT, name), os.path.join(folder, name),
                      os.path.join(os.path.dirname(folder), name)]
        if name.endswith(".py"):
            candidates += glob.glob(os.path.join(folder, "**", name), recursive=True)
        if not any(os.path.exists(c) for c in candidates):
            problems.append(name)
    return problems


def _path_exists(path: str) -> bool:
    """A path named from the repository's root; ``NN`` stands for any two digits."""
    return bool(glob.glob(os.path.join(ROOT, path.replace("NN", "[0-9][0-9]"))))


@pytest.mark.parametrize("doc", DOC_PAGES + ["../README.md"])
def test_every_doc_names_what_exists(doc):
    # every page: the `fibrejax.x.y` names, the files it names from the repository's root,
    # and its module tables (`| `file.py` | `name`, ... |` under a heading naming the
    # package) and signature blocks (`# fibrejax.x.y`, then `name(...`) resolve in the code
    text = _doc(doc)
    refs = sorted(set(MODEL_REF.findall(text)))
    assert len(refs) >= AT_LEAST.get(doc, 0)
    missing = [r for r in refs if not _resolve(r)]
    missing += [f"{p} (no such file)" for p in sorted(set(re.findall(
        r"`((?:fibrejax|tests|benchmarks|configs|notebooks|scripts)/[A-Za-z0-9_./-]*)`", text)))
        if not _path_exists(p)]
    missing += _module_table_problems(text)
    assert not missing, f"docs/{doc} names what does not exist: {missing}"


def test_module_tables_are_read():
    # the two pages with module tables: every row is read (a format change would skip them)
    rows = {doc: [f for _, f, _ in _module_tables(_doc(doc)) if f] for doc in ("gas.md",
                                                                               "coupling.md")}
    assert len(rows["gas.md"]) == 5 and "projection.py" in rows["gas.md"]
    assert len(rows["coupling.md"]) == 7 and "drag/" in rows["coupling.md"]
    assert _module_table_problems("# x (`fibrejax.coupling`)\n| `run.py` | `run_coupled` |") \
        == ["fibrejax/coupling/run.py (no such file)"]
    assert _module_table_problems("# x (`fibrejax.cfd`)\n| `grid.py` | `Grid`, `nope` |") \
        == ["grid.py: nope"]


@pytest.mark.parametrize("path", PACKAGES, ids=lambda p: os.path.relpath(p, ROOT))
def test_package_docstrings_name_what_exists(path):
    problems = _docstring_problems(path)
    assert not problems, f"{os.path.relpath(path, ROOT)}'s docstring names what does not " \
                         f"exist: {problems}"


@pytest.mark.parametrize("doc,at_least",
                         [("model.md", 20), ("calibration.md", 2), ("accuracy.md", 20)])
def test_model_doc_names_tests_that_exist(doc, at_least):
    text = _doc(doc)
    refs = sorted(set(TEST_REF.findall(text)))
    assert len(refs) > at_least
    missing = []
    for path, name in refs:
        full = os.path.join(ROOT, path)
        if not os.path.exists(full):
            missing.append(f"{path} (no file)")
            continue
        with open(full, encoding="utf-8") as f:
            if not re.search(rf"^\s*def {re.escape(name)}\(", f.read(), flags=re.M):
                missing.append(f"{path}::{name}")
    assert not missing, f"docs/{doc} names tests that do not exist: {missing}"


def test_model_doc_covers_every_paper_equation():
    text = _doc("model.md")
    eqs = [f"2.{i}" for i in range(1, 21)] + ["3.1", "4.1", "4.2", "5.1", "5.2"]
    # each equation has its own row: | 2.7 | ...
    missing = [e for e in eqs if not re.search(rf"^\| {re.escape(e)} \|", text, flags=re.M)]
    assert not missing, f"docs/model.md has no row for eq(s) {missing}"
