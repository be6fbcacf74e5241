"""gearbox_sim: planetary-gearbox torsional vibration simulator (ROS 2 node).

Streams the torsional vibration of the seed paper's planetary gearbox
(Manarikkal et al., eqs 7-24; any number of planets) at a fixed sample rate,
in blocks, with tooth cracks, backlash and noise changeable at run time
(`ros2 param set /gearbox_sim mesh_stiffness_factor 0.8`). Changes take
effect from the next block; an impossible value is refused with a reason and
the stream goes on.

Published topics (relative names, so namespaces and remaps work):
  gearbox/vibration     std_msgs/Float64MultiArray, one block of block_size
                        samples, row-major; layout.dim[0] label 'samples',
                        dim[1] label 'time,input_torque,sun,planet_1,..,carrier'.
                        time = the sample's ROS time (s) = start epoch + sim
                        time; body columns are angular vibration (rad, rigid-
                        body rotation removed); input_torque in N*m.
  gearbox/joint_states  sensor_msgs/JointState, one per block: the last
                        sample's angle (rad) and velocity (rad/s) of sun,
                        planet_1..planet_N, carrier: vibration only, or with
                        mean_rotation the steady rotation plus the vibration.
  gearbox/true_modes    std_msgs/Float64MultiArray, one-row labelled table
                        (row label 'true_modes'): time (s), mode_<i>_hz of
                        the flexible modes (ascending), mesh_factor_<mesh>
                        of every mesh (static factors x a crack's mean loss).
                        Latched (transient local); on change and at ~1 Hz.
  /clock                rosgraph_msgs/Clock after every block when
                        publish_clock is true (the simulator is the time
                        source of its data; nodes following it set
                        use_sim_time:=true).

Sim time starts at 0 when the node starts; crack_onset_s and pause_at_s are
in sim seconds. With real_time_factor 0 the simulator runs as fast as it can
and /clock is the only meaningful time base.
"""
import inspect
import threading
import time
from dataclasses import fields

import numpy as np
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from condition_monitoring_sim.messages import scalars_to_msg, seconds_to_time, table_to_msg
from condition_monitoring_sim.node_utils import PacedLoop, accept, declare, refuse, run_node
from gearbox_sim.faults import CRACK_GEARS
from gearbox_sim.model import GearboxParams
from gearbox_sim.simulator import GearboxSimulator

# Model parameters: name -> (low, high, read_only, description); defaults are
# GearboxParams' (the paper's Table 1). The ranges only catch typos; the
# core's validate() gives the physical reasons (zero inertia, ...).
MODEL = {
    'n_planets': (2, 12, True, 'number of planets N (channels planet_1..planet_N)'),
    'sun_radius_mm': (0.0, 1e4, False, 'sun pitch radius r_s (mm)'),
    'planet_radius_mm': (0.0, 1e4, False, 'planet pitch radius r_p (mm)'),
    'carrier_radius_mm': (0.0, 1e4, False, 'carrier radius r_k = r_c (mm)'),
    'pressure_angle_deg': (0.0, 89.0, False, 'pressure angle alpha (deg)'),
    'mesh_stiffness': (0.0, 1e7, False,
                       'mesh stiffness k of every mesh (paper unit: 100 = "10^8")'),
    'sun_inertia': (0.0, 1e4, False, 'sun inertia J_s (kg*m^2)'),
    'planet_inertia': (0.0, 1e4, False, 'planet inertia J_p (kg*m^2)'),
    'carrier_inertia': (0.0, 1e4, False, 'carrier inertia J_c (kg*m^2)'),
    'planet_mass': (0.0, 1e4, False, 'planet mass m_p (kg), adds N*m_p*r_c^2 to the carrier'),
    'damping_model': (None, None, False,
                      "'modal' (gamma for every mode) or 'mesh' (literal eq 13)"),
    'modal_damping_per_s': (0.0, 1e5, False, 'modal decay rate gamma (1/s)'),
    'mesh_damping': (0.0, 1e7, False, "mesh damping c_d of eq 13 (damping_model 'mesh')"),
    'sun_teeth': (1, 1000, False, 'sun teeth Z_s'),
    'planet_teeth': (1, 1000, False, 'planet teeth Z_p'),
    'ring_teeth': (1, 1000, False, 'ring teeth Z_r (mesh frequency f_m = Z_r f_c)'),
    'radii': (None, None, False,
              "mesh lever arms: 'paper' (eq 14: pitch radii, r_c*cos(alpha) at the carrier; "
              "sun/carrier ratio 4.153) or 'base' (base radii r*cos(alpha) everywhere, Lin & "
              "Parker; ratio 2 r_c/r_s = 4.568)"),
}

_SIM = {k: v.default for k, v in inspect.signature(GearboxSimulator).parameters.items()}

