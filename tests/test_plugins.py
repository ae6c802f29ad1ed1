"""Plugins (fibrejax.plugins): a user's package registers a drag law, a fibre shape and a job,
found through an entry point of the group ``fibrejax.plugins`` (a dist-info directory on
sys.path, as pip installs one) or a ``[scene] plugins`` module, and named from a TOML file
and the command line."""
import json
import math
import os
import subprocess
import sys
import textwrap
from importlib import metadata

import numpy as np
import pytest

from _beds import TINY_DRY
from fibrejax import config, plugins
from fibrejax.cli import main
from fibrejax.errors import ConfigError
from fibrejax.scene.names import check_names

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# the plugin package: shapes.py is found by its entry point (a callable that registers),
# laws.py by [scene] plugins (importing it registers a drag law with its own constant and a job)
SHAPES = '''
import numpy as np
from fibrejax.scene.shapes import FIBRE_SHAPES

CALLS = []


def ell(n, d, curvature=0.0):
    """An L: the first half of the spheres along the first axis, the rest along the second,
    consecutive centres d apart (so the bonds keep a right angle at the corner)."""
    k = (n + 1) // 2
    out = np.zeros((n, 3))
    out[:k, 0] = np.arange(k) * d
    out[k:, 0] = (k - 1) * d
    out[k:, 1] = np.arange(1, n - k + 1) * d
    return out - out.mean(axis=0)


def register():
    CALLS.append(1)
    FIBRE_SHAPES.register("test_plugin_L", ell)
'''
LAWS = '''
import dataclasses
import json

import jax.numpy as jnp
import numpy as np

from fibrejax._pytree import pytree_dataclass
from fibrejax.coupling.drag import DRAG_LAWS, DragLaw, LawParams, constant, drag_force
from fibrejax.jobs import JOBS, Job

IMPORTS = []
IMPORTS.append(1)


@pytree_dataclass
class StokesLikeParams(LawParams):
    k: float = constant(1e-4, "the coefficient C_s itself", unit="N s/m", low=0.0, high=1.0)


@DRAG_LAWS.register("test_plugin_law")
class StokesLike(DragLaw):
    """C_s = k whatever the slip and the porosity: F_drag = k (u_g - v_s)."""
    name = "test_plugin_law"
    Params = StokesLikeParams

    @staticmethod
    def coefficient(params, slip, eps, diameter, rho_g, mu_g):
        return jnp.broadcast_to(params.k, eps.shape)


@JOBS.register("test_plugin_job")
class ProbeJob(Job):
    """Builds the scene of the config and writes what the engine makes of it."""
    name = "test_plugin_job"
    run_files = outputs = ("probe.json",)
    resumable = False

    def run(self):
        from fibrejax.scene.build import build_scene
        from fibrejax.scene.gas import drag_params_from_config
        from fibrejax.scene.sizes import sphere_diameter
        scene = build_scene(self.cfg)
        law = DRAG_LAWS.get(self.cfg.drag.law)
        slip = jnp.array([[0.3, -1.2, 0.5], [0.0, 0.0, 0.0]])
        force = drag_force(law, drag_params_from_config(self.cfg), slip, jnp.array([0.4, 0.9]),
                           sphere_diameter(self.cfg), self.cfg.gas.rho_g, self.cfg.gas.mu_g)
        out = dict(x=np.asarray(scene.state.spheres.x).tolist(), slip=np.asarray(slip).tolist(),
                   force=np.asarray(force).tolist(), d=sphere_diameter(self.cfg))
        with open(self.ctx.folder.file("probe.json"), "w") as f:
            json.dump(out, f)
        return {}
'''
ENTRY_POINTS = "[fibrejax.plugins]\nshapes = fjx_plug.shapes:register\n"


def write_plugin(site, entry_points=ENTRY_POINTS, laws=LAWS):
    """The package fjx_plug and its dist-info (METADATA, entry_points.txt) in ``site``."""
    pkg = site / "fjx_plug"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "shapes.py").write_text(SHAPES)
    (pkg / "laws.py").write_text(laws)
    info = site / "fjx_plug-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: fjx_plug\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(entry_points)
    return site


@pytest.fixture
def site(tmp_path, monkeypatch):
    """The plugin installed in a site folder on sys.path, in a process whose registries and
    plugin state are restored afterwards."""
    from fibrejax.coupling.drag import DRAG_LAWS
    from fibrejax.dem.tangential import TANGENTIAL_MODELS
    from fibrejax.jobs import JOBS
    from fibrejax.scene.shapes import FIBRE_SHAPES
    for reg in (DRAG_LAWS, TANGENTIAL_MODELS, JOBS, FIBRE_SHAPES):
        monkeypatch.setattr(reg, "_entries", dict(reg._entries))
    monkeypatch.setattr(plugins, "_loaded", [])
    monkeypatch.setattr(plugins, "_entry_points_done", False)
    path = write_plugin(tmp_path / "site")
    monkeypatch.syspath_prepend(str(path))          # also invalidates importlib's caches
    yield path
    for name in [m for m in sys.modules if m == "fjx_plug" or m.startswith("fjx_plug.")]:
        del sys.modules[name]


