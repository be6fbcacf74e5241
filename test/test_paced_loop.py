"""node_utils.PacedLoop: pacing against the wall clock, and holds (pause_at_s of both
simulators) that stop simulated time without a catch-up burst or an overrun afterwards."""
import threading
import time

from conftest import wait_for

from condition_monitoring_sim.node_utils import PacedLoop


def test_hold_stops_time_and_release_paces_from_there(rclpy_context):
    import rclpy
    node = rclpy.create_node('paced_loop_test')
    steps, lock = [], threading.Lock()
    held = threading.Event()

    def step():
        with lock:
            steps.append(time.monotonic())
    loop = PacedLoop(node, step, 0.01, real_time_factor=1.0, held=held.is_set)
    try:
        loop.start()
        assert wait_for(lambda: len(steps) >= 30, 5)
        held.set()
        time.sleep(0.1)
        n_held, t_held = len(steps), loop.sim_time_s
        time.sleep(0.6)                                     # a hold shorter than 1 s
        assert len(steps) == n_held and loop.sim_time_s == t_held
        released = time.monotonic()
        held.clear()
        loop.wake()
        time.sleep(0.4)
        with lock:
            after = [t - released for t in steps[n_held:]]
        # paced from the release: ~10 steps per 0.1 s, not the 0.6 s of steps at once
        assert sum(1 for t in after if t < 0.1) <= 30, after[:40]
        assert 20 <= len(after) <= 60, len(after)
        assert loop.overruns == 0
        held.set()                                          # stopped while held: ends, no step
        time.sleep(0.1)
        n = len(steps)
        loop.stop()
        assert not loop._thread.is_alive() and len(steps) == n
    finally:
        loop.stop()
        node.destroy_node()
