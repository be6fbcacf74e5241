"""Sensor health: is each channel still a working sensor, before any mode is fitted.

Plain numpy, no ROS. ``SensorHealth.add`` takes the same sample blocks the monitor is
given (live or from ``cm_sim analyze``), cuts them into health blocks of HEALTH_BLOCK_S
(so the verdicts do not depend on how a source sizes its messages) and judges every
channel of each health block. A channel is faulty when one of these holds (the first
that holds names it):

* ``missing``: NaN/inf samples of this channel (dropped upstream, told by the caller)
  are at least MISSING_SHARE of its samples over EVIDENCE_S (at least MIN_EVENTS): a
  healthy sensor misses none, a loose connector some;
* ``constant``: every sample of the health block has the same value: no working
  vibration sensor repeats a value for a whole block;
* ``clipping``: in a recent span ending now, the channel's highest (or lowest) value
  is a pile-up: flat tops of a saturated amplifier or ADC put the whole tail beyond
  the range onto one value. On a continuous-valued channel (over CLIP_MEMORY_S no
  sample equals the one before except in runs at a block's extreme, and no block's
  next-to-extreme value repeats) that value held in 2 separate runs is one: such a
  signal reaches an extreme once. On a quantised (encoder) channel every code repeats,
  so the extreme code must hold CLIP_MIN_RUNS runs, CLIP_MIN_SAMPLES samples and
  CLIP_RATIO times the next code's samples, over a span of CLIP_MIN_CROSSINGS
  excursions: a healthy channel's count falls towards its extreme code (the top code
  of a smooth peak holds at most 2.4 times the next one's samples), and over that many
  excursions their extremes spread over several codes. The spans reach back 1, 2, 4,
  ... blocks up to CLIP_MEMORY_S and count from the last sample beyond the extreme
  (older samples beyond it would hide a new ceiling), so a range reached only now and
  then (non-stationary excitation) stays named, and the first sample beyond it ends
  the pile-up;
* ``spikes``: single samples more than SPIKE_SIGMA robust sigmas (1.4826 MAD of the
  block) from the block's median, with no other channel beyond SPIKE_SIGMA / 2 at that
  sample, are at least SPIKE_SHARE over EVIDENCE_S: an impact excites every channel and
  rings for many samples, a bad contact or EMI hits one channel for one sample;
* ``gain step`` / ``dropout``: the log of this channel's block RMS minus the median log
  RMS of the other healthy channels (the level relative to the others: a change of
  excitation or a stopped machine moves every channel and leaves it where it was) is
  further than log(GAIN_FACTOR) and GAIN_SIGMA robust sigmas from its own median over
  HISTORY_S of healthy blocks, in GAIN_CONFIRM_BLOCKS blocks in a row (lasting, not one
  burst); below 1/DROPOUT_FACTOR it is a dropout. Needs at least 3 channels (with two,
  which one changed cannot be told) and HISTORY_MIN_BLOCKS healthy blocks;
* ``hum``: every HUM_EVERY_S, in the cross-spectra of the last HUM_SPAN_S (the caller's
  accumulator of the same samples, as the monitor's; else FFTs of a ring of the stage's
  own, at most HUM_MAX_SAMPLES), a spectral line of this channel
  (a bin LINE_RATIO above the geometric mean of its neighbours) that no other channel
  shows as a line (LINE_RATIO_ELSEWHERE) and at which its coherence with every other
  channel stays below HUM_MAX_COHERENCE: a structural mode or a machine's forcing line
  appears, coherent or as a line, on the channels that see it; pickup on one cable is in
  that one only.

A faulty channel stays reported until it has been healthy for ``clear_samples`` (the
monitor sets one analysis window: by then no faulty sample is left in the window it
identifies from), so leaving and re-entering the identification has hysteresis.
"""
import collections
import math
from dataclasses import dataclass
from statistics import median
from typing import Callable, Mapping, Optional, Sequence

import numpy as np

from diagnostics.frf import CrossSpectrumAccumulator, segments_for
from diagnostics.robust import MAD_TO_SIGMA, robust_sigma

