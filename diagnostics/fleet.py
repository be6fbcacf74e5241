"""Fleet-wide offline analysis of recordings (``cm_sim fleet-analyze``), no ROS import.

Lives in diagnostics/ because it is ``cm_sim analyze`` (diagnostics/cli.py) run over
many bags: the same ModalMonitor, called through :func:`run_monitor`, the one place
that knows the monitor's interface. This module builds the tasks, runs them (in
this process, or on a Dask cluster through a ``distributed.Client``), groups the
results per machine and computes drift and alarms. Everything a task returns is
plain data (dicts, lists, floats), so the sequential and the distributed runs can
be compared exactly.

Machine identity: the namespace of the sample-block topic, i.e. the topic name
before ``gearbox/vibration`` without its slashes (``/gb3/gearbox/vibration`` ->
``gb3``); a bag holding several such topics (a whole fleet recorded at once) gives
one stream per machine. A topic without a namespace (``/gearbox/vibration``) takes
the bag's name (file name without ``.mcap``, or the folder's name).

Time: a window's time is its last sample's time stamp (the ``time`` column, ROS
time in seconds since the epoch as ``gearbox_sim`` writes it); machines' windows
are ordered by it across bags.

Tasks and baseline continuity (three passes, each a set of independent tasks):

1. inspect: one task per bag reads its summary (topics, log-time range); a bag that
   cannot be read is reported by name with the reason and left out. An unfinished
   bag (writer killed) is read through the reader's own recovery
   (:class:`recording.reader.BagReader`, as ``cm_sim bag recover`` does) and its
   recovery line is reported.
2. baseline: per machine, one task on its earliest stream learns the baseline from
   the first ``window_s + (baseline_windows + 2) * hop_s`` seconds of data, exactly
   as ``cm_sim analyze`` would (median frequency per mode over the first
   ``baseline_windows`` windows).
3. analyse: every stream is cut in chunks of ``chunk_s`` seconds of log time
   (:data:`DEFAULT_CHUNK_S`); each chunk is one task, analysed against its
   machine's baseline from pass 2 (so the 20th bag of gb3 compares with what gb3
   looked like at the start, not with itself). A chunk also reads ``window_s`` of
   data before its start (warm-up), so that its first window is a full one; only
   windows ending inside the chunk are kept. The alarm detector's hysteresis
   starts afresh in each chunk; an alarm still on at a chunk's last window and on
   again at the next chunk's first window of the same bag is one episode.

Alarms: episodes of consecutive windows at WARN or ERROR (the monitor's detector),
with the first and last window time, the worst level, the largest shift and its mode,
and whether a new mode (not in the baseline) was seen.

Drift per day: per mode, the least-squares slope of the chunks' median frequency
shift (%) against their mid time (days); given only when the machine's chunks span
at least :data:`MIN_DRIFT_SPAN_DAYS`.
"""
import math
import os
import sys
import time
from dataclasses import asdict, dataclass

import numpy as np

from cm_base.errors import MissingDependency
from cm_base.messages import LayoutError, msg_to_table
from recording.errors import BagError
from recording.reader import BagReader

DEFAULT_CHUNK_S = 600.0          # a long bag is analysed in 10-minute tasks
MIN_DRIFT_SPAN_DAYS = 1.0        # a slope over less than a day says nothing per day
TOPIC_SUFFIX = 'gearbox/vibration'
LEVEL_NAMES = ('OK', 'WARN', 'ERROR', 'STALE')


