"""player: replay a rosbag2-compatible MCAP bag (a .mcap file or a bag folder).

Publishes every message with its recorded timing (log time) scaled by
``rate``, the serialised bytes as recorded (no deserialisation), each topic
with the QoS its publishers offered when it was recorded (rosbag2's rule:
the recorded profile when all publishers agreed, else the default). With
``clock_hz`` > 0 it publishes ``/clock`` with the bag's time, so nodes with
``use_sim_time`` follow the bag (recorded ``/clock`` messages are then not
replayed). Exits when done (unless ``loop``); a missing, empty or non-MCAP
file is one error line and exit code 2, and so is a bag with non-ROS 2
channels (message encoding other than cdr). An unfinished file (recorder
killed) is one warning line and the recovered part is played; so is a file
with a damaged chunk (its messages are skipped).

Usage:
  player BAG [--ros-args -p rate:=2.0 ...]

Parameters: listed below (--help), from recording/node_params.py.
"""
import dataclasses
import sys
import threading
import time

import rclpy
from rclpy.exceptions import ParameterException
from builtin_interfaces.msg import Time
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.task import Future
from rosgraph_msgs.msg import Clock

from cm_base.node_utils import ManagedNode, NodeParameters, node_argparser
from cm_base.rosenv import prepare_ros_environment
from recording import typesupport
from recording.errors import BagError
from recording.node_params import PLAYER
from recording.reader import BagReader
from cm_base.params import ParameterError
from recording.ros_qos import offer_for_recorded, yaml_to_profiles


