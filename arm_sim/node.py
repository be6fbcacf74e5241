"""arm_sim: a flexible-joint planar robot arm moving between poses (ROS 2 node).

Streams the arm of arm_sim.model (a lumped flexible-joint model, 2 or 3 links) at a
fixed sample rate, computed in blocks, with a joint's stiffness loss changeable at run
time (`ros2 param set /arm_sim joint_stiffness_factor "[0.8, 1.0]"`). Changes take
effect from the next block; an impossible value is refused with a reason and the stream
goes on.

Published topics (relative names, so namespaces and remaps work):
  joint_states     sensor_msgs/JointState, one per sample (a block's messages sent
                   together): joints joint_1..joint_n; position = link angle (rad,
                   sensor noise included), velocity = link rate (rad/s), effort =
                   motor torque (N*m, noise included: the measured input). Stamp =
                   start epoch + sim time.
  arm/true_modes   std_msgs/Float64MultiArray, one-row labelled table (row label
                   'true_modes'): time (s), mode_<i>_hz (ascending; the lowest n are
                   the servo modes), mode_<i>_damping_ratio, joint_<j>_rad (the pose
                   they are at), joint_<j>_stiffness_factor. Latched (transient
                   local); after a block whenever the pose moved or a setting changed,
                   and at ~1 Hz.
  /diagnostics     diagnostic_msgs/DiagnosticArray, ~1 Hz (wall clock):
                   '<ns>/arm_sim: simulation', the fault simulated and the pose
  /clock           rosgraph_msgs/Clock after every block when publish_clock is true.

Sim time starts at 0 when the node is configured; pause_at_s is in sim seconds. With
real_time_factor 0 the simulator runs as fast as it can. Lifecycle and parameters:
see --help and README.
"""
# mypy: disallow-untyped-calls=False, disallow-subclassing-any=False
import threading
import time
from typing import Any

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from arm_sim.node_params import TABLE, ArmNodeConfig
from arm_sim.simulator import ArmConfig, ArmSimulator
from cm_base.messages import scalars_to_msg, seconds_to_time
from cm_base.node_utils import ManagedNode, NodeParameters, PacedLoop, Updater, run_node
from cm_base.status import SIMULATION, FunctionTask, Level

STATUS_PERIOD_S = 1.0     # /diagnostics period (wall clock)
MODES_PERIOD_S = 1.0      # arm/true_modes at least this often (wall clock)
POSE_MOVED_RAD = 0.01     # a pose change that publishes the truth again
JOINT_STATE_DEPTH = 1000  # a block of one message per sample goes out at once


def fault_words(cfg: ArmConfig) -> str:
    """The joint stiffness losses ``cfg`` simulates, in words ('none' if healthy)."""
    return ', '.join(f'joint_{i + 1} stiffness x{f:g}'
                     for i, f in enumerate(cfg.params.joint_stiffness_factor) if f != 1.0) \
        or 'none'


