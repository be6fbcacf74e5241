"""Typed configuration (issue 30 item 3), no ROS: each core's frozen config checks its
fields with errors naming them; the parameter tables map their values onto the configs;
one reconfigure with several changes simulates what the setters one by one do."""
import dataclasses

import numpy as np
import pytest

from compactor_sim.node_params import TABLE as COMPACTOR
from diagnostics.monitor import MonitorConfig
from diagnostics.node_params import TABLE as DIAGNOSTICS, monitor_config
from gearbox_sim.config import SimulatorConfig
from gearbox_sim.faults import Crack
from gearbox_sim.node_params import TABLE as GEARBOX
from gearbox_sim.simulator import GearboxSimulator


@pytest.mark.parametrize('change,words', [
    ({'sample_rate_hz': -1.0}, 'sample_rate_hz must be > 0'),
    ({'noise_rel': float('nan')}, 'noise_rel must be finite'),
    ({'mesh_factors': (1.0, 2.0)}, 'mesh_factors needs 6 values'),
    ({'mesh_stiffness_variation': 1.0}, 'mesh_stiffness_variation must be < 1'),
    ({'mesh_wave': 'square'}, 'mesh wave must be one of'),
    ({'torque_band_hz': (100.0, 101.0)}, 'torque band'),
    ({'crack': Crack(mesh='sun_planet_9')}, 'crack mesh must be one of'),
])
def test_simulator_config_names_the_bad_field(change, words):
    with pytest.raises(ValueError, match=words):
        SimulatorConfig(**change)
    with pytest.raises(ValueError, match=words):     # a replace is checked again
        dataclasses.replace(SimulatorConfig(), **change)


def test_simulator_config_is_frozen_and_normalised():
    cfg = SimulatorConfig(mesh_factors=(0.9,), seed=3)
    assert cfg.mesh_factors == (0.9,) * 6 and isinstance(cfg.sample_rate_hz, float)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.noise_rel = 0.1


def test_the_gearbox_table_defaults_are_the_config_defaults():
    cfg = GEARBOX.config(GEARBOX.defaults() | {'mesh_factors': [1.0] * 6})
    assert cfg.simulator == SimulatorConfig()
    assert cfg.block_period_s == GEARBOX['block_size'].default / 5000.0
    values = GEARBOX.defaults() | {'mesh_factors': [1.0] * 6, 'crack_mesh': 'ring_planet_2',
                                   'crack_gear': 'ring', 'mesh_wave': 'cosine',
                                   'mesh_stiffness_factor': 0.8, 'torque_band_high_hz': 900.0}
    sim = GEARBOX.config(values).simulator
    assert sim.crack.mesh == 'ring_planet_2' and sim.crack.shape == 'cosine'
    assert sim.stiffness_factor == 0.8 and sim.torque_band_hz == (0.0, 900.0)


def test_one_reconfigure_simulates_what_the_setters_do_one_by_one():
    a, b = GearboxSimulator(seed=5), GearboxSimulator(seed=5)
    a.step(300)
    b.step(300)
    a.set_sample_rate(6000.0)
    a.set_stiffness_factor(0.9)
    a.set_backlash(True, 0.05)
    a.set_crack('sun_planet_2', 0.3, onset_s=0.0)
    b.reconfigure(dataclasses.replace(
        b.config, sample_rate_hz=6000.0, stiffness_factor=0.9, backlash_enabled=True,
        backlash_mm=0.05, crack=Crack(mesh='sun_planet_2', depth=0.3, onset_s=0.0)))
    assert a.config == b.config
    np.testing.assert_array_equal(a.step(400), b.step(400))


def test_a_refused_reconfigure_changes_nothing():
    sim = GearboxSimulator()
    before = sim.config
    with pytest.raises(ValueError, match='too low'):
        sim.reconfigure(dataclasses.replace(before, sample_rate_hz=500.0, noise_rel=0.3))
    with pytest.raises(ValueError, match='seed is fixed'):
        sim.reconfigure(dataclasses.replace(before, seed=1))
    assert sim.config is before and sim.noise_rel == 0.0


@pytest.mark.parametrize('change,words', [
    ({'warn_shift_percent': 6.0}, 'below error_shift_percent'),
    ({'nperseg': 1001}, 'nperseg must be even'),
    ({'nperseg': 32}, 'nperseg must be >= 64'),
    ({'method': 'fft'}, "method 'fft'"),
    ({'baseline_hz': [10.0, -2.0]}, 'baseline_hz must be finite frequencies'),
])
def test_monitor_config_names_the_bad_setting(change, words):
    with pytest.raises(ValueError, match=words):
        MonitorConfig(**change)


def test_the_diagnostics_values_map_onto_the_monitor_config():
    v = DIAGNOSTICS.defaults() | {'nperseg': 0, 'band_min_hz': 5.0, 'hop_s': 2.0}
    cfg = monitor_config(v, 2000.0)
    assert cfg.nperseg is None and cfg.hop_s == 2.0 and cfg.band_hz == (5.0, 800.0)
    assert not cfg.window_auto        # a band given: the window stays as set
    auto = monitor_config(DIAGNOSTICS.defaults(), 2000.0)
    assert auto.band_hz is None and auto.window_auto
    assert auto.warn_shift_percent == MonitorConfig().warn_shift_percent


def test_compactor_config_requests_only_what_changed():
    v = COMPACTOR.defaults()
    old = COMPACTOR.config(v)
    new = COMPACTOR.config(v | {'frequency_hz': 35.0, 'smart_mode': True,
                                'real_time_factor': 2.0})
    assert new.changed_requests(old) == {'frequency_hz': 35.0, 'smart': True}
    assert old.request()['target'] == v['target_degree_of_compaction']
    assert dict(new.rates_hz)['accel'] == 1.0 / v['accel_block_s']
    with pytest.raises(ValueError, match='over_compaction_hold_s'):
        COMPACTOR.config(v | {'over_compaction_hold_s': 0.0})
