"""Mode tracking across analysis windows, a baseline, frequency shifts and new modes.

Each window's identified modes are linked to the tracked modes by solving an
assignment problem (scipy.optimize.linear_sum_assignment) on the cost

    c = |f − f_t| / (g·f_t) + w_mac · (1 − MAC)

where f_t is the tracked mode's latest frequency, g the relative gate
(pairs outside it cannot link) and MAC the modal assurance criterion of the
shapes; a tracked repeated pair (multiplicity 2) uses the subspace MAC, cos²
of the angle between a shape and the pair's plane, so any combination of the
pair links. Because f_t follows the latest estimate, slow drifts (10 % over
many windows) keep their identity.

Baseline: learned as the median frequency of each mode over the first
``baseline_windows`` windows (modes seen in fewer than ``min_presence`` of
them are dropped), or given from a model (``baseline_hz``). Then per mode

    shift % = 100 (f − f0) / f0,      stiffness ratio = (f / f0)²

(for a stiffness-proportional change, ω ∝ √k); a shift is significant by a two-sided
prediction-interval test of the window against the baseline mean, Student t on
Welch–Satterthwaite degrees of freedom (TrackedMode.significance_threshold_hz). An
identified mode that links
to no tracked mode in ``new_mode_windows`` consecutive windows after the
baseline is a *new* mode, reported as such; one within the gate of a baseline mode is a
*split* of it (a crack on one planet splits the repeated planet pair and makes one of it
visible), the kind that raises WARN. No mode is new if it matches a baseline mode's frequency
(same_mode_percent, or within its significance threshold: a second estimate of that mode)
or a mode seen while learning but too rarely to enter the baseline (then it is tracked as
that mode, not new). A learnt baseline comes from a few windows, and a mode identified in
half the windows is missed by five of them one time in 32: for ``confirm_windows``
independent windows after it, a mode first seen while the monitor is healthy is one of the
healthy structure the baseline missed (``missed_by_baseline``: tracked, never a new mode or
a split, not tested). A pre-existing mode seen in a fraction p of independent windows stays
unseen by n of them with probability (1 − p)^n: 30 leave a 20 % mode unseen once in 800.
"""
import copy
import functools
import statistics
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from scipy.optimize import linear_sum_assignment

from cm_base.arrays import ComplexArray
from diagnostics.modal_id import Mode, mac, subspace_mac


def shape_mac(basis: ComplexArray, mode: Mode, pair: bool) -> float:
    """Return the MAC of ``mode``'s shape to a tracked shape ``basis`` (channels x k).

    The subspace MAC when ``pair`` (a repeated root), on the channels the mode measured
    only (``Mode.channels``: sensor health left the others out of its fit).
    """
    rows = getattr(mode, 'channels', None)
    shape = mode.shape if rows is None else mode.shape[rows]
    basis = basis if rows is None else basis[rows]
    return subspace_mac(basis, shape) if pair else mac(basis[:, 0], shape)


def welch_satterthwaite(total_var: float, parts: Iterable[tuple[float, float]]) -> float:
    """Return the effective degrees of freedom of a sum of variances, ``total_var``.

    Its estimated parts are ``parts`` = [(variance, its degrees of freedom)] (the others
    are known): ν = V² / Σ v_i²/ν_i (Welch–Satterthwaite). ∞ when no part is estimated.
    """
    d = sum(v * v / nu for v, nu in parts if v > 0 and np.isfinite(nu))
    return float(total_var * total_var / d) if d > 0 else float('inf')


def t_quantile(alpha: float, dof: float) -> float:
    """Return the two-sided Student t quantile t_{ν, 1−α/2} (the normal one for ν = ∞).

    ν is rounded down to 3 significant digits (a slightly larger quantile) so that the
    values can be cached: scipy's t.ppf is slow for a call on every mode of every window.
    """
    if not np.isfinite(dof) or dof > 1e7:
        return _t_quantile(float(alpha), float('inf'))
    step = 10.0 ** (np.floor(np.log10(max(dof, 1e-3))) - 2)
    return _t_quantile(float(alpha), float(max(np.floor(dof / step) * step, 1e-3)))


