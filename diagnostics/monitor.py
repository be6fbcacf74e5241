"""Streaming modal monitor: samples in, tracked modes and an alarm level out.

Glue of the core modules, used by the node and by the benchmark alike:
CrossSpectrumAccumulator (each sample transformed once) → every ``hop_s`` an
identification on the long window (``window_s``, accurate) → ModeTracker →
LevelDetector on the largest |shift %| (large steps, window by window), and a
sequential test (SequentialShiftTest: CUSUM on each mode's frequency and on their
common shift, against a baseline that keeps improving while healthy) for small shifts
that last; its alarms latch.

Step changes (a tooth crack appears at once) would take a whole long window
to show; so a short window (``fast_window_s``) is identified as well, and
when its modes differ from the tracked ones by more than ``change_percent``
in two consecutive hops the long window restarts at the start of the short
one: after a change the estimates use post-change data only, and the long
window grows back to ``window_s``.

The short window is what sees a step first, so while nothing is happening (the
short window finds every tracked mode where it is, the detector has no window
counting towards a raise, the long window is whole) the long window is fitted
only every ``steady_hops`` hops: a hop's long window shares all but one hop of
its data with the previous one, so refitting it at every hop buys little. Any
sign of change brings back a fit at every hop.

Monitors fed in lockstep (a fleet's pairs start together) would all fit at the
same instants: ``hop_phase`` places one monitor's fits in the cycle, so that a
process holding many spreads their work over time instead of queueing it.
"""
import collections
import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from diagnostics.detector import ERROR, OK, WARN, LevelDetector
from diagnostics.estimators import AUTO, method_names, resolve_method
from diagnostics.frf import CrossSpectrumAccumulator, SampleOverflowError, segments_for
from diagnostics.harmonics import HarmonicRecogniser, harmonic_words
from diagnostics.sensor_health import SensorHealth
from diagnostics.sequential import ARM_WINDOWS, FALSE_ALARM_WINDOWS, SequentialShiftTest
from diagnostics.settings import derive_settings
from diagnostics.stream import fill_channel_gaps
from diagnostics.survey import (SURVEY_SEGMENTS, SpectralSurvey, coverage,
                                window_needed_s)
from diagnostics.tracking import ModeTracker, t_quantile, welch_satterthwaite


# Settings derived from the stream unless given (None = derive; see derive_settings).
DERIVED = ('nperseg', 'hop_s', 'fast_window_s', 'band_hz', 'lscf_max_order', 'ssi_max_order',
           'ssi_block_rows', 'baseline_windows')


@dataclass(frozen=True)
class MonitorConfig:
    """Analysis settings (units in the names). ``method``: 'auto' (FRF/LSCF when an input
    channel exists, else SSI-cov) or a method's name (diagnostics.estimators: 'frf',
    'ssi'). The settings named in ``DERIVED`` are
    None by default: ``derive_settings`` fills them from the sample rate and the window;
    a value given here overrides the rule. ``derived`` lists the ones that were filled.
    ``steady_hops``: while steady (see ModalMonitor._analyse) the long window is fitted
    every this many hops, the short window at every hop; 1 = the long one at every hop.
    ``hop_phase`` (hops, >= 0): where this monitor's fits fall in time. That many hops of
    samples at the stream's start are left out, so its first window, its learning and its
    steady cycle (the long fit at the first hop of every steady_hops) all come that much
    later than those of a monitor fed the same stream times; after a gap or a restarted
    stream only the fractional part is left out (the segments keep ending elsewhere). 0
    for a monitor alone; a fleet gives its monitors distinct phases.
    ``sequential_arl_windows``: the sequential test's mean independent windows (one per
    window_s) between false alarms (sequential.FALSE_ALARM_WINDOWS: ~278 h of stream at
    the default 10 s window); ``sequential_arm_windows``: independent healthy windows
    its baseline needs before it is armed; 0 turns the sequential test off.
    ``harmonic_orders_hz``: known harmonic frequencies (shaft orders, mesh frequency; Hz),
    optional; ``harmonic_memory_windows``: long windows over which the harmonic test pools
    its segments (diagnostics.harmonics).

    ``survey``: survey the whole band (diagnostics.survey) and name, in each window's
    ``coverage``, the modes with energy the band leaves out (WARN unless the band was
    given); ``window_auto``: once the survey has its verdict, lengthen ``window_s`` (and
    so lower the derived band) until every surveyed mode is tracked, at most
    ``window_max_s`` (the baseline waits for that verdict while the partial survey sees
    a mode below the band). The caller sets it when the user gave neither the window nor
    the band."""
    sample_rate_hz: float = 5000.0
    nperseg: int = None
    overlap: float = 0.5
    window_s: float = 10.0
    fast_window_s: float = None
    hop_s: float = None
    band_hz: tuple = None
    method: str = 'auto'
    lscf_max_order: int = None
    ssi_max_order: int = None
    ssi_block_rows: int = None
    warn_shift_percent: float = 0.5
    error_shift_percent: float = 5.0
    significance_alpha: float = 1e-3
    shift_floor_percent: float = 0.02
    raise_windows: int = 2
    clear_windows: int = 3
    hysteresis: float = 0.7
    baseline_windows: int = None
    baseline_hz: list = None
    change_percent: float = 3.0
    steady_hops: int = 3
    hop_phase: float = 0.0
    gate: float = 0.15
    min_mac: float = 0.5
    sequential_arl_windows: float = FALSE_ALARM_WINDOWS
    sequential_arm_windows: float = ARM_WINDOWS
    harmonic_orders_hz: list = None
    harmonic_memory_windows: float = 5.0
    survey: bool = True
    window_auto: bool = False
    window_max_s: float = 120.0
    derived: tuple = ()

    def __post_init__(self) -> None:
        """The settings' own rules (ValueError naming the field); the rate's rules on the
        band are nyquist_reasons'."""
        if not self.sample_rate_hz > 0:
            raise ValueError(f'sample_rate_hz must be > 0, got {self.sample_rate_hz!r}')
        if self.method not in (AUTO, *method_names()):   # the estimators' registry
            raise ValueError(f'unknown method {self.method!r} (one of '
                             f'{", ".join((AUTO, *method_names()))})')
        if not self.warn_shift_percent < self.error_shift_percent:
            raise ValueError('warn_shift_percent must be below error_shift_percent')
        if not (self.window_s > 0 and 0 <= self.overlap < 1):
            raise ValueError(f'window_s must be > 0 and overlap in [0, 1), got '
                             f'{self.window_s!r}, {self.overlap!r}')
        for name, least in (('nperseg', 64), ('lscf_max_order', 6), ('ssi_max_order', 6),
                            ('ssi_block_rows', 4)):
            value = getattr(self, name)
            if value is not None and value < least:
                raise ValueError(f'{name} must be >= {least} (or derived), got {value!r}')
        if self.nperseg is not None and self.nperseg % 2:
            raise ValueError(f'nperseg must be even, got {self.nperseg!r}')
        for name in ('baseline_hz', 'harmonic_orders_hz'):
            bad = [f for f in (getattr(self, name) or []) if not (np.isfinite(f) and f > 0)]
            if bad:
                raise ValueError(f'{name} must be finite frequencies above 0 Hz, got '
                                 + ', '.join(f'{f:g}' for f in bad))

    def summary(self):
        """The settings in effect, one line (derived ones marked *)."""
        def mark(name):
            return '*' if name in self.derived else ''
        lo, hi = self.band_hz
        return (f'fs {self.sample_rate_hz:.6g} Hz, window {self.window_s:g} s, '
                f'band{mark("band_hz")} {lo:.3g}-{hi:.4g} Hz, '
                f'nperseg{mark("nperseg")} {self.nperseg}, hop{mark("hop_s")} {self.hop_s:.3g} s, '
                f'short window{mark("fast_window_s")} {self.fast_window_s:.3g} s, '
                f'SSI block rows{mark("ssi_block_rows")} {self.ssi_block_rows}, '
                f'SSI orders{mark("ssi_max_order")} <= {self.ssi_max_order}, '
                f'LSCF orders{mark("lscf_max_order")} <= {self.lscf_max_order}, '
                f'baseline{mark("baseline_windows")} {self.baseline_windows} windows, '
                f'alarm: |shift| >= {self.warn_shift_percent:g} % / {self.error_shift_percent:g} % '
                f'and significant at alpha {self.significance_alpha:g}, '
                f'{self.raise_windows} windows, long window every {self.steady_hops} hops '
                f'when steady, hop phase {self.hop_phase:.3g} (* derived)')

    def as_values(self):
        """The settings in effect as status key/values."""
        return {'config_sample_rate_hz': float(self.sample_rate_hz),
                'config_window_s': float(self.window_s),
                'config_band_min_hz': float(self.band_hz[0]),
                'config_band_max_hz': float(self.band_hz[1]),
                'config_nperseg': int(self.nperseg), 'config_hop_s': float(self.hop_s),
                'config_fast_window_s': float(self.fast_window_s),
                'config_ssi_block_rows': int(self.ssi_block_rows),
                'config_ssi_max_order': int(self.ssi_max_order),
                'config_lscf_max_order': int(self.lscf_max_order),
                'config_baseline_windows': int(self.baseline_windows),
                'config_steady_hops': int(self.steady_hops),
                'config_hop_phase': float(self.hop_phase),
                'config_significance_alpha': float(self.significance_alpha),
                'config_sequential_arl_windows': float(self.sequential_arl_windows),
                'config_sequential_arm_windows': float(self.sequential_arm_windows),
                'config_derived': ','.join(self.derived) or 'none'}


