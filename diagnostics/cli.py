"""``cm_sim analyze``: offline modal tracking of a recording (bag) or a sample table (CSV).

A bag's labelled sample blocks (``gearbox/vibration`` by default) are joined in
log-time order; a CSV is read as below.

The CSV is what ``cm_sim bag export BAG --topic /gearbox/vibration --csv OUT``
writes: a header of channel names (``time,input_torque,sun,planet_1,..,carrier``)
and one row per sample. The same streaming monitor as the ``diagnostics`` node
runs over it (same defaults), window by window, and a table of the windows is
printed: stream time, level, tracked mode frequencies and shifts.

Missing samples are gaps (diagnostics/record.py): rows absent, or with a NaN/inf time
or no finite used channel, are left out; a NaN/inf in one channel is a gap of that
channel only (the others keep their sample); the rate comes from the whole record's
spacing, and what each channel misses (samples, % and gaps) is said on stderr and, with
``--json``, in a first line ``{"missing": ...}``. The monitor is fed block by block as
the node is (a bag's messages; a CSV in CSV_BLOCK_S blocks), so per-block checks such
as the silent or constant channel judge the same data as live; sensor health
(diagnostics/sensor_health.py) names faulty channels per window ('[sensor ...]',
``sensor_faults`` in --json) and leaves them out of the identification.
"""
import csv
import json
import sys

import numpy as np

from cm_base.errors import CliError
from cm_base.messages import LayoutError, msg_to_table
from cm_base.params import dataclass_defaults
from cm_base.paths import check_output, path_problem
from diagnostics.monitor import MonitorConfig
from diagnostics.node_params import TABLE
from diagnostics.survey import coverage_words
from recording.errors import BagError
from recording.reader import BagReader

_M = dataclass_defaults(MonitorConfig)   # the monitor's defaults, as the node's
_N = TABLE.defaults()
# A CSV has no message boundaries: it is fed in blocks of this length (s), of the order
# a live node is given (a gearbox sends 0.02 s, a fleet's 0.25 s), never as one block
CSV_BLOCK_S = 0.5


def register(subparsers):
    p = subparsers.add_parser(
        'analyze', help='modal tracking and crack detection on a recording (bag or CSV)',
        description=__doc__, formatter_class=_raw())
    p.add_argument('csv', metavar='SOURCE',
                   help="a bag (.mcap or bag folder) or a CSV with a header row "
                        "(e.g. from 'cm_sim bag export')")
    p.add_argument('--topic', help='bag topic of the sample blocks (default: '
                                   '*/gearbox/vibration), or, with --fields, a topic of any type')
    p.add_argument('--fields', default=None, metavar='A.B,C.D',
                   help='with --topic: numeric fields of its messages (dotted names as '
                        "'cm_sim bag export' writes them, e.g. linear_acceleration.x,"
                        'linear_acceleration.y), one sample per message, timed by '
                        'header.stamp (else the log time); decoded from the bag\'s own '
                        'schemas, installed or not. Output-only unless --input-channel '
                        'names one of them')
    p.add_argument('--time-channel', default=_N['time_channel'], help='column of sample times (s)')
    p.add_argument('--input-channel', default=None,
                   help="measured input column(s), comma-separated (several: multi-input "
                        f"FRFs); '' = output-only (SSI-cov); default {_N['input_channel']}, "
                        "with --fields ''")
    p.add_argument('--response-channels', default='',
                   help='comma-separated response columns (default: all but time and input)')
    p.add_argument('--window-s', type=float, default=None,
                   help=f"analysis window (s; default {_M['window_s']:g}, lengthened once the "
                        f"survey has found a mode below the derived band, at most "
                        f"{_M['window_max_s']:g} s; given, or with --band-hz, it is kept)")
    p.add_argument('--nperseg', type=int, default=None,
                   help='Welch segment length (samples; default: derived from the stream)')
    p.add_argument('--band-hz', type=float, nargs=2, default=None, metavar=('LO', 'HI'),
                   help='analysed band (Hz; default: derived, up to 0.4 x sample rate)')
    p.add_argument('--hop-s', type=float, default=None,
                   help='time between analyses (s; default: window / 10)')
    p.add_argument('--steady-hops', type=int, default=_M['steady_hops'],
                   help='while steady, fit the long window every this many hops (the short '
                        'window at every hop; default %(default)s; 1 = a window per hop)')
    p.add_argument('--baseline-windows', type=int, default=None,
                   help='windows to learn the baseline (default: derived)')
    p.add_argument('--baseline-hz', type=float, nargs='+', default=None,
                   help='baseline frequencies from a model instead of learning them')
    p.add_argument('--warn-shift-percent', type=float, default=_M['warn_shift_percent'])
    p.add_argument('--error-shift-percent', type=float, default=_M['error_shift_percent'])
    p.add_argument('--every', type=int, default=1, help='print every N-th window')
    p.add_argument('--json', action='store_true', help='one JSON object per window instead')
    p.add_argument('--uff', metavar='OUT.uff',
                   help='also write the last window\'s FRFs (UFF dataset 58; output-only: '
                        'the responses\' PSDs) and identified modes (dataset 55) with pyuff')
    p.add_argument('--summary', action='store_true',
                   help='only the configuration, the modes found (frequency, damping, '
                        'uncertainty, windows seen in) and the alarm count')
    p.set_defaults(func=cmd_analyze)
    return p


