"""Stream conditioning: which sample blocks continue the stream the monitor analyses.

Plain Python + numpy, no ROS: the diagnostics node asks ``StreamConditioner.check``
about every block before it queues it, and ``SampleBatcher`` turns one-sample messages
(sensor_msgs/JointState) into blocks, dropping bad samples one at a time.
``AnalysisQueue`` accounts for the blocks waiting for the analysis (bytes, stream
seconds) and ``GapTracker`` splits each analysed block at its gaps and restarts.

A block is refused (a bad-input reason, nothing else changes) when it is empty, holds a
NaN/inf time or no finite sample at all, its time goes back inside it, or, against the
blocks accepted before it (a NaN/inf in some channels is accepted: a gap of those
channels only, ``fill_channel_gaps``):

* ``duplicate_block``: it starts inside the span of the last RECENT_BLOCKS accepted
  blocks (the same block again, or one overlapping them);
* ``non_monotonic_time``: it starts before the last accepted sample by less than
  RESTART_JUMP_S, outside that span;
* ``rate_mismatch``: its sample spacing differs from the stream's rate by more than
  RATE_TOLERANCE (a block with half the spacing is not a new stream).

Time going back further than both is a restarted source (or a looped bag): accepted,
flagged ``restart`` (fresh windows, the baseline and the level stay). A rate change is
real once it lasts: RATE_CONFIRM_BLOCKS consecutive blocks, RATE_CONFIRM_S of stream,
at one new rate; the block completing that is accepted, flagged ``rate_change`` (the
blocks before it were refused and counted).
"""
import collections
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np
from numpy.typing import ArrayLike

from cm_base.arrays import FloatArray

RESTART_JUMP_S = 1.0      # time going back further than this (and out of the recent
#                           blocks) is a new stream, not bad input
RECENT_BLOCKS = 8         # a block starting inside these accepted blocks is a duplicate
RATE_TOLERANCE = 0.01     # relative: a block's rate further from the stream's is odd
MIN_RATE_STEPS = 10       # fewer steps in a gap-free piece cannot tell a rate
RATE_CONFIRM_BLOCKS = 3   # a new rate is real after this many consecutive blocks ...
RATE_CONFIRM_S = 1.0      # ... covering at least this much stream (s)
GAP_STEP_FACTOR = 1.5     # a step longer than this many median steps is a gap


def gap_free_pieces(t: FloatArray) -> list[tuple[int, int]]:
    """Return the [(start, stop)] index ranges of ``t`` (s, increasing) between its gaps.

    Gaps are steps longer than GAP_STEP_FACTOR times the median step (a batch of
    JointState samples may miss some).
    """
    if len(t) <= 2:
        return [(0, len(t))]
    d = np.diff(t)
    cut = (np.flatnonzero(d > GAP_STEP_FACTOR * np.median(d)) + 1).tolist()
    return list(zip([0] + cut, cut + [len(t)]))


def block_rate_hz(t: FloatArray, min_steps: int = MIN_RATE_STEPS) -> Optional[float]:
    """Return the sample rate (Hz) of a block's longest gap-free piece.

    None with fewer than ``min_steps`` steps in it. From the piece's span, not a median of steps: epoch
    stamps (~1e9 s) carry only ~2e-7 s resolution, 0.1 % of one 5 kHz step but 1e-5
    over 100 steps.
    """
    a, b = max(gap_free_pieces(t), key=lambda p: p[1] - p[0])
    if b - a - 1 < max(1, min_steps):
        return None
    rate: float = (b - a - 1) / float(t[b - 1] - t[a])
    return rate


