"""What the audit and the lock cost a node: building gearbox_sim's 1 Hz status (a fleet host
runs one per gearbox) and one guarded threshold change on diagnostics, unlocked and locked
with the token, in process (no DDS round trip; the WARN line goes to stderr).

    ./run python benchmarks/bench_audit.py [--repeats N]
"""
import argparse
import hashlib
import time

import rclpy
from rclpy.parameter import Parameter

from cm_base.rosenv import prepare_ros_environment


def per_call_us(fn, repeats):
    """Median of five runs of ``repeats`` calls, in microseconds per call."""
    runs = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(repeats):
            fn()
        runs.append((time.perf_counter() - t0) / repeats * 1e6)
    return sorted(runs)[2]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--repeats', type=int, default=200)
    args = ap.parse_args()
    prepare_ros_environment()
    rclpy.init()
    from diagnostics.node import DiagnosticsNode
    from gearbox_sim.node import GearboxSimNode
    secret = 'bench'
    digest = hashlib.sha256(secret.encode()).hexdigest()
    gear = GearboxSimNode(parameter_overrides=[Parameter('real_time_factor', value=0.0),
                                               Parameter('pause_at_s', value=0.0)])
    gear.autostart()
    print(f"gearbox_sim status (simulation + audit), built: "
          f"{per_call_us(gear.updater.statuses, args.repeats):.0f} us per status")
    nodes = {'gearbox_sim': gear}
    for locked in (False, True):
        name = f'bench_diag_{"locked" if locked else "open"}'
        node = DiagnosticsNode(cli_args=['--ros-args', '-r', f'__node:={name}'],
                               parameter_overrides=[Parameter('lock_detection', value=locked),
                                                    Parameter('lock_token_sha256', value=digest)])
        node.autostart()
        nodes[name] = node
    flip = [0.6, 0.5]

    def change(node, extra):
        flip.reverse()
        assert node.set_parameters_atomically(
            [Parameter('warn_shift_percent', value=flip[0])] + extra).successful
    token = [Parameter('unlock_token', value=secret)]
    # baseline: a set through the same callbacks that changes nothing guarded (no audit)
    base_us = per_call_us(lambda: nodes['bench_diag_open'].set_parameters_atomically(token),
                          args.repeats)
    print(f'set changing nothing guarded (baseline): {base_us:.0f} us per set')
    for name, extra, words in (('bench_diag_open', [], 'unlocked'),
                               ('bench_diag_locked', token, 'locked, with the token')):
        us = per_call_us(lambda: change(nodes[name], extra), args.repeats)
        print(f'diagnostics threshold change (audited, logged at WARN), {words}: '
              f'{us:.0f} us per set, {us / base_us:.1f}x the baseline')
    for node in nodes.values():
        node.close()
        node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
