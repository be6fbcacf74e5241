"""The diagnostics' panels of the report image (cm_base.plugins.ReportSection; the
plugin names ``REPORT``; drawn by condition_monitoring_sim.report).

Panels (each says 'no data' when the bag lacks its topics):

* tracked modal frequencies over time (the modal tracking status on /diagnostics) with
  the true ones (gearbox/true_modes) and the fault onset (first change of the truth);
* estimated FRF magnitude before and after the fault (gearbox/frf);
* the channel-health strip: one row per channel the diagnostics node judges, coloured
  by its sensor-health condition over time (the status's ``sensor_channels`` and
  ``sensor_faults``, diagnostics/sensor_health.py).

The first diagnostics node of the recording is drawn (a bag has no scenario), with the
truth and FRF of the first namespace that has them. Imported only when a report is
drawn (it reads ROS messages); matplotlib only when a panel is drawn.
"""
from typing import Any

import numpy as np

from cm_base.messages import msg_to_scalars, msg_to_table
from cm_base.plugins import ReportPanel, ReportSection
from cm_base.status import MODAL_TRACKING, SENSOR_HEALTH, status_kind, status_node
from diagnostics.run_summary import TRUTH_TOPIC, modes_of
from diagnostics.sensor_health import HEALTH_STATES, health_strip, parse_fault_text

FRF_TOPIC = 'gearbox/frf'
DIAGNOSTICS_TOPIC = '/diagnostics'

# the strip's colours, in sensor_health.HEALTH_STATES' order (healthy, then each kind)
HEALTH_COLOURS = dict(zip(HEALTH_STATES, ('#4daf4a', '#999999', '#377eb8', '#e41a1c',
                                          '#f781bf', '#ff7f00', '#984ea3', '#a65628')))


class DiagnosticsSeries:
    """What the diagnostics' panels draw, collected from one recording's messages.

    ``series()`` is a dict: ``truth`` [(t_s, {label: value})], ``estimates`` {mode index:
    [(t_s, Hz)]}, ``frf`` [(t_s, table, columns)], ``levels`` [(t_s, level)] of the
    modal tracking status, ``health`` [(t_s, channel names, {name: fault kind})] and
    ``onset_s`` (first change of the true modes, s, or None); times in s since the
    recording's start.
    """

    def __init__(self) -> None:
        self._out: dict[str, Any] = {'truth': [], 'estimates': {}, 'frf': [], 'levels': [],
                                     'health': []}
        self._first_ns: dict[str, str] = {}

    def add(self, topic: str, namespace: str, t_s: float, msg: Any) -> None:
        """Take one message (LayoutError / ValueError: a malformed one, skipped)."""
        if topic == TRUTH_TOPIC:
            if self._first_ns.setdefault('truth', namespace) == namespace:
                self._out['truth'].append((t_s, msg_to_scalars(msg)))
        elif topic == FRF_TOPIC:
            if self._first_ns.setdefault('frf', namespace) == namespace:
                self._out['frf'].append((t_s, *msg_to_table(msg)))
        else:
            for st in msg.status:
                self._status(t_s, st)

    def _status(self, t_s: float, st: Any) -> None:
        # the first diagnostics node (a bag has no scenario), by task
        kind = status_kind(st.name)
        if kind == MODAL_TRACKING:
            self._first_ns.setdefault('diag', status_node(st.name))
        if status_node(st.name) != self._first_ns.get('diag'):
            return
        if kind == SENSOR_HEALTH:
            _health_entry(self._out['health'], t_s, {kv.key: kv.value for kv in st.values})
        if kind != MODAL_TRACKING:
            return
        self._out['levels'].append((t_s, st.level[0] if isinstance(st.level, bytes)
                                    else st.level))
        values = {}
        for kv in st.values:
            try:
                values[kv.key] = float(kv.value)
            except ValueError:
                continue
        for i, hz in modes_of(values).items():
            self._out['estimates'].setdefault(i, []).append((t_s, hz))

    def series(self) -> dict[str, Any]:
        """The collected series (see the class), the fault onset found from the truth."""
        return {**self._out, 'onset_s': _onset(self._out['truth'])}


def _health_entry(health: list[Any], t_s: float, values: dict[str, str]) -> None:
    """Append (t_s, channel names, {name: condition}) of one status that carries sensor
    health (a node without it, or before its first block, adds nothing)."""
    names = [c for c in values.get('sensor_channels', '').split(',') if c]
    faults = {}
    for text in filter(None, values.get('sensor_faults', '').split('; ')):
        try:
            name, kind = parse_fault_text(text)
        except ValueError:
            continue
        faults[name] = kind
    if names or faults:
        health.append((t_s, names + [c for c in faults if c not in names], faults))


