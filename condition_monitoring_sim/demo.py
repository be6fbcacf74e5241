"""``cm_sim demo``: the main job, a short healthy-then-cracked gearbox scenario over ROS 2.

Starts the real ``gearbox_sim`` node as a process (real_time_factor 0: as
fast as it can, on sim time), subscribes to its vibration stream and ground
truth, and at ``--crack-at`` seconds of sim time switches the uniform mesh
stiffness factor to 0.8 (the paper's Table 2 crack) with a parameter change,
as `ros2 param set` would. The node holds at sim-time checkpoints
(``pause_at_s``) until the demo has received everything up to them, so no
block is lost however fast it runs and the crack lands exactly at its time.

Prints progress and a summary: true natural frequencies before and after,
the sun channel's spectral peak per phase (the crack lowers every frequency
by sqrt(0.8)), samples produced, sim seconds and wall seconds. DDS stays on
this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, a random
ROS_DOMAIN_ID unless one is set).
"""
import json
import math
import os
import random
import signal
import subprocess
import sys
import threading
import time

CRACK_FACTOR = 0.8        # paper Table 2: mesh stiffness 10^-8 -> 8x10^-7, i.e. factor 0.8
CHECKPOINT_S = 2.0        # sim seconds the node may run ahead of what the demo has received


def register(subparsers):
    p = subparsers.add_parser(
        'demo', help='run the gearbox simulator through a healthy and a cracked phase',
        description=__doc__.split('\n\n')[0] + ' Starts gearbox_sim, cracks it (mesh stiffness '
                    'factor 0.8, paper Table 2) mid-run and prints a summary.')
    p.add_argument('--duration', type=float, default=10.0, metavar='S',
                   help='simulated seconds in total (default %(default)s)')
    p.add_argument('--crack-at', type=float, default=None, metavar='S',
                   help='sim time of the crack (default: half the duration)')
    p.add_argument('--sample-rate', type=float, default=5000.0, metavar='HZ',
                   help='sample rate of the vibration stream (default %(default)s)')
    p.add_argument('--seed', type=int, default=0, help='simulator seed (default %(default)s)')
    p.add_argument('--output', metavar='FILE.json', help='also write the summary as JSON')
    p.add_argument('--timeout', type=float, default=120.0, metavar='S',
                   help='give up after this many wall seconds (default %(default)s)')
    p.set_defaults(func=run_demo)


def local_dds_env():
    """DDS on this machine only, on a random domain unless the caller chose one (DESIGN §3)."""
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if not os.environ.get('ROS_DOMAIN_ID'):
        os.environ['ROS_DOMAIN_ID'] = str(random.SystemRandom().randint(1, 101))


def set_remote_parameters(node, target, values, atomic=False, timeout_s=30.0):
    """Set parameters of another node through its rcl_interfaces service, as `ros2 param set` does.

    ``target`` is the node name ('gearbox_sim' or '/ns/gearbox_sim'); ``values``
    an ordered mapping name -> Python value (float, int, bool, str or a list of
    floats). ``node`` must be spun by an executor on another thread. Returns a
    list of (successful, reason), one per parameter (one for ``atomic``).
    Raises TimeoutError if the service does not answer.
    """
    from rcl_interfaces.srv import SetParameters, SetParametersAtomically
    from rclpy.parameter import Parameter
    name = target if target.startswith('/') else '/' + target
    srv, service = ((SetParametersAtomically, 'set_parameters_atomically') if atomic
                    else (SetParameters, 'set_parameters'))
    client = node.create_client(srv, f'{name}/{service}')
    try:
        if not client.wait_for_service(timeout_sec=timeout_s):
            raise TimeoutError(f'no parameter service {name}/{service}')
        req = srv.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                      for k, v in values.items()])
        future = client.call_async(req)
        end = time.monotonic() + timeout_s
        while not future.done():
            if time.monotonic() > end:
                raise TimeoutError(f'{name}/{service} did not answer in {timeout_s:g} s')
            time.sleep(0.005)
        res = future.result()
        results = [res.result] if atomic else list(res.results)
        return [(bool(r.successful), r.reason) for r in results]
    finally:
        node.destroy_client(client)


class _Stream:
    """What the demo receives: vibration blocks (kept) and the latest true modes."""

    def __init__(self, node):
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import Float64MultiArray
        self.lock = threading.Lock()
        self.blocks = []
        self.columns = None
        self.modes = None
        self.bad = 0
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        node.create_subscription(Float64MultiArray, 'gearbox/vibration', self._on_block, 1000)
        node.create_subscription(Float64MultiArray, 'gearbox/true_modes', self._on_modes, latched)

    def _on_block(self, msg):
        from condition_monitoring_sim.messages import LayoutError, msg_to_table
        try:
            table, cols = msg_to_table(msg, require=('time', 'sun'), row_label='samples')
        except LayoutError:
            with self.lock:
                self.bad += 1
            return
        with self.lock:
            self.columns = cols
            self.blocks.append(table.copy())

    def _on_modes(self, msg):
        from condition_monitoring_sim.messages import msg_to_scalars
        with self.lock:
            self.modes = msg_to_scalars(msg)


