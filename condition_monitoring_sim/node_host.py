"""node_host: many of the package's nodes in one process, the way a component container hosts
components (ARCHITECTURE §4).

A fleet of N gearbox + diagnostics pairs as 2N processes costs 2N interpreters, 2N DDS
participants and their discovery traffic; hosted, a fixed pool of processes (about one per
core) holds them all. Every hosted node keeps what it has as a process of its own: its
name, namespace, remaps, parameters and services (``ros2 param set /gb7/gearbox_sim ...``
works the same), its ``/diagnostics`` status name and hardware_id. Only the process is
shared, with one executor.

    node_host --nodes MEMBERS.json

MEMBERS.json is a list of ``{"executable": "gearbox_sim", "ros_args": ["-r",
"__ns:=/gb1", "-p", "seed:=1", ...]}``: the arguments that would follow ``--ros-args`` on
that node's own command line (``graph.node_command`` writes them); an executable is one
whose plugin says ``hostable`` (cm_base.plugins). The host logs one line
per member, ``member /gb1/gearbox_sim: up`` or ``member /gb1/gearbox_sim: FAILED: <why>``;
a member that fails is reported by name and the others keep running. A member
self-activates unless its ros_args hold ``-p autostart:=false`` (then its lifecycle
manager, e.g. the runner, configures and activates it through its own services).
"""
import argparse
import json
import sys

from cm_base.executors import batching_executor, events_executor, events_spin
from cm_base.plugins import NodePlugin, PluginError, load_plugins
from cm_base.rosenv import DDS_PROFILE_HOST, prepare_ros_environment
from cm_base.workers import SharedWorker


def hostable() -> dict[str, NodePlugin]:
    """The plugins a host can hold (NodePlugin.hostable), by executable."""
    return {exe: p for exe, p in load_plugins().items() if p.hostable}


# Executor batch: each wait rebuilds the wait set from every entity of every member (~14
# per node, ~3-5 us each in Python, and rclpy's checks of each after the wait); 20 ms
# batches spent 0.26 core per 16 pairs on it, 100 ms 0.11. A 25-pair host alone: 0.66-0.70
# core at 100 ms, 0.56-0.62 at 250 ms (its executor thread 0.17 -> 0.10), 0.51 at 500 ms
# (runs alternated). Hosted 0.25 s blocks are read one or two per wait; 1 Hz statuses,
# parameter and lifecycle calls answer up to 0.25 s later.
BATCH_MS = 250.0
HOST_ROS_ARGS = ['-p', 'start_type_description_service:=false']   # before each member's own


class MemberError(ValueError):
    """A member list that cannot be hosted; the text says which entry and why."""


def read_members(path: str) -> list[tuple[str, list[str]]]:
    """The member list of ``path``: [(executable, ros_args)], checked (MemberError; a
    member's executable must be a hostable plugin's)."""
    try:
        with open(path) as f:
            members = json.load(f)
    except (OSError, ValueError) as exc:
        raise MemberError(f'{path}: {exc}') from None
    if not isinstance(members, list) or not members:
        raise MemberError(f'{path}: expected a non-empty JSON list of members')
    out = []
    can_host = hostable()
    for i, m in enumerate(members):
        exe = m.get('executable') if isinstance(m, dict) else None
        args = m.get('ros_args', []) if isinstance(m, dict) else None
        if exe not in can_host:
            raise MemberError(f'{path}: member {i}: executable {exe!r} cannot be hosted '
                              f'(hostable: {", ".join(can_host)})')
        if not isinstance(args, list) or not all(isinstance(a, str) for a in args):
            raise MemberError(f'{path}: member {i}: ros_args must be a list of strings')
        out.append((exe, args))
    return out


def member_path(ros_args):
    """'/ns/name' of a member from its remaps (what the runner waits for)."""
    name, ns = '', ''
    for a in ros_args:
        if a.startswith('__node:='):
            name = a.split(':=', 1)[1]
        elif a.startswith('__ns:='):
            ns = a.split(':=', 1)[1].strip('/')
    return '/' + '/'.join(p for p in (ns, name) if p)


