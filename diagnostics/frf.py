"""Welch cross-spectra kept per segment, H1/H2 FRF estimates, coherence, correlations.

All channels (input first, then responses, or responses only) are cut into
Welch segments of ``nperseg`` samples with a periodic Hann window and mean
removal (as ``scipy.signal.csd``). For every complete segment the full
cross-spectral matrix ``S_ij(f) = X_i(f) conj(X_j(f))`` (one-sided density,
unit²/Hz) is stored as a running prefix sum, so the averaged spectra of any
window of recent segments cost one subtraction: sliding and restarting
windows are cheap, and each sample is transformed once.

    G_ij = 2 / (fs Σw²) · mean_k X_i,k conj(X_j,k)          (Welch density)
    H1 = G_yx / G_xx,   H2 = G_yy / G_xy,   γ² = |G_yx|² / (G_xx G_yy)

with x the input and y a response (Bendat & Piersol, Random Data, ch. 9).
"""
import functools
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.signal import get_window

from cm_base.arrays import ComplexArray, FloatArray

Bins = slice | Sequence[int] | NDArray[np.intp]   # a selection of frequency lines


@functools.lru_cache(maxsize=None)
def _triangle_index(n: int) -> tuple[NDArray[np.intp], NDArray[np.bool_]]:
    """Map element (i, j) of an n×n Hermitian matrix to its index in the packed triangle.

    The upper triangle in numpy.triu_indices order, and whether it is the conjugate of
    the stored one (below the diagonal: G_ji = conj G_ij). Read-only: shared by every
    spectra.
    """
    iu = np.triu_indices(n)
    k = np.empty((n, n), dtype=np.intp)
    k[iu] = k[iu[::-1]] = np.arange(len(iu[0]))
    lower = np.tril(np.ones((n, n), bool), -1)
    k.flags.writeable = lower.flags.writeable = False
    return k, lower


@functools.lru_cache(maxsize=16)
def _window_and_lag(window: str, nperseg: int, nfft: int) -> tuple[FloatArray, FloatArray]:
    """Return the segment's data window and its expected lag-product taper.

    The window is periodic, as scipy.signal.welch; the taper Σ w[n] w[n+τ] / Σ w²,
    zero-padded to nfft (circular wrap-around is absent when nfft ≥ 2·nperseg; small
    for lags ≪ nperseg). Made once per shape and read-only: np.correlate of a long
    window is O(n²), most of a monitor's construction, and a fleet's monitors are all
    built at their first block.
    """
    w = get_window(window, nperseg)
    lw = np.correlate(w, w, 'full')[nperseg - 1:]
    lag = np.concatenate([lw / lw[0], np.zeros(nfft - nperseg)])
    w.flags.writeable = lag.flags.writeable = False
    return w, lag


class SampleOverflowError(ValueError):
    """Finite samples whose cross-spectra overflow the sums.

    The accumulator refused them before any state changed (the caller may skip them and
    go on).
    """


