"""Drum, measured values and passes (DESIGN §7)."""
import numpy as np
import pytest

from compactor_sim import measures
from compactor_sim.drum import Settings
from compactor_sim.scene import (FILL, SUBGRADE, Layer, Scene, Simulation, calibrate_ground,
                                 standing_response)


def test_cmv_of_a_known_signal():
    ph = np.linspace(0, 40 * 2 * np.pi, 4000, endpoint=False)
    a = 10.0 * np.sin(ph) + 1.0 * np.sin(2 * ph + 0.3) + 0.5
    assert measures.cmv(a, ph) == pytest.approx(30.0, rel=1e-6)     # 300·1/10
    assert measures.subharmonic_ratio(a, ph) < 1e-3


def test_kb_recovers_a_spring_dashpot():
    t = np.linspace(0, 0.2, 800)
    z = 1e-3 * np.sin(2 * np.pi * 30 * t) + 0.01
    v = np.gradient(z, t)
    f = 60e6 * z + 2e5 * v + 5e4 - 6e5     # kB = 60 MN/m, c = 0.2 MN·s/m
    assert measures.drum_stiffness_mn_m(z, f, v) == pytest.approx(60.0, rel=1e-6)
    f_clip = np.maximum(f, 0.0)             # lift-off: only contact samples count
    assert measures.liftoff_fraction(f_clip) > 0
    assert np.isnan(measures.drum_stiffness_mn_m(z[:4], f[:4]))


@pytest.mark.parametrize('rho0', [1560.0, 1600.0])
def test_repeated_passes_diminishing_returns_below_rho_max(rho0):
    """Properties of the whole pass sequence, not of one pass: pass-to-pass kB and
    degree scatter by a few per cent between CPUs/library versions (threshold-driven
    compaction), so neighbouring passes are never compared with each other."""
    cal = calibrate_ground(FILL, rho0)       # 6 passes on a uniform strip
    doc = np.array(cal.doc_by_pass)
    gains = np.diff(np.concatenate([[rho0 / FILL.rho_max_kg_m3], doc]))
    assert np.all(gains > 0), gains
    # returns diminish: the first pass gains most, the last three together less than the second
    assert gains[0] > 1.5 * gains[1:].max(), gains
    assert gains[3:].mean() < 0.7 * gains[1:3].mean(), gains
    assert gains[-1] < 0.25 * gains[0], gains
    assert doc[-1] < 0.99                    # saturates below ρ_max
    # kB follows the compaction (first pass excepted: the drum is still sinking in):
    # the first pass reads lowest by far, the last three passes well above the second
    kb = np.array(cal.kb_by_pass)
    assert kb[1:].min() > 1.2 * kb[0], kb
    assert np.median(kb[3:]) > 1.1 * kb[1], kb


def test_cmv_and_kb_increase_as_the_ground_compacts():
    st = Settings(30.0, 1.2, 0.1)
    loose = standing_response(FILL, 0.80, st)
    mid = standing_response(FILL, 0.90, st)
    dense = standing_response(FILL, 0.97, st)
    assert loose['kb_mn_m'] < mid['kb_mn_m'] < dense['kb_mn_m']
    assert 10 < loose['kb_mn_m'] and dense['kb_mn_m'] < 150       # the ACE range, MN/m
    assert loose['cmv'] < dense['cmv'] and dense['cmv'] > 10


def test_liftoff_at_high_amplitude_on_stiff_ground():
    soft_small = standing_response(FILL, 0.80, Settings(30.0, 0.3, 0.1))
    stiff_big = standing_response(FILL, 0.98, Settings(30.0, 1.8, 0.1))
    assert soft_small['liftoff'] < 0.01
    assert stiff_big['liftoff'] > 0.3


def test_wall_ppv_decreases_with_distance():
    frozen = FILL.with_(p_c0_pa=1e9)
    sc = Scene(nx=50, nz=10, layers=[Layer(0.4, frozen, 1900.0),
                                     Layer(10.0, SUBGRADE.with_(p_c0_pa=1e9), 1900.0)])
    wall = sc.wall_x_m()
    ppv = {}
    for d in (1.5, 3.0, 6.0):
        x = wall - d
        sim = Simulation(sc, settings=Settings(30.0, 1.0, 0.1), lane=(x - 0.05, x + 0.05))
        sim.run_for(0.8)
        ppv[d] = max(w.wall_ppv_mm_s for w in sim.windows[2:])
    assert ppv[1.5] > 1.5 * ppv[3.0] > 0
    assert ppv[3.0] > 1.5 * ppv[6.0] > 0


def test_passes_back_and_forth_and_energy():
    sc = Scene(nx=20, nz=8, wall=False, lane_margin_m=0.6)
    sim = Simulation(sc, settings=Settings(30.0, 1.0, 1.5))
    xs = []
    while sim.drum.passes < 2:
        w = sim.step()
        if w:
            xs.append(w.x_m)
    assert max(xs) == pytest.approx(sim.drum.x_end_m, abs=0.05)
    assert min(xs[len(xs) // 2:]) < sim.drum.x_start_m + 0.3      # came back
    assert sim.drum.energy_j > 0
    s = sim.summary()
    assert s['passes'] == 2 and s['settlement_mm'] > 0 and 0.75 < s['doc_mean'] < 1.0


def test_lane_outside_grid_refused():
    with pytest.raises(ValueError, match='lane'):
        Simulation(Scene(nx=20, nz=8), lane=(0.0, 50.0))


def test_plate_compactor_compacts_and_can_lift_off():
    from compactor_sim.drum import Compactor
    plate = Compactor(drum_mass_kg=400.0, frame_mass_kg=100.0, plate_length_m=0.6)
    sc = Scene(nx=24, nz=8, wall=False, lane_margin_m=1.0)
    sim = Simulation(sc, compactor=plate, settings=Settings(45.0, 1.5, 0.3))
    sim.run_for(2.0)
    assert sim.grid.rho[:2].max() > 1650 and sim.summary()['settlement_mm'] > 1   # from 1560
    assert max(w.liftoff for w in sim.windows) > 0.2   # a light plate jumps
    assert plate.eccentric_moment_kg_m(Settings(45.0, 1.5, 0.3)) == pytest.approx(0.6)
