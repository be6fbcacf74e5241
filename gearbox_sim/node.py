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
import threading
import time

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from cm_base.messages import scalars_to_msg, seconds_to_time, table_to_msg
from cm_base.node_utils import (ManagedNode, NodeParameters, Updater,
                                run_node)
from cm_base.status import SIMULATION, FunctionTask, Level
from gearbox_sim.config import SimulatorConfig
from gearbox_sim.node_params import TABLE, GearboxNodeConfig
from gearbox_sim.simulator import GearboxSimulator

MODES_CHECK_S = 0.1   # wall seconds between checks for a changed ground truth (crack growth)
STATUS_PERIOD_S = 1.0  # /diagnostics period (wall clock)


def fault_words(cfg: SimulatorConfig) -> str:
    """The faults ``cfg`` simulates, in words ('none' if healthy): what the status says
    is being simulated."""
    words = []
    c = cfg.crack
    if c is not None:
        words.append(f'crack on a {c.gear} tooth at {c.mesh}, depth {c.depth:g} from '
                     f'{c.onset_s:g} s' + (f' (+{c.growth_per_s:g}/s)' if c.growth_per_s else ''))
    if cfg.backlash_enabled:
        words.append(f'backlash {cfg.backlash_mm:g} mm')
    if cfg.stiffness_factor != 1.0:
        words.append(f'mesh stiffness x{cfg.stiffness_factor:g}')
    if cfg.mesh_factors is not None and any(f != 1.0 for f in cfg.mesh_factors):
        words.append('mesh factors [' + ', '.join(f'{f:g}' for f in cfg.mesh_factors) + ']')
    return '; '.join(words) or 'none'


class GearboxSimNode(ManagedNode):
    """Thin adapter: parameters -> GearboxNodeConfig -> GearboxSimulator; blocks -> topics.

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
        cfg = self.params.config()     # ValueError: the core's reason
        self._sim = GearboxSimulator.from_config(cfg.simulator)
        self._channels = list(self._sim.channel_names)
        self._bodies = self._channels[2:]
        self._vib_pub = self.own(self.create_lifecycle_publisher(
            Float64MultiArray, 'gearbox/vibration', 100))
        self._js_pub = self.own(self.create_lifecycle_publisher(
            JointState, 'gearbox/joint_states', 10))
        self._modes_pub = self.latched_publisher(Float64MultiArray, 'gearbox/true_modes')
        self._loop = self.paced_loop(self._step, cfg.block_period_s, cfg.real_time_factor,
                                     cfg.publish_clock, cfg.epoch_s, self._held)
        self._last_factors = None
        self._next_modes_check = 0.0
        self.own(self.create_timer(1.0, self._publish_modes))
        # '<ns>/gearbox_sim: simulation': the faults simulated and the audit of their changes
        self.updater = Updater(self, SIMULATION)
        self.updater.add(FunctionTask('simulation', self._simulation_task))
        self.updater.start(STATUS_PERIOD_S)
        self._loop.start()
        self.get_logger().info(
            f'configured: {len(self._channels) - 1} channels at '
            f'{cfg.simulator.sample_rate_hz:g} Hz in blocks of {cfg.block_size}, '
            f'real_time_factor {cfg.real_time_factor:g}, '
            f"/clock {'on' if cfg.publish_clock else 'off'}")

    def activate_node(self):
        self._publish_modes()        # latched: the truth first
        self._loop.wake()

    def release_node(self):
        if self._loop is not None:
            self._loop.stop()
        self._loop = self._sim = None

    # -- parameters -----------------------------------------------------------
    def _check_change(self, new: GearboxNodeConfig, names: list) -> None:
        """The core's check of a changed configuration (its one modal analysis; nothing
        changed). Unconfigured: configure builds the simulator from it."""
        with self._lock:
            if self._sim is not None:
                self._sim.check(new.simulator)

    def _apply_change(self, names: list, cfg: GearboxNodeConfig) -> None:
        """Apply an accepted change between two blocks (post-set: it was checked)."""
        with self._lock:   # the worker holds it while stepping: changes land between blocks
            if self._sim is None:
                return     # unconfigured: used by the next configure
            if cfg.simulator != self._sim.config:
                self._sim.reconfigure(cfg.simulator)
            self._loop.period_s = cfg.block_period_s
            self._loop.real_time_factor = cfg.real_time_factor
        self._loop.wake()   # pause_at_s may have moved
        self._publish_modes()

    def _simulation_task(self, st):
        with self._lock:
            sim_time_s = self._sim.sim_time_s if self._sim is not None else float('nan')
        st.add('sim_time_s', float(sim_time_s))
        faults = fault_words(self.params.config().simulator)
        st.add('faults', faults)
        state = 'held' if self._sim is not None and self._held() else 'streaming'
        st.summary(Level.OK, f'{state}; faults: {faults}')

    # -- streaming ------------------------------------------------------------
    def _held(self):
        if not self.active:
            return True
        pause = self.params.config().pause_at_s
        return pause >= 0 and self._sim.sim_time_s >= pause - 0.5 / self._sim.sample_rate_hz

    def _step(self):
        """One block: called by PacedLoop's worker thread, which paces it and publishes /clock."""
        cfg = self.params.config()
        with self._lock:
            block = self._sim.step(cfg.block_size)
            angle, velocity = self._sim.last_sample()
            if cfg.mean_rotation:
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
