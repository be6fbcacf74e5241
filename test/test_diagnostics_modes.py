"""Modes the baseline missed are not splits; a real split still raises; close modes with
different shapes are kept apart (benchmarks/systems.py streams: modal superposition of
scipy-built structures)."""
import logging
import os
import sys

import numpy as np

from diagnostics.detector import OK, WARN
from diagnostics.modal_id import Mode
from diagnostics.monitor import ModalMonitor, MonitorConfig
from diagnostics.tracking import ModeTracker

sys.path.insert(0, os.path.join(os.path.dirname(__file__), '..', 'benchmarks'))
import systems  # noqa: E402


def _feed(mon, stream, until_s, change=None):
    """Windows of ``stream`` fed to ``mon`` in 0.5 s blocks up to ``until_s``;
    ``change`` = (t_s, fn(system)) applied once the stream reaches t_s."""
    fs = stream.system.sample_rate_hz
    out = []
    while stream.time_s < until_s:
        if change is not None and stream.time_s >= change[0]:
            change[1](stream.system)
            change = None
        t = stream.time_s
        out += mon.add(stream.step(int(0.5 * fs)), t)
    return out


def test_modes_the_baseline_missed_on_a_healthy_chain_raise_nothing():
    """Table 9's 8-mass chain: its baseline (5 windows, ~1.5 independent) holds 3 or 4 of
    the 8 modes; the others are identified from the next windows on, within the 15 % gate
    of a baseline mode, and were taken as splits (WARN within 25 s). They are modes of the
    healthy structure: tracked as missed by the baseline, nothing raised."""
    logging.disable(logging.WARNING)
    chain = next(s for s in systems.build_systems(skip_opensees=True)[0]
                 if s.name.startswith('8-mass'))
    mon = ModalMonitor(chain.n_sensors, 0, MonitorConfig(sample_rate_hz=200.0,
                                                         window_s=chain.window_s))
    res = [r for r in _feed(mon, chain.stream(1), 60.0) if r.report.baseline_ready]
    assert len(res) > 20
    assert not any(r.report.split_modes for r in res)
    assert all(r.level == OK for r in res), [(r.t_end_s, r.level) for r in res if r.level]
    late = [t for t in mon.tracker.tracks if t.missed_by_baseline]
    true = np.asarray(chain.true_hz)
    base = [t.baseline_hz for t in mon.tracker.tracks if not t.is_new]
    assert late and len(base) < len(true)
    # each is a true mode (within 2 %), none of the baseline's
    for t in late:
        f = t.baseline_hz
        assert np.min(np.abs(true - f)) < 0.02 * f
        assert np.min(np.abs(np.asarray(base) - f)) > 0.02 * f
    rows = res[-1].mode_rows()
    assert any('first seen after the baseline' in r['message'] for r in rows)


def _three_modes(f_hz=(8.0, 14.5, 16.0)):
    """Output-only modes at ``f_hz`` (2 % damped, orthonormal shapes on 4 sensors); the
    middle one is not excited (its force shape is zero) until a change excites it: a mode
    that becomes visible, as a cracked planet's split member does at the gearbox's sun."""
    rng = np.random.default_rng(3)
    shapes = np.linalg.qr(rng.normal(size=(4, 3)))[0]
    forces = np.array([[1.0, 0.0, 1.0], [0.7, 0.0, -0.8]])
    return systems.ModalSystem('visible split', 100.0, np.array(f_hz), np.full(3, 0.02),
                               shapes, forces, systems.RandomForces(2), 0.05, 'accel',
                               window_s=10.0)


def _excite_middle(system):
    system.force_shapes[:, 1] = [1.0, 0.6]


def test_a_mode_that_appears_after_the_confirmation_is_a_split():
    """After the confirming windows (sequential_arm_windows independent ones), a mode
    appearing 9 % below a baseline mode is a split of it: WARN. Before any change the
    stream stays at OK."""
    logging.disable(logging.WARNING)
    system = _three_modes()
    mon = ModalMonitor(4, 0, MonitorConfig(sample_rate_hz=100.0, window_s=10.0,
                                           sequential_arm_windows=10))
    res = _feed(mon, system.stream(1), 175.0, change=(130.0, _excite_middle))
    ready = [r for r in res if r.report.baseline_ready]
    base = sorted(t.baseline_hz for t in mon.tracker.tracks if not t.is_new)
    assert np.allclose(base, [8.0, 16.0], rtol=0.02), base
    assert all(r.level == OK for r in ready if r.t_end_s < 130.0)
    split = [r for r in ready if r.report.split_modes]
    assert split and all(r.t_end_s > 130.0 for r in split)
    assert abs(split[0].report.split_modes[0].freq_hz - 14.5) < 0.3
    warn = [r.t_end_s for r in ready if r.level >= WARN]
    assert warn and 130.0 < warn[0] < 130.0 + 3 * system.window_s


