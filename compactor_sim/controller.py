"""Compactor controllers: fixed settings (the baseline) and the smart compactor.

The smart compactor is the seed paper's concept (§1, §4: "identifies the
ground and adjusts the compaction way"), made concrete with the measured
values a roller has (ARCHITECTURE §7): drum stiffness kB and CMV per window, the
lift-off share, and the peak particle velocity at the wall from a sensor on
the structure. It never reads the true density.

Per segment of the lane (``segment_m`` long) it keeps the kB of every pass:

* **identify**: each segment's kB after n passes is matched to calibration
  strips of the expected kinds of ground (GroundClass: kB and density per
  pass); the nearest class gives the ground and, from its kB curve, the
  estimated degree of compaction; the segment then gets that class's recipe
  (the strip's setting: soft ground slower and harder, since a longer load
  compacts more, the time constant of paper Fig. 2b). Each kind of ground has
  strips at its recipe and at the small amplitude a wall leaves; a segment is
  matched to those run at the amplitude nearest to its own. kB no longer rising
  (gain < ``saturation_gain`` per pass) → more amplitude, up to what the wall
  allows.
* **target reached**: the estimated degree reaches the target plus
  ``target_margin`` (the estimate scatters), or kB stops rising at the
  largest amplitude allowed → the segment is done; it
  is rolled over with the vibration off and at full speed (energy saved, no
  over-compaction).
* **wall**: if the wall PPV of a window exceeds ``ppv_margin``·limit, the
  amplitude is cut in proportion to the excess at once and capped for that
  segment and every segment nearer the wall, and (with PPV ∝ distance^-n)
  for those farther away; before any measurement the amplitude is already
  capped within ``wall_caution_m`` of the wall by the same law; where even
  the smallest amplitude is too much, the drum rolls statically. A segment
  whose amplitude the wall holds below 0.8 of its recipe runs slower
  (``speed_capped_m_s``: more load cycles per metre instead).
* **lift-off** (once per segment and pass): jumping (lift-off share above
  ``liftoff_max``) → amplitude down by a fifth, not below ``jump_floor`` of
  the recipe; double jump or chaotic motion (the window's operating mode,
  measures.operating_mode) → also higher frequency.
* only steady windows count (measures of the run-up, a turnaround and the
  first window are not taken).
* **stop**: when a pass ends and every segment is done, or the pass budget is used
  (also when Simulation.run's budget ends the run: ``end_run``); the status then
  reads 'target reached' if every segment is done or, still rolling, estimated at
  the target, else 'pass budget used'.
"""
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from compactor_sim.drum import AMPLITUDE_MIN_MM, Settings
from compactor_sim.measures import DOUBLE_JUMP

if TYPE_CHECKING:   # the scene imports this module; the hints only
    from compactor_sim.scene import GroundClass, Window


class FixedController:
    """Baseline: one setting for the whole run (never stops by itself)."""

    def __init__(self, settings: Settings) -> None:
        self.settings = Settings(**vars(settings)).validate()
        self.status = 'compacting'

    def initial_settings(self) -> Settings:
        """Return a copy of the one setting, to start with."""
        return Settings(**vars(self.settings))

    def update(self, window: 'Window', sim: Any) -> Settings | None:
        """Return the one setting, whatever the window measured."""
        return self.settings


