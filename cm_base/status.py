"""A node's statuses built from small tasks, in the style of diagnostic_updater (no ROS import).

An ``Updater`` (node_utils, the ROS side) owns the period, the publishing on
/diagnostics and the hardware_id; each period every task fills its own ``Status``,
published as its own DiagnosticStatus named ``<ns>/<node>: <task>`` (diagnostic_updater
publishes one status per task, which is what diagnostic_aggregator groups). The node's
overall status is derived from them by :func:`merge_tasks`: the worst level wins and
the messages of that level are joined (diagnostic_updater's mergeSummary), then the
words of the annotating tasks (bad input, audit) are added. Values are numbers where
they are numbers; ``messages.make_status`` writes them so that ``float()`` reads them
back exactly.
"""
import collections
import enum
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from contextlib import AbstractContextManager
from typing import Any, Protocol


MODAL_TRACKING = 'modal tracking'   # the diagnostics node's tracking task
SENSOR_HEALTH = 'sensor health'     # the diagnostics node's channels set aside
COMPACTION = 'compaction'           # the compactor's
SIMULATION = 'simulation'           # gearbox_sim's: the faults it simulates
INPUT_RATE = 'input rate'
BAD_INPUT = 'bad input'
AUDIT = 'audit'                     # every node's: changes, refusals, lock
# tasks whose words annotate the node's message (they never set its level)
ANNOTATING = (BAD_INPUT, AUDIT)


def status_name_of(node_path: str, what: str) -> str:
    """Return a status name in the diagnostic_updater style: '<ns>/<node>: <what>' (no leading /)."""
    return f"{node_path.strip('/')}: {what}"


def status_kind(name: str) -> str:
    """Return the <what> part of a status name '<ns>/<node>: <what>' ('' if it has none)."""
    return name.rpartition(': ')[2] if ': ' in name else ''


def status_node(name: str) -> str:
    """Return the '<ns>/<node>' part of a status name '<ns>/<node>: <what>' (the name if none)."""
    return name.rpartition(': ')[0] if ': ' in name else name


class Level(enum.IntEnum):
    """Levels of diagnostic_msgs/DiagnosticStatus, with their byte values."""

    OK = 0
    WARN = 1
    ERROR = 2
    STALE = 3


class Status:
    """One status being filled by the tasks: level, message, ordered values."""

    def __init__(self) -> None:
        self.level = Level.OK
        self.message = ''
        self.values: dict[str, Any] = {}

    def summary(self, level: int, message: str) -> None:
        """Merge a task's verdict: a worse level replaces the message, an equal one adds to it.

        STALE is worse than ERROR, as diagnostic_aggregator ranks it.
        """
        level = Level(level)
        if level > self.level:
            self.level, self.message = level, message
        elif level == self.level and message:
            self.message = f'{self.message}; {message}' if self.message else message

    def add(self, key: str, value: Any) -> None:
        """Set the value ``key`` (a later add of the same key replaces it)."""
        self.values[key] = value


def level_of(level: int | bytes | bytearray | str) -> Level:
    """Return a Level from a Level, an int, a DiagnosticStatus byte string or a level name."""
    if isinstance(level, (bytes, bytearray)):
        level = level[0]
    return Level[level] if isinstance(level, str) else Level(level)


def merge_tasks(parts: Iterable[tuple[str, Any, str, Mapping[str, Any]]]) -> Status:
    """Return the node's overall status from its task statuses, in publishing order.

    Parameters
    ----------
    parts : iterable of (task, level, message, values)
        ``task`` the <what> of each status name, ``level`` a Level, int, byte string or
        name, ``values`` a mapping (merged into the result, later keys win).

    Returns
    -------
    Status
        The worst level with the messages of that level joined, then the words of the
        :data:`ANNOTATING` tasks unless the node is STALE (their levels do not count).
    """
    st, notes = Status(), list[str]()
    for task, level, message, values in parts:
        st.values.update(values)
        if task in ANNOTATING:
            if message and level_of(level) != Level.STALE:
                notes.append(message)
        else:
            st.summary(level_of(level), message)
    if notes and st.level != Level.STALE:
        st.message = '; '.join(([st.message] if st.message else []) + notes)
    return st


def merge_by_node(parts: Iterable[tuple[str, Any, str, Mapping[str, Any]]]) -> dict[str, Status]:
    """Return ``{'<ns>/<node>': Status}``, :func:`merge_tasks` per node.

    ``parts`` are (status name, level, message, values) of task statuses (any number of
    nodes).
    """
    by_node: dict[str, list[tuple[str, Any, str, Mapping[str, Any]]]] = {}
    for name, level, message, values in parts:
        by_node.setdefault(status_node(name), []).append(
            (status_kind(name), level, message, values))
    return {node: merge_tasks(p) for node, p in by_node.items()}


def merge_statuses(statuses: Iterable[Any]) -> dict[str, Status]:
    """Apply :func:`merge_by_node` to DiagnosticStatus messages.

    Any objects with ``name``, ``level``, ``message`` and ``values`` of key/value pairs
    do, e.g. the array one update of a node publishes.
    """
    return merge_by_node((s.name, s.level, s.message, {kv.key: kv.value for kv in s.values})
                         for s in statuses)


class Task:
    """Fills part of a status; ``run(status)`` is called once per period."""

    name = ''

    def run(self, status: Status) -> None:
        """Fill this task's part of ``status``."""
        raise NotImplementedError


class FunctionTask(Task):
    """A task whose ``run`` is a function of the status."""

    def __init__(self, name: str, fn: Callable[[Status], None]) -> None:
        self.name, self._fn = name, fn

    def run(self, status: Status) -> None:
        """Call the function on ``status``."""
        self._fn(status)


