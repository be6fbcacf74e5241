"""recorder: record ROS 2 topics into a rosbag2-compatible MCAP bag.

Subscribes to the listed topics, or to every topic (polling the graph, so
topics that appear later are picked up), with QoS matched to the publishers
(reliable / transient-local only when every publisher offers it, as rosbag2
does), and writes the serialised messages as they arrive (no deserialisation).
log_time = receive time on the node's clock (sim time with use_sim_time;
messages that arrive before the first /clock get the time of the first
/clock), publish_time = the publisher's source timestamp.

Data reaches the disk at least every ``flush_period_s`` (the open chunk is
closed and flushed), so a SIGKILL loses at most about that much; SIGINT or
SIGTERM finish the file (summary, indexes) and print a summary. A killed
recording has no summary: ``cm_sim bag recover BAG`` writes a finished copy
that every MCAP reader opens. At start-up the recorder looks for such
unfinished files in its output folder and says so, with the command, in its
start-up log line and in its ``recorder: bag`` status on /diagnostics (WARN;
OK otherwise, once a second).

Nothing at ``output`` is ever overwritten: configure is refused, with the reason,
when the path (or a split bag's folder) already holds a recording, finished or
killed, or any other file; give another output (a lifecycle cleanup/configure
cycle needs a new one). Only the default name takes the next free ``_1``, ``_2``.

Parameters: listed below (--help), from recording/node_params.py.

Example:
  recorder --ros-args -p topics:=[gearbox/vibration,/diagnostics] -p output:=run1.mcap
"""
import os
import sys
import time

from rclpy.clock import Clock, ClockType

from cm_base.node_utils import ManagedNode, NodeParameters, Updater, run_node
from cm_base.status import FunctionTask, Level
from recording import typesupport
from recording.errors import BagError
from recording.node_params import RECORDER
from recording.recovery import unfinished_files
from recording.ros_qos import request_for_offers
from recording.split_writer import SplitBagWriter

MAX_PENDING = 10000  # messages held while use_sim_time has no /clock yet
STATUS_PERIOD_S = 1.0  # /diagnostics status period (wall clock)


def default_output(now: float = None) -> str:
    """``bags/cm_sim_YYYYmmdd_HHMMSS.mcap`` relative to the working directory; ``_1``,
    ``_2``, ... appended when that name (file or split folder) exists: a second
    configure within the same second must not be refused for a name nobody chose."""
    stamp = time.strftime('%Y%m%d_%H%M%S', time.localtime(now))
    base = name = os.path.join('bags', f'cm_sim_{stamp}')
    k = 0
    while os.path.lexists(name + '.mcap') or os.path.lexists(name):
        k += 1
        name = f'{base}_{k}'
    return name + '.mcap'


def _qos_text(qos):
    return f'{qos.reliability.name.lower()}, {qos.durability.name.lower()}'