def _raw():
    import argparse
    return argparse.RawDescriptionHelpFormatter


def read_bag_table(path, topic=None):
    """(array, [column names], (rows,) message index) of every labelled sample block of
    ``topic`` in a bag (default: the first topic ending in gearbox/vibration); CliError
    if unusable."""
    try:
        with BagReader(path) as bag:
            names = [t.name for t in bag.topics() if t.type == 'std_msgs/msg/Float64MultiArray']
            topic = topic or next((n for n in names if n.endswith('gearbox/vibration')), None)
            if topic not in names:
                other = {t.name: t.type for t in bag.topics()}.get(topic)
                hint = (f'; {topic} is {other}: name its numeric fields with --fields, e.g. '
                        f'--fields a.x,a.y as `cm_sim bag export` names them') if other else ''
                raise CliError(f'{path}: no sample-block topic {topic or "gearbox/vibration"} '
                               f'(Float64MultiArray topics: {", ".join(names) or "none"}){hint}')
            blocks, columns, skipped = [], None, 0
            for _, _, _, msg in bag.read([topic]):
                try:
                    table, cols = msg_to_table(msg, row_label='samples')
                except LayoutError:
                    skipped += 1
                    continue
                if columns is None:
                    columns = cols
                if cols != columns:
                    skipped += 1
                    continue
                blocks.append(table)
    except BagError as exc:
        raise CliError(str(exc)) from None
    if not blocks:
        raise CliError(f'{path}: no usable blocks on {topic}')
    if skipped:
        print(f'{path}: skipped {skipped} malformed block(s) on {topic}', file=sys.stderr)
    block_id = np.repeat(np.arange(len(blocks)), [len(b) for b in blocks])
    return np.concatenate(blocks), columns, block_id


def read_bag_fields(path, topic, fields, time_channel):
    """(array, [time_channel] + fields, None) of one topic of any type, one row per
    message (recording.schemas.topic_fields); CliError if unusable."""
    from recording.errors import BagError
    from recording.reader import BagReader
    from recording.schemas import topic_fields
    if not topic:
        raise CliError('--fields needs --topic: the topic whose messages hold them')
    if time_channel in fields:
        raise CliError(f'--fields: {time_channel} is the time column (--time-channel)')
    try:
        with BagReader(path) as bag:
            t_ns, values, clock = topic_fields(bag, topic, fields)
    except BagError as exc:
        raise CliError(f'{path}: {exc}') from None
    # messages arrive in log-time order; the sensor's stamps may be in another (transport
    # jitter, several publishers): put them in stamp order, a repeated stamp kept once
    order = np.argsort(t_ns, kind='stable')
    t_ns, values = t_ns[order], values[order]
    keep = np.concatenate([[True], np.diff(t_ns) != 0])
    repeated = int(len(keep) - np.count_nonzero(keep))
    print(f'{path}: {len(t_ns)} messages of {topic}, timed by {clock}'
          + (f'; {repeated} with a repeated stamp left out' if repeated else ''),
          file=sys.stderr)
    return (np.column_stack([t_ns[keep] / 1e9, values[keep]]), [time_channel] + list(fields),
            None)


