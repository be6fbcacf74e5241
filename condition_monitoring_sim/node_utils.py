"""Helpers every node of the package shares: parameters, bad-input accounting,
paced simulation loop with /clock, and a main() with clean shutdown.

Kept small and ROS-idiomatic (after ros2/examples and ros2/demos).
"""
import argparse
import sys
import threading
import time

import rclpy
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rosgraph_msgs.msg import Clock

from condition_monitoring_sim.messages import seconds_to_time
from condition_monitoring_sim.rosenv import prepare_ros_environment


def declare(node, name, default, description, lo=None, hi=None, read_only=False,
            dynamic_typing=False):
    """Declare a parameter with a descriptor (and a range for numbers); return its value.

    Ranges make ``ros2 param set`` refuse out-of-range values with a reason
    before our own callback sees them.
    """
    d = ParameterDescriptor(description=description, read_only=read_only,
                            dynamic_typing=dynamic_typing)
    if lo is not None or hi is not None:
        if isinstance(default, bool):
            pass
        elif isinstance(default, int):
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        elif isinstance(default, float):
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi),
                                                         step=0.0)]
    return node.declare_parameter(name, default, d).value


def refuse(reason):
    """A SetParametersResult that refuses a change, with a reason shown by ``ros2 param set``."""
    return SetParametersResult(successful=False, reason=reason)


def accept():
    return SetParametersResult(successful=True)


def refuse_runtime_changes(node, names, why='read at start only: restart the node with -p to change it'):
    """Refuse, with a reason, run-time changes of parameters a node applies only at start.

    Values outside a declared range are refused by rclpy before this callback
    (with its range message); a valid value would otherwise be accepted and
    silently ignored.
    """
    names = set(names)

    def check(params):
        fixed = sorted(p.name for p in params if p.name in names)
        return refuse(f"{', '.join(fixed)}: {why}") if fixed else accept()

    node.add_on_set_parameters_callback(check)


class BadInputCounter:
    """Counts malformed input by reason and logs it throttled, never raising.

    ``counts`` feeds the node's diagnostics status.
    """

    def __init__(self, logger, throttle_s=5.0):
        self._logger = logger
        self._throttle_s = throttle_s
        self._last_log = {}
        self.counts = {}
        self.lock = threading.Lock()

    def report(self, reason, detail=''):
        now = time.monotonic()
        with self.lock:
            self.counts[reason] = self.counts.get(reason, 0) + 1
            n = self.counts[reason]
            last = self._last_log.get(reason)
            if last is None or now - last >= self._throttle_s:
                self._last_log[reason] = now
                self._logger.warning(f'bad input skipped ({reason}, {n} so far): {detail}')

    @property
    def total(self):
        with self.lock:
            return sum(self.counts.values())


