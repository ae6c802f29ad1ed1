"""Time step: eq 3.1 is the leapfrog stability limit of a bonded chain; refusal above 0.5."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fibrejax.dem import bonds as B
from fibrejax.dem.integrate import Spheres, leapfrog_update
from fibrejax.dem.timestep import (bond_critical_time_step, choose_time_step,
                                   critical_time_step, rayleigh_time_step)
from fibrejax.errors import ConfigError
from fibrejax.dem.params import DEMParams

R = 1.092e-3  # the AR = 6 fibre of the paper's cases 10-16 (d_s = 2.184 mm)


@pytest.mark.parametrize("E_b", [4.4e2, 4.4e4, 4.4e6, 4.4e8, 4.4e9])
def test_bond_limit_follows_eq_3_1(E_b):
    p = DEMParams.create(radius=R, E_b=E_b, E_c=4.4e9)
    eq31 = 0.8165 * (2 * R) * math.sqrt(500.0 / E_b)  # the paper's eq 3.1, written out
    assert bond_critical_time_step(2 * R, 500.0, E_b) == pytest.approx(eq31, rel=1e-12)
    # the step chosen is 0.4 of the smaller of eq 3.1 and the Rayleigh limit
    ray = rayleigh_time_step(R, 500.0, 4.4e9, 0.3)
    assert choose_time_step(p, True) == pytest.approx(0.4 * min(eq31, ray), rel=1e-12)
    # soft contacts (E_c = E_b): eq 3.1 is always the smaller one, so it sets the step alone
    p_soft = DEMParams.create(radius=R, E_b=E_b, E_c=E_b)
    assert choose_time_step(p_soft, True) == pytest.approx(0.4 * eq31, rel=1e-12)


def test_quoted_scales():
    # quoted scales: 6.0e-7 s at E_b = 4.4e9, 1.9e-3 s at 4.4e2; Rayleigh ~2e-6 s at E_c = 4.4e9
    assert bond_critical_time_step(2 * R, 500.0, 4.4e9) == pytest.approx(6.0e-7, rel=0.01)
    assert bond_critical_time_step(2 * R, 500.0, 4.4e2) == pytest.approx(1.9e-3, rel=0.01)
    assert rayleigh_time_step(R, 500.0, 4.4e9, 0.3) == pytest.approx(2.0e-6, rel=0.02)


def _chain_growth(fraction, E_b=4.4e6, n=6, steps=4000):
    """Largest |axial perturbation| after `steps` leapfrog steps of a free chain at fraction x eq 3.1."""
    p = DEMParams.create(radius=R, E_b=E_b, beta_b=0.0, gravity=(0.0, 0.0, 0.0))
    dt = fraction * bond_critical_time_step(2 * R, 500.0, E_b)
    x0 = jnp.stack([jnp.arange(n) * 2 * R, jnp.zeros(n), jnp.zeros(n)], axis=-1)[None]
    # alternating axial velocities excite the highest (zig-zag) axial mode
    v0 = jnp.zeros_like(x0).at[0, :, 0].set(1e-4 * (-1.0) ** jnp.arange(n))
    s0 = Spheres(x=x0, v=v0, w=jnp.zeros_like(x0))
    b0 = B.init_bonds(1, n)

    def body(c, _):
        s, b = c
        f, t, b = B.bond_forces(s.x, s.v, s.w, b, p, dt)
        return (leapfrog_update(s, f, t, p.sphere_mass, p.sphere_inertia, dt), b), None

    (s, _), _ = jax.lax.scan(body, (s0, b0), None, length=steps)
    return float(jnp.max(jnp.abs(s.x - x0)))


def test_eq_3_1_is_the_stability_limit_of_the_chain():
    # Independent reference: leapfrog is stable for w_max dt < 2; the zig-zag axial mode of a
    # chain of masses m and springs K = E A / l_b has w_max <= 2 sqrt(K/m), which gives exactly
    # dt = 0.8165 l_b sqrt(rho/E_b). Below the limit the perturbation stays at its initial scale
    # (1e-4 m/s x dt x steps ~ 1e-7 m); 10 % above it grows without bound.
    stable = _chain_growth(0.99)
    unstable = _chain_growth(1.10)
    assert stable < 1e-7
    assert not np.isfinite(unstable) or unstable > 1e3 * stable


def test_refuses_steps_above_half_critical():
    p = DEMParams.create(radius=R, E_b=4.4e9)
    crit = critical_time_step(p, True)
    with pytest.raises(ConfigError, match=r"dem.dt.*<= 0.5 x dt_crit"):
        choose_time_step(p, True, dt=0.6 * crit)
    with pytest.raises(ConfigError, match=r"dem.dt_fraction"):
        choose_time_step(p, True, fraction=0.7)
    assert choose_time_step(p, True, dt=0.5 * crit) == pytest.approx(0.5 * crit)


def test_impact_speed_caps_the_step_at_the_hertz_contact_time():
    """`dem.impact_speed` > 0 caps the step at t_c(v) / `dem.contact_steps` (t_c: Hertz's
    impact duration, 2.868 (m*^2 / (R* E*^2 v))^(1/5)), and only where that is below the
    stability step; a negative speed is refused naming the key. From the job's config too."""
    from fibrejax import config
    from fibrejax.dem.timestep import hertz_contact_time
    from fibrejax.scene.build import params_from_config, time_step
    p = DEMParams.create(radius=R, rho=500.0, E_c=4.4e5, E_b=4.4e5, nu_c=0.3)
    t_c = hertz_contact_time(R, 500.0, 4.4e5, 0.3, 5.0)
    m = 500.0 * 4.0 / 3.0 * math.pi * R ** 3
    E_star = 4.4e5 / (2.0 * (1.0 - 0.3 ** 2))
    assert t_c == pytest.approx(2.868 * ((m / 2) ** 2 / (R / 2 * E_star ** 2 * 5.0)) ** 0.2,
                                rel=1e-12)
    stable = choose_time_step(p, False, fraction=0.4)
    assert choose_time_step(p, False, fraction=0.4, impact_speed=5.0,
                            contact_steps=20) == pytest.approx(t_c / 20, rel=1e-12)
    assert t_c / 20 < stable
    assert choose_time_step(p, False, fraction=0.4, impact_speed=1e-6) == stable  # t_c long
    with pytest.raises(ConfigError, match="dem.impact_speed"):
        choose_time_step(p, False, impact_speed=-1.0)
    import os
    base = config.load(os.path.join(os.path.dirname(__file__), "..", "configs", "quickstart.toml"))
    fast = config.replace(base, "dem.impact_speed", 3.0)
    dt0, dt1 = (time_step(c, params_from_config(c)) for c in (base, fast))
    assert dt1 < dt0
    pc = params_from_config(fast)
    assert dt1 == pytest.approx(hertz_contact_time(float(pc.radius), float(pc.rho),
                                                   float(pc.E_c), float(pc.nu_c), 3.0) / 20)


