"""The typed config: frozen sections, one-line errors naming the key, TOML in and out,
drag constants from the config reaching the engine, the up-front memory and gas-step checks."""
import dataclasses
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from fibrejax import config
from fibrejax.config import choices
from fibrejax.coupling import drag as drag_mod
from fibrejax.errors import ConfigError
from fibrejax.scene import budget
from fibrejax.scene.build import check_scene
from fibrejax.scene.names import check_names

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
QUICK = os.path.join(ROOT, "configs", "quickstart.toml")


def _raises(key, fn, *args, match=None):
    with pytest.raises(ConfigError) as e:
        fn(*args)
    assert e.value.key == key, str(e.value)
    assert "\n" not in str(e.value)
    if match:
        assert match in str(e.value), str(e.value)
    return str(e.value)


# --------------------------------------------------------------------------- the typed API
def test_config_is_frozen_hashable_and_typed():
    cfg = config.load(QUICK)
    assert hash(cfg) == hash(config.load(QUICK))
    assert cfg.material.E_c == 4.4e5 and isinstance(cfg.material.E_c, float)
    assert cfg.protocol.velocities == (0.3, 0.6, 0.9, 1.2, 1.5, 1.8, 2.1)
    assert cfg.grid.cells == (0, 0, 0) and cfg.drag.law == "di_felice"
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.material.E_c = 1.0
    assert config.from_dict({}) == config.Config()


def test_every_setting_has_a_doc():
    for section, cls in config.SECTIONS.items():
        for f in dataclasses.fields(cls):
            assert f.metadata["setting"].doc, f"{section}.{f.name}"


def test_replace_gives_a_validated_copy():
    cfg = config.load(QUICK)
    new = config.replace(cfg, "material.E_b", 4.4e6)
    assert new.material.E_b == 4.4e6 and cfg.material.E_b == 4.4e5
    assert config.replace(new, "material.E_b", 4.4e5) == cfg
    assert config.replace(cfg, "drag.constants.c0", 0.7).drag.constants == (("c0", 0.7),)
    _raises("material.E_c", config.replace, cfg, "material.E_c", -1.0, match="> 0 Pa")
    _raises("protocol.velocities", config.replace, cfg, "protocol.velocities", [0.1, -1])
    # a model's name is the engine's: checked where the scene is built (fibrejax.scene.names)
    _raises("dem.tangential", check_names, config.replace(cfg, "dem.tangential", "coulomb"),
            match="thornton-yin, mindlin-coulomb")
    _raises("material.colour", config.replace, cfg, "material.colour", 1)


def test_parse_override():
    assert config.parse_override("material.E_c=4.4e5") == ("material.E_c", 4.4e5)
    assert config.parse_override("domain.size = [0.1, 0.2, 0.1]") == ("domain.size", [0.1, 0.2, 0.1])
    assert config.parse_override("scene.name=bare words") == ("scene.name", "bare words")
    assert config.parse_override("drag.constants.c0=0.6") == ("drag.constants.c0", 0.6)
    _raises("--set", config.parse_override, "E_c=1")


NAMES = ['quo"te', "back\\slash", "two\nlines", "tab\tcr\r", "ünïcødé ✓ 流体", "'single'",
         '"""', "del\x7f", "nul\x00", "\\u0041 not an escape", "#[not] = a table"]


@pytest.mark.parametrize("name", NAMES)
def test_to_toml_round_trips_any_name(tmp_path, name):
    cfg = config.replace(config.load(QUICK), "scene.name", name)
    text = config.to_toml(cfg)
    assert config.loads(text) == cfg
    path = tmp_path / "stored.toml"
    path.write_text(text, encoding="utf-8")
    assert config.load(str(path)) == cfg


def test_to_toml_round_trips_drag_constants():
    cfg = config.load(QUICK, ["drag.constants={ c1 = 5.0, c0 = 0.6 }"])
    assert cfg.drag.constants == (("c0", 0.6), ("c1", 5.0))
    assert config.loads(config.to_toml(cfg)) == cfg


