"""Helpers every node of the package shares.

Parameters, bad-input accounting, paced simulation loop with /clock, and a main() with
clean shutdown.

Kept small and ROS-idiomatic (after ros2/examples and ros2/demos).
"""
import argparse
import heapq
import sys
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import ParameterException
from rclpy.clock import Clock as RosClock
from rclpy.clock_type import ClockType
from rclpy.duration import Duration
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.lifecycle import (LifecycleNode, LifecyclePublisher, LifecycleState,
                            TransitionCallbackReturn)
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.service import Service
from rclpy.subscription import Subscription
from rclpy.timer import Timer
from rclpy.utilities import ok as rclpy_ok, try_shutdown as rclpy_try_shutdown
from rosgraph_msgs.msg import Clock

from cm_base.messages import make_status, seconds_to_time
from cm_base.rclpy_compat import RCLError, answer_invalid_transitions, drop_qos_event_handlers
from cm_base.params import Param, ParameterError, ParameterTable, token_matches
from cm_base.status import (AuditLog, AuditTask, Level, Status, Task, merge_tasks,
                            status_name_of)
from cm_base.rosenv import prepare_ros_environment
from cm_base.workers import SharedWorker


_TYPES = {'string_array': Parameter.Type.STRING_ARRAY, 'double_array': Parameter.Type.DOUBLE_ARRAY}
REFUSAL_LOG_S = 1.0     # at most one 'refused:' log line per this many seconds
FINAL_ACK_S = 1.0       # the last status waits this long at most for its readers' acks
WHY_CONFIGURE = ('applied at configure: change it while the node is unconfigured '
                 '(deactivate, cleanup), or restart it with -p')


def descriptor(p: Param) -> ParameterDescriptor:
    """Return the ParameterDescriptor of one table entry.

    Its text with the unit, its range (which ``ros2 param describe`` shows and
    ``ros2 param set`` enforces), its choices.
    """
    text = p.description + (f' [{p.unit}]' if p.unit else '')
    d = ParameterDescriptor(description=text, read_only=p.apply == 'fixed')
    if p.choices:
        d.additional_constraints = 'one of: ' + ', '.join(p.choices)
    elif p.apply == 'configure':
        d.additional_constraints = 'applied at configure'
    if p.range is not None and p.kind == 'integer':
        d.integer_range = [IntegerRange(from_value=int(p.range[0]), to_value=int(p.range[1]),
                                        step=1)]
    elif p.range is not None and p.kind == 'double':
        d.floating_point_range = [FloatingPointRange(from_value=float(p.range[0]),
                                                     to_value=float(p.range[1]), step=0.0)]
    return d