HEALTH_BLOCK_S = 0.5        # s judged at once (at least MIN_BLOCK_SAMPLES samples)
MIN_BLOCK_SAMPLES = 32      # a robust sigma from fewer samples is too rough
EVIDENCE_S = 20.0           # s over which rare events (missing, spikes) are counted
MIN_EVENTS = 2              # one event alone never names a channel
MISSING_SHARE = 1e-3        # 0.1 %: one in a thousand samples missing
CLIP_MEMORY_S = 60.0        # s back the spans reach: a range hit now and then stays named
CLIP_MIN_RUNS = 3           # quantised: separate runs at the extreme code at least,
CLIP_MIN_SAMPLES = 12       # this many samples (a few are a noisy histogram's chance),
CLIP_RATIO = 4.0            # and this many times the next code's samples
CLIP_MIN_CROSSINGS = 20     # in a span of this many excursions (upward mean crossings)
SPIKE_SIGMA = 8.0           # a Gaussian sample is beyond 8 sigma once in 1e15
SPIKE_SHARE = 1e-3          # 0.1 % isolated outliers
GAIN_FACTOR = 3.0           # a level change of x3 (9.5 dB) relative to the others
GAIN_SIGMA = 6.0            # and beyond 6 robust sigmas of the channel's own scatter
GAIN_CONFIRM_BLOCKS = 2     # in this many health blocks in a row
DROPOUT_FACTOR = 30.0       # a level below 1/30 (-30 dB) of its own: a dropout
HISTORY_S = 120.0           # the channel's own relative level: median over this long
HISTORY_MIN_BLOCKS = 20     # healthy blocks before a level can be judged
STATS_EVERY_BLOCKS = 4      # blocks between recomputing a history's median and spread
HUM_EVERY_S = 2.0           # s between line searches: named within a window's first hops
#                             (4 s let a hum's first windows raise); each costs the CPU
HUM_SPAN_S = 8.0            # s searched: short, so that a new line soon stands out
HUM_MAX_SAMPLES = 8192      # at most this many samples (the search's CPU at kHz rates)
LINE_RATIO = 10.0           # a bin 10 dB above its neighbours' geometric mean is a line
LINE_NEIGHBOURS = 8         # bins each side for that median
LINE_RATIO_ELSEWHERE = 3.0  # a line 5 dB up on another channel is not one channel's alone
HUM_MAX_COHERENCE = 0.5     # a shared (structural) line is coherent on some other channel
HUM_MIN_AVERAGES = 8        # segments averaged: the coherence bias of noise ~1/8


FAULT_KINDS = ('missing', 'constant', 'clipping', 'spikes', 'gain step', 'dropout', 'hum')
# a channel's state in a channel-health strip: healthy, then each kind (codes 0, 1, ...)
HEALTH_STATES = ('healthy',) + FAULT_KINDS
# one character per state in the text strip of ``cm_sim analyze --summary``
STRIP_CHARS = dict(zip(HEALTH_STATES, '.mcxsgdh'))


def parse_fault_text(text: str) -> tuple[str, str]:
    """(channel name, kind) of a ``Fault.text`` line (as the status and cm_sim analyze
    carry it); ValueError if it is not one."""
    name, sep, rest = text.partition(': ')
    kind = next((k for k in FAULT_KINDS if rest.startswith(k)), None)
    if not (sep and name.startswith('sensor ') and kind):
        raise ValueError(f'not a sensor fault line: {text!r}')
    return name[len('sensor '):], kind


@dataclass
class Fault:
    """One faulty channel: ``kind`` ('missing', 'constant', 'clipping', 'spikes',
    'gain step', 'dropout', 'hum'), ``detail`` (one phrase), ``onset_t_s`` stream time
    (s) it was named at (a level step: its first block), ``last_sample`` the health
    stage's sample count at the end of the last block it held in, ``suspect_from_t_s``
    the earliest time its samples may have been faulty: the onset of a step, and
    EVIDENCE_S before it for conditions counted over that span (their first events
    came earlier than the naming); ``origin_s`` the stream time of the stream's first
    sample (s), from which the text gives the onset."""
    channel: int
    name: str
    kind: str
    detail: str
    onset_t_s: float
    last_sample: int
    suspect_from_t_s: float = float('nan')
    origin_s: float = 0.0

    @property
    def onset_from_start_s(self) -> float:
        """The onset in s from the start of the stream (or record)."""
        return self.onset_t_s - self.origin_s

    def text(self) -> str:
        """``sensor <name>: <kind> <detail> at <onset> s``, the onset in s from the start
        of the stream (live stamps are epoch seconds, which no one reads as a time)."""
        return f'sensor {self.name}: {self.kind}{" " + self.detail if self.detail else ""}' \
               f' at {self.onset_from_start_s:.1f} s'