# ----------------------------------------------------------------------------------------------
# the coupled run's two clocks: one rule (fibrejax.coupling.timestep) for jobs, tests, benchmarks
# ----------------------------------------------------------------------------------------------
def _paper_and_quickstart():
    import glob
    import os
    root = os.path.join(os.path.dirname(__file__), "..", "configs")
    for path in sorted(glob.glob(os.path.join(root, "paper", "case*.toml"))):
        for preset in ("paper", "balanced", "fast"):
            yield path, [f"fidelity.preset={preset}"]
    yield os.path.join(root, "quickstart.toml"), []


def test_the_jobs_clocks_are_the_coupling_rule_and_unchanged_for_the_paper_configs():
    """A job's (dt_gas, n_sub) is two_clocks(choose_gas_time_step(...), dt_dem) at the config's
    CFL, sweep speed and drag law: the gas step within the CFL limit and 0.2 tau_p (tau_p by
    hand from Di Felice's coefficient at the floor porosity), the DEM step exactly the scene's.
    For every paper config at every preset and the quickstart it is bit for bit the rule that
    their checkpoints were written under (started_gas_dt_and_substeps), so a resumed study run
    keeps its step."""
    from fibrejax import config
    from fibrejax.cfd import gas_time_step
    from fibrejax.coupling.mapping import EPS_MIN
    from fibrejax.scene.build import params_from_config, sphere_diameter, time_step
    from fibrejax.scene.gas import (gas_dt_and_substeps, gas_params_from_config,
                                         grid_from_config, started_gas_dt_and_substeps,
                                         sweep_gas_speed)
    for path, sets in _paper_and_quickstart():
        cfg = config.load(path, sets)
        p = params_from_config(cfg)
        dt_dem, d = time_step(cfg, p), sphere_diameter(cfg)
        grid, gp = grid_from_config(cfg, d), gas_params_from_config(cfg)
        dt_gas, n_sub = gas_dt_and_substeps(cfg, grid, gp, dt_dem)
        assert (dt_gas, n_sub) == started_gas_dt_and_substeps(cfg, grid, gp, dt_dem), path
        u = sweep_gas_speed(cfg)
        cfl_limit = float(gas_time_step(grid, gp, u, cfl=cfg.gas.cfl))
        # Di Felice by hand (eqs 2.17-2.20): C_s = (pi/8) rho_g d^2 eps^(1 - chi) C_D |w|
        mu, rho_g = cfg.gas.mu_g, cfg.gas.rho_g
        re = rho_g * EPS_MIN * u * d / mu
        chi = 3.7 - 0.65 * math.exp(-0.5 * (1.5 - math.log10(re)) ** 2)
        c_s = math.pi / 8 * rho_g * d ** 2 * EPS_MIN ** (1 - chi) * (0.63 + 4.8 / math.sqrt(re)) ** 2 * u
        limit = min(cfl_limit, 0.2 * float(p.sphere_mass) / (EPS_MIN * c_s))
        assert dt_gas <= limit * (1 + 1e-12) and dt_gas + dt_dem > limit
        assert dt_gas == n_sub * dt_dem


def test_a_resumed_sweep_keeps_the_clocks_it_started_with(tmp_path):
    """A checkpoint's stored (dt_gas, n_sub) win over what the rule gives now, and the run
    says so; equal ones change nothing."""
    from _beds import TINY_DRY
    from fibrejax.config import loads
    from fibrejax.jobs.base import JobContext, RunFolder
    from fibrejax.jobs.fluidization import FluidizationJob, FluidizationSetup
    cfg = loads(TINY_DRY.replace("enabled = false", "enabled = true"))
    said = []
    ctx = JobContext(folder=RunFolder(str(tmp_path)))
    ctx.say = said.append
    job = FluidizationJob(cfg, ctx)
    job.setups = [FluidizationSetup(cfg)]
    dt_gas, n_sub = job.setups[0].dt_gas, job.setups[0].n_sub
    assert n_sub > 1
    job._keep_clocks({"clocks": [[dt_gas, n_sub]]})
    assert said == [] and job.setups[0].dt_gas == dt_gas
    old = ((n_sub - 1) * job.setups[0].scene.dt, n_sub - 1)
    job._keep_clocks({"clocks": [list(old)]})
    s = job.setups[0]
    assert (s.dt_gas, s.n_sub) == old and s.csys.n_sub == n_sub - 1
    assert s.dt_dem == pytest.approx(job.setups[0].scene.dt, rel=1e-15)
    assert len(said) == 1 and "resuming with the clocks the sweep started with" in said[0]