class NodeParameters:
    """A node's ParameterTable bound to the node: declared, validated, applied, audited.

    ``values`` holds the accepted values. A change is checked first (ranges by rclpy
    from the descriptors; then choices, the table's combinations, the moment it may
    change, the lock, and ``check_change(new_values, names)`` for what only the core can
    tell), refused with the reason, and only then applied: ``apply(names, values)`` runs
    in rclpy's post-set callback, where side effects belong. ``commands`` maps each
    command parameter to the function it runs (after ``apply``).
    ``configured()`` tells whether 'configure' parameters are frozen now.

    A table with a ``config`` mapping gives the node its typed configuration
    (``config()``): a change builds it once, from the new values (its validation refuses
    the change with the reason), hands that same object to ``check_change(config,
    names)`` and, accepted, to ``apply(names, config)``; without one both get the values.

    The lock (params.LOCK_PARAMS): with ``lock_detection`` a change of a guarded value
    is refused unless ``unlock_token`` comes in the same call. rclpy's pre-set callback
    takes the token and the command requests out of the values to be stored (they read
    back '' and false, and /parameter_events never carries the secret) and remembers them
    for this one call. Every accepted guarded change and every refusal goes to the
    node's audit (ManagedNode.audit).
    """

    def __init__(self, node: 'ManagedNode', table: ParameterTable,
                 initial: Mapping[str, Any] | None = None,
                 check_change: Callable[[Any, list[str]], None] | None = None,
                 apply: Callable[[list[str], Any], None] | None = None,
                 configured: Callable[[], bool] = lambda: True,
                 commands: Mapping[str, Callable[[str], None]] | None = None) -> None:
        self.node, self.table = node, table
        self._check_change, self._apply, self._configured = check_change, apply, configured
        self._commands = dict(commands or {})
        assert set(self._commands) == {p.name for p in table if p.command}, table.node
        self.values: dict[str, Any] = {}
        self._typed: tuple[dict[str, Any], Any] | None = None   # (values, their typed config)
        for p in table:
            default = (initial or {}).get(p.name, p.default)
            if callable(default):   # computed from the values declared before it
                default = default(self.values)
            if default is None:   # an unset array: typed, so -p can give it
                default = _TYPES[p.kind]
            self.values[p.name] = node.declare_parameter(p.name, default, descriptor(p)).value
        self.table.validate(self.values)       # ParameterError: the entry point prints it
        for p in table:
            if p.command and self.values[p.name]:
                raise ParameterError(f'{p.name} is a request at run time, not a start value')
        if self.values.get('unlock_token'):
            raise ParameterError('unlock_token goes with a change at run time, never at start')
        self._call = threading.local()     # this set call's token and command requests
        node.add_pre_set_parameters_callback(self._pre_set)
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)

    def __getitem__(self, name: str) -> Any:
        """Return the accepted value of ``name``."""
        return self.values[name]

    def config(self) -> Any:
        """Return the accepted values as the table's typed configuration.

        ValueError: the core's reason, e.g. for start values only configure checks.
        """
        typed = self._typed
        if typed is None or typed[0] is not self.values:
            assert self.table.config is not None   # only tables with a config have one
            typed = self._typed = (self.values, self.table.config(self.values))
        return typed[1]

    @property
    def locked(self) -> bool | None:
        """Whether guarded changes need the token (None: the node has no lock)."""
        return bool(self.values['lock_detection']) if self.table.lockable else None

    def _pre_set(self, params: list[Parameter]) -> list[Parameter]:
        token, requested, out = '', list[str](), list[Parameter]()
        for p in params:
            entry = self.table[p.name] if p.name in self.table else None
            if entry is not None and p.name == 'unlock_token':
                token = p.value if isinstance(p.value, str) else ''
                p = Parameter(p.name, value='')
            elif entry is not None and entry.command and p.type_ == Parameter.Type.BOOL:
                if p.value:
                    requested.append(p.name)
                p = Parameter(p.name, value=False)
            out.append(p)
        self._call.token, self._call.requested = token, requested
        return out

    def _changed(self, mine: list[Parameter]) -> list[str]:
        """Return the guarded names this set changes.

        A command requested counts; a value set to what it is does not.
        """
        requested = getattr(self._call, 'requested', [])
        return [p.name for p in mine if self.table[p.name].guarded
                and (p.name in requested if self.table[p.name].command
                     else not _same(p.value, self.values[p.name]))]

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        mine = [p for p in params if p.name in self.table]
        if not mine:
            return SetParametersResult(successful=True)
        changed = self._changed(mine)
        if changed and self.locked:
            token = getattr(self._call, 'token', '')
            if not token_matches(token, self.values['lock_token_sha256']):
                why = 'wrong unlock_token' if token else \
                    'unlock_token must come in the same set_parameters_atomically call'
                return self._refused(f"{', '.join(changed)}: locked (lock_detection): {why}")
        frozen = sorted(p.name for p in mine
                        if self.table[p.name].apply == 'configure' and self._configured())
        if frozen:
            return refuse(f"{', '.join(frozen)}: {WHY_CONFIGURE}")
        new = dict(self.values)
        new.update({p.name: p.value for p in mine})
        try:
            self.table.validate(new)
            typed = self.table.config(new) if self.table.config is not None else None
            core = [p.name for p in mine if p.name != 'unlock_token']
            if self._check_change is not None and core:
                self._check_change(new if typed is None else typed, core)
        except (ValueError, TypeError) as exc:
            return self._refused(str(exc))
        self._call.config = typed       # post-set takes this one: built and checked once
        return SetParametersResult(successful=True)

    def _refused(self, reason: str) -> SetParametersResult:
        self._call.__dict__.clear()       # the call ends here (ManagedNode audits the refusal)
        return refuse(reason)

    def _post_set(self, params: list[Parameter]) -> None:
        names = [p.name for p in params if p.name in self.table and p.name != 'unlock_token']
        if not names:
            return
        mine = [p for p in params if p.name in names]
        changed = self._changed(mine)
        old = self.values
        self.values = {**self.values, **{p.name: p.value for p in mine}}
        typed = getattr(self._call, 'config', None)
        if typed is not None:
            self._typed = (self.values, typed)
        settings = [n for n in changed if not self.table[n].command]
        if settings:
            when = ('' if all(self.table[n].live for n in settings)
                    else ' (applied at configure)')
            unlocked = ' [unlocked by token]' if self.locked else ''
            self.node.audit(', '.join(f'{n} {_text(old[n])} -> {_text(self.values[n])}'
                                      for n in settings) + when + unlocked)
        if self._apply is not None:
            self._apply(names, self.values if self.table.config is None else self.config())
        self._call.__dict__.clear()
        for name in changed:
            if self.table[name].command:
                self._commands[name]('parameter' + (' [unlocked by token]' if self.locked
                                                    else ''))


