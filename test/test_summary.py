"""The run summary: truth matched to estimates by frequency, detection delays, false alarms."""
from condition_monitoring_sim.graph import RunLog
from condition_monitoring_sim.scenario import Event, load_scenario
from condition_monitoring_sim.summary import format_summary, summarise
from diagnostics.run_summary import match_modes


def test_match_modes_pairs_nearest_and_leaves_unexcited_modes_empty():
    rows = match_modes([151.3, 151.3, 167.45, 249.9], [249.8, 167.5])
    assert rows == [(151.3, None), (151.3, None), (167.45, 167.5), (249.9, 249.8)]
    # a split planet pair: both halves can be matched, an extra estimate is kept
    rows = match_modes([140.0, 151.3, 167.45], [151.0, 140.2, 300.0])
    assert rows == [(140.0, 140.2), (151.3, 151.0), (167.45, None), (None, 300.0)]


def test_summarise_delays_and_false_alarms():
    sc = load_scenario('uniform_crack')
    log = RunLog(sim_time_s=60.0, wall_s=15.0)
    log.events = [(30.0, Event(30.0, 'gearbox_sim', {'mesh_stiffness_factor': 0.8}, 'crack'),
                   True, '')]
    log.tables['gearbox/true_modes'] = {'': [(0.0, {'time': 0.0, 'mode_1_hz': 167.45, 'mode_2_hz': 249.9}),
                          (30.0, {'time': 30.0, 'mode_1_hz': 149.77, 'mode_2_hz': 223.5})]}
    name = 'diagnostics: modal tracking'
    est = lambda f1, f2: {'mode_1_hz': f1, 'mode_2_hz': f2}  # noqa: E731
    log.estimates[name] = [(10.0, 'OK', est(167.4, 249.9), 'ok', 'gb1'),
                           (20.0, 'WARN', est(167.4, 249.9), 'blip', 'gb1'),
                           (29.0, 'OK', est(167.5, 249.8), 'ok', 'gb1'),
                           (32.0, 'WARN', est(160.0, 240.0), 'shift', 'gb1'),
                           (34.5, 'ERROR', est(149.8, 223.4), 'crack', 'gb1'),
                           (59.0, 'ERROR', est(149.8, 223.4), 'crack', 'gb1')]
    (m,) = summarise(sc, log)['machines']
    assert m['warn_delay_s'] == 2.0 and m['error_delay_s'] == 4.5
    assert m['false_alarms_before_crack'] == 1
    assert m['true_before_hz'] == {1: 167.45, 2: 249.9}
    assert m['true_after_hz'] == {1: 149.77, 2: 223.5}
    assert m['est_before_hz'] == {1: 167.5, 2: 249.8}
    text = format_summary(summarise(sc, log))
    assert 'ERROR after 4.50 s of data (first ERROR status 4.50 s after)' in text
    assert '223.40' in text

    # With diagnostics' level_since_s (a stream time: epoch + sim time) the delay is that of the
    # data window that raised the level, not of the status that happened to carry it.
    log.epoch_s = 1.7e9
    kv = dict(est(149.8, 223.4), level_since_s=1.7e9 + 33.25)
    log.estimates[name][4] = (34.5, 'ERROR', kv, 'crack', 'gb1')
    log.estimates[name][3] = (32.0, 'WARN', dict(est(160.0, 240.0), level_since_s=float('nan')),
                              'shift', 'gb1')
    (m,) = summarise(sc, log)['machines']
    assert m['warn_delay_s'] == 2.0                     # nan: the status time stands
    assert abs(m['error_delay_s'] - 3.25) < 1e-9 and m['error_status_delay_s'] == 4.5


def test_sensor_faults_are_listed_with_the_statuses_that_carried_them():
    sc = load_scenario('uniform_crack')
    log = RunLog(sim_time_s=60.0, wall_s=15.0)
    fault = 'sensor planet_1: gain step x10 at 12.0 s'
    log.estimates['diagnostics: modal tracking'] = [
        (t, 'OK', {}, 'modes at baseline', 'gb1') for t in (10.0, 13.0, 20.0, 40.0)]
    # the sensor health task's status carries the fault, at its own level
    log.estimates['diagnostics: sensor health'] = [(10.0, 'OK', {'sensor_faults': ''}, 'ok', 'gb1'),
                           (13.0, 'WARN', {'sensor_faults': fault}, fault, 'gb1'),
                           (20.0, 'WARN', {'sensor_faults': fault}, fault, 'gb1'),
                           (40.0, 'OK', {'sensor_faults': ''}, 'ok', 'gb1')]
    (m,) = summarise(sc, log)['machines']
    assert m['sensor_faults'] == {fault: (13.0, 20.0)}
    assert m['false_alarms_before_crack'] == 0 and m['level_end'] == 'OK'   # tracking's level
    assert f'  {fault} (statuses 13.0-20.0 s; left out of the identification)' in \
        format_summary(summarise(sc, log)).splitlines()