def fill_channel_gaps(block: FloatArray, last_row: Optional[FloatArray] = None
                      ) -> tuple[FloatArray, Any]:
    """Bridge NaN/inf samples as gaps of their own channel only.

    For spectra that need every sample: the other channels keep all their samples at
    those times.

    Parameters
    ----------
    block : (n, channels) samples, NaN/inf where a channel missed one.
    last_row : (channels,) the previous block's last (finite) samples, or None.

    Returns
    -------
    (block with each missing sample bridged by a straight line between its channel's
    finite samples either side: flat beyond the last one, from ``last_row`` before the
    first, 0 for a channel with neither; (channels,) int missing samples per channel).
    Sensor health counts them as missing and sets a channel that keeps missing aside
    from the identification, so bridged samples do not stand in for its data for long.
    """
    block = np.asarray(block, dtype=np.float64)
    counts = _non_finite_counts(block) if block.ndim == 2 else None
    if counts is None:
        return block, np.zeros(block.shape[1] if block.ndim == 2 else 0, dtype=np.int64)
    bad = ~np.isfinite(block)
    out = block.copy()
    idx = np.arange(len(block))
    for c in np.flatnonzero(counts):
        xs, ys = idx[~bad[:, c]], block[~bad[:, c], c]
        if last_row is not None and np.isfinite(last_row[c]):
            xs, ys = np.r_[-1, xs], np.r_[last_row[c], ys]
        out[bad[:, c], c] = np.interp(idx[bad[:, c]], xs, ys) if len(xs) else 0.0
    return out, counts


def _non_finite_counts(data: np.ndarray) -> Optional[np.ndarray]:
    """(channels,) NaN/inf samples per channel of ``data`` (n, channels); None if none."""
    with np.errstate(over='ignore', invalid='ignore'):
        total = np.sum(data)
    if np.isfinite(total):      # every sample finite, the common case (a sum is cheap)
        return None
    counts = np.count_nonzero(~np.isfinite(data), axis=0)
    return counts if counts.any() else None


def span_s(t: np.ndarray) -> float:
    """Stream seconds a block of sample times ``t`` (s) covers (n samples = n steps)."""
    return float(t[-1] - t[0]) * len(t) / (len(t) - 1) if len(t) > 1 else 0.0


def _close(rate_hz: float, ref_hz: float) -> bool:
    return abs(rate_hz - ref_hz) <= RATE_TOLERANCE * ref_hz


@dataclass
class Verdict:
    """What ``StreamConditioner.check`` made of a block.

    ``reason``: the bad-input reason when refused (None = accepted), ``detail`` one line
    about it. Accepted: ``sample_rate_hz`` the stream's rate (None while no block could
    tell it), ``restart`` (time went back: a new stream), ``rate_change`` (the stream's
    rate changed and lasted).
    """

    reason: Optional[str] = None
    detail: str = ''
    sample_rate_hz: Optional[float] = None
    restart: bool = False
    rate_change: bool = False
    non_finite: Optional[np.ndarray] = None   # (channels,) NaN/inf samples kept as gaps


    @property
    def accepted(self) -> bool:
        """Whether the block was accepted."""
        return self.reason is None


