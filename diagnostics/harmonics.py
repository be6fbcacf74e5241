"""Harmonics are not modes: tell a machine's periodic lines from structural modes.

A rotating machine adds lines (shaft orders, a gear's mesh frequency) to the response;
an output-only or input–output fit returns them as poles, undamped and stable at every
model order, and a tracker would take the strongest line for a mode. The recogniser
looks at every prominent peak of the window's spectrum and at every identified mode and
decides, from evidence the stored cross-spectra hold (no ROS, no raw samples):

1. **Envelope statistics of the peak line** (Brincker, Andersen & Møller 2000, "An
   indicator for separation of structural and harmonic modes in output-only modal
   testing": the amplitude of a sine band-passed around its peak is bimodal, kurtosis
   1.5; a random modal response is Gaussian, kurtosis 3). A Welch segment's power P at
   the peak line is the squared envelope there, and for x = A cos φ the kurtosis is
   1.5·E[A⁴]/E[A²]², so ``kurtosis = 1.5·⟨P²⟩/⟨P⟩²`` over the segments. Its
   deterministic share ``a² = 2 − ⟨P²⟩/⟨P⟩²`` (the Rician moment estimator: a line of
   power S over Gaussian power N gives ⟨P²⟩ = 2⟨P⟩² − S², so a² = (S/(S+N))²) is 0 for
   a Gaussian line and 1 for a clean sine.
   Threshold: a² above the 1e-3 upper quantile of its Gaussian-null distribution for
   the effective number of segments (``null_share_threshold``, by simulation), and at
   least SHARE_MIN = 0.8 (kurtosis below 1.8, nearer a sine's 1.5 than a random line's
   3): the line must be mostly deterministic. The floor is there because the segment
   powers of a lightly damped mode are correlated beyond the lag-one model below, and
   because a strong sine's window leakage (a boxcar segment's side lobes fall only as
   1/Δf²) lends a neighbouring mode a deterministic part (figures in
   docs/ARCHITECTURE.md §6). The effective
   number is the segments' count times (1 − r₁)/(1 + r₁), r₁ the lag-one correlation
   of P: a lightly damped mode's envelope changes slowly (decay time 1/(ζω) longer than
   a segment), its segments look alike, and without this correction a 0.5 %-damped mode
   would pass for a sine. Segments are pooled over ``memory_segments`` (the monitor's
   ``harmonic_memory_windows`` long windows) with exponential forgetting: the test
   sharpens as the line lasts.
2. **Known orders** (``orders_hz``, optional: shaft or mesh frequencies and their
   multiples, as a speed sensor would give them): a peak within one spectral line or
   0.5 % of a known order is tested at α = 0.05 instead of 1e-3 and a floor of
   SHARE_MIN_KNOWN = 0.4 (the prior says a line is expected there).
3. **Damping of the pole**: an identified mode within 1.5 spectral lines of a line
   called harmonic is that line's pole when its damping ratio is below
   ``POLE_DAMPING_MAX`` (0.3 %): SSI and LSCF put a sine's pole at ζ ≈ 0 (only the lag
   taper or the window's leakage damp it), while a structural mode beside the line
   keeps its own damping and stays a mode.

A line narrower than the window's resolution allows cannot be told from a lightly
damped mode by its width alone (a 0.5 %-damped 8 Hz mode is 0.08 Hz wide, below a line
of a 5 s segment), so the width is not a test here.
"""
import functools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.ndimage import median_filter

from cm_base.arrays import FloatArray, IntArray
from diagnostics.frf import CrossSpectra, CrossSpectrumAccumulator
from diagnostics.modal_id import Mode

ALPHA = 1e-3                # false harmonic calls per random-mode line and window
ALPHA_KNOWN = 0.05          # at a known order
SHARE_MIN = 0.8             # and at least this deterministic share (kurtosis < 1.8)
SHARE_MIN_KNOWN = 0.4       # at a known order (kurtosis < 2.4)
POLE_DAMPING_MAX = 0.003    # a pole below this, at a harmonic line, is the line's own
PROMINENCE = 4.0            # a candidate peak stands this far above its neighbourhood
MAX_CANDIDATES = 8          # strongest peaks tested per window
MIN_SEGMENTS = 8            # below this the moments say nothing
NULL_MAX_SEGMENTS = 16      # null quantile simulated up to this many segments
# A sine's window leaks into side lobes that are deterministic too (a boxcar segment's
# first is -13 dB, 1.5 resolution lines off): a peak within LEAK_LINES resolution lines of
# a stronger harmonic and below LEAK_POWER of its power is taken for its leakage.
LEAK_LINES = 10
LEAK_POWER = 0.1


