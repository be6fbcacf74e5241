"""Talking to other nodes from a tool or a test.

Local-only DDS, and parameters set through a node's own services (what `ros2 param set`
does; ros2cli is not installable here).
"""
import os
import random
import time
from collections.abc import Iterable, Mapping, MutableMapping
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:   # rclpy is imported where a node runs, not with this module
    from rclpy.node import Node

Results = list[tuple[bool, str]]   # (successful, reason) per parameter


def local_dds_env(env: Mapping[str, str] | None = None) -> MutableMapping[str, str]:
    """Keep DDS on this machine, on a random domain unless one is chosen (ARCHITECTURE §3).

    With ``env`` None, updates ``os.environ`` (this process and its children);
    otherwise returns an updated copy of ``env``.
    """
    target: MutableMapping[str, str] = os.environ if env is None else dict(env)
    target.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if not target.get('ROS_DOMAIN_ID'):
        target['ROS_DOMAIN_ID'] = str(random.SystemRandom().randint(1, 101))
    return target


def set_remote_parameters(node: 'Node', target: str, values: Mapping[str, Any],
                          atomic: bool = False, timeout_s: float = 30.0) -> Results:
    """Set parameters of another node through its rcl_interfaces service.

    ``target`` is the node name ('gearbox_sim' or '/ns/gearbox_sim'); ``values``
    an ordered mapping name -> Python value (float, int, bool, str or a list of
    floats). ``node`` must be spun by an executor on another thread. Returns a
    list of (successful, reason), one per parameter (one for ``atomic``).
    Raises TimeoutError if the service does not answer.
    """
    out = set_parameters_of_many(node, [target], values, atomic, timeout_s)[target]
    if isinstance(out, TimeoutError):
        raise out
    return out


def set_parameters_of_many(node: 'Node', targets: Iterable[str], values: Mapping[str, Any],
                           atomic: bool = False,
                           timeout_s: float = 30.0) -> dict[str, Results | TimeoutError]:
    """Run ``set_remote_parameters`` on several nodes at once.

    Every request is sent before any answer is awaited, so many nodes change within
    one round trip instead of one after the other. Returns {target: [(successful,
    reason)] or a TimeoutError}.
    """
    from rcl_interfaces.srv import SetParameters, SetParametersAtomically
    from rclpy.parameter import Parameter
    srv, service = ((SetParametersAtomically, 'set_parameters_atomically') if atomic
                    else (SetParameters, 'set_parameters'))
    msgs = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
    end = time.monotonic() + timeout_s
    clients: dict[str, Any] = {}
    futures: dict[str, tuple[str, Any]] = {}
    out: dict[str, Results | TimeoutError] = {}
    try:
        for target in targets:
            name = target if target.startswith('/') else '/' + target
            clients[target] = c = node.create_client(srv, f'{name}/{service}')
            if not c.wait_for_service(timeout_sec=max(0.01, end - time.monotonic())):
                out[target] = TimeoutError(f'no parameter service {name}/{service}')
                continue
            futures[target] = (name, c.call_async(srv.Request(parameters=msgs)))
        while time.monotonic() < end and not all(f.done() for _, f in futures.values()):
            time.sleep(0.005)
        for target, (name, f) in futures.items():
            if not f.done():
                out[target] = TimeoutError(f'{name}/{service} did not answer in {timeout_s:g} s')
                continue
            res = f.result()
            results = [res.result] if atomic else list(res.results)
            out[target] = [(bool(r.successful), r.reason) for r in results]
    finally:
        for c in clients.values():
            node.destroy_client(c)
    return out


def _folded(results: Results | TimeoutError) -> tuple[bool, str]:
    """[(successful, reason)] or a TimeoutError -> (ok, reasons joined)."""
    if isinstance(results, TimeoutError):
        return False, str(results)
    bad = [reason for ok, reason in results if not ok]
    return (not bad), '; '.join(bad)


def try_set_parameters(node: 'Node', target: str, values: Mapping[str, Any],
                       timeout_s: float = 10.0) -> tuple[bool, str]:
    """Run set_remote_parameters folded to ``(ok, reason)``.

    A timeout or any refusal is ``False`` with the reasons joined.
    """
    return try_set_parameters_of_many(node, [target], values, timeout_s)[target]


def try_set_parameters_of_many(node: 'Node', targets: Iterable[str], values: Mapping[str, Any],
                               timeout_s: float = 10.0) -> dict[str, tuple[bool, str]]:
    """Run set_parameters_of_many folded per target to ``(ok, reason)``."""
    return {t: _folded(r) for t, r in
            set_parameters_of_many(node, targets, values, timeout_s=timeout_s).items()}


def call_service(node: 'Node', srv_type: Any, name: str, request: Any, timeout_s: float = 30.0,
                 attempt_s: float = 5.0) -> Any:
    """Call the service ``name`` of another node with an idempotent ``request``; return the answer.

    A query: GetParameters, DescribeParameters, GetState.

    ``node`` must be spun by an executor on another thread. A request unanswered after
    ``attempt_s`` is sent again: a service may take a request before its reply path to a
    new client is matched, and Fast DDS then drops the response ("failed to send
    response"). Raises TimeoutError if nothing answers within ``timeout_s``.
    """
    client = node.create_client(srv_type, name)
    end = time.monotonic() + timeout_s
    try:
        if not client.wait_for_service(timeout_sec=timeout_s):
            raise TimeoutError(f'no service {name}')
        futures = []
        while time.monotonic() < end:
            futures.append(client.call_async(request))
            resend = min(end, time.monotonic() + attempt_s)
            while time.monotonic() < resend:
                done = next((f for f in futures if f.done()), None)
                if done is not None:
                    return done.result()
                time.sleep(0.01)
        raise TimeoutError(f'{name} did not answer in {timeout_s:g} s')
    finally:
        node.destroy_client(client)
