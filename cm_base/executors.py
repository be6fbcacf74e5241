"""Executors for processes that hold many entities (node_host, the runner's watcher)."""
from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rclpy.context import Context
    from rclpy.executors import Executor


DRAIN_MAX = 100   # messages one subscription may hand over in one executor wait
SPIN_ONCE_S = 0.5   # events_spin: longest wait before the context is looked at again


def events_executor(context: Context | None = None) -> Executor:
    """Return rclpy's EventsExecutor (rclpy.experimental, in C++).

    The middleware calls it back per arrival, and timers run from a heap, so nothing is
    rebuilt from every entity per wait as in the Python executors (fewer hand-overs of
    the interpreter lock than batching_executor). Spin it with ``events_spin``.
    """
    from rclpy.experimental.events_executor import EventsExecutor
    return EventsExecutor(context=context)


def events_spin(executor: Executor, context: Context | None = None) -> None:
    """Spin an events_executor until its context shuts down.

    spin_once in a loop: the Jazzy wheels' EventsExecutor.spin() ran a core flat out here
    and never fired a timer (rclpy 7.1.6), while spin_once serves each event and times
    out when idle.
    """
    from rclpy.executors import ExternalShutdownException
    from rclpy.utilities import ok
    try:
        while ok(context=context):
            executor.spin_once(timeout_sec=SPIN_ONCE_S)
    except ExternalShutdownException:    # the context shut down while it waited: the end
        pass


def batching_executor(batch_s: float, context: Context | None = None) -> Executor:
    """Return a SingleThreadedExecutor that waits ``batch_s`` (s) for arrivals to gather.

    Each wait then hands a subscription every message it holds.

    rclpy's executor rebuilds its wait set from every entity of every node (services,
    timers, subscriptions: ~20 per node) before each wait, in Python. A host of 100
    nodes, woken by each of ~1000 messages/s one at a time, spent most of its executor
    time rebuilding that set. Pausing ``batch_s`` first, one wait returns what arrived
    meanwhile and the rebuild is paid once per batch. rclpy takes one message per
    subscription per wait, which would cap each stream at 1/``batch_s`` messages/s (and
    far less once the waits slow under load: the fleet's diagnostics then read 5 of their
    10 blocks/s), so each wait here takes up to DRAIN_MAX queued messages of a
    subscription and runs the callback for each, in order (rclpy_compat.BatchingExecutor,
    on rclpy's private executor methods). Callbacks run up to ``batch_s`` later, which
    0.1 s blocks, 1 Hz statuses and service calls do not feel. node_host spins its members
    with it, and the runner's watcher (hundreds of kept clients and subscriptions) too.
    """
    from cm_base.rclpy_compat import BatchingExecutor
    return BatchingExecutor(batch_s, DRAIN_MAX, context=context)