def plugin_cfg(**keys):
    base = {"scene": {"plugins": ["fjx_plug.laws"]}, "drag": {"law": "test_plugin_law"},
            "fibres": {"shape": "test_plugin_L"}}
    for k, v in keys.items():
        section, key = k.split("__")
        base.setdefault(section, {})[key] = v
    return config.from_dict(base)


def one_line_error(fn, *args, key):
    with pytest.raises(ConfigError) as e:
        fn(*args)
    assert e.value.key == key, str(e.value)
    assert "\n" not in str(e.value)
    return str(e.value)


# --------------------------------------------------------------------------- loading
def test_entry_point_and_module_plugins_are_loaded_once_before_names_are_checked(site):
    # the dist-info is found by importlib.metadata as an installed package's would be
    eps = metadata.entry_points(group=plugins.GROUP)
    assert [ep.value for ep in eps if ep.name == "shapes"] == ["fjx_plug.shapes:register"]
    cfg = plugin_cfg(drag__constants={"k": 2.5e-4})
    assert "fjx_plug" not in sys.modules
    check_names(cfg)                               # loads both routes, then accepts the names
    check_names(cfg)
    assert plugins.loaded() == ("entry point shapes = fjx_plug.shapes:register",
                                "module fjx_plug.laws")
    assert sys.modules["fjx_plug.shapes"].CALLS == [1]       # the callable ran once
    assert sys.modules["fjx_plug.laws"].IMPORTS == [1]


def test_an_unknown_name_lists_the_plugins_names(site):
    from fibrejax.coupling.drag import DRAG_LAWS
    msg = one_line_error(check_names, plugin_cfg(drag__law="stokes"), key="drag.law")
    assert DRAG_LAWS.names()[-1] == "test_plugin_law"
    assert msg.endswith(f"{', '.join(DRAG_LAWS.names())}; got 'stokes'"), msg
    msg = one_line_error(check_names, plugin_cfg(fibres__shape="zigzag"), key="fibres.shape")
    assert "straight, arc" in msg and msg.endswith(", test_plugin_L; got 'zigzag'"), msg
    from fibrejax.jobs import job_for
    msg = one_line_error(job_for, plugin_cfg(scene__job="probe"), key="scene.job")
    assert "test_plugin_job" in msg, msg


def test_a_plugin_laws_constants_are_checked_from_its_params(site):
    msg = one_line_error(check_names, plugin_cfg(drag__constants={"k": 2.0}),
                         key="drag.constants.k")
    assert "must be in [0, 1] (N s/m), got 2.0" in msg, msg
    msg = one_line_error(check_names, plugin_cfg(drag__constants={"c0": 0.5}),
                         key="drag.constants.c0")
    assert "not a constant of drag law 'test_plugin_law'; allowed: k" in msg, msg


def test_scene_plugins_must_be_module_names():
    for bad in (["my-models"], ["mypkg..models"], ["mypkg/models.py"]):
        msg = one_line_error(config.from_dict, {"scene": {"plugins": bad}}, key="scene.plugins")
        assert "Python module name" in msg, msg
    assert config.from_dict({}).scene.plugins == ()


# --------------------------------------------------------------------------- failures
def test_a_module_that_fails_to_import_is_one_line(site):
    msg = one_line_error(plugins.load_plugins, ["fjx_no_such_plugin"], key="scene.plugins")
    assert msg == ("scene.plugins: the plugin module 'fjx_no_such_plugin' ([scene] plugins) "
                   "failed to load: ModuleNotFoundError: No module named 'fjx_no_such_plugin'; "
                   "install it or put its folder on PYTHONPATH, fix it, or remove it from "
                   "[scene] plugins")
    (site / "fjx_plug" / "broken.py").write_text("raise RuntimeError('no licence\\nfor this')\n")
    msg = one_line_error(plugins.load_plugins, ["fjx_plug.broken"], key="scene.plugins")
    assert "'fjx_plug.broken' ([scene] plugins) failed to load: RuntimeError: no licence for " \
           "this;" in msg, msg
    assert "module fjx_plug.broken" not in plugins.loaded()     # tried again next time


def test_a_broken_entry_point_is_one_line_naming_its_distribution(tmp_path, monkeypatch):
    monkeypatch.setattr(plugins, "_loaded", [])
    monkeypatch.setattr(plugins, "_entry_points_done", False)
    site = write_plugin(tmp_path / "site", "[fibrejax.plugins]\nlaws = fjx_plug.nolaws\n")
    monkeypatch.syspath_prepend(str(site))
    try:
        msg = one_line_error(plugins.load_plugins, key="plugins")
    finally:
        sys.modules.pop("fjx_plug", None)
    assert msg == ("plugins: the plugin entry point 'laws' = 'fjx_plug.nolaws' (group "
                   "fibrejax.plugins of fjx_plug 0.1) failed to load: ModuleNotFoundError: No "
                   "module named 'fjx_plug.nolaws'; fix the package or uninstall it"), msg