# --------------------------------------------------------------------------- one-line errors
def test_unknown_drag_constant_is_refused_with_the_allowed_names(tmp_path):
    # the constants are the law's (its Params pytree): checked where the scene is built
    msg = _raises("drag.constants.cc", check_scene, config.load(QUICK, ["drag.constants.cc=1.0"]))
    assert "c0, c1, chi0, chi1, chi_center" in msg
    p = tmp_path / "g.toml"
    p.write_text('[drag]\nlaw = "gidaspow"\nconstants = { c0 = 0.6 }\n')
    msg = _raises("drag.constants.c0", check_names, config.load(str(p)))
    assert "ergun_viscous" in msg and "cd_newton" in msg
    _raises("drag.constants.c0", check_names, config.load(QUICK, ["drag.constants.c0=-1.0"]),
            match="must be in")
    _raises("drag.constants.c0", config.load, QUICK, ['drag.constants.c0="big"'])
    _raises("drag.constants", config.load, QUICK, ["drag.constants=3"])


def test_renamed_keys_name_the_new_key(tmp_path):
    p = tmp_path / "old.toml"
    p.write_text("[material]\nnu = 0.3\n")
    _raises("material.nu", config.load, str(p), match="material.nu_c")
    p.write_text('[gas]\ndrag = "di_felice"\n')
    _raises("gas.drag", config.load, str(p), match="drag.law")


def test_scalar_where_a_section_is_expected(tmp_path):
    p = tmp_path / "scalar.toml"
    p.write_text("fibres = 3\n")
    _raises("fibres", config.load, str(p), match="must be a table [fibres]")
    _raises("fibres", config.load, str(p), ["fibres.n_fibres=5"], match="cannot set fibres.n_fibres")
    p.write_text("[drag]\nconstants = 2\n")
    _raises("drag.constants", config.load, str(p), ["drag.constants.c0=0.6"])


@pytest.mark.parametrize("data", [b"\xff\xfe\x00\x81binary", b"[scene]\nname = \"\xe9\"\n"])
def test_undecodable_file_names_the_file(tmp_path, data):
    p = tmp_path / "garbage.toml"
    p.write_bytes(data)
    msg = _raises("config", config.load, str(p), match=str(p))
    assert "UTF-8" in msg


def test_unreadable_path_names_the_file(tmp_path):
    _raises("config", config.load, str(tmp_path), match=str(tmp_path))
    _raises("config", config.load, str(tmp_path / "none.toml"), match="file not found")


def test_choices_are_read_from_the_engine_table_where_the_scene_is_built(monkeypatch):
    # a law registered after import is allowed at once (the registry is the table of choices)
    cfg = config.from_dict({"drag": {"law": "my_law"}})          # the config checks the form
    _raises("drag.law", check_names, cfg, match="di_felice, gidaspow")
    monkeypatch.setitem(drag_mod.DRAG_LAWS._entries, "my_law", drag_mod.DRAG_LAWS.get("gidaspow"))
    check_names(cfg)
    assert choices.drag_laws()[-1] == "my_law"


def test_importing_and_building_a_config_imports_no_engine():
    # fibrejax.config is a leaf: a config is built (validated, overridden) with no JAX, h5py,
    # job or engine module imported; the names of models are checked where the scene is built
    code = ("import sys, fibrejax.config as c; cfg = c.load(sys.argv[1], ['dem.tangential=\"x\"']);"
            " c.replace(cfg, 'drag.constants.c0', 0.6); c.Config(); print(sorted(m for m in "
            "sys.modules if m.split('.')[0] in ('jax', 'h5py', 'numpy', 'matplotlib') or "
            "m.startswith(('fibrejax.jobs', 'fibrejax.scene', 'fibrejax.dem', "
            "'fibrejax.coupling', 'fibrejax.cfd', 'fibrejax.runner', 'fibrejax.registry'))))")
    env = {k: v for k, v in os.environ.items() if k != "FIBREJAX_PRECISION"}
    r = subprocess.run([sys.executable, "-c", code, QUICK], capture_output=True, text=True,
                       cwd=ROOT, env=env, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]", r.stdout