class StreamConditioner:
    """Judges blocks of (sample times (n,) s, samples (n, channels)).

    Against the stream accepted so far (see the module docstring). Not thread-safe: one
    caller.
    """

    def __init__(self) -> None:
        self.sample_rate_hz: float | None = None   # the stream's rate (Hz), from the first block
        self.last_t: float | None = None           # last accepted sample time (s)
        self.restarts = 0
        self.rate_changes = 0
        self._recent: collections.deque[tuple[float, float]] = collections.deque(
            maxlen=RECENT_BLOCKS)   # (first, last) s
        self._pending: Any = None   # [rate Hz, blocks, stream s, last t] of a new rate

    def check(self, t: FloatArray, data: FloatArray) -> Verdict:
        """Accept (and remember) or refuse one block; the Verdict says which and why."""
        if len(t) == 0:
            return Verdict('empty_block', 'no samples')
        if not np.all(np.isfinite(t)):
            return Verdict('non_finite', 'NaN or infinite sample time')
        # a NaN/inf sample in some channels is a gap of those channels (the monitor
        # bridges it, fill_channel_gaps): the others keep theirs; none finite is no block
        if not np.any(np.isfinite(data)):
            return Verdict('non_finite', 'every sample NaN or infinite')
        if np.any(np.diff(t) <= 0):
            return Verdict('non_monotonic_time', f'time goes back near {t[0]:.6f} s')
        restart = False
        if self.last_t is not None and t[0] <= self.last_t:
            first = self._recent[0][0]
            if t[0] >= first:
                same = any(t[0] == a and t[-1] == b for a, b in self._recent)
                return Verdict('duplicate_block',
                               f'{"the same block again" if same else "overlaps the last blocks"}'
                               f' at {t[0]:.6f} s')
            if self.last_t - t[0] < RESTART_JUMP_S:
                return Verdict('non_monotonic_time', f'time goes back near {t[0]:.6f} s')
            restart = True
        # a rate to check against needs MIN_RATE_STEPS steps; the first rate takes what
        # there is (a one-sample block: its step from the last sample)
        rate = block_rate_hz(t, MIN_RATE_STEPS if self.sample_rate_hz else 1)
        if rate is None and self.sample_rate_hz is None and self.last_t is not None \
                and not restart:
            rate = 1.0 / (t[0] - self.last_t)
        change = False
        if rate is not None and self.sample_rate_hz is not None \
                and not _close(rate, self.sample_rate_hz):
            if not self._confirm(rate, t):
                return Verdict('rate_mismatch',
                               f'{rate:.6g} Hz block in a {self.sample_rate_hz:.6g} Hz stream'
                               f' at {t[0]:.6f} s')
            rate, change = self._pending[0], True
            self.rate_changes += 1
        if rate is not None and (self.sample_rate_hz is None or change):
            self.sample_rate_hz = rate
        self._pending = None
        if restart:
            self.restarts += 1
            self._recent.clear()
        self.last_t = float(t[-1])
        self._recent.append((float(t[0]), float(t[-1])))
        return Verdict(sample_rate_hz=self.sample_rate_hz, restart=restart, rate_change=change,
                       non_finite=_non_finite_counts(data))

    def _confirm(self, rate_hz: float, t: FloatArray) -> bool:
        """Count a block at a rate other than the stream's; True once that rate lasted."""
        span_s = len(t) / rate_hz
        p = self._pending
        if p is not None and _close(rate_hz, p[0]) and t[0] > p[3]:
            # the rate of all of them: steps over time, weighted by their spans
            p[0] = (p[0] * p[2] + rate_hz * span_s) / (p[2] + span_s)
            p[1], p[2], p[3] = p[1] + 1, p[2] + span_s, float(t[-1])
        else:
            self._pending = p = [rate_hz, 1, span_s, float(t[-1])]
        return bool(p[1] >= RATE_CONFIRM_BLOCKS and p[2] >= RATE_CONFIRM_S)


class SampleBatcher:
    """Gather one sample at a time into blocks of ``batch_size``; a bad sample is dropped alone.

    ``add`` returns (bad-input reason or None, detail, a finished block or None): a sample
    with a NaN/inf stamp or no finite value is 'non_finite', dropped; one with a NaN/inf
    in some values is 'non_finite' too but kept (gaps of those channels only, as in a
    vibration block); one stamped at or before the previous
    kept sample, by less than RESTART_JUMP_S, is 'non_monotonic_time'. Time going back
    further (a restarted source) ends the block so far, and the sample starts the next
    one: StreamConditioner then sees the restart. Blocks: (times (n,) s, rows (n, k)).
    """

    def __init__(self, batch_size: int = 50) -> None:
        self.batch_size = int(batch_size)
        self._times: list[float] = []
        self._rows: list[FloatArray] = []
        self._prev_t: float | None = None

    def add(self, t_s: float,
            row: ArrayLike) -> tuple[str | None, str, tuple[FloatArray, FloatArray] | None]:
        """Take one sample (time s, values); see the class docstring for the result."""
        row = np.asarray(row, dtype=np.float64)
        if not (np.isfinite(t_s) and np.any(np.isfinite(row))):
            return 'non_finite', f'NaN or infinite sample at {t_s:.6f} s', None
        reason, detail = (None, '') if np.all(np.isfinite(row)) else (
            'non_finite', f'NaN/inf value(s) at {t_s:.6f} s: gaps of those channels only, '
                          'the sample kept')
        done = None
        if self._prev_t is not None and t_s <= self._prev_t:
            if self._prev_t - t_s < RESTART_JUMP_S:
                return 'non_monotonic_time', f'stamp {t_s:.6f} s at or before the last', None
            done = self._take()
        self._prev_t = float(t_s)
        self._times.append(float(t_s))
        self._rows.append(row)
        if len(self._times) >= self.batch_size:
            done = self._take()
        return reason, detail, done

    def _take(self) -> tuple[FloatArray, FloatArray] | None:
        if not self._times:
            return None
        block = np.array(self._times), np.array(self._rows)
        self._times, self._rows = [], []
        return block