def _same(a: Any, b: Any) -> bool:
    """Tell whether two parameter values are equal (arrays compared element by element)."""
    if a is None or b is None:          # an unset array
        return a is b
    if isinstance(a, (str, bool, int, float)) or isinstance(b, (str, bool, int, float)):
        return type(a) is type(b) and a == b
    return list(a) == list(b)


def _text(value: Any) -> str:
    """Return a parameter value for the audit line: short and exact."""
    if value is None:
        return 'unset'
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, (bool, int, float)):
        return str(value)
    # a string array's items quoted (f'{v:g}' refused them: the post-set callback raised)
    return '[' + ', '.join(f'{v:g}' if isinstance(v, float) else _text(v) for v in value) + ']'


def refuse(reason: str) -> SetParametersResult:
    """Return a SetParametersResult that refuses a change, with a reason shown by ``ros2 param set``."""
    return SetParametersResult(successful=False, reason=reason)


def status_name(node: Node, what: str) -> str:
    """Return a status name, diagnostic_updater style, unique per node instance.

    E.g. 'gb2/diagnostics: modal tracking'.
    """
    return status_name_of(node.get_fully_qualified_name(), what)


def default_hardware_id(node: Node) -> str:
    """Return the node's namespace (one machine per namespace), or its name without one."""
    return node.get_namespace().strip('/').replace('/', '_') or node.get_name()


class Updater:
    """diagnostic_updater's Updater for a ManagedNode.

    It owns the period, the publishing on /diagnostics (a lifecycle publisher: nothing
    while inactive) and the hardware_id; each update runs every task (status.Task, the node's audit last) into its own status,
    named '<ns>/<node>: <task>' so two nodes in namespaces never collide, all in one
    DiagnosticArray. ``name`` is the status of ``what``, the node's main task;
    ``summary()`` the node's overall status (status.merge_tasks).

    ``start(period_s)`` (at configure) publishes on a wall-clock timer; ``period_s`` None:
    the node calls ``update(stamp)`` itself (a simulator, on its sim time).
    """

    def __init__(self, node: 'ManagedNode', what: str,
                 hardware_id: Callable[[], str] | None = None) -> None:
        self.node = node
        self.name = status_name(node, what)
        self._hardware_id = hardware_id or (lambda: default_hardware_id(node))
        self.tasks: list[Task] = []
        self._pub: Any = None

    def add(self, task: Task) -> Task:
        """Add a task (run at each update, in the order added); returns it."""
        self.tasks.append(task)
        return task

    def start(self, period_s: float | None = None) -> None:
        """Create the /diagnostics publisher; publish every ``period_s`` (s) of wall time."""
        self._pub = self.node.own(self.node.create_lifecycle_publisher(
            DiagnosticArray, '/diagnostics', 10))
        self.node.updaters.append(self)      # for the last status at deactivate / shutdown
        if period_s is not None:
            # steady clock: a STALE status must go out even when /clock stops
            self.node.own(self.node.create_timer(
                period_s, self.update, clock=RosClock(clock_type=ClockType.STEADY_TIME)))

    def _run(self) -> list[tuple[str, Status]]:
        """Run every task: (task name, Status) per task, in order; the audit last (its words last)."""
        out = []
        for task in self.tasks + [self.node.audit_task]:
            st = Status()
            task.run(st)
            out.append((task.name, st))
        return out

    def statuses(self, final: str = '') -> list[Any]:
        """Return one DiagnosticStatus per task, now.

        ``final`` (e.g. 'node deactivated'): the last ones before the node stops
        publishing, each STALE with those words and the level it had.
        """
        node, hw, out = self.node.get_fully_qualified_name(), self._hardware_id(), list[Any]()
        for name, st in self._run():
            if final:
                was = f'{st.level.name}: {st.message}' if st.message else st.level.name
                st.level, st.message = Level.STALE, f'{final} (was {was})'
            out.append(make_status(status_name_of(node, name), hw, st.level, st.message,
                                   st.values))
        return out

    def summary(self) -> Any:
        """Return the node's overall status now (status.merge_tasks over its tasks).

        Named after the node; not published: an aggregator derives the same from the
        statuses.
        """
        st = merge_tasks((name, s.level, s.message, s.values) for name, s in self._run())
        return make_status(self.node.get_fully_qualified_name().strip('/'),
                           self._hardware_id(), st.level, st.message, st.values)

    def update(self, stamp: Any = None, final: str = '') -> None:
        """Publish every task's status, stamped ``stamp`` (a Time message; None: now)."""
        arr = DiagnosticArray(status=self.statuses(final))
        arr.header.stamp = stamp if stamp is not None else self.node.get_clock().now().to_msg()
        self._pub.publish(arr)
        if final:   # the publisher may be destroyed next: a sample not yet acked is lost
            self._pub.wait_for_all_acked(Duration(seconds=FINAL_ACK_S))