@dataclass(frozen=True)
class FleetSettings:
    """Monitor settings (as ``cm_sim analyze``) and the task size."""
    window_s: float = 10.0
    nperseg: int = 8192
    band_hz: tuple = (50.0, 400.0)
    baseline_windows: int = 5
    warn_shift_percent: float = 0.5
    error_shift_percent: float = 5.0
    hop_s: float = 1.0
    chunk_s: float = DEFAULT_CHUNK_S
    time_channel: str = 'time'
    input_channel: str = 'input_torque'

    def check(self):
        """ValueError with the reason for an impossible value."""
        for name in ('window_s', 'hop_s', 'chunk_s', 'warn_shift_percent',
                     'error_shift_percent'):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f'{name} must be a positive number, got {v!r}')
        if self.nperseg < 16:
            raise ValueError(f'nperseg must be at least 16, got {self.nperseg}')
        if self.baseline_windows < 1:
            raise ValueError(f'baseline_windows must be at least 1, got {self.baseline_windows}')
        lo, hi = self.band_hz
        if not 0 <= lo < hi:
            raise ValueError(f'band_hz must be 0 <= LO < HI, got {lo:g} {hi:g}')
        if self.chunk_s < self.window_s:
            raise ValueError(f'chunk_s ({self.chunk_s:g}) must be at least window_s '
                             f'({self.window_s:g})')
        return self


class FleetError(Exception):
    """A user error of the whole run (nothing to analyse); one line."""


# ----------------------------------------------------------------------------- the monitor

def run_monitor(data, names, settings, baseline_hz=None, block_id=None):
    """THE coupling point with :mod:`diagnostics.monitor`: analyse one table of samples
    as ``cm_sim analyze`` does (diagnostics/record.py: missing rows and NaN/inf samples
    are gaps, the rate comes from the record's spacing, the rows go to the monitor block
    by block). ``block_id`` (n,) starts a block where it changes (the bag's messages;
    None: one block). Returns (windows as plain dicts, learned or given baseline
    frequencies or None). ValueError for an unusable table."""
    from diagnostics.detector import NAMES
    from diagnostics.monitor import ModalMonitor, MonitorConfig
    from diagnostics.record import condition_record, dropped_before, feed_record
    s = settings
    tc, ic = s.time_channel, s.input_channel
    missing = [c for c in (tc, ic) if c not in names]
    if missing:
        raise ValueError(f'missing column(s) {", ".join(missing)}')
    resp = [c for c in names if c not in (tc, ic)]
    cols = [names.index(c) for c in [ic] + resp]
    keep, gaps = condition_record(data[:, names.index(tc)], data[:, cols], [ic] + resp)
    if np.count_nonzero(keep) < 2:
        raise ValueError('fewer than two rows with a finite sample')
    fs = gaps.sample_rate_hz
    cfg = MonitorConfig(sample_rate_hz=fs, nperseg=s.nperseg, window_s=s.window_s,
                        hop_s=s.hop_s, band_hz=tuple(s.band_hz),
                        baseline_windows=s.baseline_windows, baseline_hz=baseline_hz,
                        warn_shift_percent=s.warn_shift_percent,
                        error_shift_percent=s.error_shift_percent)
    mon = ModalMonitor(len(resp), True, cfg, channel_names=[ic] + resp)
    blocks = np.zeros(len(data), dtype=np.int64) if block_id is None else block_id
    results = feed_record(mon, data[keep, names.index(tc)], data[keep][:, cols],
                          blocks[keep], dropped_before(data[:, cols], keep))
    windows = [{'t_end_s': float(r.t_end_s), 'level': NAMES[r.level],
                'baseline_ready': bool(r.report.baseline_ready),
                'modes': [{'mode': m.index + 1, 'freq_hz': _num(m.freq_hz),
                           'baseline_hz': _num(m.baseline_hz),
                           'shift_percent': _num(m.shift_percent), 'new': bool(m.is_new)}
                          for m in r.report.modes]}
               for r in results]
    learned = None
    if mon.tracker.baseline_ready:
        learned = [float(m.baseline_hz) for m in mon.tracker.tracks if not m.is_new]
    return windows, learned


def _num(x):
    return float(x) if np.isfinite(x) else None


# ----------------------------------------------------------------------------- tasks