def test_auto_is_one_rule_and_a_job_name_is_checked_where_the_job_is_picked():
    from fibrejax.jobs import JOBS, auto_job, job_for
    dry = config.load(QUICK, ["gas.enabled=false"])
    assert auto_job(config.load(QUICK)) == "fluidization" and auto_job(dry) == "deposition"
    sweep = config.replace_keys(config.load(QUICK), {"ensemble.vary": "material.E_b",
                                                    "ensemble.values": [1e5, 1e6]})
    assert auto_job(sweep) == "ensemble" and job_for(sweep) is JOBS.get("ensemble")
    bad = config.replace(config.load(QUICK), "scene.job", "my_job")   # the config: form only
    _raises("scene.job", job_for, bad, match="auto, ensemble, deposition")


def test_output_dir_needs_a_plain_scene_name():
    cfg = config.load(QUICK)
    assert config.output_dir(cfg) == os.path.join("runs", "quickstart")
    assert config.output_dir(cfg, "elsewhere") == "elsewhere"
    for name in ("../escape", "a/b", "", ".", "..", "line\nbreak", "bell\x07"):
        bad = config.replace(cfg, "scene.name", name)
        _raises("scene.name", config.output_dir, bad)
        assert config.output_dir(bad, "given") == "given"       # --out: the name is a label
        assert config.output_dir(config.replace(bad, "output.dir", "d")) == "d"


# --------------------------------------------------------------------------- scene checks
def test_gas_dt_above_the_stability_limit_is_refused():
    cfg = config.load(QUICK, ["gas.dt=1.0"])
    msg = _raises("gas.dt", check_scene, cfg, match="stability limit")
    limit = float(msg.split("stability limit ")[1].split(" s")[0])
    assert 1e-4 < limit < 1e-2
    check_scene(config.replace(cfg, "gas.dt", 0.9 * limit))            # below it: accepted
    _raises("gas.dt", check_scene, config.replace(cfg, "gas.dt", 1.1 * limit))


def test_gas_dt_that_defeats_the_sampling_is_refused():
    slow = ["protocol.velocities=[0.3]"]     # a stability limit of 5.8e-3 s on this grid
    cfg = config.load(QUICK, slow + ["gas.dt=0.002"])
    check_scene(cfg)
    _raises("gas.dt", check_scene, config.replace(cfg, "output.series_interval", 0.001),
            match="output.series_interval")
    short = config.load(QUICK, slow + ["gas.dt=0.002", "protocol.hold_time=0.003",
                                "protocol.average_time=0.001"])
    _raises("gas.dt", check_scene, short, match="protocol.hold_time")


def test_memory_estimate_refuses_a_huge_box_at_once(monkeypatch):
    cfg = config.load(QUICK, ["domain.size=[1.0, 1.0, 1.0]"])
    assert budget.scene_sizes(cfg).gas_cells == 199 ** 3
    need, _ = budget.estimate_bytes(cfg)
    assert need > 16 * 2**30                        # more than a laptop has
    monkeypatch.setenv(budget.ENV, "16")
    import fibrejax.scene.build as build

    def sized(*args, **kwargs):          # the memory check comes before any other
        raise AssertionError("a check after the memory estimate ran")

    monkeypatch.setattr(build, "sphere_diameter", sized)
    monkeypatch.setattr(build, "check_fits", sized)
    msg = _raises("domain.size", check_scene, cfg, match="GiB")
    assert "domain.size / grid.cell_size" in msg and "fibres.n_fibres" in msg and budget.ENV in msg
    # the limit can be raised: then the memory check passes (and the other checks run)
    monkeypatch.setenv(budget.ENV, "1e6")
    budget.check_memory(cfg)


