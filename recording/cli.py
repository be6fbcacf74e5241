"""``cm_sim bag info BAG``, ``cm_sim bag export BAG --topic T -o OUT[.csv|.parquet]`` and
``cm_sim bag recover BAG [-o OUT]``."""
import os
import sys
import time

from cm_base.errors import CliError, MissingDependency
from cm_base.paths import check_output, open_output
from recording.errors import DEFAULT_MAX_CHUNK_MB, MAX_CHUNK_ENV, BagError
from recording.export import FORMATS, export_format, export_topic
from recording.reader import BagReader
from recording.recovery import recover


def register(subparsers):
    bag = subparsers.add_parser('bag', help='inspect and export recorded bags (MCAP)',
                                description='Inspect and export rosbag2-compatible MCAP bags.')
    sub = bag.add_subparsers(dest='bag_command', metavar='BAG_COMMAND')
    bag.set_defaults(func=lambda args: bag.print_help() or 2)

    info = sub.add_parser('info', help='duration, start/end, size, topics with types and counts',
                          description='Summary of a bag, like `ros2 bag info`.')
    info.add_argument('bag', help='.mcap file or rosbag2 bag folder')
    info.set_defaults(func=cmd_info)

    export = sub.add_parser('export', help='write one topic to CSV or Parquet',
                            description='Write one topic to CSV or Parquet, decoded from the '
                                        "bag's own schemas (the message packages need not be "
                                        'installed). Labelled Float64MultiArray tables (sample '
                                        'blocks) give one row per sample with the channel names '
                                        'as header; any other type one row per message, fields '
                                        'flattened with dotted names (linear_acceleration.x, '
                                        'position.0), after log_time_s (CSV) or log_time_ns '
                                        '(Parquet).')
    export.add_argument('bag', help='.mcap file or rosbag2 bag folder')
    export.add_argument('--topic', required=True, help='topic to export, e.g. /gearbox/vibration')
    dest = export.add_mutually_exclusive_group(required=True)
    dest.add_argument('-o', '--output', metavar='OUT',
                      help='output file ("-" = stdout, CSV only); .parquet/.pq = Parquet')
    dest.add_argument('--csv', metavar='OUT', help='the same as --output (older spelling)')
    export.add_argument('--format', choices=FORMATS, default=None,
                        help='csv or parquet (default: by the output suffix, else csv)')
    export.set_defaults(func=cmd_export)

    rec = sub.add_parser('recover', help='finished, indexed copy of an unfinished (crashed) bag',
                         description='Write a finished, indexed copy of everything readable in '
                                     'a bag whose writer was killed, so that rosbags, the mcap '
                                     'tools, Foxglove and ros2 bag can open it. The input is '
                                     'never modified; an existing output is never overwritten.')
    rec.add_argument('bag', help='.mcap file or rosbag2 bag folder')
    rec.add_argument('-o', '--output', metavar='OUT',
                     help='output file (default <name>.recovered.mcap beside BAG) or, for a '
                          'folder, output folder (default <folder>.recovered: every file of '
                          'the bag, unfinished ones recovered, and a metadata.yaml)')
    rec.set_defaults(func=cmd_recover)
    for p in (info, export, rec):
        p.add_argument('--max-chunk-mb', type=float, metavar='MIB',
                       help=f'refuse a chunk larger than this, stored or decompressed (default '
                            f'${MAX_CHUNK_ENV} or {DEFAULT_MAX_CHUNK_MB}); bounds memory')


def _open(path, max_chunk_mb):
    try:
        reader = BagReader(path, max_chunk_mb)
    except BagError as exc:
        raise CliError(str(exc)) from None
    _warn(reader.recoveries)
    return reader


def _warn(recoveries):
    for rec in recoveries:
        print(f'cm_sim bag: warning: {rec}; `cm_sim bag recover {rec.path}` writes a copy '
              f'other tools can open', file=sys.stderr)