def machine_of(topic, bag_path):
    """Machine identity of a sample-block topic (module docstring)."""
    ns = topic[:-len(TOPIC_SUFFIX)].strip('/') if topic.endswith(TOPIC_SUFFIX) else ''
    if ns:
        return ns
    base = os.path.basename(os.path.normpath(bag_path))
    return base[:-5] if base.endswith('.mcap') else base


def inspect_bag(path):
    """Task of pass 1: {'path', 'error', 'recoveries', 'streams': [{topic, machine,
    start_ns, end_ns, messages}]}; never raises for a bad bag."""
    out = {'path': path, 'error': None, 'recoveries': [], 'streams': []}
    try:
        with BagReader(path) as bag:
            info = bag.info()
            out['recoveries'] = [str(r) for r in bag.recoveries]
            for t in info.topics:
                if t.type == 'std_msgs/msg/Float64MultiArray' and t.name.endswith(TOPIC_SUFFIX) \
                        and t.count:
                    out['streams'].append({'topic': t.name, 'machine': machine_of(t.name, path),
                                           'start_ns': int(info.start_ns),
                                           'end_ns': int(info.end_ns), 'messages': t.count})
        if not out['streams']:
            out['error'] = f'no */{TOPIC_SUFFIX} sample blocks'
    except BagError as exc:
        out['error'] = str(exc)
    except Exception as exc:   # a damaged file must not stop the fleet run
        out['error'] = f'{type(exc).__name__}: {exc}'
    return out


def read_stream(path, topic, from_ns=None, to_ns=None, keep_from_ns=None):
    """Sample blocks of ``topic`` with log time in [from_ns, to_ns): (table, names,
    time of the first sample logged at or after ``keep_from_ns``, (rows,) index of each
    row's block); table None if none."""
    blocks, names, keep_t = [], None, None
    with BagReader(path) as bag:
        for m in bag.messages([topic]):
            if from_ns is not None and m.log_time_ns < from_ns:
                continue
            if to_ns is not None and m.log_time_ns >= to_ns:
                break
            try:
                table, cols = msg_to_table(m.decode(), row_label='samples')
            except LayoutError:
                continue     # a malformed block is skipped, as cm_sim analyze does
            if names is None:
                names = cols
            if cols != names:
                continue
            if keep_t is None and (keep_from_ns is None or m.log_time_ns >= keep_from_ns):
                keep_t = _first_finite(table[:, names.index('time')]) if 'time' in names \
                    else None
            blocks.append(table)
    if not blocks:
        return None, names, None, None
    block_id = np.repeat(np.arange(len(blocks)), [len(b) for b in blocks])
    return np.concatenate(blocks), names, keep_t, block_id


def _first_finite(t):
    finite = t[np.isfinite(t)]
    return float(finite[0]) if len(finite) else None


def learn_baseline(machine, path, topic, start_ns, settings):
    """Task of pass 2: {'machine', 'baseline_hz' or None, 'error'}."""
    learn_s = settings.window_s + (settings.baseline_windows + 2) * settings.hop_s
    try:
        data, names, _, block_id = read_stream(path, topic, None,
                                               start_ns + int(learn_s * 1e9))
        if data is None:
            raise ValueError(f'no usable blocks on {topic}')
        _, baseline = run_monitor(data, names, settings, block_id=block_id)
        err = None if baseline else f'no baseline learnt from the first {learn_s:g} s'
    except Exception as exc:
        baseline, err = None, f'{type(exc).__name__}: {exc}'
    return {'machine': machine, 'baseline_hz': baseline, 'error': err}


