"""The run summary's machines: each diagnostics node's estimates against the simulator's
truth, detection delays and false alarms (no ROS import; diagnostics/plugin.py names it).

``machines(scenario, log)`` makes the rows from what the runner saw; ``machine_lines(rows)``
the text ``cm_sim run`` prints for them.
"""
import math
import re
from typing import Any

from cm_base.plugins import dash
from cm_base.status import MODAL_TRACKING, SENSOR_HEALTH, status_name_of

_MODE_HZ = re.compile(r'^mode_(\d+)_hz$')
TRUTH_TOPIC = 'gearbox/true_modes'    # the simulator's table of its true modes


def modes_of(values: dict) -> dict[int, float]:
    """{i: value} of mode_<i>_hz keys, ordered by i."""
    out = {}
    for k, v in values.items():
        m = _MODE_HZ.match(k)
        if m and isinstance(v, float) and v == v:
            out[int(m.group(1))] = v
    return dict(sorted(out.items()))


def _before(series: list[tuple], t: float, strict: bool = False) -> tuple | None:
    """Last entry of a time series [(t, ...)] at (or strictly before) t, else the first one."""
    best = None
    for item in series:
        if item[0] is not None and (item[0] < t if strict else item[0] <= t):
            best = item
    return best if best is not None else (series[0] if series else None)


def match_modes(true_hz: list[float], est_hz: list[float],
                tol: float = 0.05) -> list[tuple[float | None, float | None]]:
    """Pair each true frequency with the nearest estimate within ``tol`` (relative).

    Returns [(true, estimate or None)] in the order of ``true_hz``; a repeated true
    frequency (the planet pair) is matched once. Estimates left over are
    appended as (None, estimate).
    """
    left = sorted(est_hz)
    rows: list[tuple[float | None, float | None]] = []
    seen = set()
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


def machines(scenario: Any, log: Any) -> list[dict]:
    """One row per diagnostics node of ``scenario``: its modal-tracking status series in
    ``log`` (the runner's RunLog) against the truth of its namespace; times in sim s."""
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
        truth = log.tables.get(TRUTH_TOPIC, {}).get(ns, [])
        end = log.sim_time_s
        t_ref = t_crack if t_crack is not None else end
        before, after = _before(series, t_ref), _before(series, end)
        tb, ta = _before(truth, t_ref, strict=True), _before(truth, end)
        first, seen = {}, {}   # delays after the fault: in stream data, and until a status said so
        false_alarms = 0
        # sensor health's fault line -> (first, last) status time (s)
        sensor: dict[str, tuple[float, float]] = {}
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
            'true_before_hz': modes_of(tb[1]) if tb else {},
            'true_after_hz': modes_of(ta[1]) if ta else {},
            'est_before_hz': modes_of(before[2]) if before else {},
            'est_after_hz': modes_of(after[2]) if after else {},
            'level_end': series[-1][1] if series else 'none',
            'message_end': series[-1][3] if series else '',
            'crack_at_s': t_crack,
            'warn_delay_s': first.get('WARN'), 'error_delay_s': first.get('ERROR'),
            'error_status_delay_s': seen.get('ERROR'),
            'false_alarms_before_crack': false_alarms,
            'windows_analysed': (after[2].get('windows_analysed') if after else None),
            'sensor_faults': sensor,
        })
    return machines


def _err(true: float | None, est: float | None) -> float | None:
    return None if true is None or est is None else 100.0 * (est - true) / true


def machine_lines(rows: list[dict]) -> list[str]:
    """The summary text of ``machines`` rows: per machine its end level, true against
    estimated modes before and after the fault (Hz), the delays and the sensor faults."""
    lines = []
    for m in rows:
        lines.append('')
        lines.append(f"{m['name']} (hardware_id {m['hardware_id']}): {m['level_end']}"
                     f" - {m['message_end']}")
        lines.append('  true before  estimated  error %  |  true after  estimated  error %   (Hz)')
        before = match_modes(list(m['true_before_hz'].values()), list(m['est_before_hz'].values()))
        after = match_modes(list(m['true_after_hz'].values()), list(m['est_after_hz'].values()))
        for (tb, eb), (ta, ea) in zip(before + [(None, None)] * (len(after) - len(before)),
                                      after + [(None, None)] * (len(before) - len(after))):
            lines.append(f'  {dash(tb):>11} {dash(eb):>10} {dash(_err(tb, eb), "+.3f"):>8}  |'
                         f'  {dash(ta):>10} {dash(ea):>10} {dash(_err(ta, ea), "+.3f"):>8}')
        lines.append('  (-: not identified; a mode the input torque does not excite, such as'
                     ' the planet pair of identical planets, stays unseen)')
        if m['crack_at_s'] is not None:
            lines.append(f"  fault at {m['crack_at_s']:.2f} s: WARN after {dash(m['warn_delay_s'])} s,"
                         f" ERROR after {dash(m['error_delay_s'])} s of data"
                         f" (first ERROR status {dash(m['error_status_delay_s'])} s after);"
                         f" false alarms before it: {m['false_alarms_before_crack']}")
        for text, (a, b) in m.get('sensor_faults', {}).items():
            lines.append(f'  {text} (statuses {a:.1f}-{b:.1f} s; left out of the identification)')
    return lines