class Player(ManagedNode):
    """configure opens the bag and makes the publishers; activate plays (the first time
    from the start, then on from where it paused); deactivate pauses the playback (the
    bag's time stands still); cleanup closes the bag."""

    SETUP_ERRORS = (ValueError, OSError, BagError)

    def __init__(self, args=None):
        super().__init__('player')
        self.params = NodeParameters(self, PLAYER, configured=self.is_configured)
        self._bag_arg = getattr(args, 'bag', None)
        self.reader = self._thread = None
        self.done = Future()
        self.exit_code = 0
        self.published = 0
        self._stop = threading.Event()
        self._running = threading.Event()   # set while active: the playback goes on

    def configure_node(self, v):
        cfg = self.params.config()     # PlayerConfig (ValueError: e.g. a malformed remap)
        if self._bag_arg:
            cfg = dataclasses.replace(cfg, bag=self._bag_arg)
        self.cfg = cfg
        path, wanted, remaps = cfg.bag, cfg.topics or (), cfg.remaps
        if not path:
            raise BagError('no bag given (player BAG, or -p bag:=PATH)')

        self.reader = BagReader(path)  # BagError on a missing / empty / non-MCAP file
        self._warned = []
        self._warn_recoveries()
        self.info = self.reader.info()
        self._pubs = {}
        topics = self.info.topics
        if wanted:
            names = {t.name for t in topics}
            missing = [w for w in wanted if w not in names]
            if missing:
                self.get_logger().warning(f'topics not in the bag: {", ".join(missing)}')
            topics = [t for t in topics if t.name in wanted]
        self._clock_pub = None
        if cfg.clock_hz > 0:
            self._clock_pub = self.own(self.create_lifecycle_publisher(Clock, '/clock', 10))
        for t in topics:
            if self._clock_pub is not None and t.name == '/clock':
                self.get_logger().info('recorded /clock not replayed: publishing the bag time')
                continue
            try:
                cls = typesupport.message_class(t.type)
            except typesupport.UnknownTypeError as exc:
                self.get_logger().warning(f'not playing {t.name}: {exc}')
                continue
            try:
                qos = offer_for_recorded(yaml_to_profiles(t.offered_qos_profiles))
            except ValueError as exc:
                self.get_logger().warning(f'{t.name}: recorded QoS unreadable ({exc}); default QoS')
                qos = offer_for_recorded([])
            qos.depth = max(qos.depth, cfg.queue_depth)  # depth does not affect QoS compatibility
            self._pubs[t.name] = self.own(self.create_lifecycle_publisher(
                cls, remaps.get(t.name, t.name), qos))
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name='player', daemon=True)
        n = sum(t.count for t in topics if t.name in self._pubs)
        print(f'player: playing {path}: {n} messages on {len(self._pubs)} topics, '
              f'{self.info.duration_s:.2f} s at rate {cfg.rate:g}', flush=True)

    def activate_node(self):
        self._running.set()
        if not self._thread.is_alive():
            self._thread.start()

    def deactivate_node(self):
        self._running.clear()

    def release_node(self):
        self._stop.set()
        self._running.set()   # a paused playback wakes to stop
        if self._thread is not None and self._thread.is_alive():
            self._thread.join(2.0)
        self._running.clear()
        if self.reader is not None:
            self.reader.close()
        self.reader = self._thread = None

    def _wait_while_paused(self):
        """Wall seconds spent paused (deactivated) here; None if stopped meanwhile."""
        if self._running.is_set():
            return 0.0
        paused = time.monotonic()
        self._running.wait()
        return None if self._stop.is_set() else time.monotonic() - paused

    def _warn_recoveries(self):
        """One line per unfinished or damaged file, when first known (damage may only
        show while reading)."""
        for rec in self.reader.recoveries:
            if rec not in self._warned:
                self._warned.append(rec)
                print(f'player: warning: {rec}', file=sys.stderr, flush=True)

    def _publish_clock(self, bag_ns):
        if self._clock_pub is not None:
            sec, nsec = divmod(int(bag_ns), 10 ** 9)  # exact: no float seconds
            self._clock_pub.publish(Clock(clock=Time(sec=sec, nanosec=nsec)))

    def _run(self):
        try:
            end = time.monotonic() + self.cfg.wait_subscribers_s
            while time.monotonic() < end and not all(
                    p.get_subscription_count() for p in self._pubs.values()):
                if self._stop.wait(0.05):
                    return
            if self._stop.wait(self.cfg.delay_s):
                return
            while not self._stop.is_set():
                self._play_once()
                if not self.cfg.loop:
                    break
            # Samples still being repaired would be lost if we exited now (rosbag2 has
            # --wait-for-all-acked for the same reason).
            end = time.monotonic() + self.cfg.ack_timeout_s
            for pub in self._pubs.values():
                left = end - time.monotonic()
                if left <= 0 or self._stop.is_set():
                    break
                pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))
        except BagError as exc:
            print(f'player: error: {exc}', file=sys.stderr, flush=True)
            self.exit_code = 1
        finally:
            self._warn_recoveries()
            print(f'player: published {self.published} messages', flush=True)
            # played to the end: the process exits; stopped by cleanup/shutdown: it stays
            # up for its lifecycle manager (Ctrl-C ends it)
            if not self._stop.is_set() and not self.done.done():
                self.done.set_result(True)
            if self.executor is not None:
                self.executor.wake()

    def _play_once(self):
        rate = self.cfg.rate
        t0 = self.info.start_ns + int(self.cfg.start_offset_s * 1e9)
        wall0 = time.monotonic()
        clock_period = 1.0 / self.cfg.clock_hz if self.cfg.clock_hz > 0 else None
        next_clock = wall0
        self._publish_clock(t0)
        for m in self.reader.messages(list(self._pubs)):
            if m.log_time_ns < t0:
                continue
            due = wall0 + (m.log_time_ns - t0) / 1e9 / rate
            while True:  # sleep until due, publishing /clock on its ticks meanwhile
                paused_s = self._wait_while_paused()
                if paused_s is None:
                    return
                if paused_s:   # the bag's time stood still: so does its schedule
                    wall0, next_clock, due = wall0 + paused_s, next_clock + paused_s, due + paused_s
                now = time.monotonic()
                if clock_period is not None and now >= next_clock:
                    self._publish_clock(t0 + int((now - wall0) * rate * 1e9))
                    next_clock += clock_period * max(1, int((now - next_clock) / clock_period) + 1)
                if now >= due:
                    break
                wake = due if clock_period is None else min(due, next_clock)
                if self._stop.wait(min(max(0.0, wake - now), 0.1)):   # 0.1: see a pause soon
                    return
            self._pubs[m.topic].publish(m.data)
            self.published += 1
        # the bag's end time, repeated for 0.2 s: /clock followers (rclpy's time source)
        # subscribe best effort, and one sample sent just before exit can be lost
        for _ in range(5):
            self._publish_clock(self.info.end_ns)
            if self._clock_pub is None or self._stop.wait(0.05):
                break


def main(argv=None):
    argv = sys.argv if argv is None else argv
    prepare_ros_environment()
    from rclpy.utilities import remove_ros_args
    parser = node_argparser('player', __doc__ + '\n' + PLAYER.help_text())
    parser.add_argument('bag', nargs='?', help='bag: .mcap file or rosbag2 bag folder')
    args = parser.parse_args(remove_ros_args(argv)[1:])
    rclpy.init(args=argv)
    node = None
    code = 0
    try:
        node = Player(args)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        if node.params['autostart']:
            node.autostart()     # NodeSetupError (the BagError's line) if the bag is unusable
        executor.spin_until_future_complete(node.done)
        code = node.exit_code
    except (BagError, ParameterException, ParameterError) as exc:  # a bad file or value: one line
        print('player: error: ' + ' '.join(str(exc).split()), file=sys.stderr, flush=True)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
