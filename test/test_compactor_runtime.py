"""CompactorRun (what the node publishes), without ROS."""
import numpy as np
import pytest

from compactor_sim.drum import Settings
from compactor_sim.runtime import ACCEL_COLUMNS, STATE_FIELDS, CompactorRun, RunConfig

SMALL = dict(nx=40, nz=10, wall_gap_m=1.4, soft_zone_to_m=3.0)


def test_state_accel_and_density():
    run = CompactorRun(RunConfig(**SMALL), Settings(30.0, 1.2, 1.0))
    run.step(0.5)
    st = run.state()
    assert tuple(st) == STATE_FIELDS
    assert st['time'] > 0.49 and st['energy'] > 0 and st['smart_mode'] == 0.0
    acc = run.take_accel()
    assert acc.shape[1] == len(ACCEL_COLUMNS) and acc.shape[0] == int(round(0.5 / run.sim.dt_s))
    assert run.take_accel().shape[0] == 0
    assert run.density_field().shape == (10, 40) and run.density_field().dtype == np.float32


def test_first_and_run_up_windows_are_not_published():
    run = CompactorRun(RunConfig(**SMALL), Settings(30.0, 1.2, 1.0))
    run.step(0.21)                         # the first window (run-up from rest) has closed
    assert run.sim.windows and not run.sim.windows[0].steady
    st = run.state()
    assert np.isnan(st['cmv']) and np.isnan(st['kb']) and np.isnan(st['drum_mode'])
    run.step(0.8)
    st = run.state()
    assert np.isfinite(st['kb']) and st['kb'] > 5 and st['drum_mode'] in (0.0, 1.0, 2.0, 3.0)
    assert run.status()[2]['drum_mode'] in ('contact', 'partial lift-off', 'double jump',
                                            'chaotic')


def test_status_wall_limit_liftoff_target():
    run = CompactorRun(RunConfig(**SMALL), Settings(30.0, 1.2, 1.0), ppv_limit_mm_s=0.5)
    run.step(4.0)                  # the drum is 2.4 m from the wall by then
    assert run.status()[:2] == ('ERROR', 'wall limit')
    dense = RunConfig(**SMALL, fill_rho_kg_m3=1900.0, soft_rho_kg_m3=1900.0)
    run = CompactorRun(dense, Settings(30.0, 1.8, 1.0), liftoff_limit=0.2, ppv_limit_mm_s=1e3)
    run.step(1.0)
    assert run.status()[:2] == ('WARN', 'lift-off')
    run = CompactorRun(dense, Settings(30.0, 0.3, 1.0), target=0.9, ppv_limit_mm_s=1e3)
    run.step(1.0)
    assert run.status()[:2] == ('OK', 'target reached')
    run = CompactorRun(RunConfig(**SMALL), Settings(30.0, 0.3, 1.0), target=0.95, ppv_limit_mm_s=1e3)
    run.step(0.5)
    assert run.status()[:2] == ('OK', 'compacting')


def test_runtime_requests_switch_mode_and_settings():
    run = CompactorRun(RunConfig(**SMALL), Settings(30.0, 1.2, 1.0))
    run.request(amplitude_mm=0.6, frequency_hz=40.0)
    run.step(0.6)
    assert abs(run.sim.drum.amplitude_mm - 0.6) < 0.02
    run.calibrate()
    run.request(smart=True, target=0.93)
    run.step(0.1)
    assert run.smart_active and run.sim.controller.target == 0.93
    assert run.status()[2]['mode'] == 'smart'
    run.request(smart=False)
    run.step(0.1)
    assert not run.smart_active and run.sim.settings.frequency_hz == 40.0


def test_status_over_compaction_when_the_ground_crushes():
    """status() is a pure read: the over-compaction warning follows the simulated time of
    the last crushing (RunConfig.over_compaction_hold_s), never how often it is called."""
    cfg = RunConfig(**SMALL, over_compaction_hold_s=0.5)
    # the whole ground made brittle at once collapses violently: no wall limit here
    run = CompactorRun(cfg, Settings(30.0, 1.2, 1.0), ppv_limit_mm_s=1e9)
    run.step(0.3)
    assert run.status()[1] != 'over-compaction'
    g = run.sim.grid                                   # make the fill brittle at run time
    g._p_crush[:] = 60e3
    run.step(0.5)
    assert g.crushed_kg_m3 > 0
    first = run.status()
    assert first[:2] == ('WARN', 'over-compaction')
    assert [run.status()[:2] for _ in range(3)] == [first[:2]] * 3   # reading changes nothing
    g._p_crush[:] = g.params.p_crush_pa[:] = 1e9       # no more crushing from now on
    g.params.crush_energy_ratio[:] = 1e9               # (by peak stress nor input energy)
    run.step(0.1)
    crushed = g.crushed_kg_m3
    run.step(cfg.over_compaction_hold_s + 0.2)
    assert g.crushed_kg_m3 == crushed
    assert run.status()[1] != 'over-compaction'


def test_run_config_refuses_a_non_positive_hold():
    with pytest.raises(ValueError, match='over_compaction_hold_s'):
        RunConfig(over_compaction_hold_s=0.0)


def test_one_jumping_window_among_liftoff_ones_is_no_liftoff_status():
    """lift-off is reported when most steady windows of the last LIFTOFF_HOLD_S lifted off
    or jumped, not on a single window's mode (the status flickered with it)."""
    from compactor_sim.runtime import LIFTOFF_HOLD_S
    from compactor_sim import measures
    dense = RunConfig(**SMALL, fill_rho_kg_m3=1900.0, soft_rho_kg_m3=1900.0)
    run = CompactorRun(dense, Settings(30.0, 1.8, 1.0), liftoff_limit=0.99, ppv_limit_mm_s=1e3)
    run.step(1.6)
    steady = [w for w in run.sim.windows if w.steady]
    assert len(steady) >= 4
    recent = [w for w in steady if w.time_s > steady[-1].time_s - LIFTOFF_HOLD_S]
    jumping = sum(w.mode >= measures.DOUBLE_JUMP for w in recent)
    assert (run.status()[1] == 'lift-off') == (2 * jumping > len(recent)), \
        [w.mode for w in recent]
    for w in recent:                   # one jumping window among partial lift-off ones
        w.mode = measures.LIFTOFF
    recent[-1].mode = measures.DOUBLE_JUMP
    assert run.status()[1] != 'lift-off'
    for w in recent:
        w.mode = measures.DOUBLE_JUMP
    assert run.status()[:2] == ('WARN', 'lift-off')
