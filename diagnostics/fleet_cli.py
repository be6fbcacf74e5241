"""``cm_sim fleet-analyze``: which machines drifted, and when, over many recordings.

Each bag (.mcap file or rosbag2 bag folder; globs are expanded) is read, and each
sample-block topic */gearbox/vibration is one machine's stream, named by its
namespace (/gb3/gearbox/vibration -> gb3; no namespace: the bag's name). Every
stream, cut in chunks of --chunk-s seconds, is one Dask task running the monitor of
'cm_sim analyze' against the baseline its machine had in its earliest recording.

By default the tasks run on a LocalCluster of --workers processes on this machine;
--scheduler tcp://HOST:8786 uses an existing Dask cluster instead (its workers need
this package installed and the bag paths readable); --workers 0 runs them one after
the other in this process, the one way that needs no Dask (dask and distributed are
optional: pip install 'dask[distributed]'). Bags that cannot be read are listed as
FAILED with the reason and the run goes on; unfinished bags are read through the
reader's recovery and listed as recovered. See diagnostics/fleet.py for the details.
"""
import glob
import json
import os
import sys

from cm_base.errors import CliError
from cm_base.paths import check_output, open_output, path_problem


def register(subparsers):
    from diagnostics.fleet import DEFAULT_CHUNK_S
    import argparse
    p = subparsers.add_parser(
        'fleet-analyze', help='drift and alarms per machine over many bags, on Dask',
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('paths', nargs='+', metavar='PATH', help='bags, bag folders or globs')
    p.add_argument('--workers', type=int, default=None,
                   help='LocalCluster worker processes (default: CPU count; 0 = no cluster, '
                        'sequential in this process)')
    p.add_argument('--scheduler', metavar='ADDRESS',
                   help='an existing Dask scheduler, e.g. tcp://HOST:8786')
    p.add_argument('--chunk-s', type=float, default=DEFAULT_CHUNK_S,
                   help=f'task length for long bags (s of log time; default {DEFAULT_CHUNK_S:g})')
    p.add_argument('--window-s', type=float, default=10.0, help='analysis window (s)')
    p.add_argument('--nperseg', type=int, default=8192, help='Welch segment length (samples)')
    p.add_argument('--band-hz', type=float, nargs=2, default=(50.0, 400.0),
                   metavar=('LO', 'HI'), help='analysed band (Hz)')
    p.add_argument('--baseline-windows', type=int, default=5,
                   help="windows of a machine's earliest data that make its baseline")
    p.add_argument('--warn-shift-percent', type=float, default=0.5)
    p.add_argument('--error-shift-percent', type=float, default=5.0)
    p.add_argument('--json', metavar='OUT', help='write the full result as JSON to OUT')
    p.add_argument('--image', metavar='OUT.png', help='write the report image (trend per machine)')
    p.add_argument('--no-progress', action='store_true', help='no progress bar on stderr')
    p.set_defaults(func=cmd_fleet_analyze)
    return p


def expand_paths(patterns):
    """Bags named by paths or globs, each once, in the order given; CliError for a
    path or glob that names nothing."""
    out = []
    for pat in patterns:
        named = not glob.has_magic(pat) and os.path.lexists(pat)
        if named and path_problem(pat):   # there, but a symlink loop, a dangling link, ...
            raise CliError(path_problem(pat))
        hits = sorted(glob.glob(pat)) if glob.has_magic(pat) else ([pat] if named else [])
        if not hits:
            raise CliError(f'no such path: {pat}')
        out += [h for h in hits if h not in out]
    return out


def cmd_fleet_analyze(args):
    from diagnostics import fleet
    paths = expand_paths(args.paths)
    settings = fleet.FleetSettings(
        window_s=args.window_s, nperseg=args.nperseg, band_hz=tuple(args.band_hz),
        baseline_windows=args.baseline_windows, warn_shift_percent=args.warn_shift_percent,
        error_shift_percent=args.error_shift_percent, chunk_s=args.chunk_s)
    try:
        settings.check()
    except ValueError as exc:
        raise CliError(str(exc)) from None
    if args.workers is not None and args.workers < 0:
        raise CliError(f'--workers must be >= 0, got {args.workers}')
    for out in (args.json, args.image):   # refused before the analysis, not after it
        if out:
            check_output(out, paths)
    progress = None if args.no_progress else fleet.TextProgress(sys.stderr)
    with _client(args) as client:
        summary = fleet.analyse_fleet(paths, settings, client, progress)
    sys.stdout.write(fleet.format_tables(summary))
    if args.json:
        with open_output(args.json, paths) as f:
            json.dump(summary, f, indent=1)
    if args.image:
        fleet.plot_report(summary, args.image)
    return 0


class _client:
    """The Dask client of the run (None for --workers 0); closes what it started."""

    def __init__(self, args):
        self.args, self.client, self.cluster = args, None, None

    def __enter__(self):
        a = self.args
        if a.scheduler:
            from diagnostics.fleet import dask_modules
            client_type = dask_modules()[1].Client
            try:
                self.client = client_type(a.scheduler, timeout='10s')
            except (OSError, TimeoutError) as exc:
                raise CliError(f'cannot reach the Dask scheduler {a.scheduler}: {exc}') from None
        elif a.workers != 0:
            from diagnostics.fleet import local_cluster, warm_up
            self.cluster, self.client = local_cluster(a.workers or os.cpu_count() or 1)
            self.client.run(warm_up)
        return self.client

    def __exit__(self, *exc):
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()