def _mode(f, shape):
    return Mode(f, 0.01, np.asarray(shape, float))


def test_confirmation_adopts_only_while_healthy_and_only_for_its_windows():
    """The tracker's rule alone: a mode first seen in the confirming windows while healthy
    is missed by the baseline (not new, no split); while not healthy, or after them, it is
    a new mode and, within the gate of a baseline mode, a split."""
    rng = np.random.default_rng(2)
    s1, s2, s3 = rng.normal(size=(3, 5))

    def run(healthy, after):
        tr = ModeTracker(baseline_windows=3, confirm_windows=4)   # 4 windows (disjoint)
        for _ in range(3):
            tr.update([_mode(100.0, s1)])
        for _ in range(after):
            tr.update([_mode(100.0, s1)])
        for _ in range(3):
            rep = tr.update([_mode(100.0, s1), _mode(92.0, s2)], healthy=healthy)
        return tr, rep
    tr, rep = run(True, 0)
    assert not rep.new_modes and not rep.split_modes
    assert [t.missed_by_baseline for t in tr.tracks] == [False, True]
    for healthy, after in ((False, 0), (True, 4)):
        tr, rep = run(healthy, after)
        assert [round(t.freq_hz) for t in rep.split_modes] == [92]
    # a model baseline is not learnt from a few windows: nothing to confirm
    tr = ModeTracker(baseline_hz=[100.0], confirm_windows=4)
    for _ in range(3):
        rep = tr.update([_mode(100.0, s1), _mode(108.0, s3)])
    assert [round(t.freq_hz) for t in rep.split_modes] == [108]


def _pairs_resolved(modes, true_hz, tol=0.005):
    """Per mode pair of the coupled frames: both members identified (each within ``tol``
    relative of its true frequency, by distinct estimates)."""
    f = np.array([m.freq_hz for m in modes])
    out = []
    for a, b in zip(true_hz[0::2], true_hz[1::2]):
        ia = np.flatnonzero(np.abs(f - a) <= tol * a)
        ib = np.flatnonzero(np.abs(f - b) <= tol * b)
        out.append(bool(len(ia) and len(ib) and set(ia) != set(ib)))
    return out


def test_close_modes_with_different_shapes_are_both_kept():
    """Two coupled 4-storey frames (systems.py): four pairs 1.2-1.3 % apart at 1.5 %
    damping, in phase and in opposition (MAC 0). Stable poles of both members fall in one
    frequency neighbourhood, a cluster too wide for one pole, which was dropped as a
    wandering noise pole: split in two by frequency, each half narrow, their shapes apart,
    both are kept. On the same windows, never fewer pairs than without the split, and more
    in total."""
    from diagnostics.modal_id import identify_ssi
    logging.disable(logging.WARNING)
    frames = next(s for s in systems.build_systems(skip_opensees=True)[0]
                  if 'coupled 4-storey' in s.name)
    true = np.asarray(frames.true_hz)
    cfg = MonitorConfig(sample_rate_hz=frames.sample_rate_hz, window_s=frames.window_s)
    mon = ModalMonitor(frames.n_sensors, 0, cfg)
    res = _feed(mon, frames.stream(2), 200.0)
    c = mon.cfg
    spectra = [r.spectra for r in res
               if r.t_end_s > c.window_s + 1.0 and r.spectra is not None][::4]
    assert len(spectra) >= 3
    with_split = without = 0
    for sp in spectra:
        kw = dict(block_rows=c.ssi_block_rows, max_order=c.ssi_max_order)
        on = identify_ssi(sp, mon.outs, c.band_hz, **kw)[0]
        off = identify_ssi(sp, mon.outs, c.band_hz, distinct_mac=-1.0, **kw)[0]
        a, b = _pairs_resolved(on, true), _pairs_resolved(off, true)
        assert all(x or not y for x, y in zip(a, b))
        with_split += sum(a)
        without += sum(b)
    assert with_split > without