class PacedLoop:
    """Runs ``step()`` on a worker thread, each call advancing simulated time by ``period_s``.

    Paces simulated time against the wall clock by ``real_time_factor``
    (1 = real time, 10 = ten times faster, 0 = as fast as possible) and, when
    the simulator is the time source, publishes ``/clock`` after each step.
    ``sim_time_s`` is the time of the next step's start. Stamps are
    ``epoch_s + sim_time_s`` so a recording has real dates.

    While ``held()`` is true the loop waits before the next step (simulated
    time and /clock stand still; ``wake()`` after changing what it reads); the
    pacing restarts from the release, so a hold is neither caught up nor an overrun.
    """

    def __init__(self, node, step, period_s, real_time_factor=1.0, publish_clock=False,
                 epoch_s=None, held=None):
        self._node = node
        self._step = step
        self._held = held
        self._hold = threading.Condition()
        self.period_s = float(period_s)
        self.real_time_factor = float(real_time_factor)
        self.epoch_s = time.time() if epoch_s is None else float(epoch_s)
        self.sim_time_s = 0.0
        self._clock_pub = node.create_publisher(Clock, '/clock', 10) if publish_clock else None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name='paced_loop', daemon=True)
        self.overruns = 0

    def now_s(self):
        """Current simulated ROS time in seconds since the epoch."""
        return self.epoch_s + self.sim_time_s

    def start(self):
        self._thread.start()

    def wake(self):
        """Re-check ``held()`` now (after a change of what it reads)."""
        with self._hold:
            self._hold.notify_all()

    def stop(self, timeout=2.0):
        self._stop.set()
        self.wake()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout)

    def _run(self):
        wall0, sim0 = time.monotonic(), self.sim_time_s
        rtf_seen = self.real_time_factor
        while not self._stop.is_set() and rclpy.ok():
            if self.real_time_factor != rtf_seen:  # re-anchor when the factor changes
                wall0, sim0, rtf_seen = time.monotonic(), self.sim_time_s, self.real_time_factor
            if self._held is not None and self._held():
                with self._hold:
                    while self._held() and not self._stop.is_set():
                        self._hold.wait(0.1)
                if self._stop.is_set():
                    break
                wall0, sim0 = time.monotonic(), self.sim_time_s   # pace from the release
            try:
                self._step()
                self.sim_time_s += self.period_s
                if self._clock_pub is not None:
                    self._clock_pub.publish(Clock(clock=seconds_to_time(self.now_s())))
            except Exception as exc:  # a step must never kill the node silently
                if self._stop.is_set() or not self._node.context.ok():
                    break  # Ctrl-C / SIGTERM invalidated the context mid-step: a clean stop
                self._node.get_logger().error(f'simulation step failed: {exc!r}')
                raise
            if rtf_seen > 0:
                due = wall0 + (self.sim_time_s - sim0) / rtf_seen
                delay = due - time.monotonic()
                if delay > 0:
                    self._stop.wait(delay)
                elif delay < -1.0:  # more than 1 s behind: count it, catch up from here
                    self.overruns += 1
                    wall0, sim0 = time.monotonic(), self.sim_time_s


def spin_in_thread(executor, name='spin'):
    """Spin ``executor`` on a daemon thread (started, returned) until its context shuts down.

    A shutdown while spinning is the normal end of a background spinner, so the
    ExternalShutdownException that rclpy raises then is not a failure.
    """
    def spin():
        try:
            executor.spin()
        except ExternalShutdownException:
            pass
    thread = threading.Thread(target=spin, name=name, daemon=True)
    thread.start()
    return thread


def node_argparser(prog, doc):
    """argparse for a node executable: --help prints the node's docstring (its
    parameters and topics); ROS arguments (--ros-args ...) pass through."""
    return argparse.ArgumentParser(prog=prog, description=doc,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)


def run_node(node_class, prog, doc, argv=None, parser=None):
    """main() body for every node: --help, rclpy init, spin until Ctrl-C or SIGTERM, clean exit.

    The node spins on a SingleThreadedExecutor, not rclpy's MultiThreadedExecutor:
    that one rescans every pending future each spin, and under a steady 200+
    messages/s it fell behind for good here, burning a core while the reader
    queue overflowed (seconds of input lost). Slow work belongs on a thread of
    the node's own (as diagnostics does).
    """
    argv = sys.argv if argv is None else argv
    prepare_ros_environment()
    from rclpy.utilities import remove_ros_args
    parser = parser or node_argparser(prog, doc)
    args = parser.parse_args(remove_ros_args(argv)[1:])
    rclpy.init(args=argv)
    node = None
    try:
        # the executor first: a node may start publishing from its constructor, and a
        # signal arriving then must not find the executor half-built
        executor = SingleThreadedExecutor()
        try:
            node = node_class(args) if _takes_args(node_class) else node_class()
        except ParameterException as exc:  # a bad -p value: one line, no traceback
            raise SystemExit(f'{prog}: error: ' + ' '.join(str(exc).split())) from None
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if rclpy.ok():
            raise
        # Ctrl-C / SIGTERM during start-up shut the context down under us
        # (e.g. while the executor was being created): that is a clean stop too
    finally:
        if node is not None:
            close = getattr(node, 'close', None)
            if close is not None:
                close()
            node.destroy_node()
        if rclpy.ok():
            rclpy.try_shutdown()
    return 0


def _takes_args(cls):
    """Whether the node class takes the parsed arguments (a positional parameter)."""
    import inspect
    try:
        params = inspect.signature(cls).parameters.values()
    except (TypeError, ValueError):
        return False
    return any(p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD) for p in params)
