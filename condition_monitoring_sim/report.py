"""The report image of a recording: what a condition-monitoring engineer looks at first.

Panels (each says 'no data' when the bag lacks its topics):
  1. tracked modal frequencies over time (from /diagnostics) with the true
     ones (gearbox/true_modes) and the fault onset (first change of the truth);
  2. estimated FRF magnitude before and after the fault (gearbox/frf);
  3. the soil density map at the end (compactor/density);
  4. degree of compaction over time, with the passes (compactor/state);
  5. the channel-health strip: one row per channel the diagnostics node judges, coloured
     by its sensor-health condition over time (the status's sensor_channels and
     sensor_faults, diagnostics/sensor_health.py).
"""
import re

import numpy as np

from cm_base.messages import LayoutError, msg_to_scalars, msg_to_table
from cm_base.paths import check_output
from cm_base.status import MODAL_TRACKING, SENSOR_HEALTH, status_kind, status_node
from diagnostics.sensor_health import HEALTH_STATES, health_strip
from recording.reader import BagReader

_MODE = re.compile(r'^mode_(\d+)_hz$')


def load_series(bag_path):
    """Read what the report needs from a bag into plain arrays (time in s since bag start)."""
    out = {'truth': [], 'estimates': {}, 'frf': [], 'density': None, 'state': [], 'levels': [],
           'health': []}
    with BagReader(bag_path) as reader:
        info = reader.info()
        t0 = info.start_ns
        wanted = [t.name for t in info.topics if t.name.endswith(
            ('gearbox/true_modes', 'gearbox/frf', 'compactor/density', 'compactor/state'))
            or t.name == '/diagnostics']
        first_ns = {}
        for topic, _type, t_ns, msg in reader.read(wanted):
            t = (t_ns - t0) * 1e-9
            try:
                if topic.endswith('gearbox/true_modes'):
                    ns = topic[:-len('gearbox/true_modes')]
                    first_ns.setdefault('truth', ns)
                    if ns == first_ns['truth']:
                        out['truth'].append((t, msg_to_scalars(msg)))
                elif topic.endswith('gearbox/frf'):
                    ns = topic[:-len('gearbox/frf')]
                    first_ns.setdefault('frf', ns)
                    if ns == first_ns['frf']:
                        out['frf'].append((t, *msg_to_table(msg)))
                elif topic.endswith('compactor/density'):
                    out['density'] = (np.frombuffer(bytes(msg.data), dtype=np.float32)
                                      .reshape(msg.height, msg.width))
                elif topic.endswith('compactor/state'):
                    out['state'].append((t, msg_to_scalars(msg)))
                else:
                    for st in msg.status:
                        # the first diagnostics node (a bag has no scenario), by task
                        kind = status_kind(st.name)
                        if kind == MODAL_TRACKING:
                            first_ns.setdefault('diag', status_node(st.name))
                        if status_node(st.name) != first_ns.get('diag'):
                            continue
                        if kind == SENSOR_HEALTH:
                            _health_entry(out['health'], t,
                                          {kv.key: kv.value for kv in st.values})
                        if kind != MODAL_TRACKING:
                            continue
                        out['levels'].append((t, st.level[0] if isinstance(st.level, bytes)
                                              else st.level))
                        for kv in st.values:
                            m = _MODE.match(kv.key)
                            if m:
                                try:
                                    v = float(kv.value)
                                except ValueError:
                                    continue
                                out['estimates'].setdefault(int(m.group(1)), []).append((t, v))
            except (LayoutError, ValueError):
                continue  # a malformed message is not worth losing the report over
    out['duration_s'] = info.duration_s
    out['onset_s'] = _onset(out['truth'])
    return out


# the strip's colours, in sensor_health.HEALTH_STATES' order (healthy, then each kind)
HEALTH_COLOURS = dict(zip(HEALTH_STATES, ('#4daf4a', '#999999', '#377eb8', '#e41a1c',
                                          '#f781bf', '#ff7f00', '#984ea3', '#a65628')))


def _health_entry(health, t, values):
    """Append (t, channel names, {name: condition}) of one status that carries sensor
    health (a node without it, or before its first block, adds nothing)."""
    from diagnostics.sensor_health import parse_fault_text
    names = [c for c in values.get('sensor_channels', '').split(',') if c]
    faults = {}
    for text in filter(None, values.get('sensor_faults', '').split('; ')):
        try:
            name, kind = parse_fault_text(text)
        except ValueError:
            continue
        faults[name] = kind
    if names or faults:
        health.append((t, names + [c for c in faults if c not in names], faults))


