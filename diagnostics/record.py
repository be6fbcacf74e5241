"""A whole recorded stream read offline (``cm_sim analyze``): gaps are gaps.

Plain Python + numpy, no ROS. A record (a CSV or a bag's joined sample blocks) may miss
samples: rows absent (blocks lost upstream) or holding a NaN/inf. Neither is a reason to
refuse the record nor a change of rate:

* ``condition_record`` takes the sample rate from the whole record's spacing (the
  longest gap-free piece gives the step, every spacing is then a whole number of steps,
  and the rate is those steps over the record's span), drops the rows with a NaN/inf
  time or no finite used channel, and counts per channel what is missing (``Missing``);
  a NaN/inf in one channel of a row is a gap of that channel only (the monitor bridges
  it, stream.fill_channel_gaps): the other channels keep their sample;
* ``feed_record`` gives the kept rows to the monitor in blocks, as the diagnostics node
  is given them, with ``ModalMonitor.gap`` at every gap, so that per-block checks (the
  silent or constant channel) judge the same data the same way offline and live.
"""
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from diagnostics.stream import block_rate_hz, gap_free_pieces

if TYPE_CHECKING:
    from diagnostics.monitor import ModalMonitor, WindowResult


@dataclass
class Missing:
    """What a record misses, per channel.

    ``expected_samples``: samples its span holds at ``sample_rate_hz`` (Hz);
    ``rows_dropped``: rows present but with a NaN/inf time or every used channel NaN/inf
    (a NaN/inf in some channels only is a gap of those channels, the row is kept);
    ``channels``: name -> (missing samples: absent or non-finite, % of expected, gaps:
    runs of consecutive missing samples).
    """

    sample_rate_hz: float
    expected_samples: int
    rows_dropped: int
    channels: dict[str, tuple[int, float, int]] = field(default_factory=dict)

    def any(self) -> bool:
        """Tell whether any channel misses a sample."""
        return any(n for n, _, _ in self.channels.values())

    def line(self) -> str:
        """One line for stderr: the channels that miss samples, worst first."""
        worst = sorted(((n, p, g, c) for c, (n, p, g) in self.channels.items() if n),
                       key=lambda x: -x[0])
        text = ', '.join(f'{c} {n} ({p:.2f} %, {g} gap{"s" * (g != 1)})'
                         for n, p, g, c in worst)
        return (f'missing samples, analysed as gaps at {self.sample_rate_hz:.6g} Hz: {text}'
                f' of {self.expected_samples} (each a gap of its channel only); '
                f'{self.rows_dropped} row(s) without a finite time or sample dropped')

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: the rate, the counts and every channel's samples, % and gaps."""
        return {'sample_rate_hz': self.sample_rate_hz,
                'expected_samples': self.expected_samples,
                'rows_dropped': self.rows_dropped,
                'channels': {c: {'samples': n, 'percent': p, 'gaps': g}
                             for c, (n, p, g) in self.channels.items()}}


def record_rate_hz(t: np.ndarray) -> tuple[float, np.ndarray]:
    """Sample rate of a record with gaps and each sample's step index on its grid.

    Parameters
    ----------
    t : (n,) sample times (s), increasing, n >= 2.

    Returns
    -------
    (rate Hz, (n,) int64 step indices from 0). The step comes from the longest gap-free
    piece (``stream.block_rate_hz``: a span, not a median, so coarse stamps do not bias
    it); every spacing rounds to a whole number of steps (at least one), and the rate is
    their sum over the record's span: rows missing anywhere lengthen no step, as
    (n - 1) / span would (2 % of rows missing read as a 2 % lower rate).
    """
    rough = block_rate_hz(t, min_steps=1)
    steps = np.maximum(1, np.rint(np.diff(t) * rough)).astype(np.int64)
    k = np.concatenate([[0], np.cumsum(steps)])
    return float(k[-1] / (t[-1] - t[0])), k