def plan_chunks(inspections, settings):
    """Chunk tasks of pass 3 from pass 1: list of dicts (machine, path, topic, chunk,
    start_ns, end_ns (None = to the end), read_from_ns)."""
    step = int(settings.chunk_s * 1e9)
    warm = int(settings.window_s * 1e9)
    tasks = []
    for ins in inspections:
        if ins['error']:
            continue
        for s in ins['streams']:
            n = max(1, math.ceil((s['end_ns'] - s['start_ns'] + 1) / step))
            for k in range(n):
                a = s['start_ns'] + k * step
                tasks.append({'machine': s['machine'], 'path': ins['path'], 'topic': s['topic'],
                              'chunk': k, 'chunks': n, 'start_ns': a,
                              'end_ns': None if k == n - 1 else a + step,
                              'read_from_ns': None if k == 0 else a - warm})
    return tasks


def analyse_chunk(task, baseline_hz, settings):
    """Task of pass 3: the chunk's windows against the machine's baseline."""
    out = {**task, 'windows': [], 'error': None}
    try:
        data, names, keep_t, block_id = read_stream(
            task['path'], task['topic'], task['read_from_ns'], task['end_ns'], task['start_ns'])
        if data is None and task['chunks'] == 1:
            out['error'] = f'no usable blocks on {task["topic"]}'
        elif data is not None and keep_t is not None:   # else: a gap in a long recording
            windows, _ = run_monitor(data, names, settings, baseline_hz, block_id)
            out['windows'] = [w for w in windows if w['t_end_s'] >= keep_t]
            if not windows and task['chunks'] == 1:
                out['error'] = f'shorter than one {settings.window_s:g} s window'
    except Exception as exc:
        out['error'] = f'{type(exc).__name__}: {exc}'
    return out


# ----------------------------------------------------------------------------- running

class TextProgress:
    """A plain text bar on a stream (stderr): ``label [#####.....] 12/50``."""

    def __init__(self, stream=None, width=30):
        self.stream = sys.stderr if stream is None else stream
        self.width = width

    def __call__(self, label, done, total):
        if done < total and not getattr(self.stream, 'isatty', lambda: False)():
            return    # a log file gets the finished bar of each pass only
        fill = int(round(self.width * done / total)) if total else self.width
        end = '\n' if done >= total else ''
        self.stream.write(f'\r{label:<9} [{"#" * fill}{"." * (self.width - fill)}] '
                          f'{done}/{total}{end}')
        self.stream.flush()


def local_cluster(n_workers):
    """A LocalCluster of ``n_workers`` single-threaded processes on 127.0.0.1, no
    dashboard, with distributed's statistical profiler off: it samples every worker
    thread's stack every 10 ms under the GIL, and made these many-small-array tasks
    1.5-2x slower here (bench_fleet_analyze.py). Its logs are silenced up to ERROR (a
    worker's heartbeat racing the shutdown logs a traceback); a task's failure reaches
    the summary by name (:func:`_map`). Returns (cluster, client)."""
    import logging

    dask, distributed = dask_modules()
    with dask.config.set({'distributed.worker.profile.enabled': False}):
        cluster = distributed.LocalCluster(
            n_workers=n_workers, threads_per_worker=1, processes=True, host='127.0.0.1',
            dashboard_address=None, silence_logs=logging.CRITICAL)
    return cluster, distributed.Client(cluster)


DASK_MISSING = "needs dask and distributed: pip install 'dask[distributed]'"


def dask_modules():
    """(dask, distributed). Optional: no rosdep key, so a ROS install may lack them (a
    run with no client needs neither); MissingDependency says what to install."""
    try:
        import dask
        import distributed
    except ImportError:
        raise MissingDependency(DASK_MISSING) from None
    return dask, distributed


def warm_up():
    """Import what the tasks use (run on each worker once, e.g. ``client.run``)."""
    import rclpy.serialization  # noqa: F401  (CDR decoding of the blocks)

    import cm_base.messages  # noqa: F401
    import diagnostics.monitor  # noqa: F401
    import recording.reader  # noqa: F401
    return os.getpid()