def _size_text(n):
    for unit in ('B', 'KiB', 'MiB', 'GiB'):
        if n < 1024 or unit == 'GiB':
            return f'{n:.1f} {unit}' if unit != 'B' else f'{n} B'
        n /= 1024.0


def _stamp_text(ns):
    sec, frac = divmod(int(ns), 10 ** 9)
    date = time.strftime('%b %d %Y %H:%M:%S', time.localtime(sec))
    return f'{date}.{frac:09d} ({sec}.{frac:09d})'


def format_info(info):
    """``ros2 bag info``-style text for a BagInfo."""
    label = '{:<19}'.format
    lines = [label('Files:') + ('\n' + label('')).join(info.files),
             label('Bag size:') + _size_text(info.size_bytes),
             label('Storage id:') + 'mcap',
             label('Duration:') + f'{info.duration_s:.9f}s',
             label('Start:') + (_stamp_text(info.start_ns) if info.message_count else '-'),
             label('End:') + (_stamp_text(info.end_ns) if info.message_count else '-'),
             label('Messages:') + str(info.message_count),
             label('Compression:') + (f'{info.compression} (per chunk)' if info.compression
                                      else 'none')]
    topics = [f'Topic: {t.name} | Type: {t.type} | Count: {t.count} | '
              f'Serialization Format: {t.serialization_format}' for t in info.topics]
    lines.append(label('Topic information:') + ('\n' + label('')).join(topics or ['(none)']))
    if info.recoveries:
        lines.append(label('Unfinished:') + ('\n' + label('')).join(
            f'{r.path}: {r.valid_bytes} of {r.file_bytes} bytes readable' for r in info.recoveries))
    return '\n'.join(lines)


def cmd_info(args):
    with _open(args.bag, args.max_chunk_mb) as reader:
        print(format_info(reader.info()))
    return 0


def cmd_export(args):
    output = args.output or args.csv
    try:
        fmt = export_format(output, args.format)
    except BagError as exc:
        raise CliError(str(exc)) from None
    check_output(output, [args.bag])   # before reading: a refusal is the only message
    with _open(args.bag, args.max_chunk_mb) as reader:
        topics = {t.name: t for t in reader.topics()}
        if args.topic not in topics:
            raise CliError(f'topic {args.topic} is not in {args.bag} '
                           f'(topics: {", ".join(sorted(topics)) or "none"})')
        known = list(reader.recoveries)
        made = output != '-' and not os.path.lexists(output)
        if output == '-':
            out = sys.stdout
        elif fmt == 'csv':
            out = open_output(output, [args.bag], newline='')
        else:
            out = open_output(output, [args.bag], 'wb')
        try:
            rows = export_topic(reader.messages([args.topic]), reader.schemas(), out, fmt)
        except (OSError, BagError, MissingDependency) as exc:
            if out is not sys.stdout:
                out.close()
            if made:   # no half-written table left behind
                os.unlink(output)
            if isinstance(exc, MissingDependency):
                raise
            if isinstance(exc, OSError):
                raise CliError(f'cannot write {output}: {exc.strerror or exc}') from None
            raise CliError(str(exc)) from None
        if out is not sys.stdout:
            out.close()
        _warn([r for r in reader.recoveries if r not in known])   # damage found while reading
    if output != '-':
        print(f'wrote {rows} rows of {args.topic} to {output} ({fmt})', file=sys.stderr)
    return 0


def cmd_recover(args):
    try:
        out, results = recover(args.bag, args.output, args.max_chunk_mb)
    except BagError as exc:
        raise CliError(str(exc)) from None
    except OSError as exc:
        raise CliError(f'cannot write {args.output or "the recovered copy"}: '
                       f'{exc.strerror or exc}') from None
    for r in results:
        print(r)
        lost = r.lost_text()
        if lost:
            print(lost)
    if out is not None and len(results) > 1:
        print(f'bag folder {out}: {sum(r.messages for r in results)} messages in '
              f'{len(results)} files, listed in {out}/metadata.yaml')
    return 0