def read_table(path, topic=None, fields=None, time_channel='time'):
    """(array (rows, cols), [column names], (rows,) message index or None) of a bag's
    sample blocks, of chosen ``fields`` of a bag topic, or of a CSV with a header;
    CliError if unusable."""
    import os
    from diagnostics.uff import UffError, is_uff, read_time_histories
    if fields:
        return read_bag_fields(path, topic, fields, time_channel)
    if is_uff(path):
        problem = path_problem(path)
        if problem:
            raise CliError(problem)
        try:
            data, names = read_time_histories(path, time_channel)
        except UffError as exc:
            raise CliError(f'{path}: {exc}') from None
        return data, names, None
    if path.endswith('.mcap') or os.path.isdir(path):
        return read_bag_table(path, topic)
    try:
        with open(path, newline='') as f:
            header = next(csv.reader(f), None)
            if not header:
                raise CliError(f'{path}: empty file')
            data = np.loadtxt(f, delimiter=',', ndmin=2)
    except OSError as exc:
        raise CliError(f'cannot read {path}: {exc.strerror or exc}') from None
    except ValueError as exc:
        raise CliError(f'{path}: not a numeric table after the header ({exc})') from None
    names = [h.strip() for h in header]
    if data.size == 0:
        raise CliError(f'{path}: no samples')
    if data.shape[1] != len(names):
        raise CliError(f'{path}: {len(names)} header names for {data.shape[1]} columns')
    return data, names, None


