"""Run a scenario's nodes as real processes and watch them over DDS.

``run_scenario`` starts every node of a Scenario (condition_monitoring_sim.scenario)
as its own process, follows the time source's ``/clock``, applies the
scenario's parameter events through each node's SetParameters service (as
``ros2 param set`` does), collects ground truth, diagnostics and compactor
state for the summary, shows progress and stops everything cleanly (SIGINT,
recorder last so it writes the tail and its summary).
"""
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field

from cm_base.executors import batching_executor
from cm_base.messages import LayoutError, level_name, msg_to_scalars
from cm_base.remote import local_dds_env, try_set_parameters, try_set_parameters_of_many
from cm_base.rosenv import prepare_ros_environment
from cm_base.plugins import RECORDER, SIMULATOR
from condition_monitoring_sim.scenario import ScenarioError, node_parameters



def _natural_key(text):
    """'gb2' before 'gb10'."""
    return [int(t) if t.isdigit() else t for t in re.split(r'(\d+)', text)]


def find_executable(name):
    """An executable of this package: beside this interpreter (venv), in a colcon
    install's lib/condition_monitoring_sim, or on PATH."""
    here = os.path.dirname(sys.executable)
    candidates = [os.path.join(here, name)]
    parts = os.path.abspath(__file__).split(os.sep)
    if 'lib' in parts:
        prefix = os.sep.join(parts[:len(parts) - 1 - parts[::-1].index('lib')])
        candidates.append(os.path.join(prefix, 'lib', 'condition_monitoring_sim', name))
    for c in candidates:
        if os.path.exists(c):
            return c
    found = shutil.which(name)
    if not found:
        raise ScenarioError(f'executable {name} not found (is the package installed?)')
    return found


def param_text(v):
    """A value as ``-p name:=value`` wants it (YAML flow syntax)."""
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, (list, tuple)):
        return '[' + ','.join(param_text(x) for x in v) + ']'
    if isinstance(v, str):
        return v if v else "''"
    return repr(v)


def node_command(spec, params):
    """Command line of one node: executable, remaps, name, namespace, parameters."""
    cmd = [find_executable(spec.executable), '--ros-args', '-r', f'__node:={spec.name}']
    if spec.namespace:
        cmd += ['-r', f'__ns:=/{spec.namespace.strip("/")}']
    for a, b in spec.remap.items():
        cmd += ['-r', f'{a}:={b}']
    for k, v in params.items():
        cmd += ['-p', f'{k}:={param_text(v)}']
    return cmd


@dataclass
class RunLog:
    """What the watcher saw, in sim seconds since the run's first /clock."""
    # the plugins' table topics (Topic.table): topic -> ns -> [(t, {label: value})]
    tables: dict = field(default_factory=dict)
    estimates: dict = field(default_factory=dict)      # status name -> [(t, level, {key: value})]
    events: list = field(default_factory=list)         # (t, Event, ok, reason)
    sim_time_s: float = 0.0
    wall_s: float = 0.0
    epoch_s: float = 0.0      # ROS time of sim time 0 (stream times in statuses count from it)
    bag: str = ''
    exit_codes: dict = field(default_factory=dict)


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def _die_with_parent():
    """In the child before exec: SIGTERM it when the runner dies (Linux prctl)."""
    import ctypes
    try:
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