def _onset(truth: list[Any]) -> float | None:
    """Time (s) of the first change of the true modal frequencies, or None."""
    prev = None
    for t, values in truth:
        modes = tuple(round(v, 6) for v in modes_of(values).values())
        if prev is not None and modes != prev:
            return float(t)
        prev = modes
    return None


def draw_modes(fig: Any, ax: Any, d: dict[str, Any]) -> bool:
    """The tracked modal frequencies (Hz) over time, the truth dashed, the onset red."""
    if not (d['estimates'] or d['truth']):
        return False
    for i, series in sorted(d['estimates'].items()):
        t, f = np.array(series).T
        ax.plot(t, f, '.', ms=4, label=f'mode {i} estimated')
    if d['truth']:
        tt = np.array([t for t, _ in d['truth']])
        keys = [f'mode_{i}_hz' for i in modes_of(d['truth'][-1][1])]
        for k in keys:
            ax.step(tt, [v.get(k, np.nan) for _, v in d['truth']], 'k--', lw=0.8,
                    where='post', label='true' if k == keys[0] else None)
    if d['onset_s'] is not None:
        ax.axvline(d['onset_s'], color='r', lw=1, label=f"fault {d['onset_s']:.1f} s")
    ax.set_xlabel('time since start of recording (s)')
    ax.set_ylabel('natural frequency (Hz)')
    ax.legend(fontsize=7, ncol=2)
    return True


def draw_frf(fig: Any, ax: Any, d: dict[str, Any]) -> bool:
    """The last estimated FRF magnitude before the fault and the last after it."""
    if not d['frf']:
        return False
    onset = d['onset_s']
    before = [x for x in d['frf'] if onset is None or x[0] < onset]
    after = [x for x in d['frf'] if onset is not None and x[0] >= onset]
    for label, pick in (('before fault', before[-1] if before else None),
                        ('after fault', after[-1] if after else None)):
        if pick is None:
            continue
        t, table, cols = pick
        f = table[:, cols.index('freq_hz')]
        mags = [c for c in cols if c.endswith('_magnitude')]
        mag = np.sqrt(np.mean([table[:, cols.index(c)] ** 2 for c in mags], axis=0))
        ax.semilogy(f, mag, label=f'{label} (t={t:.0f} s)')
    ax.set_xlabel('frequency (Hz)')
    ax.set_ylabel('|H1| RMS over response channels (rad/(N m))')
    ax.legend(fontsize=8)
    return True


def draw_health(fig: Any, ax: Any, d: dict[str, Any]) -> bool:
    """The channel-health strip (see draw_health_strip)."""
    if not d['health']:
        return False
    draw_health_strip(ax, d['health'])
    return True


def draw_health_strip(ax: Any, health: list[Any]) -> Any:
    """Draw the channel-health strip of the series' ``health`` on ``ax``; returns the
    mesh (its array is the codes as drawn)."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch
    edges, names, codes = health_strip(health)
    colours = list(HEALTH_COLOURS.values())
    mesh = ax.pcolormesh(edges, np.arange(len(names) + 1), codes, shading='flat',
                         cmap=ListedColormap(colours), vmin=-0.5, vmax=len(colours) - 0.5)
    ax.set_yticks(np.arange(len(names)) + 0.5, names, fontsize=7)
    ax.set_ylim(len(names), 0)           # the first channel on top
    ax.set_xlabel('time since start of recording (s)')
    shown = sorted(set(codes.ravel().tolist()) | {0})
    ax.legend(handles=[Patch(color=colours[k], label=list(HEALTH_COLOURS)[k]) for k in shown],
              fontsize=7, loc='upper left', bbox_to_anchor=(1.0, 1.0))
    return mesh


REPORT = ReportSection(
    topics=(TRUTH_TOPIC, FRF_TOPIC, DIAGNOSTICS_TOPIC), collector=DiagnosticsSeries,
    panels=(ReportPanel('tracked modal frequencies', draw_modes),
            ReportPanel('estimated FRF, input torque to angular vibration', draw_frf),
            ReportPanel('channel health (sensor health of the diagnostics node)', draw_health,
                        wide=True, height=0.45)))