def cmd_analyze(args):
    from diagnostics.detector import NAMES
    from diagnostics.monitor import ModalMonitor, MonitorConfig
    from diagnostics.record import condition_record, dropped_before, feed_record
    from diagnostics.uff import is_uff
    if args.uff:
        check_output(args.uff, [args.csv])   # before the analysis: refused at once
    fields = [f.strip() for f in (args.fields or '').split(',') if f.strip()]
    if args.fields is not None and not fields:
        raise CliError('--fields: no field names given')
    tc = args.time_channel
    data, names, block_id = read_table(args.csv, args.topic, fields, tc)
    # a robot's topic or a UFF file has no input_torque: output-only unless one is named
    ins_text = args.input_channel if args.input_channel is not None else \
        ('' if fields or is_uff(args.csv) else _N['input_channel'])
    ins = [c.strip() for c in ins_text.split(',') if c.strip()]
    resp = [c.strip() for c in args.response_channels.split(',') if c.strip()] or \
        [c for c in names if c != tc and c not in ins]
    missing = [c for c in [tc] + ins + resp if c not in names]
    if missing:
        raise CliError(f'{args.csv}: missing column(s) {", ".join(missing)} '
                       f'(columns: {", ".join(names)})')
    cols = [names.index(c) for c in ins + resp]
    try:
        keep, gaps = condition_record(data[:, names.index(tc)], data[:, cols], ins + resp)
    except ValueError as exc:
        raise CliError(f'{args.csv}: {exc}') from None
    if np.count_nonzero(keep) < 2:
        worst = max(gaps.channels, key=lambda c: gaps.channels[c][0])
        raise CliError(f'{args.csv}: fewer than two rows with a finite sample ({worst} '
                       f'misses {gaps.channels[worst][1]:.1f} % of its samples)')
    if gaps.any():
        print(f'{args.csv}: {gaps.line()}', file=sys.stderr)
    fs = gaps.sample_rate_hz
    t = data[keep, names.index(tc)]
    if block_id is None:   # a CSV: blocks of CSV_BLOCK_S on the record's sample grid
        block_id = np.rint((t - t[0]) * fs).astype(np.int64) // max(1, round(CSV_BLOCK_S * fs))
    else:
        block_id = block_id[keep]
    auto = args.window_s is None and args.band_hz is None
    try:    # MonitorConfig checks its settings; the monitor the rest
        cfg = MonitorConfig(
            sample_rate_hz=fs, nperseg=args.nperseg, window_auto=auto,
            window_s=_M['window_s'] if auto else args.window_s or _M['window_s'],
            band_hz=None if args.band_hz is None else tuple(args.band_hz),
            hop_s=args.hop_s, steady_hops=args.steady_hops,
            baseline_windows=args.baseline_windows, baseline_hz=args.baseline_hz,
            warn_shift_percent=args.warn_shift_percent,
            error_shift_percent=args.error_shift_percent)
        mon = ModalMonitor(len(resp), len(ins), cfg, channel_names=ins + resp)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    results = feed_record(mon, t, data[keep][:, cols], block_id,
                          dropped_before(data[:, cols], keep))
    if mon.overflow_pieces:      # skipped as gaps by the monitor: said, not hidden
        print(f'{args.csv}: skipped {mon.overflow_pieces} stretch(es) of samples whose '
              f'spectra overflow (|x| too large)', file=sys.stderr)
    if not results:
        raise CliError(f'{args.csv}: {t[-1] - t[0]:.1f} s of data, shorter than one '
                       f'{mon.cfg.window_s:g} s window')
    if args.uff:
        write_modal_uff(args.uff, mon, results[-1], ins + resp)
    out = sys.stdout
    if args.json and not args.summary and gaps.any():
        out.write(json.dumps({'missing': gaps.as_dict()}) + '\n')
    if args.summary:
        print_summary(out, args.csv, fs, t[-1] - t[0], mon, results, ins + resp, t[0])
        return 0
    if not args.json:
        out.write(f'{args.csv}: {len(t)} samples at {fs:.1f} Hz, {t[-1] - t[0]:.1f} s, '
                  f'method {mon.method}, {len(results)} windows\n')
        out.write(f'configuration: {mon.cfg.summary()}\n')
        out.write(f"{'t_end_s':>14} {'level':<6} {'k ratio':>8}  modes Hz (shift %)\n")
    for r in _with_last(results, max(1, args.every)):
        modes = [(t_.index + 1, t_.freq_hz, t_.baseline_hz, t_.shift_percent, t_.is_new)
                 for t_ in r.report.modes]
        if args.json:
            common = r.sequential.get('common', {})
            out.write(json.dumps({
                't_end_s': r.t_end_s, 'level': NAMES[r.level], 'blind': r.blind,
                'baseline_ready': r.report.baseline_ready,
                'stiffness_ratio_estimate': _num(r.report.stiffness_ratio_estimate()),
                'common_shift_percent': _num(common.get('shift', float('nan'))),
                'common_shift_statistic': _num(common.get('statistic', float('nan'))),
                'persistent': r.persistent_words() or None,
                'coverage': [g.as_dict() for g in r.coverage],
                'sensor_faults': r.sensor_faults,
                'modes': [{k: _num(v) if isinstance(v, float) else v for k, v in row.items()}
                          for row in r.mode_rows()],
                'harmonics': r.harmonic_rows()}) + '\n')
            continue
        text = '  '.join(f'{f:.2f}' + ('' if not r.report.baseline_ready else
                                        f' ({s:+.2f})') + ('*new' if new else '')
                         for _, f, _, s, new in modes)
        out.write(f'{r.t_end_s:>14.3f} {NAMES[r.level]:<6} '
                  f'{r.report.stiffness_ratio_estimate():>8.4f}  {text}'
                  + (f'  [blind: {r.blind}]' if r.blind else '')
                  + (f'  [coverage: {coverage_words(r.coverage)}]' if r.coverage else '')
                  + (f'  [{"; ".join(r.sensor_faults)}]' if r.sensor_faults else '') + '\n')
    return 0


