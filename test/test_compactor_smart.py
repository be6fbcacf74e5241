"""Smart compactor against fixed settings on heterogeneous ground next to a wall.

Acceptance of a lane (as a compaction specification would put it): the
lift-mean degree of compaction under the track reaches the target on
average and on 90 % of the track within 1.5 points (p10 >= target - 0.015);
the wall's peak particle velocity stays under the limit the whole run.
"""
import pytest

from compactor_sim.controller import FixedController, SmartController
from compactor_sim.drum import Settings
from compactor_sim.runtime import SOFT_RECIPE
from compactor_sim.scene import (FILL, SOFT_FILL, Simulation, calibrate_ground, meets_target,
                                 wall_scene)

TARGET = 0.94
PPV_LIMIT_MM_S = 40.0
PASS_BUDGET = 8


def reached(r):
    return meets_target(r, TARGET)


@pytest.fixture(scope='module')
def scene():
    return wall_scene()


@pytest.fixture(scope='module')
def smart_run(scene):
    classes = [calibrate_ground(FILL, 1560.0), calibrate_ground(SOFT_FILL, 1540.0, SOFT_RECIPE)]
    ctrl = SmartController(scene.lane(), classes, TARGET, ppv_limit_mm_s=PPV_LIMIT_MM_S,
                           wall_x_m=scene.wall_x_m(), max_passes=PASS_BUDGET)
    sim = Simulation(scene, controller=ctrl)
    return ctrl, sim.run(max_passes=PASS_BUDGET)


def test_smart_reaches_target_under_the_wall_limit(smart_run):
    ctrl, r = smart_run
    assert ctrl.status == 'target reached', (ctrl.status, r)
    assert reached(r), r
    assert r['wall_ppv_peak_mm_s'] < PPV_LIMIT_MM_S, r
    assert r['crushed_kg_m3'] == 0.0
    # it identified the soft zone at the start of the lane and the fill towards the wall
    centres = [ctrl.x0 + (i + 0.5) * ctrl.segment_m for i in range(ctrl.nseg)]
    soft = [g for g, x in zip(ctrl.ground, centres) if x < 4.0]
    fill = [g for g, x in zip(ctrl.ground, centres) if x > 5.5]
    assert soft.count('soft_fill') > len(soft) / 2, ctrl.ground
    assert fill.count('fill') > len(fill) / 2, ctrl.ground


@pytest.mark.parametrize('setting', [Settings(30.0, 1.2, 1.0),    # the nominal setting
                                     Settings(30.0, 0.6, 1.0),    # gentle
                                     Settings(50.0, 0.5, 1.0),    # high frequency
                                     Settings(40.0, 0.8, 0.6)],   # slow and medium
                         ids=str)
def test_each_fixed_setting_misses_or_breaks_and_costs_more(scene, smart_run, setting):
    _, smart = smart_run
    sim = Simulation(scene, controller=FixedController(setting))
    r = sim.run(max_passes=PASS_BUDGET)
    ok = reached(r)
    within = r['wall_ppv_peak_mm_s'] < PPV_LIMIT_MM_S
    assert not (ok and within), r
    if ok:       # it got there only by shaking the wall: the smart run was cheaper and quicker
        assert smart['energy_kj'] < r['energy_kj'] and smart['passes'] < r['passes']
