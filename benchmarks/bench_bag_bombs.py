"""Peak resident memory of the bag commands on decompression bombs (issue 28), against
the same commands on the sample bag.

Each bomb is a small MCAP whose one chunk expands to 1 GiB (test/bag_bombs.py:
unfinished file, cut-off chunk, finished and indexed file; zstd, and lz4). Each
command runs as a fresh ``cm_sim`` process with the default per-chunk cap; printed:
exit code, peak RSS (MB, the child's own, from RUSAGE_CHILDREN of a small
intermediate process) and wall seconds. The README's bound is 512 MB.

  .venv/bin/python benchmarks/bench_bag_bombs.py
"""
import os
import shutil
import sys
import tempfile
import time

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), '..')
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, 'test'))

SAMPLE = os.path.join(ROOT, 'bags', 'sample_gearbox_crack.mcap')


def main():
    from bag_bombs import TOPIC, make_bomb, run_measured
    cm_sim = os.path.join(os.path.dirname(sys.executable), 'cm_sim')
    folder = tempfile.mkdtemp(prefix='cm_bench_bomb_')
    try:
        files = [('sample bag', SAMPLE)] + [
            (f'{layout} {codec}', make_bomb(folder, layout, codec))
            for layout, codec in [('unfinished', 'zstd'), ('cut', 'zstd'),
                                  ('indexed', 'zstd'), ('unfinished', 'lz4')]]
        print(f"{'file':16s} {'size kB':>8s} {'command':8s} {'exit':>4s} {'peak MB':>8s} "
              f"{'wall s':>7s}")
        for name, path in files:
            for command in ('info', 'export', 'recover', 'analyze'):
                out = os.path.join(folder, 'out')
                args = {'info': ['bag', 'info', path],
                        'export': ['bag', 'export', path, '--topic', TOPIC, '--csv', out],
                        'recover': ['bag', 'recover', path, '-o', out],
                        'analyze': ['analyze', path, '--window-s', '2']}[command]
                t = time.perf_counter()
                rc, _, _, peak_mb = run_measured([cm_sim] + args, timeout_s=300.0)
                wall = time.perf_counter() - t
                if os.path.exists(out):
                    os.remove(out)
                print(f'{name:16s} {os.path.getsize(path) / 1e3:8.0f} {command:8s} {rc:4d} '
                      f'{peak_mb:8.0f} {wall:7.1f}', flush=True)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


if __name__ == '__main__':
    main()