def draw_health_strip(ax, health):
    """Draw the channel-health strip of load_series' ``health`` on ``ax``; returns the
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


def _onset(truth):
    """Time of the first change of the true modal frequencies, or None."""
    prev = None
    for t, values in truth:
        modes = tuple(round(v, 6) for k, v in sorted(values.items()) if _MODE.match(k))
        if prev is not None and modes != prev:
            return t
        prev = modes
    return None


def make_report(bag_path, png_path):
    """Draw the five-panel report of ``bag_path`` into ``png_path``; return the path.
    PathError (nothing read or written) when ``png_path`` is the bag or one of its files."""
    check_output(png_path, [bag_path])
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    d = load_series(bag_path)
    fig = plt.figure(figsize=(13, 11))
    grid = fig.add_gridspec(3, 2, height_ratios=(1.0, 1.0, 0.45))
    axes = np.array([[fig.add_subplot(grid[r, c]) for c in range(2)] for r in range(2)])
    fig.suptitle(f'condition_monitoring_sim report: {bag_path}', fontsize=10)

    ax = axes[0, 0]
    if d['estimates'] or d['truth']:
        for i, series in sorted(d['estimates'].items()):
            t, f = np.array(series).T
            ax.plot(t, f, '.', ms=4, label=f'mode {i} estimated')
        if d['truth']:
            tt = np.array([t for t, _ in d['truth']])
            keys = sorted((k for k in d['truth'][-1][1] if _MODE.match(k)),
                          key=lambda k: int(_MODE.match(k).group(1)))
            for k in keys:
                ax.step(tt, [v.get(k, np.nan) for _, v in d['truth']], 'k--', lw=0.8,
                        where='post', label='true' if k == keys[0] else None)
        if d['onset_s'] is not None:
            ax.axvline(d['onset_s'], color='r', lw=1, label=f"fault {d['onset_s']:.1f} s")
        ax.set_xlabel('time since start of recording (s)')
        ax.set_ylabel('natural frequency (Hz)')
        ax.legend(fontsize=7, ncol=2)
    _title(ax, 'tracked modal frequencies', d['estimates'] or d['truth'])

    ax = axes[0, 1]
    if d['frf']:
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
    _title(ax, 'estimated FRF, input torque to angular vibration', d['frf'])

    ax = axes[1, 0]
    if d['density'] is not None:
        im = ax.imshow(d['density'], aspect='auto', cmap='viridis', origin='upper')
        fig.colorbar(im, ax=ax, label='density (kg/m^3)')
        ax.set_xlabel('cell along travel')
        ax.set_ylabel('cell in depth')
    _title(ax, 'soil density at the end', d['density'] is not None)

    ax = axes[1, 1]
    if d['state']:
        t = np.array([s[0] for s in d['state']])
        doc = np.array([s[1].get('degree_of_compaction', np.nan) for s in d['state']]) * 100
        ax.plot(t, doc, label='degree of compaction (%)')
        key = next((k for k in ('passes', 'pass') if k in d['state'][-1][1]), None)
        if key:
            passes = np.array([s[1][key] for s in d['state']])
            for tb in t[1:][np.diff(passes) > 0]:
                ax.axvline(tb, color='0.7', lw=0.7)
        ax.set_xlabel('time since start of recording (s)')
        ax.set_ylabel('degree of compaction (%)')
        ppv = np.array([s[1].get('wall_ppv_mm_s', s[1].get('wall_ppv', np.nan)) for s in d['state']])
        if np.isfinite(ppv).any():
            ax2 = ax.twinx()
            ax2.plot(t, ppv, 'r', lw=0.7, alpha=0.6)
            ax2.set_ylabel('wall PPV (mm/s)', color='r')
    _title(ax, 'compaction over time (grey: passes)', d['state'])

    ax = fig.add_subplot(grid[2, :])
    if d['health']:
        draw_health_strip(ax, d['health'])
    _title(ax, 'channel health (sensor health of the diagnostics node)', d['health'])

    fig.tight_layout()
    fig.savefig(png_path, dpi=90)
    plt.close(fig)
    return png_path


def _title(ax, title, have):
    ax.set_title(title, fontsize=10)
    if not have:
        ax.text(0.5, 0.5, 'no data in this recording', ha='center', va='center',
                transform=ax.transAxes, color='0.5')
        ax.set_xticks([])
        ax.set_yticks([])
