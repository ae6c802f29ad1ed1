"""Deposition of spheres and fibres onto the bottom wall: the one path every job uses.

References: the physics of packings, compared on same-seed runs so that a missing
friction, a wrong aspect ratio or bonds 10x off would show (frictionless spheres pack
denser than frictional ones; porosity rises with the aspect ratio, the seed paper's fig 7b;
flexible fibres bend under the bed and pack denser, fig 15c), the free-fall time (no bed
is settled before its highest sphere could have reached the floor), and the rule of the
staged stiffening (moduli sqrt(10) apart ending at the target).
"""
import math

import numpy as np
import pytest

from fibrejax import analysis
from fibrejax.config import from_dict
from fibrejax.jobs.deposition import (SettleRule, deposit_bed, free_fall_time,
                                             stiffening_moduli)
from fibrejax.progress import NullMeter
from fibrejax.scene.build import build_scene
from _beds import deposited_bed

BOX = [0.020, 0.080, 0.020]   # 20 x 20 mm: wider than an AR 6 fibre (13.1 mm) plus d


def _checks(scene, bed, settled=True):
    x = np.asarray(bed.state.spheres.x)
    r = float(scene.params.radius)
    Ly = scene.model.domain.lengths[1]
    # no sphere lost, none under the wall: the Hertz overlap under a bed this shallow is < 1 % of r
    assert np.isfinite(x).all()
    assert x[..., 1].min() > 0.99 * r and x[..., 1].max() < Ly
    assert bed.settled or not settled
    ke = bed.series["kinetic_energy"]
    assert ke[-1] < 1e-3 * ke.max()                   # the fall's energy is gone
    return bed.porosity


@pytest.mark.slow      # 25-50 s: CI's slow pass (the default suite stays near 10 min)
def test_friction_loosens_a_sphere_packing():
    # 240 spheres (d 3.969 mm), about 8 layers, the same insertion with and without friction
    # (contacts damped to e = 0.5 in both, so the frictionless bed, which only its normal
    # damping can calm, comes to rest within the 0.5 s). Frictionless spheres settle towards
    # random close packing (solid fraction ~0.64, porosity ~0.36 in the bulk); with
    # mu = 0.485 they jam looser, towards random loose packing (solid fraction 0.55-0.58;
    # Silbert 2010, Soft Matter 6, 2918). The flat floor and the free surface add a few
    # percent to both (eq 4.1 counts the whole bed). Measured here: 0.379 and 0.427, seed
    # to seed +-0.004.
    beds = {mu: deposited_bed(240, 1, BOX, 0.5, mu=mu, beta_c=0.2155) for mu in (0.0, 0.485)}
    eps = {mu: _checks(*beds[mu], settled=mu > 0) for mu in beds}
    print("sphere porosity by friction:", eps)
    assert beds[0.0][1].rms_speed < 5e-3
    assert 0.35 < eps[0.0] < 0.41
    assert 0.40 < eps[0.485] < 0.46
    assert eps[0.485] - eps[0.0] > 0.03


@pytest.fixture(scope="module")
def ar6_beds():
    # the same insertion of 40 AR 6 fibres with bonds of E_b 4.4e6 Pa (the rigid-rod regime
    # of the paper's fig 15c) and 10x softer
    return {E: deposited_bed(40, 6, BOX, 0.5, E_b=E) for E in (4.4e6, 4.4e5)}


@pytest.mark.slow   # 20-45 s: in CI's slow pass
def test_porosity_rises_with_aspect_ratio(ar6_beds):
    # Equal-volume fibres (d_s = d_eq / n^(1/3)) of the same total solid volume (240
    # spheres): longer fibres interlock and pack looser (the paper's fig 7b: initial
    # porosity rising with AR). Measured: 0.415 (AR 1), 0.565 (AR 4), 0.650 (AR 6).
    eps = {1: _checks(*deposited_bed(240, 1, BOX, 0.5)),
           4: _checks(*deposited_bed(60, 4, BOX, 0.5)), 6: _checks(*ar6_beds[4.4e6])}
    print("porosity by AR:", eps)
    assert eps[1] + 0.08 < eps[4] and eps[4] + 0.04 < eps[6]
    assert 0.38 < eps[1] < 0.46


