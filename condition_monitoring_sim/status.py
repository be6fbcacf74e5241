"""A node's status built from small tasks, in the style of diagnostic_updater (no ROS import).

An ``Updater`` (node_utils, the ROS side) owns the period, the publishing on
/diagnostics and the hardware_id; each period it makes one ``Status`` and lets
every task fill its part: the worst level wins and the messages of that level are
joined (diagnostic_updater's CompositeDiagnosticTask / mergeSummary). Values are
numbers where they are numbers; ``messages.make_status`` writes them so that
``float()`` reads them back exactly.
"""
import collections
import enum
import threading
import time


MODAL_TRACKING = 'modal tracking'   # the diagnostics node's status
COMPACTION = 'compaction'           # the compactor's


def status_name_of(node_path, what):
    """A status name in the diagnostic_updater style: '<ns>/<node>: <what>' (no leading /)."""
    return f"{node_path.strip('/')}: {what}"


def status_kind(name):
    """The <what> part of a status name '<ns>/<node>: <what>' ('' if it has none)."""
    return name.rpartition(': ')[2] if ': ' in name else ''


class Level(enum.IntEnum):
    """diagnostic_msgs/DiagnosticStatus levels, with their byte values."""
    OK = 0
    WARN = 1
    ERROR = 2
    STALE = 3


class Status:
    """One status being filled by the tasks: level, message, ordered values."""

    def __init__(self):
        self.level = Level.OK
        self.message = ''
        self.values = {}

    def summary(self, level, message):
        """Merge a task's verdict: a worse level replaces the message, an equal one adds
        to it (STALE is worse than ERROR, as diagnostic_aggregator ranks it)."""
        level = Level(level)
        if level > self.level:
            self.level, self.message = level, message
        elif level == self.level and message:
            self.message = f'{self.message}; {message}' if self.message else message

    def add(self, key, value):
        self.values[key] = value


class Task:
    """Fills part of a status; ``run(status)`` is called once per period."""
    name = ''

    def run(self, status):
        raise NotImplementedError


class FunctionTask(Task):
    def __init__(self, name, fn):
        self.name, self._fn = name, fn

    def run(self, status):
        self._fn(status)


class InputRateTask(Task):
    """Input rate and staleness (FrequencyStatus + TimeStampStatus of diagnostic_updater).

    ``tick(n)`` at each accepted input (n samples); the status gets ``blocks_per_s`` over
    the last ``window_s`` of wall time, ``input_age_s`` and STALE with the reason when no
    input came for ``stale_timeout_s()`` (a callable: the timeout may change live).
    """
    name = 'input rate'

    def __init__(self, stale_timeout_s, window_s=5.0, clock=time.monotonic):
        self._timeout, self._window_s, self._clock = stale_timeout_s, window_s, clock
        self._ticks = collections.deque(maxlen=5000)
        self._lock = threading.Lock()
        self.last = None
        self.count = 0

    def tick(self, n=1):
        now = self._clock()
        with self._lock:
            self._ticks.append((now, n))
            self.last = now
            self.count += 1

    def run(self, status):
        now = self._clock()
        with self._lock:
            recent = [w for w, _ in self._ticks if now - w <= self._window_s]
            last = self.last
        span = recent[-1] - recent[0] if len(recent) > 1 else 0.0
        status.add('blocks_per_s', float((len(recent) - 1) / span) if span > 0 else 0.0)
        status.add('input_age_s', float(now - last) if last is not None else float('nan'))
        if last is None:
            status.summary(Level.STALE, 'no input yet')
        elif now - last > self._timeout():
            status.summary(Level.STALE, f'no input for {now - last:.1f} s')

    @property
    def stale(self):
        return self.last is None or self._clock() - self.last > self._timeout()


class BadInputTask(Task):
    """Counts of bad input by reason (a BadInputCounter's); WARN-free, in the message."""
    name = 'bad input'

    def __init__(self, counter, always=()):
        self._counter, self._always = counter, tuple(always)

    def run(self, status):
        with self._counter.lock:
            counts = dict(self._counter.counts)
        status.add('bad_input_total', sum(counts.values()))
        for k in self._always:
            status.add(f'bad_input_{k}', counts.get(k, 0))
        for k, v in counts.items():
            status.values.setdefault(f'bad_input_{k}', v)
        if counts and status.level != Level.STALE:
            words = f'{sum(counts.values())} bad input message(s) skipped'
            status.message = f'{status.message}; {words}' if status.message else words