class NodeSetupError(ParameterError):
    """A node cannot start with its parameters or resources (a bag it cannot write, ...).

    Raised to the entry point, which prints the one line and exits with code 2.
    """


@dataclass(frozen=True)
class NodeResources:
    """What the process that holds a node lends it (node_host passes one to every member).

    ``pacer``: the SharedPacer that runs every PacedLoop of the process on one thread
    (None: a thread per loop). ``publisher_qos_events``: False drops rclpy's QoS event
    handlers from the node's publishers (drop_qos_event_handlers). ``analysis_worker``:
    the SharedWorker the node's analysis runs on (None: cm_base.workers.analysis_worker()).
    """

    pacer: 'SharedPacer | None' = None
    publisher_qos_events: bool = True
    analysis_worker: SharedWorker | None = None


class ManagedNode(LifecycleNode):
    """A lifecycle node (rclpy.lifecycle) with the package's conventions.

    Parameters are declared at construction, so ``ros2 param`` works in every state.
    ``configure`` checks and allocates (subclass ``configure_node(values)``: build the
    core, publishers, subscriptions, timers, threads, each passed through ``own()``);
    ``activate`` starts publishing / recording (``activate_node``), ``deactivate`` pauses
    (``deactivate_node``); ``cleanup`` and ``shutdown`` release everything
    (``release_node``, then every owned entity is destroyed). Outputs are lifecycle
    publishers, which drop messages while the node is inactive.
    With ``autostart`` (default) the entry point configures and activates at once, so a
    plain ``ros2 run`` streams; ``autostart:=false`` leaves the node unconfigured for a
    lifecycle manager (``ros2 lifecycle set``, the runner).
    """

    # what configure_node raises to refuse, with the reason (subclasses add their own)
    SETUP_ERRORS: tuple[type[Exception], ...] = (ValueError, OSError)
    params: NodeParameters                 # set by each subclass's constructor

    def __init__(self, name: str, resources: NodeResources | None = None, **kw: Any) -> None:
        # resources: what the holding process lends (node_host's pacer, worker, QoS choice)
        self.resources = resources or NodeResources()
        super().__init__(name, **kw)
        for pub in self.publishers:      # rclpy's own (/parameter_events)
            self._quieten(pub)
        self.active = False
        self.configured = False
        self.setup_error = ''
        self._autostarting = False
        self._owned: list[Any] = []
        self.updaters: list[Updater] = []   # Updaters started at configure (their last status)
        self.audit_log = AuditLog()
        self.audit_task = AuditTask(self.audit_log, lambda: self.params.locked)
        # rclpy (Jazzy wheels) lets an invalid transition (e.g. activate while unconfigured)
        # raise out of the ChangeState service and kill the node; rclcpp answers false
        answer_invalid_transitions(self, lambda exc: self.audit_refused(
            f'lifecycle transition: {" ".join(str(exc).split())}'))

    # -- for subclasses ----------------------------------------------------------
    def configure_node(self, values: dict[str, Any]) -> None:
        """Check and allocate; raise ValueError / OSError with the reason to refuse."""

    def activate_node(self) -> None:
        """Start publishing or recording (after the lifecycle publishers are enabled)."""

    def deactivate_node(self) -> None:
        """Pause publishing or recording."""

    def release_node(self) -> None:
        """Stop threads and close files made by configure_node (owned entities go after)."""

    def own(self, entity: Any) -> Any:
        """Keep an entity made at configure to destroy it at cleanup; returns it.

        A publisher, subscription, timer or service; None is ignored.
        """
        if entity is not None:
            self._owned.append(entity)
            self._quieten(entity)
        return entity

    def paced_loop(self, step: Callable[[], None], period_s: float, real_time_factor: float,
                   publish_clock: bool, epoch_s: float,
                   held: Callable[[], bool] | None = None) -> 'PacedLoop':
        """Return a simulator's PacedLoop on the pacer this node was lent (NodeResources).

        Its /clock publisher is owned (destroyed at cleanup); ``epoch_s`` 0 stamps from
        the wall clock's now. Started by the caller (``start()``).
        """
        loop = PacedLoop(self, step, period_s, real_time_factor=real_time_factor,
                         publish_clock=publish_clock, epoch_s=epoch_s or None, held=held,
                         pacer=self.resources.pacer)
        self.own(loop.clock_publisher)
        return loop

    def latched_publisher(self, msg_type: Any, topic: str) -> LifecyclePublisher:
        """Return an owned lifecycle publisher of ``topic`` that latches its last message.

        Reliable, transient local, depth 1: a late subscriber still gets the simulators'
        truth tables.
        """
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        pub: LifecyclePublisher = self.own(self.create_lifecycle_publisher(msg_type, topic,
                                                                           latched))
        return pub

    def _quieten(self, entity: Any) -> None:
        if not self.resources.publisher_qos_events and isinstance(entity, Publisher):
            drop_qos_event_handlers(self, entity)

    def is_configured(self) -> bool:
        """Whether configure succeeded and no cleanup came since."""
        return self.configured

    # -- audit ------------------------------------------------------------------------
    def audit(self, text: str, noted: bool = True) -> None:
        """Record an accepted state-changing act (``text``: what, old -> new).

        Logged at WARN, counted and shown in the status (status.AuditTask). The entry
        point's own start-up transitions are logged at INFO.
        """
        self.audit_log.change(text, noted)
        if self._autostarting:     # two call sites: rclpy fixes a site's severity
            self.get_logger().info(f'audit: {text}')
        else:
            self.get_logger().warning(f'audit: {text}')

    # every refused set, rclpy's own (range, type, read-only) included, is audited here:
    # the parameter services and in-process calls all come through these two
    def set_parameters_atomically(self, parameter_list: list[Parameter]) -> SetParametersResult:
        """Set the parameters all at once (rclpy's); a refusal is audited."""
        result = super().set_parameters_atomically(parameter_list)
        self._audit_results(parameter_list, [result])
        return result

    def set_parameters(self, parameter_list: list[Parameter]) -> list[SetParametersResult]:
        """Set the parameters one by one (rclpy's); each refusal is audited."""
        results = super().set_parameters(parameter_list)
        self._audit_results(parameter_list, results)
        return results

    def _audit_results(self, parameter_list: Sequence[Parameter],
                       results: Iterable[SetParametersResult]) -> None:
        names = ', '.join(p.name for p in parameter_list)
        for result in results:
            if not result.successful:
                self.audit_refused(f'parameter change ({names}): {result.reason}')

    def audit_refused(self, text: str) -> None:
        """Record a refused attempt: counted and shown in the status, logged at WARN.

        The log is throttled: a flood of bad requests must not flood the log; the count
        keeps every one.
        """
        self.audit_log.refusal(text)
        self.get_logger().warning(f'refused: {text}', throttle_duration_sec=REFUSAL_LOG_S)

    def _final_status(self, words: str) -> None:
        """Publish the last status of each updater while its publisher is still active."""
        if not self.active or not self.context.ok():
            return
        for updater in self.updaters:
            try:
                updater.update(final=words)
            except RCLError:      # the context went down under us (a signal): nothing to say
                pass

    # -- transitions --------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Validate the parameters and run configure_node; FAILURE with the reason logged."""
        try:
            # what the table refuses never reaches a core, however it was set
            self.params.table.validate(self.params.values)
            self.configure_node(self.params.values)
        except self.SETUP_ERRORS as exc:   # ParameterError, a core's check, a file
            self.setup_error = ' '.join(str(exc).split())
            if not self._autostarting:   # autostart: the entry point prints the one line
                self.get_logger().error(f'configure refused: {self.setup_error}')
            self.audit_log.refusal(f'lifecycle configure: {self.setup_error}')
            self._release()
            return TransitionCallbackReturn.FAILURE
        self.setup_error = ''
        self.configured = True
        self.audit('lifecycle configure: unconfigured -> inactive', noted=False)
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Enable the lifecycle publishers, then activate_node."""
        ret = super().on_activate(state)   # enables the lifecycle publishers
        self.active = True
        self._run_hook(self.activate_node, 'activate')
        self.audit('lifecycle activate: inactive -> active', noted=False)
        return ret

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Publish the last statuses, deactivate_node, disable the publishers."""
        self.audit('lifecycle deactivate: active -> inactive', noted=False)
        self._final_status('node deactivated')    # before the publishers go inactive
        self.active = False
        self._run_hook(self.deactivate_node, 'deactivate')
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Release everything configure made."""
        self.audit('lifecycle cleanup: inactive -> unconfigured', noted=False)
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Release everything, with a last status 'node shut down'."""
        self.audit(f'lifecycle shutdown: {state.label} -> finalized', noted=False)
        self._release('node shut down')
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Count the error and release everything, with a last status 'node failed'."""
        self.audit_log.refusal('lifecycle: error in a transition')
        self._release('node failed')
        return TransitionCallbackReturn.SUCCESS

    def _run_hook(self, hook: Callable[[], None], what: str) -> None:
        try:
            hook()
        except Exception as exc:   # rclpy would turn it into ERROR without a word
            self.get_logger().error(f'{what} failed: {exc!r}')
            raise

    def _release(self, words: str = 'node stopped') -> None:
        self._final_status(words)
        was_active, self.active = self.active, False
        if was_active:
            self._run_hook(self.deactivate_node, 'deactivate')
        self.release_node()
        for entity in reversed(self._owned):
            destroy = (self.destroy_lifecycle_publisher if isinstance(entity, LifecyclePublisher)
                       else self.destroy_publisher if isinstance(entity, Publisher)
                       else self.destroy_subscription if isinstance(entity, Subscription)
                       else self.destroy_timer if isinstance(entity, Timer)
                       else self.destroy_service if isinstance(entity, Service)
                       else None)
            if destroy is not None:
                destroy(entity)
        self._owned.clear()
        self.updaters.clear()
        self.configured = False

    def autostart(self) -> None:
        """Configure and activate now (NodeSetupError with the reason if refused)."""
        self._autostarting = True
        try:
            configured = self.trigger_configure()
            if configured != TransitionCallbackReturn.SUCCESS:
                raise NodeSetupError(self.setup_error or 'configure failed (see the log)')
            if self.trigger_activate() != TransitionCallbackReturn.SUCCESS:
                raise NodeSetupError('activate failed (see the log)')
        finally:
            self._autostarting = False

    def close(self) -> None:
        """Release what configure made, at process exit (a recorder finishes its bag).

        With a last status 'node stopped' while still active.
        """
        if self.configured:
            self._release()


class BadInputCounter:
    """Counts malformed input by reason and logs it throttled, never raising.

    ``counts`` feeds the node's diagnostics status.
    """

    def __init__(self, logger: Any, throttle_s: float = 5.0) -> None:
        self._logger = logger
        self._throttle_s = throttle_s
        self._last_log: dict[str, float] = {}
        self.counts: dict[str, int] = {}
        self.lock = threading.Lock()

    def report(self, reason: str, detail: str = '') -> None:
        """Count one bad input of ``reason``; log it unless one was logged within throttle_s."""
        now = time.monotonic()
        with self.lock:
            self.counts[reason] = self.counts.get(reason, 0) + 1
            n = self.counts[reason]
            last = self._last_log.get(reason)
            if last is None or now - last >= self._throttle_s:
                self._last_log[reason] = now
                self._logger.warning(f'bad input skipped ({reason}, {n} so far): {detail}')

    @property
    def total(self) -> int:
        """Bad inputs counted, every reason."""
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

    A loop has a thread of its own unless ``pacer`` is a SharedPacer (node_host lends its
    nodes one, NodeResources.pacer): then one thread runs every loop of the process in the
    order they are due.
    """

    def __init__(self, node: Any, step: Callable[[], None], period_s: float,
                 real_time_factor: float = 1.0, publish_clock: bool = False,
                 epoch_s: float | None = None, held: Callable[[], bool] | None = None,
                 pacer: 'SharedPacer | None' = None) -> None:
        self._node = node
        self._step = step
        self._held = held
        self._hold = threading.Condition()
        self.period_s = float(period_s)
        self.real_time_factor = float(real_time_factor)
        self.epoch_s = time.time() if epoch_s is None else float(epoch_s)
        self.sim_time_s = 0.0
        self._clock_pub = node.create_publisher(Clock, '/clock', 10) if publish_clock else None
        self.clock_publisher = self._clock_pub
        self._stop = threading.Event()
        self._pacer = pacer
        self._thread: threading.Thread | None = None if self._pacer is not None else \
            threading.Thread(target=self._run, name='paced_loop', daemon=True)
        self._pace_gen = 0   # SharedPacer's: which heap entry of this loop counts
        self._stepping = threading.Lock()   # held while a step runs (stop() waits for it)
        self.overruns = 0
        self._anchor()

    def now_s(self) -> float:
        """Return the current simulated ROS time in seconds since the epoch."""
        return self.epoch_s + self.sim_time_s

    def start(self) -> None:
        """Start stepping (on the pacer's thread, or on a thread of its own)."""
        if self._pacer is not None:
            self._pacer.add(self)
        else:
            assert self._thread is not None   # made in __init__ when there is no pacer
            self._thread.start()

    def wake(self) -> None:
        """Re-check ``held()`` now (after a change of what it reads)."""
        if self._pacer is not None:
            self._pacer.wake(self)
            return
        with self._hold:
            self._hold.notify_all()

    def stop(self, timeout: float = 2.0) -> None:
        """Stop stepping; wait up to ``timeout`` (s) for a step in progress."""
        self._stop.set()
        self.wake()
        if self._pacer is not None:
            if not self._pacer.is_current():    # a step in progress ends first
                if self._stepping.acquire(timeout=timeout):
                    self._stepping.release()
        elif self._thread is not None and self._thread.is_alive() \
                and threading.current_thread() is not self._thread:
            self._thread.join(timeout)

    def held(self) -> bool:
        """Whether the loop waits before its next step."""
        return self._held is not None and self._held()

    def _anchor(self) -> None:      # pace from here: now is sim_time_s
        self._wall0, self._sim0 = time.monotonic(), self.sim_time_s
        self._rtf_seen = self.real_time_factor

    def _advance(self) -> float | None:
        """Run one step; return the monotonic time the next one is due (now when unpaced)."""
        if self.real_time_factor != self._rtf_seen:   # re-anchor when the factor changes
            self._anchor()
        with self._stepping:
            try:
                self._step()
                self.sim_time_s += self.period_s
                if self._clock_pub is not None:
                    self._clock_pub.publish(Clock(clock=seconds_to_time(self.now_s())))
            except Exception as exc:  # a step must never kill the node silently
                if self._stop.is_set() or not self._node.context.ok():
                    return None  # Ctrl-C / SIGTERM invalidated the context mid-step: a clean stop
                self._node.get_logger().error(f'simulation step failed: {exc!r}')
                raise
        now = time.monotonic()
        if self._rtf_seen <= 0:
            return now
        due = self._wall0 + (self.sim_time_s - self._sim0) / self._rtf_seen
        if due - now < -1.0:  # more than 1 s behind: count it, catch up from here
            self.overruns += 1
            self._anchor()
            return now
        return due

    def _run(self) -> None:
        self._anchor()
        while not self._stop.is_set() and rclpy_ok():
            if self.held():
                with self._hold:
                    while self.held() and not self._stop.is_set():
                        self._hold.wait(0.1)
                if self._stop.is_set():
                    break
                self._anchor()   # pace from the release
            due = self._advance()
            if due is None:
                break
            delay = due - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)