def test_bonds_set_how_much_fibres_bend_in_the_bed(ar6_beds):
    # Under the bed's own weight the fibres bend like beams: in the small-deflection regime
    # the bond angles (and S, eqs 5.1-5.2) scale as 1 / E_b, so 10x softer bonds bend ~10x
    # more (measured 6.5x: the softer bed also rearranges its load) and pack a little
    # denser (the paper's fig 15c trend). A bond law that ignored E_b, or with the wrong
    # power of it, fails the ratio window [4, 25].
    S = {E: float(analysis.mean_deformation_parameter(np.asarray(b.state.spheres.x)))
         for E, (_, b) in ar6_beds.items()}
    eps = {E: b.porosity for E, (_, b) in ar6_beds.items()}
    print("S by E_b:", S, "porosity:", eps)
    assert S[4.4e6] < 1e-3
    assert 4 < S[4.4e5] / S[4.4e6] < 25
    assert eps[4.4e5] < eps[4.4e6]


@pytest.mark.slow
def test_flexible_fibres_bend_and_pack_denser(ar6_beds):
    # Very flexible bonds (E_b 4.4e3 Pa, the paper's case 15) bend visibly (S ~ 0.04) and the
    # bed packs clearly denser than the stiff one (fig 15c: porosity falls below E_b 4.4e6).
    scene, bed = deposited_bed(40, 6, BOX, 0.6, E_b=4.4e3)
    S = float(analysis.mean_deformation_parameter(np.asarray(bed.state.spheres.x)))
    eps = _checks(scene, bed)
    print(f"E_b 4.4e3: S = {S:.4f}, porosity {eps:.4f}")
    assert S > 0.01
    assert eps < ar6_beds[4.4e6][1].porosity - 0.03


def test_a_bed_at_rest_high_up_is_not_settled_before_it_has_fallen():
    # Fibres start at rest; after a few chunks of a short chunk their rms speed g t is still
    # below settle_velocity (5 mm/s needs t > 0.5 ms), which the old rule took for settled.
    cfg = from_dict({"fibres": {"n_fibres": 20, "spheres_per_fibre": 3},
                     "material": {"E_c": 4.4e5, "E_b": 4.4e5},
                     "domain": {"size": [0.03, 0.06, 0.03]}, "dem": {"chunk_steps": 5},
                     "deposition": {"time": 0.004}, "gas": {"enabled": False},
                     "fidelity": {"precision": "float64"}})
    scene = build_scene(cfg)
    t_fall = free_fall_time(scene.state.spheres.x, float(scene.params.radius), 9.81)
    assert t_fall > 0.05
    bed = deposit_bed(scene, cfg.deposition, cfg.dem.chunk_steps, meter=NullMeter())
    assert bed.rms_speed < cfg.deposition.settle_velocity or bed.series["rms_speed"][0] < 5e-3
    assert not bed.settled                             # 4 ms of a 0.1 s fall
    assert bed.bed_height > 0.5 * float(np.asarray(scene.state.spheres.x)[..., 1].mean())


def test_settle_rule_and_stiffening_schedule():
    rule = SettleRule(min_time=0.1, rms_speed=5e-3, height_change=1e-5)
    assert not rule.settled(0.05, 1e-4, 0.02, 0.02)      # too early
    assert not rule.settled(0.2, 1e-2, 0.02, 0.02)       # still moving
    assert not rule.settled(0.2, 1e-4, 0.02, 0.0201)     # height still changing
    assert rule.settled(0.2, 1e-4, 0.02, 0.020005)
    E = stiffening_moduli(4.4e6, 4.4e9)
    assert E[-1] == 4.4e9 and len(E) == 6
    np.testing.assert_allclose(np.diff(np.log10(E)), 0.5, rtol=1e-12)
    assert stiffening_moduli(4.4e9, 4.4e9) == [] and stiffening_moduli(1e7, 2e7) == [2e7]
    assert math.isclose(free_fall_time(np.array([[[0.0, 0.101, 0.0]]]), 0.001, 10.0),
                        math.sqrt(0.02), rel_tol=1e-12)