# Node settings: name -> (default, low, high, read_only, group, description).
# A group is pushed into the simulator by one setter (see _apply_group).
SETTINGS = {
    'sample_rate_hz': (float(_SIM['sample_rate_hz']), 100.0, 200000.0, False, 'rate',
                       'samples per second; refused if below 4x the highest natural frequency'),
    'block_size': (100, 1, 100000, False, 'rate', 'samples per gearbox/vibration message'),
    'real_time_factor': (1.0, 0.0, 10000.0, False, 'pacing',
                         'sim seconds per wall second; 0 = as fast as possible'),
    'pause_at_s': (-1.0, -1.0, 1e9, False, 'pacing',
                   'hold the stream at the first block boundary at or after this sim time (s) '
                   'until it is raised; -1 = never, 0 = hold before the first block'),
    'publish_clock': (True, None, None, True, 'fixed', 'publish /clock after every block'),
    'seed': (0, 0, 2 ** 31 - 1, True, 'fixed', 'seed of torque fluctuation and sensor noise'),
    'epoch_s': (0.0, 0.0, 1e10, True, 'fixed',
                'ROS time (s since 1970) of sim time 0; 0 = wall time at start. Simulators '
                'given the same epoch share one time base'),
    'mesh_stiffness_factor': (1.0, 0.0, 10.0, False, 'stiffness',
                              'uniform mesh-stiffness factor (paper Table 2: 0.8 = cracked)'),
    'mesh_factors': (None, None, None, False, 'mesh_factors',
                     'per-mesh stiffness factors, 2N floats in the order sun_planet_1..N, '
                     'ring_planet_1..N, multiplying mesh_stiffness_factor (default all 1.0)'),
    'mesh_stiffness_variation': (float(_SIM['mesh_stiffness_variation']), 0.0, 0.99, False,
                                 'mesh_wave',
                                 'healthy mesh-stiffness variation at the mesh frequency: '
                                 'k(1 + a*w), w of peak-to-peak 2 and mean 0 (a relative, '
                                 '0 = constant stiffness as in the paper)'),
    'mesh_wave': (_SIM['mesh_wave'], None, None, False, 'mesh_wave',
                  "shape w: 'rectangular' (single/double tooth contact, smoothed edges) or "
                  "'cosine' (fundamental only); a localized crack's window takes it too"),
    'contact_ratio': (float(_SIM['contact_ratio']), 1.1, 1.9, False, 'mesh_wave',
                      'contact ratio epsilon (teeth in contact on average, dimensionless): '
                      'double contact for epsilon-1 of a mesh period; a crack acts over '
                      'epsilon mesh periods'),
    'crack_mesh': ('', None, None, False, 'crack',
                   "mesh where the cracked tooth engages, e.g. 'sun_planet_1'; '' = no crack"),
    'crack_depth': (0.2, 0.0, 1.0, False, 'crack',
                    'relative stiffness loss while the cracked tooth is in contact, at onset'),
    'crack_onset_s': (0.0, 0.0, 1e9, False, 'crack',
                      'sim time the crack appears (s); growth counts from it'),
    'crack_growth_per_s': (0.0, 0.0, 10.0, False, 'crack', 'increase of the depth per sim second'),
    'crack_localized': (True, None, None, False, 'crack',
                        'true: loss only while the tooth is in contact (sidebands); '
                        'false: whole mesh weakened'),
    'crack_gear': ('planet', None, None, False, 'crack',
                   "gear carrying the cracked tooth: 'planet' (its sun and ring mesh, half a "
                   "turn apart), 'sun' or 'ring' (every mesh of that gear in turn)"),
    'backlash_enabled': (bool(_SIM['backlash_enabled']), None, None, False, 'backlash',
                         'backlash nonlinearity on every mesh (eq 24)'),
    'backlash_mm': (float(_SIM['backlash_mm']), 0.0, 10.0, False, 'backlash',
                    'backlash b (mm); paper: 0.1'),
    'noise_rel': (float(_SIM['noise_rel']), 0.0, 10.0, False, 'noise',
                  'sensor noise SD relative to each channel\'s SD over the block'),
    'mean_torque_nm': (float(_SIM['mean_torque_nm']), -1e6, 1e6, False, 'torque',
                       'mean drive torque on the sun, balanced by the load on the carrier (N*m)'),
    'torque_psd_nm2_per_hz': (float(_SIM['torque_psd_nm2_per_hz']), 0.0, 1e6, False, 'torque',
                              'one-sided PSD of the broadband sun-torque fluctuation in its band '
                              '(N^2*m^2/Hz; 0.16 = 20 N*m rms per sample at 5 kHz); the same '
                              'level at every sample rate'),
    'torque_band_low_hz': (float(_SIM['torque_band_hz'][0]), 0.0, 1e5, False, 'torque',
                           'low edge of the torque-fluctuation band (Hz)'),
    'torque_band_high_hz': (float(_SIM['torque_band_hz'][1]), 0.0, 1e5, False, 'torque',
                            'high edge of the torque-fluctuation band (Hz); 0 = up to '
                            'sample_rate_hz/2, a higher value is cut there'),
    'input_speed_rpm': (float(_SIM['input_speed_rpm']), 0.0, 1e5, False, 'torque',
                        'sun speed (rpm); sets the mesh frequency that times a localized crack '
                        'and the mesh wave, and the steady rotation of mean_rotation'),
    'mean_rotation': (False, None, None, False, 'output',
                      'true: gearbox/joint_states positions and velocities include the steady '
                      'rotation (sun at input_speed_rpm, the others along the rigid-body mode), '
                      'the vibration riding on top; false: vibration only. gearbox/vibration '
                      'is vibration only either way'),
}
GROUP_ORDER = ['model', 'rate', 'stiffness', 'mesh_factors', 'mesh_wave', 'crack', 'backlash',
               'noise', 'torque', 'pacing', 'output', 'fixed']