class ArmSimNode(ManagedNode):
    """Thin adapter: parameters -> ArmNodeConfig -> ArmSimulator; blocks -> topics.

    configure builds the simulator and the publishers; activate streams; deactivate
    holds the stream at the next block boundary; cleanup drops the simulator (sim time
    restarts at 0)."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__('arm_sim', **node_kwargs)
        self._lock = threading.RLock()   # the worker holds it while stepping
        self._loop: PacedLoop | None = None
        self._sim: ArmSimulator | None = None
        self._truth_pose: np.ndarray | None = None
        self.params = NodeParameters(self, TABLE, check_change=self._check_change,
                                     apply=self._apply_change, configured=self.is_configured)

    # -- lifecycle --------------------------------------------------------------
    def configure_node(self, values: dict[str, Any]) -> None:
        cfg: ArmNodeConfig = self.params.config()     # ValueError: the core's reason
        self._sim = ArmSimulator(cfg.simulator)
        self._js_pub = self.own(self.create_lifecycle_publisher(
            JointState, 'joint_states', JOINT_STATE_DEPTH))
        self._modes_pub = self.latched_publisher(Float64MultiArray, 'arm/true_modes')
        self._loop = self.paced_loop(self._step, cfg.block_period_s, cfg.real_time_factor,
                                     cfg.publish_clock, cfg.epoch_s, self._held)
        self._truth_pose = None
        self._next_truth = 0.0
        self.own(self.create_timer(MODES_PERIOD_S, self._publish_modes))
        self.updater = Updater(self, SIMULATION)
        self.updater.add(FunctionTask('simulation', self._simulation_task))
        self.updater.start(STATUS_PERIOD_S)
        self._loop.start()
        self.get_logger().info(
            f'configured: {cfg.simulator.params.n_links} joints at '
            f'{cfg.simulator.sample_rate_hz:g} Hz in blocks of {cfg.block_size}, '
            f"real_time_factor {cfg.real_time_factor:g}, /clock "
            f"{'on' if cfg.publish_clock else 'off'}")

    def activate_node(self) -> None:
        self._publish_modes()        # latched: the truth first
        assert self._loop is not None
        self._loop.wake()

    def release_node(self) -> None:
        if self._loop is not None:
            self._loop.stop()
        self._loop = self._sim = None

    # -- parameters -----------------------------------------------------------
    def _check_change(self, new: ArmNodeConfig, names: list[str]) -> None:
        """The core's check of a changed configuration (nothing changed)."""
        with self._lock:
            if self._sim is not None:
                self._sim.check(new.simulator)

    def _apply_change(self, names: list[str], cfg: ArmNodeConfig) -> None:
        """Apply an accepted change between two blocks (it was checked)."""
        with self._lock:
            if self._sim is None or self._loop is None:
                return     # unconfigured: used by the next configure
            if cfg.simulator != self._sim.config:
                self._sim.reconfigure(cfg.simulator)
            self._loop.period_s = cfg.block_period_s
            self._loop.real_time_factor = cfg.real_time_factor
        self._loop.wake()   # pause_at_s may have moved
        self._truth_pose = None
        self._publish_modes()

    def _simulation_task(self, st: Any) -> None:
        with self._lock:
            sim = self._sim
            sim_time_s = sim.sim_time_s if sim is not None else float('nan')
            pose = sim.pose_rad.tolist() if sim is not None else []
        st.add('sim_time_s', float(sim_time_s))
        faults = fault_words(self.params.config().simulator)
        st.add('faults', faults)
        st.add('pose_rad', ' '.join(f'{q:.4f}' for q in pose))
        state = 'held' if sim is not None and self._held() else 'streaming'
        st.summary(Level.OK, f'{state}; faults: {faults}')

    # -- streaming ------------------------------------------------------------
    def _held(self) -> bool:
        if not self.active or self._sim is None:
            return True
        pause = self.params.config().pause_at_s
        return bool(pause >= 0 and
                    self._sim.sim_time_s >= pause - 0.5 / self._sim.sample_rate_hz)

    def _step(self) -> None:
        """One block: called by PacedLoop's worker thread, which paces it and publishes /clock."""
        cfg = self.params.config()
        assert self._loop is not None
        with self._lock:
            assert self._sim is not None
            block = self._sim.step(cfg.block_size)
            names = self._sim.joint_names
            pose = self._sim.pose_rad
        epoch = self._loop.epoch_s
        for t_s, q, qd, tau in zip(block.time_s.tolist(), block.position_rad.tolist(),
                                   block.velocity_rad_s.tolist(), block.effort_nm.tolist()):
            msg = JointState(name=names, position=q, velocity=qd, effort=tau)
            msg.header.stamp = seconds_to_time(epoch + t_s)
            self._js_pub.publish(msg)
        last = self._truth_pose
        now = time.monotonic()
        if (last is None or np.max(np.abs(pose - last)) > POSE_MOVED_RAD) \
                and now >= self._next_truth:
            self._next_truth = now + 0.1    # at most 10 a second while the arm moves
            self._publish_modes()

    def _publish_modes(self) -> None:
        """arm/true_modes: time, the modes and their damping, the pose, the factors."""
        with self._lock:
            if self._sim is None or self._loop is None:
                return
            modes = self._sim.true_modes()
            pose = self._sim.pose_rad
            factors = self._sim.config.params.joint_stiffness_factor
            row = {'time': self._loop.epoch_s + self._sim.sim_time_s}
        row.update({f'mode_{i + 1}_hz': f for i, f in enumerate(modes.freq_hz.tolist())})
        row.update({f'mode_{i + 1}_damping_ratio': z
                    for i, z in enumerate(modes.damping_ratio.tolist())})
        row.update({f'joint_{j + 1}_rad': q for j, q in enumerate(pose.tolist())})
        row.update({f'joint_{j + 1}_stiffness_factor': f for j, f in enumerate(factors)})
        self._truth_pose = pose
        self._modes_pub.publish(scalars_to_msg(row, row_label='true_modes'))


def main(argv: list[str] | None = None) -> int:
    """Run the node (see the module text and --help)."""
    doc = (__doc__ or '') + '\n' + TABLE.help_text()
    return int(run_node(ArmSimNode, 'arm_sim', doc, argv=argv))


if __name__ == '__main__':
    raise SystemExit(main())