class Recorder(ManagedNode):
    """configure opens the bag; activate records; deactivate pauses (subscriptions dropped,
    data flushed); cleanup finishes the file (summary, indexes) and prints what was written."""

    SETUP_ERRORS = (ValueError, OSError, BagError)

    def __init__(self):
        super().__init__('recorder')
        self.params = NodeParameters(self, RECORDER, configured=self.is_configured)
        self.writer = None
        self._subs = {}
        self._closed = True

    def configure_node(self, v):
        cfg = self.params.config()     # RecorderConfig (ValueError: the field's reason)
        self._wanted = None if cfg.topics is None else {self._resolve(t) for t in cfg.topics}
        self._exclude = set(cfg.exclude)
        self._flush_s, self._depth = cfg.flush_period_s, cfg.queue_depth
        self.writer = SplitBagWriter(cfg.output or default_output(),   # BagError: refused
                                     split_size_bytes=cfg.split_size_bytes,
                                     split_duration_ns=cfg.split_duration_ns,
                                     chunk_size=cfg.chunk_size_bytes,
                                     compression=cfg.compression)
        folder = os.path.dirname(os.path.abspath(self.writer.path))
        self.unfinished = unfinished_files(folder, exclude=[self.writer.path])
        line = f'recording to {self.writer.path}' + (
            ' (split bag folder)' if self.writer.split else '')
        if self.unfinished:
            self.get_logger().warning(f'{line}; {recover_hint(self.unfinished)}')
        else:
            self.get_logger().info(line)
        self.updater = Updater(self, 'bag')       # '<ns>/recorder: bag', wall clock
        self.updater.add(FunctionTask('bag', self._bag_task))
        self._subs = {}
        self._pending = []  # arrived before the first /clock (use_sim_time)
        self._skipped = set()
        self._started = time.monotonic()
        self._last_flush = time.monotonic()
        self._dirty = False
        self._closed = False
        # Wall-clock timers: with use_sim_time a paused simulation must not stop discovery.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.own(self.create_timer(cfg.poll_period_s, self._discover, clock=steady))
        # checked 4 times per period, flushed once half a period old: data waits in memory
        # at most ~3/4 of flush_period_s (plus executor lag), never more than the period
        self.own(self.create_timer(self._flush_s / 4, self._flush_if_due, clock=steady))
        self.updater.start(STATUS_PERIOD_S)

    def activate_node(self):
        """Recording starts (subscriptions made now, so nothing is written while inactive)."""
        self._discover()
        self.updater.update()

    def deactivate_node(self):
        """Recording pauses: the subscriptions go, what was received reaches the disk."""
        for sub in self._subs.values():
            self.destroy_subscription(sub)
        self._subs.clear()
        self._flush()

    def release_node(self):
        self.finish()

    def _bag_task(self, st):
        st.values.update(output=self.writer.path, messages=self.writer.message_count,
                         topics=len(self._subs), unfinished_files=len(self.unfinished))
        # messages per topic, keyed by the topic's name: a silent topic shows up here
        st.values.update(sorted(self.writer.topic_counts().items()))
        if self.unfinished:
            st.summary(Level.WARN, recover_hint(self.unfinished))
            st.add('recover', '; '.join(f'cm_sim bag recover {p}' for p in self.unfinished))
        else:
            st.summary(Level.OK, f'recording {len(self._subs)} topics to {self.writer.path}')

    def _resolve(self, name):
        from rclpy.expand_topic_name import expand_topic_name
        return expand_topic_name(name, self.get_name(), self.get_namespace())

    def _discover(self):
        """Subscribe to new wanted topics that have publishers (their QoS decides ours)."""
        if not self.active:
            return
        for name, types in self.get_topic_names_and_types():
            if name in self._subs or name in self._skipped:
                continue
            if self._wanted is None:
                if name in self._exclude:
                    continue
            elif name not in self._wanted:
                continue
            if len(types) != 1:
                self.get_logger().warning(f'not recording {name}: several types {types}')
                self._skipped.add(name)
                continue
            offered = [i.qos_profile for i in self.get_publishers_info_by_topic(name)]
            if not offered:
                continue  # subscribers only so far: wait for a publisher to match its QoS
            try:
                cls = typesupport.message_class(types[0])
                self.writer.add_topic(name, types[0], offered)
            except typesupport.UnknownTypeError as exc:
                self.get_logger().warning(f'not recording {name}: {exc}')
                self._skipped.add(name)
                continue
            qos = request_for_offers(offered, self._depth)
            self._subs[name] = self.create_subscription(
                cls, name, self._callback_for(name), qos, raw=True)
            self.get_logger().info(f'recording {name} [{types[0]}] ({_qos_text(qos)}; '
                                   f'{len(offered)} publisher(s))')

    def _callback_for(self, topic):
        writer, clock = self.writer, self.get_clock()

        def on_message(data, info):
            now_ns = clock.now().nanoseconds
            if now_ns == 0:  # use_sim_time and no /clock yet: hold until time is known
                if len(self._pending) < MAX_PENDING:
                    self._pending.append((topic, data, info.get('source_timestamp') or 0))
                return
            if self._pending:
                for t, d, sent in self._pending:
                    writer.write(t, d, now_ns, sent or now_ns)
                self._pending.clear()
            writer.write(topic, data, now_ns, info.get('source_timestamp') or now_ns)
            self._dirty = True
            if time.monotonic() - self._last_flush >= self._flush_s:
                self._flush()
        return on_message

    def _flush(self):
        self.writer.flush()
        self._last_flush = time.monotonic()
        self._dirty = False

    def _flush_if_due(self):
        if self._dirty and time.monotonic() - self._last_flush >= self._flush_s * 0.5:
            self._flush()

    def finish(self):
        """Finish the bag (summary, indexes, metadata) and print what was recorded."""
        if self._closed:
            return
        self._closed = True
        for sub in self._subs.values():
            self.destroy_subscription(sub)
        self._subs = {}
        try:
            for t, d, sent in self._pending:  # /clock never came: the send time is all we have
                self.writer.write(t, d, sent or time.time_ns(), sent or None)
            self.writer.close()
        except (BagError, OSError) as exc:
            print(f'recorder: error: could not finish {self.writer.path}: {exc}', file=sys.stderr)
            return
        elapsed = time.monotonic() - self._started
        counts = self.writer.topic_counts()
        size = _path_size(self.writer.path)
        lines = [f'recorder: wrote {self.writer.message_count} messages on {len(counts)} topics, '
                 f'{size / 1e6:.2f} MB, in {elapsed:.1f} s to {self.writer.path}']
        lines += [f'  {name}: {n}' for name, n in sorted(counts.items())]
        print('\n'.join(lines), flush=True)


def recover_hint(paths):
    """One line: which earlier recordings are unfinished and the command that recovers them."""
    cmds = '; '.join(f'cm_sim bag recover {p}' for p in paths)
    return (f'{len(paths)} earlier recording(s) in the output folder unfinished (writer killed, '
            f'or still recording): {", ".join(paths)}; to make a finished copy that every MCAP '
            f'reader opens: {cmds}')


def _path_size(path):
    if os.path.isdir(path):
        return sum(os.path.getsize(os.path.join(path, n)) for n in os.listdir(path))
    return os.path.getsize(path) if os.path.exists(path) else 0


def main(argv=None):
    # run_node's SingleThreadedExecutor: rclpy dispatches it several times faster than the
    # multi-threaded one (measured here: ~2000 vs ~350 raw 4.8 kB messages/s).
    return run_node(Recorder, 'recorder', __doc__ + '\n' + RECORDER.help_text(), argv)


if __name__ == '__main__':
    sys.exit(main())
