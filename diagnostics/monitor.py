"""Streaming modal monitor: samples in, tracked modes and an alarm level out.

Glue of the core modules, used by the node and by the benchmark alike:
CrossSpectrumAccumulator (each sample transformed once) → every ``hop_s`` an
identification on the long window (``window_s``, accurate) → ModeTracker →
LevelDetector on the largest |shift %|.

Step changes (a tooth crack appears at once) would take a whole long window
to show; so a short window (``fast_window_s``) is identified as well, and
when its modes differ from the tracked ones by more than ``change_percent``
in two consecutive hops the long window restarts at the start of the short
one: after a change the estimates use post-change data only, and the long
window grows back to ``window_s``.
"""
import time
from dataclasses import dataclass, field

import numpy as np

from diagnostics.detector import WARN, LevelDetector
from diagnostics.frf import CrossSpectrumAccumulator, segments_for
from diagnostics.modal_id import choose_decimation, identify_frf, identify_ssi
from diagnostics.tracking import ModeTracker


@dataclass
class MonitorConfig:
    """Analysis settings (units in the names). ``method``: 'auto' (FRF/LSCF when an input
    channel exists, else SSI-cov), 'frf' or 'ssi'."""
    sample_rate_hz: float = 5000.0
    nperseg: int = 8192
    overlap: float = 0.5
    window_s: float = 10.0
    fast_window_s: float = 2.5
    hop_s: float = 1.0
    band_hz: tuple = (50.0, 400.0)
    method: str = 'auto'
    lscf_max_order: int = 20     # a few modes in the band: higher orders only fit leakage
    ssi_max_order: int = 32
    ssi_block_rows: int = 24
    warn_shift_percent: float = 0.5
    error_shift_percent: float = 5.0
    raise_windows: int = 2
    clear_windows: int = 3
    hysteresis: float = 0.7
    baseline_windows: int = 5
    baseline_hz: list = None
    change_percent: float = 3.0
    gate: float = 0.15
    min_mac: float = 0.5


@dataclass
class WindowResult:
    """What one analysed window produced."""
    index: int
    t_end_s: float
    length_s: float
    modes: list
    report: object
    level: int
    severity: float
    compute_s: float
    restarted: bool
    spectra: object = field(repr=False, default=None)