def _gaps(present: np.ndarray, last: int) -> int:
    """Count the runs of missing indices in 0..last, ``present`` the sorted indices present."""
    if not len(present):
        return 1
    return int(np.count_nonzero(np.diff(present) > 1) + (present[0] > 0)
               + (present[-1] < last))


def condition_record(t: np.ndarray, values: np.ndarray,
                     names: list[str]) -> tuple[np.ndarray, Missing]:
    """Return the rows to analyse of a record, its rate and what it misses.

    Parameters
    ----------
    t : (n,) sample times (s); a NaN/inf time drops its row.
    values : (n, c) the used channels' samples; a NaN/inf is a gap of its channel, a
        row with no finite sample is dropped.
    names : the c channel names.

    Returns
    -------
    (keep: (n,) bool rows to analyse, Missing). ValueError if fewer than two rows have
    a finite time or the finite times do not increase.
    """
    timed = np.isfinite(t)
    tt = t[timed]
    if len(tt) < 2:
        raise ValueError('fewer than two samples with a finite time')
    if np.any(np.diff(tt) <= 0):
        raise ValueError('time column is not increasing')
    rate, k = record_rate_hz(tt)
    finite = np.isfinite(values[timed])
    expected = int(k[-1]) + 1
    channels: dict[str, tuple[int, float, int]] = {}
    for c, name in enumerate(names):
        present = k[finite[:, c]]
        n = expected - len(present)
        channels[name] = (n, 100.0 * n / expected, _gaps(present, expected - 1))
    keep = np.zeros(len(t), dtype=bool)
    keep[np.flatnonzero(timed)] = finite.any(axis=1)
    return keep, Missing(rate, expected, int(len(t) - np.count_nonzero(keep)), channels)


def dropped_before(values: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Count, per kept row, the NaN/inf samples of each channel dropped since the previous one.

    The rows counted are those dropped since the previous kept row: what sensor health
    counts as missing.

    Parameters
    ----------
    values : (n, c) the used channels' samples, as given to condition_record.
    keep : (n,) bool, condition_record's rows to analyse.

    Returns
    -------
    (kept rows, c) int counts.
    """
    bad = ~np.isfinite(values) & ~keep[:, None]
    total = np.cumsum(bad, axis=0)
    at = total[keep]
    return np.diff(np.vstack([np.zeros((1, values.shape[1]), dtype=at.dtype), at]), axis=0)


def feed_record(monitor: 'ModalMonitor', t: np.ndarray, data: np.ndarray,
                block_id: np.ndarray, missing: np.ndarray | None = None) -> list['WindowResult']:
    """Feed kept rows to ``monitor`` (a ModalMonitor) block by block, as the node is fed.

    Parameters
    ----------
    monitor : diagnostics.monitor.ModalMonitor for these columns and the record's rate.
    t : (n,) sample times (s), increasing, gaps where rows are missing.
    data : (n, channels) samples in the monitor's column order.
    block_id : (n,) a new block starts where it changes (a bag's messages; a CSV's
        rows grouped by time).
    missing : (n, channels) ``dropped_before`` counts, or None: told to the monitor with
        each block (sensor health names a channel that keeps missing samples).

    Returns
    -------
    The WindowResults of the whole record, in time order. A gap (``stream.gap_free_pieces``,
    the node's rule) also starts a block and is told to the monitor first.
    """
    gap_starts = {a for a, _ in gap_free_pieces(t)[1:]}
    cuts = sorted({0, len(t)} | gap_starts | set((np.flatnonzero(np.diff(block_id)) + 1)
                                                 .tolist()))
    results: list['WindowResult'] = []
    for a, b in zip(cuts[:-1], cuts[1:]):
        if a in gap_starts:
            monitor.gap()
        results += monitor.add(data[a:b], t[a],
                               None if missing is None else missing[a:b].sum(axis=0))
    return results