class SharedPacer:
    """One thread that runs the steps of many PacedLoops, each when it is due.

    A host of many gearboxes had a pacing thread each, each waking for a short step and
    each wake contending for the interpreter lock with the executor and the analysis;
    one thread, woken only when the earliest loop is due, does the same steps without
    the hand-overs. A loop held by ``held()`` is looked at again every
    0.1 s or at its ``wake()``; a loop whose step raises is logged and dropped, the
    others go on.
    """

    HELD_RECHECK_S = 0.1

    def __init__(self, name: str = 'paced_loops') -> None:
        self.name = name
        self._cv = threading.Condition()
        # (due monotonic s, sequence, generation, loop)
        self._heap: list[tuple[float, int, int, PacedLoop]] = []
        self._seq = 0
        self._parked: set[PacedLoop] = set()   # loops found held, waiting for a wake or a re-check
        self._thread: threading.Thread | None = None

    def is_current(self) -> bool:
        """Whether the caller runs on this pacer's thread (inside a step)."""
        return threading.current_thread() is self._thread

    def _push(self, due: float, loop: PacedLoop) -> None:   # under _cv; an earlier entry no longer counts
        self._seq += 1
        loop._pace_gen = loop._pace_gen + 1
        heapq.heappush(self._heap, (due, self._seq, loop._pace_gen, loop))
        self._cv.notify()

    def add(self, loop: PacedLoop) -> None:
        """Step ``loop`` from now on, starting the thread with the first loop."""
        with self._cv:
            loop._anchor()
            self._push(time.monotonic(), loop)
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
                self._thread.start()

    def wake(self, loop: PacedLoop) -> None:
        """Look at a held ``loop`` again now, not at its re-check."""
        with self._cv:
            if loop in self._parked:    # a held loop looks again now, not at its re-check
                self._push(time.monotonic(), loop)

    def _next(self) -> PacedLoop | None:
        """Wait for the next loop due and return it; None when the context is shut down."""
        with self._cv:
            while rclpy_ok():
                if not self._heap:
                    self._cv.wait(0.5)
                    continue
                due, _, gen, loop = self._heap[0]
                delay = due - time.monotonic()
                if delay > 0:
                    self._cv.wait(delay)
                    continue
                heapq.heappop(self._heap)
                if gen != loop._pace_gen or loop._stop.is_set():
                    if loop._stop.is_set():
                        self._parked.discard(loop)
                    continue
                if loop.held():
                    self._parked.add(loop)
                    self._push(time.monotonic() + self.HELD_RECHECK_S, loop)
                    continue
                if loop in self._parked:          # released: pace from the release
                    self._parked.discard(loop)
                    loop._anchor()
                return loop
        return None

    def _run(self) -> None:
        while True:
            loop = self._next()
            if loop is None:
                return
            try:
                due = loop._advance()
            except Exception:   # logged by the loop; the other loops go on
                continue
            if due is not None:
                with self._cv:
                    self._push(due, loop)


