"""The run summary's compactors: the last compactor/state of each namespace the runner saw
(no ROS import; compactor_sim/plugin.py names it)."""
from typing import Any

from cm_base.plugins import dash

STATE_TOPIC = 'compactor/state'


def compactors(scenario: Any, log: Any) -> list[dict]:
    """One row per namespace with a compactor/state table in ``log`` (the runner's RunLog;
    a replayed bag counts too): degree of compaction (0-1), mean density (kg/m^3), energy
    (kJ), largest wall PPV (mm/s), settlement (mm), passes, samples seen."""
    rows = []
    for ns, series in sorted(log.tables.get(STATE_TOPIC, {}).items()):
        last = series[-1][1] if series else {}
        rows.append({
            'namespace': ns,
            'degree_of_compaction': last.get('degree_of_compaction'),
            # compactor/state labels (compactor_sim.runtime.STATE_FIELDS; energy in J)
            'mean_density_kg_m3': last.get('mean_density'),
            'energy_kj': None if last.get('energy') is None else last['energy'] / 1e3,
            'wall_ppv_max_mm_s': max((v.get('wall_ppv') or 0.0 for _, v in series),
                                     default=None),
            'settlement_mm': last.get('settlement'),
            'passes': last.get('pass'),
            'samples': len(series),
        })
    return rows


def compactor_lines(rows: list[dict]) -> list[str]:
    """The summary text of ``compactors`` rows, one line each after a blank one."""
    lines = []
    for c in rows:
        name = c['namespace'] or 'compactor'
        doc = c['degree_of_compaction']
        lines += ['', f"{name}: degree of compaction {dash(None if doc is None else 100 * doc, '.1f')} %,"
                      f" mean density {dash(c['mean_density_kg_m3'], '.0f')} kg/m^3,"
                      f" settlement {dash(c['settlement_mm'], '.1f')} mm,"
                      f" passes {dash(c['passes'], '.0f')}, energy {dash(c['energy_kj'], '.1f')} kJ,"
                      f" max wall PPV {dash(c['wall_ppv_max_mm_s'])} mm/s"]
    return lines
