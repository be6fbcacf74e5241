"""Numbers a run is judged by, from what the watcher saw (no ROS import).

``summarise(scenario, log)`` -> dict of machines and compactors;
``format_summary(summary)`` -> the table ``cm_sim run`` / ``cm_sim demo`` print.
"""
import math
import re

from cm_base.status import MODAL_TRACKING, SENSOR_HEALTH, status_name_of

_MODE_HZ = re.compile(r'^mode_(\d+)_hz$')


def _modes(values):
    """{i: value} of mode_<i>_hz keys, ordered by i."""
    out = {}
    for k, v in values.items():
        m = _MODE_HZ.match(k)
        if m and isinstance(v, float) and v == v:
            out[int(m.group(1))] = v
    return dict(sorted(out.items()))


def _before(series, t, strict=False):
    """Last entry of a time series [(t, ...)] at (or strictly before) t, else the first one."""
    best = None
    for item in series:
        if item[0] is not None and (item[0] < t if strict else item[0] <= t):
            best = item
    return best if best is not None else (series[0] if series else None)


def match_modes(true_hz, est_hz, tol=0.05):
    """Pair each true frequency with the nearest estimate within ``tol`` (relative).

    Returns [(true, estimate or None)] in the order of ``true_hz``; a repeated true
    frequency (the planet pair) is matched once. Estimates left over are
    appended as (None, estimate).
    """
    left = sorted(est_hz)
    rows, seen = [], set()
    for f in true_hz:
        key = round(f, 3)
        cand = [e for e in left if abs(e - f) <= tol * f]
        if cand and key not in seen:
            e = min(cand, key=lambda e: abs(e - f))
            left.remove(e)
            rows.append((f, e))
        else:
            rows.append((f, None))
        seen.add(key)
    return rows + [(None, e) for e in left]


def summarise(scenario, log):
    crack = next((e for e in log.events if e[1].label in ('crack', 'fault')), None)
    if crack is None and log.events:
        crack = log.events[0]
    t_crack = crack[0] if crack else None
    machines = []
    # each diagnostics node's tasks, by the names they give themselves (status_name_of):
    # levels and modes from modal tracking, the channels set aside from sensor health
    watched = sorted((status_name_of(spec.path, MODAL_TRACKING), spec.namespace.strip('/'),
                      status_name_of(spec.path, SENSOR_HEALTH))
                     for spec in scenario.nodes if spec.executable == 'diagnostics')
    for name, ns, health in watched:
        series = log.estimates.get(name, [])
        truth = log.true_modes.get(ns, [])
        end = log.sim_time_s
        t_ref = t_crack if t_crack is not None else end
        before, after = _before(series, t_ref), _before(series, end)
        tb, ta = _before(truth, t_ref, strict=True), _before(truth, end)
        first, seen = {}, {}   # delays after the fault: in stream data, and until a status said so
        false_alarms = 0
        sensor = {}    # sensor health's fault line -> (first, last) status time (s)
        for t, _, values, *_ in log.estimates.get(health, []):
            for text in filter(None, str(values.get('sensor_faults') or '').split('; ')):
                if t is not None:
                    sensor[text] = (sensor.get(text, (t, t))[0], t)
        for t, level, values, *_ in series:
            if t is None:
                continue
            if t_crack is not None and t >= t_crack:
                for lv in ('WARN', 'ERROR'):
                    if lv not in seen and (level == lv or (lv == 'WARN' and level == 'ERROR')):
                        seen[lv] = t - t_crack
                        # the end of the data window that raised the level (diagnostics'
                        # level_since_s, a stream time); statuses only go out every
                        # publish_period_s of wall time, which is several s of sim time
                        since = values.get('level_since_s')
                        data_t = (since - log.epoch_s if isinstance(since, float)
                                  and math.isfinite(since) else t)
                        first[lv] = max(0.0, min(data_t, t) - t_crack)
            elif level in ('WARN', 'ERROR'):
                false_alarms += 1
        machines.append({
            'name': name, 'hardware_id': series[-1][4] if series else '',
            'true_before_hz': _modes(tb[1]) if tb else {},
            'true_after_hz': _modes(ta[1]) if ta else {},
            'est_before_hz': _modes(before[2]) if before else {},
            'est_after_hz': _modes(after[2]) if after else {},
            'level_end': series[-1][1] if series else 'none',
            'message_end': series[-1][3] if series else '',
            'crack_at_s': t_crack,
            'warn_delay_s': first.get('WARN'), 'error_delay_s': first.get('ERROR'),
            'error_status_delay_s': seen.get('ERROR'),
            'false_alarms_before_crack': false_alarms,
            'windows_analysed': (after[2].get('windows_analysed') if after else None),
            'sensor_faults': sensor,
        })
    compactors = []
    for ns, series in sorted(log.compactor.items()):
        last = series[-1][1] if series else {}
        compactors.append({
            'namespace': ns,
            'degree_of_compaction': last.get('degree_of_compaction'),
            # compactor/state labels (compactor_sim.runtime.STATE_FIELDS; energy in J)
            'mean_density_kg_m3': last.get('mean_density'),
            'energy_kj': None if last.get('energy') is None else last['energy'] / 1e3,
            'wall_ppv_max_mm_s': max((v.get('wall_ppv') or 0.0 for _, v in series),
                                     default=None),
            'settlement_mm': last.get('settlement'),
            'passes': last.get('pass'),
            'samples': len(series),
        })
    return {'scenario': scenario.name, 'sim_time_s': log.sim_time_s, 'wall_s': log.wall_s,
            'bag': log.bag, 'events': [(t, e.node, e.set, ok, reason)
                                       for t, e, ok, reason in log.events],
            'machines': machines, 'compactors': compactors, 'exit_codes': log.exit_codes}