class ModalMonitor:
    """Feed sample blocks (columns: [input,] responses...) with ``add``; get WindowResults."""

    def __init__(self, n_responses, has_input, config=None):
        self.cfg = cfg = config or MonitorConfig()
        self.n_responses = int(n_responses)
        self.has_input = bool(has_input)
        method = cfg.method
        if method == 'auto':
            method = 'frf' if has_input else 'ssi'
        if method == 'frf' and not has_input:
            raise ValueError("method 'frf' needs an input channel")
        if method not in ('frf', 'ssi'):
            raise ValueError(f'unknown method {cfg.method!r}')
        self.method = method
        n_ch = self.n_responses + (1 if has_input else 0)
        self.inp = 0 if has_input else None
        self.outs = list(range(1 if has_input else 0, n_ch))
        fmax = cfg.band_hz[1]
        if method == 'ssi':
            # Correlations for SSI: boxcar segments of nperseg/2, zero-padded to nperseg,
            # no overlap: every lag product of the data counts once (lower variance than
            # Hann-windowed Welch spectra, nothing to untaper).
            seg, overlap, window, nfft = cfg.nperseg // 2, 0.0, 'boxcar', cfg.nperseg
            d = choose_decimation(nfft, cfg.sample_rate_hz, fmax)
            fmax = cfg.sample_rate_hz / (2 * d) + 2 * cfg.sample_rate_hz / nfft
        else:
            seg, overlap, window, nfft = cfg.nperseg, cfg.overlap, 'hann', cfg.nperseg
        step = max(1, int(round(seg * (1.0 - overlap))))
        self.n_long = segments_for(cfg.window_s, cfg.sample_rate_hz, seg, step)
        self.n_fast = min(self.n_long,
                          segments_for(cfg.fast_window_s, cfg.sample_rate_hz, seg, step))
        self.hop_segments = max(1, int(round(cfg.hop_s * cfg.sample_rate_hz / step)))
        self.acc = CrossSpectrumAccumulator(n_ch, cfg.sample_rate_hz, seg, overlap,
                                            max_frequency_hz=fmax, max_segments=self.n_long + 2,
                                            window=window, nfft=nfft)
        self.tracker = ModeTracker(gate=cfg.gate, min_mac=cfg.min_mac,
                                   baseline_windows=cfg.baseline_windows,
                                   baseline_hz=cfg.baseline_hz)
        self.detector = LevelDetector(cfg.warn_shift_percent, cfg.error_shift_percent,
                                      cfg.raise_windows, cfg.clear_windows, cfg.hysteresis)
        self.windows_analysed = 0
        self._restart = 0
        self._next_hop = self.n_long
        self._change_count = 0
        self.last = None
        self.level_since_s = None   # stream time of the window that entered the current level

    # -- control --------------------------------------------------------------------------
    def reset_baseline(self, baseline_hz=None):
        """Forget the baseline and the level; learn again from data that starts now
        (the long window restarts, so older data cannot leak into the new baseline)."""
        self.tracker.reset(baseline_hz)
        self.detector.reset()
        self._change_count = 0
        self._restart = self.acc.n_segments
        self.level_since_s = None

    def reset_stream(self):
        """Drop all buffered data; baseline and level are kept."""
        self.acc.reset()
        self._restart = 0
        # With a baseline, analyse again as soon as a short window is there.
        self._next_hop = self.n_fast if self.tracker.baseline_ready else self.n_long
        self._change_count = 0

    def gap(self):
        """The stream skipped samples: only the partial segment is lost, windows go on."""
        self.acc.drop_pending()

    # -- data -----------------------------------------------------------------------------
    def add(self, block, t_first_s=None):
        """Append samples (n, n_channels); ``t_first_s`` is the first sample's time (s;
        default: continuous with the previous block). Returns the WindowResults completed
        by this block (often none)."""
        fs = self.cfg.sample_rate_hz
        results = []
        # Feed in pieces so that each hop is analysed exactly at its boundary.
        block = np.asarray(block, dtype=np.float64)
        pos = 0
        while pos < len(block):
            more = self._next_hop - self.acc.n_segments
            need = self.acc.samples_until(more) if more > 0 else len(block)
            take = min(len(block) - pos, max(1, need))
            t = None if t_first_s is None else t_first_s + pos / fs
            self.acc.add(block[pos:pos + take], t)
            pos += take
            while self.acc.n_segments >= self._next_hop:
                results.append(self._analyse())
                self._next_hop += self.hop_segments
        return results

    def _identify(self, spectra):
        c = self.cfg
        if self.method == 'frf':
            return identify_frf(spectra, self.inp, self.outs, c.band_hz,
                                max_order=c.lscf_max_order)[0]
        return identify_ssi(spectra, self.outs, c.band_hz, block_rows=c.ssi_block_rows,
                            max_order=c.ssi_max_order)[0]

    def _analyse(self):
        t_start = time.perf_counter()
        a, c = self.acc, self.cfg
        n = a.n_segments
        restarted = False
        if self.tracker.baseline_ready and n - max(self._restart, n - self.n_long) > self.n_fast:
            fast = self._identify(a.spectra(n - self.n_fast, n))
            tracks = [t for t in self.tracker.tracks if not t.is_new and np.isfinite(t.freq_hz)]
            links = self.tracker.link(tracks, fast)
            dev = max((abs(fast[b].freq_hz - tracks[t].freq_hz) / tracks[t].freq_hz * 100
                       for t, b in links), default=0.0)
            self._change_count = self._change_count + 1 if dev >= c.change_percent else 0
            if self._change_count >= 2:
                self._restart = n - self.n_fast
                self._change_count = 0
                restarted = True
        start = max(self._restart, n - self.n_long, a.oldest_available())
        spectra = a.spectra(start, n)
        modes = self._identify(spectra)
        if self.tracker.baseline_ready or n - start >= self.n_long:
            report = self.tracker.update(modes)
        else:
            report = self.tracker.report()  # a baseline is learnt from full windows only
        severity = report.max_abs_shift_percent() if report.baseline_ready else 0.0
        t_end = a.segment_end_s(n - 1)
        length = t_end - a.segment_end_s(start) + a.nperseg / c.sample_rate_hz
        before = self.detector.level
        if report.baseline_ready:
            level = self.detector.update(severity, WARN if report.new_modes else None)
        else:
            level = self.detector.level
        if level != before or self.level_since_s is None:
            self.level_since_s = t_end
        self.windows_analysed += 1
        self.last = WindowResult(self.windows_analysed, t_end, length, modes, report, level,
                                 severity, time.perf_counter() - t_start, restarted, spectra)
        return self.last