@functools.lru_cache(maxsize=4096)
def _t_quantile(alpha: float, dof: float) -> float:
    from scipy.stats import norm, t
    if dof == float('inf'):
        return float(norm.ppf(1.0 - alpha / 2.0))
    return float(t.ppf(1.0 - alpha / 2.0, dof))


class ShiftVariance(NamedTuple):
    """Parts of the variance of f − f0 (Hz²) in the prediction-interval test.

    See TrackedMode.shift_variance.
    """

    now: float          # this window's scatter, s² + σ_w²
    base: float         # the baseline mean's own error
    data_now: float     # of ``now``, the part estimated from the baseline's scatter s_b
    data_base: float    # of ``base``, the same
    dof_base: float     # degrees of freedom of those estimated parts (n_eff − 1)

    @property
    def total(self) -> float:
        """The whole variance, now + base (Hz²)."""
        return self.now + self.base


@dataclass
class TrackedMode:
    """One tracked mode; ``freq_hz`` is NaN while it is not seen."""

    index: int
    baseline_hz: float
    freq_hz: float
    damping_ratio: float
    subspace: np.ndarray | None = field(repr=False, default=None)
    multiplicity: int = 1
    is_new: bool = False
    baseline_std_hz: float = float('nan')   # scatter of the baseline windows (sample std)
    baseline_n: int = 0                     # baseline windows the mode was seen in
    baseline_n_eff: float = float('nan')    # of them independent (windows overlap)
    baseline_freq_std_hz: float = float('nan')  # RMS of the baseline windows' own σ_w
    freq_std_hz: float = float('nan')       # this window's estimate: spread over model orders
    missed: int = 0
    baseline_subspace: np.ndarray | None = field(repr=False, default=None)   # shape(s) when learnt
    mac_baseline: float = float('nan')      # MAC of this window's shape to the baseline's
    missed_by_baseline: bool = False        # a healthy mode the baseline's windows missed
    history: list[float] = field(default_factory=list, repr=False)
    std_history: list[float] = field(default_factory=list, repr=False)

    @property
    def shift_percent(self) -> float:
        """The shift from the baseline (% of it)."""
        return 100.0 * (self.freq_hz - self.baseline_hz) / self.baseline_hz

    def shift_variance(self, floor_percent: float = 0.02) -> ShiftVariance | None:
        """Return the variance of f − f0 (Hz²) for the prediction-interval test.

        None when nothing is known (a model baseline not yet seen), else a ShiftVariance
        (now, base, data_now, data_base, ν_b):

        * now  = s² + σ_w²: this window's scatter, s = max(s_b, ``floor_percent`` of f0)
          the baseline windows' sample std (scatter beyond the model's) and σ_w this
          window's own uncertainty (``freq_std_hz``, monitor.window_uncertainty_hz);
        * base = (s² + σ̄_b²)/n_eff: the error of the baseline mean itself, σ̄_b the RMS
          of the baseline windows' σ_w and n_eff the independent windows among the n it
          was learnt from (overlapping windows share data: n_eff = 1 + (n − 1)·hop/W,
          ModeTracker ``hops_per_window``); 0 for a model baseline;
        * data_now, data_base: the parts of now and base estimated from the data's s_b
          (0 when the floor or the model terms set s), with ν_b = n_eff − 1 degrees of
          freedom; the σ_w and floor terms are model uncertainties (ν = ∞).
        """
        sb = self.baseline_std_hz if self.baseline_n >= 2 else float('nan')
        sw = self.freq_std_hz
        if not (np.isfinite(sb) or np.isfinite(sw)):
            return None
        floor = floor_percent / 100.0 * self.baseline_hz
        data = bool(np.isfinite(sb) and sb > floor)
        s2 = max(sb if np.isfinite(sb) else 0.0, floor) ** 2
        sw2 = sw ** 2 if np.isfinite(sw) else 0.0
        n_eff = self.baseline_n_eff if self.baseline_n >= 2 and \
            np.isfinite(self.baseline_n_eff) else float('inf')
        sbw2 = self.baseline_freq_std_hz ** 2 if np.isfinite(self.baseline_freq_std_hz) else sw2
        base = (s2 + sbw2) / n_eff if np.isfinite(n_eff) else 0.0
        nu_b = max(n_eff - 1.0, 1e-3) if np.isfinite(n_eff) else float('inf')
        return ShiftVariance(s2 + sw2, base, s2 if data else 0.0,
                             s2 / n_eff if data and np.isfinite(n_eff) else 0.0, nu_b)

    def shift_std_hz(self, floor_percent: float = 0.02) -> float:
        """Return the standard uncertainty of f − f0 (Hz): √(now + base), NaN if unknown."""
        v = self.shift_variance(floor_percent)
        return float('nan') if v is None else float(np.sqrt(v.total))

    def significance_threshold_hz(self, alpha: float = 1e-3,
                                  floor_percent: float = 0.02) -> float:
        """Return the smallest |f − f0| (Hz) that is significant at level ``alpha``.

        The two-sided prediction-interval test of a new window against the baseline mean,
        with a Student t quantile on Welch–Satterthwaite's effective degrees of freedom,

            t_{ν, 1−α/2} · √(now + base),
            ν = (now + base)² / ((data_now + data_base)² / ν_b)

        (shift_variance; ν = ∞, the normal quantile, when s_b is not above its floor).
        The baseline's scatter s_b comes from n_eff ≈ 1.5 independent windows by default,
        so it is itself uncertain: when it dominates, ν is small and the quantile grows.
        0 when nothing is known: then only the percentage threshold applies.
        """
        v = self.shift_variance(floor_percent)
        if v is None:
            return 0.0
        dof = welch_satterthwaite(v.total, [(v.data_now + v.data_base, v.dof_base)])
        return float(t_quantile(alpha, dof) * np.sqrt(v.total))

    @property
    def stiffness_ratio(self) -> float:
        """(f/f0)², the stiffness relative to the baseline's."""
        return (self.freq_hz / self.baseline_hz) ** 2


