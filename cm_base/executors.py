"""Executors for processes that hold many entities (node_host, the runner's watcher)."""


DRAIN_MAX = 100   # messages one subscription may hand over in one executor wait
SPIN_ONCE_S = 0.5   # events_spin: longest wait before the context is looked at again


def events_executor(context=None):
    """rclpy's EventsExecutor (rclpy.experimental, in C++): the middleware calls it back
    per arrival, and timers run from a heap, so nothing is rebuilt from every entity per
    wait as in the Python executors. Spin it with ``events_spin``.

    A host of 25 pairs streaming at 5 kHz: 16.1 against 20.4 ms/s per pair with
    batching_executor(0.25), in alternating runs (its executor thread 2.5 against 3.4 ms/s,
    the rest from fewer hand-overs of the interpreter lock)."""
    from rclpy.experimental import EventsExecutor
    return EventsExecutor(context=context)


def events_spin(executor, context=None):
    """Spin an events_executor until its context shuts down. spin_once in a loop: the
    Jazzy wheels' EventsExecutor.spin() ran a core flat out here and never fired a timer
    (rclpy 7.1.6), while spin_once serves each event and times out when idle."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    try:
        while rclpy.ok(context=context):
            executor.spin_once(timeout_sec=SPIN_ONCE_S)
    except ExternalShutdownException:    # the context shut down while it waited: the end
        pass


def batching_executor(batch_s, context=None):
    """A SingleThreadedExecutor that lets ``batch_s`` of arrivals gather before each wait,
    and hands a subscription every message it holds in that wait.

    rclpy's executor rebuilds its wait set from every entity of every node (services,
    timers, subscriptions: ~20 per node) before each wait, in Python. A host of 100
    nodes, woken by each of ~1000 messages/s one at a time, spent most of its executor
    time rebuilding that set. Pausing ``batch_s`` first, one wait returns what arrived
    meanwhile and the rebuild is paid once per batch. rclpy takes one message per
    subscription per wait, which would cap each stream at 1/``batch_s`` messages/s (and
    far less once the waits slow under load: the fleet's diagnostics then read 5 of their
    10 blocks/s), so ``_take_subscription`` here takes up to DRAIN_MAX queued messages and
    runs the callback for each, in order. Callbacks run up to ``batch_s`` later, which
    0.1 s blocks, 1 Hz statuses and service calls do not feel. node_host spins its members
    with it, and the runner's watcher (hundreds of kept clients and subscriptions) too.
    """
    import time
    from rclpy.exceptions import InvalidHandle
    from rclpy.executors import SingleThreadedExecutor, await_or_execute
    from rclpy.subscription import Subscription

    class BatchingExecutor(SingleThreadedExecutor):
        def _wait_for_ready_callbacks(self, *args, **kwargs):
            time.sleep(batch_s)
            yield from super()._wait_for_ready_callbacks(*args, **kwargs)

        def _take_subscription(self, sub):
            first = super()._take_subscription(sub)
            if first is None:
                return None
            queued = []
            try:
                with sub.handle:
                    while len(queued) < DRAIN_MAX - 1:
                        taken = sub.handle.take_message(sub.msg_type, sub.raw)
                        if taken is None:
                            break
                        queued.append(taken)
            except InvalidHandle:     # destroyed meanwhile: what was taken is still handled
                pass
            if not queued:
                return first
            with_info = sub._callback_type != Subscription.CallbackType.MessageOnly

            async def run_all():
                await first()
                for msg, info in queued:
                    await await_or_execute(sub.callback, *((msg, info) if with_info else (msg,)))
            return run_all
    return BatchingExecutor(context=context)