class CrossSpectra:
    """Averaged one-sided cross-spectral density matrix over a window of segments.

    ``G[k, i, j] = <X_i conj(X_j)>`` at ``freqs_hz[k]`` (unit_i·unit_j/Hz).
    ``n_avg`` segments were averaged; ``nfft`` (FFT length) and ``sample_rate_hz`` describe them.
    ``G`` is either the (n_freq, n, n) matrix or ``(packed, n)``: the upper triangle
    (i <= j, numpy.triu_indices order) per line, the accumulator's form. Then the full
    matrix is formed the first time ``G`` is read; ``entries`` and ``frf`` take their
    elements from the triangle (a fit of one input's FRFs reads 16 of the 36 elements of
    6 channels, and a window's result needs no full matrix unless it is published).
    """

    _G: ComplexArray | None
    _packed: Any   # (lines, packed triangle) complex, or None once _G is given

    def __init__(self, freqs_hz: NDArray[np.floating[Any]],
                 G: ComplexArray | tuple[ComplexArray, int],
                 n_avg: int, nfft: int, sample_rate_hz: float, lag_window: FloatArray) -> None:
        self.freqs_hz = freqs_hz
        self.n_avg, self.nfft, self.sample_rate_hz = n_avg, nfft, sample_rate_hz
        self.lag_window = lag_window  # normalised linear autocorrelation of the data window
        if isinstance(G, tuple):
            self._packed, n = G
            self._G = None
        else:
            self._G = np.asarray(G)
            n = self._G.shape[1]
            self._packed = None
        self.n_channels = n
        self._k, self._lower = _triangle_index(n)

    @property
    def G(self) -> ComplexArray:
        """The full matrix, shape (n_freq, n, n), formed on first use."""
        if self._G is None:
            p = self._packed
            both = np.concatenate([p, np.conj(p)], axis=1)
            flat = np.where(self._lower, self._k + p.shape[1], self._k).ravel()
            self._G = np.take(both, flat, axis=1).reshape(len(p), self.n_channels,
                                                          self.n_channels)
        return self._G

    def entries(self, rows: Iterable[int], cols: Iterable[int],
                bins: Bins = slice(None)) -> ComplexArray:
        """Return G[bins][:, rows][:, :, cols], shape (n_bins, len(rows), len(cols)).

        From the packed triangle when the full matrix was not formed.
        """
        rows, cols = list(rows), list(cols)
        if self._G is not None:
            return self._G[bins][:, rows][:, :, cols]
        ix = np.ix_(rows, cols)
        v: ComplexArray = self._packed[bins][:, self._k[ix]]
        low = self._lower[ix]
        if low.any():
            v = np.where(low, np.conj(v), v)
        return v

    def h1(self, inp: int, outs: Sequence[int]) -> ComplexArray:
        """Return H1 = G_yx / G_xx for each response index in ``outs``: (n_freq, n_out)."""
        return self.entries(outs, [inp])[:, :, 0] / self.auto([inp])

    def h2(self, inp: int, outs: Sequence[int]) -> ComplexArray:
        """Return H2 = G_yy / G_xy: (n_freq, n_out) (biased by output noise, not input noise)."""
        gyy = self.auto(outs)
        return gyy / self.entries([inp], outs)[:, 0, :]

    def coherence(self, inp: int, outs: Sequence[int]) -> FloatArray:
        """Return the ordinary coherence γ² = |G_yx|² / (G_xx G_yy) in [0, 1]: (n_freq, n_out)."""
        gxx = self.auto([inp])
        gyy = self.auto(outs)
        with np.errstate(invalid='ignore', divide='ignore'):
            c = np.abs(self.entries(outs, [inp])[:, :, 0]) ** 2 / (gxx * gyy)
        return np.nan_to_num(c, nan=0.0)

    def auto(self, idx: Iterable[int], bins: Bins = slice(None)) -> FloatArray:
        """Return the auto-spectra G_ii (real) of channels ``idx``: (n_bins, len(idx))."""
        idx = list(idx)
        if self._G is not None:
            return np.real(self._G[bins][:, idx, idx])
        return np.real(self._packed[bins][:, self._k[idx, idx]])

    def frf(self, inps: Sequence[int], outs: Sequence[int],
            bins: Bins = slice(None)) -> tuple[NDArray[np.complexfloating[Any, Any]], FloatArray]:
        """Return the H1 FRFs of several inputs and the multiple coherences.

        H = G_yx G_xx⁻¹ (Bendat & Piersol, Random Data, ch. 7:
        the least-squares FRF matrix of a multiple-input system; with one input it is
        G_yx/G_xx), and the multiple coherence of each response on all the inputs,
        γ²_y:x = Re(H G_xy)/G_yy in [0, 1]. Returns H (n_freq, n_out, n_in) and γ²
        (n_freq, n_out) at ``bins``. Inputs that are coherent with each other make G_xx
        singular: a tiny ridge (1e-10 of its trace) keeps the solve defined there.
        """
        inps, outs = list(inps), list(outs)
        if self._G is None and not isinstance(bins, slice):
            # the lines gathered once from the triangle, not by each read below (a gather
            # copies all the packed products of its lines)
            lines = CrossSpectra(self.freqs_hz[bins], (self._packed[bins], self.n_channels),
                                 self.n_avg, self.nfft, self.sample_rate_hz, self.lag_window)
            return lines.frf(inps, outs)
        gyx = self.entries(outs, inps, bins)
        gyy = self.auto(outs, bins)
        H: NDArray[np.complexfloating[Any, Any]]
        if len(inps) == 1:
            H = gyx / self.auto(inps, bins)[:, :, None]
        else:
            gxx = self.entries(inps, inps, bins)
            ridge = 1e-10 * np.real(np.trace(gxx, axis1=1, axis2=2))[:, None, None] \
                * np.eye(len(inps))
            # H G_xx = G_yx  ⇔  G_xxᵀ Hᵀ = G_yxᵀ
            H = np.linalg.solve((gxx + ridge).transpose(0, 2, 1),
                                gyx.transpose(0, 2, 1)).transpose(0, 2, 1)
        # Re(H G_xy) with G_xy = G_yxᴴ: Σ_i H_oi conj(G_yx,oi)
        with np.errstate(invalid='ignore', divide='ignore'):
            coh = np.real(np.sum(H * np.conj(gyx), axis=2)) / gyy
        return H, np.clip(np.nan_to_num(coh, nan=0.0), 0.0, 1.0)

    def correlation(self, idx: Sequence[int], n_lags: int,
                    decimation: int) -> tuple[FloatArray, float]:
        """Return the output correlations R_ij(τ) = E[y_i(t+τ) y_j(t)] at τ = m·decimation/fs, m < n_lags.

        Inverse FFT of the band [0, fs/(2·decimation)] of G (an ideal low-pass
        before decimation), divided by the data window's lag taper so the
        Hann window does not add damping. Returns (n_lags, l, l) and the lag
        step in seconds. Requires ``nfft`` divisible by ``2·decimation``.
        """
        n_half = self.nfft // (2 * decimation)
        if self.freqs_hz[0] != 0.0:
            raise ValueError('correlations need the spectra from 0 Hz (these are a band)')
        if n_half * 2 * decimation != self.nfft or n_half >= len(self.freqs_hz):
            raise ValueError(f'decimation {decimation} does not fit nfft {self.nfft} '
                             f'and {len(self.freqs_hz)} stored bins')
        g = self.entries(idx, idx, slice(0, n_half + 1))
        r = np.fft.irfft(g, n=2 * n_half, axis=0)[:n_lags]
        taper = self.lag_window[np.arange(n_lags) * decimation]
        return r / taper[:, None, None], decimation / self.sample_rate_hz


