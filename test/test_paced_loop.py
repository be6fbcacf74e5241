"""node_utils.PacedLoop: pacing against the wall clock, and holds (pause_at_s of both
simulators) that stop simulated time without a catch-up burst or an overrun afterwards."""
import threading
import time

import pytest
from conftest import wait_for

from cm_base.node_utils import PacedLoop, SharedPacer


@pytest.fixture(params=['own thread', 'shared pacer'])
def pacer(request):
    """Each test runs with a thread per loop and with node_host's one SharedPacer."""
    return SharedPacer() if request.param == 'shared pacer' else None


def test_hold_stops_time_and_release_paces_from_there(rclpy_context, pacer):
    import rclpy
    node = rclpy.create_node('paced_loop_test')
    steps, lock = [], threading.Lock()
    held = threading.Event()

    def step():
        with lock:
            steps.append(time.monotonic())
    loop = PacedLoop(node, step, 0.01, real_time_factor=1.0, held=held.is_set, pacer=pacer)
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
        if pacer is None:
            assert not loop._thread.is_alive()
        released = time.monotonic()
        held.clear()                                        # stopped: a release runs nothing
        loop.wake()
        time.sleep(0.2)
        assert len(steps) == n
    finally:
        loop.stop()
        node.destroy_node()


def test_one_pacer_paces_every_loop_and_outlives_a_failing_one(rclpy_context):
    """node_host's SharedPacer: three loops at 100, 50 and 20 steps/s on one thread each
    keep their own rate; a loop whose step raises is dropped, the others go on."""
    import rclpy
    node = rclpy.create_node('shared_pacer_test')
    pacer = SharedPacer()
    counts = {0.01: 0, 0.02: 0, 0.05: 0, 'bad': 0}
    threads = set()

    def stepper(key):
        def step():
            threads.add(threading.get_ident())
            counts[key] += 1
            if key == 'bad' and counts[key] == 3:
                raise RuntimeError('step fails')
        return step
    loops = [PacedLoop(node, stepper(p), p, pacer=pacer) for p in (0.01, 0.02, 0.05)]
    loops.append(PacedLoop(node, stepper('bad'), 0.01, pacer=pacer))
    try:
        t0 = time.monotonic()
        for loop in loops:
            loop.start()
        time.sleep(1.0)
        wall = time.monotonic() - t0
        for loop in loops:
            loop.stop()
        for period in (0.01, 0.02, 0.05):
            assert abs(counts[period] - wall / period) <= max(3, 0.1 * wall / period), counts
        assert counts['bad'] == 3 and len(threads) == 1
    finally:
        for loop in loops:
            loop.stop()
        node.destroy_node()