def test_the_command_line_refuses_a_missing_plugin_in_one_line(tmp_path, capsys):
    path = tmp_path / "scene.toml"
    path.write_text(TINY_DRY.replace('name = "tiny"', 'name = "tiny"\nplugins = ["fjx_nope"]'))
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("fibrejax: config error: scene.plugins: the plugin module 'fjx_nope'")
    assert "\n" not in err and not out.exists()


# --------------------------------------------------------------------------- from the CLI
def run_cli(site, toml_text, out, *extra):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), ROOT]))
    env.pop("FIBREJAX_PRECISION", None)
    path = os.path.join(os.path.dirname(out), "plugin.toml")
    with open(path, "w") as f:
        f.write(toml_text)
    return subprocess.run([sys.executable, "-m", "fibrejax", "run", path, "--out", out, *extra],
                          capture_output=True, text=True, cwd=ROOT, env=env, timeout=600)


PLUGIN_SCENE = TINY_DRY.replace('name = "tiny"', 'name = "tiny"\nplugins = ["fjx_plug.laws"]') \
    .replace("d_eq = 3.969e-3", 'd_eq = 3.969e-3\nshape = "test_plugin_L"') \
    + '[drag]\nlaw = "test_plugin_law"\nconstants = { k = 2.5e-4 }\n'


def end_to_end(x, n_fibres, n):
    """Distance between the end spheres of each fibre (m)."""
    x = np.asarray(x).reshape(n_fibres, n, 3)
    return np.linalg.norm(x[:, -1] - x[:, 0], axis=-1)


def test_a_plugins_law_shape_and_job_run_from_a_toml_file_through_the_command_line(
        site, tmp_path, capsys):
    # fibrejax run in a fresh process: the entry point (the shape) and [scene] plugins (the
    # law and the job) are loaded before the names are checked; the plugin's job builds the
    # scene with the plugin's shape and evaluates the plugin's law by the engine's drag_force
    # with the TOML's constant
    out = str(tmp_path / "out")
    r = run_cli(site, PLUGIN_SCENE.replace("[scene]", '[scene]\njob = "test_plugin_job"'), out)
    assert r.returncode == 0, r.stderr
    probe = json.load(open(os.path.join(out, "probe.json")))
    # the L of 3 spheres d apart with a right angle: ends sqrt(2) d apart (a straight chain:
    # 2 d); insertion only turns and moves a fibre, so to rounding (1e-12 relative)
    np.testing.assert_allclose(end_to_end(probe["x"], 8, 3), math.sqrt(2) * probe["d"],
                               rtol=1e-12)
    # C_s = k of the TOML: F = k (u - v), exactly (the law multiplies once)
    np.testing.assert_allclose(probe["force"], 2.5e-4 * np.asarray(probe["slip"]), rtol=1e-15,
                               atol=0)
    # an unknown name from the same file (the command line in this process, the plugin on
    # sys.path): the one line lists the plugin's names too, and nothing is written
    bad = tmp_path / "bad.toml"
    bad.write_text(PLUGIN_SCENE.replace('law = "test_plugin_law"', 'law = "stokes"'))
    from fibrejax.coupling.drag import DRAG_LAWS
    assert main(["run", str(bad), "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err
    assert err == (f"fibrejax: config error: drag.law: must be one of "
                   f"{', '.join(DRAG_LAWS.names())}; got 'stokes'\n"), err
    assert "test_plugin_law" in DRAG_LAWS.names()
    assert not (tmp_path / "bad").exists()


@pytest.mark.slow
def test_a_plugin_shape_deposits_through_the_built_in_job(tmp_path):
    # the built-in deposition (scene.job auto: no gas) of fibres of the plugin's shape, for
    # 0.1 s: they fall onto the floor and each other (the bed 11 mm of the 30 mm box). The
    # incremental bonds (eqs 2.1-2.4) keep the shape a fibre was inserted with, so its ends
    # stay sqrt(2) d apart but for the bending of the collisions (soft bonds, E_b = 4.4e5 Pa:
    # measured 0.29 % at most), not the 2 d (+41 %) of a straight chain; bound 2 %
    site = write_plugin(tmp_path / "site")
    out = str(tmp_path / "out")
    r = run_cli(site, PLUGIN_SCENE.replace("time = 0.004", "time = 0.1"), out)
    assert r.returncode == 0, r.stderr
    from fibrejax.io.results import read_results
    res = read_results(os.path.join(out, "results.h5"))
    assert res["deposition"]["bed_height"][-1] < 0.5 * 0.03          # they did land
    last = res["particles"][-1]
    assert np.array_equal(np.asarray(last["fibre_id"]), np.repeat(np.arange(8), 3))
    ends = end_to_end(last["position"], 8, 3) / float(res["attrs"]["sphere_diameter"])
    np.testing.assert_allclose(ends, math.sqrt(2), rtol=0.02)