def _row_median(a: np.ndarray) -> np.ndarray:
    """The median of each row of a finite 2-D array, (rows, 1): numpy.median's value
    (the mean of the two middle ones for an even length) from one partition, without
    its per-call overhead, which at a health block's few rows was most of its cost."""
    k = a.shape[1] // 2
    if a.shape[1] % 2:
        return np.partition(a, k, axis=1)[:, k:k + 1]
    p = np.partition(a, (k - 1, k), axis=1)
    return (p[:, k - 1:k] + p[:, k:k + 1]) / 2.0


def _top_two(xt: np.ndarray, top: np.ndarray, flat: np.ndarray) -> np.ndarray:
    """(5, rows) of a 2-D array ``xt`` with row maxima ``top``: the maximum, the samples
    holding it, the runs of consecutive samples holding it, the next lower value and the
    samples holding that; -inf and 0 for a ``flat`` row (every sample equal) and for a
    missing next value."""
    at = xt == top[:, None]
    runs = np.count_nonzero(at[:, 1:] & ~at[:, :-1], axis=1) + at[:, 0]
    below = np.where(at, -np.inf, xt)
    second = below.max(axis=1)
    n_second = np.where(np.isfinite(second),
                        np.count_nonzero(below == second[:, None], axis=1), 0)
    out = np.stack([top, np.count_nonzero(at, axis=1), runs, second, n_second]
                   ).astype(np.float64)
    out[:, flat] = np.array([[-np.inf], [0.0], [0.0], [-np.inf], [0.0]])
    return out


def _hum_segments(acc: CrossSpectrumAccumulator) -> Optional[int]:
    """The latest segments of ``acc`` the line search averages: those within HUM_SPAN_S,
    at least HUM_MIN_AVERAGES; None when ``acc`` is not of Hann segments without
    zero padding (the neighbourhood of a line is counted in such lines), or when they
    would span more than twice HUM_SPAN_S or more than ``acc`` keeps (a new line would
    then take too long to stand out)."""
    if acc.window_name != 'hann' or acc.nfft != acc.nperseg:
        return None   # a boxcar's side lobes (SSI's correlations) read as lines elsewhere
    fs = acc.sample_rate_hz
    k = max(HUM_MIN_AVERAGES, segments_for(HUM_SPAN_S, fs, acc.nperseg, acc.step))
    if k > acc.max_segments or (acc.nperseg + (k - 1) * acc.step) / fs > 2 * HUM_SPAN_S:
        return None
    return k