def main(argv=None):
    from cm_base.node_utils import release_nodes, tune_allocator
    argv = sys.argv if argv is None else argv
    prepare_ros_environment(DDS_PROFILE_HOST)
    tune_allocator()
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.utilities import remove_ros_args
    parser = argparse.ArgumentParser(prog='node_host', description=__doc__.split('\n\n')[0],
                                     epilog=__doc__.split('\n\n', 1)[1],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--nodes', required=True, metavar='MEMBERS.json',
                        help='the nodes to host (see below)')
    parser.add_argument('--analysis-threads', type=int, default=1,
                        help='threads of the analysis worker the hosted diagnostics share '
                             '(default 1; see cm_base/workers.py)')
    parser.add_argument('--executor', choices=('events', 'batching'), default='events',
                        help="the members' executor: rclpy's EventsExecutor (default), or "
                             'a SingleThreadedExecutor that batches its waits (--batch-ms)')
    parser.add_argument('--batch-ms', type=float, default=BATCH_MS,
                        help='--executor batching: wait this long for arrivals to gather '
                             f'before each wait (default {BATCH_MS:g}; 0 = wake for each '
                             'message)')
    args = parser.parse_args(remove_ros_args(argv)[1:])
    if not 1 <= args.analysis_threads <= 64:
        print(f'node_host: error: --analysis-threads {args.analysis_threads} is outside 1-64',
              file=sys.stderr)
        return 2
    if not 0.0 <= args.batch_ms <= 1000.0:
        print(f'node_host: error: --batch-ms {args.batch_ms:g} is outside 0-1000',
              file=sys.stderr)
        return 2
    try:
        members = read_members(args.nodes)
    except (MemberError, PluginError) as exc:
        print(f'node_host: error: {exc}', file=sys.stderr)
        return 2
    rclpy.init(args=argv)
    from cm_base.node_utils import NodeResources, SharedPacer
    # lent to every member: their simulation steps on one thread (SharedPacer), not one
    # each; their analyses on one worker of --analysis-threads; their publishers without
    # QoS event handlers, as the executor's cost per wait grows with the square of the
    # waitables (node_utils.drop_qos_event_handlers)
    resources = NodeResources(pacer=SharedPacer(), publisher_qos_events=False,
                              analysis_worker=SharedWorker('modal_analysis',
                                                           threads=args.analysis_threads))
    if args.executor == 'events':
        executor = events_executor()
    else:
        executor = batching_executor(args.batch_ms / 1e3)
    nodes = []
    try:
        for exe, ros_args in members:
            path = member_path(ros_args) or exe
            node = None
            try:
                # node-local arguments: each member gets its own name, namespace, remaps
                # and -p values, never its neighbours' (use_global_arguments=False)
                # no ~/get_type_description service (one entity of ~25 in every wait;
                # it serves only types a peer lacks: ours are standard); a member may
                # turn it back on with its own -p
                node = load_plugins()[exe].load_node_class()(
                    cli_args=['--ros-args', *HOST_ROS_ARGS, *ros_args],
                    use_global_arguments=False, resources=resources)
                if node.params['autostart']:   # else a lifecycle manager configures it
                    node.autostart()
            except Exception as exc:   # one bad member must not take the rest down
                if not rclpy.ok():
                    raise KeyboardInterrupt from None
                if node is not None:
                    node.destroy_node()
                print(f'member {path}: FAILED: {" ".join(str(exc).split())}', flush=True)
                continue
            nodes.append(node)
            executor.add_node(node)
            print(f'member {path}: up', flush=True)
        print(f'node_host: {len(nodes)} of {len(members)} member(s) up', flush=True)
        if args.executor == 'events':
            events_spin(executor)
        else:
            executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        release_nodes(nodes)
    return 0 if len(nodes) == len(members) else 1


if __name__ == '__main__':
    raise SystemExit(main())
