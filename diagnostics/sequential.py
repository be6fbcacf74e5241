"""Sequential detection of small lasting shifts in a series of window estimates.

One window judged alone sees a shift only when it is several window scatters σ_w
wide. A shift that lasts adds evidence with every new window; Page's CUSUM sums it:
with z_n the n-th estimate's deviation from the baseline in units of σ_w,

    S⁺_n = max(0, S⁺_{n−1} + w_n (z_n − k)),   S⁻_n = max(0, S⁻_{n−1} + w_n (−z_n − k)),

alarm when S⁺ or S⁻ reaches h. k is the reference value (half the shift the chart is
tuned for), w_n the window's weight in independent windows (below). One chart is
optimal for the shift 2k only, so each series runs one chart per reference in
REFERENCES_SIGMA (a multi-chart CUSUM, close to the generalised likelihood ratio over
the shift size), all sharing the false-alarm budget.

Threshold: Siegmund's approximation of the average run length (ARL) of a one-sided
chart on N(μ, 1) increments (Siegmund, Sequential Analysis, 1985, §X.2),

    ARL(μ) ≈ (exp(−2Δb) + 2Δb − 1) / (2Δ²),   Δ = μ − k,  b = h + 1.166,

(b² for Δ = 0), solved for h at μ = 0. False alarms of the charts add up (rates of rare
events), so each of the 2·(charts)·(series) one-sided charts gets the ARL
``arl_windows``·2·charts·series, and the monitor as a whole about ``arl_windows``.

Overlap: windows every hop share most of their data, their estimates are correlated.
Each estimate counts as w = (hops since the previous one) / (hops per window) of an
independent window (at most 1), so the increments of one window length add up to one
independent window's worth of evidence and variance, and the ARL is counted in
independent windows. The same weights make the baseline's effective number of windows.

Baseline: a running weighted mean and variance of each series while healthy, from
the tracker's baseline on; it keeps improving until CAP_WINDOWS independent windows
and is frozen whenever any chart is above FREEZE_FRACTION of its threshold or any
alarm is held (it never learns the change it is testing). Once armed, a window enters
the baseline only QUARANTINE_WINDOWS later; while frozen the windows waiting are held,
and an alarm (or ``learn`` False) drops them: a change's first windows, before its
charts rise, would otherwise be learnt and pull the baseline towards the change
(dropping them at every freeze instead would empty the queue whenever one of the many
charts neared half its threshold, and the baseline would hardly ever improve). The
test is armed once the baseline holds ARM_WINDOWS independent windows; its standard
error σ_w/√n_eff is taken as a margin on k (a baseline one standard error off leaves
the false-alarm rate at or below the stated one).

Latch: an alarm holds until the mean of the last L = CLEAR_WINDOWS independent
windows' estimates has stayed within 2σ_w/√L + σ_w/√n_eff of the baseline (two
standard errors of that mean, plus the baseline's) for another L windows in a row, or
until ``reset``. A lasting shift of 1 σ_w sits about 3 standard errors of that mean
outside the band.
"""
import functools
import math
from collections.abc import Callable, Hashable
from typing import Any

import numpy as np
from scipy.optimize import brentq

from cm_base.arrays import FloatArray

# floor(key, baseline) -> the smallest σ_w of that series, in its own unit
Floor = Callable[[Hashable, float], float]

# Reference values k (units of σ_w): the charts tuned for shifts of 1, 2 and 5 σ_w.
REFERENCES_SIGMA = (0.5, 1.0, 2.5)
# Mean independent windows between false alarms of one monitor (all its series and
# charts): 1e5 windows of the default 10 s = 1e6 s, one false alarm per ~278 hours of
# stream (the per-window test allows 2e-3 per hop of 1 s: one per ~500 s).
FALSE_ALARM_WINDOWS = 1e5
ARM_WINDOWS = 30.0          # baseline windows (independent) before the test is armed
CAP_WINDOWS = 720.0         # the baseline stops improving there (2 h at 10 s windows)
FREEZE_FRACTION = 0.5       # learning stops while a chart is above this part of h
QUARANTINE_WINDOWS = 20.0   # once armed, a window is learnt only this much later
CLEAR_WINDOWS = 30.0        # independent windows averaged, and held inside, to clear
SIEGMUND_OVERSHOOT = 1.166  # ρ: mean overshoot of a Gaussian random walk, 2·0.583


def siegmund_arl(h: float, k: float, mean: float = 0.0) -> float:
    """Return the average run length (windows) of the one-sided CUSUM max(0, S + z − k) ≥ h.

    On z ~ N(``mean``, 1): Siegmund's approximation (module docstring).
    """
    d = float(mean) - float(k)
    b = float(h) + SIEGMUND_OVERSHOOT
    if abs(d) < 1e-9:
        return b * b
    x = 2.0 * d * b
    if -x > 700.0:
        return float('inf')
    return float((math.exp(-x) + x - 1.0) / (2.0 * d * d))


