"""Numbers a run is judged by, from what the watcher saw (no ROS import).

``summarise(scenario, log)`` -> dict of machines and compactors;
``format_summary(summary)`` -> the table ``cm_sim run`` / ``cm_sim demo`` print.
"""
import re

_MODE_HZ = re.compile(r'^mode_(\d+)_hz$')


def _modes(values):
    """{i: value} of mode_<i>_hz keys, ordered by i."""
    out = {}
    for k, v in values.items():
        m = _MODE_HZ.match(k)
        if m and isinstance(v, float) and v == v:
            out[int(m.group(1))] = v
    return dict(sorted(out.items()))


def _before(series, t):
    """Last entry of a time series [(t, ...)] at or before t (or the first one)."""
    best = None
    for item in series:
        if item[0] is not None and item[0] <= t:
            best = item
    return best if best is not None else (series[0] if series else None)


def _namespace_of(status_name):
    node = status_name.split(':')[0]
    return node.rsplit('/', 1)[0] if '/' in node else ''


def summarise(scenario, log):
    crack = next((e for e in log.events if e[1].label in ('crack', 'fault')), None)
    if crack is None and log.events:
        crack = log.events[0]
    t_crack = crack[0] if crack else None
    machines = []
    for name, series in sorted(log.estimates.items()):
        if not name.endswith('modal tracking'):
            continue
        ns = _namespace_of(name)
        truth = log.true_modes.get(ns, [])
        end = log.sim_time_s
        t_ref = t_crack if t_crack is not None else end
        before, after = _before(series, t_ref), _before(series, end)
        tb, ta = _before(truth, t_ref), _before(truth, end)
        first = {}
        false_alarms = 0
        for t, level, *_ in series:
            if t is None:
                continue
            if t_crack is not None and t >= t_crack:
                for lv in ('WARN', 'ERROR'):
                    if lv not in first and (level == lv or (lv == 'WARN' and level == 'ERROR')):
                        first[lv] = t - t_crack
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
            'false_alarms_before_crack': false_alarms,
            'windows_analysed': (after[2].get('windows_analysed') if after else None),
        })
    compactors = []
    for ns, series in sorted(log.compactor.items()):
        last = series[-1][1] if series else {}
        compactors.append({
            'namespace': ns,
            'degree_of_compaction': last.get('degree_of_compaction'),
            'mean_density_kg_m3': last.get('mean_density_kg_m3'),
            'energy_kj': last.get('energy_kj'),
            'wall_ppv_max_mm_s': max((v.get('wall_ppv_mm_s', 0.0) for _, v in series),
                                     default=None),
            'settlement_mm': last.get('settlement_mm'),
            'passes': last.get('passes'),
            'samples': len(series),
        })
    return {'scenario': scenario.name, 'sim_time_s': log.sim_time_s, 'wall_s': log.wall_s,
            'bag': log.bag, 'events': [(t, e.node, e.set, ok, reason)
                                       for t, e, ok, reason in log.events],
            'machines': machines, 'compactors': compactors, 'exit_codes': log.exit_codes}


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
        lines.append('  mode   true before   est before   true after   est after  (Hz)')
        tb, eb, ta, ea = (m['true_before_hz'], m['est_before_hz'], m['true_after_hz'],
                          m['est_after_hz'])
        for i in sorted(set(tb) | set(eb) | set(ta) | set(ea)):
            lines.append(f'  {i:4d} {_fmt(tb.get(i)):>13} {_fmt(eb.get(i)):>12} '
                         f'{_fmt(ta.get(i)):>12} {_fmt(ea.get(i)):>11}')
        if m['crack_at_s'] is not None:
            lines.append(f"  fault at {m['crack_at_s']:.2f} s: WARN after {_fmt(m['warn_delay_s'])} s,"
                         f" ERROR after {_fmt(m['error_delay_s'])} s;"
                         f" false alarms before it: {m['false_alarms_before_crack']}")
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