class InputRateTask(Task):
    """Input rate and staleness (FrequencyStatus + TimeStampStatus of diagnostic_updater).

    ``tick(n)`` at each accepted input (n samples); the status gets ``blocks_per_s`` over
    the last ``window_s`` of wall time, ``input_age_s`` and STALE with the reason when no
    input came for ``stale_timeout_s()`` (a callable: the timeout may change live).
    """

    name = INPUT_RATE

    def __init__(self, stale_timeout_s: Callable[[], float], window_s: float = 5.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._timeout, self._window_s, self._clock = stale_timeout_s, window_s, clock
        self._ticks: collections.deque[tuple[float, int]] = collections.deque(maxlen=5000)
        self._lock = threading.Lock()
        self.last: float | None = None
        self.count = 0

    def tick(self, n: int = 1) -> None:
        """Count one accepted input of ``n`` samples, now."""
        now = self._clock()
        with self._lock:
            self._ticks.append((now, n))
            self.last = now
            self.count += 1

    def seen(self) -> None:
        """Note input that arrived but could not be used (a named channel missing).

        The source is alive, so not STALE; no tick, so blocks_per_s counts usable input only.
        """
        with self._lock:
            self.last = self._clock()

    def run(self, status: Status) -> None:
        """Add the rate and age; STALE with the reason when input stopped."""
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
    def stale(self) -> bool:
        """Whether no input came yet or none for the timeout."""
        return self.last is None or self._clock() - self.last > self._timeout()


class Counts(Protocol):
    """What BadInputTask reads of a counter (node_utils.BadInputCounter): counts by reason."""

    @property
    def lock(self) -> AbstractContextManager[Any]:
        """The lock held while ``counts`` is read."""

    @property
    def counts(self) -> Mapping[str, int]:
        """Number of bad inputs by reason."""


class BadInputTask(Task):
    """Counts of bad input by reason (a BadInputCounter's); always OK, the count in the message.

    An annotating task: :func:`merge_tasks` adds it to the node's message.
    """

    name = BAD_INPUT

    def __init__(self, counter: Counts, always: Iterable[str] = ()) -> None:
        self._counter, self._always = counter, tuple(always)

    def run(self, status: Status) -> None:
        """Add the total and the count per reason (``always``' reasons even at 0)."""
        with self._counter.lock:
            counts = dict(self._counter.counts)
        status.add('bad_input_total', sum(counts.values()))
        for k in self._always:
            status.add(f'bad_input_{k}', counts.get(k, 0))
        for k, v in counts.items():
            status.values.setdefault(f'bad_input_{k}', v)
        if counts:
            status.summary(Level.OK, f'{sum(counts.values())} bad input message(s) skipped')


RECENT_CHANGE_S = 60.0   # wall s a parameter change or reset stays in the status message


class AuditLog:
    """The state-changing acts on one node and the refused attempts.

    Acts are parameter changes, baseline resets and lifecycle transitions: counted, the
    last of each kept with its wall time (s since 1970) for the status. Thread-safe; the
    ROS side logs them.

    ``noted`` acts (parameter changes and resets, not transitions) are also named in the
    status message for RECENT_CHANGE_S: a threshold raised to 99 % must not read as a
    plain OK.
    """

    def __init__(self, clock: Callable[[], float] = time.time) -> None:
        self._clock = clock
        self._lock = threading.Lock()
        self.changes_total = 0
        self.refused_total = 0
        self.last_change, self.last_change_time_s = '', float('nan')
        self.last_refusal, self.last_refusal_time_s = '', float('nan')
        self._noted = ''
        self._noted_time_s: float | None = None

    def change(self, text: str, noted: bool = True) -> None:
        """Record an accepted act (``text``: what, old -> new)."""
        with self._lock:
            now = self._clock()
            self.changes_total += 1
            self.last_change, self.last_change_time_s = text, now
            if noted:
                self._noted, self._noted_time_s = text, now

    def refusal(self, text: str) -> None:
        """Record a refused attempt (``text``: what and why)."""
        with self._lock:
            self.refused_total += 1
            self.last_refusal, self.last_refusal_time_s = text, self._clock()

    def recent(self) -> str:
        """Return the last noted act if younger than RECENT_CHANGE_S, else ''."""
        with self._lock:
            if self._noted_time_s is None or self._clock() - self._noted_time_s > RECENT_CHANGE_S:
                return ''
            return self._noted


class AuditTask(Task):
    """An AuditLog in the status; always OK, a recent change named in the message.

    Values: ``changes_total``, ``last_change``, ``last_change_time_s`` (wall s since 1970,
    NaN before the first), the same for refusals, and ``locked`` (a bool, or None when the
    node has no lock). An annotating task: :func:`merge_tasks` adds it to the node's message.
    """

    name = AUDIT

    def __init__(self, log: AuditLog, locked: Callable[[], bool | None] = lambda: None) -> None:
        self._log, self._locked = log, locked

    def run(self, status: Status) -> None:
        """Add the counts and the last change and refusal."""
        log = self._log
        status.add('changes_total', log.changes_total)
        status.add('last_change', log.last_change)
        status.add('last_change_time_s', float(log.last_change_time_s))
        status.add('changes_refused_total', log.refused_total)
        status.add('last_refusal', log.last_refusal)
        status.add('last_refusal_time_s', float(log.last_refusal_time_s))
        locked = self._locked()
        if locked is not None:
            status.add('detection_locked', bool(locked))
        recent = log.recent()
        if recent:
            status.summary(Level.OK, f'changed: {recent}')