@dataclass
class Harmonic:
    """A periodic line found in the responses.

    Frequency (Hz), RMS amplitude (units of the samples, the response where it is
    largest), envelope kurtosis and deterministic share a² of the test, and the known
    order it matches (or None).
    """

    freq_hz: float
    amplitude: float
    kurtosis: float
    share: float
    order_hz: float | None = None
    kind: str = 'harmonic'

    def as_row(self) -> dict[str, Any]:
        """Status / JSON row: kind, frequency_hz, amplitude, kurtosis, share."""
        return dict(kind=self.kind, frequency_hz=float(self.freq_hz),
                    amplitude=float(self.amplitude), kurtosis=float(self.kurtosis),
                    share=float(self.share),
                    order_hz=None if self.order_hz is None else float(self.order_hz))


def harmonic_words(harmonics: Sequence[Harmonic]) -> str:
    """Write the harmonic lines in words for a status message ('' when none)."""
    if not harmonics:
        return ''
    return 'harmonic(s) at ' + ', '.join(f'{h.freq_hz:.2f} Hz' for h in harmonics) + \
        ' (not modes)'


def null_share_threshold(n_eff: int, alpha: float = ALPHA) -> float:
    """Return the upper ``alpha`` quantile of a² = 2 − ⟨P²⟩/⟨P⟩² of a Gaussian line.

    For ``n_eff`` independent segment powers of a Gaussian line (P exponential), by simulation (fixed seed, 20000 draws:
    the quantile of a non-normal statistic at small n, which no closed form gives).
    ``n_eff`` is capped at NULL_MAX_SEGMENTS: the quantile falls with n, so the cap only
    raises it, and beyond it the SHARE_MIN floor is the stricter test at α = 1e-3.
    """
    q: float = _null_share_threshold(int(min(max(2, n_eff), NULL_MAX_SEGMENTS)), float(alpha))
    return q


@functools.lru_cache(maxsize=64)
def _null_share_threshold(n: int, alpha: float) -> float:
    return float(np.quantile(_null_shares()[n - 1], 1.0 - alpha))


@functools.lru_cache(maxsize=1)
def _null_shares() -> FloatArray:
    # one simulation for every n and α: the statistic of n powers from the first n of the
    # same draws (a draw per n cost a fresh process ~30 ms each, and a fleet's first
    # harmonic tests meet a dozen n at once); rows of draws, so that the running sums
    # over n are vector operations
    p = np.random.default_rng(12345).exponential(size=(20000, NULL_MAX_SEGMENTS)).T.copy()
    s1 = np.cumsum(p, axis=0)
    s2 = np.cumsum(np.square(p, out=p), axis=0)
    # 2 − (s2/n)/(s1/n)² = 2 − n·s2/s1², in place (fresh pages were most of its cost)
    s2 *= np.arange(1, NULL_MAX_SEGMENTS + 1)[:, None]
    s2 /= np.square(s1, out=s1)
    out: FloatArray = np.subtract(2.0, s2, out=s2)
    return out