@functools.lru_cache(maxsize=256)
def cusum_threshold(arl: float, k: float) -> float:
    """Return the threshold h (units of σ_w) of a one-sided CUSUM of reference ``k``.

    The one whose ARL on healthy N(0, 1) increments is ``arl`` windows (siegmund_arl
    solved for h).
    """
    if not (arl > 1.0 and k > 0.0):
        raise ValueError('need arl > 1 and k > 0')
    return float(brentq(lambda h: siegmund_arl(h, k) - arl, 0.0, 10.0 + arl / k))


def chart_thresholds(arl_windows: float, n_series: int,
                     references: tuple[float, ...] = REFERENCES_SIGMA) -> FloatArray:
    """Return the thresholds h (units of σ_w) of each reference's one-sided charts.

    When ``n_series`` series, each with two sides and len(references) charts, share
    the ARL ``arl_windows``; shape (len(references),).
    """
    per_chart = float(arl_windows) * 2 * len(references) * max(1, int(n_series))
    return np.array([cusum_threshold(per_chart, k) for k in references])


def ideal_delay_windows(shift_sigma: float, arl_windows: float) -> float:
    """Return Lorden's bound for the mean delay (independent windows) to a shift.

    Of any test with that false-alarm ARL, to a shift of ``shift_sigma`` σ_w:
    2·ln(ARL)/δ² (the log-likelihood ratio gains δ²/2 per window and must reach about
    ln ARL).
    """
    return 2.0 * math.log(arl_windows) / float(shift_sigma) ** 2


def cusum_step(pos: FloatArray, neg: FloatArray, z: float | FloatArray, k: FloatArray,
               weight: float = 1.0) -> tuple[FloatArray, FloatArray]:
    """Take one step of the two-sided charts (module docstring); arrays broadcast.

    Returns
    -------
    pos, neg : ndarray
        The new (S⁺, S⁻).
    """
    return (np.maximum(0.0, pos + weight * (z - k)), np.maximum(0.0, neg + weight * (-z - k)))


class _Series:
    """Running baseline (weighted mean and variance) and charts of one series."""

    def __init__(self, n_charts: int) -> None:
        self.n_eff = 0.0        # Σw: independent windows in the baseline
        self.mean = float('nan')
        self._m2 = 0.0          # Σw (x − mean)²
        self.pos = np.zeros(n_charts)
        self.neg = np.zeros(n_charts)
        self.latched = False
        self.recent: list[tuple[float, float]] = []    # (weight, value) of the last
        #                                                   CLEAR_WINDOWS windows
        self.pending: list[tuple[float, float]] = []   # (weight, value) waiting QUARANTINE_WINDOWS to be learnt
        self.inside = 0.0       # windows in a row with their mean back inside the band

    def learn(self, x: float, w: float) -> None:
        # West's weighted update of mean and sum of squares
        if self.n_eff == 0.0:
            self.mean, self.n_eff, self._m2 = x, w, 0.0
            return
        n = self.n_eff + w
        d = x - self.mean
        self.mean += d * w / n
        self._m2 += w * d * (x - self.mean)
        self.n_eff = n

    @property
    def std(self) -> float:
        """Window-to-window scatter σ_w of the healthy series (NaN below 2 windows)."""
        if self.n_eff < 2.0:
            return float('nan')
        return math.sqrt(self._m2 / (self.n_eff - 1.0))

    def recent_mean(self) -> tuple[float, float]:
        w = sum(a for a, _ in self.recent)
        return sum(a * x for a, x in self.recent) / w if w > 0 else float('nan'), w