SURVEY_PATIENCE = 3        # window_auto: the survey's verdict is awaited for this many
#                            times the stream it needs, then the window given is kept


def nyquist_reasons(sample_rate_hz: float, band_hz: tuple = None,
                    baseline_hz: list = None) -> tuple:
    """The Nyquist checks of frequency settings at ``sample_rate_hz`` (Hz): (blind,
    conflict), '' where there is nothing to say.

    ``band_hz``: (low, high) Hz; ``baseline_hz``: model frequencies (Hz). ``blind``: the
    whole band lies at or above Nyquist, no window can ever see a mode (the monitor is
    blind, WARN). ``conflict``: a band reaching above Nyquist is analysed only below it,
    and a mode above Nyquist folds back as an alias: an OK would cover frequencies nobody
    looked at (refused at configure with a given rate, WARN at the stream's first block
    at a learnt rate, with the same words)."""
    fs = float(sample_rate_hz)
    nyq = fs / 2.0
    blind, parts = '', []
    if band_hz is not None:
        lo, hi = float(band_hz[0]), float(band_hz[1])
        if lo >= nyq:
            blind = (f'band {lo:g}-{hi:g} Hz lies above the Nyquist frequency {nyq:g} Hz '
                     f'of the {fs:g} Hz stream')
        if hi > nyq:
            parts.append(f'band_hz {lo:g}-{hi:g} Hz reaches above Nyquist {nyq:g} Hz of the '
                         f'{fs:g} Hz stream: modes above {nyq:g} Hz are not seen (they fold '
                         f'back below it); set band_max_hz <= {nyq:g} or 0 (derived)')
    above = [f for f in (baseline_hz or []) if f >= nyq]
    if above:
        parts.append(f'baseline_hz {", ".join(f"{f:g}" for f in above)} Hz at or above '
                     f'Nyquist {nyq:g} Hz of the {fs:g} Hz stream: such a mode cannot be seen')
    return blind, '; '.join(parts)


