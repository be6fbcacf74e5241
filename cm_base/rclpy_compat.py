"""Every use of rclpy's internals, in one place, checked against the rclpy versions named.

rclpy's public API has no hook for what the package needs here:

* a SingleThreadedExecutor that waits a moment before each wait and drains every queued
  message of a subscription per wait (BatchingExecutor: overrides the private
  ``_wait_for_ready_callbacks`` and ``_take_subscription``, reads ``sub._callback_type``
  and takes messages through ``sub.handle.take_message``);
* a lifecycle node's ChangeState service that answers ``success = False`` to an invalid
  transition instead of raising out of the service (wraps ``_service_change_state``);
* dropping a publisher's QoS event handlers (``event_handlers``, walked by
  ``Node.destroy_publisher``);
* rclpy's RCLError (from ``rclpy.impl.implementation_singleton``).

``CHECKED_VERSIONS`` are the rclpy versions this module was read against. Importing it
on another version warns once (RclpyVersionWarning) with what ``internals_problems``
finds; a use whose internal is gone raises RclpyInternalsError naming it.
test/test_rclpy_compat.py fails when an installed rclpy lacks any of them.
"""
import importlib.metadata
import inspect
import re
import time
import warnings
from collections.abc import Callable, Coroutine, Generator
from typing import Any

from rclpy.context import Context
from rclpy.exceptions import InvalidHandle
from rclpy.executors import SingleThreadedExecutor, await_or_execute
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.lifecycle import LifecycleNode
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.subscription import Subscription

CHECKED_VERSIONS = ('7.1.6',)   # ROS 2 Jazzy's rclpy, as the PyPI wheels of requirements.lock
# the distributions that install the rclpy module: the PyPI wheels, then a ROS install's
DISTRIBUTIONS = ('ros-rclpy', 'rclpy')

RCLError: type[Exception] = rclpy_implementation.RCLError


class RclpyInternalsError(RuntimeError):
    """An rclpy internal this module relies on is missing from the installed rclpy."""


class RclpyVersionWarning(UserWarning):
    """The installed rclpy is not one of CHECKED_VERSIONS."""


def rclpy_version() -> str:
    """Return the installed rclpy's version ('unknown' when no distribution names it)."""
    for dist in DISTRIBUTIONS:
        try:
            return importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            continue
    return 'unknown'


def _params(func: Callable[..., object]) -> list[str]:
    """Return the parameter names of ``func`` after ``self``."""
    return list(inspect.signature(func).parameters)[1:]


def _sets(cls: type, attribute: str) -> bool:
    """Tell whether the source of ``cls``'s module assigns ``self.<attribute>``.

    Annotated or not; rclpy sets some in a property's setter or a mixin's __init__.
    """
    try:
        module = inspect.getmodule(cls)
        if module is None:
            return False
        source = inspect.getsource(module)
    except (OSError, TypeError):
        return False
    return re.search(rf'self\.{attribute}\s*(:[^=\n]*)?=[^=]', source) is not None


def internals_problems() -> list[str]:
    """List what the installed rclpy lacks of the internals used here, one line each.

    [] when all are there as used. Static checks on classes; test/test_rclpy_compat.py
    checks live entities too.
    """
    problems = []
    ex = SingleThreadedExecutor
    if not inspect.isgeneratorfunction(getattr(ex, '_wait_for_ready_callbacks', None)):
        problems.append('Executor._wait_for_ready_callbacks is not a generator method')
    elif 'timeout_sec' not in _params(ex._wait_for_ready_callbacks):
        problems.append('Executor._wait_for_ready_callbacks takes no timeout_sec')
    if _params(getattr(ex, '_take_subscription', lambda self: None)) != ['sub']:
        problems.append('Executor._take_subscription(sub) is gone or changed')
    if not _sets(Subscription, '_callback_type'):
        problems.append('Subscription no longer sets _callback_type')
    if not hasattr(getattr(Subscription, 'CallbackType', None), 'MessageOnly'):
        problems.append('Subscription.CallbackType.MessageOnly is gone')
    if not _sets(LifecycleNode, '_service_change_state'):
        problems.append('LifecycleNode no longer sets _service_change_state')
    if not _sets(Publisher, 'event_handlers'):
        problems.append('Publisher no longer sets event_handlers')
    if not isinstance(RCLError, type) or not issubclass(RCLError, Exception):
        problems.append('rclpy_implementation.RCLError is not an exception class')
    return problems