class AnalysisQueue:
    """Count what waits for the analysis: bytes and stream seconds of the blocks queued.

    Bytes, since a count alone does not bound memory; thread-safe (a reader thread puts,
    the analysis thread takes).

    Parameters
    ----------
    limit_bytes : bytes the queued blocks may hold; a block beyond is refused.
    """

    def __init__(self, limit_bytes: float) -> None:
        self.limit_bytes = float(limit_bytes)
        self.queued_bytes = 0
        self.queued_s = 0.0
        self._lock = threading.Lock()

    def admit(self, t: np.ndarray, data: np.ndarray, put: Callable[[], bool]) -> bool:
        """Count the block (times ``t`` s, ``data``) in if it fits and ``put()`` took it.

        ``put`` is the queue's own put (False when full). Returns True if the block went in.
        """
        nbytes = t.nbytes + data.nbytes
        with self._lock:     # the taker waits for this lock before it counts the block out
            ok = self.queued_bytes + nbytes <= self.limit_bytes and put()
            if ok:
                self.queued_bytes += nbytes
                self.queued_s += span_s(t)
        return ok

    def taken(self, t: np.ndarray, data: np.ndarray) -> None:
        """Count out a block the analysis took."""
        with self._lock:
            self.queued_bytes -= t.nbytes + data.nbytes
            self.queued_s -= span_s(t)

    def backlog_s(self) -> float:
        """Stream seconds waiting (s, >= 0)."""
        with self._lock:
            return max(0.0, self.queued_s)


@dataclass(frozen=True)
class Piece:
    """A gap-free run ``[start, stop)`` of a block's samples and what comes before it.

    ``event`` '' (continues), 'restart' (time went back: fresh windows) or 'gap'
    (``gap_s`` of stream between it and the sample before).
    """

    start: int
    stop: int
    event: str = ''
    gap_s: float = 0.0


class GapTracker:
    """Split each analysed block at its gaps against the last sample analysed before it.

    Counts the gaps and the stream time lost in them. One caller (the analysis).
    """

    def __init__(self) -> None:
        self.gaps = 0
        self.lost_s = 0.0          # stream seconds missing in the gaps
        self.last_t: Optional[float] = None    # last sample time (s) analysed

    def split(self, t: np.ndarray, sample_rate_hz: float, fresh: bool = False) -> list["Piece"]:
        """Return the [Piece] of the block ``t`` (s) of a stream at ``sample_rate_hz`` (Hz).

        ``fresh``: the analysis starts anew with it (nothing before it counts).
        """
        out = []
        for a, b in gap_free_pieces(t):
            prev = (None if fresh else self.last_t) if a == 0 else t[a - 1]
            if prev is not None and t[a] <= prev:
                out.append(Piece(a, b, 'restart'))
            elif prev is not None and t[a] - prev > GAP_STEP_FACTOR / sample_rate_hz:
                self.gaps += 1         # e.g. blocks lost upstream
                self.lost_s += t[a] - prev - 1.0 / sample_rate_hz
                out.append(Piece(a, b, 'gap', float(t[a] - prev)))
            else:
                out.append(Piece(a, b))
        return out

    def seen(self, t: np.ndarray) -> None:
        """Note that the block ``t`` (s) went to the analysis (analysed or failed)."""
        self.last_t = float(t[-1])
