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
  /diagnostics          diagnostic_msgs/DiagnosticArray, ~1 Hz (wall clock):
                        '<ns>/gearbox_sim: simulation', the faults simulated
                        and the audit of their changes
  /clock                rosgraph_msgs/Clock after every block when
                        publish_clock is true (the simulator is the time
                        source of its data; nodes following it set
                        use_sim_time:=true).

Sim time starts at 0 when the node is configured (it stands still while the node
is inactive); crack_onset_s and pause_at_s are in sim seconds. With
real_time_factor 0 the simulator runs as fast as it can and /clock is the only
meaningful time base. Lifecycle and parameters: see --help and README.
"""
import copy
import threading
import time

import numpy as np
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from cm_base.messages import scalars_to_msg, seconds_to_time, table_to_msg
from cm_base.node_utils import (ManagedNode, NodeParameters, PacedLoop, Updater,
                                run_node)
from cm_base.status import SIMULATION, FunctionTask, Level
from gearbox_sim.faults import CRACK_GEARS
from gearbox_sim.model import GearboxParams
from gearbox_sim.node_params import MODEL, TABLE
from gearbox_sim.simulator import GearboxSimulator

# Groups of parameters pushed into the simulator by one setter each (see _apply_group),
# in the order a change of several is applied.
GROUP_ORDER = ['model', 'rate', 'stiffness', 'mesh_factors', 'mesh_wave', 'crack', 'backlash',
               'noise', 'torque', 'pacing', 'output']
SIM_GROUPS = [g for g in GROUP_ORDER if g not in ('model', 'pacing', 'output')]
MODES_CHECK_S = 0.1   # wall seconds between checks for a changed ground truth (crack growth)
STATUS_PERIOD_S = 1.0  # /diagnostics period (wall clock)


def fault_words(v):
    """The faults parameter values ``v`` put into the simulation, in words ('none' if
    healthy): what the status says is being simulated."""
    words = []
    if v['crack_mesh']:
        words.append(f"crack on a {v['crack_gear']} tooth at {v['crack_mesh']}, depth "
                     f"{v['crack_depth']:g} from {v['crack_onset_s']:g} s"
                     + (f" (+{v['crack_growth_per_s']:g}/s)" if v['crack_growth_per_s'] else ''))
    if v['backlash_enabled']:
        words.append(f"backlash {v['backlash_mm']:g} mm")
    if v['mesh_stiffness_factor'] != 1.0:
        words.append(f"mesh stiffness x{v['mesh_stiffness_factor']:g}")
    if any(f != 1.0 for f in v['mesh_factors']):
        words.append('mesh factors [' + ', '.join(f'{f:g}' for f in v['mesh_factors']) + ']')
    return '; '.join(words) or 'none'


def apply_group(sim, loop, group, v):
    """Push one group of values into the simulator (ValueError: refused, sim unchanged)."""
    if group == 'model':
        sim.set_params(GearboxParams(**{name: v[name] for name in MODEL}))
    elif group == 'rate':
        sim.set_sample_rate(v['sample_rate_hz'])
        if loop is not None:
            loop.period_s = v['block_size'] / v['sample_rate_hz']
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
                apply_group(sim, loop, 'crack', v)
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
    elif group == 'pacing' and loop is not None:
        loop.real_time_factor = float(v['real_time_factor'])


class GearboxSimNode(ManagedNode):
    """Thin adapter: parameters -> GearboxSimulator setters; sample blocks -> topics.

    configure builds the simulator and the publishers (the worker thread waits);
    activate streams; deactivate holds the stream at the next block boundary (sim time
    and /clock stand still); cleanup drops the simulator (sim time restarts at 0)."""

    def __init__(self, **node_kwargs):
        # node_kwargs: rclpy Node options (cli_args, ...), e.g. from node_host
        super().__init__('gearbox_sim', **node_kwargs)
        self._lock = threading.RLock()   # the worker holds it while stepping
        self._loop = None
        self._sim = None
        self.params = NodeParameters(
            self, TABLE, initial={'mesh_factors': lambda v: [1.0] * (2 * v['n_planets'])},
            check_change=self._check_change, apply=self._apply_change,
            configured=self.is_configured)

    # -- lifecycle --------------------------------------------------------------
    def configure_node(self, v):
        self._sim = self._build(v)     # ValueError: the core's reason
        self._channels = list(self._sim.channel_names)
        self._bodies = self._channels[2:]
        self._vib_pub = self.own(self.create_lifecycle_publisher(
            Float64MultiArray, 'gearbox/vibration', 100))
        self._js_pub = self.own(self.create_lifecycle_publisher(
            JointState, 'gearbox/joint_states', 10))
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._modes_pub = self.own(self.create_lifecycle_publisher(
            Float64MultiArray, 'gearbox/true_modes', latched))
        self._loop = PacedLoop(self, self._step, v['block_size'] / v['sample_rate_hz'],
                               real_time_factor=v['real_time_factor'],
                               publish_clock=v['publish_clock'],
                               epoch_s=v['epoch_s'] or None, held=self._held,
                               pacer=self.resources.pacer)
        self.own(self._loop.clock_publisher)
        self._last_factors = None
        self._next_modes_check = 0.0
        self.own(self.create_timer(1.0, self._publish_modes))
        # '<ns>/gearbox_sim: simulation': the faults simulated and the audit of their changes
        self.updater = Updater(self, SIMULATION)
        self.updater.add(FunctionTask('simulation', self._simulation_task))
        self.updater.start(STATUS_PERIOD_S)
        self._loop.start()
        self.get_logger().info(
            f"configured: {len(self._channels) - 1} channels at {v['sample_rate_hz']:g} Hz in "
            f"blocks of {v['block_size']}, real_time_factor {v['real_time_factor']:g}, "
            f"/clock {'on' if v['publish_clock'] else 'off'}")

    def activate_node(self):
        self._publish_modes()        # latched: the truth first
        self._loop.wake()

    def release_node(self):
        if self._loop is not None:
            self._loop.stop()
        self._loop = self._sim = None

    # -- parameters -----------------------------------------------------------
    @staticmethod
    def _build(v):
        """A simulator set up from parameter values (ValueError: the core's reason)."""
        sim = GearboxSimulator(GearboxParams(**{name: v[name] for name in MODEL}),
                               sample_rate_hz=v['sample_rate_hz'], seed=v['seed'],
                               noise_rel=v['noise_rel'])
        for group in SIM_GROUPS:
            apply_group(sim, None, group, v)
        return sim

    @staticmethod
    def _groups(names):
        return sorted({TABLE[n].group for n in names}, key=GROUP_ORDER.index)

    def _check_change(self, new, names):
        """Try the change on a copy of the simulator: the core's reason, nothing changed.
        (Unconfigured: configure checks the values.)"""
        with self._lock:
            if self._sim is None:
                return
            trial = copy.deepcopy(self._sim)
        for group in self._groups(names):
            apply_group(trial, None, group, new)

    def _apply_change(self, names, values):
        """Apply an accepted change between two blocks (post-set: it was checked)."""
        with self._lock:   # the worker holds it while stepping: changes land between blocks
            if self._sim is None:
                return     # unconfigured: used by the next configure
            for group in self._groups(names):
                apply_group(self._sim, self._loop, group, values)
        self._loop.wake()   # pause_at_s may have moved
        self._publish_modes()

    def _simulation_task(self, st):
        with self._lock:
            sim_time_s = self._sim.sim_time_s if self._sim is not None else float('nan')
        st.add('sim_time_s', float(sim_time_s))
        faults = fault_words(self.params.values)
        st.add('faults', faults)
        state = 'held' if self._sim is not None and self._held() else 'streaming'
        st.summary(Level.OK, f'{state}; faults: {faults}')

    # -- streaming ------------------------------------------------------------
    def _held(self):
        if not self.active:
            return True
        pause = self.params['pause_at_s']
        return pause >= 0 and self._sim.sim_time_s >= pause - 0.5 / self._sim.sample_rate_hz

    def _step(self):
        """One block: called by PacedLoop's worker thread, which paces it and publishes /clock."""
        with self._lock:
            block = self._sim.step(self.params['block_size'])
            angle, velocity = self._sim.last_sample()
            if self.params['mean_rotation']:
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
            if self._sim is None:
                return
            freq_hz, factors, labels = self._sim.true_modes()
            now = self._loop.epoch_s + self._sim.sim_time_s
        row = {'time': now}
        row.update(zip(labels, np.concatenate([freq_hz, factors]).tolist()))
        self._last_factors = np.asarray(factors, float)
        self._modes_pub.publish(scalars_to_msg(row, row_label='true_modes'))


def main(argv=None):
    doc = __doc__ + '\n' + TABLE.help_text()
    return run_node(GearboxSimNode, 'gearbox_sim', doc, argv=argv)


if __name__ == '__main__':
    raise SystemExit(main())