def _wait(pred, timeout_s, what, proc):
    end = time.monotonic() + timeout_s
    while not pred():
        if proc.poll() is not None:
            from condition_monitoring_sim.cli import CliError
            raise CliError(f'gearbox_sim exited ({proc.returncode}) while waiting for {what}')
        if time.monotonic() > end:
            from condition_monitoring_sim.cli import CliError
            raise CliError(f'timed out waiting for {what}')
        time.sleep(0.01)


def spectral_peak_hz(x, fs, lo_hz=20.0):
    """Frequency (Hz) of the largest Welch-PSD peak above ``lo_hz``, refined by a parabola."""
    import numpy as np
    from scipy.signal import welch
    nper = min(len(x), 1 << int(math.log2(max(16, fs))))  # ~1 s segments: ~1 Hz bins
    f, p = welch(x - np.mean(x), fs=fs, nperseg=nper)
    band = np.nonzero(f >= lo_hz)[0]
    i = band[np.argmax(p[band])]
    if 0 < i < len(p) - 1:  # parabolic interpolation on log power
        a, b, c = np.log(p[i - 1:i + 2])
        shift = 0.5 * (a - c) / (a - 2 * b + c) if (a - 2 * b + c) != 0 else 0.0
        return float(f[i] + shift * (f[1] - f[0]))
    return float(f[i])


def run_scenario(duration_s=10.0, crack_at_s=None, sample_rate_hz=5000.0, seed=0,
                 timeout_s=120.0, progress=print):
    """Run the healthy/cracked scenario against a gearbox_sim process; returns the summary dict."""
    import numpy as np
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from condition_monitoring_sim.cli import CliError
    from condition_monitoring_sim.rosenv import ensure_ament_prefix_path

    crack_at_s = duration_s / 2 if crack_at_s is None else crack_at_s
    if not duration_s > 0 or not 0 < crack_at_s < duration_s:
        raise CliError(f'need 0 < --crack-at < --duration, got {crack_at_s:g} and {duration_s:g}')
    block = max(1, int(round(sample_rate_hz / 10)))  # 0.1 s per message
    block_s = block / sample_rate_hz

    def boundary(t):  # the node holds at the first block boundary at or after t
        return math.ceil(t / block_s - 1e-9) * block_s
    switch_s, end_s = boundary(crack_at_s), boundary(duration_s)
    checkpoints = sorted({boundary(t) for t in np.arange(CHECKPOINT_S, end_s, CHECKPOINT_S)}
                         | {switch_s, end_s})

    local_dds_env()
    ensure_ament_prefix_path()
    params = {'real_time_factor': 0.0, 'publish_clock': True,
              'sample_rate_hz': float(sample_rate_hz),
              'block_size': block, 'seed': int(seed), 'pause_at_s': 0.0, 'noise_rel': 0.01}
    # a namespace of its own: another run that shares the DDS domain cannot mix in
    ns = f'/cm_sim_demo_{os.getpid()}'
    cmd = [sys.executable, '-m', 'gearbox_sim.node', '--ros-args', '-r', f'__ns:={ns}']
    for k, v in params.items():
        cmd += ['-p', f'{k}:={str(v).lower() if isinstance(v, bool) else v}']
    wall0 = time.monotonic()
    context = rclpy.Context()
    rclpy.init(context=context)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    log = []
    threading.Thread(target=lambda: log.extend(proc.stdout), daemon=True).start()
    executor = SingleThreadedExecutor(context=context)
    node = rclpy.create_node('cm_sim_demo', namespace=ns, context=context)
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    stream = _Stream(node)
    try:
        progress(f'demo: gearbox_sim at {sample_rate_hz:g} Hz, {duration_s:g} s of sim time, '
                 f'crack (mesh stiffness x{CRACK_FACTOR}) at {switch_s:g} s '
                 f'[ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}]')
        _wait(lambda: stream.modes is not None, timeout_s, 'gearbox_sim to come up', proc)
        healthy = dict(stream.modes)
        stream_wall0 = time.monotonic()

        def received_until():
            with stream.lock:
                return stream.blocks[-1][-1, 0] + 1 / sample_rate_hz if stream.blocks else None

        epoch = None
        for i, point in enumerate(checkpoints):
            values = {'pause_at_s': point}
            if i > 0 and checkpoints[i - 1] == switch_s:
                values = {'mesh_stiffness_factor': CRACK_FACTOR, 'pause_at_s': point}
            res = set_remote_parameters(node, f'{ns}/gearbox_sim', values, atomic=True)
            if not res[0][0]:
                raise CliError(f'gearbox_sim refused {values}: {res[0][1]}')
            if epoch is None:
                _wait(lambda: received_until() is not None, timeout_s, 'the first block', proc)
                with stream.lock:
                    epoch = stream.blocks[0][0, 0]
            _wait(lambda: received_until() - epoch >= point - 0.5 / sample_rate_hz,
                  max(1.0, timeout_s - (time.monotonic() - wall0)), f'samples up to {point:g} s',
                  proc)
            phase = 'healthy' if point <= switch_s else 'cracked'
            progress(f'  sim {point:6.2f} / {end_s:g} s  ({phase})  '
                     f'{time.monotonic() - stream_wall0:6.2f} s wall')
        stream_wall = time.monotonic() - stream_wall0
        _wait(lambda: stream.modes is not None
              and abs(stream.modes['mesh_factor_sun_planet_1'] - CRACK_FACTOR) < 1e-12,
              10, 'the cracked ground truth', proc)
        cracked = dict(stream.modes)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        try:
            exit_code = proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
            exit_code = proc.wait(5)
        executor.shutdown(timeout_sec=2)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    wall = time.monotonic() - wall0
    if exit_code != 0:
        raise CliError(f'gearbox_sim exited with {exit_code}: ' + ''.join(log[-5:]).strip())

    with stream.lock:
        data = np.vstack(stream.blocks)
        columns = list(stream.columns)
    t = data[:, 0] - epoch
    gaps = int(np.sum(np.abs(np.diff(t) - 1 / sample_rate_hz) > 1e-6))
    sun = data[:, columns.index('sun')]
    pre, post = t < switch_s, t >= switch_s

    def modes_of(row):
        hz = [row[k] for k in sorted((k for k in row if k.startswith('mode_')),
                                     key=lambda k: int(k.split('_')[1]))]
        return {'freq_hz': hz, 'omega0_rad_s': [2 * math.pi * f for f in hz],
                'mesh_factors': [row[k] for k in row if k.startswith('mesh_factor_')]}
    summary = {
        'sample_rate_hz': sample_rate_hz,
        'block_size': block,
        'crack_factor': CRACK_FACTOR,
        'crack_at_s': switch_s,
        'sim_seconds': round(float(t[-1]) * sample_rate_hz + 1) / sample_rate_hz,
        'samples': int(data.shape[0]),
        'samples_expected': int(round(end_s * sample_rate_hz)),
        'gaps': gaps,
        'bad_messages': stream.bad,
        'channels': columns,
        'healthy': {**modes_of(healthy),
                    'sun_peak_hz': spectral_peak_hz(sun[pre], sample_rate_hz)},
        'cracked': {**modes_of(cracked),
                    'sun_peak_hz': spectral_peak_hz(sun[post], sample_rate_hz)},
        'wall_seconds': wall,
        'stream_wall_seconds': stream_wall,
        'sim_per_wall': float(t[-1] / stream_wall) if stream_wall > 0 else float('inf'),
        'node_exit_code': exit_code,
    }
    return summary


