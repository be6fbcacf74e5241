"""Broadband fluctuation of the sun torque, a one-sided PSD in physical units (no ROS).

The fluctuation is a stationary Gaussian process with one-sided power spectral
density S0 (N²·m²/Hz) flat over a band [f_lo, f_hi]. It is produced at the
output sample rate fs as samples of variance S0·fs/2 (white: one-sided PSD
2σ²/fs = S0 up to the Nyquist frequency fs/2), and, when the band is
narrower than [0, fs/2], passed through a linear-phase FIR band-pass
(Kaiser window, 60 dB stop band, TRANSITION_HZ wide edges). The level S0 in
the band is then the same at every sample rate, so the vibration it drives
is too; only the band above fs/2, where no mode can lie (fs ≥ 4 f_max), is
cut by a lower rate.

The integrator joins the samples linearly (first-order hold), which lowers
the continuous torque's PSD by sinc⁴(f/fs): 1.6 % at 250 Hz for fs = 5 kHz,
0.1 % at 20 kHz.
"""
import math
from collections.abc import Sequence

import numpy as np
import scipy.fft
import scipy.signal

from cm_base.arrays import ComplexArray, FloatArray

# 2·(0.2·100 N·m)²/5000 Hz: the level of the former default (20 N·m per sample at
# 5 kHz), so the modes are excited as strongly as before at 5 kHz.
DEFAULT_TORQUE_PSD = 0.16
TRANSITION_HZ = 10.0        # width of the FIR band edges (Hz)
STOPBAND_DB = 60.0


class TorqueFluctuation:
    """Streaming generator of the sun-torque fluctuation (N·m about the mean).

    Parameters
    ----------
    rng : numpy.random.Generator
        Its normal draws are the only randomness; the sequence does not depend on
        how the samples are split into blocks.
    sample_rate_hz : float
        fs (Hz).
    psd_nm2_per_hz : float
        S0, one-sided PSD (N²·m²/Hz) in the band, ≥ 0.
    band_hz : (float, float)
        (f_lo, f_hi) in Hz; f_hi = 0 means up to the Nyquist frequency, and an f_hi
        above it is cut there.
    """

    _taps: FloatArray | None
    _buffer: FloatArray
    _history: FloatArray
    _H: ComplexArray

    def __init__(self, rng: np.random.Generator, sample_rate_hz: float,
                 psd_nm2_per_hz: float = DEFAULT_TORQUE_PSD,
                 band_hz: Sequence[float] = (0.0, 0.0)) -> None:
        self._rng = rng
        self._fs = float(sample_rate_hz)
        self._psd = check_psd(psd_nm2_per_hz)
        self._band = check_band(band_hz, self._fs)
        self._design()

    @property
    def psd_nm2_per_hz(self) -> float:
        """S0, the one-sided PSD in the band (N²·m²/Hz)."""
        return self._psd

    @property
    def band_hz(self) -> tuple[float, float]:
        """The band as set (f_hi = 0: up to the Nyquist frequency)."""
        return self._band

    def effective_band_hz(self) -> tuple[float, float]:
        """Return (f_lo, f_hi) (Hz) actually produced at the current sample rate."""
        lo, hi = self._band
        nyq = self._fs / 2
        return lo, (nyq if hi == 0 or hi > nyq else hi)

    def set(self, psd_nm2_per_hz: float | None = None, band_hz: Sequence[float] | None = None,
            sample_rate_hz: float | None = None) -> None:
        """Change the level, the band and/or the rate (validated first; none changes on error)."""
        fs = self._fs if sample_rate_hz is None else float(sample_rate_hz)
        psd = self._psd if psd_nm2_per_hz is None else check_psd(psd_nm2_per_hz)
        band = self._band if band_hz is None else band_hz
        band = check_band(band, fs)
        redesign = (fs, band) != (self._fs, self._band)
        self._fs, self._psd, self._band = fs, psd, band
        if redesign:
            self._design()

    def draw(self, n: int) -> FloatArray:
        """Return the next ``n`` samples of the fluctuation (N·m), shape (n,)."""
        if self._taps is None:
            w = self._rng.standard_normal(n)
        else:
            while self._buffer.size < n:
                self._buffer = np.concatenate([self._buffer, self._chunk()])
            w, self._buffer = self._buffer[:n], self._buffer[n:]
        return math.sqrt(self._psd * self._fs / 2) * w

    def _chunk(self) -> FloatArray:
        """Return the next filtered chunk (overlap-save, the filter's spectrum computed once).

        Chunks have a fixed size, so the output does not depend on how draw() is called.
        """
        assert self._taps is not None   # only called with a filter
        L, N = self._taps.size, self._nfft
        x = np.concatenate([self._history, self._rng.standard_normal(N - L + 1)])
        self._history = x[N - L + 1:]
        return np.fft.irfft(np.fft.rfft(x) * self._H, N)[L - 1:]

    def _design(self) -> None:
        lo, hi = self.effective_band_hz()
        nyq = self._fs / 2
        if lo == 0 and hi >= nyq:
            self._taps = None
            return
        numtaps, beta = scipy.signal.kaiserord(STOPBAND_DB, TRANSITION_HZ / nyq)
        numtaps |= 1   # odd: a type-I filter may pass or stop either end
        cutoff: float | list[float]
        if lo == 0:
            cutoff, pass_zero = hi, True
        elif hi >= nyq:
            cutoff, pass_zero = lo, False
        else:
            cutoff, pass_zero = [lo, hi], False
        self._taps = scipy.signal.firwin(numtaps, cutoff, window=('kaiser', beta),
                                         pass_zero=pass_zero, fs=self._fs)
        self._nfft = scipy.fft.next_fast_len(4 * numtaps, real=True)
        self._H = np.fft.rfft(self._taps, self._nfft)
        # start stationary: the filter's memory is filled with noise, not zeros
        self._history = self._rng.standard_normal(numtaps - 1)
        self._buffer = np.empty(0)


def check_psd(v: object) -> float:
    """Return the torque PSD ``v`` (N²·m²/Hz) as a float; ValueError unless finite, >= 0."""
    try:
        psd = float(v)  # type: ignore[arg-type]  # anything float() takes; the rest is refused
    except (TypeError, ValueError):
        raise ValueError(f'torque_psd_nm2_per_hz must be a number, got {v!r}') from None
    if not math.isfinite(psd) or psd < 0:
        raise ValueError(f'torque_psd_nm2_per_hz must be a finite number >= 0, got {psd!r}')
    return psd


def check_band(band_hz: Sequence[float], sample_rate_hz: float) -> tuple[float, float]:
    """Return the band (f_lo, f_hi) as floats (Hz), or raise ValueError.

    0 ≤ f_lo < f_hi (f_hi = 0: Nyquist), f_lo below Nyquist, and a band no narrower
    than the FIR edges.
    """
    try:
        lo, hi = (float(b) for b in band_hz)
    except (TypeError, ValueError):
        raise ValueError(f'torque band must be two numbers (low_hz, high_hz), got {band_hz!r}') from None
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo < 0 or hi < 0:
        raise ValueError(f'torque band edges must be finite and >= 0 Hz, got {lo!r}, {hi!r}')
    top = sample_rate_hz / 2 if hi == 0 else min(hi, sample_rate_hz / 2)
    if top - lo < 2 * TRANSITION_HZ:
        raise ValueError(f'torque band {lo:g}..{top:g} Hz (high edge 0 = Nyquist, capped at it) '
                         f'must be at least {2 * TRANSITION_HZ:g} Hz wide')
    return lo, hi