class Graph:
    """The scenario's node processes; logs under ``log_dir``."""

    def __init__(self, scenario, log_dir, env=None, record_path=None, epoch_s=0.0, hosts=0):
        self.scenario = scenario
        self.epoch_s = epoch_s
        self.log_dir = log_dir
        self.env = local_dds_env(env)
        self.record_path = record_path
        self.hosts = int(hosts)    # > 0: hostable nodes share this many node_host processes
        self.procs = {}
        self.members = {}          # node path -> key of the node_host process holding it
        os.makedirs(log_dir, exist_ok=True)

    def start(self):
        """Start every node, unconfigured (autostart false): ``bring_up`` then configures
        and activates them in order. With ``hosts``, the hostable nodes (not the time
        source) go to node_host processes instead of a process each."""
        hosted = {}   # namespace -> [(spec, command)]
        for spec in self.scenario.nodes:
            params = node_parameters(self.scenario, spec, self.epoch_s, self.record_path,
                                     managed=True)
            cmd = node_command(spec, params)
            if self.hosts > 0 and spec.plugin.hostable \
                    and spec.path != self.scenario.time_source:
                hosted.setdefault(spec.namespace.strip('/'), []).append((spec, cmd))
            else:
                self._spawn(spec.path, cmd)
        self._spawn_hosts(hosted)

    def _spawn_hosts(self, hosted):
        """Spread the hostable nodes over ``self.hosts`` node_host processes, a namespace's
        nodes together (a gearbox and its diagnostics then talk within one process)."""
        groups = [[] for _ in range(min(self.hosts, len(hosted)))]
        for i, ns in enumerate(sorted(hosted, key=_natural_key)):
            groups[i % len(groups)].extend(hosted[ns])
        for k, group in enumerate(groups, 1):
            key = f'node_host_{k}'
            path = os.path.join(self.log_dir, key + '.json')
            with open(path, 'w') as f:   # the arguments each node's own command would have
                json.dump([{'executable': spec.executable,
                            'ros_args': cmd[cmd.index('--ros-args') + 1:]}
                           for spec, cmd in group], f, indent=1)
            for spec, _ in group:
                self.members[spec.path] = key
            self._spawn(key, [find_executable('node_host'), '--nodes', path])

    def member_failure(self, path):
        """The host's line for a hosted node that failed to start ('' if none)."""
        key = self.members.get(path)
        if key is None:
            return ''
        try:
            with open(os.path.join(self.log_dir, key + '.log')) as f:
                for line in f:
                    if line.startswith(f'member /{path.strip("/")}: FAILED'):
                        return line.strip()
        except OSError:
            pass
        return ''

    def wait_until_up(self, watcher, timeout_s=120.0):
        """Wait until every node's services answer (discovery done); a hosted member that
        failed or a process that exited ends the wait at once, by name, with the reason."""
        end = time.monotonic() + timeout_s
        for spec in self.scenario.nodes:
            while not watcher.wait_for_service(spec.path, 0.5):
                failed, dead = self.member_failure(spec.path), self.dead()
                if failed or dead or time.monotonic() > end:
                    why = failed or (f'exited {dead}' if dead else f'not up in {timeout_s:g} s')
                    raise ScenarioError(f'{spec.path} did not come up: {why} '
                                        f'(logs in {self.log_dir})')

    def _spawn(self, key, cmd):
        log = open(os.path.join(self.log_dir, key.replace('/', '_') + '.log'), 'w')
        # own session: a Ctrl-C in the terminal reaches only the runner, which stops the
        # nodes in order; PDEATHSIG: a runner killed outright takes its nodes with it
        self.procs[key] = (subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                                            env=self.env, start_new_session=True,
                                            preexec_fn=_die_with_parent), log)

    def dead(self):
        return {k: p.returncode for k, (p, _) in self.procs.items() if p.poll() is not None}

    def stop(self, timeout_s=15.0):
        """SIGINT to everything, the recorder last; SIGKILL what does not exit."""
        order = sorted(self.procs, key=lambda k: k not in self.members.values() and
                       self.scenario.node(k).has_role(RECORDER))
        codes = {}
        for group in (order[:-1], order[-1:]) if order else ():
            for k in group:
                p, _ = self.procs[k]
                if p.poll() is None:
                    p.send_signal(signal.SIGINT)
            for k in group:
                p, log = self.procs[k]
                try:
                    p.wait(timeout_s)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(5)
                log.close()
                codes[k] = p.returncode
        return codes


# Arrivals gather this long before each of the watcher's waits. Each wait rebuilds a set
# of every kept client and subscription (hundreds with a fleet) in Python: at 0.02 s the
# benchmark's own process took 0.32 core of two beside a fleet of 100 pairs.
WATCHER_BATCH_S = 0.1


