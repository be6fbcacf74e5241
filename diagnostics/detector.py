"""Level detector with persistence and hysteresis (no flapping between levels).

Severity x per window (here: the largest |frequency shift| in percent) is
compared with raise thresholds  warn < error.  A level is entered only after
``raise_windows`` consecutive windows at or above its threshold, and left
only after ``clear_windows`` consecutive windows below ``hysteresis`` × that
threshold (a dead band): noise hovering around a threshold cannot toggle the
level window after window.
"""
OK, WARN, ERROR = 0, 1, 2
NAMES = {OK: 'OK', WARN: 'WARN', ERROR: 'ERROR'}


class LevelDetector:
    """OK / WARN / ERROR from a severity value, with persistence and hysteresis.

    Parameters
    ----------
    warn_threshold, error_threshold : float
        Raise thresholds (same unit as the severity).
    raise_windows : int
        Consecutive windows needed to enter a higher level.
    clear_windows : int
        Consecutive windows needed to leave a level.
    hysteresis : float
        Clear threshold as a fraction of the raise threshold (0 < h ≤ 1).
    """

    def __init__(self, warn_threshold: float, error_threshold: float, raise_windows: int,
                 clear_windows: int, hysteresis: float) -> None:
        # no defaults here: MonitorConfig holds them (warn/error_shift_percent, ...)
        if not 0 < warn_threshold < error_threshold:
            raise ValueError('need 0 < warn_threshold < error_threshold')
        if not 0 < hysteresis <= 1:
            raise ValueError('hysteresis must be in (0, 1]')
        self.thresholds = {WARN: float(warn_threshold), ERROR: float(error_threshold)}
        self.raise_windows = max(1, int(raise_windows))
        self.clear_windows = max(1, int(clear_windows))
        self.hysteresis = float(hysteresis)
        self.reset()

    def reset(self) -> None:
        """Go back to OK with nothing counted."""
        self.level = OK
        self._above = {WARN: 0, ERROR: 0}
        self._below = 0
        self.transitions = 0

    def restore(self, level: int) -> None:
        """Take back what windows since some instant did.

        The level is set to ``level`` (if lower) and no window counts towards a raise
        (the monitor, when those windows held a sensor fault not yet named).
        """
        if level < self.level:
            self.level = level
            self.transitions += 1
        self._above = {WARN: 0, ERROR: 0}
        self._below = 0

    def quiet(self) -> bool:
        """Tell whether at OK with no window counting towards a raise."""
        return self.level == OK and not any(self._above.values())

    def update(self, severity: float, force_level: int | None = None) -> int:
        """Feed one window's severity; returns the (possibly changed) level.

        ``force_level`` raises the candidate to at least that level (e.g. WARN
        for a new mode) with the same persistence rules.
        """
        for lv, thr in self.thresholds.items():
            hit = severity >= thr or (force_level is not None and force_level >= lv)
            self._above[lv] = self._above[lv] + 1 if hit else 0
        target = self.level
        for lv in (ERROR, WARN):
            if lv > self.level and self._above[lv] >= self.raise_windows:
                target = lv
                break
        if target == self.level and self.level > OK:
            forced = force_level is not None and force_level >= self.level
            if severity < self.hysteresis * self.thresholds[self.level] and not forced:
                self._below += 1
            else:
                self._below = 0
            if self._below >= self.clear_windows:
                # Step down to the highest level whose clear band the value is still above.
                target = OK
                for lv in (WARN,):
                    if lv < self.level and severity >= self.hysteresis * self.thresholds[lv]:
                        target = lv
        if target != self.level:
            self.level = target
            self._below = 0
            self.transitions += 1
        return self.level