class CrossSpectrumAccumulator:
    """Streams samples in, keeps per-segment cross-spectra as prefix sums.

    Parameters
    ----------
    n_channels : channels per sample row.
    sample_rate_hz : sampling rate fs.
    nperseg : Welch segment length (samples, even).
    overlap : fraction of a segment shared with the next (0 <= overlap < 1).
    max_frequency_hz : highest frequency kept (bins above are dropped to save work).
    max_segments : how many segments back a window may reach.
    window : 'hann' (FRF estimation, as scipy.signal.welch) or 'boxcar' (correlations:
        with ``nfft`` ≥ 2·nperseg the inverse FFT of the averaged spectra is the plain
        lag-product sum of all samples in the segments, no window taper to undo).
    nfft : FFT length (zero padding), default nperseg.
    """

    def __init__(self, n_channels: int, sample_rate_hz: float, nperseg: int = 4096,
                 overlap: float = 0.5, max_frequency_hz: float | None = None,
                 max_segments: int = 512, window: str = 'hann',
                 nfft: int | None = None) -> None:
        if nperseg < 8 or nperseg % 2:
            raise ValueError('nperseg must be an even number >= 8')
        if not 0.0 <= overlap < 1.0:
            raise ValueError('overlap must be in [0, 1)')
        nfft = int(nperseg if nfft is None else nfft)
        if nfft < nperseg or nfft % 2:
            raise ValueError('nfft must be even and >= nperseg')
        self.n_channels = int(n_channels)
        self.sample_rate_hz = float(sample_rate_hz)
        self.nperseg = int(nperseg)
        self.nfft = nfft
        self.step = max(1, int(round(nperseg * (1.0 - overlap))))
        n_full = nfft // 2 + 1
        df = self.sample_rate_hz / nfft
        self.n_bins = n_full if max_frequency_hz is None else \
            min(n_full, int(np.ceil(max_frequency_hz / df)) + 1)
        self.freqs_hz = np.arange(self.n_bins) * df
        self.window_name = window
        self.window, self.lag_window = _window_and_lag(window, nperseg, nfft)
        self._scale = 2.0 / (self.sample_rate_hz * np.sum(self.window ** 2))
        gain = np.full(self.n_bins, self._scale)
        gain[0] *= 0.5                                   # DC is not doubled
        if self.nfft // 2 < self.n_bins:
            gain[-1] *= 0.5                              # nor is Nyquist
        self._line_gain = np.sqrt(gain)
        self.max_segments = int(max_segments)
        # Cumulative sums of the upper triangle only (i <= j): the matrix is Hermitian, so
        # the ring holds n(n+1)/2 of the n² products, in single precision (half the memory
        # per monitor, e.g. in a fleet: 7.7 instead of 15.4 MB at 5 kHz with 5 channels).
        # The sums are re-based on the oldest segment a window may reach every
        # max_segments segments, so they stay within ~2·max_segments segments' worth and a
        # window's difference keeps ~1e-7·2·max_segments/n_avg relative precision, however
        # long the stream (far below a Welch estimate's own scatter, ~1/√n_avg).
        # Left uninitialised but for the zero base row: a slot is written before any
        # window reads it, and zeroing ~8 MB up front faulted every page in at once (a
        # node_host builds its 50 monitors at their first blocks: ~15 ms each, ~0.75 s of
        # backlog); unwritten, the pages come in one row a segment.
        self._iu = np.triu_indices(n_channels)
        self._cum = np.empty((self.max_segments + 1, self.n_bins, len(self._iu[0])),
                             dtype=np.complex64)
        self._cum[0] = 0.0
        self._based_at = 0           # segment count at the last re-basing
        # Stored in units of the first non-zero segment's largest product, so single
        # precision holds data of any physical unit (1e-20 m² or 1e20 Pa²) alike.
        self._unit: float | None = None
        self.n_segments = 0          # segments completed so far
        self.n_samples = 0           # samples consumed so far
        # samples of the partial segment, first _n_pending rows of _buf (appended to in
        # place: a copy of the whole partial segment at every block cost as much as its
        # products); a block too large for it goes through a temporary concatenation
        self._buf = np.empty((2 * self.nperseg + self.step, n_channels))
        self._n_pending = 0
        self._t_pending = 0.0        # time (s) of the first pending sample
        self._seg_t_end = np.zeros(self.max_segments + 1)   # last sample time per segment

    def reset(self) -> None:
        """Forget every sample and segment."""
        self.n_segments = 0
        self.n_samples = 0
        self._n_pending = 0
        self._cum[0] = 0.0
        self._based_at = 0
        self._unit = None

    def drop_pending(self) -> None:
        """Drop the partial segment (a gap in the stream).

        Completed segments stay valid (Welch averages need no contiguity between
        segments), so windows span the gap.
        """
        self._n_pending = 0

    def samples_until(self, n_more: int) -> int:
        """Count the samples still to add before ``n_more`` more segments are complete."""
        return self.nperseg + (n_more - 1) * self.step - self._n_pending

    def add(self, block: ArrayLike, t_first_s: float | None = None) -> int:
        """Append samples (n, n_channels) whose first one is at ``t_first_s`` (s).

        ``t_first_s`` defaults to right after the previous sample; returns the number of
        new segments completed.
        """
        block = np.asarray(block, dtype=np.float64)
        if block.ndim != 2 or block.shape[1] != self.n_channels:
            raise ValueError(f'block shape {block.shape}, expected (n, {self.n_channels})')
        n_old = self._n_pending
        if not n_old:
            self._t_pending = (self.n_samples / self.sample_rate_hz if t_first_s is None
                               else float(t_first_s))
        if n_old + len(block) <= len(self._buf):
            # rows past _n_pending are not state: a refused block leaves nothing behind
            self._buf[n_old:n_old + len(block)] = block
            buf = self._buf[:n_old + len(block)]
        else:
            buf = np.concatenate([self._buf[:n_old], block])
        n_new = 0 if len(buf) < self.nperseg else (len(buf) - self.nperseg) // self.step + 1
        if n_new:
            # (n_new, n_ch, nperseg), each channel's samples contiguous (a strided view
            # made the mean, the taper and the FFT several times slower; np.stack of the
            # transposed views kept them strided)
            segs = np.empty((n_new, self.n_channels, self.nperseg))
            for k in range(n_new):
                segs[k] = buf[k * self.step:k * self.step + self.nperseg].T
            segs -= segs.mean(axis=2, keepdims=True)              # detrend='constant'
            segs *= self.window
            X = np.fft.rfft(segs, n=self.nfft, axis=2)[:, :, :self.n_bins]
            # the density scale (halved at DC and Nyquist, which are not doubled) goes on
            # the spectra's lines, √ of it on X, so the 21 products come out scaled
            unit = self._unit
            if unit is None:
                X *= self._line_gain
                with np.errstate(over='ignore'):
                    peak = float(np.max(np.abs(X) ** 2))
                if not np.isfinite(peak):
                    raise SampleOverflowError('samples too large: their cross-spectra overflow')
                if peak > 0:     # all stored so far is zero: the unit may be set now
                    unit = 1.0 / peak
                    X *= np.sqrt(unit)
            else:                # one pass over X: the lines' gain and the unit together
                X *= self._line_gain * np.sqrt(unit)
            m = self.max_segments + 1
            prev = self._cum[self.n_segments % m]
            # lines first (n_new, bins, n_ch), contiguous: the products come out in the
            # sums' (bins, 21) layout with no strided pass over them. In the sums' complex64:
            # they store complex64 anyway (a product rounded to it errs as much as the sum
            # it is added to), and the (bins, 21) products then fit in cache (complex128
            # products took 1.3 ms a segment at 5 kHz, complex64 0.2 ms). One row of the
            # triangle at a time (X_i · conj X_j, j >= i: a contiguous run of the 21):
            # gathering the 21 columns by index took twice as long as the products.
            with np.errstate(over='ignore', invalid='ignore'):   # checked just below
                Xt = np.ascontiguousarray(X.transpose(0, 2, 1), dtype=np.complex64)
                Xc = np.conj(Xt)
                S = np.empty(Xt.shape[:2] + (len(self._iu[0]),), dtype=np.complex64)
                k, n_ch = 0, self.n_channels       # S: (n_new, bins, 21)
                for i in range(n_ch):
                    np.multiply(Xt[:, :, i:i + 1], Xc[:, :, i:], out=S[:, :, k:k + n_ch - i])
                    k += n_ch - i
                csum = (prev + S[0] if n_new == 1 else prev + np.cumsum(S, axis=0)).reshape(
                    n_new, *prev.shape)
            if not np.all(np.isfinite(csum)):
                # finite samples whose products overflow (|x| ~ 1e300, or ~1e19 times the
                # first segment's): refused before any state changes, so the windows
                # already summed stay valid
                raise SampleOverflowError(
                    'samples too large: their cross-spectra overflow the sums')
            self._unit = unit
            for k in range(n_new):
                j = (self.n_segments + 1 + k) % m
                self._cum[j] = csum[k]
                self._seg_t_end[j] = self._t_pending + (k * self.step + self.nperseg - 1) \
                    / self.sample_rate_hz
            self.n_segments += n_new
            if self.n_segments - self._based_at >= self.max_segments:
                # every slot minus the oldest one still reachable: differences unchanged
                self._cum -= self._cum[self.oldest_available() % m].copy()
                self._based_at = self.n_segments
        self.n_samples += len(block)
        consumed = n_new * self.step
        rest = len(buf) - consumed            # < nperseg: always fits
        self._buf[:rest] = buf[consumed:]     # (overlapping rows: numpy copies safely)
        self._n_pending = rest
        self._t_pending += consumed / self.sample_rate_hz
        return n_new

    def segment_end_s(self, index: int) -> float:
        """Return the time (s) of the last sample of segment ``index`` (0-based, still in the ring)."""
        return float(self._seg_t_end[(index + 1) % (self.max_segments + 1)])

    def oldest_available(self) -> int:
        """Return the index of the oldest segment a window may still start at."""
        return max(0, self.n_segments - self.max_segments)

    def _diagonal(self, channels: Iterable[int]) -> list[int]:
        """Return the positions of the channels' own products G_cc among the stored ones."""
        return [int(np.flatnonzero((self._iu[0] == c) & (self._iu[1] == c))[0])
                for c in channels]

    def auto_spectra(self, start: int, stop: int, channels: Iterable[int]) -> FloatArray:
        """Return the averaged auto-spectra G_cc over segments [start, stop) of ``channels``.

        Shape (bins, channels), real: the values of ``spectra(start, stop).auto(channels)``
        without forming the cross-spectra.
        """
        start = max(start, self.oldest_available())
        if stop <= start:
            raise ValueError('empty window of segments')
        m = self.max_segments + 1
        diag = self._diagonal(channels)
        scale = 1.0 / ((stop - start) * (self._unit or 1.0))  # as numpy divides spectra's
        out: FloatArray = (self._cum[stop % m][:, diag].real.astype(np.float64)
                           - self._cum[start % m][:, diag].real) * scale
        return out

    def segment_powers(self, start: int, stop: int, channels: Iterable[int],
                       lines: slice) -> FloatArray:
        """Return each segment's own auto-spectrum in [start, stop) at ``lines`` of ``channels``.

        Shape (segments, lines, channels), in the sums' unit (consecutive prefix sums
        differ by one segment's products; the harmonic recogniser's envelope test).
        """
        start = max(start, self.oldest_available())
        m = self.max_segments + 1
        diag = self._diagonal(channels)
        # row by row: a fancy index over rows first would copy every product of the rows
        cum = np.stack([self._cum[k % m, lines][:, diag].real for k in range(start, stop + 1)])
        return np.clip(np.diff(cum.astype(np.float64), axis=0), 0.0, None)

    def spectra(self, start: int, stop: int | None = None,
                band_hz: Sequence[float] | None = None) -> CrossSpectra:
        """Return the averaged CrossSpectra over segments [start, stop).

        ``stop`` defaults to the newest; with ``band_hz`` = (lo, hi) only the lines from
        lo to hi (FRF fits of a part of the band; correlations need every line from 0 and
        refuse such spectra).
        """
        stop = self.n_segments if stop is None else stop
        start = max(start, self.oldest_available())
        if stop <= start:
            raise ValueError('empty window of segments')
        lines = slice(None)
        if band_hz is not None:
            lo, hi = np.searchsorted(self.freqs_hz, [band_hz[0], band_hz[1]], side='left')
            lines = slice(int(lo), int(min(hi + 1, self.n_bins)))
        m = self.max_segments + 1
        packed = (self._cum[stop % m, lines].astype(np.complex128) - self._cum[start % m, lines]) \
            / ((stop - start) * (self._unit or 1.0))
        return CrossSpectra(self.freqs_hz[lines], (packed, self.n_channels), stop - start,
                            self.nfft, self.sample_rate_hz, self.lag_window)


def segments_for(duration_s: float, sample_rate_hz: float, nperseg: int, step: int) -> int:
    """Count the Welch segments of ``nperseg`` samples, ``step`` apart, within ``duration_s`` (≥ 1)."""
    n = (duration_s * sample_rate_hz - nperseg) / step + 1
    return max(1, int(np.floor(n + 1e-9)))
