"""The compactor's panels of the report image (cm_base.plugins.ReportSection; the plugin
names ``REPORT``; drawn by condition_monitoring_sim.report).

Panels (each says 'no data' when the bag lacks its topic): the soil density map at the
end (compactor/density) and the degree of compaction over time with the passes and the
wall PPV (compactor/state). Imported only when a report is drawn (it reads ROS
messages); matplotlib only when a panel is drawn.
"""
from typing import Any

import numpy as np

from cm_base.messages import msg_to_scalars
from cm_base.plugins import ReportPanel, ReportSection
from compactor_sim.run_summary import STATE_TOPIC

DENSITY_TOPIC = 'compactor/density'


class CompactorSeries:
    """What the compactor's panels draw, from one recording's messages.

    ``series()``: ``density`` (the last density image, (rows, cells) kg/m³, or None) and
    ``state`` [(t_s, {label: value})], times in s since the recording's start.
    """

    def __init__(self) -> None:
        self._density: np.ndarray | None = None
        self._state: list[tuple[float, dict[str, float]]] = []

    def add(self, topic: str, namespace: str, t_s: float, msg: Any) -> None:
        """Take one message (LayoutError / ValueError: a malformed one, skipped)."""
        if topic == DENSITY_TOPIC:
            self._density = (np.frombuffer(bytes(msg.data), dtype=np.float32)
                             .reshape(msg.height, msg.width))
        else:
            self._state.append((t_s, msg_to_scalars(msg)))

    def series(self) -> dict[str, Any]:
        """The collected series (see the class)."""
        return {'density': self._density, 'state': self._state}


def draw_density(fig: Any, ax: Any, d: dict[str, Any]) -> bool:
    """The last density map (kg/m³), cells along travel by cells in depth."""
    if d['density'] is None:
        return False
    im = ax.imshow(d['density'], aspect='auto', cmap='viridis', origin='upper')
    fig.colorbar(im, ax=ax, label='density (kg/m^3)')
    ax.set_xlabel('cell along travel')
    ax.set_ylabel('cell in depth')
    return True


def draw_compaction(fig: Any, ax: Any, d: dict[str, Any]) -> bool:
    """Degree of compaction (%) over time, a grey line at each new pass, the wall PPV
    (mm/s) on a second axis."""
    state = d['state']
    if not state:
        return False
    t = np.array([s[0] for s in state])
    doc = np.array([s[1].get('degree_of_compaction', np.nan) for s in state]) * 100
    ax.plot(t, doc, label='degree of compaction (%)')
    key = next((k for k in ('passes', 'pass') if k in state[-1][1]), None)
    if key:
        passes = np.array([s[1][key] for s in state])
        for tb in t[1:][np.diff(passes) > 0]:
            ax.axvline(tb, color='0.7', lw=0.7)
    ax.set_xlabel('time since start of recording (s)')
    ax.set_ylabel('degree of compaction (%)')
    ppv = np.array([s[1].get('wall_ppv_mm_s', s[1].get('wall_ppv', np.nan)) for s in state])
    if np.isfinite(ppv).any():
        ax2 = ax.twinx()
        ax2.plot(t, ppv, 'r', lw=0.7, alpha=0.6)
        ax2.set_ylabel('wall PPV (mm/s)', color='r')
    return True


REPORT = ReportSection(
    topics=(DENSITY_TOPIC, STATE_TOPIC), collector=CompactorSeries,
    panels=(ReportPanel('soil density at the end', draw_density),
            ReportPanel('compaction over time (grey: passes)', draw_compaction)))