class SensorHealth:
    """Judges sample blocks (n, channels) channel by channel (see the module docstring).

    Parameters
    ----------
    channel_names : one name per column.
    sample_rate_hz : the stream's rate (Hz).
    clear_samples : healthy samples after which a fault is cleared (default EVIDENCE_S).
    spectra : the CrossSpectrumAccumulator the caller feeds these same samples (every
        column, in order) to, read by the line search (hum); None, or one that does not
        fit it (``_hum_segments``), and the stage searches FFTs of a ring of its own.
    """

    def __init__(self, channel_names: Sequence[str], sample_rate_hz: float,
                 clear_samples: Optional[int] = None,
                 spectra: Optional[CrossSpectrumAccumulator] = None):
        self.names = list(channel_names)
        self.n = len(self.names)
        self.fs = float(sample_rate_hz)
        self.block = max(MIN_BLOCK_SAMPLES, int(round(HEALTH_BLOCK_S * self.fs)))
        self.clear_samples = int(clear_samples if clear_samples is not None
                                 else EVIDENCE_S * self.fs)
        n_ev = max(1, int(round(EVIDENCE_S * self.fs / self.block)))
        # (samples, [missing, spike])
        self._events: collections.deque[tuple[int, np.ndarray]] = collections.deque(maxlen=n_ev)
        self._total, self._ev_sum = 0, np.zeros((2, self.n), dtype=np.int64)   # their sums
        # per health block of the last CLIP_MEMORY_S, the top (x) and the bottom (-x) of
        # each channel: its extreme value, the samples and runs holding it, the next
        # value and the samples holding that (-inf and 0: a constant block or none yet),
        # and the block's start time (s)
        n_clip = max(n_ev, int(round(CLIP_MEMORY_S * self.fs / self.block)))
        self._ext = np.zeros((n_clip, 2, 5, self.n))
        self._ext[:, :, (0, 3)] = -np.inf
        self._ext_t = np.zeros(n_clip)
        self._ext_up = np.zeros((n_clip, self.n))    # upward crossings of the block mean
        # signs of codes: samples equal to the one before but not in a run at the
        # block's extreme, and a next value held more than once
        self._ext_codes = np.zeros((n_clip, self.n))
        self._ratio: list[collections.deque[float]] = [collections.deque(maxlen=max(HISTORY_MIN_BLOCKS,
                                                    int(HISTORY_S * self.fs / self.block)))
                       for _ in range(self.n)]
        self._stats: dict[int, tuple[int, float, float]] = {}   # channel -> (block, median, sigma) of _ratio
        self._beyond = np.zeros(self.n, dtype=np.int64)   # gain blocks beyond, in a row
        self._beyond_t = np.zeros(self.n)                  # the first one's time (s)
        # the line search reads the cross-spectra of the last HUM_SPAN_S: the caller's
        # accumulator of these very samples (the monitor's: no second FFT of them) when
        # its segments fit in that span often enough, else one of its own
        self._own = spectra is None or _hum_segments(spectra) is None
        self._spectra = spectra
        self._hum_span = None if spectra is None else _hum_segments(spectra)   # None when own
        # else the last HUM_SPAN_S of samples for a search of its own (a ring, at most
        # HUM_MAX_SAMPLES: its FFTs are this stage's CPU)
        self._ring = np.zeros((max(1, int(round(min(HUM_SPAN_S * self.fs, HUM_MAX_SAMPLES)
                                                / self.block))) * self.block if self._own
                               else 0, self.n))
        self._ring_pos = 0
        self._ring_fill = 0
        self._hum_every = max(1, int(round(HUM_EVERY_S * self.fs / self.block)))
        self._hum: dict[int, float] = {}      # channel -> line Hz found at the last search
        # samples judged until which the line search's span still holds a flat stretch
        # (constant, dropout) of a channel: its spectrum there is rounding noise, whose
        # bins stand out of their neighbours like lines and are coherent with nothing
        self._flat_until = np.zeros(self.n, dtype=np.int64)
        self._flat_hold = int(2 * HUM_SPAN_S * self.fs) + self.block
        self._buf: list[np.ndarray] = []
        self._buf_missing = np.zeros(self.n, dtype=np.int64)
        self._buf_t: Optional[float] = None
        self.samples = 0                      # samples judged so far
        self.origin_s: Optional[float] = None   # the stream's first sample time (s)
        self.blocks = 0
        self.faults: dict[int, Fault] = {}    # channel -> Fault, while reported
        # (channel, kind) -> times a fault was named
        self.named: collections.Counter[tuple[int, str]] = collections.Counter()

    # -- input ------------------------------------------------------------------------
    def add(self, block: np.ndarray, t_first_s: Optional[float] = None,
            missing: Optional[np.ndarray] = None) -> None:
        """Take samples (n, channels); ``t_first_s`` the first one's time (s, default:
        continuous); ``missing`` (channels,) samples of each channel dropped as NaN/inf
        just before this block. Every health block completed is judged."""
        block = np.asarray(block, dtype=np.float64)
        if missing is not None:
            self._buf_missing += np.asarray(missing, dtype=np.int64)
        if not len(block):
            return
        if self._buf_t is None:
            self._buf_t = (t_first_s if t_first_s is not None else self.samples / self.fs)
        if self.origin_s is None or self._buf_t < self.origin_s:   # later: a restart
            self.origin_s = self._buf_t
        self._buf.append(block)
        have = sum(len(b) for b in self._buf)
        if have < self.block:
            return
        data = np.concatenate(self._buf)
        t0 = self._buf_t
        pos = 0
        while len(data) - pos >= self.block:
            self._judge(data[pos:pos + self.block], t0 + pos / self.fs)
            pos += self.block
        rest = data[pos:]
        self._buf = [rest] if len(rest) else []
        self._buf_t = t0 + pos / self.fs if len(rest) else None

    def gap(self) -> None:
        """The stream skipped samples: the partial health block is dropped (a block must
        be contiguous); counts and histories stay."""
        self._buf, self._buf_t = [], None

    # -- verdicts ---------------------------------------------------------------------
    def faulty(self) -> list[int]:
        """Channel indices reported faulty now, in order."""
        return sorted(self.faults)

    def texts(self) -> list[str]:
        """One line per faulty channel (``Fault.text``)."""
        return [self.faults[c].text() for c in self.faulty()]

    # -- one health block ---------------------------------------------------------------
    def _judge(self, x: np.ndarray, t_s: float) -> None:
        n = len(x)
        self.blocks += 1
        self.samples += n
        missing, self._buf_missing = self._buf_missing, np.zeros(self.n, dtype=np.int64)
        if self._own:
            self._store(x)
        # channels as rows: the reductions along a row ran ten times faster than down
        # the columns of a (samples, channels) block
        xt = np.ascontiguousarray(x.T)
        hi, lo = xt.max(axis=1), xt.min(axis=1)
        const = hi == lo
        row = np.stack([missing, self._spikes(xt, hi, lo)])
        slot = (self.blocks - 1) % len(self._ext)
        ext = self._ext[slot] = np.stack([_top_two(xt, hi, const), _top_two(-xt, -lo, const)])
        self._ext_t[slot] = t_s
        above = xt > xt.mean(axis=1, keepdims=True)
        self._ext_up[slot] = np.count_nonzero(above[:, 1:] & ~above[:, :-1], axis=1)
        ties = np.count_nonzero(xt[:, 1:] == xt[:, :-1], axis=1)
        self._ext_codes[slot] = (ties - (ext[:, 1] - ext[:, 2]).sum(axis=0)
                                 + (ext[:, 4] > 1).sum(axis=0))
        clipped, clip_share, clip_from = self._clipping()
        if len(self._events) == self._events.maxlen:    # running sums over EVIDENCE_S
            gone = self._events[0]
            self._total -= gone[0]
            self._ev_sum -= gone[1]
        self._events.append((n, row))
        self._total += n
        self._ev_sum += row
        total, ev = self._total, self._ev_sum
        found: dict[int, tuple[str, str]] = {}
        since: dict[int, float] = {}
        for c in range(self.n):
            if ev[0][c] >= max(MIN_EVENTS, MISSING_SHARE * (total + ev[0][c])):
                share = 100.0 * ev[0][c] / (total + ev[0][c])
                found[c] = ('missing', f'{share:.2g} % of samples')
            elif const[c]:
                found[c] = ('constant', f'{x[0, c]:.6g}')
            elif clipped[c]:
                found[c] = ('clipping', f'{clip_share[c]:.2g} % flat tops')
                since[c] = float(clip_from[c])
            elif ev[1][c] >= max(MIN_EVENTS, SPIKE_SHARE * total):
                found[c] = ('spikes', f'{100.0 * ev[1][c] / total:.2g} % of samples')
        for c, words in self._levels(xt, t_s, found).items():
            found.setdefault(c, words)
        for c, (kind, _) in found.items():
            if kind in ('constant', 'dropout'):
                self._flat_until[c] = self.samples + self._flat_hold
        if self.blocks % self._hum_every == 0:
            self._hum = self._lines()
        for c, f_hz in self._hum.items():
            if self.samples >= self._flat_until[c]:
                found.setdefault(c, ('hum', f'{f_hz:.4g} Hz'))
        for c, (kind, detail) in found.items():
            old = self.faults.get(c)
            if old is None or old.kind != kind:
                step = kind in ('gain step', 'dropout', 'constant')
                onset = self._beyond_t[c] if kind in ('gain step', 'dropout') else t_s
                assert self.origin_s is not None   # add() set it before the first block
                # the earliest faulty sample: a step's onset, the first flat top, else
                # the start of the span the events were counted over
                suspect = onset if step else since.get(c, t_s - EVIDENCE_S)
                self.faults[c] = Fault(c, self.names[c], kind, detail, onset, self.samples,
                                       suspect, self.origin_s)
                self.named[(c, kind)] += 1
            else:
                old.last_sample = self.samples
        for c in [c for c, f in self.faults.items() if c not in found
                  and self.samples - f.last_sample >= self.clear_samples]:
            del self.faults[c]

    def _store(self, x: np.ndarray) -> None:
        """Append a block to the ring of the last HUM_SPAN_S of samples."""
        size = len(self._ring)
        idx = (self._ring_pos + np.arange(len(x))) % size
        self._ring[idx] = x
        self._ring_pos = (self._ring_pos + len(x)) % size
        self._ring_fill = min(size, self._ring_fill + len(x))

    def _clipping(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per channel: the samples at a piled-up extreme (top and bottom) of the recent
        blocks (module docstring), 0 if neither is one; the share (%) they are of the
        blocks tested; and the start time (s) of the first block holding one (inf if
        none).

        The spans tested end now and reach back 1, 2, 4, ... blocks and CLIP_MEMORY_S:
        one of them starts within a factor two of the first flat top since the last
        sample beyond the range (older healthy samples beyond it would hide the pile-up
        in the whole memory). A span's extreme and the next value below it come from
        its blocks' top two values exactly: the extreme is the highest block extreme,
        and the next value is in each block either the block's extreme or, in a block
        holding the span's extreme, its second value."""
        size = len(self._ext)
        filled = min(self.blocks, size)
        none = np.zeros(self.n), np.zeros(self.n), np.full(self.n, np.inf)
        # most streams: no value held twice at a block's extreme nor two blocks with the
        # same extreme (continuous values), which no span can pile up: no spans to test
        v1 = np.sort(self._ext[:filled, :, 0], axis=0)
        if not (np.any(self._ext[:filled, :, 1] >= 2)
                or np.any((v1[1:] == v1[:-1]) & np.isfinite(v1[1:]))):
            return none
        order = (self.blocks - 1 - np.arange(filled)) % size          # newest first
        v1, n1, r1, v2, n2 = np.moveaxis(self._ext[order], 2, 0)[:, None]  # (1, block, side, ch)
        lengths = np.unique(np.minimum(2 ** np.arange(int(math.log2(size)) + 2), filled))
        inside = (np.arange(filled) < lengths[:, None])[:, :, None, None]   # (span, block)
        top = np.maximum.accumulate(v1[0], axis=0)[lengths - 1][:, None]
        at_top = inside & (v1 == top) & (n1 > 0)
        n_top = np.where(at_top, n1, 0.0).sum(axis=1)                  # (span, side, ch)
        runs = np.where(at_top, r1, 0.0).sum(axis=1)
        nxt = np.where(inside, np.where(at_top, v2, v1), -np.inf).max(axis=1)[:, None]
        n_nxt = (np.where(inside & (v1 == nxt), n1, 0.0)
                 + np.where(at_top & (v2 == nxt), n2, 0.0)).sum(axis=1)
        ups = np.cumsum(self._ext_up[order], axis=0)[lengths - 1][:, None]
        # continuous values (no sign of codes over the memory): an extreme held in two
        # runs (separate excursions) is no coincidence; else the codes' rule
        continuous = ~np.any(self._ext_codes[order] > 0, axis=0)
        piled = np.where(continuous, runs >= 2,
                         (runs >= CLIP_MIN_RUNS) & (n_top >= CLIP_MIN_SAMPLES)
                         & (n_top >= CLIP_RATIO * n_nxt) & (ups >= CLIP_MIN_CROSSINGS))
        count = np.where(piled, n_top, 0.0).max(axis=0).sum(axis=0)    # longest span per side
        blocks = np.where(piled, lengths[:, None, None], 0).max(axis=(0, 1))
        first = np.where(at_top & piled[:, None], self._ext_t[order][:, None, None],
                         np.inf).min(axis=(0, 1, 2))
        return count, 100.0 * count / (np.maximum(blocks, 1) * self.block), first

    @staticmethod
    def _spikes(xt: np.ndarray, hi: np.ndarray, lo: np.ndarray) -> np.ndarray:
        """Per channel (rows of ``xt``, their maxima ``hi`` and minima ``lo``): single
        samples beyond SPIKE_SIGMA robust sigmas while no other channel is beyond half of
        that at the same sample."""
        # median and MAD from at most ~1000 samples (every k-th): as robust, and the
        # partitions of a 5 kHz block were most of this test's cost
        sub = xt[:, ::max(1, xt.shape[1] // 1000)]
        med = _row_median(sub)
        sig = MAD_TO_SIGMA * _row_median(np.abs(sub - med))
        # |x - median| beyond a bound as two comparisons against median ± bound (boolean
        # temporaries, not float ones); sigma 0 never beyond (a flat channel)
        far = np.where(sig > 0, SPIKE_SIGMA * sig, np.inf)
        # most blocks: nothing beyond, which the block's extremes tell without a pass
        # over its samples
        if not np.any((hi[:, None] > med + far) | (lo[:, None] < med - far)):
            return np.zeros(len(xt), dtype=np.int64)
        out = (xt > med + far) | (xt < med - far)
        alone = np.zeros_like(out)
        alone[:, 1:-1] = out[:, 1:-1] & ~out[:, :-2] & ~out[:, 2:]
        high = (xt > med + 0.5 * far) | (xt < med - 0.5 * far)
        others = high.sum(axis=0, keepdims=True) - high
        n_spikes: np.ndarray = np.count_nonzero(alone & (others == 0), axis=1)
        return n_spikes

    def _levels(self, xt: np.ndarray, t_s: float,
                found: dict[int, tuple[str, str]]) -> dict[int, tuple[str, str]]:
        """Gain steps and dropouts: each channel's log RMS relative to the median of the
        other channels not found faulty, against its own history (module docstring);
        ``xt`` the block with channels as rows."""
        if self.n < 3:
            return {}
        rms = np.std(xt, axis=1)
        with np.errstate(divide='ignore'):
            lev = np.log(np.maximum(rms, np.finfo(float).tiny)).tolist()
        good = [c for c in range(self.n) if c not in found and c not in self.faults]
        out: dict[int, tuple[str, str]] = {}
        for c in range(self.n):
            ref = [lev[j] for j in good if j != c]
            if len(ref) < 2 or c in found:
                self._beyond[c] = 0
                continue
            rho = lev[c] - median(ref)      # a few values: plain Python's median
            hist = self._ratio[c]
            if len(hist) < HISTORY_MIN_BLOCKS:
                if c not in self.faults:
                    hist.append(rho)
                continue
            centre, spread = self._history_stats(c)
            d = rho - centre
            if abs(d) >= max(math.log(GAIN_FACTOR), GAIN_SIGMA * spread):
                if not self._beyond[c]:
                    self._beyond_t[c] = t_s
                self._beyond[c] += 1
                old = self.faults.get(c)
                if self._beyond[c] >= GAIN_CONFIRM_BLOCKS or (
                        old is not None and old.kind in ('gain step', 'dropout')):
                    factor = math.exp(d)
                    out[c] = (('dropout', f'(level x{factor:.2g})')
                              if factor < 1.0 / DROPOUT_FACTOR else
                              ('gain step', f'x{factor:.2g}'))
            else:
                self._beyond[c] = 0
                if c not in self.faults:
                    hist.append(rho)
        return out

    def _history_stats(self, c: int) -> tuple[float, float]:
        """(median, robust sigma) of channel c's relative-level history, recomputed every
        STATS_EVERY_BLOCKS blocks: a history of HISTORY_S moves little in a few blocks,
        and its median and MAD at every block were most of the level test's cost."""
        cached = self._stats.get(c)
        if cached is None or self.blocks - cached[0] >= STATS_EVERY_BLOCKS:
            h = np.asarray(self._ratio[c])
            centre = float(np.median(h))
            cached = (self.blocks, centre, float(robust_sigma(h, centre)))
            self._stats[c] = cached
        return cached[1], cached[2]

    def _lines(self) -> dict[int, float]:
        """Channel -> frequency (Hz) of a line it holds alone (hum) over the last
        HUM_SPAN_S: in the caller's cross-spectra, or in FFTs of the ring (module
        docstring)."""
        if self.n < 2:
            return {}
        if not self._own:
            acc = self._spectra
            # not own: the caller's accumulator, whose segments fit the span
            assert acc is not None and self._hum_span is not None
            stop = acc.n_segments
            if stop - acc.oldest_available() < self._hum_span:
                return {}
            start, f = stop - self._hum_span, acc.freqs_hz
            # the auto-spectra of every line, the cross-spectra only at a candidate's
            # lines (all of them made a whole window's 21 products per line)
            return self._hum_lines(acc.auto_spectra(start, stop, range(self.n)), f,
                                   lambda c, ks: acc.spectra(
                                       start, stop, (f[ks.start], f[ks.stop - 1])
                                   ).entries([c], range(self.n))[:, 0, :])
        if self._ring_fill < len(self._ring):
            return {}
        data = np.roll(self._ring, -self._ring_pos, axis=0)
        nper = 2 ** int(math.floor(math.log2(max(64, len(data) / 5))))
        step = nper // 2
        n_seg = (len(data) - nper) // step + 1
        if n_seg < HUM_MIN_AVERAGES:
            return {}
        w = np.hanning(nper)
        segs = np.stack([data[k * step:k * step + nper] for k in range(n_seg)])
        segs = (segs - segs.mean(axis=1, keepdims=True)) * w[None, :, None]
        X = np.fft.rfft(segs, axis=1)                       # (seg, bins, channels)
        P = np.sum(X.real ** 2 + X.imag ** 2, axis=0)       # (bins, channels), summed
        return self._hum_lines(P, np.arange(P.shape[0]) * self.fs / nper,
                               lambda c, ks: np.einsum('sk,skj->kj', X[:, ks, c],
                                                       np.conj(X[:, ks, :])))

    def _hum_lines(self, P: np.ndarray, freqs_hz: np.ndarray,
                   cross: Callable[[int, slice], np.ndarray]) -> dict[int, float]:
        """The line search on power spectra ``P`` (bins, channels) at ``freqs_hz`` (Hz);
        ``cross(c, bins)``: the cross-spectra of channel c with every channel there."""
        nb = P.shape[0]
        half = LINE_NEIGHBOURS
        # the geometric mean of the neighbours LINE_NEIGHBOURS each side (the bin and its
        # two next ones left out: a line between bins spreads over them); a mean of logs,
        # from cumulative sums along the bins, all channels at once: one other line nearby
        # barely moves it
        lg = np.log(np.maximum(P, np.finfo(float).tiny))
        cs = np.concatenate([np.zeros((1, self.n)),
                             np.cumsum(np.pad(lg, ((half, half), (0, 0)), mode='edge'), axis=0)])
        k = np.arange(nb)
        around = (cs[k + 2 * half + 1] - cs[k]) - (cs[k + half + 2] - cs[k + half - 1])
        ratio = np.exp(lg - around / (2 * half - 2))
        ratio[:3] = 0.0
        ratio[nb - 3:] = 0.0
        found: dict[int, float] = {}
        for c in range(self.n):
            if not np.any(P[:, c] > 0):
                continue
            r = ratio[:, c]
            lines = np.flatnonzero(r >= LINE_RATIO)
            for k in lines[np.argsort(-r[lines])][:5]:
                ks = slice(k - 1, k + 2)
                # a line another channel shows too (LINE_RATIO_ELSEWHERE) is the
                # machine's or the structure's, not one cable's: a forcing sine near a
                # mode can be incoherent between channels at this resolution
                if np.any(np.delete(ratio[ks], c, axis=1) >= LINE_RATIO_ELSEWHERE):
                    continue
                # coherence with every other channel at the line and its neighbour bins
                g_cj = np.abs(cross(c, ks)) ** 2
                g = P[ks, c][:, None] * P[ks, :]
                with np.errstate(divide='ignore', invalid='ignore'):
                    coh = np.where(g > 0, g_cj / g, 0.0)
                coh[:, c] = 0.0
                if float(np.max(coh)) < HUM_MAX_COHERENCE:
                    found[c] = float(freqs_hz[k])
                    break
        return found


def health_strip(health: Sequence[tuple[float, Sequence[str], Mapping[str, str]]]
                 ) -> tuple[np.ndarray, list[str], np.ndarray]:
    """A channel-health strip's data, the same for the report image and the text summary.

    Parameters
    ----------
    health : [(t_s, channel names, {name: fault kind}), ...] in time order, one entry per
        status or window; a channel absent from the dict is healthy then.

    Returns
    -------
    (time edges (n + 1,) s, channel names in order of appearance, (channels, n) int
    codes into HEALTH_STATES). Entry j holds from its time to the next one's (the last
    for the median spacing).
    """
    names = list(dict.fromkeys(c for _, chans, faults in health
                               for c in list(chans) + list(faults)))
    t = np.array([e[0] for e in health], dtype=float)
    step = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    edges = np.append(t, t[-1] + step) if len(t) else t
    codes = np.zeros((len(names), len(health)), dtype=int)
    for j, (_, _, faults) in enumerate(health):
        for name, kind in faults.items():
            codes[names.index(name), j] = HEALTH_STATES.index(kind)
    return edges, names, codes


def strip_lines(health: Sequence[tuple[float, Sequence[str], Mapping[str, str]]],
                width: int = 60) -> list[str]:
    """The channel-health strip as text: one line per channel, ``width`` columns over
    the span (equal times), each column the state that held longest in it (a fault wins
    a tie), then a legend line. ``health`` as for :func:`health_strip`; [] if no channel."""
    edges, names, codes = health_strip(health)
    if not names:
        return []
    cols = np.linspace(edges[0], edges[-1], width + 1)
    # (columns, entries) time each entry holds inside each column
    held = np.clip(np.minimum(cols[1:, None], edges[None, 1:])
                   - np.maximum(cols[:-1, None], edges[None, :-1]), 0.0, None)
    chars = np.array(list(STRIP_CHARS.values()))
    onehot = codes[:, :, None] == np.arange(len(HEALTH_STATES))   # (ch, entries, states)
    pad = max(len(c) for c in names)
    lines = []
    for name, states in zip(names, onehot):
        score = held @ states                                      # (columns, states)
        fault = 1 + np.argmax(score[:, 1:], axis=1)
        pick = np.where(score[:, 0] > score[np.arange(width), fault], 0, fault)
        lines.append(f'  {name:>{pad}} |{"".join(chars[pick])}|')
    lines.append(f'  {"":>{pad}}  (from {edges[0]:.0f} to {edges[-1]:.0f} s) '
                 + ', '.join(f'{c} {k}' for k, c in STRIP_CHARS.items()))
    return lines