class Watcher:
    """An rclpy node in this process following /clock and the graph's outputs."""

    def __init__(self, scenario, log, epoch_s):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.event_handler import SubscriptionEventCallbacks
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import Float64MultiArray

        self.scenario = scenario
        self.log = log
        self.lock = threading.Lock()
        self.clock0 = epoch_s     # ROS time of sim time 0, given to every simulator
        self.clock_s = None
        prepare_ros_environment()
        self._ctx = rclpy.Context()
        rclpy.init(context=self._ctx)
        self.node = rclpy.create_node('cm_sim_runner', context=self._ctx)
        self._clients = {}        # (service type, name) -> client, kept (see _client)
        qos = QoSProfile(depth=50)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             reliability=ReliabilityPolicy.RELIABLE)
        n = self.node
        # no QoS event handlers (node_utils.drop_qos_event_handlers): a fleet's watcher
        # holds a subscription per simulator, and the handlers' waitables cost it O(n²)
        # per wait; these topics are the package's own, their QoS set to match
        quiet = SubscriptionEventCallbacks(use_default_callbacks=False)
        n.create_subscription(Clock, '/clock', self._on_clock, QoSProfile(depth=10),
                              event_callbacks=quiet)
        n.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, qos,
                              event_callbacks=quiet)
        # each plugin's tables (Topic.table) in the namespaces of the nodes that offer them
        # (a player may replay them): not every table in every namespace
        for topic, ns, latched_topic in sorted({
                (t.name, s.namespace.strip('/'), t.latched)
                for s in scenario.nodes for t in s.plugin.offers if t.table}):
            store = self.log.tables.setdefault(topic, {})
            n.create_subscription(Float64MultiArray, (f'/{ns}/' if ns else '/') + topic,
                                  lambda m, ns=ns, store=store: self._on_table(store, ns, m),
                                  latched if latched_topic else qos, event_callbacks=quiet)
        self._spun = []           # (executor, thread, node), the watcher's node first
        self._spin(n, 'cm_sim_runner')

    def _spin(self, node, name):
        """Spin ``node`` on an executor of its own, single-threaded (see
        node_utils.run_node) and batched: with a fleet the watcher's node holds hundreds of
        subscriptions and kept clients, and 100 statuses/s arrive."""
        from cm_base.node_utils import spin_in_thread
        executor = batching_executor(WATCHER_BATCH_S, context=self._ctx)
        executor.add_node(node)
        self._spun.append((executor, spin_in_thread(executor, name), node))

    def side_node(self, name):
        """A node of the watcher's context spun by an executor of its own (a probe with
        many subscriptions, e.g. a benchmark's, then leaves the watcher's waits alone);
        closed with the watcher."""
        import rclpy
        node = rclpy.create_node(name, context=self._ctx)
        self._spin(node, name)
        return node

    # -- time ---------------------------------------------------------------
    def _on_clock(self, msg):
        t = msg.clock.sec + msg.clock.nanosec * 1e-9
        with self.lock:
            self.clock_s = t

    def sim_time(self):
        """Sim seconds of the time source (None before its first two /clock messages)."""
        with self.lock:
            if self.clock_s is None:
                return None
            return self.clock_s - self.clock0

    # -- data ---------------------------------------------------------------
    def _on_table(self, store, ns, msg):
        try:
            values = msg_to_scalars(msg)
        except LayoutError:
            return
        t = self.sim_time()
        with self.lock:
            store.setdefault(ns, []).append((t, values))

    def _on_diag(self, msg):
        t = self.sim_time()
        for st in msg.status:
            values = {}
            for kv in st.values:
                try:
                    values[kv.key] = float(kv.value)
                except ValueError:
                    values[kv.key] = kv.value
            with self.lock:
                self.log.estimates.setdefault(st.name, []).append(
                    (t, level_name(st.level), values, st.message, st.hardware_id))

    # -- parameters ---------------------------------------------------------
    def set_parameters(self, node_path, values, timeout_s=10.0):
        """SetParameters on ``/node_path``; returns (ok, reason)."""
        return try_set_parameters(self.node, node_path, values, timeout_s)

    def set_parameters_all(self, node_paths, values, timeout_s=30.0):
        """The same SetParameters on several nodes at once; {path: (ok, reason)}."""
        return try_set_parameters_of_many(self.node, node_paths, values, timeout_s)

    def _client(self, srv_type, service):
        """A client kept for the watcher's life: each service is discovered once, and a
        second call does not wait for a new client's reply path to be matched again."""
        key = (srv_type, service)
        if key not in self._clients:
            self._clients[key] = self.node.create_client(srv_type, service)
        return self._clients[key]

    def change_states(self, node_paths, transition_id, timeout_s=60.0, attempt_s=15.0):
        """One lifecycle transition (lifecycle_msgs ChangeState) on several nodes at once;
        returns {path: 'ok' or the reason it failed}.

        A request unanswered after ``attempt_s`` is checked with GetState: on a loaded
        machine a node may answer before its reply path to this watcher is matched
        ("failed to send response" in its log), and then it has moved although no
        answer came. A node found in the target state is ok; one still in its start
        state gets the request again; one that does not answer is waited for.
        """
        from lifecycle_msgs.msg import State, Transition
        from lifecycle_msgs.srv import ChangeState, GetState
        goal = {Transition.TRANSITION_CONFIGURE: State.PRIMARY_STATE_INACTIVE,
                Transition.TRANSITION_ACTIVATE: State.PRIMARY_STATE_ACTIVE,
                Transition.TRANSITION_DEACTIVATE: State.PRIMARY_STATE_INACTIVE,
                Transition.TRANSITION_CLEANUP: State.PRIMARY_STATE_UNCONFIGURED}.get(transition_id)
        end = time.monotonic() + timeout_s
        out, sent, checks = {}, {}, {}

        def send(path):
            req = ChangeState.Request()
            req.transition.id = transition_id
            client = self._client(ChangeState, f'/{path}/change_state')
            sent.setdefault(path, []).append((time.monotonic(), client.call_async(req)))
        for path in node_paths:
            c = self._client(ChangeState, f'/{path}/change_state')
            if not c.wait_for_service(timeout_sec=max(0.1, end - time.monotonic())):
                out[path] = 'no change_state service'
            else:
                send(path)
        while time.monotonic() < end and len(out) < len(node_paths):
            time.sleep(0.02)
            for path, tries in sent.items():
                if path in out:
                    continue
                answers = [f.result().success for _, f in tries if f.done()]
                if any(answers):
                    out[path] = 'ok'
                    continue
                asked, check = checks.get(path, (None, None))
                if check is not None and not check.done() \
                        and time.monotonic() - asked > attempt_s:
                    del checks[path]               # that question was lost too: ask again
                elif check is not None and check.done():
                    state = check.result().current_state.id
                    del checks[path]
                    if state == goal:
                        out[path] = 'ok'           # moved; only its answer was lost
                    elif answers and len(answers) == len(tries):
                        out[path] = 'refused (see its log)'
                    elif time.monotonic() - tries[-1][0] > attempt_s:
                        send(path)                 # the request itself was lost: again
                elif check is None and goal is not None and (
                        (answers and len(answers) == len(tries))
                        or time.monotonic() - tries[-1][0] > attempt_s):
                    checks[path] = (time.monotonic(), self._client(
                        GetState, f'/{path}/get_state').call_async(GetState.Request()))
                elif goal is None and answers and len(answers) == len(tries):
                    out[path] = 'refused (see its log)'
        for path in node_paths:
            out.setdefault(path, f'no answer in {timeout_s:g} s')
        return out

    def wait_for_service(self, node_path, timeout_s):
        from rcl_interfaces.srv import SetParameters
        client = self.node.create_client(SetParameters, f'/{node_path}/set_parameters')
        try:
            return client.wait_for_service(timeout_sec=timeout_s)
        finally:
            self.node.destroy_client(client)

    def wait_for_subscribers(self, graph, timeout_s):
        """Wait until every node's awaited topics (plugins' Topic.awaited) have their
        subscribers: the recorders (which pick up new topics by polling the graph), the
        nodes of its namespace that watch it and, for a table, this watcher. Gives up
        quietly after ``timeout_s``."""
        sc = self.scenario
        recorders = sum(1 for n in sc.nodes if n.has_role(RECORDER))
        wanted = {}
        for spec in sc.nodes:
            ns = spec.namespace.strip('/')
            for topic in (t for t in spec.plugin.offers if t.awaited):
                readers = sum(1 for n in sc.nodes if topic.name in n.plugin.watches
                              and n.namespace.strip('/') == ns)
                wanted[(f'/{ns}/' if ns else '/') + topic.name] = \
                    recorders + readers + int(topic.table)
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and not graph.dead():
            if all(self.node.count_subscribers(t) >= n for t, n in wanted.items()):
                # the recorder subscribes to a simulator's topics in one poll: give it
                # that poll to finish the rest (/clock, joint_states, ...)
                time.sleep(0.5)
                return True
            time.sleep(0.1)
        return False

    def close(self):
        import rclpy
        # context first: the spinning thread then leaves spin() before anything is destroyed
        rclpy.try_shutdown(context=self._ctx)
        for executor, thread, node in self._spun:
            thread.join(5)
            executor.shutdown(timeout_sec=2)
            node.destroy_node()