def spin_in_thread(executor: Executor, name: str = 'spin') -> threading.Thread:
    """Spin ``executor`` on a daemon thread (started, returned) until its context shuts down.

    A shutdown while spinning is the normal end of a background spinner, so the
    ExternalShutdownException that rclpy raises then is not a failure.
    """
    def spin() -> None:
        try:
            executor.spin()
        except ExternalShutdownException:
            pass
    thread = threading.Thread(target=spin, name=name, daemon=True)
    thread.start()
    return thread


# glibc's allocator, as it is left, returns large freed blocks to the kernel from every
# thread but the main one: the analysis thread of a 25-pair node_host took 18 000 page
# faults a second (0.03 core of kernel time) re-zeroing the pages of its temporary
# arrays. Freed blocks up to these sizes stay in the process for reuse (the resident
# size was the same, 22 MB per pair).
MALLOC_MMAP_THRESHOLD_BYTES = 32 << 20
MALLOC_TRIM_THRESHOLD_BYTES = 128 << 20


def tune_allocator() -> bool:
    """Keep freed heap memory in the process (glibc mallopt; a no-op elsewhere); True if set."""
    import ctypes
    import ctypes.util
    try:
        libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6')
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3      # <malloc.h>
    return bool(mallopt(M_MMAP_THRESHOLD, MALLOC_MMAP_THRESHOLD_BYTES)
                and mallopt(M_TRIM_THRESHOLD, MALLOC_TRIM_THRESHOLD_BYTES))