def test_memory_estimate_of_the_quickstart_is_modest(monkeypatch):
    monkeypatch.setenv(budget.ENV, "16")
    cfg = config.load(QUICK)
    need, terms = budget.estimate_bytes(cfg)
    assert 0.8 * 2**30 < need < 1.5 * 2**30
    assert 0 < budget.available_bytes()
    many = config.replace(cfg, "fibres.n_fibres", 10**9)
    _raises("fibres.n_fibres", budget.check_memory, many)
    cells = config.replace(cfg, "grid.cells", [4000, 4000, 4000])
    _raises("grid.cells", budget.check_memory, cells)


# --------------------------------------------------------------------------- drag constants
def test_drag_constants_reach_the_built_scene():
    # a changed constant changes the drag the built scene computes, and it is exactly the law
    # evaluated directly with that constant
    from fibrejax.coupling.exchange import bed_geometry, implicit_drag
    from fibrejax.coupling.mapping import interpolate_faces_to_spheres
    from fibrejax.jobs.fluidization import FluidizationSetup

    tiny = ["fibres.n_fibres=20", "domain.size=[0.03, 0.05, 0.015]", "protocol.velocities=[1.0]",
            'fidelity.precision="float64"']

    def built_coefficient(extra):
        cfg = config.load(QUICK, tiny + extra)
        run = FluidizationSetup(cfg)
        state = run.start_state(run.scene.state, 1.0)
        x = state.dem.spheres.x.reshape(-1, 3)
        v = state.dem.spheres.v.reshape(-1, 3)
        r = run.scene.params.radius
        geom = bed_geometry(x, r, run.grid, cfg.gas.kernel)
        gp = run.gas_params_at(1.0)
        out = implicit_drag(state.gas, geom, v, r, gp, run.grid, cfg.drag.law, run.drag_params)
        slip = interpolate_faces_to_spheres(state.gas.velocity, geom.weights) - v
        return np.asarray(out.coefficient), (slip, out.eps, 2 * r, gp.rho_g, gp.mu_g)

    default, _ = built_coefficient([])
    changed, args = built_coefficient(["drag.constants.c1=9.6", "drag.constants.chi0=3.2"])
    direct = drag_mod.di_felice_coefficient(drag_mod.DiFeliceParams.create(c1=9.6, chi0=3.2), *args)
    np.testing.assert_allclose(changed, np.asarray(direct), rtol=1e-12)
    assert np.all(changed > 1.5 * default)                # c1 doubled: the Stokes part x4
    assert math.isfinite(float(changed.sum()))


def test_names_are_one_line_before_anything_is_written_on_every_path(tmp_path, capsys):
    # the names the config no longer checks are refused in one line, nothing written, by
    # `fibrejax run`, `sweep` (also a varied drag constant of an unknown law, or out of
    # the law's range) and `calibrate`
    from fibrejax import set_precision
    from fibrejax.cli import main
    from fibrejax.jobs.ensemble import member_configs
    cfg = config.replace_keys(config.load(QUICK), {"ensemble.vary": "drag.constants.c0",
                                                  "ensemble.values": [0.5, -1.0]})
    _raises("drag.constants.c0", member_configs, cfg, match="must be in")
    out = tmp_path / "out"
    cases = [(["run", QUICK, "--set", 'fibres.shape="zigzag"'], "fibres.shape"),
             (["run", QUICK, "--set", 'scene.job="my_job"'], "scene.job"),
             (["sweep", QUICK, "--vary", "drag.constants.c0=0.5,0.6", "--set",
               'drag.law="nope"'], "drag.law"),
             (["calibrate", os.path.join(ROOT, "configs", "calibrate.toml"), "--set",
               'gas.kernel="ngp"'], "gas.kernel")]
    try:
        for argv, key in cases:
            assert main(argv + ["--out", str(out)]) == 2, argv
            err = capsys.readouterr().err.strip().splitlines()
            assert len(err) == 1 and err[0].startswith(f"fibrejax: config error: {key}: "), err
            assert not out.exists()
    finally:
        set_precision("float64")
