"""Survey of the whole band: which modes the stream holds, tracked by the monitor or not.

The monitor's band starts at f_lo (derive_settings: 3 spectral lines of its Welch segment,
10 cycles per window), and a mode below it is never looked at. The survey looks at the
stream with segments SURVEY_SEGMENT_S long (lines about 0.1 Hz apart) over 0-0.4 fs, in
the manner of frequency domain decomposition (Brincker, Zhang & Andersen 2001, "Modal
identification of output-only systems using frequency domain decomposition"): the
singular values of the responses' cross-spectral density matrix, accumulated over the
whole stream, line by line (above RELATIVE_LINES lines, in groups of lines). A peak of the first singular value that stands out of its
local floor is a mode with energy (or a forced harmonic); the second singular value also
peaking there means the channels see two shapes: a close pair.

``coverage`` compares the peaks with a monitor's band and says, per peak left out, why
and what window would track it (derive_settings' own rule).
"""
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import fft as sp_fft
from scipy import signal

from diagnostics.settings import derive_settings

SURVEY_SEGMENT_S = 10.0    # segment length (s): lines 0.1 Hz apart, peaks from 0.3 Hz
SURVEY_MAX_NPERSEG = 1 << 15   # bounds memory: lines below 0.4 fs x channels^2
SURVEY_SEGMENTS = 3        # segments (50 % overlap: 2 segment lengths) before a verdict
PROMINENCE_DB = 10.0       # a peak stands this far above the median of its neighbourhood
FLOOR_LINES = 21           # that neighbourhood: f/2 to 2f (a resonance's bandwidth grows
#                            with f), at least this many lines
RIPPLE_DB = 8.0            # a peak rises this far above the valleys to its neighbours
MIN_LINES = 3              # a peak needs lines on both sides (as derive_settings' f_lo)
COVER_MARGIN = 1.2         # a mode is tracked when the band starts at or below f / this
COVER_CYCLES = 40.0        # and the window holds this many of its cycles: the rule's 10
#                            identify it now and then, not in most windows (a 0.9 Hz mode
#                            at 100 Hz: in the baseline with 45 s windows, not with 30 s)
RELATIVE_LINES = 200       # above this many lines, lines are averaged in groups about
#                            f/RELATIVE_LINES wide (0.5 %: modes 2 % apart stay apart; an
#                            SVD per line at 5 kHz cost 0.1 s a pick, per group a tenth,
#                            and the sums hold 1/13 of the lines there)
REPICK_GROWTH = 1.25       # after the verdict, peaks picked again at this growth of data
THIN_AFTER_SEGMENTS = 12   # from this many segments on (the verdict long given: about
THIN_EVERY = 4             # 72 s at 5 kHz), one segment of this many is transformed: the
#                            survey then costs a fleet's monitors a quarter as much
WINDOW_STEP_S = 0.5        # resolution of the window a peak needs (s)


@dataclass
class SurveyPeak:
    """A peak of the first singular value.

    ``freq_hz`` (Hz, its line's or group's mean), ``prominence_db`` (dB above the local
    median floor) and ``close_pair`` (the second singular value peaks there too: two
    shapes).
    """

    freq_hz: float
    prominence_db: float
    close_pair: bool