def _failed(fn, args, exc):
    """What a task that died (worker lost, unpicklable result ...) stands for."""
    why = f'task failed: {type(exc).__name__}: {exc}'
    if fn is inspect_bag:
        return {'path': args[0], 'error': why, 'recoveries': [], 'streams': []}
    if fn is learn_baseline:
        return {'machine': args[0], 'baseline_hz': None, 'error': why}
    return {**args[0], 'windows': [], 'error': why}


def _map(client, progress, label, fn, args_list):
    """fn(*args) for each args, in order: in this process, or as Dask tasks; a task
    that fails as a whole gives its error result instead of stopping the run."""
    total, out = len(args_list), []
    if progress and total:
        progress(label, 0, total)
    if client is None:
        for i, args in enumerate(args_list):
            out.append(fn(*args))
            if progress:
                progress(label, i + 1, total)
        return out
    if not total:
        return []
    futures = client.map(fn, *zip(*args_list), pure=False)
    for i, _ in enumerate(dask_modules()[1].as_completed(futures)):
        if progress:
            progress(label, i + 1, total)
    for f, args in zip(futures, args_list):
        try:
            out.append(f.result())
        except Exception as exc:
            out.append(_failed(fn, args, exc))
    return out


def analyse_fleet(paths, settings=FleetSettings(), client=None, progress=None):
    """The whole run: the summary dict (see :func:`summarize`). ``client``: a
    ``distributed.Client`` (None = sequential, in this process)."""
    settings.check()
    inspections = _map(client, progress, 'inspect', inspect_bag, [(p,) for p in paths])
    first = {}
    for ins in inspections:
        for s in ins['streams'] if not ins['error'] else ():
            if s['machine'] not in first or (s['start_ns'], ins['path']) < \
                    (first[s['machine']][2], first[s['machine']][0]):
                first[s['machine']] = (ins['path'], s['topic'], s['start_ns'])
    machines = sorted(first)
    baselines = _map(client, progress, 'baseline', learn_baseline,
                     [(m, *first[m], settings) for m in machines])
    base = {b['machine']: b for b in baselines}
    tasks = [t for t in plan_chunks(inspections, settings) if base[t['machine']]['baseline_hz']]
    chunks = _map(client, progress, 'analyse', analyse_chunk,
                  [(t, base[t['machine']]['baseline_hz'], settings) for t in tasks])
    return summarize(inspections, baselines, chunks, settings)


# ----------------------------------------------------------------------------- summary