def write_modal_uff(path, mon, result, names):
    """The last window's FRFs (or PSDs) and modes to a UFF file (diagnostics/uff.py)."""
    from diagnostics.uff import last_window_modes, mode_datasets, spectra_datasets, write_uff
    sets = mode_datasets(last_window_modes(result), names, mon.n_inputs)
    if result.spectra is not None:
        sets = spectra_datasets(result.spectra, names, mon.n_inputs, mon.cfg.band_hz) + sets
    try:
        write_uff(path, sets)
    except OSError as exc:
        raise CliError(f'cannot write {path}: {exc.strerror or exc}') from None
    print(f'wrote {len(sets)} UFF datasets to {path}', file=sys.stderr)


def print_summary(out, source, fs, duration_s, mon, results, names=(), t0_s=0.0):
    """One screen to check a new data set: configuration, every mode the windows found
    (grouped across windows by the tracker's own links), alarms, and a channel-health
    strip of the channels ``names`` (the faulty ones are added) over the windows' end
    times from ``t0_s``, the record's first sample (s)."""
    from diagnostics.detector import NAMES, OK
    from diagnostics.sensor_health import parse_fault_text, strip_lines
    out.write(f'{source}: {duration_s:.1f} s at {fs:.6g} Hz, method {mon.method}, '
              f'{len(results)} windows\n')
    out.write(f'configuration: {mon.cfg.summary()}\n')
    groups = []          # [freqs, dampings, freq uncertainties]
    for r in results:
        for m in r.modes:
            g = next((g for g in groups if abs(np.median(g[0]) - m.freq_hz)
                      <= mon.cfg.gate / 3 * m.freq_hz), None)
            if g is None:
                g = [[], [], []]
                groups.append(g)
            g[0].append(m.freq_hz)
            g[1].append(m.damping_ratio)
            g[2].append(getattr(m, 'freq_std_hz', float('nan')))
    groups.sort(key=lambda g: np.median(g[0]))
    out.write(f"{'mode':>4} {'freq Hz':>10} {'± Hz':>8} {'damping %':>10} {'± %':>7} "
              f"{'windows':>9}\n")
    for k, (f, z, u) in enumerate(groups, 1):
        # uncertainty: the scatter over the windows (sample std), and within a window
        # (spread over model orders) where there is only one window
        sf = np.std(f, ddof=1) if len(f) > 1 else np.nanmedian(u)
        sz = np.std(z, ddof=1) if len(z) > 1 else float('nan')
        out.write(f'{k:>4} {np.median(f):>10.4f} {sf:>8.4f} {100 * np.median(z):>10.3f} '
                  f'{100 * sz:>7.3f} {len(f):>5}/{len(results)}\n')
    alarms = sum(1 for a, b in zip([None] + results[:-1], results)
                 if b.level != OK and (a is None or a.level == OK))
    non_ok = sum(r.level != OK for r in results)
    blind = [r.blind for r in results if r.blind]
    out.write(f'alarms: {alarms} (non-OK windows {non_ok}, of which blind {len(blind)}); '
              f'final level {NAMES[results[-1].level]}\n')
    if blind:
        out.write(f'blind: {blind[-1]}\n')
    if mon.window_choice:
        out.write(f'window choice: {mon.window_choice}\n')
    if results[-1].coverage:
        out.write(f'coverage: {coverage_words(results[-1].coverage)}\n')
    faults = sorted({x for r in results for x in r.sensor_faults})
    if faults:
        out.write(f'sensor faults (channels left out of the identification while faulty; '
                  f'windows with one: {sum(bool(r.sensor_faults) for r in results)}): '
                  f'{"; ".join(faults)}\n')
    strip = strip_lines([(r.t_end_s - t0_s, names,
                          dict(parse_fault_text(x) for x in r.sensor_faults)) for r in results])
    if strip:
        out.write('channel health over the windows:\n' + '\n'.join(strip) + '\n')


def _with_last(results, every):
    """Every N-th window, and always the last one."""
    picked = results[::every]
    if picked[-1] is not results[-1]:
        picked.append(results[-1])
    return picked


def _num(x):
    return None if not np.isfinite(x) else float(x)
