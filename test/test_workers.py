"""The shared analysis worker: lanes served in turn, bounded, closed cleanly."""
import threading
import time

from cm_base.workers import SharedWorker


def _wait(cond, timeout_s=10.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.005)
    return cond()


def test_lanes_take_turns_one_job_each():
    """A lane with a long queue does not hold the others back: one job per lane in turn."""
    w = SharedWorker('test')
    order, gate = [], threading.Event()
    a = w.lane(lambda j: (gate.wait(5), order.append(j)), maxsize=100)
    b = w.lane(order.append, maxsize=100)
    a.put('a0')                      # the worker is now blocked in a0
    for k in range(1, 4):
        assert a.put(f'a{k}')
    for k in range(3):
        assert b.put(f'b{k}')
    gate.set()
    assert _wait(lambda: len(order) == 7), order
    assert order == ['a0', 'b0', 'a1', 'b1', 'a2', 'b2', 'a3'], order
    a.close()
    b.close()
    assert _wait(lambda: w.running_threads == 0)   # the last lane closed: the thread ended


def test_bounded_held_and_closed():
    w = SharedWorker('test')
    done = []
    lane = w.lane(done.append, maxsize=2)
    lane.hold()
    assert lane.put(1) and lane.put(2)
    assert not lane.put(3)           # full: refused, nothing queued
    assert lane.qsize() == 2 and done == []
    lane.hold(False)
    assert _wait(lambda: done == [1, 2])
    lane.close()
    assert not lane.put(4) and lane.qsize() == 0


def test_a_failing_job_does_not_stop_the_worker(capsys):
    w = SharedWorker('test')
    done = []

    def job(j):
        if j == 'bad':
            raise ValueError('broken job')
        done.append(j)
    lane = w.lane(job, maxsize=10)
    lane.put('bad')
    lane.put('good')
    assert _wait(lambda: done == ['good'])
    lane.close()
    assert 'broken job' in capsys.readouterr().err


def test_close_waits_for_the_running_job():
    w = SharedWorker('test')
    started, finished, runs = threading.Event(), threading.Event(), []

    def slow(j):
        runs.append(j)
        started.set()
        time.sleep(0.3)
        finished.set()
    lane = w.lane(slow, maxsize=10)
    lane.put(1)
    lane.put(2)
    assert started.wait(5)
    lane.close()
    assert finished.is_set()         # close returned only after the running job ended
    time.sleep(0.4)
    assert lane.qsize() == 0 and runs == [1]    # the second job was dropped, never run


def test_two_threads_never_run_one_lane_twice_at_once():
    """With two threads, lanes run in parallel but each lane's jobs stay in order, one at
    a time."""
    w = SharedWorker('test', threads=2)
    lock = threading.Lock()
    running, overlap, order = {}, [], {'a': [], 'b': []}

    def job(j):
        name = j[0]
        with lock:
            if running.get(name):
                overlap.append(j)
            running[name] = True
        time.sleep(0.005)
        with lock:
            running[name] = False
            order[name].append(j)
    a, b = w.lane(job, 100), w.lane(job, 100)
    for k in range(20):
        a.put(f'a{k}')
        b.put(f'b{k}')
    assert _wait(lambda: len(order['a']) == 20 and len(order['b']) == 20)
    assert not overlap and order['a'] == [f'a{k}' for k in range(20)]
    assert w.running_threads == 2
    a.close()
    b.close()
    assert _wait(lambda: w.running_threads == 0)


def test_a_put_never_waits_for_a_running_job():
    """A job that takes a lock the producer holds while putting (the diagnostics node's
    queue lock) must not deadlock: put returns at once while the lane's job runs."""
    w = SharedWorker('test', threads=2)
    producer_lock = threading.Lock()
    started, done = threading.Event(), []

    def job(j):
        started.set()
        time.sleep(0.1)
        with producer_lock:
            done.append(j)
    lane = w.lane(job, 100)
    lane.put(0)
    assert started.wait(5)

    def produce():
        for k in (1, 2, 3):
            with producer_lock:      # as the node's _accept does
                lane.put(k)
            time.sleep(0.02)         # the second thread is free to look at the lane
    producer = threading.Thread(target=produce, daemon=True)
    producer.start()
    producer.join(5)
    assert not producer.is_alive(), 'put blocked behind the running job: deadlock'
    assert _wait(lambda: done == [0, 1, 2, 3]), done
    lane.close()