def summarize(inspections, baselines, chunks, settings):
    """Per machine: bags in time order, baseline, modes (last frequency, shift, drift
    per day), alarms; plus the failed and recovered bags. Plain data (JSON-ready)."""
    failed = [{'path': i['path'], 'error': i['error']} for i in inspections if i['error']]
    failed += [{'path': c['path'], 'error': f'{c["topic"]} chunk {c["chunk"] + 1}/{c["chunks"]}: '
                f'{c["error"]}'} for c in chunks if c['error']]
    recovered = [{'path': i['path'], 'recovery': r} for i in inspections for r in i['recoveries']]
    machines = []
    for b in sorted(baselines, key=lambda b: b['machine']):
        mine = sorted((c for c in chunks if c['machine'] == b['machine'] and c['windows']),
                      key=lambda c: (c['windows'][0]['t_end_s'], c['path'], c['chunk']))
        entry = {'machine': b['machine'], 'baseline_hz': b['baseline_hz'],
                 'error': b['error'], 'bags': [], 'windows': 0, 'modes': [], 'alarms': [],
                 'series': []}
        if b['error']:
            failed.append({'path': b['machine'], 'error': f'baseline: {b["error"]}'})
        for c in mine:
            if c['path'] not in entry['bags']:
                entry['bags'].append(c['path'])
            entry['windows'] += len(c['windows'])
            for a in _alarms(c):
                prev = entry['alarms'][-1] if entry['alarms'] else None
                if prev and prev['bag'] == a['bag'] and prev['chunk_end'] and a['chunk_start'] \
                        and prev['chunk'] + 1 == a['chunk']:   # one episode across a chunk cut
                    prev.update(end_s=a['end_s'], chunk=a['chunk'], chunk_end=a['chunk_end'],
                                new_mode=prev['new_mode'] or a['new_mode'])
                    if LEVEL_NAMES.index(a['level']) > LEVEL_NAMES.index(prev['level']):
                        prev['level'] = a['level']
                    if abs(a['shift_percent']) > abs(prev['shift_percent']):
                        prev['shift_percent'], prev['mode'] = a['shift_percent'], a['mode']
                else:
                    entry['alarms'].append(a)
            entry['series'] += [{'t_end_s': w['t_end_s'], 'level': w['level'],
                                 'freq_hz': [m['freq_hz'] for m in w['modes']]}
                                for w in c['windows']]
        if mine:
            entry['first_s'] = mine[0]['windows'][0]['t_end_s']
            entry['last_s'] = mine[-1]['windows'][-1]['t_end_s']
            entry['modes'] = _modes(mine, b['baseline_hz'] or [])
            levels = [a['level'] for a in entry['alarms']]
            entry['worst'] = max(levels, key=LEVEL_NAMES.index) if levels else 'OK'
        machines.append(entry)
    return {'settings': asdict(settings), 'machines': machines,
            'failed': sorted(failed, key=lambda f: (f['path'], f['error'])),
            'recovered': sorted(recovered, key=lambda r: r['path']), 'bags': len(inspections)}


def _alarms(chunk):
    """Episodes of a level above OK in one chunk: start/end time, peak level, largest
    shift and its mode."""
    out, cur = [], None
    last = len(chunk['windows']) - 1
    for k, w in enumerate(chunk['windows']):
        if w['level'] in ('WARN', 'ERROR'):
            shifts = [(abs(m['shift_percent']), m['shift_percent'], m['mode'])
                      for m in w['modes'] if m['shift_percent'] is not None and not m['new']]
            big = max(shifts, default=(0.0, 0.0, None))
            if cur is None:
                cur = {'start_s': w['t_end_s'], 'end_s': w['t_end_s'], 'level': w['level'],
                       'shift_percent': big[1], 'mode': big[2], 'bag': chunk['path'],
                       'new_mode': False, 'chunk': chunk['chunk'], 'chunk_start': k == 0}
                out.append(cur)
            cur['end_s'] = w['t_end_s']
            cur['chunk_end'] = k == last
            cur['new_mode'] = cur['new_mode'] or any(m['new'] for m in w['modes'])
            if LEVEL_NAMES.index(w['level']) > LEVEL_NAMES.index(cur['level']):
                cur['level'] = w['level']
            if big[0] > abs(cur['shift_percent']):
                cur['shift_percent'], cur['mode'] = big[1], big[2]
        else:
            cur = None
    return out


def _modes(chunks, baseline_hz):
    """Per baseline mode: last frequency, shift and drift per day (module docstring)."""
    out = []
    for i, f0 in enumerate(baseline_hz):
        mids, meds, last = [], [], None
        for c in chunks:
            s = [w['modes'][i]['shift_percent'] for w in c['windows']
                 if len(w['modes']) > i and w['modes'][i]['shift_percent'] is not None]
            if s:
                mids.append(0.5 * (c['windows'][0]['t_end_s'] + c['windows'][-1]['t_end_s']))
                meds.append(float(np.median(s)))
                last = meds[-1]
        drift = None
        if len(mids) >= 2 and (mids[-1] - mids[0]) / 86400.0 >= MIN_DRIFT_SPAN_DAYS:
            days = (np.asarray(mids) - mids[0]) / 86400.0
            drift = float(np.polyfit(days, meds, 1)[0])
        out.append({'mode': i + 1, 'baseline_hz': f0,
                    'last_hz': None if last is None else f0 * (1 + last / 100.0),
                    'last_shift_percent': last, 'drift_percent_per_day': drift,
                    'drift_hz_per_day': None if drift is None else f0 * drift / 100.0})
    return out