def _require(obj: object, attribute: str) -> Any:
    """``obj.<attribute>``, or RclpyInternalsError naming it and the versions checked."""
    try:
        return getattr(obj, attribute)
    except AttributeError:
        raise RclpyInternalsError(
            f'rclpy {rclpy_version()} has no {type(obj).__name__}.{attribute} (cm_base.'
            f'rclpy_compat was checked on rclpy {", ".join(CHECKED_VERSIONS)})') from None


class BatchingExecutor(SingleThreadedExecutor):
    """A SingleThreadedExecutor that sleeps ``batch_s`` (s) before each wait.

    It hands a subscription up to ``drain_max`` of its queued messages per wait, in order
    (the design is cm_base.executors.batching_executor's).
    """

    def __init__(self, batch_s: float, drain_max: int, context: Context | None = None) -> None:
        super().__init__(context=context)
        self.batch_s, self.drain_max = float(batch_s), int(drain_max)

    def _wait_for_ready_callbacks(self, *args: Any,
                                  **kwargs: Any) -> Generator[Any, None, None]:
        time.sleep(self.batch_s)
        yield from super()._wait_for_ready_callbacks(*args, **kwargs)

    def _take_subscription(self, sub: Subscription
                           ) -> Callable[[], Coroutine[Any, Any, None]] | None:
        # rclpy leaves this private method unannotated
        first: Callable[[], Coroutine[Any, Any, None]] | None = \
            super()._take_subscription(sub)  # type: ignore[no-untyped-call]
        if first is None:
            return None
        queued: list[tuple[Any, Any]] = []
        try:
            with sub.handle:
                while len(queued) < self.drain_max - 1:
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
                    if taken is None:
                        break
                    queued.append(taken)
        except InvalidHandle:     # destroyed meanwhile: what was taken is still handled
            pass
        if not queued:
            return first
        kind = _require(sub, '_callback_type')
        with_info = kind != Subscription.CallbackType.MessageOnly

        async def run_all() -> None:
            await first()
            for msg, info in queued:
                await await_or_execute(sub.callback, *((msg, info) if with_info else (msg,)))
        return run_all


def answer_invalid_transitions(node: LifecycleNode,
                               refused: Callable[[Exception], None]) -> None:
    """Make ``node``'s ChangeState service answer ``success = False`` on RCLError.

    rclpy raises RCLError for an invalid transition (e.g. activate while unconfigured);
    ``refused`` is called with the error first. The Jazzy wheels let it raise out of the
    service and kill the node, where rclcpp answers false.
    """
    service = _require(node, '_service_change_state')
    inner = service.callback

    def change_state(request: Any, response: Any) -> Any:
        try:
            return inner(request, response)
        except RCLError as exc:
            refused(exc)
            response.success = False
            return response
    service.callback = change_state


def drop_qos_event_handlers(node: Node, entity: Publisher | Subscription) -> None:
    """Remove the QoS event handlers rclpy gave ``entity``, a publisher or subscription.

    ``entity`` belongs to ``node``; by default it has two, which log an incompatible QoS
    or type.

    Each handler is a waitable, and rclpy's executor looks every waitable of every node up
    in a list of all of them after each wait: O(waitables²) for a host of many nodes (the
    subscriber side still warns of a mismatch).
    """
    for handler in _require(entity, 'event_handlers'):
        node.remove_waitable(handler)
        handler.destroy()
    # what destroy_publisher / destroy_subscription walk (rclpy annotates it as one handler)
    entity.event_handlers = []  # type: ignore[assignment]


def _check_on_import() -> None:
    """Warn once, at import, on an rclpy this module was not checked against."""
    version = rclpy_version()
    if version in CHECKED_VERSIONS:
        return
    problems = internals_problems()
    warnings.warn(RclpyVersionWarning(
        f'rclpy {version}: cm_base.rclpy_compat was checked on rclpy '
        f'{", ".join(CHECKED_VERSIONS)}; '
        + ('; '.join(problems) if problems else 'the internals it uses are all there')),
        stacklevel=3)


_check_on_import()