@dataclass
class TrackReport:
    """The tracker's state after one window."""

    window: int
    baseline_ready: bool
    modes: list[TrackedMode]       # by index
    new_modes: list[TrackedMode]   # flagged new in this report (still present)
    unlinked: list[Mode]           # identified modes not linked this window
    split_modes: list[TrackedMode] = field(default_factory=list)   # new modes within the gate of a
    #                        baseline mode: a split of it, the ones that raise WARN

    def stiffness_ratio_estimate(self) -> float:
        """Return the median (f/f0)² over the seen baseline modes (NaN if none is seen)."""
        r = [m.stiffness_ratio for m in self.modes
             if not m.is_new and np.isfinite(m.freq_hz)]
        # statistics.median: the same middle value as np.median, without numpy's ~30 us
        # per call on a handful of modes (every status of every node of a fleet asks)
        return float(statistics.median(r)) if r else float('nan')

    def common_shift_percent(self, floor_percent: float = 0.02) -> dict[str, Any] | None:
        """Return the shift common to the modes estimated in this window.

        The inverse-variance weighted mean s of their shifts % (weights 1/(now + base) of
        TrackedMode.shift_variance, in %²), with its variance split as that test splits
        it. A stiffness change of the whole structure moves every mode the same way
        (Rayleigh quotient: ω² ∝ k), so pooling the modes' shifts detects a change that
        each mode alone is too uncertain to show. Returns a dict: shift, now and base
        (%², the pooled window part and baseline-mean part) and terms, per mode
        (c² now_data, c² base_data, ν_b) with c the mode's normalised weight (for the
        Welch–Satterthwaite degrees of freedom); None when no baseline mode is seen.
        """
        rows = []
        for m in self.modes:
            if m.is_new or m.missed or not np.isfinite(m.freq_hz):
                continue
            v = m.shift_variance(floor_percent)
            if v is None or not v.total > 0:
                continue
            k = (100.0 / m.baseline_hz) ** 2                # Hz² -> %²
            rows.append((m.shift_percent, k * v.now, k * v.base, k * v.data_now,
                         k * v.data_base, v.dof_base))
        if not rows:
            return None
        w = np.array([1.0 / (r[1] + r[2]) for r in rows])
        c = w / w.sum()
        return dict(shift=float(np.dot(c, [r[0] for r in rows])),
                    now=float(np.dot(c * c, [r[1] for r in rows])),
                    base=float(np.dot(c * c, [r[2] for r in rows])),
                    terms=[(ci * ci * r[3], ci * ci * r[4], r[5]) for ci, r in zip(c, rows)])

    def max_abs_shift_percent(self, alpha: float | None = None,
                              floor_percent: float = 0.02) -> float:
        """Return the largest |shift %| of the seen baseline modes.

        With ``alpha``, only of the shifts significant in the prediction-interval test (TrackedMode.significance_threshold_hz)
        and estimated in this very window (a mode not seen keeps its last estimate, which
        must not count again: persistence needs fresh evidence in every window). The n
        modes tested in a window are one family: each is tested at α/n (Bonferroni), so
        the chance that any healthy mode passes is at most α per window.
        """
        seen = [m for m in self.modes if not m.is_new and np.isfinite(m.freq_hz)]
        if alpha is not None:
            seen = [m for m in seen if m.missed == 0]
            a = alpha / max(1, len(seen))
            seen = [m for m in seen if abs(m.freq_hz - m.baseline_hz) >
                    m.significance_threshold_hz(a, floor_percent)]
        s = [abs(m.shift_percent) for m in seen]
        return max(s) if s else 0.0