def _utc(t_s):
    return time.strftime('%Y-%m-%d %H:%M:%S', time.gmtime(t_s))


def _f(x, fmt):
    return '-' if x is None else format(x, fmt)


def format_tables(summary):
    """The per-machine tables (text)."""
    lines = []
    for m in summary['machines']:
        if not m['windows']:
            lines.append(f'{m["machine"]}: no analysed windows' +
                         (f' ({m["error"]})' if m['error'] else ''))
            continue
        lines.append(f'{m["machine"]}: {len(m["bags"])} bag(s), {m["windows"]} windows, '
                     f'{_utc(m["first_s"])} .. {_utc(m["last_s"])} UTC, worst {m["worst"]}')
        lines.append(f'  {"mode":>4} {"baseline Hz":>11} {"last Hz":>9} {"shift %":>8} '
                     f'{"drift %/day":>12} {"drift Hz/day":>13}')
        for d in m['modes']:
            lines.append(f'  {d["mode"]:>4} {d["baseline_hz"]:>11.2f} '
                         f'{_f(d["last_hz"], ".2f"):>9} {_f(d["last_shift_percent"], "+.2f"):>8} '
                         f'{_f(d["drift_percent_per_day"], "+.4f"):>12} '
                         f'{_f(d["drift_hz_per_day"], "+.4f"):>13}')
        if not m['alarms']:
            lines.append('  alarms: none')
        for a in m['alarms']:
            what = (f'mode {a["mode"]} {a["shift_percent"]:+.2f} %' if a['mode'] else '') + \
                (' new mode' if a['new_mode'] else '')
            lines.append(f'  alarm {a["level"]:<5} {_utc(a["start_s"])} .. {_utc(a["end_s"])} '
                         f'UTC  {what}  ({os.path.basename(a["bag"])})')
    for r in summary['recovered']:
        lines.append(f'recovered: {r["recovery"]}')
    for f in summary['failed']:
        lines.append(f'FAILED {f["path"]}: {f["error"]}')
    return '\n'.join(lines) + '\n'


def plot_report(summary, path):
    """Report image: frequency trend per machine (each mode), alarm starts marked."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.dates as mdates
    import matplotlib.pyplot as plt
    ms = [m for m in summary['machines'] if m['series']]
    fig, axes = plt.subplots(max(1, len(ms)), 1, figsize=(10, 2.2 * max(1, len(ms))),
                             sharex=True, squeeze=False)
    for ax, m in zip(axes[:, 0], ms):
        t = np.array([s['t_end_s'] for s in m['series']]) / 86400.0   # matplotlib days
        for i, f0 in enumerate(m['baseline_hz'] or []):
            f = np.array([s['freq_hz'][i] if len(s['freq_hz']) > i and s['freq_hz'][i]
                          is not None else np.nan for s in m['series']])
            ax.plot(t, 100 * (f - f0) / f0, '.', ms=3, label=f'mode {i + 1} ({f0:.1f} Hz)')
        for a in m['alarms']:
            ax.axvline(a['start_s'] / 86400.0, color='red' if a['level'] == 'ERROR'
                       else 'orange', lw=1.0)
        ax.set_ylabel('shift %')
        ax.set_title(f'{m["machine"]}: worst {m.get("worst", "OK")}, '
                     f'{len(m["alarms"])} alarm(s) (vertical lines)', fontsize=9, loc='left')
        ax.legend(fontsize=7, loc='lower left')
        ax.grid(alpha=0.3)
    axes[-1, 0].xaxis.set_major_formatter(mdates.DateFormatter('%Y-%m-%d'))
    axes[-1, 0].set_xlabel('date (UTC)')
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
