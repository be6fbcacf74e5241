"""Smart compactor against fixed settings on heterogeneous ground next to a wall.

Acceptance of a lane (as a compaction specification would put it): the
lift-mean degree of compaction under the track reaches the target on
average and on 90 % of the track within 1.5 points (p10 >= target - 0.015);
the wall's peak particle velocity stays under the limit the whole run.

The model is threshold-driven (compaction, lift-off, the wall guard), so the
comparison is asserted as a property over two wall limits, not as one
number: the smart run is accepted under each limit, and every fixed setting
either misses the target or breaks that limit.
"""
import pytest

from compactor_sim.controller import FixedController, SmartController
from compactor_sim.drum import Settings
from compactor_sim.runtime import site_classes
from compactor_sim.scene import (FILL, SUBGRADE, Layer, Scene, Simulation, calibrate_ground,
                                 meets_target, wall_scene)

TARGET = 0.94
PPV_LIMITS_MM_S = (35.0, 45.0)
PASS_BUDGET = 8
FIXED = [Settings(30.0, 1.2, 1.0),    # the nominal setting
         Settings(30.0, 0.6, 1.0),    # gentle
         Settings(50.0, 0.5, 1.0),    # high frequency
         Settings(40.0, 0.8, 0.6)]    # slow and medium


@pytest.fixture(scope='module')
def scene():
    return wall_scene()


@pytest.fixture(scope='module')
def smart_runs(scene):
    out = {}
    for limit in PPV_LIMITS_MM_S:
        ctrl = SmartController(scene.lane(), site_classes(), TARGET, ppv_limit_mm_s=limit,
                               wall_x_m=scene.wall_x_m(), max_passes=PASS_BUDGET)
        out[limit] = ctrl, Simulation(scene, controller=ctrl).run(max_passes=PASS_BUDGET)
    return out


@pytest.fixture(scope='module')
def fixed_runs(scene):
    return {str(st): Simulation(scene, controller=FixedController(st)).run(max_passes=PASS_BUDGET)
            for st in FIXED}


@pytest.mark.parametrize('limit', PPV_LIMITS_MM_S)
def test_smart_reaches_target_under_the_wall_limit(smart_runs, limit):
    ctrl, r = smart_runs[limit]
    assert meets_target(r, TARGET), r
    # the run's end judged the last pass (Simulation.run -> end_run): never 'compacting';
    # 'target reached' by the controller's own estimates (measured: so in cm_sim compactor
    # at 40 mm/s; at 45 a segment at the soft start of the lane estimated 0.935)
    assert r['passes'] <= PASS_BUDGET
    reached = ctrl.done | (ctrl.doc_estimate >= TARGET)
    assert ctrl.status == ('target reached' if reached.all() else 'pass budget used'), \
        (ctrl.status, ctrl.done, ctrl.doc_estimate)
    assert r['wall_ppv_peak_mm_s'] < limit, r
    assert r['crushed_kg_m3'] == 0.0
    # it identified the soft zone at the start of the lane and the fill towards the wall
    centres = [ctrl.x0 + (i + 0.5) * ctrl.segment_m for i in range(ctrl.nseg)]
    soft = [g for g, x in zip(ctrl.ground, centres) if x < 4.0]
    fill = [g for g, x in zip(ctrl.ground, centres) if x > 5.5]
    assert soft.count('soft_fill') > len(soft) / 2, ctrl.ground
    assert fill.count('fill') > len(fill) / 2, ctrl.ground
    # and held the amplitude down only towards the wall
    assert ctrl.cap[0] > 2 * ctrl.cap[-1], ctrl.cap


@pytest.mark.parametrize('limit', PPV_LIMITS_MM_S)
@pytest.mark.parametrize('setting', [str(s) for s in FIXED])
def test_each_fixed_setting_misses_or_breaks_and_costs_more(smart_runs, fixed_runs, limit,
                                                            setting):
    _, smart = smart_runs[limit]
    r = fixed_runs[setting]
    ok = meets_target(r, TARGET)
    within = r['wall_ppv_peak_mm_s'] < limit
    assert not (ok and within), r
    if ok:       # it got there only by shaking the wall: the smart run also cost less energy
        assert smart['energy_kj'] < r['energy_kj'], (smart, r)


def _dense_fill(rho_kg_m3=1800.0):
    return Scene(nx=26, nz=12, layers=[Layer(0.4, FILL, rho_kg_m3),
                                       Layer(10.0, SUBGRADE, 1900.0)],
                 wall=False, lane_margin_m=0.8)


def test_smart_avoids_over_compaction_that_heavy_passes_cause():
    """Dense fill: slow heavy passes at 50 Hz / 2 mm / 0.5 m/s (the drum far above the
    drum-ground resonance: moderate pressure, but many load cycles per cell) compact it,
    then the input energy breaks the structure (cells crush and loosen, by at most
    crush_loosening); the smart compactor, calibrated on that fill, reaches a high target
    and stops there, crushing nothing.

    Crushing is threshold-driven (it starts at a lane end, where the drum slows to turn,
    and spreads), so the heavy side is a property of most of six starts 1e-6 kg/m³ apart,
    not of one knife-edge run."""
    crushing = 0
    for k in range(6):
        heavy = Simulation(_dense_fill(1800.0 + 1e-6 * k), settings=Settings(50.0, 2.0, 0.5))
        heavy.degree_by_pass(6, 1.6, 3.6)
        crushing += heavy.grid.crushed_kg_m3 > 1.0
    assert crushing >= 4, f'only {crushing} of 6 heavy runs crushed'
    sc = _dense_fill()
    ctrl = SmartController(sc.lane(), [calibrate_ground(FILL, 1800.0)], 0.955, max_passes=8)
    sim = Simulation(sc, controller=ctrl)
    r = sim.run(max_passes=8)
    assert ctrl.status == 'target reached', (ctrl.status, r)
    assert r['crushed_kg_m3'] == 0.0 and r['doc_mean'] >= 0.955, r
