"""Talking to other nodes from a tool or a test: local-only DDS, and parameters set
through a node's own services (what `ros2 param set` does; ros2cli is not installable here)."""
import os
import random
import time


def local_dds_env(env=None):
    """DDS on this machine only, on a random domain unless one is chosen (ARCHITECTURE §3).

    With ``env`` None, updates ``os.environ`` (this process and its children);
    otherwise returns an updated copy of ``env``.
    """
    target = os.environ if env is None else dict(env)
    target.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if not target.get('ROS_DOMAIN_ID'):
        target['ROS_DOMAIN_ID'] = str(random.SystemRandom().randint(1, 101))
    return target


def set_remote_parameters(node, target, values, atomic=False, timeout_s=30.0):
    """Set parameters of another node through its rcl_interfaces service.

    ``target`` is the node name ('gearbox_sim' or '/ns/gearbox_sim'); ``values``
    an ordered mapping name -> Python value (float, int, bool, str or a list of
    floats). ``node`` must be spun by an executor on another thread. Returns a
    list of (successful, reason), one per parameter (one for ``atomic``).
    Raises TimeoutError if the service does not answer.
    """
    from rcl_interfaces.srv import SetParameters, SetParametersAtomically
    from rclpy.parameter import Parameter
    name = target if target.startswith('/') else '/' + target
    srv, service = ((SetParametersAtomically, 'set_parameters_atomically') if atomic
                    else (SetParameters, 'set_parameters'))
    client = node.create_client(srv, f'{name}/{service}')
    try:
        if not client.wait_for_service(timeout_sec=timeout_s):
            raise TimeoutError(f'no parameter service {name}/{service}')
        req = srv.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                      for k, v in values.items()])
        future = client.call_async(req)
        end = time.monotonic() + timeout_s
        while not future.done():
            if time.monotonic() > end:
                raise TimeoutError(f'{name}/{service} did not answer in {timeout_s:g} s')
            time.sleep(0.005)
        res = future.result()
        results = [res.result] if atomic else list(res.results)
        return [(bool(r.successful), r.reason) for r in results]
    finally:
        node.destroy_client(client)


def try_set_parameters(node, target, values, timeout_s=10.0):
    """set_remote_parameters folded to ``(ok, reason)``: a timeout or any refusal is
    ``False`` with the reasons joined."""
    try:
        results = set_remote_parameters(node, target, values, timeout_s=timeout_s)
    except TimeoutError as exc:
        return False, str(exc)
    bad = [reason for ok, reason in results if not ok]
    return (not bad), '; '.join(bad)