def bring_up(scenario, graph, watcher, configure_timeout_s=180.0):
    """Start the graph's processes and bring them up by lifecycle transitions: configure
    every node (in parallel; a smart compactor calibrates then), activate the consumers
    (diagnostics, recorder, ...) and wait until they match the simulators' topics, then
    activate the simulators, the time source last, so nothing of the stream is lost.
    ScenarioError with the node and the reason when one does not come up."""
    from lifecycle_msgs.msg import Transition
    graph.start()
    graph.wait_until_up(watcher)

    def step(paths, transition, what, timeout_s=60.0):
        if not paths:
            return
        failed = {p: r for p, r in watcher.change_states(paths, transition, timeout_s).items()
                  if r != 'ok'}
        if failed:
            raise ScenarioError(f'{what} failed: {failed}; exited {graph.dead()} '
                                f'(logs in {graph.log_dir})')
    nodes = scenario.nodes
    step([n.path for n in nodes], Transition.TRANSITION_CONFIGURE, 'configure',
         configure_timeout_s)
    simulators = [n for n in nodes if n.has_role(SIMULATOR)]
    step([n.path for n in nodes if n not in simulators], Transition.TRANSITION_ACTIVATE,
         'activate')
    watcher.wait_for_subscribers(graph, timeout_s=30)
    step([n.path for n in simulators if n.path != scenario.time_source],
         Transition.TRANSITION_ACTIVATE, 'activate')
    step([n.path for n in simulators if n.path == scenario.time_source],
         Transition.TRANSITION_ACTIVATE, 'activate')