def _new_modes(tracks: Iterable[TrackedMode]) -> list[TrackedMode]:
    """Return the tracks that are new modes seen now.

    Not in the baseline, not a healthy mode the baseline missed.
    """
    return [t for t in tracks if t.is_new and not t.missed_by_baseline
            and np.isfinite(t.freq_hz)]


class ModeTracker:
    """Links identified modes window by window; see the module docstring.

    Parameters
    ----------
    gate : relative frequency gate for linking (0.15 = ±15 %).
    mac_weight : weight of (1 − MAC) in the link cost.
    min_mac : links with a MAC below this are refused (shapes known on both sides).
    baseline_windows : windows used to learn the baseline.
    min_presence : fraction of baseline windows a mode must appear in.
    new_mode_windows : consecutive windows before an unlinked mode is reported new.
    max_missed : windows a tracked mode may be unseen before its frequency reads NaN.
    baseline_hz : baseline frequencies from a model (skips learning).
    confirm_windows : independent windows after a learnt baseline during which a mode first
        seen (while ``update``'s ``healthy``) is one the baseline missed, not new (0: none).
    hops_per_window : window length over hop (consecutive windows share data): the n
        baseline windows hold n_eff = min(n, 1 + (n − 1)/hops_per_window) independent
        ones (TrackedMode.shift_variance); 1 = disjoint windows.
    """

    def __init__(self, gate: float = 0.15, mac_weight: float = 1.0, min_mac: float = 0.5,
                 baseline_windows: int = 5, min_presence: float = 0.6,
                 new_mode_windows: int = 3, max_missed: int = 3,
                 baseline_hz: Iterable[float] | None = None, shape_smoothing: float = 0.3,
                 same_mode_percent: float = 0.5, hops_per_window: float = 1.0,
                 confirm_windows: float = 0) -> None:
        self.gate = gate
        self.mac_weight = mac_weight
        self.min_mac = min_mac
        self.baseline_windows = baseline_windows
        self.min_presence = min_presence
        self.new_mode_windows = new_mode_windows
        self.max_missed = max_missed
        self.shape_smoothing = shape_smoothing
        self.same_mode_percent = same_mode_percent
        if not hops_per_window >= 1.0:
            raise ValueError(f'hops_per_window must be >= 1, got {hops_per_window!r}')
        self.hops_per_window = float(hops_per_window)
        self.confirm_windows = float(confirm_windows)
        self.model_baseline_hz = None if baseline_hz is None else list(baseline_hz)
        self.reset()

    def reset(self, baseline_hz: Iterable[float] | None = None) -> None:
        """Forget the baseline; learn it again (or take ``baseline_hz``)."""
        if baseline_hz is not None:
            self.model_baseline_hz = list(baseline_hz)
        self.window = 0
        self.tracks: list[TrackedMode] = []
        # (freq_hz, count, mode) of unlinked modes after the baseline
        self._candidates: list[tuple[float, int, Mode]] = []
        self._learning: list[list[Mode]] = []   # per-window identified modes while learning
        self._known: list[TrackedMode] = []     # modes seen while learning, too rarely for the baseline
        self.baseline_ready = False
        self._confirm_left = 0.0   # independent windows of the confirmation still to come
        if self.model_baseline_hz:
            self.tracks = [TrackedMode(i, f, float('nan'), float('nan'))
                           for i, f in enumerate(sorted(self.model_baseline_hz))]
            self.baseline_ready = True

    @property
    def learning_windows(self) -> int:
        """Windows collected so far towards the baseline."""
        return len(self._learning)

    # -- linking ---------------------------------------------------------------------------
    def link(self, tracks: Sequence[TrackedMode],
             modes: Sequence[Mode]) -> list[tuple[int, int]]:
        """Assign modes to tracks: list of (track_pos, mode_pos)."""
        if not tracks or not modes:
            return []
        big = 1e6
        C = np.full((len(tracks), len(modes)), big)
        for a, t in enumerate(tracks):
            ref = t.freq_hz if np.isfinite(t.freq_hz) else t.baseline_hz
            for b, m in enumerate(modes):
                d = abs(m.freq_hz - ref) / (self.gate * ref)
                if d > 1.0:
                    continue
                if t.subspace is not None and len(m.shape) == t.subspace.shape[0]:
                    q = shape_mac(t.subspace, m, t.multiplicity > 1)
                    if q < self.min_mac:
                        continue
                    C[a, b] = d + self.mac_weight * (1.0 - q)
                else:
                    C[a, b] = d
        rows, cols = linear_sum_assignment(C)
        return [(r, c) for r, c in zip(rows, cols) if C[r, c] < big]

    def _apply(self, track: TrackedMode, mode: Mode) -> None:
        assert mode.subspace is not None   # Mode.__post_init__ always sets it
        track.freq_hz = mode.freq_hz
        track.damping_ratio = mode.damping_ratio
        track.freq_std_hz = getattr(mode, 'freq_std_hz', float('nan'))
        track.missed = 0
        b = track.baseline_subspace
        track.mac_baseline = float('nan') if b is None or b.shape[0] != len(mode.shape) else \
            shape_mac(b, mode, b.shape[1] > 1)
        track.history.append(mode.freq_hz)
        track.std_history.append(track.freq_std_hz)
        del track.history[:-50]
        del track.std_history[:-50]
        if track.multiplicity > 1 and mode.multiplicity == 1 and track.subspace is not None \
                and track.subspace.shape[0] == len(mode.shape):
            pass  # one vector of a known pair's plane (only one of the pair seen): keep the plane
        elif getattr(mode, 'channels', None) is not None and track.subspace is not None \
                and track.subspace.shape[0] == len(mode.shape):
            pass  # measured on some channels only (sensor health): keep the whole shape
        elif track.subspace is None or track.subspace.shape[0] != len(mode.shape) \
                or mode.multiplicity != track.multiplicity:
            track.subspace = mode.subspace.copy()
            track.multiplicity = mode.multiplicity
        elif track.multiplicity == 1:
            # Smooth the shape; align the phase first (shapes are defined up to a complex scale).
            old = track.subspace[:, 0]
            ph = np.vdot(old, mode.shape)
            new = mode.shape * (np.conj(ph) / abs(ph) if abs(ph) > 0 else 1.0)
            s = (1 - self.shape_smoothing) * old + self.shape_smoothing * new
            track.subspace = (s / np.linalg.norm(s))[:, None]
        else:
            track.subspace = mode.subspace.copy()

    # -- one window ------------------------------------------------------------------------
    def update(self, modes: Iterable[Mode], healthy: bool = True) -> TrackReport:
        """Feed the modes identified in one window; returns a TrackReport.

        ``healthy``: nothing else is raised (a mode first seen then, while the baseline
        is being confirmed, is one the baseline missed).
        """
        self.window += 1
        modes = sorted(modes, key=lambda m: m.freq_hz)
        if not self.baseline_ready:
            self._learning.append(modes)
            self._learn_step(modes)
            if len(self._learning) >= self.baseline_windows:
                self._finish_baseline()
            return TrackReport(self.window, self.baseline_ready, self._snapshot(), [], [])
        links = self.link(self.tracks, modes)
        linked_t = {a for a, _ in links}
        linked_m = {b for _, b in links}
        for a, b in links:
            self._apply(self.tracks[a], modes[b])
        for a, t in enumerate(self.tracks):
            if a not in linked_t:
                t.missed += 1
                if t.missed > self.max_missed:
                    t.freq_hz = float('nan')
        unlinked = [m for b, m in enumerate(modes) if b not in linked_m]
        self._update_candidates([m for m in unlinked if not self._moving_copy(m)],
                                missed=healthy and self._confirm_left > 0)
        self._confirm_left -= 1.0 / self.hops_per_window
        snap = self._snapshot()
        new = _new_modes(snap)
        return TrackReport(self.window, True, snap, new, unlinked,
                           [t for t in new if self._near_baseline_mode(t.freq_hz)])

    def report(self) -> TrackReport:
        """Return the current state as a TrackReport, without feeding a window."""
        snap = self._snapshot()
        return TrackReport(self.window, self.baseline_ready, snap, _new_modes(snap), [])

    def _snapshot(self) -> list[TrackedMode]:
        """Return copies of the tracks as they are now (later windows must not change a report)."""
        return [copy.copy(t) for t in self.tracks]

    def _learn_step(self, modes: Sequence[Mode]) -> None:
        """While learning: provisional tracks follow the modes (so shapes are known)."""
        links = self.link(self.tracks, modes)
        used = {b for _, b in links}
        for a, b in links:
            self._apply(self.tracks[a], modes[b])
        for b, m in enumerate(modes):
            if b not in used:
                t = TrackedMode(len(self.tracks), m.freq_hz, float('nan'), float('nan'))
                self._apply(t, m)
                self.tracks.append(t)

    def _finish_baseline(self) -> None:
        n = len(self._learning)
        often = [len(t.history[-n:]) >= self.min_presence * n for t in self.tracks]
        if not any(often):
            # no mode seen often enough (e.g. start-up windows without one): a baseline
            # holding no mode is none; keep learning over the latest n windows
            self._learning.pop(0)
            return
        keep: list[TrackedMode] = []
        for t, enough in zip(self.tracks, often):
            seen = t.history[-n:]
            if enough or len(seen) >= 2:
                self._learnt(t, seen, t.std_history[-len(seen):])
                (keep if enough else self._known).append(t)
        keep.sort(key=lambda t: t.baseline_hz)
        for i, t in enumerate(keep):
            t.index = i
        self.tracks = keep
        self.baseline_ready = True
        self._learning = []
        self._confirm_left = self.confirm_windows

    def _learnt(self, t: TrackedMode, seen: Sequence[float], stds: Sequence[float]) -> None:
        """Set the baseline of track ``t`` from its estimates ``seen`` in the learning windows.

        Their own uncertainties are ``stds``: median, sample std, independent windows.
        """
        n = len(seen)
        t.baseline_hz = float(np.median(seen))
        t.baseline_n = n
        t.baseline_std_hz = float(np.std(seen, ddof=1)) if n > 1 else float('nan')
        t.baseline_n_eff = float(min(n, 1.0 + (n - 1) / self.hops_per_window))
        s = np.asarray(stds, float)
        s = s[np.isfinite(s)]
        t.baseline_freq_std_hz = float(np.sqrt(np.mean(s * s))) if len(s) else float('nan')
        t.baseline_subspace = None if t.subspace is None else t.subspace.copy()

    def _moving_copy(self, mode: Mode, min_mac: float = 0.8) -> bool:
        """Tell whether ``mode`` has the shape of a tracked mode within the gate.

        The same mode caught mid-step (a window holding data from before and after a
        change shows it twice), not a new one.
        """
        for t in self.tracks:
            ref = t.freq_hz if np.isfinite(t.freq_hz) else t.baseline_hz
            if t.subspace is None or abs(mode.freq_hz - ref) > self.gate * ref:
                continue
            if len(mode.shape) == t.subspace.shape[0] and \
                    shape_mac(t.subspace, mode, True) >= min_mac:
                return True
        return False

    def _near_baseline_mode(self, freq_hz: float) -> bool:
        """Tell whether within the linking gate of a baseline mode still being seen.

        A split of that mode (the crack that makes one of a repeated pair visible), not
        merely a mode the baseline never resolved, nor one near a baseline pole never
        seen again (noise).
        """
        return any(not t.is_new and t.missed <= self.max_missed and
                   abs(freq_hz - t.baseline_hz) <= self.gate * t.baseline_hz
                   for t in self.tracks)

    def _matches_baseline(self, freq_hz: float) -> bool:
        """Tell whether a baseline mode is at this frequency.

        A baseline mode at this frequency (within same_mode_percent, or not significantly
        apart from it, within its half-power bandwidth): a second estimate of that mode,
        e.g. both members of a repeated pair resolved in one window, never a new mode.
        Beyond the bandwidth (2ζ, at least 1 %) it is another mode, however uncertain the
        baseline: a baseline from n_eff ~ 1.5 windows had a threshold of 9 Hz at 16 Hz
        (Student t on a fraction of a degree of freedom) and hid a mode 9 % below it.
        """
        for t in self.tracks:
            if t.is_new:
                continue
            d = abs(freq_hz - t.baseline_hz)
            z = t.damping_ratio if np.isfinite(t.damping_ratio) else 0.0
            band = max(0.01, 2.0 * min(max(z, 0.0), 0.05)) * t.baseline_hz
            if d <= self.same_mode_percent / 100.0 * t.baseline_hz or \
                    d <= min(t.significance_threshold_hz(), band):
                return True
        return False

    def _update_candidates(self, unlinked: Iterable[Mode], missed: bool = False) -> None:
        """Make tracks of the unlinked modes seen in ``new_mode_windows`` consecutive windows.

        New ones, or (``missed``) modes the baseline missed.
        """
        nxt = []
        for m in unlinked:
            if self._matches_baseline(m.freq_hz):
                continue
            known = next((k for k in self._known if abs(m.freq_hz - k.baseline_hz) <=
                          max(0.02 * k.baseline_hz, k.significance_threshold_hz())), None)
            if known is not None:
                # seen while learning, too rarely to enter the baseline: it is that mode,
                # back again (not new); tracked from now on against its learnt frequency
                self._known.remove(known)
                known.index = len(self.tracks)
                self._apply(known, m)
                self.tracks.append(known)
                continue
            count = 1
            for f, c, _ in self._candidates:
                if abs(m.freq_hz - f) <= 0.01 * f:
                    count = c + 1
                    break
            if count >= self.new_mode_windows:
                t = TrackedMode(len(self.tracks), m.freq_hz, float('nan'), float('nan'),
                                is_new=True, missed_by_baseline=missed)
                self._apply(t, m)
                self.tracks.append(t)
            else:
                nxt.append((m.freq_hz, count, m))
        self._candidates = nxt