class SpectralSurvey:
    """Accumulates the cross-spectral density matrix of ``n_channels`` responses, picks its peaks.

    The matrix is averaged over the stream (Hann segments, 50 % overlap).

    Parameters
    ----------
    n_channels : number of response columns fed to ``add``.
    sample_rate_hz : the stream's rate (Hz).
    segment_s : segment length (s), rounded to the nearest power of two samples (at most
        SURVEY_MAX_NPERSEG).
    """

    def __init__(self, n_channels: int, sample_rate_hz: float,
                 segment_s: float = SURVEY_SEGMENT_S) -> None:
        self.sample_rate_hz = fs = float(sample_rate_hz)
        self.n_channels = int(n_channels)
        want = max(64.0, fs * float(segment_s))
        self.nperseg = int(min(SURVEY_MAX_NPERSEG, 2 ** int(np.round(np.log2(want)))))
        self.step = self.nperseg // 2
        freqs = np.fft.rfftfreq(self.nperseg, 1.0 / fs)
        self.n_bins = int(np.searchsorted(freqs, 0.4 * fs, side='right'))
        self.freqs_hz = freqs[:self.n_bins]
        starts = [0]
        while starts[-1] < self.n_bins:
            starts.append(starts[-1] + max(1, starts[-1] // RELATIVE_LINES))
        self._starts = np.array(starts[:-1])
        self._counts = np.diff(np.append(self._starts, self.n_bins))
        # a group's frequency: its mean line (Hz)
        self.group_freqs_hz = np.add.reduceat(self.freqs_hz, self._starts) / self._counts
        self.window = signal.get_window('hann', self.nperseg)
        # summed over the segments and over each group's lines (the memory a fleet of
        # monitors pays: groups, not lines)
        self.G = np.zeros((len(self._starts), self.n_channels, self.n_channels), np.complex64)
        self.n_segments = 0
        self._peaks: tuple[int, list[SurveyPeak]] = (0, [])     # (segments, peaks picked from them)
        self.skipped_segments = 0     # non-finite or overflowing segments, left out
        self._pending: list[np.ndarray] = []   # blocks not yet in a segment (joined once one is whole:
        self._n_pending = 0        # a node's 0.02 s blocks would recopy the rest each time)
        self._skip = 0             # samples still to pass over between thinned segments

    @property
    def ready(self) -> bool:
        """Enough segments for a verdict (SURVEY_SEGMENTS)."""
        return self.n_segments >= SURVEY_SEGMENTS

    @property
    def lowest_hz(self) -> float:
        """The lowest frequency a peak can be judged at (Hz): MIN_LINES lines."""
        return MIN_LINES * self.sample_rate_hz / self.nperseg

    def add(self, block: np.ndarray) -> None:
        """Append samples (n, n_channels), continuous with the previous ones."""
        block = np.asarray(block, float)
        if self._skip:             # the span between thinned segments
            k = min(self._skip, len(block))
            self._skip -= k
            block = block[k:]
            if not len(block):
                return
        self._pending.append(block)
        self._n_pending += len(block)
        if self._n_pending < self.nperseg:
            return
        data = np.concatenate(self._pending)
        pos = 0
        while len(data) - pos >= self.nperseg:
            seg = data[pos:pos + self.nperseg]
            # after the verdict, segments no longer overlap: half the FFTs for a sixth
            # fewer effective averages (Hann segments at 50 % overlap are correlated);
            # from THIN_AFTER_SEGMENTS on, one segment of THIN_EVERY is transformed
            pos += self.step if not self.ready else self.nperseg * (
                THIN_EVERY if self.n_segments >= THIN_AFTER_SEGMENTS else 1)
            with np.errstate(all='ignore'):
                # channels as rows (an FFT along contiguous samples took half the time),
                # in single precision after the mean is removed: the sums are kept in
                # complex64 anyway, and a fleet's monitors each pay this FFT and the
                # products at every segment (the taper in double, written as float32)
                rows = np.ascontiguousarray(seg.T)
                rows -= rows.mean(axis=1, keepdims=True)
                taper = np.multiply(rows, self.window, out=np.empty(rows.shape, np.float32),
                                    casting='same_kind')
                X = sp_fft.rfft(taper, axis=1)[:, :self.n_bins]
                # the largest product is a channel's own power: |x| ~ 1e300 (or inf,
                # NaN) would poison the sum, so such a segment is left out before any
                peak = float(np.max(X.real ** 2 + X.imag ** 2))
            if not np.isfinite(peak) or peak > 1e30:
                self.skipped_segments += 1
                continue
            # the matrix is Hermitian: one row of the upper triangle at a time (X_i times
            # conj X_j, j >= i), summed over each group's lines, and mirrored below
            Xc = np.conj(X)
            for i in range(self.n_channels):
                part = np.add.reduceat(X[i] * Xc[i:], self._starts, axis=1).T
                self.G[:, i, i:] += part
                self.G[:, i + 1:, i] += np.conj(part[:, 1:])
            self.n_segments += 1
        if pos > len(data):        # thinned: the rest of the skipped span is still to come
            self._pending, self._n_pending = [], 0
            self._skip = pos - len(data)
            return
        self._pending = [data[pos:]]
        self._n_pending = len(data) - pos

    def drop_pending(self) -> None:
        """Note a gap: the partial segment is dropped, the accumulated spectra are kept."""
        self._pending, self._n_pending, self._skip = [], 0, 0

    def singular_values(self) -> np.ndarray:
        """Return the singular values of the channel-normalised CSD matrix, largest first.

        The matrix is averaged over each group of lines (``group_freqs_hz``), each channel
        scaled to unit total power (units differ).

        Returns
        -------
        ndarray, shape (groups, n_channels)
            Singular values (dimensionless) per group of lines.
        """
        G = self.G.astype(np.complex128)
        power = np.real(np.einsum('fii->i', G))
        scale = 1.0 / np.sqrt(np.where(power > 0, power, 1.0))
        G = G * scale[None, :, None] * scale[None, None, :]
        sv: np.ndarray = np.clip(np.linalg.eigvalsh(G)[:, ::-1], 0.0, None)
        return sv

    def peaks(self) -> list[SurveyPeak]:
        """Return the SurveyPeaks, lowest first ([] before any segment).

        They are picked again at each new segment up to the verdict, then once the
        segments grew by REPICK_GROWTH.
        """
        n, last = self.n_segments, self._peaks[0]
        if n != last and (n <= SURVEY_SEGMENTS or n >= REPICK_GROWTH * last):
            self._peaks = (self.n_segments, self._pick() if self.n_segments else [])
        return list(self._peaks[1])

    def _pick(self) -> list[SurveyPeak]:
        s = self.singular_values()
        gf = self.group_freqs_hz
        tiny = 1e-30 + 1e-12 * float(np.max(s[:, 0]))
        db = 10.0 * np.log10(s + tiny)

        def prominent(col: int) -> dict[int, float]:
            out: dict[int, float] = {}
            # topographic prominence first: the estimator's ripple on a resonance's top
            # (a few dB with few segments) makes local maxima that are not peaks
            for k in signal.find_peaks(db[:, col], prominence=RIPPLE_DB)[0]:
                lo = max(0, min(int(np.searchsorted(gf, gf[k] / 2)), k - FLOOR_LINES // 2))
                hi = max(int(np.searchsorted(gf, 2 * gf[k], side='right')),
                         k + FLOOR_LINES // 2 + 1)
                height = float(db[k, col] - np.median(db[lo:hi, col]))
                if height >= PROMINENCE_DB:
                    out[int(k)] = height
            return out
        first = prominent(0)
        second = prominent(1) if s.shape[1] > 1 else {}
        out: list[SurveyPeak] = []
        for k in sorted(first):
            if k < MIN_LINES:
                continue
            pair = any(abs(j - k) <= 1 for j in second)
            out.append(SurveyPeak(float(gf[k]), first[k], pair))
        return out


@dataclass
class CoverageGap:
    """A surveyed peak the monitor does not track.

    ``peak``; ``excluded`` (the user's band leaves it out on purpose: said, at OK);
    ``window_needed_s`` (s, the shortest window whose derived band tracks it; nan when
    none within the cap or the band is given); ``message`` in words.
    """

    peak: SurveyPeak
    excluded: bool
    window_needed_s: float
    message: str

    def as_dict(self) -> dict[str, Any]:
        """For ``cm_sim analyze --json`` (nan as None)."""
        w = self.window_needed_s
        return {'freq_hz': self.peak.freq_hz, 'prominence_db': self.peak.prominence_db,
                'close_pair': self.peak.close_pair, 'excluded': self.excluded,
                'window_needed_s': None if not np.isfinite(w) else float(w),
                'message': self.message}


def window_needed_s(freq_hz: float, sample_rate_hz: float, n_responses: int,
                    method: str = 'ssi', overlap: float = 0.5, given: dict[str, Any] | None = None,
                    cap_s: float = 120.0) -> float:
    """Return the shortest window (s) whose derived band tracks a mode at ``freq_hz`` (Hz).

    The window is a multiple of WINDOW_STEP_S, at most ``cap_s``; its band, derived by
    settings.derive_settings (3 lines of its segment, 10 cycles per window), starts at or
    below ``freq_hz`` / COVER_MARGIN and it holds COVER_CYCLES cycles of it; nan when no
    window up to ``cap_s`` does (e.g. ``given`` fixes nperseg).
    """
    given = {k: v for k, v in (given or {}).items() if k != 'band_hz'}
    w = WINDOW_STEP_S * np.ceil(COVER_CYCLES / freq_hz / WINDOW_STEP_S)
    while w <= cap_s + 1e-9:
        values, _ = derive_settings(sample_rate_hz, w, n_responses, method, overlap, given)
        if values['band_hz'][0] <= freq_hz / COVER_MARGIN:
            return float(w)
        w += WINDOW_STEP_S
    return float('nan')


def coverage(peaks: list[SurveyPeak], band_hz: tuple[float, float], band_given: bool,
             window_s: float, needed: Callable[[float], float]) -> list[CoverageGap]:
    """Return the CoverageGaps of ``peaks`` against the monitor's ``band_hz`` (Hz).

    Parameters
    ----------
    peaks : SurveyPeaks.
    band_hz : (low, high) band the monitor fits (Hz).
    band_given : the user set the band: a peak outside it is excluded on purpose.
    window_s : the monitor's window (s).
    needed : callable freq_hz -> window_needed_s for this stream (nan if none).
    """
    lo, hi = band_hz
    gaps: list[CoverageGap] = []
    for p in peaks:
        f = p.freq_hz
        if lo <= f <= hi:
            continue
        pair = ' (a close pair)' if p.close_pair else ''
        head = f'mode near {f:.3g} Hz{pair}, {p.prominence_db:.0f} dB, not tracked: '
        if band_given:
            gaps.append(CoverageGap(p, True, float('nan'),
                                    head + f'outside the given band {lo:.3g}-{hi:.4g} Hz'))
            continue
        w = needed(f) if f < lo else float('nan')
        if np.isfinite(w):
            why = f'window {window_s:g} s is too short; >= {w:g} s needed'
        elif f < lo:
            why = f'below the band ({lo:.3g} Hz); no window up to the cap tracks it'
        else:
            why = f'above the band ({hi:.4g} Hz)'
        gaps.append(CoverageGap(p, False, w, head + why))
    return gaps


def coverage_words(gaps: list[CoverageGap]) -> str:
    """Return one line naming every gap ('' when none)."""
    return '; '.join(g.message for g in gaps)