def envelope_statistics(s1: FloatArray, s2: FloatArray, sd: FloatArray, w: float, w2: float,
                        wp: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Return (kurtosis, share a², effective segments) from weighted sums of segment powers.

    Of the powers P (Σw·P, Σw·P², Σw·(P_k − P_{k−1})² over consecutive pairs, Σw, Σw², Σw over the
    pairs); arrays of any shape. r₁ from the mean squared step, E[(P_k − P_{k−1})²] =
    2·var·(1 − r₁): unlike the lag product it does not subtract two near-equal means when
    the powers hardly vary (a clean sine).
    """
    with np.errstate(invalid='ignore', divide='ignore'):
        m1, m2 = s1 / w, s2 / w
        ratio = m2 / (m1 * m1)
        var = m2 - m1 * m1
        r1 = np.clip(np.where((var > 0) & (wp > 0), 1.0 - sd / max(wp, 1e-300) / (2.0 * var),
                              1.0), 0.0, 0.98)
        n_eff = (w * w / w2) * (1.0 - r1) / (1.0 + r1)
    return 1.5 * ratio, 2.0 - ratio, n_eff


class HarmonicRecogniser:
    """Pools the segment powers of every line of the band and names the harmonics.

    ``freqs_hz``: the accumulator's lines (Hz); ``band_hz``: (lo, hi) analysed;
    ``memory_segments``: forgetting time of the pooled moments (segments);
    ``orders_hz``: known harmonic frequencies (Hz), optional; ``resolution_hz``: the
    segment's resolution fs/segment (Hz; default one line: no zero padding).
    """

    def __init__(self, freqs_hz: ArrayLike, band_hz: Sequence[float], memory_segments: float,
                 orders_hz: Iterable[float] | None = None,
                 resolution_hz: float | None = None) -> None:
        self.freqs_hz = np.asarray(freqs_hz, float)
        self.band = np.flatnonzero((self.freqs_hz >= band_hz[0]) & (self.freqs_hz <= band_hz[1]))
        self.df_hz = float(self.freqs_hz[1] - self.freqs_hz[0]) if len(self.freqs_hz) > 1 \
            else 1.0
        self.resolution_hz = self.df_hz if resolution_hz is None else float(resolution_hz)
        self.keep = float(np.exp(-1.0 / max(1.0, memory_segments)))
        self.orders_hz = sorted(float(f) for f in (orders_hz or []) if f > 0)
        self.reset()

    def reset(self) -> None:
        """Forget the pooled moments (a new layout or a fresh stream of other data)."""
        self._sums: Any = None   # (3, lines) pooled Σw·P, Σw·P², Σw·ΔP²
        self._w = self._w2 = self._wp = 0.0     # weights: segments, squared, pairs
        self._last: Any = None
        self._fed = 0          # accumulator segments already taken

    def feed(self, acc: CrossSpectrumAccumulator, outs: Sequence[int]) -> None:
        """Take the segments ``acc`` completed since the last call.

        Their power at each band line, averaged over the response channels ``outs``
        (each in units of its own mean, so one loud channel does not hide the others).
        """
        n = acc.n_segments
        if n < self._fed:            # the accumulator restarted
            self._fed, self._last = 0, None
        start = max(self._fed, acc.oldest_available())
        self._fed = n
        if n - start < 1:
            return
        p = acc.segment_powers(start, n, outs, self._lines())   # (segments, lines, channels)
        scale = np.mean(p, axis=(0, 1))
        scale[scale <= 0] = 1.0
        p = np.mean(p / scale, axis=2)  # a mean: the same scale when a channel is set aside
        if self._sums is None:
            self._sums = np.zeros((3, len(self.band)))
        s = self._sums
        for row in p:
            s *= self.keep
            self._w, self._w2 = self._w * self.keep + 1.0, self._w2 * self.keep ** 2 + 1.0
            self._wp *= self.keep
            s[0] += row
            s[1] += row * row
            if self._last is not None:      # consecutive pairs (r1): not across a restart
                s[2] += (row - self._last) ** 2
                self._wp += 1.0
            self._last = row

    def recognise(self, spectra: CrossSpectra, outs: Sequence[int]) -> list[Harmonic]:
        """Return the harmonics among the prominent peaks of ``spectra`` in the band.

        ``spectra``: the long window's CrossSpectra; a list of Harmonic, by frequency.
        """
        if self._sums is None or self._w * self._w / self._w2 < MIN_SEGMENTS:
            return []
        # the band's lines are contiguous: a slice, not an index array (one copy less)
        auto = np.real(spectra.auto(outs, self._lines()))            # (lines, channels)
        scale = np.mean(auto, axis=0)
        scale[scale <= 0] = 1.0
        total = np.sum(auto / scale, axis=1)
        cands = self._candidates(total)
        if not len(cands):
            return []
        kurt, share, n_eff = envelope_statistics(self._sums[0, cands], self._sums[1, cands],
                                                 self._sums[2, cands], self._w, self._w2,
                                                 self._wp)
        out: list[Harmonic] = []
        taken: list[int] = []
        for j in np.argsort(-total[cands], kind='stable'):
            k = cands[j]
            if any(abs(k - kh) * self.df_hz <= LEAK_LINES * self.resolution_hz
                   and total[k] < LEAK_POWER * total[kh] for kh in taken):
                continue     # a side lobe of a stronger harmonic's window (deterministic too)
            f = float(self.freqs_hz[self.band[k]])
            order = self._known(f)
            alpha = ALPHA if order is None else ALPHA_KNOWN
            least = SHARE_MIN if order is None else SHARE_MIN_KNOWN
            if not (np.isfinite(share[j]) and n_eff[j] >= 2
                    and share[j] > max(least, null_share_threshold(int(n_eff[j]), alpha))):
                continue
            # RMS of the line: power over the lines of the peak's main lobe (±2 lines)
            lobe = slice(max(0, k - 2), min(len(total), k + 3))
            rms = float(np.sqrt(np.max(np.sum(auto[lobe], axis=0)) * self.df_hz))
            out.append(Harmonic(self._refine(total, k), rms, float(kurt[j]), float(share[j]),
                                order))
            taken.append(k)
        return sorted(out, key=lambda h: h.freq_hz)

    def _lines(self) -> slice:
        """Return the band's lines (contiguous) as a slice of the accumulator's."""
        return slice(int(self.band[0]), int(self.band[-1]) + 1) if len(self.band) else \
            slice(0, 0)

    def _candidates(self, total: FloatArray) -> IntArray:
        """Return the band line indices of local maxima.

        Those standing PROMINENCE above the median of ±10 lines, the MAX_CANDIDATES
        strongest, and the lines of known orders.
        """
        if len(total) < 5:
            return np.zeros(0, int)
        peak = np.flatnonzero((total[1:-1] > total[:-2]) & (total[1:-1] >= total[2:])) + 1
        ref = median_filter(total, size=21, mode='nearest')
        peak = peak[total[peak] >= PROMINENCE * ref[peak]]
        keep = [int(k) for k in peak[np.argsort(-total[peak], kind='stable')][:MAX_CANDIDATES]]
        f = self.freqs_hz[self.band]
        for fo in self.orders_hz:
            if f[0] <= fo <= f[-1]:
                k = int(np.argmin(np.abs(f - fo)))
                lo, hi = max(0, k - 1), min(len(f), k + 2)
                k = lo + int(np.argmax(total[lo:hi]))
                if k not in keep:
                    keep.append(k)
        return np.array(sorted(keep), int)

    def _refine(self, total: FloatArray, k: int) -> float:
        """Return the peak frequency (Hz) by a parabola through the log power of three lines."""
        f = float(self.freqs_hz[self.band[k]])
        if 0 < k < len(total) - 1 and np.all(total[k - 1:k + 2] > 0):
            a, b, c = np.log(total[k - 1:k + 2])
            den = a - 2 * b + c
            if den < 0:
                f += 0.5 * (a - c) / den * self.df_hz
        return f

    def _known(self, freq_hz: float) -> float | None:
        """Return the known order within one line or 0.5 % of ``freq_hz``, else None."""
        for fo in self.orders_hz:
            if abs(fo - freq_hz) <= max(self.df_hz, 0.005 * fo):
                return fo
        return None

    def split(self, modes: Iterable[Mode],
              harmonics: Sequence[Harmonic]) -> tuple[list[Mode], list[Mode]]:
        """Split identified ``modes`` into (structural modes, poles of harmonics).

        A mode within one spectral line of a harmonic with damping below
        POLE_DAMPING_MAX is its pole.
        """
        keep: list[Mode] = []
        poles: list[Mode] = []
        for m in modes:
            z = m.damping_ratio if np.isfinite(m.damping_ratio) else 1.0
            if z < POLE_DAMPING_MAX and any(abs(m.freq_hz - h.freq_hz) <= 1.5 * self.df_hz
                                            for h in harmonics):
                poles.append(m)
            else:
                keep.append(m)
        return keep, poles