class SmartController:
    """Smart compactor (see the module docstring). Units: Hz, mm, m/s, mm/s.

    ``ground_classes``: GroundClass calibrations (kB and degree of compaction
    per pass at each class's recipe setting) of the kinds of ground expected on site.
    """

    def __init__(self, lane_m: tuple[float, float], ground_classes: Sequence['GroundClass'],
                 target_doc: float = 0.95, ppv_limit_mm_s: float = 20.0,
                 wall_x_m: float | None = None, segment_m: float = 0.5,
                 nominal: Settings = Settings(30.0, 1.2, 1.0),
                 amplitude_max_mm: float = 1.8, amplitude_min_mm: float = AMPLITUDE_MIN_MM,
                 speed_fast_m_s: float = 1.5, saturation_gain: float = 0.02,
                 liftoff_max: float = 0.6, ppv_margin: float = 0.7, target_margin: float = 0.013,
                 ppv_decay: float = 1.35, wall_caution_m: float = 3.0,
                 max_passes: int = 12, speed_capped_m_s: float = 0.4,
                 jump_floor: float = 0.75) -> None:
        x0, x1 = lane_m
        self.x0, self.x1 = float(x0), float(x1)
        if not ground_classes:
            raise ValueError('need at least one ground class')
        self.classes = list(ground_classes)
        self.target = float(target_doc)
        self.target_margin = float(target_margin)   # the estimate scatters by about this much
        self.segment_m = float(segment_m)
        self.nseg = max(1, int(math.ceil((self.x1 - self.x0) / self.segment_m)))
        self.ppv_limit = float(ppv_limit_mm_s)
        self.wall_x_m = wall_x_m
        self.nominal = Settings(**vars(nominal)).validate()
        self.a_max = float(amplitude_max_mm)
        self.a_min, self.v_fast = float(amplitude_min_mm), float(speed_fast_m_s)
        self.saturation_gain = float(saturation_gain)
        self.liftoff_max = float(liftoff_max)
        self.ppv_margin = float(ppv_margin)
        self.ppv_decay = float(ppv_decay)
        self.max_passes = int(max_passes)
        self.speed_capped = float(speed_capped_m_s)
        n = self.nseg
        self.cap = np.full(n, self.a_max)          # amplitude the wall allows (mm)
        if wall_x_m is not None:
            # before any measurement: PPV ∝ A·d^-n, nominal amplitude allowed from caution_m on
            d = np.abs(wall_x_m - (self.x0 + (np.arange(n) + 0.5) * self.segment_m))
            self.cap = np.minimum(self.cap, self.nominal.amplitude_mm
                                  * np.minimum(1.0, d / wall_caution_m) ** ppv_decay)
        self.amp = np.full(n, self.nominal.amplitude_mm)
        self.freq = np.full(n, self.nominal.frequency_hz)
        self.speed = np.full(n, self.nominal.speed_m_s)
        self.done = np.zeros(n, bool)
        self.ground: list[str | None] = [None] * n   # identified class name per segment
        self.doc_estimate = np.full(n, np.nan)
        self.kb_history: list[list[float]] = [[] for _ in range(n)]   # median kB per vibrating pass
        self._kb_now: list[list[float]] = [[] for _ in range(n)]
        # median amplitude of those windows (mm)
        self.amp_history: list[list[float]] = [[] for _ in range(n)]
        self._amp_now: list[list[float]] = [[] for _ in range(n)]
        self._corrected = np.full(n, -1)           # pass of the last lift-off correction
        self.amp_recipe = np.full(n, self.nominal.amplitude_mm)   # the class recipe's (mm)
        self.jump_floor = float(jump_floor)
        self._pass = 0
        self._seg: int | None = None
        self.status = 'compacting'
        self.log: list[tuple[int, int, str]] = []

    def initial_settings(self) -> Settings:
        """Return a copy of the nominal setting, to start with."""
        return Settings(**vars(self.nominal))

    def set_target(self, target_doc: float) -> None:
        """Change the target at run time: segments are re-judged at their next pass."""
        self.target = float(target_doc)
        self.done[:] = False
        self.status = 'compacting'

    def segment_of(self, x_m: float) -> int:
        """Return the index of the lane segment holding position ``x_m`` (m), clamped."""
        return int(min(self.nseg - 1, max(0, (x_m - self.x0) // self.segment_m)))

    def _distance(self, x_m: float) -> float:
        """Distance to the wall (m); far away when there is none."""
        return 1e3 if self.wall_x_m is None else abs(self.wall_x_m - x_m)

    def identify(self, kb_history: Sequence[float],
                 amplitude_mm: float | None = None) -> tuple['GroundClass', float]:
        """(class, estimated degree of compaction) from a segment's kB per pass.

        The class is the calibration whose kB after the same number of passes
        is nearest in ratio, among the strips run at the amplitude nearest to
        ``amplitude_mm`` (the segment's last pass; all strips if None); the
        degree is the mean of the one read off that class's kB curve and the
        one its calibration strip had after as many passes (kB alone scatters
        from window to window), interpolated in log amplitude between the
        ground's strips when the amplitude lies between theirs.
        """
        n = len(kb_history)
        k = kb_history[-1]
        pool = self.classes
        if amplitude_mm:     # kB depends on the amplitude: strips run at the nearest one
            near = min(abs(math.log(c.settings[1] / amplitude_mm)) for c in pool)
            pool = [c for c in pool if abs(math.log(c.settings[1] / amplitude_mm)) <= near + 1e-9]
        best = min(pool, key=lambda c: abs(math.log(
            max(k, 1e-3) / max(c.kb_by_pass[min(n, len(c.kb_by_pass)) - 1], 1e-3))))
        def estimate(c: 'GroundClass') -> float:
            by_pass: float = c.doc_by_pass[min(n, len(c.doc_by_pass)) - 1]
            return 0.5 * (c.degree_from_kb(k) + by_pass)
        doc = estimate(best)
        # between two strips of that ground (amplitudes a1 < amplitude < a2): interpolate
        # the estimates in log amplitude
        if amplitude_mm:
            same = sorted((c for c in self.classes if c.name == best.name),
                          key=lambda c: c.settings[1])
            lo = [c for c in same if c.settings[1] <= amplitude_mm]
            hi = [c for c in same if c.settings[1] > amplitude_mm]
            if lo and hi:
                a1, a2 = lo[-1].settings[1], hi[0].settings[1]
                t = math.log(amplitude_mm / a1) / math.log(a2 / a1)
                doc = (1.0 - t) * estimate(lo[-1]) + t * estimate(hi[0])
        return best, doc

    def _close_pass(self) -> None:
        """End of a pass: fold the windows' kB into each segment's history and decide."""
        for s in range(self.nseg):
            if self._kb_now[s]:
                self.kb_history[s].append(float(np.median(self._kb_now[s])))
                self.amp_history[s].append(float(np.median(self._amp_now[s])))
                self._kb_now[s], self._amp_now[s] = [], []
                self._decide(s)

    def _decide(self, s: int) -> None:
        h = self.kb_history[s]
        if self.done[s] or not h or not math.isfinite(h[-1]):
            return
        cls, doc = self.identify(h, self.amp_history[s][-1])
        self.ground[s], self.doc_estimate[s] = cls.name, doc
        if doc >= self.target + self.target_margin:
            self.done[s] = True
            self.log.append((self._pass, s, f'{cls.name}: target reached (est. {doc:.3f})'))
            return
        if len(h) >= 3:
            gain = 0.5 * (h[-1] - h[-3]) / max(h[-3], 1e-9)     # per pass, over two passes
            if gain < self.saturation_gain:
                # no more gain at this setting: more amplitude if the wall allows, else stop
                if self.amp[s] < 0.95 * self.cap[s] and self.amp[s] < self.nominal.amplitude_mm:
                    self.amp[s] = min(self.cap[s], self.amp[s] * 1.25)
                    self.log.append((self._pass, s, 'saturated: more amplitude'))
                else:
                    self.done[s] = True
                    self.log.append((self._pass, s, 'saturated'))
                return
        # the identified ground's recipe (its calibration strip's setting), within the caps
        f, a, v = cls.settings
        self.freq[s], self.speed[s] = f, v
        self.amp[s] = min(self.cap[s], a)
        self.amp_recipe[s] = a
        if self.amp[s] < 0.8 * a:      # the wall cuts the amplitude: load longer instead
            self.speed[s] = min(v, self.speed_capped)

    def _pass_ended(self, passes: int) -> bool:
        """Judge the pass that ended (``passes`` done); True when the run should stop.

        The status then says why.
        """
        self._pass = passes
        self._close_pass()
        if self.done.all() or self._pass >= self.max_passes:
            # at the budget's end a segment still rolling counts if its estimate reached
            # the target itself (the margin only guards the decision to stop early)
            reached = self.done | (self.doc_estimate >= self.target)
            self.status = 'target reached' if reached.all() else 'pass budget used'
            return True
        return False

    def end_run(self, passes: int) -> None:
        """Judge the last pass as its end would be: the run stopped after ``passes`` passes.

        Simulation.run's budget stopped it before a window of the next pass could tell.
        """
        if passes != self._pass:
            self._pass_ended(passes)

    def update(self, w: 'Window', sim: Any) -> Settings | None:
        """Next settings from one measurement window, or None to stop."""
        if w.passes != self._pass and self._pass_ended(w.passes):
            return None
        s = self.segment_of(w.x_m)
        st = w.settings
        vibrating = st.amplitude_mm > 0
        steady = vibrating and w.steady
        if steady and math.isfinite(w.kb_mn_m) and self._seg == s:
            self._kb_now[s].append(w.kb_mn_m)
            self._amp_now[s].append(st.amplitude_mm)
        # wall guard: amplitude down in proportion to the excess PPV (PPV ∝ A), at once;
        # capped for this segment and those nearer the wall, and with the attenuation
        # PPV ∝ d^-n (n = ppv_decay) for the segments farther away
        amp_now = None
        if vibrating and w.wall_ppv_mm_s > self.ppv_margin * self.ppv_limit:
            amp_now = max(self.a_min, st.amplitude_mm * self.ppv_margin * self.ppv_limit
                          / w.wall_ppv_mm_s)
            if st.amplitude_mm <= self.a_min:
                amp_now = 0.0                  # even the smallest amplitude is too much here
            d_now = self._distance(w.x_m)
            for t in range(self.nseg):
                d_t = self._distance(self.x0 + (t + 0.5) * self.segment_m)
                if d_t <= d_now:
                    lim = amp_now
                else:
                    lim = max(amp_now, self.a_min) * (d_t / max(d_now, 0.1)) ** self.ppv_decay
                self.cap[t] = min(self.cap[t], lim)
                self.amp[t] = min(self.amp[t], self.cap[t])
                if self.cap[t] < self.a_min:
                    self.done[t] = True
        # jumping: one correction per segment and pass (a pass holds several windows)
        jumping = steady and w.mode >= DOUBLE_JUMP            # double jump or chaotic
        first = self._corrected[s] != self._pass
        if first and steady and (w.liftoff > self.liftoff_max or jumping):   # less amplitude
            # down by a fifth, not below jump_floor of the recipe: the ground still needs load
            floor = self.jump_floor * self.amp_recipe[s]
            self.amp[s] = max(self.a_min, min(self.amp[s], max(floor, st.amplitude_mm * 0.8)))
            self._corrected[s] = self._pass
        if first and jumping:                                  # and faster
            self.freq[s] = min(50.0, self.freq[s] + 5.0)
        self._seg = s
        if self.done[s] or self.cap[s] <= 0.0:
            return Settings(self.nominal.frequency_hz, 0.0, self.v_fast)
        amp = min(self.amp[s], self.cap[s])
        if amp_now is not None:
            amp = min(amp, amp_now)
        if amp < self.a_min:
            return Settings(self.nominal.frequency_hz, 0.0, self.v_fast)
        return Settings(float(self.freq[s]), float(amp), float(self.speed[s]))
