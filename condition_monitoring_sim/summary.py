"""Numbers a run is judged by, from what the watcher saw (no ROS import).

``summarise(scenario, log)`` -> dict of the run and one section per node plugin that has a
summary (NodePlugin.summary_key: the diagnostics' ``machines``, the compactor's
``compactors``, ...); ``format_summary(summary)`` -> the table ``cm_sim run`` / ``cm_sim
demo`` print, the sections in plugin order.
"""
from typing import Any

from cm_base.plugins import load_plugins


def summarise(scenario: Any, log: Any) -> dict[str, Any]:
    """The summary of a run of ``scenario`` (graph.RunLog ``log``); times in sim s."""
    out = {'scenario': scenario.name, 'sim_time_s': log.sim_time_s, 'wall_s': log.wall_s,
           'bag': log.bag, 'events': [(t, e.node, e.set, ok, reason)
                                      for t, e, ok, reason in log.events]}
    for p in load_plugins().values():
        if p.summary_rows is not None:
            out[p.summary_key] = p.summary_rows(scenario, log)
    out['exit_codes'] = log.exit_codes
    return out


def format_summary(s: dict[str, Any]) -> str:
    """The text of a ``summarise`` dict."""
    lines = [f"scenario {s['scenario']}: {s['sim_time_s']:.1f} s simulated in "
             f"{s['wall_s']:.1f} s wall ({s['sim_time_s'] / max(s['wall_s'], 1e-9):.1f}x real time)"]
    for t, node, values, ok, reason in s['events']:
        lines.append(f"  t={t:7.2f} s  {node}: {values}  " + ('applied' if ok else f'REFUSED: {reason}'))
    for p in load_plugins().values():
        if p.summary_lines is not None and p.summary_key in s:
            lines += p.summary_lines(s[p.summary_key])
    if s['bag']:
        lines.append('')
        lines.append(f"recording: {s['bag']}")
    return '\n'.join(lines)