MODES_CHECK_S = 0.1   # wall seconds between checks for a changed ground truth (crack growth)


def _all_specs():
    defaults = GearboxParams()
    model = {name: (getattr(defaults, name), lo, hi, ro, 'model', text)
             for name, (lo, hi, ro, text) in MODEL.items()}
    # n_planets first: the default of mesh_factors depends on it
    specs = {'n_planets': model.pop('n_planets'), **SETTINGS, **model}
    assert set(MODEL) == {f.name for f in fields(GearboxParams)}, 'MODEL out of date'
    return specs


def parameter_help():
    """The parameter list of --help, generated from the table the node declares from."""
    lines = ['Parameters (* = read-only, set at start: --ros-args -p name:=value;',
             'the others also at run time: ros2 param set /gearbox_sim name value):']
    for name, (default, lo, hi, ro, _, text) in _all_specs().items():
        rng = f'  [{lo} .. {hi}]' if lo is not None else ''
        shown = '[1.0, ..] (2N values)' if default is None else repr(default)
        lines.append(f"  {name}{'*' if ro else ''} = {shown}{rng}\n      {text}")
    return '\n'.join(lines)


class GearboxSimNode(Node):
    """Thin adapter: parameters -> GearboxSimulator setters; sample blocks -> topics."""

    def __init__(self):
        super().__init__('gearbox_sim')
        self._specs = _all_specs()
        self._values = {}
        for name, (default, lo, hi, ro, _, text) in self._specs.items():  # bad -p: run_node
            if name == 'mesh_factors':  # typed default: an empty list has no type
                default = [1.0] * (2 * int(self._values['n_planets']))
            self._values[name] = declare(self, name, default, text, lo, hi, read_only=ro)
        v = self._values
        self._lock = threading.RLock()   # the worker holds it while stepping
        self._loop = None
        try:
            self._sim = GearboxSimulator(
                GearboxParams(**{name: v[name] for name in MODEL}),
                sample_rate_hz=v['sample_rate_hz'], seed=v['seed'], noise_rel=v['noise_rel'])
            for group in GROUP_ORDER:
                if group not in ('model', 'pacing', 'fixed'):
                    self._apply_group(group, v)
        except ValueError as exc:
            raise SystemExit(f'gearbox_sim: error: {exc}') from None
        self._channels = list(self._sim.channel_names)
        self._bodies = self._channels[2:]

        self._vib_pub = self.create_publisher(Float64MultiArray, 'gearbox/vibration', 100)
        self._js_pub = self.create_publisher(JointState, 'gearbox/joint_states', 10)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._modes_pub = self.create_publisher(Float64MultiArray, 'gearbox/true_modes', latched)
        self._loop = PacedLoop(self, self._step, v['block_size'] / v['sample_rate_hz'],
                               real_time_factor=v['real_time_factor'],
                               publish_clock=v['publish_clock'],
                               epoch_s=v['epoch_s'] or None, held=self._held)
        self._last_factors = None
        self._next_modes_check = 0.0
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._publish_modes()
        self.create_timer(1.0, self._publish_modes)
        self._loop.start()
        self.get_logger().info(
            f"{len(self._channels) - 1} channels at {v['sample_rate_hz']:g} Hz in blocks of "
            f"{v['block_size']}, real_time_factor {v['real_time_factor']:g}, "
            f"/clock {'on' if v['publish_clock'] else 'off'}")

    # -- parameters -----------------------------------------------------------
    def _apply_group(self, group, v):
        """Push one group of values into the simulator (ValueError: refused, sim unchanged)."""
        sim = self._sim
        if group == 'model':
            sim.set_params(GearboxParams(**{name: v[name] for name in MODEL}))
        elif group == 'rate':
            sim.set_sample_rate(v['sample_rate_hz'])
            if self._loop is not None:
                self._loop.period_s = v['block_size'] / v['sample_rate_hz']
        elif group == 'stiffness':
            sim.set_stiffness_factor(v['mesh_stiffness_factor'])
        elif group == 'mesh_factors':
            sim.set_mesh_factors(list(v['mesh_factors']))
        elif group == 'mesh_wave':
            before = (sim.mesh_stiffness_variation, sim.mesh_wave, sim.contact_ratio)
            sim.set_mesh_variation(v['mesh_stiffness_variation'], v['mesh_wave'],
                                   v['contact_ratio'])
            if v['crack_mesh']:   # the crack's window follows the wave
                try:
                    self._apply_group('crack', v)
                except ValueError:
                    sim.set_mesh_variation(*before)
                    raise
        elif group == 'crack':
            if v['crack_mesh']:
                sim.set_crack(v['crack_mesh'], v['crack_depth'], v['crack_onset_s'],
                              v['crack_growth_per_s'], v['crack_localized'], gear=v['crack_gear'])
            elif v['crack_gear'] not in CRACK_GEARS:  # checked even with no crack set
                raise ValueError(f"crack gear must be one of {CRACK_GEARS}, got {v['crack_gear']!r}")
            else:
                sim.clear_crack()
        elif group == 'backlash':
            sim.set_backlash(v['backlash_enabled'], v['backlash_mm'])
        elif group == 'noise':
            sim.set_noise(v['noise_rel'])
        elif group == 'torque':
            sim.set_torque(v['mean_torque_nm'], v['torque_psd_nm2_per_hz'],
                           (v['torque_band_low_hz'], v['torque_band_high_hz']))
            sim.set_input_speed(v['input_speed_rpm'])
        elif group == 'pacing' and self._loop is not None:
            self._loop.real_time_factor = float(v['real_time_factor'])

    def _on_set_parameters(self, params):
        """Validate with the core and apply between two blocks, all or nothing."""
        new = dict(self._values)
        groups = set()
        for p in params:
            if p.name in self._specs:
                new[p.name] = p.value
                groups.add(self._specs[p.name][4])
        with self._lock:  # the worker holds it while stepping: changes land between blocks
            done = []
            try:
                for group in sorted(groups, key=GROUP_ORDER.index):
                    self._apply_group(group, new)
                    done.append(group)
            except (ValueError, TypeError) as exc:
                for group in done:  # valid before this call: put them back
                    self._apply_group(group, self._values)
                self.get_logger().warning(f'parameter change refused: {exc}')
                return refuse(str(exc))
            self._values = new
        self._loop.wake()   # pause_at_s may have moved
        self._publish_modes()
        return accept()

    # -- streaming ------------------------------------------------------------
    def _held(self):
        pause = self._values['pause_at_s']
        return pause >= 0 and self._sim.sim_time_s >= pause - 0.5 / self._sim.sample_rate_hz

    def _step(self):
        """One block: called by PacedLoop's worker thread, which paces it and publishes /clock."""
        with self._lock:
            block = self._sim.step(self._values['block_size'])
            angle, velocity = self._sim.last_sample()
            if self._values['mean_rotation']:
                turn, speed = self._sim.last_rotation()
                angle, velocity = angle + turn, velocity + speed
        block[:, 0] += self._loop.epoch_s  # sim time since start -> ROS time
        self._vib_pub.publish(table_to_msg(block, self._channels))
        js = JointState()
        js.header.stamp = seconds_to_time(block[-1, 0])
        js.name = self._bodies
        js.position = angle.tolist()
        js.velocity = velocity.tolist()
        self._js_pub.publish(js)
        now = time.monotonic()
        if now >= self._next_modes_check:  # a growing crack changes the truth slowly
            self._next_modes_check = now + MODES_CHECK_S
            with self._lock:   # the factors alone: the modal analysis only when they moved
                factors = self._sim.effective_mesh_factors()
            last = self._last_factors
            if last is None or np.max(np.abs(factors - last)) > 1e-4:
                self._publish_modes()

    def _publish_modes(self):
        """gearbox/true_modes: time, mode_<i>_hz, mesh_factor_<mesh> (one labelled row)."""
        with self._lock:
            freq_hz, factors, labels = self._sim.true_modes()
            now = self._loop.epoch_s + self._sim.sim_time_s
        row = {'time': now}
        row.update(zip(labels, np.concatenate([freq_hz, factors]).tolist()))
        self._last_factors = np.asarray(factors, float)
        self._modes_pub.publish(scalars_to_msg(row, row_label='true_modes'))

    def close(self):
        self._loop.stop()


def main(argv=None):
    doc = __doc__ + '\n' + parameter_help()
    return run_node(GearboxSimNode, 'gearbox_sim', doc, argv=argv)


if __name__ == '__main__':
    raise SystemExit(main())
