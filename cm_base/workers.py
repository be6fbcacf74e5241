"""One analysis thread per process, shared by every node in it.

A node that analyses its input off the executor used to own a thread. Hosted by the
dozen in one node_host, those threads all compete for the one interpreter lock with the
executor thread that reads the input: with 50 busy analysis threads the executor gets
about 1/51 of the lock, input waits in the DDS reader queues for tens of seconds and the
statuses read STALE although nothing is lost. Here every node gets a ``Lane`` on the
process's worker: the lanes are served in turn, one job each, so the analyses share the
worker fairly and the executor competes with its threads only (node_host: one).
"""
import collections
import sys
import threading
from collections.abc import Callable
from typing import Any

Handler = Callable[[Any], None]


class Lane:
    """One owner's first-in first-out jobs on the process's worker.

    ``put(job)`` is False (nothing queued) when ``maxsize`` jobs wait already; the
    worker calls ``handler(job)`` for each, in order, never two of one lane at once.
    """

    def __init__(self, worker: 'SharedWorker', handler: Handler, maxsize: int) -> None:
        self._worker, self._handler, self.maxsize = worker, handler, int(maxsize)
        self._jobs: collections.deque[Any] = collections.deque()
        self._running = threading.Lock()   # held while a job of this lane runs
        self._held = False
        self._busy = False                 # a thread runs one of its jobs (under _cv)
        self.closed = False

    def put(self, job: Any) -> bool:
        """Queue ``job``; False (nothing queued) when closed or ``maxsize`` jobs wait."""
        with self._worker._cv:
            if self.closed or len(self._jobs) >= self.maxsize:
                return False
            self._jobs.append(job)
            self._worker._ready(self)
        return True

    def qsize(self) -> int:
        """Return the number of jobs waiting."""
        return len(self._jobs)

    def hold(self, held: bool = True) -> None:
        """Stop (or resume) running this lane's jobs; they keep queueing up to maxsize."""
        with self._worker._cv:
            self._held = held
            if not held:
                self._worker._ready(self)

    def close(self) -> None:
        """No more jobs; the queued ones are dropped and a running one is waited for."""
        with self._worker._cv:
            self.closed = True
            self._jobs.clear()
        with self._running:      # the job in progress, if any, has finished
            pass
        self._worker._remove(self)


class SharedWorker:
    """Threads that run the jobs of many lanes, one job per lane in turn.

    A lane's jobs never run two at once, so each lane stays in order. The threads start with the first lane and end when the last lane is closed.
    """

    def __init__(self, name: str = 'analysis', threads: int = 1) -> None:
        self.name = name
        self.threads = int(threads)
        self._cv = threading.Condition()
        self._lanes: set[Lane] = set()
        self._turns: collections.deque[Lane] = collections.deque()   # lanes with a job, in the order they are served
        self.running_threads = 0

    def lane(self, handler: Handler, maxsize: int) -> Lane:
        """Open a lane whose jobs ``handler`` runs, at most ``maxsize`` of them queued."""
        with self._cv:
            lane = Lane(self, handler, maxsize)
            self._lanes.add(lane)
            while self.running_threads < self.threads:
                threading.Thread(target=self._run, name=self.name, daemon=True).start()
                self.running_threads += 1
        return lane

    @property
    def lanes(self) -> int:
        """The number of open lanes."""
        return len(self._lanes)

    def _ready(self, lane: Lane) -> None:          # under _cv; a running lane waits for its job to end
        if lane._jobs and not lane._held and not lane._busy and lane not in self._turns:
            self._turns.append(lane)
            self._cv.notify()

    def _remove(self, lane: Lane) -> None:
        with self._cv:
            self._lanes.discard(lane)
            if lane in self._turns:
                self._turns.remove(lane)
            self._cv.notify()

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._turns:
                    if not self._lanes:           # last lane closed: the thread ends
                        self.running_threads -= 1
                        return
                    self._cv.wait()
                lane = self._turns.popleft()
                job = lane._jobs.popleft()
                lane._busy = True          # no other thread takes this lane meanwhile, so
                lane._running.acquire()    # this never waits (only close() waits on it)
            try:
                lane._handler(job)
            except Exception as exc:   # a handler's own fault must not stop the other lanes
                print(f'{self.name}: job failed: {exc!r}', file=sys.stderr, flush=True)
            finally:
                lane._running.release()
            with self._cv:
                lane._busy = False
                if not lane.closed:
                    self._ready(lane)          # its next job waits for the other lanes' turn


# node_host lends its members a worker of its own, of one thread (--analysis-threads):
# two busy analysis threads cost ~40 % more CPU per window than one, in hand-overs of the
# interpreter lock (12.3 -> 20.6 ms per stream second, 12 monitors, one BLAS thread); fifty
# (one per node) starved the executor of its input. A process of its own (one diagnostics)
# has one lane, so one job at a time.
_ANALYSIS = SharedWorker('modal_analysis', threads=2)


def analysis_worker() -> SharedWorker:
    """Return the process's analysis worker (every DiagnosticsNode in it shares it)."""
    return _ANALYSIS