def window_uncertainty_hz(mode, spectra, duration_s, inp=None, outs=None):
    """Standard uncertainty (Hz) of one window's frequency estimate of ``mode``.

    Bandwidth-time rule: a resonance of half-power bandwidth B = 2ζf observed for T
    seconds holds about B·T independent spectral estimates, so its centre is known to a
    fraction of B/√(B·T): σ = ½√(B/T) = √(ζf/(2T)) (the ½ matches the window-to-window
    scatter of output-only SSI on the pyOMA2 example and the scipy chains of the
    benchmark within a factor 1.5). With a measured input the FRF's random error scales this by
    √((1 − γ²)/(2γ²)) (Bendat & Piersol, Random Data, ch. 9: normalised random error of
    |H|), γ² the best (multiple) coherence at the mode over the responses. That part is
    the noise's; the FRF's leakage adds its own: a Hann segment of resolution bandwidth
    B_e = 1.5·fs/nperseg smears a resonance of bandwidth B, an error of order (B_e/B)²
    (the resolution bias of a peak, Bendat & Piersol, Random Data, §8.5: −(B_e/B)²/3)
    that depends on the input's realisation in each segment, so it varies from window
    to window. It is added in quadrature: σ_leak = (B_e/B)²·σ. Without it the lowest,
    narrowest mode's window-to-window scatter was 1.4-1.9× its σ (harness of
    bench_diagnostics table 7: 3-mass chains, 1 and 2 inputs, 30 s windows), with it
    0.8-1.2×; a mode narrower than a line (B_e > B) gets an uncertainty of the order of
    its bandwidth or more: the window cannot resolve it. ζ is clipped to [0.1 %, 10 %]
    (a spurious damping must not make a window look exact or useless).
    """
    z = float(np.clip(mode.damping_ratio, 1e-3, 0.1)) if np.isfinite(mode.damping_ratio) \
        else 0.02
    sigma = np.sqrt(z * mode.freq_hz / (2.0 * max(duration_s, 1e-9)))
    if inp is not None:
        k = int(np.argmin(np.abs(spectra.freqs_hz - mode.freq_hz)))
        inps = [inp] if np.ndim(inp) == 0 else list(inp)
        g2 = float(np.clip(np.max(spectra.frf(inps, outs, [k])[1]), 1e-6, 1.0 - 1e-6))
        b_e = 1.5 * spectra.sample_rate_hz / spectra.nfft      # Hann resolution bandwidth
        leak = (b_e / (2.0 * z * mode.freq_hz)) ** 2
        sigma *= np.hypot(np.sqrt((1.0 - g2) / (2.0 * g2)), leak)
    return float(sigma)


def resolve_config(cfg, n_responses, method):
    """A copy of ``cfg`` with every unset DERIVED setting filled by derive_settings."""
    given = {k: getattr(cfg, k) for k in DERIVED}
    values, derived = derive_settings(cfg.sample_rate_hz, cfg.window_s, n_responses, method,
                                      cfg.overlap, given)
    return dataclasses.replace(cfg, derived=derived, **values)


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
    blind: str = None      # why this window cannot be trusted to see a change (then >= WARN)
    coverage: list = field(default_factory=list)   # survey.CoverageGaps: modes with
    #                               energy the band leaves out (not excluded: >= WARN)
    common_shift: tuple = (float('nan'), float('nan'))   # pooled (shift %, std %) over
    #                               the modes and the last window's worth of windows
    cpu_s: float = float('nan')   # CPU time of this thread for the analysis (compute_s is
    #                               wall time, which includes waiting on a loaded machine)
    common_dof: float = float('nan')   # effective degrees of freedom of common_shift's std
    sequential: dict = field(default_factory=dict)   # SequentialShiftTest.update's output
    #                               (key: track index, or 'common'); {} when not fed
    sensor_faults: list = field(default_factory=list)   # Fault.text of the channels set
    #                               aside from this window's identification (sensor_health)
    harmonics: list = field(default_factory=list)   # harmonics.Harmonic lines of this
    #                               window, kept out of ``modes`` and the tracker
    tracking_level: int = None     # the level before coverage lifted it (the modes' own)

    def harmonic_rows(self) -> list:
        """Per harmonic line (status and ``cm_sim analyze --json``): kind 'harmonic',
        frequency_hz, amplitude (RMS, units of the samples), kurtosis, share, order_hz."""
        return [h.as_row() for h in self.harmonics]

    def harmonic_words(self) -> str:
        """The harmonic lines in words ('' when none)."""
        return harmonic_words(self.harmonics)

    def mode_rows(self) -> list:
        """Per tracked mode, what a user needs to judge it (status and ``cm_sim analyze
        --json``): mode (1-based), freq_hz and freq_std_hz (this window), damping_ratio
        and damping_std (σ_ζ ≈ σ_f/f: the half-power bandwidth 2ζf is as uncertain as its
        centre, the bandwidth-time rule of window_uncertainty_hz; an order of magnitude,
        not checked against the scatter), mac_baseline, baseline_hz (the tracker's,
        learnt from baseline_windows windows), sequential_baseline_hz (the sequential
        test's running one) and its standard error, shift_percent, the sequential
        test's shift_sigma (z) and statistic (S/h, >= 1 alarm), and a message in words."""
        rows = []
        for t in self.report.modes:
            q = self.sequential.get(t.index, {})
            se = q.get('baseline_se', float('nan'))
            rows.append(dict(
                mode=t.index + 1, freq_hz=t.freq_hz, freq_std_hz=t.freq_std_hz,
                damping_ratio=t.damping_ratio,
                damping_std=t.freq_std_hz / t.freq_hz if t.freq_hz > 0 else float('nan'),
                mac_baseline=t.mac_baseline, baseline_hz=t.baseline_hz,
                sequential_baseline_hz=q.get('baseline', float('nan')),
                baseline_std_error_hz=se, shift_percent=t.shift_percent,
                shift_sigma=q.get('z', float('nan')),
                statistic=q.get('statistic', float('nan')), new=bool(t.is_new),
                message=mode_message(t, q)))
        return rows

    def persistent_words(self) -> str:
        """The sequential test's held alarms in words ('' when none): which series,
        their shift and statistic."""
        parts = []
        for key, q in self.sequential.items():
            if not q['alarm']:
                continue
            if key == 'common':
                parts.append(f'common shift {q["shift"]:+.3f} %')
            else:
                parts.append(f'mode {key + 1} {100 * q["shift"] / q["baseline"]:+.3f} %')
            parts[-1] += f' (CUSUM {q["statistic"]:.2f} of its threshold)'
        return 'persistent shift: ' + ', '.join(parts) if parts else ''