def run_scenario(scenario, out_dir='bags', record=True, progress=None, wall_limit_s=None,
                 env=None, hosts=0):
    """Run ``scenario`` to its end (simulated seconds); return a RunLog.

    ``progress(sim_s, wall_s, watcher)`` is called about twice a second. ``hosts`` > 0
    runs the gearbox and diagnostics nodes in that many node_host processes instead of
    a process each. Raises ScenarioError when a node dies or the time source never starts.
    """
    stamp = time.strftime('%Y%m%d_%H%M%S')
    run_dir = os.path.join(out_dir, f'{scenario.name}_{stamp}')
    bag = os.path.join(run_dir, f'{scenario.name}.mcap') if record else None
    os.makedirs(run_dir, exist_ok=True)
    if not record:
        scenario.nodes = [n for n in scenario.nodes if not n.has_role(RECORDER)]
    log = RunLog(bag=bag or '')
    env = local_dds_env(env)
    os.environ.update({k: env[k] for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID')})
    if threading.current_thread() is threading.main_thread():
        # SIGTERM (e.g. from `timeout`) unwinds like Ctrl-C, so the nodes are stopped below
        signal.signal(signal.SIGTERM, _raise_interrupt)
    epoch_s = float(int(time.time()))  # one time base for every simulator of the run
    log.epoch_s = epoch_s
    watcher = Watcher(scenario, log, epoch_s)
    graph = Graph(scenario, os.path.join(run_dir, 'logs'), env=env, record_path=bag,
                  epoch_s=epoch_s, hosts=hosts)
    wall0 = time.monotonic()
    pending = list(scenario.events)
    holds = bool(scenario.time_source) and \
        scenario.node(scenario.time_source).has_role(SIMULATOR)
    try:
        bring_up(scenario, graph, watcher)
        released = time.monotonic()  # without a time source, the run's clock starts here
        deadline = released + 60
        while scenario.time_source and watcher.sim_time() is None:
            if graph.dead():
                raise ScenarioError(f'node(s) exited at start: {graph.dead()} '
                                    f'(logs in {graph.log_dir})')
            if time.monotonic() > deadline:
                raise ScenarioError('no /clock from the time source within 60 s')
            time.sleep(0.05)
        last_progress = 0.0
        while True:
            t = watcher.sim_time() if scenario.time_source else time.monotonic() - released
            wall = time.monotonic() - wall0
            if pending and t >= pending[0].at_s - 1e-6:
                due = [e for e in pending if e.at_s <= pending[0].at_s + 1e-9]
                pending = pending[len(due):]
                for ev in due:
                    ok, reason = watcher.set_parameters(ev.node, ev.set)
                    log.events.append((ev.at_s if holds else t, ev, ok, reason))
                if holds:  # release the held stream up to the next event (or the end)
                    watcher.set_parameters(scenario.time_source, {
                        'pause_at_s': pending[0].at_s if pending else scenario.duration_s})
            if t >= scenario.duration_s - 1e-6:
                break
            dead = graph.dead()
            if dead:
                raise ScenarioError(f'node(s) died during the run: {dead} (logs in {graph.log_dir})')
            if wall_limit_s and wall > wall_limit_s:
                raise ScenarioError(f'run exceeded {wall_limit_s} s of wall time at sim {t:.1f} s')
            if progress and wall - last_progress >= 0.5:
                progress(t, wall, watcher)
                last_progress = wall
            time.sleep(0.02)
        log.sim_time_s = watcher.sim_time() or 0.0
    finally:
        log.exit_codes = graph.stop()
        log.wall_s = time.monotonic() - wall0
        watcher.close()
    return log