def _err(true, est):
    return None if true is None or est is None else 100.0 * (est - true) / true


def _fmt(v, spec='.2f'):
    return '-' if v is None else format(v, spec)


def format_summary(s):
    lines = [f"scenario {s['scenario']}: {s['sim_time_s']:.1f} s simulated in "
             f"{s['wall_s']:.1f} s wall ({s['sim_time_s'] / max(s['wall_s'], 1e-9):.1f}x real time)"]
    for t, node, values, ok, reason in s['events']:
        lines.append(f"  t={t:7.2f} s  {node}: {values}  " + ('applied' if ok else f'REFUSED: {reason}'))
    for m in s['machines']:
        lines.append('')
        lines.append(f"{m['name']} (hardware_id {m['hardware_id']}): {m['level_end']}"
                     f" - {m['message_end']}")
        lines.append('  true before  estimated  error %  |  true after  estimated  error %   (Hz)')
        before = match_modes(list(m['true_before_hz'].values()), list(m['est_before_hz'].values()))
        after = match_modes(list(m['true_after_hz'].values()), list(m['est_after_hz'].values()))
        for (tb, eb), (ta, ea) in zip(before + [(None, None)] * (len(after) - len(before)),
                                      after + [(None, None)] * (len(before) - len(after))):
            lines.append(f'  {_fmt(tb):>11} {_fmt(eb):>10} {_fmt(_err(tb, eb), "+.3f"):>8}  |'
                         f'  {_fmt(ta):>10} {_fmt(ea):>10} {_fmt(_err(ta, ea), "+.3f"):>8}')
        lines.append('  (-: not identified; a mode the input torque does not excite, such as'
                     ' the planet pair of identical planets, stays unseen)')
        if m['crack_at_s'] is not None:
            lines.append(f"  fault at {m['crack_at_s']:.2f} s: WARN after {_fmt(m['warn_delay_s'])} s,"
                         f" ERROR after {_fmt(m['error_delay_s'])} s of data"
                         f" (first ERROR status {_fmt(m['error_status_delay_s'])} s after);"
                         f" false alarms before it: {m['false_alarms_before_crack']}")
        for text, (a, b) in m.get('sensor_faults', {}).items():
            lines.append(f'  {text} (statuses {a:.1f}-{b:.1f} s; left out of the identification)')
    for c in s['compactors']:
        lines.append('')
        name = c['namespace'] or 'compactor'
        doc = c['degree_of_compaction']
        lines.append(f"{name}: degree of compaction {_fmt(None if doc is None else 100 * doc, '.1f')} %,"
                     f" mean density {_fmt(c['mean_density_kg_m3'], '.0f')} kg/m^3,"
                     f" settlement {_fmt(c['settlement_mm'], '.1f')} mm,"
                     f" passes {_fmt(c['passes'], '.0f')}, energy {_fmt(c['energy_kj'], '.1f')} kJ,"
                     f" max wall PPV {_fmt(c['wall_ppv_max_mm_s'])} mm/s")
    if s['bag']:
        lines.append('')
        lines.append(f"recording: {s['bag']}")
    return '\n'.join(lines)