def format_summary(s):
    h, c = s['healthy'], s['cracked']
    lines = [
        f"gearbox demo: {s['sim_seconds']:g} s simulated, crack (mesh stiffness "
        f"x{s['crack_factor']}) at {s['crack_at_s']:g} s",
        f"  samples received  {s['samples']} of {s['samples_expected']} "
        f"({len(s['channels']) - 1} channels at {s['sample_rate_hz']:g} Hz, gaps {s['gaps']})",
        f"  wall time         {s['wall_seconds']:.2f} s total, {s['stream_wall_seconds']:.2f} s "
        f"streaming ({s['sim_per_wall']:.0f}x real time)",
        '  true natural frequencies (Hz)      healthy    cracked   ratio',
    ]
    for i, (a, b) in enumerate(zip(h['freq_hz'], c['freq_hz']), 1):
        w_h, w_c = h['omega0_rad_s'][i - 1], c['omega0_rad_s'][i - 1]
        lines.append(f'    mode {i}  ({w_h:7.1f} -> {w_c:7.1f} rad/s)  {a:9.2f}  {b:9.2f}'
                     f'  {b / a:6.4f}')
    ph, pc = h['sun_peak_hz'], c['sun_peak_hz']
    lines.append(f'  sun-channel spectral peak (Hz)     {ph:9.2f}  {pc:9.2f}  {pc / ph:6.4f}')
    lines.append(f"  expected ratio sqrt({s['crack_factor']}) = {math.sqrt(s['crack_factor']):.4f}")
    return '\n'.join(lines)


def run_demo(args):
    from condition_monitoring_sim.cli import CliError
    if not (args.duration > 0 and args.sample_rate > 0):
        raise CliError('--duration and --sample-rate must be positive')
    summary = run_scenario(args.duration, args.crack_at, args.sample_rate, args.seed, args.timeout)
    print(format_summary(summary))
    if args.output:
        try:
            with open(args.output, 'w') as f:
                json.dump(summary, f, indent=2)
        except OSError as exc:
            raise CliError(f'cannot write {args.output}: {exc}') from None
        print(f'summary written to {args.output}')
    return 0