def node_argparser(prog: str, doc: str | None) -> argparse.ArgumentParser:
    """Return the argparse parser of a node executable.

    --help prints the node's docstring (its parameters and topics); ROS arguments
    (--ros-args ...) pass through.
    """
    return argparse.ArgumentParser(prog=prog, description=doc,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)


def run_node(node_class: Callable[..., Any], prog: str, doc: str | None,
             argv: list[str] | None = None,
             parser: argparse.ArgumentParser | None = None) -> int:
    """Run the main() body of every node: --help, rclpy init, spin until Ctrl-C or SIGTERM, clean exit.

    The node spins on a SingleThreadedExecutor, not rclpy's MultiThreadedExecutor:
    that one rescans every pending future each spin, and under a steady stream of
    messages it fell behind for good, burning a core while the reader queue
    overflowed. Slow work belongs on a thread of the node's own (as diagnostics does).
    """
    argv = sys.argv if argv is None else argv
    prepare_ros_environment()
    tune_allocator()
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
            if isinstance(node, ManagedNode) and node.params['autostart']:
                node.autostart()
        except (ParameterException, ParameterError) as exc:  # a bad value: one line
            print(f'{prog}: error: ' + ' '.join(str(exc).split()), file=sys.stderr, flush=True)
            return 2
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if rclpy_ok():
            raise
        # Ctrl-C / SIGTERM during start-up shut the context down under us
        # (e.g. while the executor was being created): that is a clean stop too
    finally:
        release_nodes([node] if node is not None else [])
    return 0


def release_nodes(nodes: Iterable[Any]) -> None:
    """End a node process: each node's close() (threads, files), its destruction, then the context."""
    for node in nodes:
        node.close()
        node.destroy_node()
    if rclpy_ok():
        rclpy_try_shutdown()


def _takes_args(cls: Callable[..., Any]) -> bool:
    """Whether the node class takes the parsed arguments (a positional parameter)."""
    import inspect
    try:
        params = inspect.signature(cls).parameters.values()
    except (TypeError, ValueError):
        return False
    return any(p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD) for p in params)