def mode_message(track, seq) -> str:
    """One tracked mode's state in words, from its track and its sequential test's
    output ``seq`` ({} when not fed)."""
    if track.missed_by_baseline and np.isfinite(track.freq_hz):
        return (f'mode at {track.freq_hz:.2f} Hz, first seen after the baseline on a '
                'healthy stream: tracked, not tested')
    if track.is_new:
        return f'new mode at {track.freq_hz:.2f} Hz'
    if not np.isfinite(track.freq_hz):
        return 'not seen in the last windows'
    if not seq:
        return f'shift {track.shift_percent:+.2f} % (no sequential test yet)'
    if not seq['armed']:
        return (f'shift {track.shift_percent:+.2f} %; learning the baseline '
                f'({seq["n_eff"]:.0f} windows)')
    words = 'persistent shift' if seq['alarm'] else 'within the baseline'
    return (f'{words}: {100 * seq["shift"] / seq["baseline"]:+.3f} % of '
            f'{seq["baseline"]:.3f} ± {seq["baseline_se"]:.3f} Hz, {seq["z"]:+.1f} sigma '
            f'this window, CUSUM {seq["statistic"]:.2f} of its threshold')


class ModalMonitor:
    """Feed sample blocks (columns: [inputs...,] responses...) with ``add``; get WindowResults.

    ``has_input``: False (output-only), True (one measured input, the first column) or the
    number of measured inputs, the first columns (several inputs: multi-input H1 FRFs,
    CrossSpectra.frf, fitted by one common-denominator LSCF)."""

    def __init__(self, n_responses, has_input, config=None, channel_names=None):
        self.n_responses = int(n_responses)
        self.n_inputs = int(has_input)
        if self.n_inputs < 0 or self.n_inputs != has_input:
            raise ValueError(f'has_input must be a bool or a number of inputs >= 0, '
                             f'got {has_input!r}')
        self.has_input = has_input = self.n_inputs > 0
        cfg = config or MonitorConfig()
        if not (int(cfg.steady_hops) == cfg.steady_hops and cfg.steady_hops >= 1):
            raise ValueError(f'steady_hops must be an integer >= 1, got {cfg.steady_hops!r}')
        if not 0.0 <= cfg.hop_phase < np.inf:
            raise ValueError(f'hop_phase must be a number of hops >= 0, got {cfg.hop_phase!r}')
        estimator_class = resolve_method(cfg.method, has_input)
        self.method = method = estimator_class.name
        self.given_cfg = cfg       # as given: what a re-derivation starts from
        self.cfg = cfg = resolve_config(cfg, self.n_responses, method)
        lo, hi = cfg.band_hz
        if not 0.0 <= lo < hi:     # e.g. a lower edge above the derived 0.4 fs: nothing to fit
            raise ValueError(f'band {lo:g}-{hi:g} Hz is empty at the {cfg.sample_rate_hz:g} Hz '
                             'input (the upper edge, when derived, is 0.4 x the rate)')
        n_ch = self.n_responses + self.n_inputs
        # one input: its index (CrossSpectra.h1/coherence take it); several: their list
        self.inp = None if not has_input else (0 if self.n_inputs == 1
                                               else list(range(self.n_inputs)))
        self.outs = list(range(self.n_inputs, n_ch))
        self.estimator = estimator_class(cfg, self.inp)   # the identification method
        layout = self.estimator.layout()
        seg, overlap = layout.segment, layout.overlap
        step = max(1, int(round(seg * (1.0 - overlap))))
        self.n_long = segments_for(cfg.window_s, cfg.sample_rate_hz, seg, step)
        self.n_fast = min(self.n_long,
                          segments_for(cfg.fast_window_s, cfg.sample_rate_hz, seg, step))
        self.hop_segments = max(1, int(round(cfg.hop_s * cfg.sample_rate_hz / step)))
        # hop_phase: that many hops of samples are left out at the stream's start (a fleet's
        # monitors learn at different times: their first fits of the whole band came in one
        # burst), its fraction of a hop after a gap or a restart (the hops keep ending apart)
        self._start_samples = int(round(cfg.hop_phase * self.hop_segments * step))
        self._phase_samples = int(round((cfg.hop_phase % 1.0) * self.hop_segments * step))
        self._skip = self._start_samples       # samples still to leave out
        self._samples_in = 0       # samples given to add, left out or not (times when
        #                            none are given)
        self._fit_next = False
        self.acc = CrossSpectrumAccumulator(n_ch, cfg.sample_rate_hz, seg, overlap,
                                            max_frequency_hz=layout.max_frequency_hz,
                                            max_segments=self.n_long + 2,
                                            window=layout.window, nfft=layout.nfft)
        self.harmonics = HarmonicRecogniser(self.acc.freqs_hz, cfg.band_hz,
                                            cfg.harmonic_memory_windows * self.n_long,
                                            cfg.harmonic_orders_hz,
                                            cfg.sample_rate_hz / seg)
        self._lines = []           # the harmonics of the last fitted window
        self.tracker = ModeTracker(gate=cfg.gate, min_mac=cfg.min_mac,
                                   baseline_windows=cfg.baseline_windows,
                                   baseline_hz=cfg.baseline_hz,
                                   same_mode_percent=cfg.warn_shift_percent,
                                   hops_per_window=max(1.0, self.n_long / self.hop_segments),
                                   # the healthy stream the sequential baseline arms on also
                                   # confirms the tracker's: a mode first seen then was missed
                                   confirm_windows=cfg.sequential_arm_windows)
        self.detector = LevelDetector(cfg.warn_shift_percent, cfg.error_shift_percent,
                                      cfg.raise_windows, cfg.clear_windows, cfg.hysteresis)
        self.sequential = None
        if cfg.sequential_arm_windows > 0:
            # σ_w floored as the per-window test floors it: shift_floor_percent of the mode
            # (the common series is in % already)
            fl = cfg.shift_floor_percent

            def floor(key, mean):
                return fl if key == 'common' else fl / 100.0 * abs(mean)
            self.sequential = SequentialShiftTest(cfg.sequential_arl_windows,
                                                  arm_windows=cfg.sequential_arm_windows,
                                                  floor=floor)
        self._seq_hop = None       # hop of the last window fed to the sequential test
        self._seq_last = {}        # and its output
        self.windows_analysed = 0
        self.hops_steady = 0       # hops whose long-window fit was left out (steady_hops)
        self._hops = 0             # hops analysed or passed (the steady cycle's clock)
        self.previous_baseline_modes = 0
        self._blind_count = 0
        self._seeing_count = 0
        self._blind_held = None
        self._samples_seen = 0
        self._last_varied = np.zeros(n_ch, dtype=np.int64)   # samples seen at the last change
        self._last_value = None
        self.channel_names = None if channel_names is None else list(channel_names)
        # sensor health: a channel faulty within the long window's span is left out of the
        # identification, and reported until its faulty samples have left that span
        self._named = {}           # channel -> the Fault the last window saw
        self._healthy = list(self.outs)   # healthy_outputs() of the window being analysed
        self._levels = collections.deque(maxlen=64)   # (window end s, detector level)
        self.health = SensorHealth([self.channel_name(i) for i in range(n_ch)],
                                   cfg.sample_rate_hz, clear_samples=(self.n_long - 1) * step + seg,
                                   spectra=self.acc)
        self._restart = 0
        self._common = []          # (window end s, pooled shift %, std %) of recent windows
        self._next_hop = self.n_long
        self._change_count = 0
        self.last = None
        self.level_since_s = None   # stream time of the window that entered the current level
        self.overflow_pieces = 0    # pieces of blocks skipped: their spectra overflowed
        self.last_overflow = None   # why the last one was skipped
        self.survey = SpectralSurvey(self.n_responses, cfg.sample_rate_hz) \
            if cfg.survey else None
        self._survey_pending = bool(cfg.window_auto and cfg.survey)   # auto choice to come
        self._survey_fed = 0        # samples given to the survey
        self._partial = (False, 0)  # (partial survey sees a peak below the band, segments)
        self._gaps = ([], -1)       # (coverage gaps, survey segments they were judged on)
        self.window_choice = ''     # what the automatic window choice did, in words

    # -- control --------------------------------------------------------------------------
    def reset_baseline(self, baseline_hz=None):
        """Forget the baseline and the level; learn again from data that starts now
        (the long window restarts, so older data cannot leak into the new baseline)."""
        if self.tracker.baseline_ready:
            self.previous_baseline_modes = max(self.previous_baseline_modes,
                                               sum(not t.is_new for t in self.tracker.tracks))
        self.tracker.reset(baseline_hz)
        self.detector.reset()
        if self.sequential is not None:
            self.sequential.reset()
        self._seq_hop = None
        self._seq_last = {}
        self.estimator.restart()
        self._common = []
        self._change_count = 0
        self._restart = self.acc.n_segments
        self.level_since_s = None

    def resampled(self, config: MonitorConfig) -> 'ModalMonitor':
        """A monitor for the same channels at another sample rate (``config``: its unset
        settings derived again for that rate), holding this one's baseline, tracks and
        alarm level: modal frequencies are the structure's, not the sampling's, so a
        lasting rate change must neither relearn the baseline nor clear a raised level.
        Its windows start afresh (no data at the old rate is mixed in)."""
        new = ModalMonitor(self.n_responses, self.n_inputs, config, self.channel_names)
        tracker = self.tracker
        tracker.baseline_windows = new.tracker.baseline_windows
        tracker.hops_per_window = new.tracker.hops_per_window
        new.tracker, new.detector = tracker, self.detector
        # the sequential test too: its baseline, charts and held alarm are the structure's
        for name in ('previous_baseline_modes', 'windows_analysed', 'hops_steady', 'last',
                     'level_since_s', 'overflow_pieces', 'last_overflow', 'sequential',
                     '_seq_last'):
            setattr(new, name, getattr(self, name))
        # the automatic window choice is for a baseline still to be learnt
        new._survey_pending = new._survey_pending and not tracker.baseline_ready
        new.health.origin_s = self.health.origin_s     # onsets from the stream's start
        new.reset_stream()
        return new

    def reset_stream(self):
        """Drop all buffered data; baseline and level are kept."""
        self.acc.reset()
        self._restart = 0
        self.estimator.restart()
        self._common = []
        # With a baseline, analyse again as soon as a short window is there.
        self._next_hop = self.n_fast if self.tracker.baseline_ready else self.n_long
        self._change_count = 0
        self._skip = self._phase_samples
        self.health.gap()
        if self.survey is not None:
            self.survey.drop_pending()

    def gap(self) -> None:
        """The stream skipped samples: only the partial segment is lost, windows go on
        (after the hop_phase's part of a hop: monitors that lost the same block keep their
        phases apart)."""
        self.acc.drop_pending()
        self.health.gap()
        if self.survey is not None:
            self.survey.drop_pending()
        self._skip = self._phase_samples
        self._fit_next = True      # the first hop after a gap reports a fitted window

    # -- data -----------------------------------------------------------------------------
    def add(self, block: np.ndarray, t_first_s: float | None = None,
            missing: np.ndarray | None = None) -> list['WindowResult']:
        """Append samples (n, n_channels); ``t_first_s`` is the first sample's time (s;
        default: continuous with the previous block); ``missing`` (n_channels,): samples
        of each channel dropped as NaN/inf just before this block (sensor health counts
        them). A NaN/inf in ``block`` is a gap of that channel only (stream.
        fill_channel_gaps), counted as missing too. Returns the WindowResults completed
        by this block (often none)."""
        fs = self.cfg.sample_rate_hz
        results = []
        # Feed in pieces so that each hop is analysed exactly at its boundary.
        # a NaN/inf sample is a gap on its channel only: bridged for the spectra, told
        # to sensor health as missing (which sets the channel aside while it keeps missing)
        block, lost = fill_channel_gaps(block, self._last_value)
        if lost.any():
            missing = lost if missing is None else np.asarray(missing) + lost
        if t_first_s is None and self._start_samples:
            t_first_s = self._samples_in / fs   # the accumulator's clock misses the left-out
        self._samples_in += len(block)
        if self.health.origin_s is None and len(block):   # onsets are said from here,
            self.health.origin_s = t_first_s or 0.0        # not from after the hop_phase
        if self._skip and len(block):          # hop_phase: this part is left out
            k = min(self._skip, len(block))
            self._skip -= k
            block = block[k:]
            if t_first_s is not None:
                t_first_s += k / fs
        self.health.add(block, t_first_s, missing)
        if len(block) and self.survey is not None:
            self.survey.add(block[:, self.outs])
            self._survey_fed += len(block)
            if self._survey_pending and self.survey.ready:
                self._choose_window()
            elif self._survey_pending and self._survey_fed > SURVEY_PATIENCE * \
                    SURVEY_SEGMENTS * self.survey.nperseg:      # gaps cut every segment
                self._survey_pending = False
                self.window_choice = (f'no survey verdict after {self._survey_fed} samples '
                                      f'(gaps): window {self.cfg.window_s:g} s kept')
        if len(block):
            varied = np.any(block != block[:1], axis=0)
            if self._last_value is not None:
                varied |= block[0] != self._last_value
            self._samples_seen += len(block)
            self._last_varied[varied] = self._samples_seen
            self._last_value = block[-1].copy()
        pos = 0
        while pos < len(block):
            more = self._next_hop - self.acc.n_segments
            need = self.acc.samples_until(more) if more > 0 else len(block)
            take = min(len(block) - pos, max(1, need))
            t = None if t_first_s is None else t_first_s + pos / fs
            try:
                self.acc.add(block[pos:pos + take], t)
            except SampleOverflowError as exc:
                # finite but overflowing samples (|x| ~ 1e300): the accumulator refused
                # them untouched, so they are skipped as a gap; baseline and level stay
                self.overflow_pieces += 1
                self.last_overflow = f'{exc}: skipped with the partial segment, a gap'
                self.gap()
            pos += take
            while self.acc.n_segments >= self._next_hop:
                r = self._analyse()
                if r is not None:
                    results.append(r)
                self._next_hop += self.hop_segments
        return results

    def healthy_outputs(self):
        """The response columns sensor health has not set aside (all of them when none)."""
        faulty = set(self.health.faulty())
        return [o for o in self.outs if o not in faulty]

    def _identify(self, spectra, band_hz=None, long_window=False):
        """Modes of ``spectra`` from the healthy response channels only; their shapes
        are put back on all the responses (zero where a channel was left out) with
        ``Mode.channels`` naming the measured ones, so the tracker compares shapes on
        the channels both sides hold (a zero in place of a faulty channel would read as
        a node of the mode, and its spectra as a structure)."""
        outs = self._healthy
        if not outs:
            return []
        modes = self._fit(spectra, outs, band_hz, long_window)
        if len(outs) == len(self.outs):
            return modes
        pos = np.array([self.outs.index(o) for o in outs])
        for m in modes:
            sub = np.zeros((len(self.outs), m.subspace.shape[1]), complex)
            sub[pos] = m.subspace
            shape = np.zeros(len(self.outs), complex)
            shape[pos] = m.shape
            m.shape, m.subspace, m.channels = shape, sub, pos
        return modes

    def _fit(self, spectra, outs, band_hz, long_window):
        band_hz = self.cfg.band_hz if band_hz is None else band_hz
        kept = [t.baseline_hz for t in self.tracker.tracks
                if not t.is_new and np.isfinite(t.baseline_hz)]
        return self.estimator.fit(spectra, outs, band_hz, long_window, kept)

    def _analyse(self):
        t_start = time.perf_counter()
        cpu_start = time.thread_time()
        a, c = self.acc, self.cfg
        self._healthy = self.healthy_outputs()     # once per window: health holds still
        n = a.n_segments
        restarted = steady = False
        if self.tracker.baseline_ready and n - max(self._restart, n - self.n_long) > self.n_fast:
            tracks = [t for t in self.tracker.tracks if not t.is_new and np.isfinite(t.freq_hz)]
            # the short window only serves to compare with the tracked modes: a method may
            # fit only the part of the band around them (and form only its lines)
            est = self.estimator
            band = est.short_band(c.band_hz, [t.freq_hz for t in tracks], c.gate)
            fast = self._identify(a.spectra(n - self.n_fast, n,
                                            band if est.band_lines_only else None), band)
            fast = self.harmonics.split(fast, self._lines)[0]
            links = self.tracker.link(tracks, fast)
            dev = max((abs(fast[b].freq_hz - tracks[t].freq_hz) / tracks[t].freq_hz * 100
                       for t, b in links), default=0.0)
            self._change_count = self._change_count + 1 if dev >= c.change_percent else 0
            if self._change_count >= 2:
                self._restart = n - self.n_fast
                self._change_count = 0
                self.estimator.restart()   # a change: forget what earlier data showed
                self._common = []
                restarted = True
            # steady: every tracked mode is where the short window sees it, nothing is
            # pending in the detector, the long window is whole and not blind; its fit
            # would only repeat the last one (it shares (hops-1)/hops of its data)
            steady = (not restarted and self._change_count == 0 and len(links) == len(tracks)
                      and self.detector.quiet() and self._blind_count == 0
                      and n - max(self._restart, n - self.n_long) >= self.n_long)
        hop, self._hops = self._hops, self._hops + 1
        if steady and not self._fit_next and hop % c.steady_hops:
            self.hops_steady += 1
            return None
        self._fit_next = False
        start = max(self._restart, n - self.n_long, a.oldest_available())
        spectra = a.spectra(start, n)
        # the harmonic test reads the healthy responses: a hum on one cable is a sine too
        self.harmonics.feed(a, self._healthy or self.outs)
        self._lines = self.harmonics.recognise(spectra, self._healthy or self.outs)
        modes = self.harmonics.split(self._identify(spectra, long_window=True), self._lines)[0]
        t_data = (n - start) * a.step / c.sample_rate_hz
        for m in modes:
            m.freq_std_hz = window_uncertainty_hz(m, spectra, t_data, self.inp,
                                                  self._healthy)
        if self.tracker.baseline_ready or (n - start >= self.n_long
                                           and not self._learning_held()):
            report = self.tracker.update(modes, healthy=self.detector.quiet()
                                         and self._blind_count == 0)
        else:
            report = self.tracker.report()  # a baseline is learnt from full windows only
        severity = report.max_abs_shift_percent(c.significance_alpha, c.shift_floor_percent) \
            if report.baseline_ready else 0.0
        common = self._common_shift(report, a.segment_end_s(n - 1))
        if abs(common[0]) > t_quantile(c.significance_alpha, common[2]) * common[1]:
            severity = max(severity, abs(common[0]))
        t_end = a.segment_end_s(n - 1)
        length = t_end - a.segment_end_s(start) + a.nperseg / c.sample_rate_hz
        self._undo_fault_onsets()
        before = self.detector.level
        if report.baseline_ready:
            level = self.detector.update(severity, WARN if report.split_modes else None)
        else:
            level = self.detector.level
        blind = self._blind(spectra, modes, report)
        seq = self._sequential_update(report, hop, n - start >= self.n_long, learn=before == OK and level == OK
                                      and blind is None and self.detector.quiet())
        level = max(level, self._sequential_level(seq))
        if blind is not None:
            level = max(level, WARN)
        gaps = self.coverage_gaps()
        tracking_level = level
        if any(not g.excluded for g in gaps):     # a mode with energy left out: never OK
            level = max(level, WARN)
        if level != before or self.level_since_s is None:
            self.level_since_s = t_end
        self._levels.append((t_end, self.detector.level))
        self.windows_analysed += 1
        self.last = WindowResult(self.windows_analysed, t_end, length, modes, report, level,
                                 severity, time.perf_counter() - t_start, restarted, spectra,
                                 blind, gaps, common[:2], time.thread_time() - cpu_start,
                                 common[2], seq, harmonics=self._lines,
                                 tracking_level=tracking_level,
                                 sensor_faults=self.health.texts())
        return self.last

    def _undo_fault_onsets(self):
        """A channel named faulty since the last window was in the fits from the fault's
        onset until it was named (the hum or gain step that takes a few blocks to show):
        a level the detector raised after the fault's earliest possible onset
        (Fault.suspect_from_t_s) is taken back, and its count
        towards a raise dropped; the sensor explains those windows, not the structure.
        This window and the next ones leave the channel out (_identify)."""
        faults = self.health.faults
        new = [f for c, f in faults.items() if self._named.get(c) is not f]
        self._named = dict(faults)
        if not new:
            return
        onset = min(f.suspect_from_t_s for f in new)
        then = [lv for t, lv in self._levels if t < onset]
        self.detector.restore(then[-1] if then else OK)

    def _sequential_update(self, report, hop, whole, learn):
        """Feed this window's baseline-mode frequencies and their common shift to the
        sequential test (``whole`` long windows only: a shorter one after a restart
        scatters more than the baseline's). Each counts as (hops since the last one
        fed)/(hops per window) of an independent window, at most 1. ``learn``: the baseline may take
        this window (nothing else raised). Returns its output; a window not fed gets the
        last one (its alarms still hold), {} before any."""
        test = self.sequential
        if test is None or not report.baseline_ready:
            return {}
        if not whole:
            return self._seq_last
        per_window = max(1.0, self.n_long / self.hop_segments)
        weight = 1.0 if self._seq_hop is None else min(1.0, (hop - self._seq_hop) / per_window)
        self._seq_hop = hop
        values = {t.index: t.freq_hz for t in report.modes
                  if not t.is_new and t.missed == 0 and np.isfinite(t.freq_hz)}
        values['common'] = test.common_percent(values)
        self._seq_last = test.update(values, weight, learn)
        return self._seq_last

    def _sequential_level(self, seq):
        """WARN while the sequential test holds an alarm on any series ("persistent
        shift"), ERROR when such a series' shift is also at error_shift_percent."""
        level = OK
        for key, q in seq.items():
            if q['alarm']:
                pct = q['shift'] if key == 'common' else 100.0 * q['shift'] / q['baseline']
                level = max(level, ERROR if abs(pct) >= self.cfg.error_shift_percent
                            else WARN)
        return level

    def _common_shift(self, report, t_end):
        """The shift common to the modes, pooled over time, and its prediction-interval
        uncertainty: (mean, std, ν). The mean of the windows' pooled shifts
        (TrackReport.common_shift_percent) over the windows that ended within the last
        window_s. Their window parts average down over the data they cover: n windows
        ending over a span S cover W + S seconds, and a frequency estimate's variance
        falls as 1/T (window_uncertainty_hz), so now · W/(W + S); the baseline mean's
        error does not (one baseline for all of them): std = √(now·W/(W + S) + base).
        ν: Welch–Satterthwaite over the modes' parts estimated from the baseline scatter
        (latest window's weights). (nan, nan, nan) until the baseline is learnt."""
        nan3 = (float('nan'),) * 3
        if not report.baseline_ready:
            return nan3
        p = report.common_shift_percent(self.cfg.shift_floor_percent)
        if p is not None:
            self._common.append((t_end, p))
        W = self.cfg.window_s
        self._common = [x for x in self._common if x[0] > t_end - W + 1e-9]
        if not self._common:
            return nan3
        span = self._common[-1][0] - self._common[0][0]
        shrink = W / (W + span)
        pools = [x[1] for x in self._common]
        var = float(np.mean([q['now'] for q in pools]) * shrink
                    + np.mean([q['base'] for q in pools]))
        dof = welch_satterthwaite(var, [(dn * shrink + db, nu)
                                        for dn, db, nu in pools[-1]['terms']])
        return (float(np.mean([q['shift'] for q in pools])), float(np.sqrt(var)), dof)

    def static_blind_reason(self):
        """Why no window can ever see a mode with this configuration (None if it can)."""
        return nyquist_reasons(self.cfg.sample_rate_hz, self.cfg.band_hz)[0] or None

    def coverage_gaps(self) -> list:
        """The survey's peaks this monitor's band leaves out (survey.CoverageGaps; [] until
        the survey has its verdict). Judged again when the survey has new segments."""
        sv = self.survey
        if sv is None or not sv.ready:
            return []
        if self._gaps[1] != sv.n_segments:
            c = self.cfg
            given = {k: getattr(self.given_cfg, k) for k in DERIVED}

            def needed(f):
                return window_needed_s(f, c.sample_rate_hz, self.n_responses, self.method,
                                       c.overlap, given, c.window_max_s)
            self._gaps = (coverage(sv.peaks(), c.band_hz, 'band_hz' not in c.derived,
                                   c.window_s, needed), sv.n_segments)
        return self._gaps[0]

    def _learning_held(self) -> bool:
        """The baseline waits for the automatic window choice while the survey so far
        (its first segments, before the verdict) sees a peak below the band: a baseline
        learnt without that mode would be thrown away. Otherwise it learns at once, as
        without a survey (the same windows: the gearbox's learning is not delayed)."""
        if not self._survey_pending:
            return False
        sv = self.survey
        if self._partial[1] != sv.n_segments:
            low = any(p.freq_hz < self.cfg.band_hz[0] for p in sv.peaks())
            self._partial = (low, sv.n_segments)
        return self._partial[0]

    def _choose_window(self):
        """The automatic window choice (``window_auto``), once, at the survey's verdict:
        the window whose derived band tracks the lowest surveyed mode left out (at most
        window_max_s). The monitor is rebuilt in place by the rate-change path
        (``resampled``) with its baseline forgotten: learnt without that mode, it
        would not be the structure's."""
        self._survey_pending = False
        gaps = [g for g in self.coverage_gaps()
                if not g.excluded and g.peak.freq_hz < self.cfg.band_hz[0]]
        if not gaps:
            return
        c = self.cfg
        need = [g.window_needed_s for g in gaps]
        capped = not all(np.isfinite(need))
        window = c.window_max_s if capped else max(need)
        if window <= c.window_s:
            return
        low = min(g.peak.freq_hz for g in gaps)
        new = self.resampled(dataclasses.replace(self.given_cfg, window_s=window,
                                                 window_auto=False))
        new.reset_baseline(c.baseline_hz)
        new.survey = self.survey
        new.window_choice = (f'window {c.window_s:g} s -> {window:g} s (survey: mode near '
                             f'{low:.3g} Hz below the band {c.band_hz[0]:.3g} Hz)'
                             + (f', capped at window_max_s {c.window_max_s:g} s'
                                if capped else ''))
        self.__dict__.update(new.__dict__)

    def _blind(self, spectra, modes, report):
        """The reason this window is blind, or None: the status must not say OK then.
        Static reasons (band, dead channel, a smaller baseline) count at once; the others
        once they last a window's worth of hops."""
        static = self.static_blind_reason()
        if static:
            return static
        c = self.cfg
        f = spectra.freqs_hz
        faulty = set(self.health.faulty())
        reason = self._too_few_healthy(faulty)
        if reason:
            return reason
        # exact test on the raw samples: a channel that has not changed value for a whole
        # window (units differ between channels, so no power ratio can tell); one sensor
        # health set aside is not analysed, and is reported there
        dead = [i for i, n in enumerate(self._samples_seen - self._last_varied)
                if n >= c.window_s * c.sample_rate_hz and i not in faulty]
        if dead:
            names = ', '.join(self.channel_name(i) for i in dead)
            return f'silent or constant channel(s): {names}'
        base = [t for t in report.modes if not t.is_new]
        if report.baseline_ready and self.previous_baseline_modes > len(base):
            return (f'the baseline has {len(base)} mode(s), the previous one had '
                    f'{self.previous_baseline_modes}')
        reason = None
        if not modes:
            resp = np.sum(spectra.auto(self._healthy or self.outs), axis=1)
            k = int(np.argmax(resp[1:])) + 1 if len(resp) > 1 else 0
            if f[k] < c.band_hz[0]:
                reason = (f'no mode identified; the strongest response line, {f[k]:.3g} Hz, lies '
                          f'below the band ({c.band_hz[0]:.3g} Hz, set by the {c.window_s:g} s '
                          f'window): lengthen window_s')
            else:
                reason = (f'no mode identified in {c.band_hz[0]:.3g}-{c.band_hz[1]:.4g} Hz')
            if self._lines:       # the lines are the machine's, not the structure's
                reason += '; ' + harmonic_words(self._lines)
        elif not report.baseline_ready:
            tr = self.tracker
            if tr.window > tr.baseline_windows:   # learning past its planned length
                reason = (f'no mode seen in {tr.min_presence:.0%} of {tr.baseline_windows} '
                          f'windows: no baseline after {tr.window} windows')
        elif report.baseline_ready:
            if not base:
                reason = 'the baseline holds no mode'
            elif not any(t.missed == 0 and np.isfinite(t.freq_hz) for t in base):
                reason = 'no baseline mode identified'
        # persistence and hold: blind once it lasts a whole window's worth of hops (a
        # noisy window or two without a mode is not blindness), seeing again after
        # clear_windows windows with a mode (no flapping at the edge)
        if reason:
            self._blind_count += 1
            self._seeing_count = 0
            if self._blind_count >= max(c.raise_windows, self.n_long // self.hop_segments):
                self._blind_held = reason
            elif self._blind_held:
                self._blind_held = reason
        else:
            self._seeing_count += 1
            if self._seeing_count >= c.clear_windows:
                self._blind_count = 0
                self._blind_held = None
        return self._blind_held

    def _too_few_healthy(self, faulty):
        """Why the channels left after sensor health cannot see the modes (None if they
        can): a faulty measured input (no FRF without it), or fewer than half of the
        responses healthy (the modes' shapes are then seen on a minority of the points,
        and the other channels' median level that judges gain steps is itself suspect)."""
        if not faulty:
            return None
        names = ', '.join(self.health.faults[i].text() for i in sorted(faulty))
        if self.estimator.needs_input and any(i < self.n_inputs for i in faulty):
            return f'input channel faulty, no FRF: {names}'
        left = len(self.outs) - len(faulty & set(self.outs))
        if 2 * left < len(self.outs):
            return (f'too few healthy channels: {left} of {len(self.outs)} responses '
                    f'left ({names})')
        return None

    def channel_name(self, i):
        """Name of column ``i`` of the samples (given names, else 'input' / 'response k')."""
        if self.channel_names is not None and i < len(self.channel_names):
            return self.channel_names[i]
        if i < self.n_inputs:
            return 'input' if self.n_inputs == 1 else f'input {i + 1}'
        return f'response {i - self.n_inputs + 1}'
