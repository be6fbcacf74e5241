"""The identification methods' seam (diagnostics.estimators): a toy method registered by
name runs the whole streaming monitor, and the built-in ones are what 'auto' picks."""
from collections.abc import Iterator, Sequence

import numpy as np
import pytest

from diagnostics.detector import OK
from diagnostics.estimators import (LscfEstimator, ModalEstimator, SsiCovEstimator,
                                    method_names, needs_input, register, resolve_method,
                                    unregister)
from diagnostics.estimators.base import Band, EstimatorSettings, InputChannels
from diagnostics.frf import CrossSpectra
from diagnostics.modal_id import Mode
from diagnostics.monitor import ModalMonitor, MonitorConfig
from diagnostics.synthetic import simulate

FS_HZ = 1000.0
MODES_HZ = [31.0, 87.0, 143.0]


class PeakPicking(ModalEstimator):
    """Toy output-only method: local maxima of the summed response auto-spectra that
    stand ``PROMINENCE`` times above the lowest line within ``SIDE_LINES`` on each side
    (a resonance falls off, the estimate's ripple does not), refined by a parabola
    through the log power; the shape is the dominant singular vector of the
    cross-spectral matrix at the peak (as in frequency-domain decomposition), the damping
    the half-power bandwidth's."""
    name = 'toy_peaks'
    PROMINENCE = 10.0
    SIDE_LINES = 8

    def __init__(self, settings: EstimatorSettings, inp: InputChannels) -> None:
        super().__init__(settings, inp)
        self.fits = 0

    def fit(self, spectra: CrossSpectra, outs: list[int], band_hz: Band, long_window: bool,
            kept_hz: Sequence[float]) -> list[Mode]:
        self.fits += 1
        f = spectra.freqs_hz
        p = np.sum(spectra.auto(outs), axis=1)
        inb = np.flatnonzero((f >= band_hz[0]) & (f <= band_hz[1]))
        w = self.SIDE_LINES
        inb = inb[(inb >= w) & (inb < len(f) - w)]
        modes = []
        for k in inb:
            if not (p[k] > p[k - 1] and p[k] >= p[k + 1]):
                continue
            if min(p[k - w:k].min(), p[k + 1:k + w + 1].min()) * self.PROMINENCE > p[k]:
                continue
            a, b, c = np.log(p[k - 1:k + 2])
            df = f[1] - f[0]
            f0 = f[k] + 0.5 * df * (a - c) / (a - 2 * b + c)
            above = p >= 0.5 * p[k]
            lo, hi = k, k
            while lo > 0 and above[lo - 1]:
                lo -= 1
            while hi < len(f) - 1 and above[hi + 1]:
                hi += 1
            zeta = max(df, f[hi] - f[lo]) / (2.0 * f0)
            shape = np.linalg.eigh(spectra.entries(outs, outs, [k])[0])[1][:, -1]
            modes.append(Mode(float(f0), float(zeta), shape, support=10))
        return modes


@pytest.fixture
def toy_method() -> Iterator[type[ModalEstimator]]:
    register(PeakPicking)
    yield PeakPicking
    unregister(PeakPicking.name)


def _stream(freqs_hz: list[float], duration_s: float, seed: int) -> np.ndarray:
    _, y, _ = simulate(freqs_hz, duration_s, FS_HZ, n_out=4, noise_rel=0.02, seed=seed)
    return y


def test_a_registered_toy_method_runs_the_monitor(toy_method: type) -> None:
    assert 'toy_peaks' in method_names() and not needs_input('toy_peaks')
    mon = ModalMonitor(4, False, MonitorConfig(sample_rate_hz=FS_HZ, window_s=10.0,
                                               method='toy_peaks'))
    assert mon.method == 'toy_peaks' and isinstance(mon.estimator, PeakPicking)
    healthy = _stream(MODES_HZ, 60.0, seed=3)
    levels = [r.level for k in range(0, len(healthy), 250)
              for r in mon.add(healthy[k:k + 250])]
    assert mon.estimator.fits > 0 and levels
    assert mon.tracker.baseline_ready and set(levels) == {OK}
    base = sorted(t.baseline_hz for t in mon.tracker.tracks if not t.is_new)
    assert len(base) == len(MODES_HZ)
    for got, true in zip(base, MODES_HZ):
        assert abs(got - true) / true < 0.02, base
    # every mode 6 % lower (a stiffness loss of ~12 %): the monitor's alarm rises
    shifted = _stream([0.94 * f for f in MODES_HZ], 30.0, seed=4)
    after = [r.level for k in range(0, len(shifted), 250)
             for r in mon.add(shifted[k:k + 250])]
    assert max(after) > OK


def test_names_resolve_to_the_built_in_methods(toy_method: type) -> None:
    assert resolve_method('auto', True) is LscfEstimator
    assert resolve_method('auto', False) is SsiCovEstimator
    assert resolve_method('ssi', True) is SsiCovEstimator
    assert resolve_method('toy_peaks', True) is PeakPicking
    with pytest.raises(ValueError, match="method 'frf' needs an input channel"):
        ModalMonitor(3, False, MonitorConfig(method='frf'))
    with pytest.raises(ValueError, match="unknown method 'fft'"):
        ModalMonitor(3, True, MonitorConfig(method='fft'))
    with pytest.raises(ValueError, match='taken'):
        register(PeakPicking)
    assert needs_input('frf') and not needs_input('auto') and not needs_input('ssi')


def test_the_method_sets_the_segments() -> None:
    cfg = MonitorConfig(sample_rate_hz=FS_HZ, window_s=10.0)
    ssi = ModalMonitor(4, False, cfg).acc
    frf = ModalMonitor(4, True, cfg).acc
    # SSI: boxcar segments of half the FFT length, no overlap; LSCF: Welch's Hann segments
    assert ssi.nperseg * 2 == ssi.nfft and ssi.step == ssi.nperseg
    assert frf.nperseg == frf.nfft and frf.step == frf.nperseg // 2