class SequentialShiftTest:
    """Multi-chart CUSUM on several series of window estimates, with their baselines.

    Parameters
    ----------
    arl_windows : float
        Mean independent windows between false alarms, all series together.
    references : tuple of float
        Reference values k of the charts (units of σ_w).
    arm_windows, cap_windows, freeze_fraction, clear_windows, quarantine_windows : float
        As the module constants of the same names.
    floor : callable or None
        floor(key, baseline) → the smallest σ_w of that series, in its own unit (a
        constant series is not exact); None: no floor.

    ``update`` takes a dict series key → value (NaN: not estimated in this window) and the
    window's weight; a key seen for the first time starts its own baseline.
    """

    def __init__(self, arl_windows: float = FALSE_ALARM_WINDOWS,
                 references: tuple[float, ...] = REFERENCES_SIGMA,
                 arm_windows: float = ARM_WINDOWS,
                 cap_windows: float = CAP_WINDOWS, freeze_fraction: float = FREEZE_FRACTION,
                 clear_windows: float = CLEAR_WINDOWS,
                 quarantine_windows: float = QUARANTINE_WINDOWS,
                 floor: Floor | None = None) -> None:
        if not arl_windows > 1.0:
            raise ValueError('arl_windows must be > 1')
        self.arl_windows = float(arl_windows)
        self.k = np.asarray(references, dtype=float)
        self.arm_windows = float(arm_windows)
        self.cap_windows = float(cap_windows)
        self.freeze_fraction = float(freeze_fraction)
        self.clear_windows = float(clear_windows)
        self.quarantine_windows = float(quarantine_windows)
        self.floor = floor
        self.reset()

    def reset(self) -> None:
        """Forget every baseline, chart and latch (the operator's baseline reset)."""
        self.series: dict[Hashable, _Series] = {}

    def thresholds(self) -> FloatArray:
        """Return the current chart thresholds h (one per reference), for the series known now."""
        return chart_thresholds(self.arl_windows, len(self.series), tuple(self.k))

    def _sigma(self, key: Hashable, s: _Series) -> float:
        f = 0.0 if self.floor is None else self.floor(key, s.mean)
        sd = s.std
        return max(sd, f) if np.isfinite(sd) else float('nan')

    def common_percent(self, values: dict[Hashable, float]) -> float:
        """Return the shift common to the series, % of their baselines.

        Σ c_i·100 (x_i − m_i)/m_i with c_i ∝ (m_i/σ_i)² normalised over the series
        estimated now (inverse-variance weights: a stiffness change of the whole
        structure moves every mode the same relative way, Rayleigh quotient ω² ∝ k). NaN
        with fewer than two such series.
        """
        rows = []
        for key, x in values.items():
            s = self.series.get(key)
            if s is None or not np.isfinite(x) or not s.mean:
                continue
            sig = self._sigma(key, s)
            if np.isfinite(sig) and sig > 0:
                rows.append((100.0 * (x - s.mean) / s.mean, (s.mean / sig) ** 2))
        if len(rows) < 2:
            return float('nan')
        c = np.array([r[1] for r in rows])
        return float(np.dot(c / c.sum(), [r[0] for r in rows]))

    def update(self, values: dict[Hashable, float], weight: float = 1.0,
               learn: bool = True) -> dict[Hashable, dict[str, Any]]:
        """Feed one window's estimates.

        Parameters
        ----------
        values : dict
            Series key → value (NaN: not estimated in this window).
        weight : float
            The window's weight in independent windows.
        learn : bool
            False keeps every baseline as it is (e.g. while another detector holds a
            level).

        Returns
        -------
        dict
            Per key, a dict: ``shift`` (value − baseline), ``sigma`` (σ_w),
            ``baseline``, ``baseline_se`` (σ_w/√n_eff), ``n_eff``, ``z``, ``statistic``
            (largest S/h over the charts and sides: ≥ 1 is an alarm), ``armed`` and
            ``alarm`` (latched).
        """
        w = float(min(max(weight, 0.0), 1.0))
        for key in values:
            if key not in self.series:
                self.series[key] = _Series(len(self.k))
        h = self.thresholds()
        out = {}
        for key, s in self.series.items():
            x = float(values.get(key, float('nan')))
            sig = self._sigma(key, s)
            armed = s.n_eff >= self.arm_windows and np.isfinite(sig) and sig > 0
            z = (x - s.mean) / sig if armed and np.isfinite(x) else float('nan')
            if np.isfinite(z):
                se = 1.0 / math.sqrt(s.n_eff)
                s.pos, s.neg = cusum_step(s.pos, s.neg, z, self.k + se, w)
                if np.any(s.pos >= h) or np.any(s.neg >= h):
                    s.latched = True
                if s.latched:
                    self._clear(s, x, w, sig)
            stat = float(max(np.max(s.pos / h), np.max(s.neg / h)))
            out[key] = dict(shift=x - s.mean, sigma=sig, baseline=s.mean,
                            baseline_se=sig / math.sqrt(s.n_eff) if s.n_eff > 0 else
                            float('nan'), n_eff=s.n_eff, z=z, statistic=stat, armed=armed,
                            alarm=s.latched)
        quiet = not any(s.latched or (np.any(s.pos >= self.freeze_fraction * h) or
                                      np.any(s.neg >= self.freeze_fraction * h))
                        for s in self.series.values())
        held = self.any_alarm()
        for key, s in self.series.items():
            x = float(values.get(key, float('nan')))
            if held or not learn:
                s.pending = []
            elif quiet and np.isfinite(x) and s.n_eff < self.cap_windows and w > 0:
                if not out[key]['armed']:
                    s.learn(x, w)
                    continue
                s.pending.append((w, x))
                while sum(a for a, _ in s.pending[1:]) >= self.quarantine_windows:
                    s.learn(*reversed(s.pending.pop(0)))
        return out

    def _clear(self, s: _Series, x: float, w: float, sigma: float) -> None:
        """Clear a latched alarm once the series is back.

        The mean of the last clear_windows' estimates, within two of its standard errors
        (plus the baseline's) of the baseline for another clear_windows in a row, clears
        the alarm and the charts.
        """
        s.recent.append((w, x))
        while sum(a for a, _ in s.recent[1:]) >= self.clear_windows:
            s.recent.pop(0)
        m, total = s.recent_mean()
        band = sigma * (2.0 / math.sqrt(self.clear_windows) + 1.0 / math.sqrt(s.n_eff))
        if total >= self.clear_windows and abs(m - s.mean) <= band:
            s.inside += w
        else:
            s.inside = 0.0
        if s.inside >= self.clear_windows:
            s.latched = False
            s.pos[:] = 0.0
            s.neg[:] = 0.0
            s.recent = []
            s.inside = 0.0

    def any_alarm(self) -> bool:
        """Tell whether any series holds an alarm."""
        return any(s.latched for s in self.series.values())
